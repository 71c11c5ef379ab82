"""The explorable area of a world, and coverage measured against it.

Definition (used everywhere coverage is reported):

1. *Robot centres*: free cells whose disc of the robot radius touches no occupied cell, each cell
   counted as its whole square (``grid.footprint_offsets``, the same body rule as
   ``planning.passable``). Outside the grid counts as occupied, so the disc never hangs over the
   map's edge.
2. *Reachable centres*: the robot centres connected to the start cell, 8-connected without corner
   cutting (``grid.flood_fill``, the planner's move set; this equals 4-connectivity).
3. *Swept free cells*: the reachable centres dilated by the robot's footprint, intersected with
   free space: every free cell the robot's body can touch.
4. *Explorable* = swept free cells plus the occupied cells 8-adjacent to them (the walls and
   clutter faces that bound the reachable space, which a robot there maps too).

Free pockets the robot cannot reach (behind gaps narrower than its diameter, sealed rooms) are not
explorable, so they never count against coverage.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from jaxplore.sim import grid


def radius_cells(radius_m: float, resolution: float) -> float:
    """A metric radius in cells (a static Python float)."""
    return float(radius_m) / float(resolution)


def clear_cells(occupied: jax.Array, radius: float) -> jax.Array:
    """bool[H, W]: cells where a disc of ``radius`` cells touches no occupied cell (outside the grid
    = occupied): the valid robot centres (``grid.footprint_offsets``).

    Args:
        occupied: bool[H, W] ground truth.
        radius: disc radius in cells (static).
    """
    occupied = jnp.asarray(occupied, bool)
    pad = int(np.ceil(radius + 0.5)) + 1
    padded = jnp.pad(occupied, pad, constant_values=True)
    blocked = grid.dilate_footprint(padded, radius)[pad:-pad, pad:-pad]
    return ~blocked


def explorable_from_reach(reach: jax.Array, occupied: jax.Array, radius: float) -> jax.Array:
    """bool[H, W]: the explorable area given the reachable robot centres ``reach`` (bool[H, W]).

    Swept free cells (``reach`` dilated by the footprint of ``radius`` cells, AND free) plus the
    occupied cells 8-adjacent to them.
    """
    occupied = jnp.asarray(occupied, bool)
    swept = grid.dilate_footprint(reach, radius) & ~occupied
    return swept | (occupied & grid.dilate_box(swept, 1))


def start_cell(start: jax.Array, resolution: float, shape: tuple[int, int]) -> jax.Array:
    """bool[H, W]: one-hot mask of the cell holding the start pose ``float[3]`` (x, y, yaw)."""
    rc = grid.world_to_cell(jnp.asarray(start, jnp.float32)[:2], resolution)
    rows = jnp.arange(shape[0])[:, None]
    cols = jnp.arange(shape[1])[None, :]
    return (rows == rc[0]) & (cols == rc[1])


@partial(jax.jit, static_argnames=("resolution", "robot_radius_m"))
def explorable_mask(
    occupied: jax.Array, start: jax.Array, resolution: float, robot_radius_m: float
) -> jax.Array:
    """bool[H, W]: the explorable area of ``occupied`` seen from ``start`` (module docstring).

    Args:
        occupied: bool[H, W] ground truth, True = occupied.
        start: float[3] start pose (x m, y m, yaw rad) in the grid's frame. If the start cell is
            not a valid robot centre the result is all False.
        resolution: cell size in metres (static).
        robot_radius_m: robot radius in metres (static).
    """
    occupied = jnp.asarray(occupied, bool)
    radius = radius_cells(robot_radius_m, resolution)
    centres = clear_cells(occupied, radius)
    reach = grid.flood_fill(centres, start_cell(start, resolution, occupied.shape))
    return explorable_from_reach(reach, occupied, radius)


def coverage(belief: jax.Array, explorable: jax.Array) -> jax.Array:
    """float32[...]: known explorable cells / explorable cells, in [0, 1].

    Args:
        belief: int8[..., H, W] belief (known = not ``grid.UNKNOWN``) or bool[..., H, W] "known".
        explorable: bool[..., H, W] explorable area (``World.explorable``).

    Returns 0 where the explorable area is empty. Leading batch axes broadcast.
    """
    belief = jnp.asarray(belief)
    known = belief if belief.dtype == jnp.bool_ else belief != grid.UNKNOWN
    explorable = jnp.asarray(explorable, bool)
    seen = jnp.sum(known & explorable, axis=(-2, -1), dtype=jnp.int32)
    total = jnp.sum(explorable, axis=(-2, -1), dtype=jnp.int32)
    return jnp.where(total > 0, seen / jnp.maximum(total, 1), 0.0).astype(jnp.float32)


def start_draws(tries: int) -> int:
    """How many uniforms ``sample_start`` uses for ``tries`` draws."""
    return tries + 1


def _pick(mask: jax.Array, u: jax.Array) -> jax.Array:
    """int32 flat index of a uniformly chosen True cell of ``mask`` (``u`` uniform in [0, 1))."""
    counts = jnp.cumsum(mask.reshape(-1), dtype=jnp.int32)
    target = jnp.minimum(jnp.floor(u * counts[-1]).astype(jnp.int32), counts[-1] - 1)
    return jnp.searchsorted(counts, target, side="right").astype(jnp.int32)


def sample_start(
    key: jax.Array | None,
    occupied: jax.Array,
    resolution: float,
    robot_radius_m: float,
    clearance_m: float,
    tries: int,
    uniforms: jax.Array | None = None,
) -> tuple[jax.Array, jax.Array]:
    """A random start pose in the largest reachable region, and the robot centres it reaches.

    The start cell is drawn uniformly among cells whose disc of ``robot_radius_m + clearance_m`` touches no
    occupied cell (``clear_cells``); its yaw uniformly in [-pi, pi). The region it reaches is flood-filled;
    when that region holds more than half of all robot centres it is the largest and the loop stops. Otherwise
    up to ``tries`` draws are made, each from cells no earlier region reached, and the start whose region is
    largest is kept. (Traceable: a ``while_loop`` with a static cap.)

    Args:
        key: a ``jax.random`` key (unused, and may be None, when ``uniforms`` is given).
        occupied: bool[H, W].
        resolution, robot_radius_m, clearance_m: metres (static).
        tries: static cap on the flood fills.
        uniforms: float[start_draws(tries)] uniforms in [0, 1) to use instead of drawing them from
            ``key`` (the generator draws all of a world's numbers in one call): one per try, then
            the yaw's.

    Returns:
        start: float32[3] (x m, y m, yaw rad); the grid centre with yaw 0 if no cell qualifies.
        reach: bool[H, W], the robot centres reachable from the start.
    """
    if uniforms is None:
        if key is None:
            raise ValueError("sample_start needs a key or uniforms, got neither")
        uniforms = jax.random.uniform(key, (start_draws(tries),), jnp.float32)
    elif np.shape(uniforms) != (start_draws(tries),):
        raise ValueError(
            f"sample_start: uniforms must have shape ({start_draws(tries)},) for {tries} tries, "
            f"got {np.shape(uniforms)}"
        )
    occupied = jnp.asarray(occupied, bool)
    shape = occupied.shape
    radius = radius_cells(robot_radius_m, resolution)
    centres = clear_cells(occupied, radius)
    valid = clear_cells(occupied, radius_cells(robot_radius_m + clearance_m, resolution)) & centres
    reach, index = _largest_region(uniforms, centres, valid, tries)
    found = index >= 0
    rc = jnp.stack([index // shape[1], index % shape[1]])
    xy = grid.cell_to_world(rc, resolution)
    centre_xy = jnp.array([shape[1] * resolution / 2.0, shape[0] * resolution / 2.0], jnp.float32)
    yaw = -jnp.pi + 2.0 * jnp.pi * uniforms[tries]
    start = jnp.where(found, jnp.concatenate([xy, yaw[None]]), jnp.concatenate([centre_xy, jnp.zeros(1)]))
    return start.astype(jnp.float32), reach


def _largest_region(u: jax.Array, centres: jax.Array, valid: jax.Array, tries: int):
    """``sample_start``'s draws: (bool[H, W] the robot centres reached from the best start found,
    int32 its flat cell index, -1 if none). ``u[i]`` picks try ``i``'s cell among ``valid`` cells
    no earlier try reached; ``centres`` are the robot centres the flood fills run through."""
    shape = centres.shape
    n_centres = jnp.sum(centres, dtype=jnp.int32)
    flat_index = jnp.arange(shape[0] * shape[1], dtype=jnp.int32).reshape(shape)

    def cond(carry):
        i, _, _, best_count, _, exhausted = carry
        return (i < tries) & (2 * best_count <= n_centres) & ~exhausted

    def body(carry):
        i, tried, best_reach, best_count, best_index, _ = carry
        candidates = valid & ~tried
        exhausted = ~jnp.any(candidates)
        index = _pick(candidates, u[i])
        reach = grid.flood_fill(centres, flat_index == index)
        count = jnp.sum(reach, dtype=jnp.int32)
        better = (count > best_count) & ~exhausted
        return (
            i + 1,
            tried | reach,
            jnp.where(better, reach, best_reach),
            jnp.where(better, count, best_count),
            jnp.where(better, index, best_index),
            exhausted,
        )

    init = (
        jnp.int32(0),
        jnp.zeros(shape, bool),
        jnp.zeros(shape, bool),
        jnp.int32(0),
        jnp.int32(-1),
        jnp.bool_(False),
    )
    _, _, reach, _, index, _ = jax.lax.while_loop(cond, body, init)
    return reach, index
