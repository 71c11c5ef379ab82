"""Random cluttered USAR-like worlds, generated inside one compiled program.

The paper trains on "random cluttered environments" without saying how they were made. A world
here looks like a partly collapsed building:

1. **Outer walls** close the square.
2. **Rooms and corridors** come from a binary space partition with a static number of split
   attempts (``WorldConfig.max_splits``): each attempt picks a room (weighted by area) that is large
   enough, splits its longer side at a random position (at least ``room_min_m`` from either end)
   with a wall, or, with ``corridor_prob`` when the room is large, with two parallel walls around a
   corridor of ``corridor_width_m``. A split is tried at ``split_candidates`` random positions and
   the first whose walls keep clear of every existing doorway's clearance zone is used (so a new
   wall never ends in front of a door); if none is clear the attempt is skipped.
3. **Doorways**: every interior wall gets one doorway of ``door_width_m`` (and a second one with
   ``extra_door_prob``). Because every split wall has a door and no later wall blocks a door, every
   room is connected before clutter is added (each split keeps its two sides connected).
4. **Collapse gaps**: with ``breach_prob`` a wall also gets a gap of ``breach_min_m`` to
   ``breach_max_m``: many are narrower than the robot (seen through, not passable).
5. **Clutter**: boxes of random size (``box_min_m``..``box_max_m`` a side) and orientation, and
   rubble blobs (a disc of ``rubble_radius_min_m``..``rubble_radius_max_m`` plus two smaller discs
   overlapping it), at uniform random positions. Their count is set so that they cover about
   ``clutter_density`` of the interior area (``rubble_fraction`` of it rubble), times a per-world
   factor in ``[1 - clutter_variation, 1 + clutter_variation]``. No clutter is painted within
   ``door_clearance_m`` of a doorway (on either side, and past its edges along the wall, so clutter
   cannot seal the space in front of a door either), nor in a lane a robot wide (plus 0.2 m) along the
   middle of each corridor, so clutter narrows doors and corridors but never closes them.
6. **Start and explorable area**: the start is a random cell whose disc of ``robot_radius_m +
   start_clearance_m`` is free, in the largest reachable region (``explorable.sample_start``), with
   a random yaw; ``World.explorable`` is the area reachable from it (``explorable`` module).

Walls and doorways are painted as unions of rectangles (one small matrix product each,
``raster.union_of_rects``) and clutter as scattered windows (``raster.stamp``); there is no
Python loop over cells, and the split loop is a ``fori_loop``. ``generate`` is jit-compiled with
the config static and vmaps over keys; the same key gives the same world on any batch size.
All geometry is snapped to whole cells, and walls are at least one cell thick at any resolution.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from jaxplore.config import EnvConfig
from jaxplore.worlds import explorable as _explorable
from jaxplore.worlds import raster
from jaxplore.worlds.world import World

# Blob area relative to its main disc (two satellites of 0.4-0.8 R at 0.3-1 R overlap it).
_RUBBLE_AREA_FACTOR = 1.5


@dataclass(frozen=True)
class _Layout:
    """Static integer sizes in cells, derived from the config (all Python ints)."""

    n: int
    wall: int
    door: int
    corridor: int
    room_min: int
    door_margin: int
    door_clear: int
    lane: int
    breach_min: int
    breach_max: int
    splits: int
    candidates: int

    @classmethod
    def of(cls, cfg: EnvConfig) -> "_Layout":
        res, w = cfg.resolution_m, cfg.world

        def cells(m: float, lo: int = 1) -> int:
            return max(lo, int(round(m / res)))

        return cls(
            n=cfg.grid_cells,
            wall=cells(w.wall_thickness_m),
            door=cells(w.door_width_m),
            corridor=cells(w.corridor_width_m),
            room_min=cells(w.room_min_m),
            door_margin=cells(0.3),
            door_clear=cells(w.door_clearance_m, lo=0),
            lane=min(cells(w.corridor_width_m), int(math.ceil((2.0 * cfg.robot_radius_m + 0.2) / res))),
            breach_min=cells(w.breach_min_m),
            breach_max=cells(w.breach_max_m),
            splits=w.max_splits,
            candidates=w.split_candidates,
        )


def _rect(axis, along0, along1, span0, span1):
    """int32[4] ``(r0, r1, c0, c1)``: ``axis`` 1 = vertical wall (along = columns), 0 = horizontal."""
    return jnp.where(
        axis == 1,
        jnp.stack([span0, span1, along0, along1]),
        jnp.stack([along0, along1, span0, span1]),
    ).astype(jnp.int32)


def _intersects(rect, others, active):
    """bool: whether the int[4] rectangle overlaps any active rectangle of int[K, 4]."""
    overlap = (
        (rect[0] < others[:, 1])
        & (others[:, 0] < rect[1])
        & (rect[2] < others[:, 3])
        & (others[:, 2] < rect[3])
    )
    return jnp.any(overlap & active)


def _randint(u, lo, hi):
    """int32 uniform in ``[lo, hi]`` from a uniform ``u`` in [0, 1) (``hi < lo`` gives ``lo``)."""
    return (lo + jnp.floor(u * (jnp.maximum(hi - lo, 0) + 1))).astype(jnp.int32)


def _partition_draws(lay: _Layout) -> int:
    """Uniform numbers one split attempt uses."""
    return (1 + 2 * lay.splits) + lay.candidates + 2 + 12


def _partition(u_all, lay: _Layout, cfg: EnvConfig):
    """Run the split attempts. Returns wall, cut (doorways + gaps) and keep-out rectangles.

    ``u_all``: float[max(splits, 1), _partition_draws] uniforms in (0, 1), one row per attempt.

    Split ``i`` writes walls ``2i, 2i+1`` (the second only for a corridor), doorways ``4i..4i+3``
    (two per wall, the second optional), keep-out zones ``5i..5i+4`` (one per doorway, and a lane
    along the corridor's middle so clutter never closes a corridor), gaps ``2i, 2i+1``, and leaves
    ``j`` (the room it split, now side A), ``1+2i`` (side B) and ``2+2i`` (the corridor).
    """
    s_max, t, m, cw = lay.splits, lay.wall, lay.room_min, lay.corridor
    n_leaves = 1 + 2 * s_max
    wc = cfg.world
    leaves = jnp.zeros((n_leaves, 4), jnp.int32).at[0].set(jnp.array([t, lay.n - t, t, lay.n - t]))
    live = jnp.zeros(n_leaves, bool).at[0].set(True)
    splittable = jnp.zeros(n_leaves, bool).at[0].set(True)
    walls = jnp.zeros((2 * s_max, 4), jnp.int32)
    wall_on = jnp.zeros(2 * s_max, bool)
    doors = jnp.zeros((4 * s_max, 4), jnp.int32)
    door_on = jnp.zeros(4 * s_max, bool)
    keep = jnp.zeros((5 * s_max, 4), jnp.int32)
    keep_on = jnp.zeros(5 * s_max, bool)
    breaches = jnp.zeros((2 * s_max, 4), jnp.int32)
    breach_on = jnp.zeros(2 * s_max, bool)

    def split(i, state):
        leaves, live, splittable, walls, wall_on, doors, door_on, keep, keep_on, breaches, breach_on = state
        u = u_all[i]
        u_leaf, u_cand = u[:n_leaves], u[n_leaves : n_leaves + lay.candidates]
        u_axis, u_corr = u[n_leaves + lay.candidates], u[n_leaves + lay.candidates + 1]
        u_wall = u[n_leaves + lay.candidates + 2 :].reshape(2, 6)

        height = leaves[:, 1] - leaves[:, 0]
        width = leaves[:, 3] - leaves[:, 2]
        can_rows = height >= 2 * m + t
        can_cols = width >= 2 * m + t
        ok_leaf = live & splittable & (can_rows | can_cols)
        area = (height * width).astype(jnp.float32)
        # Area-weighted choice of the room to split (Gumbel-max over the splittable leaves).
        score = jnp.log(jnp.maximum(area, 1.0)) - jnp.log(-jnp.log(u_leaf))
        j = jnp.argmax(jnp.where(ok_leaf, score, -jnp.inf))
        any_leaf = jnp.any(ok_leaf)
        r0, r1, c0, c1 = leaves[j]
        h, w = height[j], width[j]

        # Split the longer side; near-square rooms either way.
        p_cols = jnp.where(w > 1.3 * h, 1.0, jnp.where(h > 1.3 * w, 0.0, 0.5))
        p_cols = jnp.where(can_cols[j], jnp.where(can_rows[j], p_cols, 1.0), 0.0)
        axis = (u_axis < p_cols).astype(jnp.int32)
        lo, hi = jnp.where(axis == 1, c0, r0), jnp.where(axis == 1, c1, r1)
        o0, o1 = jnp.where(axis == 1, r0, c0), jnp.where(axis == 1, r1, c1)
        length, span = hi - lo, o1 - o0
        corridor = (length >= 2 * m + 2 * t + cw) & (span >= 3 * m) & (u_corr < wc.corridor_prob)
        extra = jnp.where(corridor, t + cw, 0)

        # Candidate positions of the (first) wall; keep the first that blocks no doorway.
        cand = _randint(u_cand, lo + m, hi - m - t - extra)

        def clear(s):
            w1 = _rect(axis, s, s + t, o0, o1)
            w2 = _rect(axis, s + t + cw, s + 2 * t + cw, o0, o1)
            return ~_intersects(w1, keep, keep_on) & ~(corridor & _intersects(w2, keep, keep_on))

        good = jax.vmap(clear)(cand)
        ok = any_leaf & jnp.any(good)
        s = cand[jnp.argmax(good)]

        # Children: A before the wall, B after it, C the corridor (never split again).
        leaves = leaves.at[j].set(jnp.where(ok, _rect(axis, lo, s, o0, o1), leaves[j]))
        new_leaves = jnp.stack(
            [_rect(axis, s + t + extra, hi, o0, o1), _rect(axis, s + t, s + t + cw, o0, o1)]
        )
        leaves = jax.lax.dynamic_update_slice(leaves, new_leaves, (1 + 2 * i, 0))
        live = jax.lax.dynamic_update_slice(live, jnp.stack([ok, ok & corridor]), (1 + 2 * i,))
        splittable = jax.lax.dynamic_update_slice(splittable, jnp.array([True, False]), (1 + 2 * i,))

        # Walls (the second only for a corridor), two doorways each (the second optional), their
        # keep-out zones, and a collapse gap each.
        e = lay.door_margin
        a0 = s + jnp.array([0, t + cw])
        on = jnp.stack([ok, ok & corridor])
        d = _randint(u_wall[:, 0:2], o0 + e, o1 - e - lay.door)  # [wall, door]
        second = (span >= 3 * lay.door + 2 * e) & (u_wall[:, 2] < wc.extra_door_prob)
        bw = _randint(u_wall[:, 3], lay.breach_min, lay.breach_max)
        bd = _randint(u_wall[:, 4], o0, o1 - bw)
        rect = jax.vmap(_rect, in_axes=(None, 0, 0, 0, 0))
        aa0, aa1 = jnp.repeat(a0, 2), jnp.repeat(a0 + t, 2)
        dd = d.reshape(-1)
        new_walls = rect(axis, a0, a0 + t, jnp.stack([o0, o0]), jnp.stack([o1, o1]))
        new_doors = rect(axis, aa0, aa1, dd, dd + lay.door)
        lane0 = s + t + (cw - lay.lane) // 2
        new_keep = jnp.concatenate(
            [
                rect(
                    axis,
                    aa0 - lay.door_clear,
                    aa1 + lay.door_clear,
                    dd - lay.door_clear,
                    dd + lay.door + lay.door_clear,
                ),
                _rect(axis, lane0, lane0 + lay.lane, o0, o1)[None],
            ]
        )
        new_door_on = jnp.stack([on, on & second], axis=1).reshape(-1)
        new_breaches = rect(axis, a0, a0 + t, bd, bd + bw)
        new_breach_on = on & (u_wall[:, 5] < wc.breach_prob)
        walls = jax.lax.dynamic_update_slice(walls, new_walls, (2 * i, 0))
        wall_on = jax.lax.dynamic_update_slice(wall_on, on, (2 * i,))
        doors = jax.lax.dynamic_update_slice(doors, new_doors, (4 * i, 0))
        keep = jax.lax.dynamic_update_slice(keep, new_keep, (5 * i, 0))
        keep_on = jax.lax.dynamic_update_slice(keep_on, jnp.append(new_door_on, ok & corridor), (5 * i,))
        door_on = jax.lax.dynamic_update_slice(door_on, new_door_on, (4 * i,))
        breaches = jax.lax.dynamic_update_slice(breaches, new_breaches, (2 * i, 0))
        breach_on = jax.lax.dynamic_update_slice(breach_on, new_breach_on, (2 * i,))
        return leaves, live, splittable, walls, wall_on, doors, door_on, keep, keep_on, breaches, breach_on

    state = (leaves, live, splittable, walls, wall_on, doors, door_on, keep, keep_on, breaches, breach_on)
    if s_max > 0:
        state = jax.lax.fori_loop(0, s_max, split, state)
    _, _, _, walls, wall_on, doors, door_on, keep, keep_on, breaches, breach_on = state
    cuts = jnp.concatenate([doors, breaches])
    cut_on = jnp.concatenate([door_on, breach_on])
    return walls, wall_on, cuts, cut_on, keep, keep_on


def _clutter_slots(cfg: EnvConfig) -> tuple[float, float, int, int]:
    """Mean item counts for the target density, and their static slot counts (boxes, rubble)."""
    wc = cfg.world
    interior_m2 = max(cfg.size_m - 2 * wc.wall_thickness_m, 0.0) ** 2
    box_area = ((wc.box_min_m + wc.box_max_m) / 2.0) ** 2
    a, b = wc.rubble_radius_min_m, wc.rubble_radius_max_m
    rubble_area = math.pi * (a * a + a * b + b * b) / 3.0 * _RUBBLE_AREA_FACTOR
    mean_boxes = wc.clutter_density * interior_m2 * (1.0 - wc.rubble_fraction) / box_area
    mean_rubble = wc.clutter_density * interior_m2 * wc.rubble_fraction / rubble_area
    scale = 1.0 + wc.clutter_variation
    return mean_boxes, mean_rubble, int(math.ceil(mean_boxes * scale)), int(math.ceil(mean_rubble * scale))


def _inside_box(rel, p):
    """Cells within a rotated box; ``p = (half_len, half_wid, angle)`` in cells / radians."""
    c, s = jnp.cos(p[2]), jnp.sin(p[2])
    u = rel[:, 1] * c + rel[:, 0] * s
    v = -rel[:, 1] * s + rel[:, 0] * c
    own_cell = (jnp.abs(rel[:, 0]) <= 0.5) & (jnp.abs(rel[:, 1]) <= 0.5)
    return ((jnp.abs(u) <= p[0]) & (jnp.abs(v) <= p[1])) | own_cell


def _inside_rubble(rel, p):
    """Cells within a blob of three discs; ``p = (R, (drow, dcol, radius) x 2)`` in cells."""
    inside = jnp.sum(rel**2, axis=-1) <= p[0] ** 2
    for q in range(2):
        off = p[1 + 3 * q : 3 + 3 * q]
        inside = inside | (jnp.sum((rel - off) ** 2, axis=-1) <= p[3 + 3 * q] ** 2)
    return inside


def _clutter(u_factor, u_boxes, u_rubble, lay: _Layout, cfg: EnvConfig) -> jax.Array:
    """bool[n, n]: boxes and rubble blobs (before the doorway keep-out is applied).

    Uniforms: ``u_factor`` float[] (density factor), ``u_boxes`` float[n_boxes, 5], ``u_rubble``
    float[n_rubble, 9] (slot counts from ``_clutter_slots``).
    """
    wc, res, n, t = cfg.world, cfg.resolution_m, lay.n, lay.wall
    mean_boxes, mean_rubble, n_boxes, n_rubble = _clutter_slots(cfg)
    factor = 1.0 + wc.clutter_variation * (2.0 * u_factor - 1.0)
    out = jnp.zeros((n, n), bool)

    def lerp(u, lo, hi):
        return lo + (hi - lo) * u

    if n_boxes:
        u = u_boxes
        centres = lerp(u[:, 0:2], float(t), float(n - t))
        half_sides = lerp(u[:, 2:4], wc.box_min_m, wc.box_max_m) / (2.0 * res)
        params = jnp.concatenate([half_sides, jnp.pi * u[:, 4:5]], axis=1)
        active = jnp.arange(n_boxes) < factor * mean_boxes
        half = int(math.ceil(wc.box_max_m * math.sqrt(0.5) / res)) + 1
        out = out | raster.stamp(_inside_box, centres, params, active, half, (n, n))
    if n_rubble:
        u = u_rubble
        centres = lerp(u[:, 0:2], float(t), float(n - t))
        big = lerp(u[:, 2:3], wc.rubble_radius_min_m, wc.rubble_radius_max_m) / res
        v = u[:, 3:9].reshape(n_rubble, 2, 3)
        dist = big * (0.3 + 0.7 * v[..., 0])
        phi = 2.0 * jnp.pi * v[..., 1]
        small = big * (0.4 + 0.4 * v[..., 2])
        sats = jnp.stack([dist * jnp.sin(phi), dist * jnp.cos(phi), small], axis=-1).reshape(n_rubble, 6)
        params = jnp.concatenate([big, sats], axis=1)
        active = jnp.arange(n_rubble) < factor * mean_rubble
        half = int(math.ceil(1.8 * wc.rubble_radius_max_m / res)) + 1
        out = out | raster.stamp(_inside_rubble, centres, params, active, half, (n, n))
    return out


def _draw(key: jax.Array, cfg: EnvConfig) -> dict[str, jax.Array]:
    """Every random number of one world, from a single RNG call, sliced by use.

    (Each ``jax.random`` call costs a fraction of a second of XLA compile time on a CPU; one call
    for the whole world keeps the generator's compile short.)
    """
    lay = _Layout.of(cfg)
    _, _, n_boxes, n_rubble = _clutter_slots(cfg)
    shapes = {
        "part": (max(lay.splits, 1), _partition_draws(lay)),
        "factor": (),
        "boxes": (n_boxes, 5),
        "rubble": (n_rubble, 9),
        "start": (_explorable.start_draws(cfg.world.start_tries),),
    }
    sizes = [int(np.prod(shape)) for shape in shapes.values()]
    flat = jax.random.uniform(key, (sum(sizes),), jnp.float32, 1e-7, 1.0 - 1e-7)
    out, offset = {}, 0
    for (name, shape), size in zip(shapes.items(), sizes):
        out[name] = flat[offset : offset + size].reshape(shape)
        offset += size
    return out


def _occupancy(key: jax.Array, cfg: EnvConfig) -> tuple[jax.Array, jax.Array]:
    """bool[n, n] ground truth (walls, doorways, gaps, clutter) and the uniforms left for the start."""
    lay = _Layout.of(cfg)
    n, t = lay.n, lay.wall
    shape = (n, n)
    u = _draw(key, cfg)
    outer = jnp.array([[0, t, 0, n], [n - t, n, 0, n], [0, n, 0, t], [0, n, n - t, n]], jnp.int32)
    outer_mask = raster.union_of_rects(outer, jnp.ones(4, bool), shape)
    walls, wall_on, cuts, cut_on, keep, keep_on = _partition(u["part"], lay, cfg)
    structure = outer_mask | (
        raster.union_of_rects(walls, wall_on, shape) & ~raster.union_of_rects(cuts, cut_on, shape)
    )
    clutter = _clutter(u["factor"], u["boxes"], u["rubble"], lay, cfg) & ~raster.union_of_rects(
        keep, keep_on, shape
    )
    return structure | clutter, u["start"]


def _with_start(u_start: jax.Array, occupied: jax.Array, cfg: EnvConfig) -> World:
    """The world around ``occupied``: a start in the largest region and its explorable area."""
    start, reach = _explorable.sample_start_from_uniforms(
        u_start,
        occupied,
        cfg.resolution_m,
        cfg.robot_radius_m,
        cfg.world.start_clearance_m,
        cfg.world.start_tries,
    )
    radius = _explorable.radius_cells(cfg.robot_radius_m, cfg.resolution_m)
    return World(
        occupied=occupied, start=start, explorable=_explorable.explorable_from_reach(reach, occupied, radius)
    )


def _build(key: jax.Array, cfg: EnvConfig) -> World:
    """Traceable body of ``generate`` (``cfg`` static)."""
    occupied, u_start = _occupancy(key, cfg)
    return _with_start(u_start, occupied, cfg)


def _build_batch(keys: jax.Array, cfg: EnvConfig) -> World:
    """Traceable body of ``generate_batch``: equal to ``vmap(_build)`` but faster.

    Walls and clutter batch well, so they are vmapped. The start search is a loop of flood fills
    whose sweep counts differ between worlds; under ``vmap`` every world would wait for the slowest
    one's sweeps (and tries), so the worlds go through it one after another (``lax.map``).
    """
    occupied, u_start = jax.vmap(_occupancy, in_axes=(0, None))(keys, cfg)
    return jax.lax.map(lambda args: _with_start(args[0], args[1], cfg), (u_start, occupied))


def _check_config(cfg: EnvConfig) -> None:
    if not isinstance(cfg, EnvConfig):
        raise ValueError(f"generate needs an EnvConfig, got {type(cfg).__name__}")
    lay = _Layout.of(cfg)
    if lay.room_min < lay.door + 2 * lay.door_margin:
        raise ValueError(
            f"WorldConfig.room_min_m ({cfg.world.room_min_m} m) must hold a doorway of door_width_m "
            f"({cfg.world.door_width_m} m) plus 0.3 m either side"
        )
    min_cells = (
        2 * lay.wall
        + int(np.ceil(2 * (cfg.robot_radius_m + cfg.world.start_clearance_m) / cfg.resolution_m))
        + 1
    )
    if lay.n < min_cells:
        raise ValueError(
            f"a {cfg.size_m} m world at {cfg.resolution_m} m "
            f"({lay.n} cells) is too small to hold walls and a robot"
        )


_generate_jit = jax.jit(_build, static_argnums=1)
_generate_batch_jit = jax.jit(_build_batch, static_argnums=1)


def generate(key: jax.Array, cfg: EnvConfig) -> World:
    """A random cluttered world of ``cfg.shape`` cells at ``cfg.resolution_m`` (module docstring).

    Args:
        key: a ``jax.random`` key; the same key gives the same world.
        cfg: the environment config (static: one compile per config). ``cfg.size_m`` from 20 to 80
            m is the intended range; anything that holds walls and a robot works.

    Returns:
        ``World`` with ``occupied: bool[n, n]``, ``start: float32[3]``, ``explorable: bool[n, n]``.
        Works under ``jax.vmap`` over keys (or use ``generate_batch``).
    """
    _check_config(cfg)
    return _generate_jit(key, cfg)


def generate_batch(keys: jax.Array, cfg: EnvConfig) -> World:
    """``generate`` for a batch of keys ``[B]`` in one compiled call; fields get a leading ``B`` axis.

    World ``b`` equals ``generate(keys[b], cfg)``. Prefer it to ``jax.vmap(generate)`` (which works
    too) for large batches: it runs the start search world by world (``_build_batch``), about twice
    as fast on a CPU.
    """
    _check_config(cfg)
    return _generate_batch_jit(keys, cfg)
