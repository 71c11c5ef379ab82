"""Replay a real laser log through the robot side: mapping, and a decision every N scans.

``replay(log, out_dir)`` streams ``read_log`` records into a ``LogOddsMap`` and, every
``decide_every`` integrated scans, asks an ``Explorer`` where it would send the robot. The robot in
the log drove its own way, so the goals are what jaxplore *would have* sent. Written to
``out_dir``: the final map (``map.png`` and ``map.yaml`` + ``map.pgm``), ``overlay.png`` (map,
trajectory, goals) and ``replay.json`` (decision latencies and counts, and every goal).

A log with scans only (no odometry or poses, like the CCNY bag) is mapped as if the sensor stood
still at the origin: that is all such a log can say.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from jaxplore.bridge.explorer import Explorer, ExplorerConfig
from jaxplore.bridge.logodds import LogOddsMap
from jaxplore.bridge.logs import read_log
from jaxplore.bridge.mapfile import atomic_write_bytes, save_png
from jaxplore.bridge.messages import BridgeWarning, Pose2D


@dataclass
class ReplayResult:
    scans: int
    integrated: int
    decisions: int
    goals: list  # (x, y) of every goal, map frame
    latencies_s: list
    trajectory: np.ndarray  # float[n, 3]
    paths: dict


def replay(
    log_path,
    out_dir,
    *,
    decide_every: int = 20,
    explorer: Optional[Explorer] = None,
    technique: str = "cost",
    policy_path: Optional[str] = None,
    resolution_m: float = 0.05,
    max_scans: Optional[int] = None,
    progress: Optional[Callable[[int], None]] = None,
) -> ReplayResult:
    """Map the log and decide every ``decide_every`` scans; write the outputs into ``out_dir``."""
    if decide_every < 1:
        raise ValueError(f"decide_every must be >= 1, got {decide_every}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if explorer is None:
        explorer = Explorer(ExplorerConfig(technique=technique, policy_path=policy_path))
    mapper = LogOddsMap(resolution_m=resolution_m)
    goals, latencies, trajectory = [], [], []
    scans = integrated = 0
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", BridgeWarning)
        for record in read_log(log_path):
            scans += 1
            pose = record.pose if record.pose is not None else Pose2D(0.0, 0.0, 0.0)
            if mapper.integrate(record.scan, pose, record.laser_offset, stamp=record.stamp):
                integrated += 1
                trajectory.append((pose.x, pose.y, pose.theta))
                if integrated % decide_every == 0:
                    grid, res, origin = mapper.to_occupancy_grid()
                    decision = explorer.decide(grid, res, origin, pose)
                    latencies.append(decision.decision_time_s)
                    if decision.goal is not None:
                        goals.append((decision.goal.x, decision.goal.y))
            if progress is not None:
                progress(1)
            if max_scans is not None and scans >= max_scans:
                break
    warning_counts: dict[str, int] = {}
    for w in caught:
        reason = str(w.message).split(":")[0][:80]
        warning_counts[reason] = warning_counts.get(reason, 0) + 1
    grid, res, origin = mapper.to_occupancy_grid()
    paths = {"png": out_dir / "map.png", "overlay": out_dir / "overlay.png", "json": out_dir / "replay.json"}
    save_png(paths["png"], grid)
    yaml_path, pgm_path = mapper.save_map_server(out_dir / "map.yaml")
    paths["yaml"], paths["pgm"] = Path(yaml_path), Path(pgm_path)
    trajectory = np.asarray(trajectory, np.float64).reshape(-1, 3)
    _plot_overlay(paths["overlay"], grid, res, origin, trajectory, goals)
    lat = np.asarray(latencies[1:] if len(latencies) > 1 else latencies, np.float64)  # the first one compiles
    summary = {
        "log": str(log_path),
        "scans": scans,
        "integrated": integrated,
        "decisions": len(latencies),
        "goals": [list(g) for g in goals],
        "decide_every": decide_every,
        "technique": explorer.config.technique,
        "map_shape": list(grid.shape),
        "resolution_m": res,
        "latency_s": {
            "first": latencies[0] if latencies else None,
            "median": float(np.median(lat)) if lat.size else None,
            "p90": float(np.percentile(lat, 90)) if lat.size else None,
            "all": latencies,
        },
        "warnings": warning_counts,
    }
    atomic_write_bytes(paths["json"], json.dumps(summary, indent=1).encode())
    return ReplayResult(scans, integrated, len(latencies), goals, latencies, trajectory, paths)


def _plot_overlay(path, grid, res, origin, trajectory, goals) -> None:
    from matplotlib.colors import ListedColormap
    from matplotlib.figure import Figure

    h, w = grid.shape
    extent = (origin[0], origin[0] + w * res, origin[1], origin[1] + h * res)
    codes = np.where(grid < 0, 0, np.where(grid >= 50, 2, 1))
    fig = Figure(figsize=(7, 7 * h / max(w, 1) + 0.5))
    ax = fig.subplots()
    ax.imshow(
        codes,
        origin="lower",
        extent=extent,
        cmap=ListedColormap(["#4a4a4a", "#e8e8e8", "#000000"]),
        vmin=0,
        vmax=2,
        interpolation="nearest",
    )
    if len(trajectory):
        ax.plot(trajectory[:, 0], trajectory[:, 1], "-", color="tab:blue", lw=1.0, label="trajectory")
    if goals:
        g = np.asarray(goals)
        ax.plot(g[:, 0], g[:, 1], "o", color="tab:red", ms=4, label="goals jaxplore would send")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
