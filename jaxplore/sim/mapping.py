"""The belief map: integrating laser scans into an int8 occupancy grid (-1 / 0 / 100).

Rule (docs/design.md#conventions, REP 117), for each beam of a scan:

- a valid hit at range ``r``: the cells the beam passes through before ``r`` become FREE and the
  cell it ends in becomes OCCUPIED (none when it ends within ``CORNER_EPS`` of a grid corner, see
  below);
- a no-return beam (``+inf`` or ``> range_max_m``): the cells it passes through within
  ``range_max_m`` become FREE, nothing becomes occupied;
- an invalid beam (``NaN``, ``-inf``, ``< range_min_m``) changes nothing.

"Passes through" is the exact grid traversal of ``jaxplore.sim.lidar`` (every cell the half-line
enters, found in closed form, not a sampled approximation), with float32 guards: free marking
stops ``REACH_EPS`` cells before the end of a beam, and a cell entered within ``CORNER_EPS`` cells of
a grid corner is not marked by that beam (which cell the beam enters there is a matter of
rounding). Likewise a hit within ``CORNER_EPS`` of a grid corner marks no cell occupied: a vertical
and a horizontal crossing lie there at the same distance and enter different cells, and picking
one by rounding marked the free cell beside an obstacle often enough (every 45-degree beam from a
cell centre passes through corners) to wall in a robot on a dungeon map (issue 13). All three are
far below a cell, and such cells are nearly always marked by a neighbouring beam anyway. The cell
containing the sensor is free as soon as any beam is valid.

Precedence: OCCUPIED > FREE > UNKNOWN, within a scan and across scans (the update is
``max(old, mark)``): once a cell is seen occupied it stays occupied, which keeps planning
conservative under noise. With a noise-free ideal sensor (``jaxplore.sim.lidar.scan`` with no noise,
``range_scale = 1``, ``range_bias_m = 0``) a cell that is occupied in ground truth is never marked
free: every cell marked free was examined by the same traversal before the beam's hit; and a free
cell is never marked occupied: the cell a hit marks is the one the traversal found occupied.

API: ``integrate_scan`` (checked at the edge), ``integrate_scan_unchecked``, ``scan_and_integrate``
(``jaxplore.sim.lidar.scan`` then ``integrate_scan`` in one pass over the shared traversal: the fast path
for simulation), ``known_mask``, ``count_known``, ``validate_integrate_inputs``.

Speed: only a window of ``2 ceil(range_max / resolution) + 3`` cells around the sensor is read and
written, and the marks are one flat scatter of the beams' crossings into that window. Under ``vmap``
both functions switch (``jax.custom_batching.custom_vmap``) to a hand-batched version that works
through the batch ``CHUNK`` scans at a time and updates the beliefs in place: XLA's CPU gathers and
scatters are several times faster without batch indices, and vmapped windowed updates would become
scatters too. Results equal an unbatched loop (tested), also under nested ``vmap`` and ``shard_map``.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from jaxplore.config import SensorConfig
from jaxplore.sim.grid import FREE, OCCUPIED, UNKNOWN
from jaxplore.sim.lidar import (
    _axis_terms,
    apply_sensor_model,
    beam_crossings,
    beam_geometry,
    materialise,
    range_cells,
    true_ranges_from,
    validate_scan_inputs,
    window_half_cells,
)
from jaxplore.validation import is_traced

REACH_EPS = 1e-3
"""Free marking stops this many cells before the end of a beam (the hit cell's boundary)."""
CORNER_EPS = 1e-4
"""A crossing this close (cells) to a grid corner does not mark its cell (free, or occupied for a hit)."""
HIT_MATCH_EPS = 1e-3
"""A range this close (cells) to a grid-line crossing ends in the cell that crossing enters."""


def known_mask(belief: jax.Array) -> jax.Array:
    """bool[H, W]: cells that are known (free or occupied)."""
    return belief != UNKNOWN


def count_known(belief: jax.Array) -> jax.Array:
    """int32[]: the number of known cells."""
    return _count(known_mask(belief))


def _count(mask: jax.Array) -> jax.Array:
    """int32[]: ``True`` cells of a bool[R, C] mask (int8 partial sums vectorise; int32 ones do not)."""
    total = jnp.int32(0)
    for start in range(0, mask.shape[0], 127):
        part = mask[start : start + 127].astype(jnp.int8)
        total = total + jnp.sum(jnp.sum(part, axis=0, dtype=jnp.int8).astype(jnp.int32))
    return total


def classify_ranges(ranges: jax.Array, sensor: SensorConfig):
    """REP 117: ``(hit, no_return, invalid)`` bool masks over the beams."""
    invalid = jnp.isnan(ranges) | (ranges < sensor.range_min_m)  # -inf is below range_min
    no_return = ~invalid & (ranges > sensor.range_max_m)  # includes +inf
    return ~invalid & ~no_return, no_return, invalid


def window_shape(shape: tuple[int, int], sensor: SensorConfig, resolution: float) -> tuple[int, int]:
    """Static shape of the window a scan can touch: ``2 ceil(range_max / res) + 3``, clipped to the grid."""
    side = 2 * window_half_cells(sensor, resolution) + 1
    return min(side, shape[0]), min(side, shape[1])


def window_corner(geom: dict, shape, sensor: SensorConfig, resolution: float) -> tuple[jax.Array, jax.Array]:
    """int32[...] ``(r0, c0)``: the window's first cell, centred on the sensor and clamped into the grid."""
    half = window_half_cells(sensor, resolution)
    win = window_shape(shape, sensor, resolution)
    r0 = jnp.clip(geom["cell"][..., 0] - half, 0, shape[0] - win[0])
    c0 = jnp.clip(geom["cell"][..., 1] - half, 0, shape[1] - win[1])
    return r0, c0


def _hit_cells(geom: dict, rho: jax.Array):
    """int32 ``(row, col)`` and bool ``at_corner`` [..., num_beams]: where each beam ends at ``rho`` cells.

    A range on a grid-line crossing (as ``scan`` returns: the boundary of the hit cell) ends in the
    cell that crossing enters; any other range in the cell containing its end point. ``at_corner``:
    the crossing lies within ``CORNER_EPS`` of a grid corner, where a vertical and a horizontal
    crossing are at the same distance and the cell is a matter of rounding (it marks nothing).
    """
    fu, fv = geom["frac"][..., 0:1], geom["frac"][..., 1:2]
    cx, cy = geom["cos"], geom["sin"]
    sx, first_x, inv_x = _axis_terms(fu, cx)
    sy, first_y, inv_y = _axis_terms(fv, cy)
    kx = jnp.maximum(jnp.round(rho * jnp.abs(cx) - first_x + 1.0), 1.0)
    ky = jnp.maximum(jnp.round(rho * jnp.abs(cy) - first_y + 1.0), 1.0)
    dx = (first_x + (kx - 1.0)) * inv_x
    dy = (first_y + (ky - 1.0)) * inv_y
    err_x, err_y = jnp.abs(dx - rho), jnp.abs(dy - rho)
    use_x = (err_x <= HIT_MATCH_EPS) & (err_x <= err_y)
    use_y = (err_y <= HIT_MATCH_EPS) & ~use_x
    end_row = jnp.floor(fv + rho * cy).astype(jnp.int32)
    end_col = jnp.floor(fu + rho * cx).astype(jnp.int32)
    across_x, across_y = fv + dx * cy, fu + dy * cx  # where each crossing meets its grid line
    row = jnp.where(
        use_x, jnp.floor(across_x).astype(jnp.int32), jnp.where(use_y, sy * ky.astype(jnp.int32), end_row)
    )
    col = jnp.where(
        use_x, sx * kx.astype(jnp.int32), jnp.where(use_y, jnp.floor(across_y).astype(jnp.int32), end_col)
    )
    across = jnp.where(use_x, across_x, across_y)
    at_corner = (use_x | use_y) & (jnp.abs(across - jnp.round(across)) < CORNER_EPS)
    return row + geom["cell"][..., 0:1], col + geom["cell"][..., 1:2], at_corner


def window_marks(geom: dict, cross: dict, ranges: jax.Array, shape, sensor: SensorConfig, resolution: float):
    """What a batch of scans says about the cells of each scan's window.

    Args:
        geom, cross: ``jaxplore.sim.lidar.beam_geometry`` / ``beam_crossings`` with one leading batch
            axis ``B``.
        ranges: float32[B, num_beams].

    Returns:
        ``(marks, r0, c0)``: ``marks`` is int8[B, win_r, win_c] with ``UNKNOWN`` (no information),
        ``FREE`` or ``OCCUPIED``, for windows whose first cells are ``(r0, c0)`` (int32[B]).
    """
    win_r, win_c = window_shape(shape, sensor, resolution)
    r0, c0 = window_corner(geom, shape, sensor, resolution)
    batch = r0.shape[0]
    slots = win_r * win_c + 1  # one extra slot per scan swallows the writes of beams that mark nothing
    base = jnp.arange(batch, dtype=jnp.int32) * slots
    trash = base + (slots - 1)

    def flat_index(row, col, keep):
        """One flat index over the whole batch: XLA's CPU scatter is 3x faster without batch indices.

        Every cell within range of the sensor lies in its window, so checking the grid bounds
        suffices (the same test as the scan's, which XLA then computes once).
        """
        expand = (slice(None),) + (None,) * (row.ndim - 1)
        keep = keep & (row >= 0) & (row < shape[0]) & (col >= 0) & (col < shape[1])
        return jnp.where(keep, base[expand] + (row - r0[expand]) * win_c + (col - c0[expand]), trash[expand])

    ranges = jnp.asarray(ranges, jnp.float32)
    hit, _, invalid = classify_ranges(ranges, sensor)
    rho = jnp.where(hit, ranges / jnp.float32(resolution), jnp.float32(range_cells(sensor, resolution)))
    # Materialised: XLA would otherwise recompute this per-beam value for every crossing (3x slower).
    reach = materialise(jnp.where(invalid, -1.0, rho - REACH_EPS), jnp.min(r0))[:, None, :]

    across = cross["across"]
    clear_of_corner = jnp.abs(across - jnp.round(across)) >= CORNER_EPS
    free = cross["valid"] & (cross["dist"] < reach) & clear_of_corner
    free_idx = flat_index(cross["row"], cross["col"], free)
    origin_idx = flat_index(geom["cell"][:, 0], geom["cell"][:, 1], jnp.any(~invalid, axis=-1))
    hit_row, hit_col, at_corner = _hit_cells(geom, rho)
    hit_idx = flat_index(hit_row, hit_col, hit & ~at_corner)

    # Materialised: fused into the scatter, the index arithmetic would run in its scalar loop (6x slower).
    free_idx, origin_idx, hit_idx = materialise((free_idx, origin_idx, hit_idx), jnp.min(r0))
    marks = jnp.full((batch * slots,), UNKNOWN, jnp.int8)
    marks = marks.at[free_idx].set(jnp.int8(FREE), mode="promise_in_bounds")
    marks = marks.at[origin_idx].set(jnp.int8(FREE), mode="promise_in_bounds")
    marks = marks.at[hit_idx].set(jnp.int8(OCCUPIED), mode="promise_in_bounds")
    return marks.reshape(batch, slots)[:, :-1].reshape(batch, win_r, win_c), r0, c0


CHUNK = 8
"""Scans processed together under ``vmap``: enough to fill vector lanes, few enough to stay in cache."""


def _merge(beliefs: jax.Array, marks: jax.Array, r0: jax.Array, c0: jax.Array, ids: jax.Array):
    """Write window marks into beliefs ``ids`` of a batch, in place, one scan at a time.

    Returns ``(beliefs int8[N, H, W], gains int32[B])``.
    """
    size = (1,) + marks.shape[1:]

    # Loops carry only values derived from the inputs and emit the rest, so that they also trace
    # inside ``shard_map`` (a constant-initialised carry would not match its device-varying update).
    def body(beliefs, j):
        b = ids[j]
        old = jax.lax.dynamic_slice(beliefs, (b, r0[j], c0[j]), size)[0]
        # Read the old window into its own buffer first: if XLA fused this read into both the gain
        # and the update, it would copy the whole batch of beliefs to keep the read before the write.
        old = materialise(old, r0[j])
        new = jnp.maximum(old, marks[j])
        gain = _count((old == UNKNOWN) & (marks[j] != UNKNOWN))
        return jax.lax.dynamic_update_slice(beliefs, new[None], (b, r0[j], c0[j])), gain

    return jax.lax.scan(body, beliefs, jnp.arange(marks.shape[0], dtype=jnp.int32))


def _scan_integrate_chunk(
    occupied, beliefs, poses, ranges, keys, ids, sensor: SensorConfig, resolution: float
):
    """Scan (when ``occupied`` is given) and integrate a chunk of scans into beliefs ``ids``.

    ``beliefs`` is int8[N, H, W]; ``poses`` float32[B, 3]; ``ranges`` float32[B, n] (ignored when
    scanning); ``keys`` [B] or ``None``; ``ids`` int32[B] the belief (and grid) of each scan.
    Returns ``(beliefs, gains int32[B], ranges float32[B, n])``.
    """
    geom = beam_geometry(poses, sensor, resolution)
    cross = beam_crossings(geom, sensor, resolution)
    if occupied is not None:
        true = true_ranges_from(occupied, geom, cross, resolution, ids)
        if keys is None:
            ranges = apply_sensor_model(true, sensor, None)
        else:
            ranges = jax.vmap(lambda r, k: apply_sensor_model(r, sensor, k))(true, keys)
    marks, r0, c0 = window_marks(geom, cross, ranges, beliefs.shape[1:], sensor, resolution)
    beliefs, gains = _merge(beliefs, marks, r0, c0, ids)
    return beliefs, gains, ranges


# Jitted so that it is traced once per shape: the batching rules below run on every pass of the
# batching fixed point of a vmapped loop around them (a drive inside a vmapped episode traced the
# batch seven times).
@functools.partial(jax.jit, static_argnums=(5, 6))
def _run_batch(occupied, beliefs, poses, ranges, keys, sensor: SensorConfig, resolution: float):
    """All of a batch (leading axis ``B`` on every argument but a shared ``occupied``), chunk by chunk.

    Padding entries of the last chunk repeat the batch's last scan: they rewrite its window with
    what it already holds (``max`` is idempotent), and their outputs are dropped.
    """
    total = poses.shape[0]
    chunk = min(CHUNK, total)
    n_chunks = -(-total // chunk)

    def body(beliefs, i):
        ids = jnp.minimum(i * chunk + jnp.arange(chunk, dtype=jnp.int32), total - 1)
        pick = lambda a: None if a is None else jnp.take(a, ids, axis=0)
        beliefs, gains, out = _scan_integrate_chunk(
            occupied, beliefs, pick(poses), pick(ranges), pick(keys), ids, sensor, resolution
        )
        return beliefs, (gains, out)

    beliefs, (gains, out) = jax.lax.scan(body, beliefs, jnp.arange(n_chunks, dtype=jnp.int32))
    flat = lambda a: a.reshape((n_chunks * chunk,) + a.shape[2:])[:total]
    return beliefs, flat(gains), flat(out)


def _broadcast(args, in_batched, axis_size):
    return tuple(
        a if b or a is None else jax.tree.map(lambda x: jnp.broadcast_to(x, (axis_size,) + x.shape), a)
        for a, b in zip(args, in_batched)
    )


@functools.lru_cache(maxsize=None)
def _integrate_fn(sensor: SensorConfig, resolution: float):
    """``(belief, pose, ranges) -> (belief, gain)`` for one scan, batched by hand under ``vmap``."""

    @jax.custom_batching.custom_vmap
    def integrate(belief, pose, ranges):
        beliefs, gains, _ = _run_batch(None, belief[None], pose[None], ranges[None], None, sensor, resolution)
        return beliefs[0], gains[0]

    @integrate.def_vmap
    def integrate_batched(axis_size, in_batched, belief, pose, ranges):
        belief, pose, ranges = _broadcast((belief, pose, ranges), in_batched, axis_size)
        beliefs, gains, _ = _run_batch(None, belief, pose, ranges, None, sensor, resolution)
        return (beliefs, gains), (True, True)

    return integrate


@functools.lru_cache(maxsize=None)
def _scan_integrate_fn(sensor: SensorConfig, resolution: float, with_key: bool):
    """``(occupied, belief, pose, key) -> (belief, gain, ranges)``, batched by hand under ``vmap``."""

    @jax.custom_batching.custom_vmap
    def fused(occupied, belief, pose, key):
        keys = key[None] if with_key else None
        out = _run_batch(occupied, belief[None], pose[None], None, keys, sensor, resolution)
        return tuple(x[0] for x in out)

    @fused.def_vmap
    def fused_batched(axis_size, in_batched, occupied, belief, pose, key):
        belief, pose, key = _broadcast((belief, pose, key), in_batched[1:], axis_size)
        out = _run_batch(occupied, belief, pose, None, key if with_key else None, sensor, resolution)
        return out, (True, True, True)

    return fused


def integrate_scan_unchecked(belief, pose, ranges, sensor: SensorConfig, resolution: float):
    """``integrate_scan`` without the input checks, for your own jitted code (same arguments)."""
    return _integrate_fn(sensor, float(resolution))(
        jnp.asarray(belief, jnp.int8), jnp.asarray(pose, jnp.float32), jnp.asarray(ranges, jnp.float32)
    )


_integrate_jit = jax.jit(integrate_scan_unchecked, static_argnames=("sensor", "resolution"))


def validate_integrate_inputs(belief, pose, ranges, sensor: SensorConfig, resolution) -> None:
    """Raise ``ValueError`` on bad ``integrate_scan`` inputs (call outside jit)."""
    validate_scan_inputs(belief, pose, sensor, resolution)
    if np.shape(ranges) != (sensor.num_beams,):
        raise ValueError(
            f"ranges must have shape [{sensor.num_beams}] (sensor.num_beams), got shape {np.shape(ranges)}"
        )
    dtype = getattr(belief, "dtype", None)
    if dtype is not None and np.dtype(dtype) != np.int8:
        raise ValueError(f"belief must be int8 with codes -1/0/100, got dtype {dtype}")


def integrate_scan(belief, pose, ranges, sensor: SensorConfig, resolution: float):
    """Integrate one scan into the belief.

    Args:
        belief: int8[H, W] with ``UNKNOWN`` / ``FREE`` / ``OCCUPIED`` (square).
        pose: float32[3] robot pose ``(x, y, yaw)`` at which the scan was taken.
        ranges: float32[sensor.num_beams] ranges in metres (REP 117 codes, see module docstring).
        sensor: the laser (static under jit).
        resolution: cell size in metres (static under jit).

    Returns:
        ``(belief, gain)``: the updated int8[H, W] belief and int32[] the number of cells that went
        from unknown to known.

    Raises:
        ValueError: on a bad grid, resolution, pose or ranges length.
    """
    validate_integrate_inputs(belief, pose, ranges, sensor, resolution)
    if is_traced(belief, pose, ranges):
        return integrate_scan_unchecked(belief, pose, ranges, sensor, resolution)
    return _integrate_jit(belief, pose, ranges, sensor, float(resolution))


def scan_and_integrate(occupied, belief, pose, sensor: SensorConfig, resolution: float, key=None):
    """``jaxplore.sim.lidar.scan`` then ``integrate_scan``, sharing the ray traversal (unchecked).

    Args: ``occupied`` bool[H, W] ground truth, ``belief`` int8[H, W], ``pose`` float32[3], the
    static ``sensor`` and ``resolution``, and an optional ``key`` for noise and dropout. Same result
    as the two calls; under ``vmap`` the ground truth may be shared or per environment. Returns
    ``(belief int8[H, W], gain int32[], ranges float32[num_beams])``. Not differentiable (it is
    batched by a custom rule): for gradients of ranges use ``jaxplore.sim.lidar`` or ``soft_lidar``.
    """
    fn = _scan_integrate_fn(sensor, float(resolution), key is not None)
    dummy = jnp.zeros((), jnp.uint32) if key is None else key
    return fn(
        jnp.asarray(occupied, bool), jnp.asarray(belief, jnp.int8), jnp.asarray(pose, jnp.float32), dummy
    )
