"""The program ``tests/test_compile_flags.py`` runs with and without the suite's fast-compile flags.

``python3 tests/compile_flags_probe.py OUT.npz`` writes its arrays. It never imports ``conftest``,
which would add the flags back to ``XLA_FLAGS`` before jax starts.
"""

from __future__ import annotations

import sys


def episode_arrays() -> dict:
    """Every array of two vmapped episode batches in ``tiny_configs.SMALL`` worlds, keyed by batch and
    field (``hybrid.gain``, ``learned.w``, ...): ``{name: numpy array}``.

    ``hybrid``: 6 worlds, 40 decisions of Hybrid 0.50/0.50 (nearest frontier the second branch of the
    same program), where the older emitters' AVX2 code takes other paths than the default emitters;
    ``learned``: 2 worlds, 8 decisions chosen by the shipped learned policy."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxplore.sim.env import ExplorationEnv
    from jaxplore.study import baselines, evaluation, learned
    from jaxplore.study.episodes import from_baseline
    from tiny_configs import SMALL

    env = ExplorationEnv(SMALL)
    keys = jnp.stack([jax.random.PRNGKey(s) for s in range(6)])
    worlds = env.make_worlds(keys)
    rules = [from_baseline(baselines.hybrid(0.5)), from_baseline(baselines.nearest)]
    hybrid = evaluation.make_episode_runner(env, rules, max_decisions=40, n_victims=3)(keys, worlds, 0)
    chooser = learned.load_chooser(learned.default_policy_path(), env=env)
    runner = evaluation.make_episode_runner(env, [chooser], max_decisions=8, n_victims=2)
    policy = runner(keys[:2], jax.tree.map(lambda x: x[:2], worlds), 0)
    arrays = {}
    for batch, logs in (("hybrid", hybrid), ("learned", policy)):
        for path, leaf in jax.tree_util.tree_flatten_with_path(logs)[0]:
            arrays[batch + jax.tree_util.keystr(path)] = np.asarray(leaf)
    return arrays


if __name__ == "__main__":
    import numpy as np

    np.savez(sys.argv[1], **episode_arrays())
