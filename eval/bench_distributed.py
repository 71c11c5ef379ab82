"""Benchmark of data-parallel A2C: training throughput on 1, 2 and 4 devices, same total batch.

Workload: A2C updates of ``--config`` (default ``train/configs/tiny.yaml``: the real environment,
10 x 10 m worlds at 0.2 m, 5 decisions per episode, a narrow network) with ``--n-envs``
environments in total (default 8), from the same seed in every set-up:

* ``1 device``: the plain single-device path (what a run on one device uses);
* ``1 / 2 / 4 devices, sharded``: ``jaxplore.training.distributed.DataParallel`` on that many CPU
  devices forced with ``XLA_FLAGS=--xla_force_host_platform_device_count=N`` in one process;
* ``2 processes x 2 devices`` (``--processes``, on by default): two processes joined with
  ``jax.distributed`` on 127.0.0.1 (gloo collectives), 4 devices in the mesh.

Each set-up runs in its own subprocess: it compiles (first update, timed separately), then times
``--updates`` updates exactly as the training loop runs them (rollout-and-gradient, optimiser step,
metrics fetched to the host every update), with ``block_until_ready``. Reported: decisions / s and
updates / s (wall), CPU seconds per update (all threads of the process; summed over processes),
the compile time, XLA's FLOP count of one compiled update per device (cost analysis: the share of
the work each device gets) and the largest parameter difference from the 1-device run after the
timed updates (the set-ups must train identically, up to float rounding).

On a machine with fewer cores than devices the sharded set-ups cannot be faster: forced CPU
devices share the same cores. What this measures there is that the split is real (FLOPs per
device) and its overhead (collectives, smaller per-device batches) is small.

    python eval/bench_distributed.py [--config train/configs/tiny.yaml] [--n-envs 8] [--updates 10]
                                     [--no-processes] [--out results/bench_distributed.json]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

# eval/harness.py, the set-up every eval script shares, loaded from beside this file (its docstring: why).
_spec = importlib.util.spec_from_file_location("harness", Path(__file__).with_name("harness.py"))
harness = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(harness)

REPO = harness.REPO
TIMEOUT_S = 900


def _worker(args) -> None:
    """One set-up: time the updates, write ``{tag}.json`` (process 0) and ``{tag}.npz`` (params)."""
    from jaxplore.training import distributed

    if args.coordinator:
        distributed.initialize(
            distributed.cluster_spec(args.coordinator, args.num_processes, args.process_id), timeout_s=300
        )
    import jax

    from jaxplore.training import compiled
    from jaxplore.training.learner import resolve_n_steps
    from jaxplore.training.run import load_run_config, make_env

    factory, env_config, cfg = load_run_config(args.config)
    cfg = cfg.replace(n_envs=args.n_envs)
    env = make_env(factory, env_config)
    if args.plain:
        init, grad_step, apply = (
            compiled.init_a2c(env, cfg),
            compiled.grad_step(env, cfg),
            compiled.apply(cfg),
        )
        to_host = jax.device_get
    else:
        dp = distributed.DataParallel()
        init, grad_step, apply, to_host = dp.init(env, cfg), dp.grad_step(env, cfg), dp.apply(cfg), dp.to_host

    def update(params, opt_state, runner):
        grads, runner, m = grad_step(params, runner)
        params, opt_state, finite = apply(params, opt_state, grads)
        m, finite = to_host((m, finite))  # the training loop fetches the metrics every update
        assert bool(m["finite"]) and bool(finite)
        return params, opt_state, runner

    (ts, runner), init_s, _ = harness.call(init, jax.random.PRNGKey(cfg.seed))
    (params, opt_state, runner), compile_s, _ = harness.call(
        update, ts.params, ts.opt_state, runner
    )  # compiles

    def timed_updates(params, opt_state, runner):
        for _ in range(args.updates):
            params, opt_state, runner = update(params, opt_state, runner)
        return params, opt_state, runner

    (params, opt_state, runner), wall, cpu = harness.call(timed_updates, params, opt_state, runner)

    cost = grad_step.lower(params, runner).compile().cost_analysis()  # the cached compile
    cost = cost if isinstance(cost, dict) else cost[0]
    decisions = args.updates * cfg.n_envs * resolve_n_steps(env, cfg)
    host = to_host(params)
    rank = jax.process_index()
    out = Path(args.worker_out)
    cpus = [cpu]
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        cpus = [float(x) for x in np.ravel(multihost_utils.process_allgather(np.float64(cpu)))]
    if rank == 0:
        np.savez(out / f"{args.tag}.npz", *[np.asarray(x) for x in jax.tree.leaves(host)])
        row = {
            "setup": args.tag,
            "devices": jax.device_count(),
            "processes": jax.process_count(),
            "n_envs": cfg.n_envs,
            "envs_per_device": cfg.n_envs // jax.device_count(),
            "updates_timed": args.updates,
            "decisions_per_s": decisions / wall,
            "updates_per_s": args.updates / wall,
            "cpu_s_per_update": sum(cpus) / args.updates,
            "init_s": init_s,
            "compile_s": compile_s,
            "flops_per_device": float(cost.get("flops", float("nan"))),
        }
        (out / f"{args.tag}.json").write_text(json.dumps(row))


def _env(n_devices: int) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAXPLORE_")}
    harness.add_host_devices(n_devices, env=env)
    env["JAX_PLATFORMS"] = "cpu"
    return env


def _run(tag: str, n_devices: int, args, tmp: Path, extra=(), processes: int = 1) -> dict:
    base = [
        sys.executable,
        __file__,
        "--worker",
        "--tag",
        tag,
        "--worker-out",
        str(tmp),
        "--config",
        str(args.config),
        "--n-envs",
        str(args.n_envs),
        "--updates",
        str(args.updates),
        *extra,
    ]
    if processes > 1:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        cmds = [
            base
            + [
                "--coordinator",
                f"127.0.0.1:{port}",
                "--num-processes",
                str(processes),
                "--process-id",
                str(i),
            ]
            for i in range(processes)
        ]
    else:
        cmds = [base]
    print(f"  {tag} ...", flush=True)
    procs = [
        subprocess.Popen(
            c, cwd=REPO, env=_env(n_devices), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
        )
        for c in cmds
    ]
    try:
        logs = [p.communicate(timeout=TIMEOUT_S)[0] for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    if any(p.returncode for p in procs):
        raise SystemExit(f"{tag} failed:\n" + "\n".join(log[-3000:] for log in logs))
    return json.loads((tmp / f"{tag}.json").read_text())


SETUPS = [
    ("1 device", 1, ["--plain"], 1),
    ("1 device, sharded", 1, [], 1),
    ("2 devices", 2, [], 1),
    ("4 devices", 4, [], 1),
]
"""(tag, devices per process, worker options, processes) of every set-up but the 2-process one."""
TWO_PROCESSES = ("2 processes x 2 devices", 2, [], 2)


def parse_args() -> argparse.Namespace:
    ap = harness.parser(__doc__, whole=True)
    ap.add_argument("--config", type=Path, default=REPO / "train" / "configs" / "tiny.yaml")
    ap.add_argument("--n-envs", type=int, default=8, help="environments in total (divisible by 4)")
    ap.add_argument(
        "--updates", type=int, default=10, help="timed updates per set-up (after the compiling one)"
    )
    ap.add_argument("--no-processes", action="store_true", help="skip the 2-process set-up")
    harness.add_out_argument(ap, "bench_distributed.json")
    # worker-side
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--plain", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--tag", help=argparse.SUPPRESS)
    ap.add_argument("--worker-out", help=argparse.SUPPRESS)
    ap.add_argument("--coordinator", help=argparse.SUPPRESS)
    ap.add_argument("--num-processes", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--process-id", type=int, help=argparse.SUPPRESS)
    return ap.parse_args()


def _params(path: Path) -> list[np.ndarray]:
    """The parameter leaves a worker saved, in their order."""
    with np.load(path) as f:
        return [f[k] for k in sorted(f.files, key=lambda s: int(s.split("_")[1]))]


def run_setups(args) -> list[dict]:
    """Every set-up's row, with its largest parameter difference from the 1-device run."""
    setups = SETUPS + ([] if args.no_processes else [TWO_PROCESSES])
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        rows = [_run(tag, n, args, tmp, extra, processes) for tag, n, extra, processes in setups]
        ref = _params(tmp / "1 device.npz")
        for row in rows:
            got = _params(tmp / f"{row['setup']}.npz")
            row["max_abs_param_diff_vs_1_device"] = float(
                max(np.max(np.abs(a - b)) for a, b in zip(got, ref))
            )
    return rows


def main() -> None:
    args = parse_args()
    if args.worker:
        _worker(args)
        return
    if args.n_envs % 4:
        raise SystemExit(f"--n-envs must be divisible by 4 (the largest device count), got {args.n_envs}")

    clock = harness.Clock()
    print(
        f"A2C, {args.config.name}, {args.n_envs} environments "
        f"in total, {args.updates} timed updates per set-up"
    )
    rows = run_setups(args)
    base = rows[0]
    harness.print_header(
        f"{'set-up':26s} {'envs/dev':>8s} {'decisions/s':>11s} {'updates/s':>9s} {'vs 1 dev':>8s} "
        f"{'CPU s/upd':>9s} {'compile s':>9s} {'GFLOP/dev':>9s} {'max |dparam|':>12s}"
    )
    for r in rows:
        r["speed_vs_1_device"] = r["updates_per_s"] / base["updates_per_s"]
        print(f"{r['setup']:26s} {r['envs_per_device']:8d} {r['decisions_per_s']:11.1f} "
              f"{r['updates_per_s']:9.2f} {r['speed_vs_1_device']:8.2f} {r['cpu_s_per_update']:9.2f} "
              f"{r['compile_s']:9.1f} {r['flops_per_device'] / 1e9:9.3f} "
              f"{r['max_abs_param_diff_vs_1_device']:12.2e}")  # fmt: skip
    result = {
        "benchmark": "bench_distributed",
        "config": str(args.config.relative_to(REPO) if args.config.is_relative_to(REPO) else args.config),
        "n_envs": args.n_envs,
        "updates_timed": args.updates,
        "machine": harness.machine_info(
            *("platform", "processor", "cpu_count", "load_average_at_end", "jax"),
            load_average_at_end=harness.load_average(),
        ),
        "wall_s": clock.wall,
        "rows": rows,
    }
    harness.write_json(args.out, result)
    print(f"wrote {args.out} ({result['wall_s']:.0f} s; load average {harness.load_average()[0]:.1f})")


if __name__ == "__main__":
    main()
