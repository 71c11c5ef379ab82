"""Benchmark of the robot bridge's Explorer: milliseconds per decision on one CPU thread.

Target (issue 6): one decision on a 40 x 40 m map at 0.05 m cells (800 x 800) in at most 100 ms
median, coarser planning grids allowed.

A decision is the whole ``Explorer.decide`` call a robot makes: checks, the conservative reduction
of the 0.05 m map to the planning grid, the jitted frontier / distance-field / candidate core, the
technique (the shipped policy: observation + CNN-LSTM forward + filter layer; the candidate
scorer, ``learned_scorer``, where its file is shipped; or a baseline), and the diagnostics.
Compilation is excluded from the median and reported separately: every row starts cold (compiled
functions cleared), so its first call is what a robot pays once per planning-grid shape after boot.
Stage medians come from ``Decision.stage_s``.

Maps (both 800 x 800 at 0.05 m, OccupancyGrid codes from ``LogOddsMap``):

* ``generated``: a 40 m evaluation world (``jaxplore.sim.worlds.generate``, seed 1000001) explored by
  the simulator (0.1 m, nearest-frontier technique) until 50 % coverage; along the path it drove,
  every 0.5 m, a full 682-beam URG-04LX scan with 1 cm range noise is simulated on the ground
  truth and integrated into a fixed 40 x 40 m ``LogOddsMap`` (so the map carries the log-odds
  mapper's real artefacts: cells seen by fewer than four beams stay unknown). The robot stands at
  the end of the path. Many open frontiers, as in the middle of an exploration.
* ``intel``: the Intel lab log (corrected poses) mapped by ``LogOddsMap`` for its first half, then a
  40 x 40 m window over the middle of that map cut out (``LogOddsMap.window``; unknown beyond the
  map); the robot stands where the log is at that moment.

Each (map, planning resolution, technique) runs on a fresh ``Explorer``: one call that compiles,
``--warmup`` calls, then ``--decisions`` timed calls on the same map and pose (the LSTM state and the
repeat fallback carry on between calls, as on a robot that re-plans before the map has changed).

Threads are pinned to one: ``XLA_FLAGS=--xla_cpu_multi_thread_eigen=false`` and the BLAS / OpenMP
variables are set, and the process is bound to one CPU (``os.sched_setaffinity``), before jax or
numpy is imported. Wall and CPU time are both recorded (the CPU time is less affected when other
jobs share the machine). Prints a table and writes JSON (default ``results/bench_explorer.json``).

    python eval/bench_explorer.py [--data ../shared/data] [--decisions 30] [--resolutions 0.2 0.1]
"""

from __future__ import annotations

import importlib.util
import math
import os
import warnings
from pathlib import Path

# eval/harness.py, the set-up every eval script shares, loaded from beside this file (its docstring: why).
_spec = importlib.util.spec_from_file_location("harness", Path(__file__).with_name("harness.py"))
harness = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(harness)
harness.limit_threads(xla=("--xla_cpu_multi_thread_eigen=false",))
PINNED = harness.pin_one_cpu()  # before jax starts its thread pools

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from jaxplore.bridge import BridgeWarning, LaserScan, LogOddsMap, Pose2D, read_log  # noqa: E402
from jaxplore.bridge import explorer as explorer_module  # noqa: E402
from jaxplore.bridge.explorer import Explorer, ExplorerConfig  # noqa: E402
from jaxplore.config import EnvConfig, SensorConfig  # noqa: E402
from jaxplore.sim import grid, lidar, planning, worlds  # noqa: E402
from jaxplore.sim.env import ExplorationEnv  # noqa: E402
from jaxplore.study import baselines, learned  # noqa: E402

SIDE_M = 40.0
MAP_RES = 0.05


# ----------------------------------------------------------------------------------------- maps


def generated_map(seed: int = 1_000_001, coverage: float = 0.5, max_decisions: int = 200):
    """(int8[800, 800] map, origin, robot Pose2D, info) of a half-explored generated world (docstring)."""
    cfg = EnvConfig.paper(size_m=SIDE_M, resolution_m=0.1, i_max=max_decisions)
    env = ExplorationEnv(cfg)
    key = jax.random.PRNGKey(seed)
    world = worlds.generate(key, cfg)
    state = jax.jit(env.reset)(key, world)
    step = jax.jit(env.step)

    @jax.jit
    def path_to(state, slot):
        # The path env.step drives: the same field and passable cells (the robot's own footprint
        # included), descended from the chosen candidate.
        passable = env.passable(state.belief, state.pose)
        return planning.extract_path(state.field, passable, state.candidates.rc[slot], env.max_path_cells)

    hokuyo = SensorConfig(noise_std_m=0.01)  # all 682 beams
    fov = math.radians(hokuyo.fov_deg)
    scan_at = jax.jit(lambda pose, k: lidar.scan(world.occupied, pose, hokuyo, cfg.resolution_m, key=k))
    mapper = LogOddsMap(grow=False, origin_xy=(0.0, 0.0), size_m=(SIDE_M, SIDE_M), max_jump_m=None)
    scans = 0

    def integrate(x, y, yaw):
        nonlocal scans
        ranges = np.asarray(
            scan_at(jnp.array([x, y, yaw], jnp.float32), jax.random.PRNGKey(scans)), np.float32
        )
        scan = LaserScan(
            angle_min=-fov / 2,
            angle_max=fov / 2,
            angle_increment=fov / (hokuyo.n_beams - 1),
            range_min=hokuyo.range_min_m,
            range_max=hokuyo.range_max_m,
            ranges=ranges,
            stamp=0.1 * scans,
        )
        assert mapper.integrate(scan, Pose2D(float(x), float(y), float(yaw)), stamp=0.1 * scans)
        scans += 1

    integrate(*np.asarray(state.pose, np.float64))
    decisions, travelled = 0, 0.0
    while decisions < max_decisions and not bool(state.done) and float(state.coverage) < coverage:
        slot = baselines.nearest(state)
        path, n = path_to(state, slot)
        xy = (np.asarray(path)[: int(n), ::-1] + 0.5) * cfg.resolution_m
        if len(xy) < 2:
            break
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
        for s in list(np.arange(cfg.scan_spacing_m, arc[-1], cfg.scan_spacing_m)) + [arc[-1]]:
            i = min(max(int(np.searchsorted(arc, s)), 1), len(xy) - 1)
            integrate(xy[i, 0], xy[i, 1], math.atan2(xy[i, 1] - xy[i - 1, 1], xy[i, 0] - xy[i - 1, 0]))
        state, info = step(state, slot)
        decisions += 1
        travelled = float(info.travelled_m)
    occupancy, _, origin = mapper.to_occupancy_grid()
    pose = Pose2D(*map(float, np.asarray(state.pose)))
    info = dict(
        source=f"generated world seed {seed}, simulator (0.1 m, nearest frontier) to {100 * coverage:.0f} % "
        f"coverage, 682-beam scans every 0.5 m into LogOddsMap",
        decisions=decisions,
        scans=scans,
        travelled_m=travelled,
        coverage=float(state.coverage),
    )
    return occupancy, origin, pose, info


def intel_map(path: Path, fraction: float = 0.5):
    """(int8[800, 800] map, origin, robot Pose2D, info): the Intel log's first ``fraction``, 40 m window."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BridgeWarning)
        records = [r for r in read_log(path) if r.pose is not None]
    records.sort(key=lambda r: r.stamp)  # a few stamps are out of order
    records = records[: int(len(records) * fraction)]
    mapper = LogOddsMap(max_jump_m=None)
    for r in records:
        mapper.integrate(r.scan, r.pose, r.laser_offset, stamp=r.stamp)
    pose = records[-1].pose
    cells = int(round(SIDE_M / MAP_RES))
    full, _, (ox, oy, _) = mapper.to_occupancy_grid()
    # The window over the middle of the map so far, shifted if needed to keep the robot 1 m inside.
    centre = np.array([ox + full.shape[1] * MAP_RES / 2, oy + full.shape[0] * MAP_RES / 2])
    robot = np.array([pose.x, pose.y])
    corner = np.clip(centre - SIDE_M / 2, robot - SIDE_M + 1.0, robot - 1.0)
    occupancy, corner = mapper.window(tuple(corner), (cells, cells))
    info = dict(
        source=f"Intel lab log, first {100 * fraction:.0f} % "
        f"({len(records)} scans), 40 m window over the map's middle",
        scans=len(records),
        full_map_shape=list(full.shape),
    )
    return occupancy, (corner[0], corner[1], 0.0), pose, info


# ------------------------------------------------------------------------------------- timing


def time_decisions(occupancy, origin, pose, technique: str, resolution: float, n: int, warmup: int) -> dict:
    # A cold start, as on a robot that has just booted: no compiled core or technique left over.
    explorer_module._CORES.clear()
    jax.clear_caches()
    explorer = Explorer(ExplorerConfig(technique=technique, planning_resolution_m=resolution))
    decide = lambda: explorer.decide(occupancy, MAP_RES, origin, pose)
    (first,), (first_s,), _ = harness.measure(decide, 1, block=False)
    harness.measure(decide, warmup, block=False)
    decisions, wall, cpu = harness.measure(decide, n, block=False)
    stages = [d.stage_s for d in decisions]
    wall_ms, cpu_ms = 1000 * np.asarray(wall), 1000 * np.asarray(cpu)
    return dict(
        technique=technique,
        planning_resolution_m=resolution,
        planning_shape=list(first.planning_shape),
        first_call_s=first_s,
        decisions=n,
        median_ms=float(np.median(wall_ms)),
        p90_ms=float(np.percentile(wall_ms, 90)),
        min_ms=float(wall_ms.min()),
        cpu_median_ms=float(np.median(cpu_ms)),
        stage_median_ms={k: float(1000 * np.median([s[k] for s in stages])) for k in stages[0]},
        candidates=int(len(first.candidates_xy)),
        done=bool(first.done),
        reason=first.reason,
        goal=None if first.goal is None else [first.goal.x, first.goal.y],
    )


def map_stats(occupancy: np.ndarray) -> dict:
    known = occupancy != grid.UNKNOWN
    return dict(
        shape=list(occupancy.shape),
        known_fraction=float(known.mean()),
        free_fraction=float((occupancy == grid.FREE).mean()),
    )


def build_maps(names, data: Path) -> dict:
    """name: (occupancy, origin, robot pose, info) of each map of ``names`` (module docstring)."""
    maps = {}
    for name in names:
        clock = harness.Clock()
        if name == "generated":
            occupancy, origin, pose, info = generated_map()
        else:
            log = data / "lidar" / "intel-corrected.log.gz"
            if not log.exists():
                print(f"skipping intel: {log} not found")
                continue
            occupancy, origin, pose, info = intel_map(log)
        info.update(map_stats(occupancy), built_s=clock.wall, robot=[pose.x, pose.y, pose.theta])
        maps[name] = (occupancy, origin, pose, info)
        print(
            f"map {name}: {info['source']}; {100 * info['known_fraction']:.0f} % known "
            f"(built in {info['built_s']:.0f} s)"
        )
    return maps


def time_rows(maps: dict, args) -> list[dict]:
    """``time_decisions`` of every (map, planning resolution, technique), printed as a table."""
    rows = []
    harness.print_header(
        f"{'map':<10} {'plan m':>6} {'grid':>9} {'technique':<14} {'median ms':>9} {'p90 ms':>7} "
        f"{'cpu ms':>7} {'map':>5} {'core':>6} {'choose':>6} {'other':>5} {'compile s':>9} {'cands':>5}",
        blank=True,
    )
    for name, (occupancy, origin, pose, _) in maps.items():
        for res in args.resolutions:
            for technique in args.techniques:
                r = time_decisions(occupancy, origin, pose, technique, res, args.decisions, args.warmup)
                r["map"] = name
                rows.append(r)
                st = r["stage_median_ms"]
                shape = "x".join(map(str, r["planning_shape"]))
                print(
                    f"{name:<10} {res:>6.2f} {shape:>9} {technique:<14} {r['median_ms']:>9.1f} "
                    f"{r['p90_ms']:>7.1f} {r['cpu_median_ms']:>7.1f} {st['map']:>5.1f} {st['core']:>6.1f} "
                    f"{st['choose']:>6.1f} {st['other']:>5.1f} {r['first_call_s']:>9.1f} {r['candidates']:>5}"
                )
    return rows


def default_techniques() -> list[str]:
    """The learned techniques whose shipped policy file is present (``learned.default_policy_path``),
    then ``cost``."""
    shipped = [n for n in baselines.POLICY_TECHNIQUES if learned.default_policy_path(n).exists()]
    return shipped + ["cost"]


def main(argv=None):
    parser = harness.parser(__doc__, whole=True)
    harness.add_data_argument(parser)
    harness.add_out_argument(parser, "bench_explorer.json")
    parser.add_argument("--decisions", type=int, default=30, help="timed decisions per row (default 30)")
    parser.add_argument(
        "--warmup", type=int, default=3, help="untimed decisions after the compiling one (default 3)"
    )
    parser.add_argument("--resolutions", type=float, nargs="+", default=[0.2, 0.1], help="planning cells, m")
    parser.add_argument(
        "--techniques",
        nargs="+",
        default=default_techniques(),
        help="techniques to time (default: every learned one whose shipped file is present, and cost)",
    )
    parser.add_argument("--maps", nargs="+", default=["generated", "intel"], choices=["generated", "intel"])
    args = parser.parse_args(argv)
    harness.require_positive(parser, decisions=args.decisions, resolutions=args.resolutions)
    if args.warmup < 0:
        parser.error(f"--warmup must be >= 0, got {args.warmup}")

    load_start = harness.load_average()
    maps = build_maps(args.maps, args.data)
    rows = time_rows(maps, args)
    target = 100.0
    default_res = ExplorerConfig().planning_resolution_m
    at_default = [r for r in rows if math.isclose(r["planning_resolution_m"], default_res)]
    worst = max((r["median_ms"] for r in at_default), default=float("nan"))
    print(
        f"\ntarget: one decision on a 40 x 40 m, 0.05 m map <= {target:.0f} ms median on one thread; worst "
        f"at the default planning grid ({default_res} m): "
        f"{worst:.1f} ms -> {harness.verdict(worst <= target)}"
    )
    load_end = harness.load_average()
    print(f"load average {load_start[0]:.1f} at start, {load_end[0]:.1f} at end ({os.cpu_count()} CPUs)")
    payload = dict(
        benchmark="bridge Explorer.decide, one decision on a 40 x 40 m map at 0.05 m",
        machine=harness.machine_info(
            *("platform", "processor", "python", "jax", "numpy", "cpus", "pinned", "xla_flags"),
            processor=harness.cpu_model(),  # the model name (/proc/cpuinfo), not just the architecture
            pinned=PINNED,
            load_average_start=load_start[0],
            load_average_end=load_end[0],
        ),
        target_ms=target,
        default_planning_resolution_m=default_res,
        worst_default_median_ms=worst,
        maps={name: info for name, (*_, info) in maps.items()},
        results=rows,
    )
    harness.write_json(args.out, payload)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
