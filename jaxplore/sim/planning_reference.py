"""The planner's scipy reference: the same 8-connected grid graph, solved by Dijkstra.

``planning.distance_field`` is tested and benchmarked against this: a straight step costs 1 cell, a
diagonal step sqrt(2) cells, and a diagonal step needs both orthogonal cells it passes between to be
passable (no corner cutting). Numpy and scipy only.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

SQRT2 = math.sqrt(2.0)


def grid_graph(passable: np.ndarray) -> csr_matrix:
    """The undirected graph over the cells of ``passable`` (bool[H, W]); node = row * W + col."""
    passable = np.asarray(passable, bool)
    h, w = passable.shape
    index = np.arange(h * w).reshape(h, w)
    rows, cols, weights = [], [], []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        r0, r1 = max(0, -dr), h - max(0, dr)
        c0, c1 = max(0, -dc), w - max(0, dc)
        ok = passable[r0:r1, c0:c1] & passable[r0 + dr : r1 + dr, c0 + dc : c1 + dc]
        if dr and dc:
            ok &= passable[r0 + dr : r1 + dr, c0:c1] & passable[r0:r1, c0 + dc : c1 + dc]
        i = index[r0:r1, c0:c1][ok]
        j = index[r0 + dr : r1 + dr, c0 + dc : c1 + dc][ok]
        rows += [i, j]
        cols += [j, i]
        weights += [np.full(i.size, SQRT2 if dr and dc else 1.0)] * 2
    return csr_matrix(
        (np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))), shape=(h * w, h * w)
    )


def dijkstra_field(passable: np.ndarray, start) -> np.ndarray:
    """float64[H, W]: geodesic distance in cells from ``start = (row, col)``; inf where unreachable."""
    passable = np.asarray(passable, bool)
    h, w = passable.shape
    if not passable[start[0], start[1]]:
        return np.full((h, w), np.inf)
    return dijkstra(grid_graph(passable), directed=False, indices=int(start[0]) * w + int(start[1])).reshape(
        h, w
    )
