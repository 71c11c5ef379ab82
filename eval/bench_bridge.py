"""Benchmark of the robot bridge's mapper: milliseconds to integrate one scan on one CPU thread.

Target (issue 6): one 682-beam URG-04LX scan into a 0.05 m map in at most 5 ms median.

Workloads, each streamed scan by scan into a fresh ``LogOddsMap`` (0.05 m, growing):
  * ``mines``: the real URG-04LX log (682 beams, about half invalid) with its odometry;
  * ``hokuyo-worst``: 682 beams that all hit at 5.0-5.6 m (every beam traced at full length);
  * ``hokuyo-noreturn``: 682 beams with no return (each clears 5.6 m);
  * ``intel``: the Intel SICK log (180 beams, up to ~30 m).
Beside each, a plain numpy implementation of the same update (a Python loop over beams, numpy
inside each beam) on the same scans, in the same run; the two maps are compared cell by cell.

Threads are pinned to one (OMP/MKL/OpenBLAS env vars and, where possible, CPU affinity) before
numpy is imported. Prints a table and writes JSON (default ``results/bench_bridge.json``).

    python eval/bench_bridge.py [--data ../shared/data] [--out results/bench_bridge.json] [--repeats 3]
"""

from __future__ import annotations

import importlib.util
import math
import time
import warnings
from pathlib import Path

# eval/harness.py, the set-up every eval script shares, loaded from beside this file (its docstring: why).
_spec = importlib.util.spec_from_file_location("harness", Path(__file__).with_name("harness.py"))
harness = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(harness)
harness.limit_threads(xla=("--xla_cpu_multi_thread_eigen=false",))  # before numpy starts its thread pools

import numpy as np  # noqa: E402

from jaxplore.bridge import BridgeWarning, LaserScan, LogOddsMap, Pose2D, read_log  # noqa: E402

# ----------------------------------------------------------------------------- plain reference


def reference_integrate(m: LogOddsMap, scan: LaserScan, pose: Pose2D, offset: Pose2D) -> None:
    """The same update as ``LogOddsMap.integrate``, one beam at a time (the plain numpy baseline).

    Uses the mapper's own (already grown) grid and lattice so the two results are comparable.
    """
    cfg = m.config
    sensor = pose.compose(offset)
    sx, sy, ex, ey, is_hit = m._beams(scan, sensor)
    free_cells, hit_cells = set(), set()
    for b in range(ex.size):
        dx, dy = ex[b] - sx, ey[b] - sy
        n = int(math.floor(max(abs(dx), abs(dy)) + 1e-6)) + 1
        t = np.arange(n + 1) / n
        rows = np.floor(sy + t * dy).astype(np.int64)
        cols = np.floor(sx + t * dx).astype(np.int64)
        if is_hit[b]:
            hit_cells.add((int(math.floor(ey[b])), int(math.floor(ex[b]))))
            rows, cols = rows[:-1], cols[:-1]
        free_cells.update(zip(rows.tolist(), cols.tolist()))
    free_cells -= hit_cells
    for cells, delta in ((free_cells, cfg.l_miss), (hit_cells, cfg.l_hit)):
        if not cells:
            continue
        rc = np.array(sorted(cells))
        r, c = rc[:, 0] - m._row0, rc[:, 1] - m._col0
        values = m.log_odds[r, c] + np.float32(delta)
        m.log_odds[r, c] = np.clip(values, np.float32(cfg.l_min), np.float32(cfg.l_max))


# ----------------------------------------------------------------------------- workloads


def hokuyo_scans(n_scans: int, mode: str, seed: int = 0):
    rng = np.random.default_rng(seed)
    fov = math.radians(240.0)
    records = []
    for i in range(n_scans):
        if mode == "worst":
            ranges = rng.uniform(5.0, 5.6, 682)
        else:
            ranges = np.full(682, np.inf)
        scan = LaserScan(
            angle_min=-fov / 2,
            angle_max=fov / 2,
            angle_increment=fov / 681,
            range_min=0.02,
            range_max=5.6,
            ranges=ranges.astype(np.float32),
            stamp=0.1 * i,
        )
        pose = Pose2D(0.05 * i, 0.5 * math.sin(i / 20), 0.02 * i)
        records.append((scan, pose, Pose2D(), 0.1 * i))
    return records


def log_scans(path: Path, limit: int | None = None):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BridgeWarning)
        records = [(r.scan, r.pose, r.laser_offset, r.stamp) for r in read_log(path) if r.pose is not None]
    records.sort(key=lambda r: r[3])  # the Intel log has a few stamps out of order
    return records[:limit] if limit else records


def run(records, repeats: int):
    """Per-scan wall times of the vectorised mapper (best of ``repeats`` per scan) and of the reference."""
    times = np.full((repeats, len(records)), np.inf)
    for rep in range(repeats):
        m = LogOddsMap()
        for i, (scan, pose, offset, stamp) in enumerate(records):
            t0 = time.perf_counter_ns()
            ok = m.integrate(scan, pose, offset, stamp=stamp)
            times[rep, i] = (time.perf_counter_ns() - t0) * 1e-6
            assert ok, "benchmark scans must all integrate"
    per_scan = times.min(axis=0)
    # reference on the same scans, on a map pre-grown by the vectorised run so only the update is timed
    ref = LogOddsMap()
    ref.log_odds = np.zeros_like(m.log_odds)
    ref._row0, ref._col0 = m._row0, m._col0
    ref_times = []
    for scan, pose, offset, _ in records:
        t0 = time.perf_counter_ns()
        reference_integrate(ref, scan, pose, offset)
        ref_times.append((time.perf_counter_ns() - t0) * 1e-6)
    equal = bool(np.array_equal(ref.log_odds, m.log_odds))
    t0 = time.perf_counter_ns()
    grid, _, _ = m.to_occupancy_grid()
    export_ms = (time.perf_counter_ns() - t0) * 1e-6
    beams = np.mean([s.num_beams for s, *_ in records])
    return dict(
        scans=len(records),
        beams=float(beams),
        median_ms=float(np.median(per_scan)),
        p90_ms=float(np.percentile(per_scan, 90)),
        max_ms=float(per_scan.max()),
        reference_median_ms=float(np.median(ref_times)),
        speedup=float(np.median(ref_times) / np.median(per_scan)),
        maps_equal=equal,
        map_shape=list(grid.shape),
        export_ms=float(export_ms),
    )


def main(argv=None):
    parser = harness.parser(__doc__, whole=True)
    harness.add_data_argument(parser)
    harness.add_out_argument(parser, "bench_bridge.json")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--synthetic-scans", type=int, default=200)
    args = parser.parse_args(argv)

    pinned = harness.pin_one_cpu()
    workloads = {
        "hokuyo-worst": hokuyo_scans(args.synthetic_scans, "worst"),
        "hokuyo-noreturn": hokuyo_scans(args.synthetic_scans, "noreturn"),
    }
    lidar = args.data / "lidar"
    if (lidar / "mines-exp1.dat").exists():
        workloads["mines"] = log_scans(lidar / "mines-exp1.dat")
    if (lidar / "intel-corrected.log.gz").exists():
        workloads["intel"] = log_scans(lidar / "intel-corrected.log.gz")

    results = {}
    harness.print_header(
        f"{'workload':<16} {'scans':>5} {'beams':>5} {'median ms':>9} {'p90 ms':>7} {'max ms':>7} "
        f"{'loop ms':>8} {'speedup':>7} {'same map':>8}"
    )
    for name, records in workloads.items():
        r = run(records, args.repeats)
        results[name] = r
        print(
            f"{name:<16} {r['scans']:>5} {r['beams']:>5.0f} {r['median_ms']:>9.3f} "
            f"{r['p90_ms']:>7.3f} {r['max_ms']:>7.3f} {r['reference_median_ms']:>8.2f} "
            f"{r['speedup']:>6.1f}x {str(r['maps_equal']):>8}"
        )
    target = 5.0
    worst = max(r["median_ms"] for k, r in results.items() if k.startswith("hokuyo") or k == "mines")
    print(
        f"\ntarget: 682-beam scan <= {target} ms median on one thread; worst 682-beam median {worst:.3f} ms "
        f"-> {harness.verdict(worst <= target)}"
    )
    payload = dict(
        benchmark="bridge log-odds mapping, one scan at a time",
        resolution_m=0.05,
        machine=harness.machine_info(
            "platform", "processor", "python", "numpy", "cpus", "pinned", pinned=pinned
        ),
        target_ms=target,
        results=results,
    )
    harness.write_json(args.out, payload)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
