"""Plain numpy / scipy reference: is a frontier still observable from a reachable robot position?

Independent of jaxplore's planner, frontier and ray-casting code (only the belief codes are
shared). An exploration episode may end "no frontier left" only when this reference says no.

Coordinates are continuous grid units: cell ``(r, c)`` is the square ``[r, r + 1] x [c, c + 1]``
and its centre is ``(r + 1/2, c + 1/2)``.

- *Frontier cell*: a FREE cell with an UNKNOWN 4-neighbour (8-neighbour with ``neighbourhood=8``).
- *Robot centre*: a FREE cell such that a disc of the robot radius around its centre touches no
  OCCUPIED square of the belief (cells beyond the grid count as occupied).
- *Reachable*: the robot's own cell and the robot centres connected to it by 8-connected moves
  without corner cutting, by a breadth-first search. The robot's own cell counts as FREE whatever
  the belief says: the robot stands on it.
- *Observable*: some UNKNOWN neighbour ``u`` of a frontier cell can be seen from a reachable
  centre: a straight segment from that centre to a point inside ``u``, at most the sensor range
  long, whose every sample point, and the points a small margin either side of it, lie in cells
  that are not truly occupied (a real beam is stopped by real walls, known or not) and not
  OCCUPIED in the belief. The margin makes the reference conservative: a ray that only grazes a
  corner does not count. A sector scanner's field of view does not restrict it: a robot standing
  at a reachable centre can face any way.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from jaxplore.sim.grid import FREE, OCCUPIED, UNKNOWN

RAY_STEP = 0.05
"""Distance between sample points along a line of sight, cells."""
RAY_MARGIN = 0.05
"""The line of sight must also be clear this far (cells) either side of it."""
TARGET_POINTS = (0.25, 0.5, 0.75)
"""A line of sight may end at any of these 3 x 3 points inside the unknown cell (fractions of a cell)."""


@dataclass
class Observability:
    """What ``observable_frontier`` found."""

    observable: bool  # some frontier's unknown neighbour can be seen from a reachable centre
    reachable: np.ndarray  # bool[H, W]: reachable robot centres
    frontier: np.ndarray  # bool[H, W]: frontier cells
    witness: tuple | None  # ((row, col) of the robot centre, (row, col) of the unknown cell) when observable


def frontier_cells(belief: np.ndarray, neighbourhood: int = 4) -> np.ndarray:
    """bool[H, W]: FREE cells with an UNKNOWN neighbour (4 edge neighbours, or all 8)."""
    unknown = np.pad(belief == UNKNOWN, 1, constant_values=False)
    h, w = belief.shape
    near = np.zeros((h, w), bool)
    for dr, dc in _neighbour_offsets(neighbourhood):
        near |= unknown[1 + dr : 1 + dr + h, 1 + dc : 1 + dc + w]
    return (belief == FREE) & near


def _neighbour_offsets(neighbourhood: int) -> list[tuple[int, int]]:
    if neighbourhood == 4:
        return [(-1, 0), (1, 0), (0, -1), (0, 1)]
    if neighbourhood == 8:
        return [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if dr or dc]
    raise ValueError(f"neighbourhood must be 4 or 8, got {neighbourhood}")


def robot_centres(belief: np.ndarray, radius_cells: float) -> np.ndarray:
    """bool[H, W]: FREE cells where a disc of ``radius_cells`` around the centre touches no OCCUPIED square.

    The distance from a centre to a square is found by clamping the centre into the square; the
    disc touches the square when that distance is at most the radius.
    """
    h, w = belief.shape
    k = int(np.ceil(radius_cells + 0.5))
    blocked_grid = np.pad(belief == OCCUPIED, k, constant_values=True)
    blocked = np.zeros((h, w), bool)
    for dr in range(-k, k + 1):
        for dc in range(-k, k + 1):
            # Centre (0.5, 0.5) against the square [dr, dr + 1] x [dc, dc + 1].
            gap_r = 0.5 - np.clip(0.5, dr, dr + 1)
            gap_c = 0.5 - np.clip(0.5, dc, dc + 1)
            if np.hypot(gap_r, gap_c) <= radius_cells + 1e-9:
                blocked |= blocked_grid[k + dr : k + dr + h, k + dc : k + dc + w]
    return (belief == FREE) & ~blocked


def reachable_centres(belief: np.ndarray, robot_rc, radius_cells: float) -> np.ndarray:
    """bool[H, W]: the robot's cell and the robot centres connected to it (8 moves, no corner cutting)."""
    h, w = belief.shape
    start = (int(robot_rc[0]), int(robot_rc[1]))
    if not (0 <= start[0] < h and 0 <= start[1] < w):
        raise ValueError(f"robot cell {start} lies outside the {h} x {w} grid")
    # The robot's own cell is free whatever the belief says: the robot stands on it.
    belief = belief.copy()
    belief[start] = FREE
    centres = robot_centres(belief, radius_cells)
    seen = np.zeros((h, w), bool)
    seen[start] = True
    queue = deque([start])
    while queue:
        r, c = queue.popleft()
        for dr, dc in _neighbour_offsets(8):
            nr, nc = r + dr, c + dc
            if not (0 <= nr < h and 0 <= nc < w) or seen[nr, nc] or not centres[nr, nc]:
                continue
            # A diagonal move passes between two cells; both must be open (no corner cutting).
            if dr and dc and not (centres[r + dr, c] and centres[r, c + dc]):
                continue
            seen[nr, nc] = True
            queue.append((nr, nc))
    return seen


def _sight_clear(blocked: np.ndarray, origins: np.ndarray, target: np.ndarray) -> np.ndarray:
    """bool[N]: whether the segment from each origin (float[N, 2], cell units) to ``target`` (float[2])
    stays clear of ``blocked`` cells, ``RAY_MARGIN`` either side included, up to the target's cell."""
    h, w = blocked.shape
    delta = target[None] - origins
    length = np.linalg.norm(delta, axis=1)
    n = int(np.ceil(length.max() / RAY_STEP)) + 1
    t = np.linspace(0.0, 1.0, n)
    points = origins[:, None, :] + t[None, :, None] * delta[:, None, :]  # [N, n, 2]
    normal = np.stack([-delta[:, 1], delta[:, 0]], axis=1) / np.maximum(length, 1e-12)[:, None]
    target_cell = np.floor(target).astype(int)
    clear = np.ones(origins.shape[0], bool)
    for side in (-RAY_MARGIN, 0.0, RAY_MARGIN):
        p = points + side * normal[:, None, :]
        cells = np.floor(p).astype(int)
        inside = (cells[..., 0] >= 0) & (cells[..., 0] < h) & (cells[..., 1] >= 0) & (cells[..., 1] < w)
        rows, cols = np.clip(cells[..., 0], 0, h - 1), np.clip(cells[..., 1], 0, w - 1)
        hit = np.where(inside, blocked[rows, cols], True)
        # Points inside the target cell are not in the way (the beam has reached it there).
        hit &= ~((cells[..., 0] == target_cell[0]) & (cells[..., 1] == target_cell[1]))
        clear &= ~np.any(hit, axis=1)
    return clear


def observable_frontier(
    belief: np.ndarray,
    occupied: np.ndarray,
    robot_rc,
    radius_cells: float,
    range_cells: float,
    neighbourhood: int = 4,
    chunk: int = 512,
) -> Observability:
    """Whether some frontier cell is still observable from a reachable robot position (module docstring).

    Args:
        belief: int8[H, W] with -1 unknown, 0 free, 100 occupied.
        occupied: bool[H, W], the true occupancy (what stops a real beam).
        robot_rc: the robot's cell ``(row, col)``.
        radius_cells: the robot radius in cells (``robot_radius_m / resolution_m``).
        range_cells: the sensor's maximum range in cells (``range_max_m / resolution_m``).
        neighbourhood: the frontier rule, 4 or 8.
        chunk: origins tested at once (memory only; the answer does not depend on it).
    """
    belief, occupied = np.asarray(belief), np.asarray(occupied, bool)
    if belief.shape != occupied.shape or belief.ndim != 2:
        raise ValueError(f"belief {belief.shape} and occupied {occupied.shape} must be the same 2-D shape")
    if not np.isin(belief, (UNKNOWN, FREE, OCCUPIED)).all():
        raise ValueError("belief holds values other than -1, 0 and 100")
    if radius_cells < 0 or range_cells <= 0:
        raise ValueError(f"need radius_cells >= 0 and range_cells > 0, got {radius_cells}, {range_cells}")
    reach = reachable_centres(belief, robot_rc, radius_cells)
    frontier = frontier_cells(belief, neighbourhood)
    targets = set()
    for r, c in np.argwhere(frontier):
        for dr, dc in _neighbour_offsets(neighbourhood):
            nr, nc = r + dr, c + dc
            if 0 <= nr < belief.shape[0] and 0 <= nc < belief.shape[1] and belief[nr, nc] == UNKNOWN:
                targets.add((int(nr), int(nc)))
    blocked = occupied | (belief == OCCUPIED)
    centres_rc = np.argwhere(reach)
    origins = centres_rc + 0.5
    for cell in sorted(targets):
        for fr in TARGET_POINTS:
            for fc in TARGET_POINTS:
                target = np.array([cell[0] + fr, cell[1] + fc])
                near = np.linalg.norm(origins - target, axis=1) <= range_cells
                order = np.flatnonzero(near)[np.argsort(np.linalg.norm(origins[near] - target, axis=1))]
                for lo in range(0, order.size, chunk):
                    idx = order[lo : lo + chunk]
                    clear = _sight_clear(blocked, origins[idx], target)
                    if clear.any():
                        origin = tuple(int(v) for v in centres_rc[idx[np.argmax(clear)]])
                        return Observability(True, reach, frontier, (origin, cell))
    return Observability(False, reach, frontier, None)
