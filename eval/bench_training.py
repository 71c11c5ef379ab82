"""Benchmark of training throughput: synchronous A2C and asynchronous A3C side by side.

Each mode trains ``--updates`` updates of ``--config`` (default ``train/configs/shipped.yaml``, the
shipped run's: random 40 x 40 m worlds at 0.2 m, 16 environments, whole explorations of up to 160
decisions) through the real
training CLI (``python -m train``) in its own subprocess, in a temporary run folder, with the test
agent and the figures off and no checkpoint until the end. The figures are the training code's
own (``summary.json``): decisions per second and updates per second from the end of the first
update (so the compile is left out; it is reported apart), wall time.

Beside them, ``--simulator-steps`` decisions of the bare simulator in the same setting (the
training config's environment, batch ``n_envs``, the nearest frontier choosing; no network, no
gradient), so the cost of the learning on top of the simulation is visible.

``--devices 1 2`` trains A2C once per device count: with 2, the training subprocess has two host
devices (a core each) and splits each batch of environments over them, as data-parallel training
does on GPUs (``n_envs`` must divide by the count).

A3C runs ``--threads`` actor-learner threads (default 2, this machine's cores), each with the A2C
batch (``n_envs`` environments) and its own copy of the parameters, so one A3C "update" is one
thread's gradient applied to the shared parameters: the same number of decisions per update as
A2C.

    python eval/bench_training.py [--config train/configs/shipped.yaml] [--updates 6] [--threads 2]
                                  [--devices 1 2] [--out results/bench_training.json]
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

# eval/harness.py, the set-up every eval script shares, loaded from beside this file (its docstring: why).
_spec = importlib.util.spec_from_file_location("harness", Path(__file__).with_name("harness.py"))
harness = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(harness)


def run_mode(
    config: Path, mode: str, updates: int, threads: int, n_envs: int | None, devices: int = 1
) -> dict:
    """Train ``updates`` updates in ``mode`` in a fresh subprocess; its ``summary.json`` plus wall time.

    ``devices`` > 1 (A2C): the subprocess gets that many host devices, over which the training code
    splits each batch of environments (data-parallel, ``jaxplore.training.distributed``)."""
    env = dict(os.environ)
    if devices > 1:
        harness.add_host_devices(devices, env=env)
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [
            sys.executable, "-m", "train", "--config", str(config), "--mode", mode, "--updates", str(updates),
            "--out", tmp, "--no-progress", "--no-plot", "--set", "train.eval_every=0",
            "--set", f"train.checkpoint_every={updates}", "--set", "train.minutes=null",
        ]  # fmt: skip
        if mode == "a3c":
            cmd += ["--threads", str(threads)]
        if n_envs is not None:
            cmd += ["--n-envs", str(n_envs)]
        clock = harness.Clock()
        done = subprocess.run(cmd, cwd=harness.REPO, capture_output=True, text=True, env=env)
        wall = clock.wall
        if done.returncode != 0:
            raise RuntimeError(f"{mode} run failed ({done.returncode}):\n{done.stderr[-3000:]}")
        summary = json.loads((Path(tmp) / "summary.json").read_text())
    summary["process_wall_s"] = wall
    return summary


def simulator_rate(config: Path, n_envs: int | None, steps: int) -> dict:
    """The bare simulator in the training's setting, in this process: ``vmap`` of ``env.step`` over
    the training's batch of environments (the nearest frontier choosing, no network, no gradient),
    ``steps`` decisions from fresh resets after one compiled warm-up step, ended by
    ``block_until_ready``. Decisions of episodes that had ended are not counted."""
    import jax
    import numpy as np

    from jaxplore.config import EnvConfig
    from jaxplore.sim import worlds
    from jaxplore.sim.env import ExplorationEnv
    from jaxplore.study import baselines
    from jaxplore.training.checkpoint import DEFAULT_ENV_FACTORY
    from jaxplore.training.config import config_from_dict
    from jaxplore.training.run import load_run_config

    factory, env_dict, train_cfg = load_run_config(config)  # the factory's name is today's
    if factory != DEFAULT_ENV_FACTORY:
        raise SystemExit(f"--simulator needs the default environment, {config} has {factory}")
    env = ExplorationEnv(config_from_dict(EnvConfig, env_dict))
    b = int(n_envs or train_cfg.n_envs)
    keys = jax.random.split(jax.random.key(0), b)
    states = jax.jit(jax.vmap(env.reset))(keys, worlds.generate_batch(keys, env.cfg))
    step = jax.jit(jax.vmap(lambda s: env.step(s, baselines.nearest(s))))
    (states, _), compile_s, _ = harness.call(step, states)
    active, wall, cpu = 0, 0.0, 0.0
    for _ in range(steps):
        (nxt, _), w, c = harness.call(step, states)
        wall += w
        cpu += c
        active += int(np.sum(np.asarray(nxt.step_count - states.step_count) > 0))
        states = nxt
    return {
        "mode": f"simulator alone (batch {b})",
        "decisions_per_s": active / wall,
        "decisions_per_cpu_s": active / cpu,
        "decisions": active,
        "compile_s": compile_s,
        "wall_s": wall,
        "chunk": env.chunk,
    }


def main(argv=None) -> int:
    ap = harness.parser(__doc__)
    ap.add_argument(
        "--config",
        type=Path,
        default=harness.REPO / "train/configs/shipped.yaml",
        help="training config (YAML)",
    )
    ap.add_argument("--updates", type=int, default=6, help="updates per mode (the first one compiles)")
    ap.add_argument("--threads", type=int, default=os.cpu_count() or 2, help="A3C actor-learner threads")
    ap.add_argument("--n-envs", type=int, default=None, help="environments per batch (default: the config's)")
    ap.add_argument("--modes", nargs="+", default=["a2c", "a3c"], choices=["a2c", "a3c"])
    ap.add_argument(
        "--simulator-steps",
        type=int,
        default=30,
        help="decisions of the bare simulator in the same setting, for comparison (0 = skip; default 30)",
    )
    ap.add_argument(
        harness.DEVICES_OPTION,
        type=int,
        nargs="+",
        default=[1],
        help="host device counts to train A2C on, one row each (e.g. 1 2: one core, then both "
        "sharing the batch); A3C runs in one process on one device",
    )
    harness.add_out_argument(ap, "bench_training.json")
    args = ap.parse_args(argv)
    if args.updates < 2:
        ap.error("--updates must be at least 2 (the first update compiles and is not timed)")
    harness.require_positive(ap, devices=args.devices, threads=args.threads)

    runs = [("a2c", d) for d in args.devices if "a2c" in args.modes] + [("a3c", 1)] * ("a3c" in args.modes)
    rows = []
    for mode, devices in runs:
        where = f" on {devices} devices" if devices > 1 else ""
        print(f"training {args.updates} {mode} updates of {args.config.name}{where} ...", flush=True)
        s = run_mode(args.config, mode, args.updates, args.threads, args.n_envs, devices)
        rows.append({
            "mode": mode + (f" ({args.threads} threads)" if mode == "a3c" else "") + where,
            "devices": devices,
            "updates": s["update"], "decisions_per_update": s["decisions_per_update"],
            "decisions_per_s": s["decisions_per_s"], "updates_per_s": s["updates_per_s"],
            "compile_s": s["compile_s"], "wall_s": s["process_wall_s"], "thread_updates": s["thread_updates"],
        })  # fmt: skip

    sim = None
    if args.simulator_steps > 0:
        print(f"the bare simulator, {args.simulator_steps} decisions ...", flush=True)
        sim = simulator_rate(args.config, args.n_envs, args.simulator_steps)

    print(
        f"\n{'mode':<26} {'decisions/s':>12} {'updates/s':>10} "
        f"{'decisions/update':>17} {'compile s':>10} {'wall s':>8}"
    )
    for r in rows:
        print(
            f"{r['mode']:<26} {r['decisions_per_s']:>12.1f} {r['updates_per_s']:>10.3f} "
            f"{r['decisions_per_update']:>17d} {r['compile_s']:>10.1f} {r['wall_s']:>8.1f}"
        )
    if sim is not None:
        print(
            f"{sim['mode']:<26} {sim['decisions_per_s']:>12.1f} {'':>10} {'':>17} {sim['compile_s']:>10.1f} "
            f"{sim['wall_s']:>8.1f}   ({sim['decisions_per_cpu_s']:.1f} per CPU s)"
        )
        for r in rows:
            print(
                f"  {r['mode']}: {r['decisions_per_s'] / sim['decisions_per_s']:.2f} "
                f"of the bare simulator's rate"
            )
    meta = harness.machine_info(
        *("config", "machine", "cpus", "load_average", "python"),
        config=str(args.config),
        machine=harness.FACTS["processor"](),
    )
    harness.write_json(args.out, {"meta": meta, "rows": rows, "simulator": sim})
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
