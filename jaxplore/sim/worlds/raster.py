"""Rasterising shapes into bool grids without loops over cells.

* Many axis-aligned rectangles at once: a rectangle is the outer product of a row interval and a
  column interval, so the union of ``K`` rectangles is ``(rows^T @ cols) > 0`` with ``rows: [K, H]``
  and ``cols: [K, W]`` indicator matrices: one small matrix product instead of ``K`` full-grid masks.
* Small shapes at arbitrary positions (clutter): each shape is evaluated on a static window of cells
  around its centre, and the cells inside are scattered into the grid.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def union_of_rects(rects: jax.Array, active: jax.Array, shape: tuple[int, int]) -> jax.Array:
    """bool[H, W]: the union of the active integer rectangles.

    Args:
        rects: int[K, 4] rows ``[r0, r1)`` and columns ``[c0, c1)`` as ``(r0, r1, c0, c1)``.
        active: bool[K]; inactive rectangles paint nothing.
        shape: static ``(H, W)``.
    """
    if rects.shape[0] == 0:
        return jnp.zeros(shape, bool)
    rows = jnp.arange(shape[0])
    cols = jnp.arange(shape[1])
    in_rows = (rows[None, :] >= rects[:, 0:1]) & (rows[None, :] < rects[:, 1:2]) & active[:, None]
    in_cols = (cols[None, :] >= rects[:, 2:3]) & (cols[None, :] < rects[:, 3:4])
    counts = jnp.matmul(in_rows.T.astype(jnp.float32), in_cols.astype(jnp.float32), precision="highest")
    return counts > 0.5


def window_offsets(half: int) -> np.ndarray:
    """int[(2 half + 1)^2, 2]: every ``(drow, dcol)`` of a square window."""
    d = np.arange(-half, half + 1)
    dr, dc = np.meshgrid(d, d, indexing="ij")
    return np.stack([dr.ravel(), dc.ravel()], axis=-1).astype(np.int32)


def stamp(
    inside_fn, centres: jax.Array, params: jax.Array, active: jax.Array, half: int, shape: tuple[int, int]
) -> jax.Array:
    """bool[H, W]: the union of small shapes, each evaluated on a window around its centre.

    Args:
        inside_fn: ``(rel: float[P, 2], params: float[D]) -> bool[P]``, whether the cell centres at
            ``rel = (drow, dcol)`` cells from the shape's centre lie inside the shape.
        centres: float[K, 2] shape centres ``(row, col)`` in continuous cell units.
        params: float[K, D] per-shape parameters for ``inside_fn``.
        active: bool[K].
        half: static window half-size in cells (must hold the largest shape).
        shape: static ``(H, W)``.
    """
    h, w = shape
    if centres.shape[0] == 0:
        return jnp.zeros(shape, bool)
    offsets = jnp.asarray(window_offsets(half))
    base = jnp.floor(centres).astype(jnp.int32)
    cells = base[:, None, :] + offsets[None, :, :]
    rel = cells.astype(jnp.float32) + 0.5 - centres[:, None, :]
    inside = jax.vmap(inside_fn)(rel, params) & active[:, None]
    inside = inside & (cells[..., 0] >= 0) & (cells[..., 0] < h) & (cells[..., 1] >= 0) & (cells[..., 1] < w)
    # Cells outside a shape go to an out-of-range index that the scatter drops; every written value
    # is True, so overlapping shapes give the same result whatever the write order.
    flat = jnp.where(inside, cells[..., 0] * w + cells[..., 1], h * w).reshape(-1)
    out = jnp.zeros(h * w, bool).at[flat].set(True, mode="drop")
    return out.reshape(shape)
