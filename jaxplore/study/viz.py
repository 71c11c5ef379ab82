"""Pictures of worlds and beliefs with matplotlib (no display needed; safe under the Agg backend).

Every plot draws the grid with ``origin="lower"`` and a metric extent ``[0, W * res] x [0, H *
res]``, so a pose ``(x, y)`` in metres lands on its cell (docs/design.md#conventions). Figures are made with
``matplotlib.figure.Figure`` (not pyplot), so nothing here touches the interactive backend.

Colours: ground truth occupied black, free white (unreachable pockets), the explorable free area
light green; belief unknown gray, free white, occupied black; frontier cells orange,
candidates blue (invalid slots hollow), the robot a red arrow, the path red; a driven route
(``plot_route``) is a blue line with its stops as white-edged dots.

Only lower layers are imported (grid, worlds); poses, paths and candidates are plain arrays.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from jaxplore.sim import grid
from jaxplore.sim.worlds.world import World

_FREE = (1.0, 1.0, 1.0)
_OCCUPIED = (0.08, 0.08, 0.08)
_UNKNOWN = (0.62, 0.62, 0.62)
_EXPLORABLE = (0.84, 0.94, 0.84)
_FRONTIER = (1.0, 0.55, 0.0)


def _extent(shape, resolution: float) -> list[float]:
    grid.require_positive_resolution(resolution)
    return [0.0, shape[1] * resolution, 0.0, shape[0] * resolution]


def _show(ax, rgb: np.ndarray, resolution: float):
    ax.imshow(rgb, origin="lower", extent=_extent(rgb.shape, resolution), interpolation="nearest")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal")


def world_image(occupied, explorable=None) -> np.ndarray:
    """float[H, W, 3] RGB of a ground truth (and its explorable area, when given)."""
    occupied = np.asarray(occupied, bool)
    if occupied.ndim != 2:
        raise ValueError(f"occupied must be bool[H, W], got shape {occupied.shape}")
    rgb = np.empty(occupied.shape + (3,), np.float32)
    rgb[...] = _FREE
    if explorable is not None:
        explorable = np.asarray(explorable, bool)
        rgb[explorable & ~occupied] = _EXPLORABLE
    rgb[occupied] = _OCCUPIED
    return rgb


def belief_image(belief) -> np.ndarray:
    """float[H, W, 3] RGB of an int8 belief (-1 unknown, 0 free, 100 occupied)."""
    belief = np.asarray(belief)
    if belief.ndim != 2:
        raise ValueError(f"belief must be int8[H, W], got shape {belief.shape}")
    rgb = np.empty(belief.shape + (3,), np.float32)
    rgb[...] = _UNKNOWN
    rgb[belief == grid.FREE] = _FREE
    rgb[belief == grid.OCCUPIED] = _OCCUPIED
    return rgb


def plot_pose(ax, pose, length_m: float = 0.8, color="red", label: str | None = None):
    """Draw a pose ``(x, y, yaw)`` (metres, radians) as a dot with a heading arrow."""
    pose = np.asarray(pose, np.float64).reshape(-1)
    if pose.shape[0] < 2:
        raise ValueError(f"pose must be (x, y[, yaw]), got {pose!r}")
    ax.plot(pose[0], pose[1], "o", color=color, markersize=5, label=label, zorder=5)
    if pose.shape[0] >= 3:
        ax.annotate(
            "",
            xy=(pose[0] + length_m * np.cos(pose[2]), pose[1] + length_m * np.sin(pose[2])),
            xytext=(pose[0], pose[1]),
            arrowprops=dict(arrowstyle="->", color=color, lw=1.5),
            zorder=5,
        )


def plot_path(ax, path, color="red", label: str | None = "path"):
    """Draw a path ``float[N, 2]`` of ``(x, y)`` metres (``float[N, 3]`` poses work too)."""
    path = np.asarray(path, np.float64)
    if path.ndim != 2 or path.shape[1] < 2:
        raise ValueError(f"path must be float[N, 2] (x, y) metres, got shape {path.shape}")
    if len(path):
        ax.plot(path[:, 0], path[:, 1], "-", color=color, lw=1.2, label=label, zorder=4)


def plot_route(
    ax,
    route,
    stops=None,
    color="tab:blue",
    label: str | None = "driven path",
    stop_label: str | None = "stops",
):
    """Draw the path a robot drove, ``float[P, 2]`` (x, y) metres, with its stops marked on it.

    Args:
        route: float[P, 2] (x, y) metres (``episodes.driven_route``); when None or empty, the stops
            are joined by straight lines instead (a log without driven paths).
        stops: float[N, 2 or 3] where each decision ended (poses work too), drawn as white-edged dots.
    Returns:
        The line artist (``matplotlib.lines.Line2D``), for animations to update.
    """
    route = np.zeros((0, 2)) if route is None else np.asarray(route, np.float64)
    if route.ndim != 2 or route.shape[1] != 2:
        raise ValueError(f"route must be float[P, 2] (x, y) metres, got shape {route.shape}")
    stops = np.zeros((0, 2)) if stops is None else np.asarray(stops, np.float64)
    if stops.ndim != 2 or stops.shape[1] < 2:
        raise ValueError(f"stops must be float[N, 2] (x, y) metres, got shape {stops.shape}")
    line_xy = route if len(route) else stops[:, :2]
    (line,) = ax.plot(line_xy[:, 0], line_xy[:, 1], "-", color=color, lw=1.2, label=label, zorder=4)
    if len(stops):
        ax.plot(
            stops[:, 0],
            stops[:, 1],
            "o",
            color=color,
            mec="white",
            mew=0.6,
            ms=3.5,
            label=stop_label,
            zorder=5,
        )
    return line


def plot_candidates(ax, candidates, valid=None, color="tab:blue", label: str | None = "candidates"):
    """Draw candidate frontier locations ``float[K, 2]`` (x, y) metres; invalid slots hollow."""
    candidates = np.asarray(candidates, np.float64)
    if candidates.ndim != 2 or candidates.shape[1] != 2:
        raise ValueError(f"candidates must be float[K, 2] (x, y) metres, got shape {candidates.shape}")
    valid = np.ones(len(candidates), bool) if valid is None else np.asarray(valid, bool)
    ax.scatter(candidates[valid, 0], candidates[valid, 1], s=28, c=color, marker="o", label=label, zorder=6)
    if (~valid).any():
        ax.scatter(
            candidates[~valid, 0], candidates[~valid, 1], s=28, facecolors="none", edgecolors=color, zorder=6
        )


def plot_world(
    ax, world, resolution: float, *, show_explorable: bool = True, show_start: bool = True, title=None
):
    """Draw a ground truth: a ``World`` (with its explorable area and start) or a bool[H, W] grid.

    Args:
        ax: a matplotlib axes.
        world: ``World`` (unbatched) or bool[H, W] occupancy.
        resolution: metres per cell.
    """
    if isinstance(world, World):
        occupied, explorable, start = world.occupied, world.explorable, world.start
    else:
        occupied, explorable, start = world, None, None
    _show(ax, world_image(occupied, explorable if show_explorable else None), resolution)
    if show_start and start is not None:
        plot_pose(ax, start, label="start")
    if title:
        ax.set_title(title)


def plot_belief(
    ax,
    belief,
    resolution: float,
    pose=None,
    path=None,
    candidates=None,
    *,
    valid=None,
    frontier=None,
    title=None,
):
    """Draw a belief grid with the robot, its path, frontier cells and candidates.

    Args:
        ax: a matplotlib axes.
        belief: int8[H, W] (-1 unknown, 0 free, 100 occupied).
        resolution: metres per cell.
        pose: ``(x, y, yaw)`` of the robot, metres / radians.
        path: float[N, 2] ``(x, y)`` metres.
        candidates: float[K, 2] ``(x, y)`` metres; ``valid`` bool[K] marks the real ones.
        frontier: bool[H, W] frontier cells, drawn over the belief.
    """
    rgb = belief_image(belief)
    if frontier is not None:
        rgb[np.asarray(frontier, bool)] = _FRONTIER
    _show(ax, rgb, resolution)
    if path is not None:
        plot_path(ax, path)
    if candidates is not None:
        plot_candidates(ax, candidates, valid)
    if pose is not None:
        plot_pose(ax, pose, label="robot")
    if title:
        ax.set_title(title)


def compare_figure(
    world,
    belief,
    resolution: float,
    pose=None,
    path=None,
    candidates=None,
    *,
    valid=None,
    frontier=None,
    coverage: float | None = None,
    figsize=(12.0, 6.0),
) -> Figure:
    """A two-panel figure: ground truth (left) and the robot's belief (right)."""
    fig = Figure(figsize=figsize, layout="constrained")
    left, right = fig.subplots(1, 2, sharex=True, sharey=True)
    plot_world(left, world, resolution, title="ground truth")
    if path is not None:
        plot_path(left, path)
    title = "belief" if coverage is None else f"belief (coverage {100.0 * float(coverage):.1f} %)"
    plot_belief(
        right, belief, resolution, pose, path, candidates, valid=valid, frontier=frontier, title=title
    )
    return fig


def save_figure(fig: Figure, path) -> Path:
    """Write ``fig`` to ``path`` (folders made as needed) and return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=fig.dpi if fig.dpi >= 100 else 100)
    return path
