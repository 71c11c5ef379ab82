"""The lowest layer: cell codes, metric <-> grid coordinates, and grid morphology.

Conventions (docs/design.md#conventions): a grid is indexed ``grid[row, col]`` with
``row = floor(y / resolution)`` and ``col = floor(x / resolution)``; row 0 holds the lowest y, as in
a ROS ``nav_msgs/OccupancyGrid`` whose origin is the corner of cell (0, 0). Belief grids are int8
with the OccupancyGrid codes below; ground truth is ``bool`` with ``True`` = occupied.

Everything here is a pure function of arrays with static shapes, jit- and vmap-able.
"""

from __future__ import annotations

import functools
from typing import Callable, TypeVar

import jax
import jax.numpy as jnp
import numpy as np

UNKNOWN = -1
"""Belief code of a cell never observed (``nav_msgs/OccupancyGrid``: -1)."""
FREE = 0
"""Belief code of a cell observed free (OccupancyGrid: 0)."""
OCCUPIED = 100
"""Belief code of a cell observed occupied (OccupancyGrid: 100)."""

BELIEF_DTYPE = jnp.int8

_T = TypeVar("_T")


def unknown_belief(shape: tuple[int, int]) -> jax.Array:
    """int8[H, W]: a belief grid with every cell unknown."""
    return jnp.full(shape, UNKNOWN, dtype=BELIEF_DTYPE)


def world_to_cell(xy: jax.Array, resolution: float) -> jax.Array:
    """Metric ``(..., 2)`` positions ``(x, y)`` -> int32 ``(..., 2)`` cells ``(row, col)``."""
    xy = jnp.asarray(xy, jnp.float32)
    col = jnp.floor(xy[..., 0] / resolution).astype(jnp.int32)
    row = jnp.floor(xy[..., 1] / resolution).astype(jnp.int32)
    return jnp.stack([row, col], axis=-1)


def cell_to_world(rc: jax.Array, resolution: float) -> jax.Array:
    """int ``(..., 2)`` cells ``(row, col)`` -> float32 ``(..., 2)`` cell centres ``(x, y)``, metres."""
    rc = jnp.asarray(rc, jnp.float32)
    return jnp.stack([(rc[..., 1] + 0.5) * resolution, (rc[..., 0] + 0.5) * resolution], axis=-1)


def in_bounds(rc: jax.Array, shape: tuple[int, int]) -> jax.Array:
    """bool[...]: whether int ``(..., 2)`` cells ``(row, col)`` lie inside a grid of ``shape``."""
    return (rc[..., 0] >= 0) & (rc[..., 0] < shape[0]) & (rc[..., 1] >= 0) & (rc[..., 1] < shape[1])


def disc_offsets(radius_cells: float) -> np.ndarray:
    """int[N, 2]: the ``(drow, dcol)`` offsets of every cell whose centre lies within the radius."""
    r = int(np.floor(radius_cells))
    d = np.arange(-r, r + 1)
    dr, dc = np.meshgrid(d, d, indexing="ij")
    keep = dr**2 + dc**2 <= radius_cells**2 + 1e-9
    return np.stack([dr[keep], dc[keep]], axis=-1)


def footprint_offsets(radius_cells: float) -> np.ndarray:
    """int[N, 2]: the ``(drow, dcol)`` offsets of every cell a disc of ``radius_cells`` touches.

    The disc is centred on a cell centre; a cell is its whole square (side 1), not its centre, so
    the disc touches cell ``(dr, dc)`` when the distance from the centre to that square,
    ``hypot(max(|dr| - 1/2, 0), max(|dc| - 1/2, 0))``, is at most the radius (touching counts:
    the conservative side). This is the robot's body on the grid: a robot centred on a cell
    collides with every obstacle cell among these offsets. Radius 0 gives the cell itself.
    """
    radius_cells = float(radius_cells)
    if not np.isfinite(radius_cells) or radius_cells < 0:
        raise ValueError(f"footprint_offsets: radius_cells must be a finite number >= 0, got {radius_cells}")
    r = int(np.ceil(radius_cells + 0.5))
    d = np.arange(-r, r + 1)
    dr, dc = np.meshgrid(d, d, indexing="ij")
    gap_r, gap_c = np.maximum(np.abs(dr) - 0.5, 0.0), np.maximum(np.abs(dc) - 0.5, 0.0)
    # The tolerance keeps radii that are exact in metres but not in binary (0.15 m / 0.1 m) on the
    # conservative side.
    keep = gap_r**2 + gap_c**2 <= radius_cells**2 + 1e-9
    return np.stack([dr[keep], dc[keep]], axis=-1)


def offsets_structure(offsets: np.ndarray) -> np.ndarray:
    """bool[2r+1, 2r+1]: the offsets ``int[N, 2]`` as a centred structuring element (scipy.ndimage)."""
    r = int(np.max(np.abs(offsets))) if len(offsets) else 0
    structure = np.zeros((2 * r + 1, 2 * r + 1), bool)
    structure[offsets[:, 0] + r, offsets[:, 1] + r] = True
    return structure


def shift(a: jax.Array, drow: int, dcol: int, fill=False) -> jax.Array:
    """``out[r, c] = a[r - drow, c - dcol]`` (``fill`` where that falls outside)."""
    h, w = a.shape[-2:]
    if abs(drow) >= h or abs(dcol) >= w:
        return jnp.full_like(a, fill)
    pad = [(0, 0)] * (a.ndim - 2) + [(max(drow, 0), max(-drow, 0)), (max(dcol, 0), max(-dcol, 0))]
    padded = jnp.pad(a, pad, constant_values=fill)
    r0, c0 = max(-drow, 0), max(-dcol, 0)
    return padded[..., r0 : r0 + h, c0 : c0 + w]


def dilate(mask: jax.Array, radius_cells: float) -> jax.Array:
    """bool[H, W]: ``mask`` dilated by a disc of ``radius_cells`` (cell centres within the radius).

    Small radii use shifted ORs; large ones a convolution with the disc (one op instead of hundreds).
    """
    return dilate_offsets(mask, disc_offsets(radius_cells))


def dilate_footprint(mask: jax.Array, radius_cells: float) -> jax.Array:
    """bool[H, W]: the cells where a robot of ``radius_cells`` would touch a cell of ``mask``.

    ``mask`` dilated by ``footprint_offsets`` (symmetric, so this is also every cell the body
    covers when centred on a cell of ``mask``).
    """
    return dilate_offsets(mask, footprint_offsets(radius_cells))


def dilate_offsets(mask: jax.Array, offsets: np.ndarray) -> jax.Array:
    """bool[H, W]: ``out[c]`` is True when ``mask[c - o]`` is for some offset ``o`` of ``int[N, 2]``.

    Small sets use shifted ORs; large ones a convolution (one op instead of hundreds).
    """
    if len(offsets) <= 49:
        out = jnp.zeros_like(mask, dtype=bool)
        for dr, dc in offsets:
            out = out | shift(mask, int(dr), int(dc))
        return out
    kernel = offsets_structure(offsets).astype(np.float32)[::-1, ::-1]  # box_sum correlates
    return box_sum(mask.astype(jnp.float32), kernel) > 0.5


def offsets_around(rc: jax.Array, offsets: np.ndarray, shape: tuple[int, int]) -> jax.Array:
    """bool[H, W]: the cells ``rc + o`` for the offsets ``o`` of ``int[N, 2]`` (inside the grid).

    Equal to ``dilate_offsets`` of a one-cell mask at ``rc``, without the dilation's shifted copies
    of the whole grid (on a CPU those cost 100 times more than this: measured 0.63 against 0.006 ms
    on 200 x 200). The offsets are taken as rows of contiguous columns, ``dc`` in
    ``[lo(dr), hi(dr)]`` for each ``dr``; a set of any other form goes through the dilation.
    A cell ``rc`` outside the grid gives an empty mask, as the dilation of its (empty) one-cell mask.
    """
    offsets = np.asarray(offsets, int).reshape(-1, 2)
    h, w = shape
    if offsets.size == 0:
        return jnp.zeros(shape, bool)
    r0, r1 = int(offsets[:, 0].min()), int(offsets[:, 0].max())
    lo = np.full(r1 - r0 + 1, 1, np.int32)
    hi = np.zeros(r1 - r0 + 1, np.int32)  # empty rows: lo > hi
    for dr in range(r0, r1 + 1):
        cols = np.sort(offsets[offsets[:, 0] == dr, 1])
        if cols.size and not np.array_equal(cols, np.arange(cols[0], cols[-1] + 1)):
            rows, cols_ = jnp.arange(h)[:, None], jnp.arange(w)[None, :]
            return dilate_offsets((rows == rc[0]) & (cols_ == rc[1]), offsets)
        if cols.size:
            lo[dr - r0], hi[dr - r0] = cols[0], cols[-1]
    rc = jnp.asarray(rc, jnp.int32)
    dr = jnp.arange(h, dtype=jnp.int32) - rc[0]
    inside = (dr >= r0) & (dr <= r1)
    k = jnp.clip(dr - r0, 0, r1 - r0)
    row_lo = jnp.where(inside, jnp.asarray(lo)[k], 1)[:, None]
    row_hi = jnp.where(inside, jnp.asarray(hi)[k], 0)[:, None]
    dc = jnp.arange(w, dtype=jnp.int32)[None, :] - rc[1]
    return (dc >= row_lo) & (dc <= row_hi) & in_bounds(rc, shape)


def disc_around(rc: jax.Array, radius_cells: float, shape: tuple[int, int]) -> jax.Array:
    """bool[H, W]: the cells whose centres lie within ``radius_cells`` of the cell ``rc``
    (``dilate`` of a one-cell mask, computed directly)."""
    return offsets_around(rc, disc_offsets(radius_cells), shape)


def footprint_around(rc: jax.Array, radius_cells: float, shape: tuple[int, int]) -> jax.Array:
    """bool[H, W]: the cells a robot of ``radius_cells`` centred on the cell ``rc`` touches
    (``dilate_footprint`` of a one-cell mask, computed directly)."""
    return offsets_around(rc, footprint_offsets(radius_cells), shape)


def dilate_box(mask: jax.Array, half_width: int = 1) -> jax.Array:
    """bool[H, W]: ``mask`` dilated by a ``(2 h + 1)`` square (3 x 3 for ``half_width=1``)."""
    k = 2 * half_width + 1
    out = jax.lax.reduce_window(
        mask.astype(jnp.int8), jnp.int8(0), jax.lax.max, (k, k), (1, 1), [(half_width, half_width)] * 2
    )
    return out > 0


def box_sum(values: jax.Array, kernel: np.ndarray) -> jax.Array:
    """float32[H, W]: ``values`` correlated with a small odd-sized ``kernel`` (zero padding)."""
    kh, kw = kernel.shape
    out = jax.lax.conv_general_dilated(
        values[None, None].astype(jnp.float32),
        jnp.asarray(kernel, jnp.float32)[None, None],
        window_strides=(1, 1),
        padding=[(kh // 2, kh // 2), (kw // 2, kw // 2)],
    )
    return out[0, 0]


def _propagate_runs(reached: jax.Array, passable: jax.Array, axis: int, reverse: bool) -> jax.Array:
    """Spread ``reached`` along ``axis`` through unbroken runs of passable cells, in one pass.

    The recurrence ``s_i = p_i & (v_i | s_{i-1})`` is linear in the boolean semiring, so it runs as
    an associative scan (log-depth) instead of a loop over cells.
    """

    def combine(left, right):
        a1, b1 = left
        a2, b2 = right
        return a1 & a2, (a2 & b1) | b2

    _, out = jax.lax.associative_scan(combine, (passable, passable & reached), axis=axis, reverse=reverse)
    return out


def flood_fill(passable: jax.Array, seeds: jax.Array, max_iters: int = 10_000) -> jax.Array:
    """bool[H, W]: the passable cells 8-connected to a seed, with no corner cutting.

    A diagonal step from a cell is allowed only when both orthogonal neighbours it passes are
    passable (the same move set as ``jaxplore.sim.planning``). Each iteration sweeps reachability along
    whole rows and columns at once and then takes one diagonal step, so it converges in about as
    many iterations as a path has turns, not as many as it has cells.

    Args:
        passable: bool[H, W].
        seeds: bool[H, W], where the fill starts (only passable seeds count).
        max_iters: static bound on the iterations.
    """
    passable = passable.astype(bool)
    start = seeds.astype(bool) & passable

    def sweep(reached):
        for axis in (0, 1):
            for reverse in (False, True):
                reached = _propagate_runs(reached, passable, axis, reverse)
        diag = jnp.zeros_like(reached)
        for dr in (-1, 1):
            for dc in (-1, 1):
                via = shift(passable, dr, 0) & shift(passable, 0, dc)
                diag = diag | (shift(reached, dr, dc) & via)
        return reached | (diag & passable)

    reached, _ = fixed_point(sweep, start, max_iters)
    return reached


def fixed_point(step: Callable[[_T], _T], init: _T, max_iters: int) -> tuple[_T, jax.Array]:
    """Apply ``step`` from ``init`` until a step changes nothing, or ``max_iters`` steps have run.

    A traceable ``lax.while_loop`` (jit- and vmap-able; under ``vmap`` the batch runs until its
    last element stops, and elements that stopped keep their value).

    Args:
        step: maps a pytree of arrays to one of the same structure, shapes and dtypes.
        init: the starting pytree (one without leaves converges after one step).
        max_iters: the cap on the number of steps (a Python int or an int32 scalar; ``<= 0`` runs
            none and returns ``init``).

    Returns:
        ``(x, n)``: the last iterate (a pytree like ``init``) and int32[] the number of steps run.
        Converged means the last step returned its input exactly, element for element in every
        leaf (``!=``, so a NaN never converges); then ``x = step(x)`` and ``n`` counts that last,
        unchanged step too. If ``n == max_iters`` the last step may still have changed ``x``.
    """

    def cond(carry):
        i, _, changed = carry
        return changed & (i < max_iters)

    def body(carry):
        i, x, _ = carry
        new = step(x)
        diffs = [jnp.any(a != b) for a, b in zip(jax.tree.leaves(new), jax.tree.leaves(x))]
        return i + 1, new, functools.reduce(jnp.logical_or, diffs, jnp.bool_(False))

    n, x, _ = jax.lax.while_loop(cond, body, (jnp.int32(0), init, jnp.bool_(True)))
    return x, n


def require_square_grid(grid, name: str = "grid") -> None:
    """Raise ``ValueError`` unless ``grid`` is a non-empty square 2-D array (call outside jit)."""
    shape = np.shape(grid)
    if len(shape) != 2:
        raise ValueError(f"{name} must be 2-D [H, W], got shape {shape}")
    if shape[0] == 0 or shape[1] == 0:
        raise ValueError(f"{name} is empty (shape {shape})")
    if shape[0] != shape[1]:
        raise ValueError(f"{name} must be square, got shape {shape}")


def require_positive_resolution(resolution) -> None:
    """Raise ``ValueError`` unless the resolution is a finite number > 0."""
    try:
        value = float(resolution)
    except (TypeError, ValueError):
        raise ValueError(f"resolution must be a number in metres per cell, got {resolution!r}") from None
    if not np.isfinite(value) or value <= 0:
        raise ValueError(f"resolution must be > 0 metres per cell, got {resolution!r}")
