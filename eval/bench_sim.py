"""Benchmark of the simulated laser + belief update: scans integrated per second.

Target (issue 2): on a 40 x 40 m world at 0.1 m (400 x 400 cells) with the 171-beam decimated
URG-04LX, at least 20,000 scans integrated per second at the best batch size on this 2-core
machine, and at least 20 times a plain numpy implementation of the same scan-and-integrate.

What is timed, per batch size B in (1, 16, 64, 256):
  * ``fused``: ``jaxplore.sim.mapping.scan_and_integrate`` (scan + integrate sharing the traversal),
    jitted, ``vmap``-ed over B environments, each integrating ``--scans`` scans at random free
    poses per call through a ``lax.scan`` (as the environment integrates many scans per decision);
    every environment has its own world and belief;
  * ``composed``: ``jaxplore.sim.lidar.scan`` then ``jaxplore.sim.mapping.integrate_scan``, same set-up.
With ``--devices N`` (N host devices, one a core), a batch that N divides is split into N blocks,
each device running the vmapped scans of its own block (``shard_map``, as data-parallel training
steps its environments); other batches run on the first device.
Compile time is measured separately (lower + compile); each timed call ends in
``block_until_ready``; the figure is the median over ``--repeats`` calls (CPU time too). The
numpy baseline is one environment, vectorised over beams and crossings (no JAX), timed in the
same run on the same worlds and poses, and checked to build the same belief.

The 2 cores are shared by a whole team, so figures vary from run to run: the machine's load
average is recorded next to them. Prints a table and writes JSON (default
``results/bench_sim.json``).

    python eval/bench_sim.py [--quick] [--out results/bench_sim.json] [--batches 1,16,64,256] [--devices 2]
"""

from __future__ import annotations

import importlib.util
import math
import os
import statistics
import sys
from pathlib import Path

# eval/harness.py, the set-up every eval script shares, loaded from beside this file (its docstring: why).
_spec = importlib.util.spec_from_file_location("harness", Path(__file__).with_name("harness.py"))
harness = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(harness)

# Before jax starts: the host device count is fixed at start-up.
if __name__ == "__main__":
    harness.host_devices_from_argv(sys.argv)

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from jaxplore import EnvConfig, SensorConfig  # noqa: E402
from jaxplore.sim import lidar, mapping  # noqa: E402
from jaxplore.sim.grid import FREE, OCCUPIED, UNKNOWN  # noqa: E402

# ----------------------------------------------------------------------------- worlds and poses


def make_worlds(cfg: EnvConfig, count: int, seed: int, boxes: bool = False) -> tuple[np.ndarray, str]:
    """bool[count, n, n] ground truths: ``jaxplore.sim.worlds.generate_batch``'s, or with ``boxes``
    random boxes inside an outer wall drawn in numpy (``--quick``: no generator to compile)."""
    if not boxes:
        from jaxplore.sim.worlds import generate_batch

        keys = jax.random.split(jax.random.key(seed), count)
        return np.asarray(generate_batch(keys, cfg).occupied), "jaxplore.sim.worlds.generate_batch"
    rng = np.random.default_rng(seed)
    n = cfg.grid_cells
    occ = np.zeros((count, n, n), bool)
    occ[:, :2], occ[:, -2:], occ[:, :, :2], occ[:, :, -2:] = True, True, True, True
    for w in occ:
        for _ in range(n * n // 500):
            r, c = rng.integers(0, n - 12, 2)
            h, wd = rng.integers(2, 12, 2)
            w[r : r + h, c : c + wd] = True
    return occ, "random boxes (numpy)"


def free_poses(rng, occ: np.ndarray, count: int, res: float) -> np.ndarray:
    """float32[count, 3]: poses at random free cells, anywhere inside the cell, random heading."""
    free = np.argwhere(~occ)
    rc = free[rng.integers(len(free), size=count)]
    xy = (rc[:, ::-1] + rng.random((count, 2))) * res
    return np.c_[xy, rng.uniform(-math.pi, math.pi, count)].astype(np.float32)


# ----------------------------------------------------------------------------- plain numpy


def numpy_scan_integrate(occ, belief, pose, sensor: SensorConfig, res: float):
    """One scan and its belief update in plain numpy (in place); returns ``(ranges, gain)``.

    The same rules as ``jaxplore.sim.lidar`` / ``jaxplore.sim.mapping`` (exact grid traversal; REP 117;
    free before the hit, occupied at it; OCCUPIED > FREE > UNKNOWN; gain counted in the window),
    written the way one would in numpy: arrays over beams x crossings, fancy indexing.
    """
    h, w = occ.shape
    reach = sensor.range_max_m / res
    c, s = math.cos(pose[2]), math.sin(pose[2])
    mx, my = sensor.mount_x_m, sensor.mount_y_m
    o = np.array([pose[0] + c * mx - s * my, pose[1] + s * mx + c * my]) / res  # lidar.sensor_origin, cells
    cell = np.floor(o)
    frac = np.clip(o - cell, lidar.ORIGIN_NUDGE, 1 - lidar.ORIGIN_NUDGE)
    r_o, c_o = int(cell[1]), int(cell[0])
    angles = pose[2] + sensor.beam_angles().astype(np.float64)
    d = np.stack([np.cos(angles), np.sin(angles)])  # [2, beams]
    k = np.arange(1, int(math.ceil(reach)) + 2)[:, None]  # crossings per axis
    dist, rows, cols, across = [], [], [], []
    for axis in (0, 1):
        sign = np.where(d[axis] >= 0, 1, -1)
        first = np.where(d[axis] >= 0, 1 - frac[axis], frac[axis])
        with np.errstate(divide="ignore"):
            t = (first + k - 1) / np.abs(d[axis])
        a = frac[1 - axis] + t * d[1 - axis]
        along, other = sign * k, np.floor(a).astype(np.int64)
        rows.append(r_o + (other if axis == 0 else along))
        cols.append(c_o + (along if axis == 0 else other))
        dist.append(t)
        across.append(a)
    dist, rows, cols, across = (np.concatenate(v) for v in (dist, rows, cols, across))
    valid = dist <= reach
    inside = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
    hit = np.zeros(dist.shape, bool)
    hit[inside] = occ[rows[inside], cols[inside]]
    hit &= valid
    true = np.where(hit, dist, np.inf).min(axis=0)
    if 0 <= r_o < h and 0 <= c_o < w and occ[r_o, c_o]:
        true[:] = 0.0
    ranges = true * res
    ranges = np.where(ranges > sensor.range_max_m, np.inf, ranges)
    ranges = np.where(ranges < sensor.range_min_m, np.nan, ranges)

    is_hit = np.isfinite(ranges)
    invalid = np.isnan(ranges)
    rho = np.where(is_hit, ranges / res, reach)
    limit = np.where(invalid, -1.0, rho - mapping.REACH_EPS)
    free = valid & (dist < limit) & (np.abs(across - np.round(across)) >= mapping.CORNER_EPS) & inside
    half = lidar.window_half_cells(sensor, res)
    win = min(2 * half + 1, h)
    r0, c0 = min(max(r_o - half, 0), h - win), min(max(c_o - half, 0), w - win)
    old = belief[r0 : r0 + win, c0 : c0 + win].copy()
    fr, fc = rows[free], cols[free]
    belief[fr, fc] = np.maximum(belief[fr, fc], FREE)
    if (~invalid).any() and 0 <= r_o < h and 0 <= c_o < w:
        belief[r_o, c_o] = max(belief[r_o, c_o], FREE)
    # The cell each hit ends in: the one its boundary crossing enters.
    entry = np.where(hit, dist, np.inf)
    j = entry.argmin(axis=0)
    beams = np.nonzero(is_hit & (true > 0))[0]
    hr, hc = rows[j[beams], beams], cols[j[beams], beams]
    ok = (hr >= 0) & (hr < h) & (hc >= 0) & (hc < w)
    belief[hr[ok], hc[ok]] = OCCUPIED
    new = belief[r0 : r0 + win, c0 : c0 + win]
    return ranges, int(np.sum((old == UNKNOWN) & (new != UNKNOWN)))


# ----------------------------------------------------------------------------- JAX


def jax_runner(sensor: SensorConfig, res: float, fused: bool, mesh=None):
    """The timed program: ``vmap`` over environments of a ``lax.scan`` over each one's poses; with a
    device ``mesh``, each device runs its own block of the batch."""

    def step(carry, pose):
        occ, belief, total = carry
        if fused:
            belief, gain, _ = mapping.scan_and_integrate(occ, belief, pose, sensor, res)
        else:
            ranges = lidar.scan(occ, pose, sensor, res)
            belief, gain = mapping.integrate_scan(belief, pose, ranges, sensor, res)
        return (occ, belief, total + gain), None

    def run(occ, belief, poses):
        (_, belief, total), _ = jax.lax.scan(step, (occ, belief, jnp.int32(0)), poses)
        return belief, total

    if mesh is not None:
        from jaxplore.training.distributed import per_device

        run = per_device(run, mesh)
    return jax.jit(jax.vmap(run), donate_argnums=1)


def bench_jax(worlds, seed, batch, scans, repeats, sensor, res, fused, mesh=None):
    """One row of the table. The poses depend on ``(seed, batch)`` only, so both paths, and runs on
    any number of devices, integrate the same scans: ``cells_known`` (per environment, the cells the
    warm-up call made known) must then agree between them."""
    n = worlds.shape[-1]
    occ = np.stack([worlds[i % len(worlds)] for i in range(batch)])
    rng = np.random.default_rng([seed, batch])
    poses = np.stack([free_poses(rng, o, scans, res) for o in occ])
    mesh = mesh if harness.shares_evenly(batch, mesh) else None
    occ_j, poses_j = harness.on_mesh((jnp.asarray(occ), jnp.asarray(poses)), mesh)
    fresh = lambda: (occ_j, harness.on_mesh(jnp.full((batch, n, n), UNKNOWN, jnp.int8), mesh), poses_j)
    compiled, compile_s = harness.compiled(jax_runner(sensor, res, fused, mesh), *fresh())
    _, known = jax.block_until_ready(compiled(*fresh()))  # warm-up
    _, walls, cpus = harness.measure(compiled, repeats, fresh=fresh)
    wall, cpu = statistics.median(walls), statistics.median(cpus)
    count = batch * scans
    return {
        "batch": batch,
        "devices": 1 if mesh is None else mesh.size,
        "scans_per_call": count,
        "compile_s": round(compile_s, 3),
        "median_call_s": wall,
        "scans_per_s": count / wall,
        "cpu_us_per_scan": cpu / count * 1e6,
        "cells_known": np.asarray(known).tolist(),
    }


def bench_numpy(worlds, rng, scans, repeats, sensor, res):
    occ = worlds[0]
    poses = free_poses(rng, occ, scans, res)

    def integrate_all(belief):
        for p in poses:
            numpy_scan_integrate(occ, belief, p, sensor, res)
        return belief

    fresh = lambda: (np.full(occ.shape, UNKNOWN, np.int8),)
    beliefs, times, cpus = harness.measure(integrate_all, repeats, fresh=fresh, block=False)
    belief, wall = beliefs[-1], statistics.median(times)
    # The same scans through the JAX path must build the same belief.
    belief_j = jnp.full(occ.shape, UNKNOWN, jnp.int8)
    step = jax.jit(lambda b, p: mapping.scan_and_integrate(jnp.asarray(occ), b, p, sensor, res)[0])
    for p in poses:
        belief_j = step(belief_j, jnp.asarray(p))
    agree = float(np.mean(np.asarray(belief_j) == belief))
    return {
        "scans": scans,
        "median_s": wall,
        "scans_per_s": scans / wall,
        "cpu_us_per_scan": statistics.median(cpus) / scans * 1e6,
        "belief_agreement": agree,
    }


def print_table(rows: dict, ref: dict) -> None:
    print()
    print(
        f"{'path':10s}{'batch':>7s}{'devices':>9s}{'scans/s':>12s}{'x numpy':>9s}{'CPU us/scan':>13s}"
        f"{'compile s':>11s}"
    )
    for path, rs in rows.items():
        for r in rs:
            print(
                f"{path:10s}{r['batch']:7d}{r['devices']:9d}{r['scans_per_s']:12.0f}"
                f"{r['scans_per_s'] / ref['scans_per_s']:9.1f}"
                f"{r['cpu_us_per_scan']:13.1f}{r['compile_s']:11.2f}"
            )
    print(
        f"{'numpy':10s}{1:7d}{1:9d}{ref['scans_per_s']:12.0f}{1.0:9.1f}{ref['cpu_us_per_scan']:13.1f}{'':11s}"
    )


def main(argv=None):
    ap = harness.parser(__doc__, whole=True)
    harness.add_out_argument(ap, "bench_sim.json", help="JSON output path")
    ap.add_argument(
        "--quick", action="store_true", help="tiny run: batches 1 and 16, few scans and repeats, box worlds"
    )
    ap.add_argument("--batches", default="1,16,64,256", help="comma-separated batch sizes")
    ap.add_argument("--scans", type=int, default=16, help="scans per environment per timed call")
    ap.add_argument("--repeats", type=int, default=5, help="timed calls per measurement (median)")
    ap.add_argument("--numpy-scans", type=int, default=200, help="scans in the numpy measurement")
    ap.add_argument("--seed", type=int, default=0)
    harness.add_devices_argument(ap)
    args = ap.parse_args(argv)
    try:
        batches = [int(b) for b in args.batches.split(",")]
    except ValueError:
        ap.error(f"--batches must be comma-separated whole numbers, got {args.batches!r}")
    harness.require_positive(
        ap, batches=batches, scans=args.scans, repeats=args.repeats, numpy_scans=args.numpy_scans,
        devices=args.devices,
    )  # fmt: skip
    if args.quick:
        batches, args.scans, args.repeats, args.numpy_scans = [1, 16], 4, 3, 20

    cfg = EnvConfig.paper()
    sensor, res = cfg.sensor, cfg.resolution_m
    rng = np.random.default_rng(args.seed)
    mesh = harness.device_mesh(args.devices)
    load_before = harness.load_average()
    worlds, source = make_worlds(cfg, min(max(batches), 16), args.seed, boxes=args.quick)
    print(f"world {cfg.size_m:g} m at {res} m ({cfg.grid_cells}^2 cells), {sensor.num_beams} beams, {source}")
    print(
        f"{os.cpu_count()} CPUs, jax {jax.__version__} on "
        f"{jax.devices()[0].platform}, {args.devices} device(s), load average {load_before[0]:.1f}"
    )

    rows = {"fused": [], "composed": []}
    for path in rows:
        for b in batches:
            r = bench_jax(worlds, args.seed, b, args.scans, args.repeats, sensor, res, path == "fused", mesh)
            rows[path].append(r)
            print(
                f"  {path:8s} B={b:4d}: {r['scans_per_s']:9.0f} scans/s   {r['cpu_us_per_scan']:6.1f} us "
                f"CPU/scan   compile {r['compile_s']:.2f} s   on {r['devices']} device(s)"
            )
    ref = bench_numpy(worlds, rng, args.numpy_scans, max(1, args.repeats // 2), sensor, res)
    load_after = harness.load_average()
    every = rows["fused"] + rows["composed"]
    best = max(every, key=lambda r: r["scans_per_s"])
    lean = min(every, key=lambda r: r["cpu_us_per_scan"])
    print_table(rows, ref)
    print(
        f"CPU time per scan: numpy / JAX = {ref['cpu_us_per_scan'] / lean['cpu_us_per_scan']:.1f}x (less "
        f"sensitive to other jobs than wall time)"
    )
    print(
        f"best: {best['scans_per_s']:.0f} scans/s (target 20000), "
        f"{best['scans_per_s'] / ref['scans_per_s']:.1f}x numpy (target 20x); numpy and JAX beliefs agree on "
        f"{100 * ref['belief_agreement']:.3f}% of cells; load average "
        f"{load_before[0]:.1f} -> {load_after[0]:.1f}"
    )

    out = {
        "benchmark": "scan + integrate_scan, scans integrated per second",
        "world": {"size_m": cfg.size_m, "resolution_m": res, "cells": cfg.grid_cells, "source": source},
        "sensor": {"beams": sensor.num_beams, "fov_deg": sensor.fov_deg, "range_max_m": sensor.range_max_m},
        "scans_per_env_per_call": args.scans,
        "repeats": args.repeats,
        "devices": args.devices,
        "jax": rows,
        "numpy": ref,
        "best_scans_per_s": best["scans_per_s"],
        "best": {
            "path": "fused" if best in rows["fused"] else "composed",
            "batch": best["batch"],
            "devices": best["devices"],
        },
        "speedup_vs_numpy": best["scans_per_s"] / ref["scans_per_s"],
        "cpu_time_ratio_numpy_over_jax": ref["cpu_us_per_scan"] / lean["cpu_us_per_scan"],
        "machine": harness.machine_info(
            *("platform", "cpus", "device", "jax"),
            load_average_before=load_before,
            load_average_after=load_after,
            note="cores shared with other jobs; figures vary run to run",
        ),
        "quick": args.quick,
    }
    harness.write_json(args.out, out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
