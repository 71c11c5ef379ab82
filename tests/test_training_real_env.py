"""Smoke test of A2C and A3C on the real exploration environment at a small size (slow: compiles
the whole simulator into the training step).

The run is ``train/configs/tiny.yaml``'s (10 m worlds, its network and settings) for two updates: the
programs it compiles are then those of ``notebooks/02_training.ipynb``'s small run, and the suite's
shared compilation cache compiles them once for both."""

from __future__ import annotations

import csv
from pathlib import Path

import jax
import numpy as np
import pytest

from jaxplore.config import EnvConfig
from jaxplore.training.checkpoint import load_policy
from jaxplore.training.config import config_from_dict, config_to_dict
from jaxplore.training.run import load_run_config, run_training

pytestmark = pytest.mark.slow

_, _ENV_DICT, _TINY = load_run_config(Path(__file__).resolve().parents[1] / "train" / "configs" / "tiny.yaml")
ENV_CFG = config_from_dict(EnvConfig, _ENV_DICT)
# The update count and checkpoint cadence do not enter the compiled update (the threads are A3C's).
CFG = _TINY.replace(updates=2, checkpoint_every=1, n_threads=2)


@pytest.fixture(scope="module")
def env():
    from jaxplore.sim.env import ExplorationEnv

    return ExplorationEnv(ENV_CFG)


@pytest.mark.parametrize("mode", ["a2c", "a3c"])
def test_trains_on_the_real_environment(env, mode, tmp_path):
    result = run_training(
        env, CFG.replace(mode=mode), tmp_path, env_config=config_to_dict(ENV_CFG), progress=False, plot=True
    )
    assert result.update == 2 and result.files["curves"].is_file()
    with open(result.files["train_csv"], newline="") as f:
        rows = list(csv.DictReader(f))
    assert sorted(int(r["update"]) for r in rows) == [1, 2]
    for r in rows:
        assert np.isfinite(float(r["loss"])) and float(r["replay_error"]) < 1e-3
        assert (
            float(r["episodes"]) >= 1 and 0.0 < float(r["ep_coverage"]) <= 1.0 and float(r["ep_distance"]) > 0
        )
        assert 0.0 < float(r["mean_w"]) < 1.0
    with open(result.files["test_csv"], newline="") as f:
        assert len(list(csv.DictReader(f))) >= CFG.n_eval_worlds
    apply_fn, params, env_cfg = load_policy(tmp_path)
    assert env_cfg == ENV_CFG
    state = jax.jit(env.reset)(jax.random.PRNGKey(10**6))  # jitted: op by op costs more compiling
    carry, dist, value = jax.jit(apply_fn)(
        params, apply_fn.initial_carry(1), jax.jit(env.observe)(state)[None], np.ones((1,), bool)
    )
    w = float(dist.mean()[0])
    assert 0.0 < w < 1.0 and 0 <= int(env.select(state, w)) < ENV_CFG.frontier.k_max
