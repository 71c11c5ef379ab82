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
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxplore.config import EnvConfig
from jaxplore.sim.worlds import explorable as _explorable
from jaxplore.sim.worlds import raster
from jaxplore.sim.worlds.world import World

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


class _Rects(NamedTuple):
    """A static-size set of ``K`` cell rectangles, each in use or not."""

    box: jax.Array  # int32[K, 4]: (r0, r1, c0, c1), rows [r0, r1) and columns [c0, c1)
    on: jax.Array  # bool[K]: whether each rectangle is in use

    @classmethod
    def empty(cls, k: int) -> "_Rects":
        return cls(jnp.zeros((k, 4), jnp.int32), jnp.zeros(k, bool))

    def put(self, at, box, on) -> "_Rects":
        """Rows ``at .. at + k - 1`` replaced by ``box`` int32[k, 4] and ``on`` bool[k]."""
        return _Rects(
            jax.lax.dynamic_update_slice(self.box, box, (at, 0)),
            jax.lax.dynamic_update_slice(self.on, on, (at,)),
        )


def _intersects(rect, others: _Rects):
    """bool: whether the int[4] rectangle overlaps any rectangle of ``others`` in use."""
    b = others.box
    overlap = (rect[0] < b[:, 1]) & (b[:, 0] < rect[1]) & (rect[2] < b[:, 3]) & (b[:, 2] < rect[3])
    return jnp.any(overlap & others.on)


def _randint(u, lo, hi):
    """int32 uniform in ``[lo, hi]`` from a uniform ``u`` in [0, 1) (``hi < lo`` gives ``lo``)."""
    return (lo + jnp.floor(u * (jnp.maximum(hi - lo, 0) + 1))).astype(jnp.int32)


def _named_draws(flat: jax.Array, shapes: dict[str, tuple[int, ...]]) -> dict[str, jax.Array]:
    """``flat`` float[sum of the sizes] cut, in the order given, into one array per name and shape."""
    out, offset = {}, 0
    for name, shape in shapes.items():
        size = int(np.prod(shape))
        out[name] = flat[offset : offset + size].reshape(shape)
        offset += size
    return out


def _split_draw_shapes(lay: _Layout) -> dict[str, tuple[int, ...]]:
    """The uniforms of one split attempt, in the order they are cut from its row of draws."""
    return {
        "leaf": (1 + 2 * lay.splits,),
        "cand": (lay.candidates,),
        "axis": (),
        "corridor": (),
        "wall": (2, 6),  # per wall: the _SplitDraws fields door_at (2 columns) .. gap, in order
    }


def _partition_draws(lay: _Layout) -> int:
    """Uniforms one split attempt uses."""
    return sum(int(np.prod(shape)) for shape in _split_draw_shapes(lay).values())


class _SplitDraws(NamedTuple):
    """The uniforms in (0, 1) of one split attempt, by use (``S`` = max_splits, ``C`` = candidates).

    The per-wall fields have one row for the split's wall and one for a corridor's second wall.
    """

    leaf: jax.Array  # float[1 + 2S]: Gumbel noise of the area-weighted choice of the room
    cand: jax.Array  # float[C]: positions tried for the (first) wall
    axis: jax.Array  # float[]: which side of the room the wall cuts
    corridor: jax.Array  # float[]: whether a large enough room gets a corridor
    door_at: jax.Array  # float[2, 2]: each wall's doorway positions along it (the second optional)
    extra_door: jax.Array  # float[2]: whether each wall gets its second doorway
    gap_width: jax.Array  # float[2]: each wall's collapse gap width
    gap_at: jax.Array  # float[2]: each gap's position along its wall
    gap: jax.Array  # float[2]: whether each wall has its gap

    @classmethod
    def of(cls, row: jax.Array, lay: _Layout) -> "_SplitDraws":
        """The draws of one attempt from its row ``float[_partition_draws(lay)]``."""
        u = _named_draws(row, _split_draw_shapes(lay))
        w = u["wall"]
        return cls(
            u["leaf"], u["cand"], u["axis"], u["corridor"], w[:, 0:2], w[:, 2], w[:, 3], w[:, 4], w[:, 5]
        )


class _Plan(NamedTuple):
    """The split loop's carry (``S`` = max_splits; which split writes which slot: ``_partition``)."""

    rooms: _Rects  # [1 + 2S]: the leaves of the partition; ``on`` = live
    splittable: jax.Array  # bool[1 + 2S]: whether a leaf may be split again (corridors may not)
    walls: _Rects  # [2S]: interior walls
    doors: _Rects  # [4S]: doorways, two slots per wall
    keep: _Rects  # [5S]: clutter keep-out zones (one per doorway, one corridor lane)
    gaps: _Rects  # [2S]: collapse gaps, one slot per wall


class _Cut(NamedTuple):
    """Where one split attempt puts its wall(s), in the room's axes (int32[] or bool[] each)."""

    ok: jax.Array  # bool: the attempt splits (a room qualified, a candidate position was clear)
    room: jax.Array  # int32: slot of the room it splits
    axis: jax.Array  # int32: 1 = vertical walls (along = columns), 0 = horizontal (along = rows)
    lo: jax.Array  # int32: the room's first cell along the axis
    hi: jax.Array  # int32: the room's end (exclusive) along the axis
    o0: jax.Array  # int32: the room's first cell across the axis (the walls' span)
    o1: jax.Array  # int32: the room's end (exclusive) across the axis
    at: jax.Array  # int32: first cell of the (first) wall along the axis
    corridor: jax.Array  # bool: a second wall, ``corridor`` cells after the first, bounds a corridor


def _choose_room(plan: _Plan, u_leaf, lay: _Layout):
    """(int32 slot, bool whether any room can be split, bool across rows, bool across columns)."""
    t, m = lay.wall, lay.room_min
    box = plan.rooms.box
    height, width = box[:, 1] - box[:, 0], box[:, 3] - box[:, 2]
    can_rows, can_cols = height >= 2 * m + t, width >= 2 * m + t
    ok_leaf = plan.rooms.on & plan.splittable & (can_rows | can_cols)
    area = (height * width).astype(jnp.float32)
    # Area-weighted choice of the room to split (Gumbel-max over the splittable leaves).
    score = jnp.log(jnp.maximum(area, 1.0)) - jnp.log(-jnp.log(u_leaf))
    j = jnp.argmax(jnp.where(ok_leaf, score, -jnp.inf))
    return j, jnp.any(ok_leaf), can_rows[j], can_cols[j]


def _place_cut(plan: _Plan, u: _SplitDraws, lay: _Layout, cfg: EnvConfig) -> _Cut:
    """The room one attempt splits, its axis, and the first candidate position that blocks no door."""
    t, m, cw = lay.wall, lay.room_min, lay.corridor
    j, any_leaf, can_rows, can_cols = _choose_room(plan, u.leaf, lay)
    r0, r1, c0, c1 = plan.rooms.box[j]
    h, w = r1 - r0, c1 - c0
    # Split the longer side; near-square rooms either way.
    p_cols = jnp.where(w > 1.3 * h, 1.0, jnp.where(h > 1.3 * w, 0.0, 0.5))
    p_cols = jnp.where(can_cols, jnp.where(can_rows, p_cols, 1.0), 0.0)
    axis = (u.axis < p_cols).astype(jnp.int32)
    lo, hi = jnp.where(axis == 1, c0, r0), jnp.where(axis == 1, c1, r1)
    o0, o1 = jnp.where(axis == 1, r0, c0), jnp.where(axis == 1, r1, c1)
    length, span = hi - lo, o1 - o0
    corridor = (length >= 2 * m + 2 * t + cw) & (span >= 3 * m) & (u.corridor < cfg.world.corridor_prob)
    extra = jnp.where(corridor, t + cw, 0)
    cand = _randint(u.cand, lo + m, hi - m - t - extra)

    def clear(s):
        w1 = _rect(axis, s, s + t, o0, o1)
        w2 = _rect(axis, s + t + cw, s + 2 * t + cw, o0, o1)
        return ~_intersects(w1, plan.keep) & ~(corridor & _intersects(w2, plan.keep))

    good = jax.vmap(clear)(cand)
    return _Cut(any_leaf & jnp.any(good), j, axis, lo, hi, o0, o1, cand[jnp.argmax(good)], corridor)


def _split_room(plan: _Plan, i, cut: _Cut, lay: _Layout) -> _Plan:
    """Split ``i``'s children: A (before the wall) replaces the room, B (after it) and C (the
    corridor, never split again) go to slots ``1 + 2i`` and ``2 + 2i``."""
    t, cw, s = lay.wall, lay.corridor, cut.at
    extra = jnp.where(cut.corridor, t + cw, 0)
    side_a = jnp.where(cut.ok, _rect(cut.axis, cut.lo, s, cut.o0, cut.o1), plan.rooms.box[cut.room])
    rooms = plan.rooms._replace(box=plan.rooms.box.at[cut.room].set(side_a))
    new_rooms = jnp.stack(
        [
            _rect(cut.axis, s + t + extra, cut.hi, cut.o0, cut.o1),
            _rect(cut.axis, s + t, s + t + cw, cut.o0, cut.o1),
        ]
    )
    rooms = rooms.put(1 + 2 * i, new_rooms, jnp.stack([cut.ok, cut.ok & cut.corridor]))
    splittable = jax.lax.dynamic_update_slice(plan.splittable, jnp.array([True, False]), (1 + 2 * i,))
    return plan._replace(rooms=rooms, splittable=splittable)


def _add_walls(plan: _Plan, i, cut: _Cut, u: _SplitDraws, lay: _Layout, cfg: EnvConfig) -> _Plan:
    """Split ``i``'s walls (the second only for a corridor), two doorways each (the second
    optional), their keep-out zones plus the corridor's lane, and a collapse gap each."""
    wc, t, cw, e = cfg.world, lay.wall, lay.corridor, lay.door_margin
    axis, o0, o1 = cut.axis, cut.o0, cut.o1
    a0 = cut.at + jnp.array([0, t + cw])
    on = jnp.stack([cut.ok, cut.ok & cut.corridor])
    d = _randint(u.door_at, o0 + e, o1 - e - lay.door)  # [wall, door]
    second = (o1 - o0 >= 3 * lay.door + 2 * e) & (u.extra_door < wc.extra_door_prob)
    bw = _randint(u.gap_width, lay.breach_min, lay.breach_max)
    bd = _randint(u.gap_at, o0, o1 - bw)
    rect = jax.vmap(_rect, in_axes=(None, 0, 0, 0, 0))
    aa0, aa1 = jnp.repeat(a0, 2), jnp.repeat(a0 + t, 2)
    dd = d.reshape(-1)
    clear = lay.door_clear
    lane0 = cut.at + t + (cw - lay.lane) // 2
    new_keep = jnp.concatenate(
        [
            rect(axis, aa0 - clear, aa1 + clear, dd - clear, dd + lay.door + clear),
            _rect(axis, lane0, lane0 + lay.lane, o0, o1)[None],
        ]
    )
    door_on = jnp.stack([on, on & second], axis=1).reshape(-1)
    return plan._replace(
        walls=plan.walls.put(2 * i, rect(axis, a0, a0 + t, jnp.stack([o0, o0]), jnp.stack([o1, o1])), on),
        doors=plan.doors.put(4 * i, rect(axis, aa0, aa1, dd, dd + lay.door), door_on),
        keep=plan.keep.put(5 * i, new_keep, jnp.append(door_on, cut.ok & cut.corridor)),
        gaps=plan.gaps.put(2 * i, rect(axis, a0, a0 + t, bd, bd + bw), on & (u.gap < wc.breach_prob)),
    )


def _partition(u_all, lay: _Layout, cfg: EnvConfig) -> tuple[_Rects, _Rects, _Rects]:
    """Run the split attempts: (walls [2S], cuts [6S] = doorways then gaps, keep-out zones [5S]).

    ``u_all``: float[max(S, 1), _partition_draws] uniforms in (0, 1), one row per attempt
    (``S`` = max_splits).

    Split ``i`` writes walls ``2i, 2i+1`` (the second only for a corridor), doorways ``4i..4i+3``
    (two per wall, the second optional), keep-out zones ``5i..5i+4`` (one per doorway, and a lane
    along the corridor's middle so clutter never closes a corridor), gaps ``2i, 2i+1``, and leaves
    ``j`` (the room it split, now side A), ``1+2i`` (side B) and ``2+2i`` (the corridor).
    """
    s_max, t = lay.splits, lay.wall
    n_leaves = 1 + 2 * s_max
    first = jnp.array([t, lay.n - t, t, lay.n - t])
    plan = _Plan(
        rooms=_Rects(
            jnp.zeros((n_leaves, 4), jnp.int32).at[0].set(first), jnp.zeros(n_leaves, bool).at[0].set(True)
        ),
        splittable=jnp.zeros(n_leaves, bool).at[0].set(True),
        walls=_Rects.empty(2 * s_max),
        doors=_Rects.empty(4 * s_max),
        keep=_Rects.empty(5 * s_max),
        gaps=_Rects.empty(2 * s_max),
    )

    def split(i, plan):
        u = _SplitDraws.of(u_all[i], lay)
        cut = _place_cut(plan, u, lay, cfg)
        return _add_walls(_split_room(plan, i, cut, lay), i, cut, u, lay, cfg)

    if s_max > 0:
        plan = jax.lax.fori_loop(0, s_max, split, plan)
    cuts = _Rects(
        jnp.concatenate([plan.doors.box, plan.gaps.box]), jnp.concatenate([plan.doors.on, plan.gaps.on])
    )
    return plan.walls, cuts, plan.keep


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
    total = sum(int(np.prod(shape)) for shape in shapes.values())
    return _named_draws(jax.random.uniform(key, (total,), jnp.float32, 1e-7, 1.0 - 1e-7), shapes)


def _occupancy(key: jax.Array, cfg: EnvConfig) -> tuple[jax.Array, jax.Array]:
    """bool[n, n] ground truth (walls, doorways, gaps, clutter) and the uniforms left for the start."""
    lay = _Layout.of(cfg)
    n, t = lay.n, lay.wall
    shape = (n, n)
    u = _draw(key, cfg)
    outer = jnp.array([[0, t, 0, n], [n - t, n, 0, n], [0, n, 0, t], [0, n, n - t, n]], jnp.int32)
    outer_mask = raster.union_of_rects(outer, jnp.ones(4, bool), shape)
    walls, cuts, keep = _partition(u["part"], lay, cfg)
    structure = outer_mask | (
        raster.union_of_rects(walls.box, walls.on, shape) & ~raster.union_of_rects(cuts.box, cuts.on, shape)
    )
    clutter = _clutter(u["factor"], u["boxes"], u["rubble"], lay, cfg) & ~raster.union_of_rects(
        keep.box, keep.on, shape
    )
    return structure | clutter, u["start"]


def _with_start(u_start: jax.Array, occupied: jax.Array, cfg: EnvConfig) -> World:
    """The world around ``occupied``: a start in the largest region and its explorable area."""
    start, reach = _explorable.sample_start(
        None,
        occupied,
        cfg.resolution_m,
        cfg.robot_radius_m,
        cfg.world.start_clearance_m,
        cfg.world.start_tries,
        uniforms=u_start,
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
