"""Smoke test of A2C and A3C on the real exploration environment at a small size (slow: compiles
the whole simulator into the training step)."""

from __future__ import annotations

import csv

import jax
import numpy as np
import pytest

from jaxplore.config import EnvConfig, FrontierConfig, SensorConfig
from jaxplore.policy import NetworkConfig
from jaxplore.training.checkpoint import load_policy
from jaxplore.training.config import TrainConfig, config_to_dict
from jaxplore.training.run import run_training

pytestmark = pytest.mark.slow

ENV_CFG = EnvConfig(
    size_m=10.0,
    resolution_m=0.2,
    i_max=3,
    sensor=SensorConfig(decimation=8),
    frontier=FrontierConfig(k_max=8),
)
NET = NetworkConfig(conv_features=(4, 4, 4, 4), skip_features=4, dense_features=16, lstm_features=16)
CFG = TrainConfig(
    n_envs=2, updates=2, lr=1e-3, checkpoint_every=1, eval_every=2, n_eval_worlds=2, n_threads=2, network=NET
)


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
