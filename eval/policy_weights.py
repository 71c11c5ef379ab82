"""How much does the learned policy adapt w? Its weight at every decision of whole explorations.

Runs the policy (the shipped one by default) in the first worlds of the comparison (evaluation seeds from
1,000,000, 40 m at 0.2 m, 171 beams, until finished or 300 decisions) and reports the spread of
its deterministic w (the mean of its Beta): over all decisions, within each episode, and between
episodes, beside the fixed weights of the hybrids (0.75 / 0.5 / 0.25). A policy that adapts w to
the map and the moment spreads it; one that learned a fixed weight does not.

    python eval/policy_weights.py [--worlds 8] [--policy PATH] [--out results/policy_weights.json]
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxplore.cli import env_config
from jaxplore.sim.env import ExplorationEnv
from jaxplore.study import evaluation, learned
from jaxplore.study.episodes import run_episode

# eval/harness.py, the set-up every eval script shares, loaded from beside this file (its docstring: why).
_spec = importlib.util.spec_from_file_location("harness", Path(__file__).with_name("harness.py"))
harness = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(harness)


def weight_summary(w: np.ndarray, n_steps: np.ndarray) -> dict:
    """Spread of ``w`` float[E, T] over the first ``n_steps[e]`` decisions of each episode."""
    per_episode = [w[e, : n_steps[e]] for e in range(w.shape[0])]
    flat = np.concatenate(per_episode)
    return {
        "decisions": int(flat.size),
        "mean": float(flat.mean()),
        "std_all": float(flat.std()),
        "quantiles_5_25_50_75_95": [float(q) for q in np.quantile(flat, [0.05, 0.25, 0.5, 0.75, 0.95])],
        "mean_std_within_episode": float(np.mean([x.std() for x in per_episode])),
        "std_of_episode_means": float(np.std([x.mean() for x in per_episode])),
        "share_above_0_75": float(np.mean(flat > 0.75)),
        "share_below_0_5": float(np.mean(flat < 0.5)),
    }


def main(argv=None) -> int:
    p = harness.parser(__doc__)
    p.add_argument("--worlds", type=int, default=8)
    p.add_argument("--policy", default=None, help="policy file (default: the shipped one)")
    p.add_argument("--max-decisions", type=int, default=300)
    p.add_argument("--out", type=Path, default=Path("results/policy_weights.json"))
    args = p.parse_args(argv)
    cfg = env_config(40.0, 0.2, 4)
    env = ExplorationEnv(cfg.replace(i_max=args.max_decisions))
    chooser = learned.load_chooser(args.policy or learned.default_policy_path(), env=env)
    seeds = evaluation.default_eval_seeds(args.worlds)
    keys = jnp.stack([jax.random.PRNGKey(s) for s in seeds])
    clock = harness.Clock()
    run = jax.jit(jax.vmap(lambda k: run_episode(env, chooser, k, None, args.max_decisions, 0)))
    logs = jax.device_get(run(keys))
    summary = {
        "seeds": seeds,
        "wall_s": clock.wall,
        "policy": str(args.policy or learned.default_policy_path()),
        **weight_summary(np.asarray(logs.w), np.asarray(logs.n_steps)),
    }
    harness.write_json(args.out, summary, indent=1)
    print(
        f"{summary['decisions']} decisions in {len(seeds)} worlds ({summary['wall_s']:.0f} s): w mean "
        f"{summary['mean']:.3f}, std {summary['std_all']:.3f} (within an episode "
        f"{summary['mean_std_within_episode']:.3f}, of episode means "
        f"{summary['std_of_episode_means']:.3f}); 5/25/50/75/95 % quantiles "
        + " / ".join(f"{q:.2f}" for q in summary["quantiles_5_25_50_75_95"])
    )
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
