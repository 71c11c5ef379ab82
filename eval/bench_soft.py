"""Benchmark: the soft (expected-range) laser against the hard one, at the same batch sizes.

Target (issue 9): the soft scan costs at most 3 times the hard scan at the same batch size.

Workload: the paper's setting, a generated 40 x 40 m world at 0.1 m (400 x 400 cells) and the
171-beam decimated URG-04LX (5.6 m), ``B`` robots at random free poses, each with its own world
(as in the batched environment). Measured per batch size, interleaved so that load from other
processes hits both alike, with ``block_until_ready`` and the compile time apart:

* ``hard``: ``jax.vmap(lidar.scan_unchecked)`` over the bool worlds;
* ``soft``: ``jax.vmap`` of the soft scan (``soft_scan_unchecked``'s function) over the same bool
  worlds, read as 0 / 1 probabilities;
* ``soft, chunked``: ``soft_lidar.soft_scan_batch``, the same in ``lax.map`` chunks of 4 robots;
* ``soft, float grid``: ``soft_scan_from_extinction`` over float32 extinction grids (what a
  probabilistic world costs: four times the bytes of a bool world per cell read);
* ``soft + grad``: the soft scan's value and gradient with respect to the poses;
* ``soft, vectorised``: the per-cell form (``stop_distribution``, which the likelihood and the soft
  mapper use: every cell of every beam at once, prefix sum as a matmul);
* a plain numpy version of the soft scan (the same closed-form traversal, vectorised over the
  beams, one robot at a time), checked against the JAX result.

XLA runs on one thread pinned to one core unless ``--threads all`` (the machine this was written
on has 2 cores shared with other jobs; one pinned thread makes the ratio reproducible there).
Prints a table and writes JSON (default ``results/bench_soft.json``).

    python eval/bench_soft.py [--batches 1,16,64,256] [--repeats 15] [--threads 1|all]
        [--out results/bench_soft.json]
"""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

# eval/harness.py, the set-up every eval script shares, loaded from beside this file (its docstring: why).
_spec = importlib.util.spec_from_file_location("harness", Path(__file__).with_name("harness.py"))
harness = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(harness)

if harness.argv_option(sys.argv, "--threads", "1") != "all":  # before jax starts its thread pools
    harness.limit_threads(blas=())
    harness.pin_one_cpu()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from jaxplore.config import EnvConfig  # noqa: E402
from jaxplore.sim import lidar, worlds  # noqa: E402
from jaxplore.soft import soft_lidar  # noqa: E402
from jaxplore.soft.soft_lidar import SensorParams  # noqa: E402


def numpy_soft_scan(sigma: np.ndarray, pose, sensor, resolution: float) -> np.ndarray:
    """Plain numpy: the soft laser's expected readings for one pose (ideal calibration)."""
    reach = sensor.range_max_m / resolution
    ox, oy = pose[0] / resolution, pose[1] / resolution
    angles = pose[2] + soft_lidar.base_beam_angles(sensor) + sensor.angle_offset_rad
    c, s = np.cos(angles)[:, None], np.sin(angles)[:, None]
    cx, cy = math.floor(ox), math.floor(oy)
    fx, fy = ox - cx, oy - cy
    first_x = np.where(c >= 0, 1 - fx, fx)
    first_y = np.where(s >= 0, 1 - fy, fy)
    inv_x = 1 / np.maximum(np.abs(c), 1e-12)
    inv_y = 1 / np.maximum(np.abs(s), 1e-12)
    t = np.abs(s) * inv_x
    a = (first_x - 1) * t - first_y
    i = np.arange(soft_lidar.slots_per_beam(sensor, resolution))[None, :]
    k = np.clip(np.floor((i - a) / (1 + t)), 0, i)
    m = i - k
    entry = np.maximum(np.maximum((first_x + k - 1) * inv_x, (first_y + m - 1) * inv_y), 0)
    exit_ = np.minimum(np.minimum((first_x + k) * inv_x, (first_y + m) * inv_y), reach)
    chord = np.maximum(exit_ - entry, 0)
    row = cy + np.where(s >= 0, 1, -1) * m.astype(int)
    col = cx + np.where(c >= 0, 1, -1) * k.astype(int)
    h, w = sigma.shape
    inside = (row >= 0) & (row < h) & (col >= 0) & (col < w)
    depth = np.where(inside, sigma[np.clip(row, 0, h - 1), np.clip(col, 0, w - 1)], 0) * chord
    after = np.cumsum(depth, axis=1)
    before = np.exp(depth - after)
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(depth < 1e-4, 1 - 0.5 * depth, -np.expm1(-depth) / depth)
    integral = np.sum(before * chord * frac, axis=1)
    t_end = np.exp(-after[:, -1])
    return (integral - t_end * reach) * resolution + t_end * sensor.range_max_m


def scan_variants(sensor, res: float, params: SensorParams) -> dict:
    """name: (jitted ``fn(grids[B, H, W], poses[B, 3])``, whether it takes the extinction grids rather
    than the bool worlds): the variants of the module docstring."""
    expected = lambda o, p: soft_lidar._soft_scan(o, p, params, sensor, res).expected_m
    hard = jax.jit(jax.vmap(lambda o, p: lidar.scan_unchecked(o, p, sensor, res)))
    soft = jax.jit(jax.vmap(expected))
    soft_chunked = jax.jit(lambda o, p: soft_lidar.soft_scan_batch(o, p, params, sensor, res).expected_m)
    soft_sigma = jax.jit(
        jax.vmap(lambda s, p: soft_lidar.soft_scan_from_extinction(s, p, params, sensor, res).expected_m)
    )

    @jax.jit
    def soft_grad(occ, poses):
        return jax.value_and_grad(lambda p: jnp.sum(jax.vmap(expected)(occ, p)))(poses)

    @jax.jit
    def soft_vectorised(occ, poses):
        def one(o, p):
            dist = soft_lidar.stop_distribution(o, p, params, sensor, res)
            return soft_lidar._scan_from_distribution(dist, params, sensor, res).expected_m

        return jax.vmap(one)(occ, poses)

    return {
        "hard": (hard, False),
        "soft": (soft, False),
        "soft, chunked": (soft_chunked, False),
        "soft, float grid": (soft_sigma, True),
        "soft, vectorised": (soft_vectorised, False),
        "soft + grad": (soft_grad, False),
    }


def random_poses(rng, made, pick, res: float):
    """float32[B, 3]: a random free, explorable cell's centre and a random heading in world ``pick[i]``."""
    poses = []
    for j in pick:
        free = np.argwhere(np.asarray(made[j].explorable) & ~np.asarray(made[j].occupied))
        cell = free[rng.integers(len(free))]
        poses.append([(cell[1] + 0.5) * res, (cell[0] + 0.5) * res, rng.uniform(-np.pi, np.pi)])
    return jnp.asarray(poses, jnp.float32)


def batch_row(variants: dict, occ, sig, poses, repeats: int) -> dict:
    """Median and minimum ms of every variant on one batch, the calls interleaved (module docstring)."""
    one_call = lambda name: harness.call(variants[name][0], sig if variants[name][1] else occ, poses)[1]
    compile_s = {name: one_call(name) for name in variants}
    times = {name: [] for name in variants}
    for _ in range(repeats):
        for name in variants:
            times[name].append(one_call(name))
    med = {name: float(np.median(v)) for name, v in times.items()}
    best = {name: float(np.min(v)) for name, v in times.items()}
    return dict(
        batch=int(poses.shape[0]),
        median_ms={k: 1e3 * v for k, v in med.items()},
        min_ms={k: 1e3 * v for k, v in best.items()},
        compile_s=compile_s,
        ratio_median={k: med[k] / med["hard"] for k in variants if k != "hard"},
        ratio_min={k: best[k] / best["hard"] for k in variants if k != "hard"},
    )


def numpy_check(soft, occ, sig, poses, sensor, res: float, repeats: int) -> dict:
    """The plain numpy soft scan of the first robot: its median ms and its largest difference (m)
    from the JAX soft scan."""
    sig_np, pose = np.asarray(sig[0], np.float64), np.asarray(poses[0], np.float64)
    ref = numpy_soft_scan(sig_np, pose, sensor, res)
    got = np.asarray(soft(occ, poses))[0]
    _, walls, _ = harness.measure(lambda: numpy_soft_scan(sig_np, pose, sensor, res), repeats, block=False)
    return {
        "numpy_soft_ms": 1e3 * float(np.median(walls)),
        "numpy_max_abs_diff_m": float(np.max(np.abs(ref - got))),
    }


def print_table(rows: list[dict], names: list[str]) -> None:
    header = f"{'batch':>5} {'hard ms':>9} " + " ".join(f"{n + ' ms':>16} {'x':>5}" for n in names)
    harness.print_header(header)
    for r in rows:
        print(
            f"{r['batch']:>5} {r['median_ms']['hard']:>9.3f} "
            + " ".join(f"{r['median_ms'][n]:>16.3f} {r['ratio_median'][n]:>5.2f}" for n in names)
        )
    first = rows[0]
    if "numpy_soft_ms" in first:
        print(
            f"\nplain numpy soft scan, one robot: {first['numpy_soft_ms']:.3f} ms "
            f"({first['numpy_soft_ms'] / first['median_ms']['soft']:.1f}x the JAX soft scan); "
            f"max |numpy - jax| = {first['numpy_max_abs_diff_m']:.2e} m"
        )
    worst = max(r["ratio_median"]["soft"] for r in rows)
    worst_min = max(r["ratio_min"]["soft"] for r in rows)
    print(
        f"target: soft <= 3x hard at every batch size; worst ratio of medians {worst:.2f}x, of minima "
        f"{worst_min:.2f}x -> {harness.verdict(worst <= 3.0)}  (compile times in the JSON)"
    )


def main(argv=None) -> int:
    ap = harness.parser(__doc__)
    ap.add_argument("--batches", default="1,16,64,256")
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--worlds", type=int, default=4, help="distinct worlds, repeated over the batch")
    ap.add_argument("--threads", choices=("1", "all"), default="1", help="XLA threads (default one, pinned)")
    harness.add_out_argument(ap, "bench_soft.json")
    args = ap.parse_args(argv)
    batches = [int(b) for b in args.batches.split(",")]

    cfg = EnvConfig.paper()
    sensor, res = cfg.sensor, cfg.resolution_m
    clock = harness.Clock()
    made = [worlds.generate(jax.random.PRNGKey(1000 + i), cfg) for i in range(args.worlds)]
    print(
        f"{args.worlds} worlds of {cfg.shape[0]} x {cfg.shape[1]} cells in {clock.wall:.1f} s; "
        f"{sensor.num_beams} beams, {soft_lidar.slots_per_beam(sensor, res)} slots per soft beam, "
        f"{lidar.crossings_per_beam(sensor, res)} per hard beam; jax {jax.__version__} on "
        f"{jax.devices()[0].platform}"
    )
    occ_all = jnp.stack([w.occupied for w in made])
    sig_all = jax.vmap(soft_lidar.extinction)(occ_all.astype(jnp.float32))
    variants = scan_variants(sensor, res, SensorParams.from_config(sensor))
    rng = np.random.default_rng(0)
    rows = []
    for b in batches:
        pick = np.arange(b) % args.worlds
        occ, sig = occ_all[pick], sig_all[pick]
        poses = random_poses(rng, made, pick, res)
        row = batch_row(variants, occ, sig, poses, args.repeats if b < 256 else max(3, args.repeats // 2))
        if b == 1:
            row.update(
                numpy_check(variants["soft"][0], occ, sig, poses, sensor, res, max(3, args.repeats // 3))
            )
        rows.append(row)
    print_table(rows, [k for k in variants if k != "hard"])
    payload = dict(
        benchmark="soft vs hard laser scan, per batch of robots (40 m world, 0.1 m, 171 beams)",
        machine=harness.machine_info(
            "platform", "processor", "cpus", "threads", "python", "jax", "device", threads=args.threads
        ),
        target_ratio=3.0,
        rows=rows,
    )
    harness.write_json(args.out, payload)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
