"""The ``jaxplore`` command line: run, compare, scale (and replay for real logs).

Examples::

    jaxplore run                               # the shipped policy vs the baselines in one fresh 40 m world
    jaxplore compare --worlds 50 --out results/compare
    jaxplore compare --maps ../shared/data/maps/dungeon --worlds 10 --out results/dungeon
    jaxplore scale --worlds 30 --sizes 20 40 60 80 --out results/scale
    jaxplore replay ../shared/data/lidar/intel-corrected.log.gz --out results/replay_intel

Every command prints where it wrote its results; long ones show a progress bar with an ETA.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from jaxplore.config import SENSOR_PRESETS

PAPER_COVERAGE = {20.0: 0.984, 60.0: 0.981, 80.0: 0.976}

POLICY_FLAGS = {"learned": "--policy", "learned_scorer": "--scorer-policy"}
"""The flag that gives each learned technique of the registry (``baselines.POLICY_TECHNIQUES``)
its policy file; without it the technique's shipped file (``learned.default_policy_path``)."""


def env_config(size_m: float, resolution_m: float, decimation: int = 4, sensor: str = "hokuyo", overrides=()):
    """The evaluation config of the study commands (``run``, ``compare``, ``scale``).

    A ``size_m`` world at ``resolution_m`` cells seen by the ``sensor`` preset
    (``SensorConfig.preset``: ``hokuyo`` or ``lidar360``, every ``decimation``-th beam), then each
    ``ENV.FIELD=VALUE`` of ``overrides`` (``--set``; e.g. ``env.sensor.range_max_m=8``), built
    strictly: an unknown field is an error naming it. Every length in it is metric, so
    observation regions are 1 m wide (``ObservationConfig.region_m``, the paper's 10 cells of
    0.1 m) and frontier blocks 0.4 m at any resolution: a policy sees the same picture of the map
    at 0.1 m or 0.2 m cells.
    """
    import dataclasses

    from jaxplore.config import EnvConfig, SensorConfig, apply_override
    from jaxplore.training.config import config_from_dict

    cfg = EnvConfig(size_m=size_m, resolution_m=resolution_m, sensor=SensorConfig.preset(sensor, decimation))
    if not overrides:
        return cfg
    data = dataclasses.asdict(cfg)
    for assignment in overrides:
        apply_override({"env": data}, assignment)
    return config_from_dict(EnvConfig, data, strict=True)


def _study_env(args, size_m: float):
    """``env_config`` from a study command's flags (``--resolution --decimation --sensor --set``)."""
    return env_config(size_m, args.resolution, args.decimation, args.sensor, args.set)


def _settings(args) -> dict:
    """The sensor preset and the ``--set`` overrides, as a study's results record them."""
    return {"sensor_preset": args.sensor, "overrides": list(args.set)}


def _decision_cap(args, size_m: float) -> int:
    """``--max-decisions``, or the area-dependent default ``evaluation.decision_cap``."""
    from jaxplore.study import evaluation

    return evaluation.decision_cap(size_m) if args.max_decisions is None else args.max_decisions


def _policy_paths(args) -> dict:
    """``{technique: path or None}``: the policy file each ``POLICY_FLAGS`` flag gave."""
    return {name: getattr(args, flag[2:].replace("-", "_"), None) for name, flag in POLICY_FLAGS.items()}


def _techniques(names, cfg, policy_paths, migrate_policy: bool = False):
    """Choosers by name; every learned technique asked for loads its policy file.

    ``policy_paths`` maps a learned technique to its file (``_policy_paths``; a missing or None
    entry: the shipped file); a plain path stands for ``learned``'s. The policy observes through an
    environment of the evaluation's own config, so its 3 x 64 x 64 input is built at the resolution
    it runs at. A policy file is loaded strictly (an old one whose config lacks fields is refused,
    naming them) unless ``migrate_policy``, and must hold the kind of policy its technique runs.
    """
    from jaxplore.sim.env import ExplorationEnv
    from jaxplore.study import evaluation, learned
    from jaxplore.study.baselines import TECHNIQUES

    if not isinstance(policy_paths, dict):
        policy_paths = {"learned": policy_paths}
    extra = {}
    for name in names:
        if name not in TECHNIQUES or not TECHNIQUES[name].needs_policy:
            continue  # a built-in technique, or an unknown name that resolve_techniques names
        path = learned.policy_path(name, policy_paths.get(name))
        if not path.exists():
            raise SystemExit(
                f"error: no policy file at {path} for {name!r}; train one (docs/training.md) "
                f"or pass {POLICY_FLAGS[name]} PATH"
            )
        loaded = learned.load_technique(name, path, env=ExplorationEnv(cfg), migrate=migrate_policy)
        extra[name] = loaded.chooser
    return evaluation.resolve_techniques(names, cfg.resolution_m, extra)


def _progress(total: int, desc: str):
    from tqdm import tqdm

    bar = tqdm(total=total, desc=desc, unit="episode", dynamic_ncols=True, file=sys.stderr)
    return bar, bar.update


def _run_study(args, cfg, choosers, reference, desc: str, *, seeds=None, worlds=None, size_m=None, **options):
    """``evaluation.compare`` of ``choosers`` in ``seeds`` or ``worlds`` under a progress bar ``desc``.

    Adds the common flags: ``--victims`` and the decision cap of a ``size_m`` world (default
    ``cfg.size_m``). ``options`` are compare's other keywords (batch size, bootstrap resamples...).
    """
    from jaxplore.study import evaluation

    n_worlds = len(worlds) if worlds is not None else len(seeds)
    bar, update = _progress(n_worlds * len(choosers), desc)
    study = evaluation.compare(
        cfg,
        choosers,
        reference,
        seeds=seeds,
        worlds=worlds,
        max_decisions=_decision_cap(args, cfg.size_m if size_m is None else size_m),
        n_victims=args.victims,
        progress=update,
        **options,
    )
    bar.close()
    return study


def _default_names(args) -> list[str]:
    if args.techniques:
        return list(args.techniques)
    # Every registered technique (imported here: the registry's module pulls in jax).
    from jaxplore.study import learned
    from jaxplore.study.baselines import POLICY_TECHNIQUES, TECHNIQUES

    names = list(TECHNIQUES)
    paths = _policy_paths(args)
    for name in POLICY_TECHNIQUES:
        # A learned technique whose file is absent is left out, unless it was asked for by name
        # (as the reference) or by its file.
        if (
            name != args.reference
            and paths.get(name) is None
            and not learned.default_policy_path(name).exists()
        ):
            names.remove(name)
    return names


def cmd_compare(args) -> int:
    from jaxplore.sim import worlds
    from jaxplore.study import evaluation, report

    names = _default_names(args)
    reference = args.reference if args.reference in names else names[0]
    if args.reference not in names:
        print(f"note: reference {args.reference!r} not evaluated; using {reference!r}", file=sys.stderr)
    if args.maps:
        map_paths = worlds.maps.find_maps(args.maps)
        cfg = _study_env(args, args.map_size_m)
        loaded = []
        for path in map_paths:
            if args.worlds and len(loaded) >= args.worlds:
                break
            try:
                loaded.append(worlds.maps.load_map_for(path, cfg))
            except ValueError as err:
                print(f"warning: skipping {path}: {err}", file=sys.stderr)
        if not loaded:
            raise ValueError(
                f"none of the maps in {' '.join(args.maps)} could be loaded into a {cfg.size_m} m world"
            )
        world_list, world_names = [w for w, _ in loaded], [n for _, n in loaded]
        seeds = None
    else:
        cfg = _study_env(args, args.size)
        seeds = evaluation.check_eval_seeds(evaluation.default_eval_seeds(args.worlds, args.seed_start))
        world_list, world_names = None, None
    choosers = _techniques(names, cfg, _policy_paths(args), args.migrate_policy)
    t0 = time.perf_counter()
    study = _run_study(
        args,
        cfg,
        choosers,
        reference,
        "compare",
        seeds=seeds,
        worlds=world_list,
        world_names=world_names,
        batch_size=args.batch,
        n_resamples=args.bootstrap,
        workers=args.workers,
    )
    study.config["wall_s"] = time.perf_counter() - t0
    study.config.update(_settings(args))
    paths = report.write_study(study, Path(args.out))
    paths["exploration"] = Path(args.out) / "exploration.png"
    report.plot_exploration(study, paths["exploration"], cfg)
    if args.animate is not None:
        paths["movie"] = _write_movie(args, study, cfg, world_list[0] if world_list else None)
    print(report.study_markdown(study))
    print(f"took {study.config['wall_s']:.0f} s; wrote:")
    for path in paths.values():
        print(f"  {path}")
    return 0


def cmd_run(args) -> int:
    """The main job: every technique in one fresh world, with a picture of the reference's run."""
    from jaxplore.study import evaluation, report

    names = _default_names(args)
    reference = next((n for n in ("learned", "hybrid_75_25") if n in names), names[0])
    cfg = _study_env(args, args.size)
    seed = args.seed if args.seed is not None else evaluation.EVAL_SEED_START + int(time.time()) % 1_000_000
    seeds = evaluation.check_eval_seeds([seed])
    choosers = _techniques(names, cfg, _policy_paths(args), args.migrate_policy)
    desc = f"run (world seed {seed})"
    study = _run_study(args, cfg, choosers, reference, desc, seeds=seeds, batch_size=1, n_resamples=200)
    study.config.update(_settings(args))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    figure = out / "exploration.png"
    report.plot_exploration(study, figure, cfg)
    report.plot_coverage_vs_distance(study, out / "coverage_vs_distance.png")
    report.atomic_write_text(out / "results.json", json.dumps(study.to_dict(), indent=1))
    rows = report.summary_rows(study)
    print(
        f"world seed {seed}, {cfg.size_m:.0f} x {cfg.size_m:.0f} m "
        f"at {cfg.resolution_m} m; D_h = {reference}'s distance"
    )
    print(f"{'technique':<14} {'objective':>9} {'coverage':>9} {'distance':>9} {'decisions':>9}")
    for row, name in zip(rows, study.techniques):
        ep = study.results[name][0]
        print(
            f"{name:<14} {ep.normalised_objective:9.3f} {100 * row['final_coverage']:8.1f}% "
            f"{row['travelled_m']:8.1f}m {row['decisions']:9.0f}"
        )
    print(f"wrote {figure}, {out / 'coverage_vs_distance.png'}, {out / 'results.json'}")
    if args.animate is not None:
        print(f"wrote {_write_movie(args, study, cfg)}")
    return 0


def _write_movie(args, study, cfg, world=None) -> Path:
    """``--animate [FILE]``: the movie of the study's first world (``jaxplore.study.animation``), by
    default ``<out>/exploration.gif``; returns its path."""
    from jaxplore.study import animation

    path = Path(args.animate) if args.animate else Path(args.out) / "exploration.gif"
    print(f"replaying the first world's episodes for the movie {path} ...", file=sys.stderr)
    return animation.animate_study(study, cfg, path, world=world)


def cmd_scale(args) -> int:
    from jaxplore.study import evaluation, report

    technique = args.technique
    rows, examples = [], []
    # Every size's config (and the policy at it) before the first study: a bad size is named at
    # once, not after the sizes before it have run.
    configs = [(size, _study_env(args, size)) for size in args.sizes]
    for size, cfg in configs:
        choosers = _techniques([technique], cfg, _policy_paths(args), args.migrate_policy)
        seeds = evaluation.default_eval_seeds(args.worlds, args.seed_start + int(size) * 10_000)
        study = _run_study(
            args,
            cfg,
            choosers,
            technique,
            f"scale {size:.0f} m",
            seeds=seeds,
            size_m=size,
            batch_size=args.batch,
            n_resamples=200,
        )
        eps = study.results[technique]
        examples.append((cfg, eps[0]))
        decisions = sum(e.n_steps for e in eps)
        rows.append(
            {
                "size_m": size,
                "worlds": len(eps),
                "final_coverage": float(sum(e.final_coverage for e in eps) / len(eps)),
                "paper_coverage": PAPER_COVERAGE.get(float(size)),
                "travelled_m": float(sum(e.travelled_m for e in eps) / len(eps)),
                "decisions": decisions / len(eps),
                "wall_s_per_decision": sum(e.wall_s for e in eps) / max(decisions, 1),
            }
        )
    out = Path(args.out)
    lines = [
        f"| world | worlds | coverage ({technique}) | paper "
        f"(A3C) | distance (m) | decisions | wall s / decision |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        paper = "-" if r["paper_coverage"] is None else f"{100 * r['paper_coverage']:.1f} %"
        lines.append(
            f"| {r['size_m']:.0f} x {r['size_m']:.0f} m | {r['worlds']} | {100 * r['final_coverage']:.1f} % "
            f"| {paper} | {r['travelled_m']:.1f} | {r['decisions']:.1f} | {r['wall_s_per_decision']:.4f} |"
        )
    table = "\n".join(lines) + "\n"
    report.atomic_write_text(
        out / "scale.json", json.dumps({"technique": technique, **_settings(args), "rows": rows}, indent=1)
    )
    report.atomic_write_text(out / "scale.md", table)
    report.plot_size_examples(examples, out / "examples.png", technique)
    print(table)
    print(
        f"wrote {out / 'scale.json'}, {out / 'scale.md'} and "
        f"{out / 'examples.png'} (one world of each size, paper Fig. 5)"
    )
    return 0


def cmd_replay(args) -> int:
    from tqdm import tqdm

    from jaxplore.bridge.replay import replay
    from jaxplore.study import learned
    from jaxplore.study.baselines import technique_spec

    technique = args.technique
    policy = _policy_paths(args).get(technique)
    if technique_spec(technique).needs_policy and policy is None:
        if not learned.default_policy_path(technique).exists():
            print(
                f"note: no shipped policy for {technique!r} yet; replaying with the 'cost' technique",
                file=sys.stderr,
            )
            technique = "cost"
    bar = tqdm(desc=f"replay {Path(args.log).name}", unit="scan", dynamic_ncols=True, file=sys.stderr)
    result = replay(
        args.log,
        args.out,
        decide_every=args.every,
        technique=technique,
        policy_path=policy,
        resolution_m=args.map_resolution,
        max_scans=args.max_scans,
        progress=bar.update,
    )
    bar.close()
    lat = np.median(result.latencies_s[1:]) if len(result.latencies_s) > 1 else float("nan")
    print(
        f"{result.scans} scans, {result.integrated} mapped, {result.decisions} decisions "
        f"(median {1000 * lat:.1f} ms after the first), {len(result.goals)} goals"
    )
    print("wrote:")
    for path in result.paths.values():
        print(f"  {path}")
    return 0


def _add_common(p, *, size=True):
    if size:
        p.add_argument(
            "--size",
            type=float,
            default=40.0,
            help="world side in metres (default 40, the paper's training size)",
        )
    p.add_argument(
        "--resolution", type=float, default=0.1, help="grid cell in metres (default 0.1; run: 0.2)"
    )
    p.add_argument(
        "--decimation",
        type=int,
        default=4,
        help="simulate every k-th of the Hokuyo's 682 beams (default 4: 171 beams)",
    )
    p.add_argument(
        "--max-decisions",
        type=int,
        default=None,
        help="cap on decisions per episode (default 300 up to "
        "40 m worlds, growing with the area beyond: evaluation.decision_cap)",
    )
    p.add_argument(
        "--sensor",
        choices=SENSOR_PRESETS,
        default="hokuyo",
        help="laser preset: hokuyo (the paper's URG-04LX, "
        "240 deg, 5.6 m; default) or lidar360 (360 deg, 720 beams, 8 m); --decimation thins its beams",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="env.FIELD=VALUE",
        help="override an environment "
        "field after --sensor, e.g. env.sensor.range_max_m=8 or env.robot_radius_m=0.2 (repeatable; VALUE "
        "is read as YAML; recorded in the results)",
    )
    p.add_argument("--victims", type=int, default=10, help="victims placed per world (default 10)")
    _add_policy_flags(p)
    p.add_argument(
        "--migrate-policy",
        action="store_true",
        help="load an old policy file whose config lacks fields (or has unknown ones) with today's defaults, "
        "warning what was filled; default: refuse it, naming the fields",
    )


def _add_policy_flags(p) -> None:
    """``POLICY_FLAGS``: a policy file for each learned technique."""
    p.add_argument(
        POLICY_FLAGS["learned"],
        default=None,
        metavar="PATH",
        help="policy file (or run folder) for 'learned', the w-policy (default: the shipped one)",
    )
    p.add_argument(
        POLICY_FLAGS["learned_scorer"],
        default=None,
        metavar="PATH",
        help="policy file (or run folder) for 'learned_scorer', the candidate scorer (default: the "
        "shipped one, jaxplore/policies/scorer.msgpack, if present)",
    )


_COMMANDS = {
    # name: (the one-line help in the command list, the description of its own --help)
    "run": (
        "the main job: shipped policy vs baselines in one fresh world, with figures",
        "Explore one fresh random world with the shipped policy and every baseline "
        "from the same start; write a picture of the run and print the results.\n\n"
        "example: jaxplore run --size 40 --seed 1000123 --out out/run",
    ),
    "compare": (
        "the paper's comparison study with statistics and figures",
        "Run every technique in the same worlds from the same start poses and write "
        "JSON, a Markdown table and the paper's figures.\n\n"
        "examples:\n  jaxplore compare --worlds 50 --out results/compare\n"
        "  jaxplore compare --techniques cost hybrid_75_25 --reference hybrid_75_25 --worlds 10\n"
        "  jaxplore compare --maps ../shared/data/maps/dungeon --out results/dungeon",
    ),
    "scale": (
        "the scalability study: coverage on 20-80 m worlds",
        "Coverage, distance and decisions of one technique on worlds of several sizes, "
        "next to the paper's numbers.\n\nexample: jaxplore scale --worlds 30 --sizes 20 40 60 80",
    ),
    "replay": (
        "stream a real laser log through mapping and decisions",
        "Map a real log (CARMEN, Mines .dat, ROS1/ROS2 bag) with the log-odds mapper and "
        "ask the explorer every N scans where it would send the robot; write the map "
        "(PNG, map_server YAML + PGM), an overlay of trajectory and goals, and a JSON "
        "of decision latencies.\n\nexample: jaxplore replay "
        "../shared/data/lidar/intel-corrected.log.gz --out results/replay_intel --every 20",
    ),
}
"""The subcommands' texts: ``(help, description)``; a description keeps its line breaks."""


def _add_command(sub, name: str) -> argparse.ArgumentParser:
    """Subcommand ``name`` with its texts from ``_COMMANDS``."""
    help, description = _COMMANDS[name]
    return sub.add_parser(
        name, help=help, description=description, formatter_class=argparse.RawDescriptionHelpFormatter
    )


def _add_out(p, default: str) -> None:
    p.add_argument("--out", default=default, help=f"output folder (default {default})")


def _add_animate(p, subject: str = "") -> None:
    """``--animate [FILE]``: a movie of ``subject`` (e.g. " of the first world"), one frame per decision."""
    p.add_argument(
        "--animate",
        nargs="?",
        const="",
        default=None,
        metavar="FILE",
        help=f"also write a movie{subject}, one frame per decision: FILE.gif, or FILE.mp4 with ffmpeg on "
        "PATH (default FILE: OUT/exploration.gif)",
    )


def _add_worlds(p, default: int, help: str, seed_start: int) -> None:
    """``--worlds`` and ``--seed-start`` of the studies on random worlds."""
    p.add_argument("--worlds", type=int, default=default, help=help)
    p.add_argument("--seed-start", type=int, default=seed_start, help="first evaluation seed (>= 1000000)")


def _add_batch(p, default: int) -> None:
    p.add_argument("--batch", type=int, default=default, help=f"episodes run together (default {default})")


def _add_run(sub) -> None:
    p = _add_command(sub, "run")
    _add_common(p)
    p.add_argument(
        "--seed", type=int, default=None, help=">= 1000000 (evaluation range); default: from the clock"
    )
    p.add_argument("--techniques", nargs="+", default=None, help="technique names (default: all)")
    p.add_argument("--reference", default="learned", help=argparse.SUPPRESS)
    _add_out(p, "out/run")
    _add_animate(p)
    # The shipped policy was trained at 0.2 m cells; the main job runs there by default (4x faster).
    p.set_defaults(func=cmd_run, resolution=0.2)


def _add_compare(sub) -> None:
    p = _add_command(sub, "compare")
    _add_common(p)
    _add_worlds(p, 50, "number of worlds (default 50; with --maps: at most this many maps)", 1_000_000)
    p.add_argument(
        "--techniques",
        nargs="+",
        default=None,
        help="technique names (default: learned and learned_scorer where their files are shipped or "
        "given, and all baselines)",
    )
    p.add_argument("--reference", default="learned", help="technique whose distance is D_h (default learned)")
    p.add_argument("--maps", nargs="+", default=None, help="map files or folders instead of random worlds")
    p.add_argument(
        "--map-size-m",
        type=float,
        default=80.0,
        help="square simulator world that maps are padded into (default 80)",
    )
    _add_batch(p, 16)
    p.add_argument(
        "--workers", type=int, default=2, help="techniques run at once, one thread each (default 2)"
    )
    p.add_argument(
        "--bootstrap", type=int, default=10_000, help="bootstrap resamples for the CIs (default 10000)"
    )
    _add_out(p, "results/compare")
    _add_animate(p, " of the first world")
    p.set_defaults(func=cmd_compare)


def _add_scale(sub) -> None:
    p = _add_command(sub, "scale")
    _add_common(p, size=False)
    p.add_argument(
        "--sizes", type=float, nargs="+", default=[20.0, 40.0, 60.0, 80.0], help="world sides in metres"
    )
    _add_worlds(p, 30, "worlds per size (default 30)", 2_000_000)
    p.add_argument(
        "--technique",
        default="learned",
        help="technique to run: learned (default), learned_scorer or a baseline",
    )
    _add_batch(p, 8)
    _add_out(p, "results/scale")
    p.set_defaults(func=cmd_scale)


def _add_replay(sub) -> None:
    p = _add_command(sub, "replay")
    p.add_argument("log", help="the log file (or ROS2 bag folder)")
    _add_out(p, "results/replay")
    p.add_argument("--every", type=int, default=20, help="decide every N mapped scans (default 20)")
    p.add_argument(
        "--technique",
        default="learned",
        help="learned (default, the shipped w-policy), learned_scorer (the candidate scorer) or a baseline "
        "name; a learned one without its shipped file falls back to cost",
    )
    _add_policy_flags(p)
    p.add_argument("--map-resolution", type=float, default=0.05, help="map cell in metres (default 0.05)")
    p.add_argument("--max-scans", type=int, default=None, help="stop after this many scans")
    p.set_defaults(func=cmd_replay)


def build_parser() -> argparse.ArgumentParser:
    """The ``jaxplore`` parser: the subcommands run, compare, scale and replay."""
    parser = argparse.ArgumentParser(
        prog="jaxplore", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for add in (_add_run, _add_compare, _add_scale, _add_replay):
        add(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        args = parser.parse_args(["run"] + list(argv or []))
    try:
        return args.func(args)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
