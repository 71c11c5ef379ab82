"""The programs ``tests/test_compile_flags.py`` runs with and without the suite's fast-compile flags.

``python3 tests/compile_flags_probe.py OUT.npz`` writes their arrays. It never imports ``conftest``,
which would add the flags back to ``XLA_FLAGS`` before jax starts.
"""

from __future__ import annotations

import sys


def episode_arrays() -> dict:
    """Every array of a vmapped episode batch in ``tiny_configs.SMALL`` worlds, and the shipped
    w-policy's outputs on fixed observations, keyed by program and field (``hybrid.gain``,
    ``policy.w``, ...): ``{name: numpy array}``.

    ``hybrid``: 6 worlds, 40 decisions of Hybrid 0.50/0.50 (nearest frontier the second branch of the
    same program), where the older emitters' AVX2 code takes other paths than the default emitters;
    ``policy``: the network's Beta (``alpha``, ``beta``, its mean ``w``) and ``value`` over 6 decisions
    of 8 observations (pixels in {0, 0.5, 1}, as ``observe`` draws them), the LSTM carried between."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxplore.sim.env import ExplorationEnv
    from jaxplore.study import baselines, evaluation, learned
    from jaxplore.study.episodes import from_baseline
    from jaxplore.training.checkpoint import load_policy
    from tiny_configs import SMALL

    env = ExplorationEnv(SMALL)
    keys = jnp.stack([jax.random.PRNGKey(s) for s in range(6)])
    worlds = env.make_worlds(keys)
    rules = [from_baseline(baselines.hybrid(0.5)), from_baseline(baselines.nearest)]
    hybrid = evaluation.make_episode_runner(env, rules, max_decisions=40, n_victims=3)(keys, worlds, 0)
    arrays = {
        "hybrid" + jax.tree_util.keystr(path): np.asarray(leaf)
        for path, leaf in jax.tree_util.tree_flatten_with_path(hybrid)[0]
    }

    apply_fn, params, _ = load_policy(learned.default_policy_path())
    steps, batch = 6, 8
    obs = np.random.default_rng(0).integers(0, 3, (steps, batch, 3, 64, 64)) / 2.0
    reset = np.arange(steps)[:, None].repeat(batch, 1) == 0

    def decisions(params, obs, reset):
        def one(carry, x):
            carry, dist, value = apply_fn(params, carry, *x)
            return carry, dict(alpha=dist.alpha, beta=dist.beta, w=dist.mean(), value=value)

        return jax.lax.scan(one, apply_fn.initial_carry(batch), (obs, reset))[1]

    policy = jax.jit(decisions)(params, jnp.asarray(obs, jnp.float32), jnp.asarray(reset))
    arrays.update({f"policy.{name}": np.asarray(v) for name, v in policy.items()})
    return arrays


if __name__ == "__main__":
    import numpy as np

    np.savez(sys.argv[1], **episode_arrays())
