"""How often the robot's body overlaps a true obstacle where it stops, with random choices.

    python eval/body_overlap.py --episodes 24 --size 16 --out results/body_overlap

For each resolution, ``--episodes`` random 16 m worlds are explored with uniformly random valid
candidates for up to ``--decisions`` decisions; at every stop the exact clearance from the robot's
pose to every truly occupied cell (each cell its whole square) is compared with the robot radius.
The body rule (``jaxplore.sim.grid.footprint_offsets``) makes the count 0; before it, the same
measurement found 181 of 962 stops overlapping at 0.2 m and 138 at 0.1 m. Prints a table and
writes ``body_overlap.json``.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxplore.config import EnvConfig, SensorConfig
from jaxplore.sim.env import ExplorationEnv

# eval/harness.py, the set-up every eval script shares, loaded from beside this file (its docstring: why).
_spec = importlib.util.spec_from_file_location("harness", Path(__file__).with_name("harness.py"))
harness = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(harness)


def clearance_m(occupied: np.ndarray, xy: np.ndarray, resolution: float) -> float:
    """Exact distance (m) from the point ``xy`` (x, y metres) to the nearest occupied cell's square."""
    rows, cols = np.nonzero(occupied)
    x0, y0 = cols * resolution, rows * resolution
    dx = np.maximum(np.maximum(x0 - xy[0], xy[0] - (x0 + resolution)), 0.0)
    dy = np.maximum(np.maximum(y0 - xy[1], xy[1] - (y0 + resolution)), 0.0)
    return float(np.sqrt(dx**2 + dy**2).min())


def measure(resolution: float, args) -> dict:
    cfg = EnvConfig(
        size_m=args.size,
        resolution_m=resolution,
        i_max=args.decisions,
        sensor=SensorConfig.hokuyo_urg04lx(decimation=4),
    )
    env = ExplorationEnv(cfg)
    reset, step = jax.jit(env.reset), jax.jit(env.step)
    rng = np.random.default_rng(args.seed)
    stops = overlapping = 0
    worst = np.inf
    clock = harness.Clock()
    for episode in range(args.episodes):
        state = reset(jax.random.PRNGKey(args.seed * 1000 + episode))
        occupied = np.asarray(state.world.occupied)
        while not bool(state.done):
            valid = np.flatnonzero(np.asarray(state.candidates.valid))
            state, _ = step(state, jnp.int32(rng.choice(valid)))
            gap = clearance_m(occupied, np.asarray(state.pose[:2], np.float64), resolution)
            stops += 1
            overlapping += gap <= cfg.robot_radius_m
            worst = min(worst, gap)
    return {
        "resolution_m": resolution,
        "episodes": args.episodes,
        "stops": stops,
        "overlapping_stops": int(overlapping),
        "smallest_clearance_m": worst,
        "robot_radius_m": cfg.robot_radius_m,
        "wall_s": clock.wall,
    }


def main(argv=None) -> int:
    parser = harness.parser(__doc__)
    parser.add_argument("--episodes", type=int, default=24, help="random episodes per resolution")
    parser.add_argument("--size", type=float, default=16.0, help="world side, metres")
    parser.add_argument("--decisions", type=int, default=20, help="decisions per episode at most")
    parser.add_argument("--resolutions", type=float, nargs="+", default=[0.1, 0.2])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("results/body_overlap"))
    args = parser.parse_args(argv)
    rows = [measure(res, args) for res in args.resolutions]
    print(
        f"{'resolution':>10} {'stops':>6} {'overlapping':>12} "
        f"{'smallest clearance (m)':>23} {'radius (m)':>10}"
    )
    for r in rows:
        print(
            f"{r['resolution_m']:>10.2f} {r['stops']:>6d} {r['overlapping_stops']:>12d} "
            f"{r['smallest_clearance_m']:>23.3f} {r['robot_radius_m']:>10.2f}"
        )
    print(f"wrote {harness.write_json(args.out / 'body_overlap.json', rows)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
