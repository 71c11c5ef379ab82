"""Calibrate the simulated laser to a real log: fit the sensor parameters, report held-back residuals.

    python eval/calibrate.py LOG --out DIR [--resolution 0.05] [--range-max 15] [--steps 150] ...

Reads a log with good poses (e.g. ``../shared/data/lidar/intel-corrected.log.gz``), holds back
every ``--held-every``-th scan, builds the map from the others with the bridge mapper, fits the
sensor parameters by Adam on the soft laser's scan likelihood (``jaxplore.soft.calibration``) and
writes, under ``DIR``:

* ``<log>_sensor.json``: the fitted parameters (load them with
  ``jaxplore.soft.calibration.load_sensor_config(path, base=SensorConfig(...))``), the nominal sensor,
  the settings and the residual table;
* ``<log>_residuals.md``: the residual table (median absolute error etc., fit and held-back scans,
  before and after);
* ``<log>_scan.png``: a held-back scan, real vs simulated before and after, and the residuals.

Notes on reading the numbers are in ``jaxplore/soft/calibration.py`` (the fitted bias of a self-built
map is mostly the map's discretisation, about one cell).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
from pathlib import Path

import numpy as np

from jaxplore.soft import calibration
from jaxplore.soft.soft_lidar import SensorParams, base_beam_angles, expected_ranges

# eval/harness.py, the set-up every eval script shares, loaded from beside this file (its docstring: why).
_spec = importlib.util.spec_from_file_location("harness", Path(__file__).with_name("harness.py"))
harness = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(harness)


def residual_table(rows: dict[str, dict[str, float]]) -> str:
    lines = [
        "| scans | params | median abs error (m) | mean error, "
        "inliers (m) | RMS, inliers (m) | share > 0.5 m | returns |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for key, s in rows.items():
        scans, params = key.split("/")
        lines.append(
            f"| {scans} | {params} | {s['median_abs_m']:.4f} | {s['mean_m']:+.4f} | {s['rms_inlier_m']:.4f} "
            f"| {100 * s['outlier_share']:.1f} % | {s['returns']} |"
        )
    return "\n".join(lines)


def _map_panel(ax, data: calibration.CalibrationData, i: int, sims: dict, before, after, ok) -> None:
    """The map around held-back scan ``i``, its real endpoints and the simulated ones."""
    held, sensor = data.held, data.sensor
    pose, measured = held.poses[i], held.ranges[i]
    ox, oy = data.origin_xy
    h, w = data.prob.shape
    ax.imshow(
        data.prob,
        origin="lower",
        cmap="gray_r",
        vmin=0,
        vmax=1,
        extent=(ox, ox + w * data.resolution, oy, oy + h * data.resolution),
    )
    x, y = pose[0] + ox, pose[1] + oy

    def endpoints(ranges, params):
        a = pose[2] + float(params.angle_offset_rad) + base_beam_angles(sensor)
        c, s = np.cos(pose[2]), np.sin(pose[2])
        sx = x + c * float(params.mount_x_m) - s * float(params.mount_y_m)
        sy = y + s * float(params.mount_x_m) + c * float(params.mount_y_m)
        return sx + ranges * np.cos(a), sy + ranges * np.sin(a)

    ax.plot(*endpoints(np.where(ok, measured, np.nan), before), "k.", ms=4, label="real (nominal geometry)")
    for name, style in (("before", "rx"), ("after", "b+")):
        params = before if name == "before" else after
        ax.plot(*endpoints(np.where(ok, sims[name], np.nan), params), style, ms=4, label=f"simulated, {name}")
    ax.plot([x], [y], "go", ms=6)
    reach = min(sensor.range_max_m, float(np.nanmax(np.where(ok, measured, np.nan))) + 0.5)
    ax.set_xlim(x - reach, x + reach)
    ax.set_ylim(y - reach, y + reach)
    ax.set_aspect("equal")
    ax.set_title(f"held-back scan {int(held.index[i])}: map and endpoints")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="lower left", fontsize=8)


def _ranges_panel(ax, data: calibration.CalibrationData, i: int, sims: dict, ok) -> None:
    """Held-back scan ``i``'s ranges against the beam angle, real and simulated."""
    sensor = data.sensor
    deg = np.degrees(base_beam_angles(sensor) + sensor.angle_offset_rad)
    ax.plot(deg, np.where(ok, data.held.ranges[i], np.nan), "k-", lw=1.2, label="real")
    ax.plot(deg, np.where(ok, sims["before"], np.nan), "r-", lw=0.8, label="simulated, before")
    ax.plot(deg, np.where(ok, sims["after"], np.nan), "b--", lw=0.8, label="simulated, after")
    ax.set_xlabel("beam angle in the sensor frame (deg)")
    ax.set_ylabel("range (m)")
    ax.set_title("ranges, real vs simulated")
    ax.legend(fontsize=8)


def _residuals_panel(ax, res_before: np.ndarray, res_after: np.ndarray) -> None:
    """Histograms of the held-back residuals before and after the fit."""
    bins = np.linspace(-0.3, 0.3, 61)
    for r, name, colour in ((res_before, "before", "r"), (res_after, "after", "b")):
        v = r[np.isfinite(r)]
        ax.hist(
            np.clip(v, bins[0], bins[-1]),
            bins=bins,
            histtype="step",
            color=colour,
            label=f"{name}: median |r| {np.median(np.abs(v)):.3f} m",
        )
    ax.set_xlabel("measured - expected range (m), held-back scans")
    ax.set_ylabel("returns")
    ax.set_title("held-back residuals")
    ax.legend(fontsize=8)


def scan_figure(
    path: Path,
    data: calibration.CalibrationData,
    before: SensorParams,
    after: SensorParams,
    res_before: np.ndarray,
    res_after: np.ndarray,
) -> None:
    """The held-back scan with the most valid returns, real vs simulated before and after, and the
    held-back residuals: three panels in one PNG at ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    i = int(np.argmax(np.isfinite(res_after).sum(axis=1)))
    pose, measured = data.held.poses[i], data.held.ranges[i]
    sims = {
        name: np.asarray(expected_ranges(data.prob, pose, data.sensor, data.resolution, p))
        for name, p in (("before", before), ("after", after))
    }
    ok = np.isfinite(measured) & (measured <= data.sensor.range_max_m)
    fig, axes = plt.subplots(1, 3, figsize=(17, 5.6), gridspec_kw={"width_ratios": [1.2, 1.4, 1.0]})
    _map_panel(axes[0], data, i, sims, before, after, ok)
    _ranges_panel(axes[1], data, i, sims, ok)
    _residuals_panel(axes[2], res_before, res_after)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def parse_args(argv=None):
    """(the parser, the parsed options)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("log", type=Path, help="log with good poses (CARMEN, Mines, ROS bag)")
    ap.add_argument("--out", type=Path, required=True, help="output folder")
    ap.add_argument("--resolution", type=float, default=0.05, help="map cell size, m (default 0.05)")
    ap.add_argument("--range-max", type=float, default=15.0, help="model range limit, m (default 15)")
    ap.add_argument("--steps", type=int, default=150, help="Adam steps (default 150)")
    ap.add_argument("--lr", type=float, default=3e-3, help="learning rate (default 3e-3)")
    ap.add_argument("--held-every", type=int, default=10, help="hold back every N-th scan (default 10)")
    ap.add_argument("--fit-every", type=int, default=10, help="fit on every N-th map scan (default 10)")
    ap.add_argument("--fit-scans", type=int, default=40, help="at most this many fit scans (default 40)")
    ap.add_argument("--held-scans", type=int, default=100, help="score at most this many held-back scans")
    ap.add_argument("--decimation", type=int, default=1, help="use every N-th beam (default 1)")
    ap.add_argument("--max-records", type=int, default=None, help="read at most this many scans of the log")
    ap.add_argument(
        "--fields",
        default=",".join(calibration.FIT_FIELDS),
        help=f"parameters to fit, comma-separated (default all: {','.join(calibration.FIT_FIELDS)})",
    )
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    if not args.log.exists():
        ap.error(f"log {args.log} does not exist")
    return ap, args


def fit_with_progress(data: calibration.CalibrationData, fields, args) -> calibration.FitResult:
    """``calibration.fit`` with a tqdm bar (unless ``--no-progress``)."""
    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=args.steps, desc="fitting", unit="step")

    def progress(step, loss):
        if bar is not None:
            bar.update(1)
            bar.set_postfix(loss=f"{loss:.4f}")

    try:
        return calibration.fit(
            data, fields=fields, steps=args.steps, learning_rate=args.lr, progress=progress
        )
    finally:
        if bar is not None:
            bar.close()


def residual_rows(data: calibration.CalibrationData, result) -> tuple[dict, dict]:
    """(summary rows ``"<scans>/<params>"``, raw residuals by ``(scans, params)``) for the fit and the
    held-back scans, before and after."""
    rows, raw = {}, {}
    for scans_name, scans in (("fit", data.fit), ("held-back", data.held)):
        for params_name, params in (("before", result.initial), ("after", result.params)):
            r = calibration.residuals(data.prob, scans, params, data.sensor, data.resolution)
            raw[(scans_name, params_name)] = r
            rows[f"{scans_name}/{params_name}"] = calibration.residual_summary(r)
    return rows, raw


def main(argv=None) -> int:
    ap, args = parse_args(argv)
    fields = tuple(f.strip() for f in args.fields.split(",") if f.strip())

    clock = harness.Clock()
    try:
        data = calibration.prepare_log(
            args.log,
            resolution_m=args.resolution,
            range_max_m=args.range_max,
            held_every=args.held_every,
            fit_every=args.fit_every,
            max_fit_scans=args.fit_scans,
            max_held_scans=args.held_scans,
            max_records=args.max_records,
            decimation=args.decimation,
        )
    except ValueError as err:
        ap.error(str(err))
    print(
        f"{args.log.name}: map {data.prob.shape[1]} x {data.prob.shape[0]} cells at {data.resolution} m, "
        f"{len(data.fit)} fit scans, {len(data.held)} held-back scans, {data.sensor.num_beams} beams "
        f"({clock.wall:.1f} s)"
    )
    clock = harness.Clock()
    try:
        result = fit_with_progress(data, fields, args)
    except ValueError as err:
        ap.error(str(err))
    fit_s = clock.wall
    rows, raw = residual_rows(data, result)
    table = residual_table(rows)

    args.out.mkdir(parents=True, exist_ok=True)
    stem = args.log.name.split(".")[0]
    json_path = calibration.save_params(
        args.out / f"{stem}_sensor.json",
        result.params,
        data.sensor,
        source=str(args.log),
        settings=harness.args_dict(args, drop=("no_progress",)),
        fitted_fields=list(result.fields),
        initial=result.initial.as_dict(),
        residuals=rows,
        loss_first_last=[float(result.loss[0]), float(result.loss[-1])],
        fit_seconds=fit_s,
        note=(
            "range_bias_m on a map built from the same log is mostly the map's discretisation "
            f"(about one {data.resolution} m cell); noise_std_m is the spread of all residuals"
        ),
    )
    md_path = args.out / f"{stem}_residuals.md"
    md_path.write_text(
        f"# Calibration of {args.log.name}\n\n{table}\n\nFitted: "
        + ", ".join(f"{k} = {v:.5g}" for k, v in result.params.as_dict().items())
        + "\n"
    )
    fig_path = args.out / f"{stem}_scan.png"
    scan_figure(
        fig_path,
        data,
        result.initial,
        result.params,
        raw[("held-back", "before")],
        raw[("held-back", "after")],
    )

    print(table)
    print("fitted:", json.dumps({k: round(v, 6) for k, v in result.params.as_dict().items()}))
    print(f"fit {fit_s:.1f} s ({args.steps} steps); wrote {json_path}, {md_path} and {fig_path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
