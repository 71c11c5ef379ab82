"""Write a study's results to a folder: JSON, a Markdown table, and the paper's figures as PNG.

- ``results.json``: every per-episode number, the tables and the Friedman test;
- ``per_world.csv``: one row per technique and world with the numbers the tables summarise
  (small enough to commit beside a README table);
- ``table.md``: the statistics tables (Fig. 6 value and area-normalised objective) and a summary of
  coverage, distance and victims per technique;
- ``objective_bars.png``: mean normalised objective per technique with 95 % bootstrap CIs (Fig. 6);
- ``coverage_vs_distance.png``: coverage against distance in one world, all techniques (Fig. 7);
- ``distance_to_95.png``: box plot of the distance to 95 % coverage;
- ``victims_vs_distance.png``: mean fraction of victims found against distance.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from jaxplore.study import statistics


def _subplots(figsize, rows: int = 1, cols: int = 1, squeeze: bool = True):
    """A figure without pyplot (no global backend switch, so notebooks keep their inline plots)."""
    fig = Figure(figsize=figsize)
    return fig, fig.subplots(rows, cols, squeeze=squeeze)


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file, so a crash never leaves half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _finite_mean(values) -> float:
    values = np.asarray(values, np.float64)
    finite = values[np.isfinite(values)]
    return float(finite.mean()) if finite.size else float("inf")


def summary_rows(study) -> list[dict]:
    """Per technique: mean final coverage, distance, decisions, distance to 90/95/99 %, victims."""
    rows = []
    for name in study.techniques:
        eps = study.results[name]
        row = {
            "technique": name,
            "final_coverage": float(np.mean([e.final_coverage for e in eps])),
            "travelled_m": float(np.mean([e.travelled_m for e in eps])),
            "decisions": float(np.mean([e.n_steps for e in eps])),
            "victims_half_m": _finite_mean([e.victims_half_m for e in eps]),
            "victims_all_m": _finite_mean([e.victims_all_m for e in eps]),
            "wall_s_per_decision": float(
                np.sum([e.wall_s for e in eps]) / max(1, np.sum([e.n_steps for e in eps]))
            ),
        }
        for level in ("90", "95", "99"):
            values = [e.distance_to[level] for e in eps]
            row[f"to_{level}_m"] = _finite_mean(values)
            row[f"reached_{level}"] = int(np.sum(np.isfinite(values)))
        rows.append(row)
    return rows


def summary_markdown(rows: list[dict], n_worlds: int) -> str:
    lines = [
        "| technique | final coverage | distance (m) | decisions | to 90 % (m) | to 95 % (m) | to 99 % (m) | "
        "half victims (m) | all victims (m) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        reach = lambda lvl: f"{r[f'to_{lvl}_m']:.1f} ({r[f'reached_{lvl}']}/{n_worlds})"
        lines.append(
            f"| {r['technique']} | {100 * r['final_coverage']:.1f} % | {r['travelled_m']:.1f} | "
            f"{r['decisions']:.1f} | {reach('90')} | {reach('95')} | {reach('99')} | "
            f"{r['victims_half_m']:.1f} | {r['victims_all_m']:.1f} |"
        )
    lines.append("")
    lines.append(
        "Distances to a coverage level average the worlds where it was reached (count in brackets); "
        "victim distances average the worlds where they were found."
    )
    return "\n".join(lines) + "\n"


def study_markdown(study) -> str:
    n = len(study.worlds)
    parts = [
        f"# Comparison: {len(study.techniques)} techniques, {n} worlds, reference `{study.reference}`\n",
        "## Normalised objective (paper Fig. 6: objective / (D_h x the "
        "technique's total gain), D_h = reference distance)\n",
        statistics.comparison_markdown(study.table, study.friedman),
        "\n## Area-normalised objective (objective / (D_h x explorable cells))\n",
        statistics.comparison_markdown(study.area_table),
        "\n## Coverage, distance and victims\n",
        summary_markdown(summary_rows(study), n),
    ]
    return "\n".join(parts)


def plot_objective_bars(study, path: Path) -> None:
    rows = study.table
    names = [r["technique"] for r in rows]
    means = np.array([r["mean"] for r in rows])
    err = np.array([[r["mean"] - r["ci_low"] for r in rows], [r["ci_high"] - r["mean"] for r in rows]])
    fig, ax = _subplots((1.0 + 0.9 * len(names), 3.6))
    colours = ["tab:red" if r["reference"] else "tab:blue" for r in rows]
    ax.bar(range(len(names)), means, yerr=err, capsize=4, color=colours)
    ax.set_xticks(range(len(names)), names, rotation=30, ha="right")
    ax.set_ylabel("normalised objective")
    ax.set_title(f"Average normalised objective ({len(study.worlds)} worlds, 95 % CI)")
    for i, m in enumerate(means):
        ax.text(i, m, f"{m:.2f}", ha="center", va="bottom", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def plot_coverage_vs_distance(study, path: Path, world_index: int = 0) -> None:
    fig, ax = _subplots((6, 4))
    for name in study.techniques:
        ep = study.results[name][world_index]
        ax.plot(
            ep.cumulative_m,
            100 * np.asarray(ep.coverage),
            label=name,
            lw=2 if name == study.reference else 1.2,
        )
    ax.set_xlabel("distance travelled (m)")
    ax.set_ylabel("explored (%)")
    ax.set_title(f"Coverage vs distance, {study.worlds[world_index]}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def plot_distance_to_95(study, path: Path) -> None:
    data = []
    for name in study.techniques:
        values = np.array([e.distance_to["95"] for e in study.results[name]], np.float64)
        data.append(values[np.isfinite(values)])
    fig, ax = _subplots((1.0 + 0.9 * len(data), 3.6))
    ax.boxplot(data)
    ax.set_xticks(range(1, len(data) + 1), study.techniques, rotation=30, ha="right")
    ax.set_ylabel("distance to 95 % coverage (m)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def plot_victims(study, path: Path) -> None:
    fig, ax = _subplots((6, 4))
    max_d = max(max(e.cumulative_m[-1] for e in eps) for eps in study.results.values())
    grid = np.linspace(0.0, max(max_d, 1.0), 200)
    for name in study.techniques:
        curves = [
            np.interp(grid, e.cumulative_m, np.asarray(e.victims_found) / max(e.n_victims, 1))
            for e in study.results[name]
        ]
        ax.plot(grid, 100 * np.mean(curves, axis=0), label=name)
    ax.set_xlabel("distance travelled (m)")
    ax.set_ylabel("victims found (%)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


PER_WORLD_COLUMNS = (
    "technique",
    "world",
    "normalised_objective",
    "area_normalised_objective",
    "horizon_m",
    "final_coverage",
    "travelled_m",
    "n_steps",
    "distance_to_90_m",
    "distance_to_95_m",
    "victims_half_m",
    "victims_all_m",
)


def per_world_csv(study) -> str:
    """The per-world numbers behind every table of ``study``: one row per technique and world."""
    rows = [",".join(PER_WORLD_COLUMNS)]
    for name in study.techniques:
        for ep in study.results[name]:
            values = (
                name,
                ep.world,
                ep.normalised_objective,
                ep.area_normalised_objective,
                ep.horizon_m,
                ep.final_coverage,
                ep.travelled_m,
                ep.n_steps,
                ep.distance_to["90"],
                ep.distance_to["95"],
                ep.victims_half_m,
                ep.victims_all_m,
            )
            rows.append(",".join(f"{v:.6g}" if isinstance(v, float) else str(v) for v in values))
    return "\n".join(rows) + "\n"


def write_study(study, out_dir: Path) -> dict[str, Path]:
    """Write every output of ``study`` into ``out_dir``; returns name -> path."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {
        "json": out_dir / "results.json",
        "per_world": out_dir / "per_world.csv",
        "table": out_dir / "table.md",
        "bars": out_dir / "objective_bars.png",
        "coverage": out_dir / "coverage_vs_distance.png",
        "box": out_dir / "distance_to_95.png",
        "victims": out_dir / "victims_vs_distance.png",
    }
    atomic_write_text(paths["json"], json.dumps(study.to_dict(), indent=1))
    atomic_write_text(paths["per_world"], per_world_csv(study))
    atomic_write_text(paths["table"], study_markdown(study))
    plot_objective_bars(study, paths["bars"])
    plot_coverage_vs_distance(study, paths["coverage"])
    plot_distance_to_95(study, paths["box"])
    plot_victims(study, paths["victims"])
    return paths


BELIEF_COLOURS = ("#4a4a4a", "#e8e8e8", "#000000")
"""Unknown, free and occupied cells in the study figures (dark grey, light grey, black)."""


def belief_codes(belief) -> np.ndarray:
    """int[H, W] colour index of each belief cell into ``BELIEF_COLOURS``: 0 unknown, 1 free, 2 occupied."""
    belief = np.asarray(belief)
    return np.where(belief < 0, 0, np.where(belief >= 50, 2, 1))


def show_belief_codes(ax, codes, size_m: float):
    """Draw int[H, W] ``belief_codes`` on ``ax`` over the ``size_m`` x ``size_m`` world, cell-exact;
    returns the ``AxesImage`` (an animation updates it with ``set_data``)."""
    from matplotlib.colors import ListedColormap

    return ax.imshow(
        codes,
        origin="lower",
        cmap=ListedColormap(list(BELIEF_COLOURS)),
        vmin=0,
        vmax=2,
        extent=(0.0, size_m, 0.0, size_m),
        interpolation="nearest",
    )


def _draw_episode(ax, ep, size_m: float, resolution_m: float, title: str) -> None:
    """One kept episode on ``ax``: its final belief, the path the robot drove with its stops
    (``viz.plot_route``), the chosen frontiers (red dots) and the start (star)."""
    from jaxplore.study import viz

    show_belief_codes(ax, belief_codes(ep.example["belief"]), size_m)
    poses = ep.example["poses"]
    viz.plot_route(ax, ep.example.get("route"), poses[1:])
    goals = (ep.example["goals_rc"][:, ::-1] + 0.5) * resolution_m
    ax.plot(goals[:, 0], goals[:, 1], ".", color="tab:red", ms=3)
    ax.plot(poses[0, 0], poses[0, 1], "*", color="gold", ms=12, mec="k")
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def _panel_grid(n: int, cols_max: int = 3):
    cols = min(cols_max, n)
    rows = (n + cols - 1) // cols
    fig, axes = _subplots((4.2 * cols, 4.2 * rows), rows, cols, squeeze=False)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    return fig, list(axes.flat)[:n]


def plot_exploration(study, path: Path, cfg, world_index: int = 0) -> None:
    """The explored map and path of every technique that kept an example (paper Fig. 5 / Fig. 9 style).

    Black = occupied, light grey = free, dark grey = unknown; the blue line is the path the robot
    drove (the planned path cells of each drive, as far as it went), blue dots its stops, red dots
    the chosen frontiers, the star the start.
    """
    names = [n for n in study.techniques if study.results[n][world_index].example is not None]
    if not names:
        raise ValueError("no technique kept an example episode to draw (compare(..., keep_examples=1))")
    fig, axes = _panel_grid(len(names))
    for ax, name in zip(axes, names):
        ep = study.results[name][world_index]
        _draw_episode(
            ax,
            ep,
            cfg.size_m,
            cfg.resolution_m,
            f"{name}: {100 * ep.final_coverage:.1f} %, {ep.travelled_m:.0f} m",
        )
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def plot_size_examples(examples, path: Path, technique: str) -> None:
    """The paper's Fig. 5: one explored world of each size, ``examples`` = [(cfg, episode)] with
    the episode's example kept."""
    fig, axes = _panel_grid(len(examples), cols_max=4)
    for ax, (cfg, ep) in zip(axes, examples):
        title = (
            f"{cfg.size_m:.0f} x {cfg.size_m:.0f} m, {technique}: "
            f"{100 * ep.final_coverage:.1f} %, {ep.travelled_m:.0f} m"
        )
        _draw_episode(ax, ep, cfg.size_m, cfg.resolution_m, title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
