"""``python -m train``: train the exploration policy with A2C or A3C (see ``--help``); and the
policy-file commands ``export-policy``, ``migrate-policy`` and ``policy-sidecar``."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

EXAMPLES = """\
examples:
  # a seconds-long smoke run on a small world
  python -m train --config train/configs/tiny.yaml

  # the paper's setting (40 x 40 m worlds, A3C with 10 actor-learner threads, lr 1e-4, gamma 0.99)
  python -m train --config train/configs/paper.yaml --out runs/paper

  # batched A2C on 40 m worlds with a one-hour wall-time budget
  python -m train --config train/configs/paper.yaml --mode a2c --n-envs 32 --minutes 60 --out runs/a2c40

  # continue a run that was stopped or killed (same config; more updates allowed)
  python -m train --out runs/a2c40 --resume --updates 5000

  # override any field of the YAML file
  python -m train --config train/configs/tiny.yaml --set train.entropy_coef=0.02 --set env.size_m=12

  # several devices (GPUs, or CPU devices forced with XLA_FLAGS): A2C splits the environment batch
  # across all of them automatically (n_envs must divide by the device count)
  XLA_FLAGS=--xla_force_host_platform_device_count=4 python -m train --config train/configs/tiny.yaml

  # two machines, one process each (the same command on both, but for --process-id; process 0
  # listens on the coordinator address and writes the files)
  python -m train --config train/configs/a2c40.yaml --coordinator 10.0.0.1:1234 \\
      --num-processes 2 --process-id 0
  python -m train --config train/configs/a2c40.yaml --coordinator 10.0.0.1:1234 \\
      --num-processes 2 --process-id 1
  # the same with environment variables, or JAX's own cluster detection (SLURM, Open MPI, TPU)
  JAXPLORE_COORDINATOR=10.0.0.1:1234 JAXPLORE_NUM_PROCESSES=2 JAXPLORE_PROCESS_ID=0 python -m train ...
  srun --ntasks=2 python -m train --config train/configs/a2c40.yaml --distributed

  # ship a run's policy: the policy file and its generated YAML sidecar (default.yaml)
  python -m train export-policy runs/a2c40 --out jaxplore/policies/default.msgpack

  # re-write an old policy file whose config lacks fields (loading refuses it) as a strict one;
  # --set gives fields whose true value is known, the rest get today's defaults (recorded in it)
  python -m train migrate-policy old.msgpack --out new.msgpack --set env.frontier.neighbourhood=8

outputs (in --out): checkpoint.msgpack (+ checkpoint.prev.msgpack, the one before), policy.msgpack
(parameters + configs, for evaluation and the robot bridge: jaxplore.training.load_policy),
train.csv, test_agent.csv (the test agent's reward and distance per episode on fixed worlds),
curves.png, config.yaml (the resolved configuration), summary.json (throughput), tb/ (TensorBoard,
only if tensorboardX is installed). An --out that already holds a run is refused unless --resume
(continue it) or --overwrite (delete its checkpoints and logs, then start afresh).

multi-device and multi-host runs: A2C only (A3C stays in one process); the same config and seed
give the same training as one device, to float rounding. --resume needs --out readable by every
process (a shared file system).

world seeds: training uses [0, 10**6) (the test agent [999000, 10**6)); evaluate on seeds >= 10**6.

exit status: 0 done (or wall-time budget spent), 2 bad arguments or configuration, 3 NaN/inf in
the loss or parameters (the last good checkpoint is kept), 130 interrupted by Ctrl-C (the last
completed update is checkpointed first).
"""

_FLAG_FIELDS = {
    "mode": "mode",
    "n_envs": "n_envs",
    "n_steps": "n_steps",
    "updates": "updates",
    "minutes": "minutes",
    "threads": "n_threads",
    "seed": "seed",
    "lr": "lr",
    "checkpoint_every": "checkpoint_every",
    "eval_every": "eval_every",
    "log_every": "log_every",
}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m train",
        description="Train the CNN-LSTM actor-critic that picks the frontier weight w (Niroui et al. 2019) "
        "with synchronous batched A2C or asynchronous A3C.",
        epilog=EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--config",
        type=Path,
        help="YAML file with 'env' (EnvConfig fields) and 'train' (TrainConfig fields) sections; "
        "e.g. train/configs/paper.yaml or tiny.yaml (default: all defaults)",
    )
    p.add_argument(
        "--mode",
        choices=["a2c", "a3c"],
        help="a2c: synchronous batched, one jitted update; a3c: asynchronous threads",
    )
    p.add_argument("--n-envs", type=int, help="environments per learner (A2C: the batch; A3C: per thread)")
    p.add_argument("--n-steps", type=int, help="decisions per rollout (default: the episode length i_max)")
    p.add_argument("--updates", type=int, help="total gradient updates (A3C: summed over threads)")
    p.add_argument("--minutes", type=float, help="wall-time budget; stops (and checkpoints) when spent")
    p.add_argument("--threads", type=int, help="A3C actor-learner threads (default: CPU count)")
    p.add_argument("--seed", type=int, help="run seed (initial parameters and the training worlds drawn)")
    p.add_argument("--lr", type=float, help="learning rate (paper: 1e-4)")
    p.add_argument("--checkpoint-every", type=int, help="updates between checkpoints")
    p.add_argument("--eval-every", type=int, help="updates between test-agent evaluations (0 = none)")
    p.add_argument("--log-every", type=int, help="updates between CSV rows")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.FIELD=VALUE",
        help="override a config field, e.g. train.gamma=0.95, env.size_m=20, "
        "train.network.lstm_features=64 (repeatable; VALUE is read as YAML)",
    )
    p.add_argument("--out", type=Path, help="run folder (default: runs/<config name>-<mode>)")
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue from the newest good checkpoint in --out (its configuration is used; "
        "only --updates, --minutes, --threads and the cadences may change)",
    )
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="start afresh in an --out that already holds a run, deleting its checkpoints and logs "
        "(without it, such a folder is refused: --resume continues it)",
    )
    p.add_argument(
        "--env-factory",
        metavar="MODULE:FUNC",
        help="build the environment with FUNC(env_dict) instead of "
        "jaxplore.sim.env.ExplorationEnv(EnvConfig(**env)) (e.g. tests.toy_env:make)",
    )
    g = p.add_argument_group(
        "several machines (jax.distributed; A2C, the batch split across every process's devices)"
    )
    g.add_argument(
        "--coordinator",
        metavar="HOST:PORT",
        help="process 0's address, the same on every process (or JAXPLORE_COORDINATOR); "
        "starts a multi-process run",
    )
    g.add_argument(
        "--num-processes", type=int, metavar="N", help="processes in the run (or JAXPLORE_NUM_PROCESSES)"
    )
    g.add_argument(
        "--process-id", type=int, metavar="I", help="this process's rank, 0..N-1 (or JAXPLORE_PROCESS_ID)"
    )
    g.add_argument(
        "--distributed",
        action="store_true",
        help="join a multi-process run; without --coordinator (or JAXPLORE_COORDINATOR), "
        "JAX detects the cluster (SLURM, Open MPI, Cloud TPU)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-plot", action="store_true", help="do not write curves.png")
    return p


def _apply_set(env_cfg: dict, train_cfg: dict, assignment: str) -> None:
    from jaxplore.config import apply_override

    apply_override({"env": env_cfg, "train": train_cfg}, assignment)


def _policy_parsers() -> dict[str, argparse.ArgumentParser]:
    out = {}
    p = out["export-policy"] = argparse.ArgumentParser(
        prog="python -m train export-policy",
        description="Write a run's policy (parameters and the whole metadata: env and training configs, "
        "versions, where it came from) to a policy file, and its YAML sidecar generated from that metadata. "
        "The source is read strictly: an old file is refused (see migrate-policy).",
    )
    p.add_argument("source", type=Path, help="run folder, checkpoint.msgpack or policy file")
    p.add_argument(
        "--out", type=Path, required=True, help="policy file to write, e.g. jaxplore/policies/default.msgpack"
    )
    p.add_argument(
        "--run", help="what to record as the run it came from (default: the run recorded in the source)"
    )
    p = out["migrate-policy"] = argparse.ArgumentParser(
        prog="python -m train migrate-policy",
        description="Re-write an old policy file whose configuration lacks fields or has unknown ones "
        "through the explicit migration: old cell-count fields converted to metres "
        "(jaxplore.config.upgrade_env_dict), --set fields filled, every other missing field given today's "
        "default, unknown ones dropped. The new file records every change (its 'migrations'), and its "
        "YAML sidecar is written beside it. OLD and --out may be the same.",
    )
    p.add_argument("old", type=Path, help="the old policy file (or checkpoint / run folder)")
    p.add_argument("--out", type=Path, required=True, help="the policy file to write")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.FIELD=VALUE",
        help="the true value of a field the old file lacks, e.g. env.frontier.neighbourhood=8 "
        "(repeatable; VALUE is read as YAML); a field the file records cannot be changed",
    )
    p.add_argument(
        "--run", help="what to record as the run it came from (default: the run recorded in the file)"
    )
    p = out["policy-sidecar"] = argparse.ArgumentParser(
        prog="python -m train policy-sidecar",
        description="(Re)generate the YAML sidecar (NAME.yaml) of a policy file "
        "from the file's own metadata.",
    )
    p.add_argument("policy", type=Path, help="the policy file")
    return out


def _parse_sets(assignments: list[str]) -> dict:
    import yaml

    out = {}
    for a in assignments:
        key, eq, raw = a.partition("=")
        if not eq or "." not in key:
            raise ValueError(f"--set expects SECTION.FIELD=VALUE with SECTION env or train, got {a!r}")
        out[key.strip()] = yaml.safe_load(raw)
    return out


def policy_main(command: str, argv: list[str]) -> int:
    """``python -m train export-policy | migrate-policy | policy-sidecar ...``; 2 on bad input."""
    from jaxplore.training import policy_files

    args = _policy_parsers()[command].parse_args(argv)
    line = shlex.join(["python", "-m", "train", command, *argv])
    try:
        if command == "policy-sidecar":
            print(f"wrote {policy_files.write_policy_sidecar(args.policy)}")
            return 0
        if command == "export-policy":
            paths = policy_files.export_policy(args.source, args.out, command=line, run=args.run)
        else:
            *paths, notes = policy_files.migrate_policy(
                args.old, args.out, _parse_sets(args.set), command=line, run=args.run
            )
            print(f"migrated {args.old}: {len(notes)} change(s)" + "".join(f"\n  {n}" for n in notes))
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print("wrote:\n" + "\n".join(f"  {p}" for p in paths))
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] in ("export-policy", "migrate-policy", "policy-sidecar"):
        return policy_main(argv[0], argv[1:])
    parser = build_parser()
    args = parser.parse_args(argv)

    # Before anything else touches JAX: jax.distributed.initialize must come first.
    from jaxplore.training import distributed

    try:
        spec = distributed.cluster_spec(args.coordinator, args.num_processes, args.process_id)
        distributed.initialize(spec, auto=args.distributed)
    except (ValueError, RuntimeError) as e:
        print(f"error: cannot join the multi-process run: {e}", file=sys.stderr)
        return 2
    import jax

    rank, n_proc = jax.process_index(), jax.process_count()
    say = print if rank == 0 else (lambda *a, **k: None)  # process 0 reports; the others train quietly

    from jaxplore.training.checkpoint import DEFAULT_ENV_FACTORY, load_checkpoint
    from jaxplore.training.config import TrainConfig, config_from_dict, config_to_dict
    from jaxplore.training.learner import NonFiniteError
    from jaxplore.training.run import load_run_config, make_env, normalise_env_config, run_training

    flags = {
        field: getattr(args, name) for name, field in _FLAG_FIELDS.items() if getattr(args, name) is not None
    }
    if args.resume and args.overwrite:
        parser.error("--resume and --overwrite exclude each other")
    try:
        if args.resume:
            if args.out is None:
                parser.error("--resume needs --out (the run folder to continue)")
            ck = load_checkpoint(args.out)
            if args.config is not None:
                say(
                    f"note: --resume uses the configuration stored in {ck.path}; "
                    f"--config {args.config} is ignored"
                )
            env_factory, env_config = ck.env_factory, ck.env_config
            train_dict = config_to_dict(ck.train_cfg)
            env_dict = dict(env_config)
            for s in args.set:
                _apply_set(env_dict, train_dict, s)
            train_dict.update(flags)
            cfg = config_from_dict(TrainConfig, train_dict)
            if env_dict != env_config:
                raise ValueError("--resume cannot change the environment's configuration (--set env.*)")
            say(f"resuming {args.out} from update {ck.update} of {cfg.updates}")
        else:
            if args.config is not None:
                env_factory, env_config, cfg = load_run_config(args.config)
            else:
                env_factory, env_config, cfg = (
                    DEFAULT_ENV_FACTORY,
                    normalise_env_config(DEFAULT_ENV_FACTORY, {}),
                    TrainConfig(),
                )
            if args.env_factory:
                env_factory = args.env_factory
                env_config = {} if args.config is None else env_config
            train_dict = config_to_dict(cfg)
            env_dict = dict(env_config)
            for s in args.set:
                _apply_set(env_dict, train_dict, s)
            train_dict.update(flags)
            cfg = config_from_dict(TrainConfig, train_dict)
            env_config = normalise_env_config(env_factory, env_dict)
        if args.env_factory and args.resume and args.env_factory != env_factory:
            raise ValueError(f"--env-factory {args.env_factory} differs from the checkpoint's {env_factory}")
        out = args.out or Path("runs") / f"{args.config.stem if args.config else 'default'}-{cfg.mode}"
        env = make_env(env_factory, env_config)
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2

    mode = (
        f"A3C with {cfg.threads} threads x {cfg.n_envs} envs"
        if cfg.mode == "a3c"
        else f"A2C with {cfg.n_envs} envs"
    )
    if cfg.mode == "a2c" and (jax.device_count() > 1 or n_proc > 1):
        mode += f", data-parallel over {jax.device_count()} devices in {n_proc} process(es)"
    say(f"training {mode}, {cfg.updates} updates -> {out}")
    try:
        result = run_training(
            env, cfg, out, env_config=env_config, env_factory=env_factory, resume=args.resume,
            overwrite=args.overwrite, progress=not args.no_progress, plot=not args.no_plot,
        )  # fmt: skip
    except (FileExistsError, NotADirectoryError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except NonFiniteError as e:
        print(f"error: {e}", file=sys.stderr)
        return 3
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    s = result.summary
    if rank != 0:
        print(f"process {rank} of {n_proc}: {result.update} updates done (process 0 wrote the files)")
        return 130 if result.stopped_by == "interrupted" else 0
    how = {
        "minutes": "wall-time budget spent",
        "interrupted": "interrupted (checkpoint saved; --resume continues)",
    }.get(result.stopped_by, "done")
    print(f"{how}: {result.update} updates, {s['wall_s_session']:.1f} s this session "
          f"(compile {s['compile_s'] or 0:.1f} s), {s['decisions_per_s']:.1f} decisions/s, "
          f"{s['updates_per_s']:.2f} updates/s")  # fmt: skip
    if s.get("thread_updates"):
        print(f"updates per A3C thread (this session): {s['thread_updates']}")
    print("wrote:")
    for name, path in result.files.items():
        print(f"  {name:10s} {path}")
    return 130 if result.stopped_by == "interrupted" else 0


if __name__ == "__main__":
    sys.exit(main())
