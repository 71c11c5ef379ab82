"""Plain numpy / scipy references for the robot-body rule (no jaxplore code).

Coordinates are continuous grid units: cell ``(r, c)`` is the square ``[r, r + 1] x [c, c + 1]``
and its centre is ``(r + 1/2, c + 1/2)``. A robot of radius ``R`` cells centred at ``p`` collides
with an obstacle cell when the distance from ``p`` to that square is at most ``R``.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from scipy import ndimage


def clearance(occupied: np.ndarray, points_rc: np.ndarray) -> np.ndarray:
    """float64[N]: exact distance (cells) from each continuous point ``float[N, 2]`` to the nearest
    occupied square; cells outside the grid count as occupied. Brute force over obstacle cells."""
    h, w = occupied.shape
    padded = np.pad(occupied, 1, constant_values=True)
    rows, cols = np.nonzero(padded)
    lo_r, lo_c = rows - 1.0, cols - 1.0  # square [lo, lo + 1] in the unpadded frame
    p = np.asarray(points_rc, np.float64).reshape(-1, 2)
    gap_r = np.maximum(np.maximum(lo_r[None] - p[:, :1], p[:, :1] - (lo_r[None] + 1.0)), 0.0)
    gap_c = np.maximum(np.maximum(lo_c[None] - p[:, 1:], p[:, 1:] - (lo_c[None] + 1.0)), 0.0)
    return np.sqrt(gap_r**2 + gap_c**2).min(axis=1)


def centre_clearance(occupied: np.ndarray) -> np.ndarray:
    """float64[H, W]: ``clearance`` of every cell centre."""
    h, w = occupied.shape
    rr, cc = np.meshgrid(np.arange(h) + 0.5, np.arange(w) + 0.5, indexing="ij")
    return clearance(occupied, np.stack([rr.ravel(), cc.ravel()], -1)).reshape(h, w)


def centre_clearance_edt(occupied: np.ndarray, supersample: int = 9) -> tuple[np.ndarray, float]:
    """(float64[H, W], tolerance): a scipy distance-transform estimate of ``centre_clearance``.

    Every cell becomes ``supersample x supersample`` sub-cells (odd, so a cell centre is a sub-cell
    centre); the Euclidean distance transform gives the distance from each centre to the nearest
    occupied sub-cell centre. Those lie inside the obstacle squares, at most half a sub-cell
    diagonal from their edges, so the estimate is never below the exact clearance and at most
    ``tolerance = sqrt(2) / (2 supersample)`` cells above it.
    """
    s = int(supersample)
    fine = np.kron(np.pad(occupied, 1, constant_values=True), np.ones((s, s), bool))
    dist = ndimage.distance_transform_edt(~fine) / s
    centres = dist[s + s // 2 :: s, s + s // 2 :: s][: occupied.shape[0], : occupied.shape[1]]
    return centres, np.sqrt(2.0) / (2 * s)


def valid_centres(occupied: np.ndarray, radius_cells: float) -> np.ndarray:
    """bool[H, W]: free cells whose body (radius in cells) touches no occupied square."""
    return (~occupied) & (centre_clearance(occupied) > radius_cells + 1e-9)


def reachable(passable: np.ndarray, start_rc) -> np.ndarray:
    """bool[H, W]: cells reached from ``start_rc`` by 8-connected moves without corner cutting (BFS)."""
    h, w = passable.shape
    seen = np.zeros_like(passable, bool)
    if not passable[tuple(start_rc)]:
        return seen
    seen[tuple(start_rc)] = True
    queue = deque([tuple(start_rc)])
    while queue:
        r, c = queue.popleft()
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                nr, nc = r + dr, c + dc
                if (
                    not (dr or dc)
                    or not (0 <= nr < h and 0 <= nc < w)
                    or seen[nr, nc]
                    or not passable[nr, nc]
                ):
                    continue
                if dr and dc and not (passable[r + dr, c] and passable[r, c + dc]):
                    continue
                seen[nr, nc] = True
                queue.append((nr, nc))
    return seen


def footprint_structure(radius_cells: float) -> np.ndarray:
    """bool[2k+1, 2k+1]: the cells (as squares) that a disc of ``radius_cells`` around the middle
    cell's centre touches; for ``scipy.ndimage`` erosion and dilation."""
    k = int(np.ceil(radius_cells)) + 1
    d = np.arange(-k, k + 1)
    gap = np.maximum(np.abs(d) - 0.5, 0.0)
    return gap[:, None] ** 2 + gap[None, :] ** 2 <= radius_cells**2 + 1e-9
