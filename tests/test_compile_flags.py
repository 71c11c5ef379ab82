"""The suite's fast-compile XLA flags (``tests/conftest.py``) give the bits XLA's default emitters give.

The suite compiles with XLA's older CPU fusion emitters capped at SSE4.2 because they compile in less
time; that is only sound while they compute exactly what every user's programs compute. A child
process without those flags (XLA's default emitters, the same optimisation level) runs the same
vmapped episodes, the shipped learned policy choosing, and both digests must be equal.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import FAST_COMPILE_FLAGS

TESTS = Path(__file__).resolve().parent


def episode_digest() -> str:
    """sha256 of every array of a vmapped batch of two tiny episodes driven by the shipped policy."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxplore.sim.env import ExplorationEnv
    from jaxplore.study import evaluation, learned
    from tiny_configs import TINY

    env = ExplorationEnv(TINY)
    keys = jnp.stack([jax.random.PRNGKey(s) for s in (5, 6)])
    worlds = env.make_worlds(keys)
    chooser = learned.load_chooser(learned.default_policy_path(), env=env)
    runner = evaluation.make_episode_runner(env, [chooser], max_decisions=8, n_victims=2)
    digest = hashlib.sha256()
    for leaf in jax.tree.leaves(runner(keys, worlds, 0)):
        digest.update(np.asarray(leaf).tobytes())
    return digest.hexdigest()


@pytest.mark.skipif(
    FAST_COMPILE_FLAGS not in os.environ.get("XLA_FLAGS", ""),
    reason="the fast-compile flags are not in use here (not x86-64, or this XLA does not know them)",
)
def test_fast_compile_flags_give_the_default_emitters_bits():
    env = dict(os.environ, XLA_FLAGS=os.environ["XLA_FLAGS"].replace(FAST_COMPILE_FLAGS, "").strip())
    env["JAX_ENABLE_COMPILATION_CACHE"] = "false"  # the child compiles with its own flags, not a hit
    env["PYTHONPATH"] = os.pathsep.join([str(TESTS), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    probe = "from test_compile_flags import episode_digest; print(episode_digest())"
    child = subprocess.run(
        [sys.executable, "-c", probe], env=env, capture_output=True, text=True, timeout=600, cwd=TESTS
    )
    assert child.returncode == 0, child.stderr[-2000:]
    assert "--xla_cpu_use_fusion_emitters" not in env["XLA_FLAGS"]
    assert child.stdout.split()[-1] == episode_digest()
