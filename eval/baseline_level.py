"""When did a training run reach the baselines? ``python eval/baseline_level.py RUN_DIR``.

The test agent of a run (``test_agent.csv``) plays the current policy deterministically on fixed
monitoring worlds (seeds 999,000 + i) with the run's own environment config (``config.yaml``:
i_max, D_h) and logs the paper's reward (6). This script plays the baselines on exactly those
worlds and episodes, and reports for each the first logged update (and wall time) at which the
policy's mean reward over the worlds reached the baseline's. Prints a table and writes
``baseline_level.json`` into the run folder (or ``--out``).
"""

from __future__ import annotations

import csv
import importlib.util
import sys
from collections import defaultdict
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import yaml

from jaxplore.config import EnvConfig
from jaxplore.sim.env import ExplorationEnv
from jaxplore.study import baselines
from jaxplore.training.config import config_from_dict
from jaxplore.training.learner import monitor_world_keys

# eval/harness.py, the set-up every eval script shares, loaded from beside this file (its docstring: why).
_spec = importlib.util.spec_from_file_location("harness", Path(__file__).with_name("harness.py"))
harness = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(harness)

DEFAULT_BASELINES = ("hybrid_75_25", "hybrid_50_50", "hybrid_25_75", "cost", "utility")


def baseline_rewards(env: ExplorationEnv, names, n_worlds: int) -> dict[str, np.ndarray]:
    """float[n_worlds] eq. (6) reward of each baseline on the test agent's worlds, i_max decisions."""
    keys = monitor_world_keys(n_worlds)
    out = {}
    for name in names:
        technique = baselines.get_technique(name, env.cfg.resolution_m)

        def episode(key, technique=technique):
            # As the test agent: reset with the world key, i_max decisions, eq. 6 summed over the
            # steps (it is non-zero only on the last; a finished episode's state stays as it is).
            def body(carry, i):
                state, reward, finished = carry
                state, info = env.step(state, technique(state, jax.random.fold_in(key, i)))
                return (state, reward + jnp.where(finished, 0.0, info.reward), finished | info.done), None

            init = (env.reset(key), jnp.float32(0.0), jnp.bool_(False))
            (_, reward, _), _ = jax.lax.scan(body, init, jnp.arange(env.cfg.i_max))
            return reward

        out[name] = np.asarray(jax.jit(jax.vmap(episode))(keys))
    return out


def policy_curve(test_csv: Path) -> list[tuple[int, float, float]]:
    """[(update, wall_s, mean reward over the monitoring worlds)] from a run's test_agent.csv."""
    rows = defaultdict(list)
    wall = {}
    with open(test_csv, newline="") as f:
        for row in csv.DictReader(f):
            u = int(row["update"])
            rows[u].append(float(row["reward"]))
            wall[u] = float(row["wall_s"])
    return [(u, wall[u], float(np.mean(r))) for u, r in sorted(rows.items())]


def main(argv=None) -> int:
    p = harness.parser(__doc__, epilog="example: python eval/baseline_level.py runs/shipped")
    p.add_argument("run", type=Path, help="a training run folder (config.yaml, test_agent.csv)")
    p.add_argument("--baselines", nargs="+", default=list(DEFAULT_BASELINES), help="baseline names")
    p.add_argument("--out", type=Path, default=None, help="JSON path (default RUN/baseline_level.json)")
    args = p.parse_args(argv)
    config_path, test_csv = args.run / "config.yaml", args.run / "test_agent.csv"
    for path in (config_path, test_csv):
        if not path.is_file():
            print(f"error: {path} not found (is {args.run} a training run folder?)", file=sys.stderr)
            return 2
    data = yaml.safe_load(config_path.read_text())
    env = ExplorationEnv(config_from_dict(EnvConfig, data["env"]))
    curve = policy_curve(test_csv)
    if not curve:
        print(f"error: {test_csv} has no test-agent rows yet", file=sys.stderr)
        return 2
    n_worlds = int(data["train"]["n_eval_worlds"])
    levels = baseline_rewards(env, args.baselines, n_worlds)
    result = {
        "run": str(args.run),
        "n_worlds": n_worlds,
        "policy": [dict(update=u, wall_s=w, reward=r) for u, w, r in curve],
        "baselines": {},
    }
    print(
        f"test agent: {n_worlds} worlds, {env.cfg.i_max} decisions, D_h = {env.cfg.horizon_m:.0f} m; policy "
        f"reward {curve[0][2]:.3f} (update {curve[0][0]}) -> {curve[-1][2]:.3f} (update {curve[-1][0]})"
    )
    print(f"{'baseline':<14} {'reward':>7}  {'first update >=':>15}  {'wall time':>9}")
    for name, rewards in levels.items():
        level = float(rewards.mean())
        reached = next(((u, w) for u, w, r in curve if r >= level), None)
        result["baselines"][name] = {
            "reward": level,
            "per_world": rewards.tolist(),
            "reached_update": reached and reached[0],
            "reached_wall_s": reached and reached[1],
        }
        when = f"{reached[0]:>15}  {reached[1] / 60:8.1f}m" if reached else f"{'not reached':>15}  {'-':>9}"
        print(f"{name:<14} {level:7.3f}  {when}")
    out = args.out or args.run / "baseline_level.json"
    harness.write_json(out, result, indent=1)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
