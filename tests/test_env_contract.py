"""The environment contract training relies on (``jaxplore.training.environment.Environment``),
checked on both environments it runs on: the simulator (``tiny_configs.SMALL``) and the toy one.

Each environment's ``reset`` and ``step`` are jitted once for the whole module under
``chex.assert_max_traces(n=1)``: any retrace (a shape or dtype that changed between calls) fails.
The batched rollout runs ``vmap`` of ``step_autoreset`` as the trainer does (``reset_at="step"``;
it holds ``vmap`` of ``step`` and of ``reset``) and is checked, decision by decision, against the
unbatched ``step`` and ``reset``. Compiling dominates this module's time, so the simulator's
unbatched programs are those of ``tests/test_env.py`` (the same config and functions: the
persistent compilation cache of ``conftest.py`` serves them to whichever module runs second).
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxplore.sim.env import ExplorationEnv
from jaxplore.training.environment import Environment, require_environment
from tiny_configs import SMALL
from toy_env import ToyConfig, ToyEnv

BATCH = 2
# Episodes end within i_max decisions: 10 for SMALL, 5 for the toy (ToyConfig.i_max), so a rollout
# of 11 decisions sees every environment's episode end and restart.
N_DECISIONS = 11
ENVS = {"simulator": lambda: ExplorationEnv(SMALL), "toy": lambda: ToyEnv(ToyConfig())}


class Case:
    """One environment and its compiled functions, shared by the module's tests."""

    def __init__(self, env):
        self.env = env
        self.reset = jax.jit(chex.assert_max_traces(env.reset, n=1))
        self.step = jax.jit(chex.assert_max_traces(env.step, n=1))
        self.batched_autoreset = jax.jit(jax.vmap(env.step_autoreset))
        self.batched_decide = jax.jit(jax.vmap(lambda state, w: (env.observe(state), env.select(state, w))))


@pytest.fixture(scope="module", params=sorted(ENVS))
def case(request) -> Case:
    return Case(ENVS[request.param]())


def _shapes(tree):
    return jax.tree.map(lambda x: (x.shape, x.dtype), tree)


def _row(tree, i):
    return jax.tree.map(lambda x: x[i], tree)


def _rollout(case: Case, seed: int):
    """``N_DECISIONS`` batched decisions at random weights: (states, infos, keys), each a list."""
    env_keys = jax.random.split(jax.random.PRNGKey(seed), BATCH)
    # The first states of the batch are the unbatched resets (vmap of reset is checked where the
    # batched autoreset restarts an episode).
    first = jax.tree.map(lambda *rows: jnp.stack(rows), *[case.reset(k) for k in env_keys])
    states, infos, keys = [first], [], []
    rng = jax.random.PRNGKey(seed + 100)
    for _ in range(N_DECISIONS):
        rng, k_w, k_reset = jax.random.split(rng, 3)
        w = jax.random.uniform(k_w, (BATCH,))
        obs, index = case.batched_decide(states[-1], w)
        reset_keys = jax.random.split(k_reset, BATCH)
        state, info = case.batched_autoreset(states[-1], index, reset_keys)
        states.append(state)
        infos.append((obs, index, info))
        keys.append(reset_keys)
    return states, infos, keys


@pytest.fixture(scope="module")
def rollout(case):
    return _rollout(case, seed=0)


def test_satisfies_the_protocol(case):
    env = case.env
    assert isinstance(env, Environment)
    require_environment(env)
    assert int(env.cfg.i_max) >= 1 and float(env.cfg.horizon_m) > 0
    assert hash(env) == hash(env)


def test_require_environment_names_what_is_missing():
    class NoAutoreset:
        cfg = ToyConfig()

        def reset(self, key): ...

        def step(self, state, index): ...

        def observe(self, state): ...

        def select(self, state, w): ...

    class Unhashable(NoAutoreset):
        step_autoreset = NoAutoreset.step
        __hash__ = None

    with pytest.raises(ValueError, match=r"NoAutoreset is not a training environment.*lacks step_autoreset$"):
        require_environment(NoAutoreset())
    with pytest.raises(ValueError, match=r"lacks __hash__$"):
        require_environment(Unhashable())
    with pytest.raises(ValueError, match=r"lacks reset, step, step_autoreset, observe, select, cfg$"):
        require_environment(object())


def test_reset_is_a_pure_function_of_the_key(case):
    a, b = case.reset(jax.random.PRNGKey(7)), case.reset(jax.random.PRNGKey(7))
    chex.assert_trees_all_equal(a, b)
    other = case.reset(jax.random.PRNGKey(8))
    assert not all(np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(other)))


def test_vmap_equals_a_loop_of_step_then_reset(case, rollout):
    # Each batched decision, row by row: the unbatched step; where that ended the episode, the
    # unbatched reset of that decision's key instead. A finished episode is a fixed point of step.
    states, infos, keys = rollout
    restarts = 0
    for before, (_, index, info), after, reset_keys in zip(states[:-1], infos, states[1:], keys):
        for i in range(BATCH):
            one, one_info = case.step(_row(before, i), index[i])
            chex.assert_trees_all_close(_row(info, i), one_info, atol=1e-4)
            if bool(one_info.done):
                restarts += 1
                chex.assert_trees_all_close(_row(after, i), case.reset(reset_keys[i]), atol=1e-5)
                again, again_info = case.step(one, index[i])
                chex.assert_trees_all_equal(again, one)
                assert bool(again_info.done)
                assert float(again_info.reward) == float(again_info.gain) == float(again_info.distance) == 0.0
            else:
                chex.assert_trees_all_close(_row(after, i), one, atol=1e-4)
    assert restarts >= BATCH


def test_random_rollout_keeps_the_contract(case, rollout):
    states, infos, _ = rollout
    env = case.env
    shapes = _shapes(states[0])
    obs_shape = None
    decisions = np.zeros(BATCH, int)
    ended = np.zeros(BATCH, int)
    for state, (obs, index, info) in zip(states[:-1], infos):
        # Static shapes: the same state layout and the same float32[C, S, S] observation throughout.
        assert _shapes(state) == shapes
        obs = np.asarray(obs)
        obs_shape = obs_shape or obs.shape
        assert obs.shape == obs_shape and obs.dtype == np.float32 and obs.ndim == 4
        assert obs.shape[2] == obs.shape[3] and np.all(np.isfinite(obs))
        assert index.dtype == jnp.int32 and index.shape == (BATCH,)
        for name in ("reward", "gain", "distance", "coverage"):
            value = getattr(info, name)
            assert value.shape == (BATCH,) and value.dtype == jnp.float32, name
        assert info.done.shape == (BATCH,) and info.done.dtype == jnp.bool_
        reward, done = np.asarray(info.reward), np.asarray(info.done)
        assert np.all(np.isfinite(reward)) and np.all(reward[~done] == 0.0)
        assert np.all(np.asarray(info.gain) >= 0) and np.all(np.asarray(info.distance) >= 0)
        assert np.all((np.asarray(info.coverage) >= 0) & (np.asarray(info.coverage) <= 1))
        decisions += 1
        ended += done
        # Every episode ends within i_max decisions (the autoreset then starts the next).
        assert np.all(decisions <= env.cfg.i_max)
        decisions[done] = 0
    assert np.all(ended >= 1)
    # The same keys give the same rollout, decision for decision.
    again, again_infos, _ = _rollout(case, seed=0)
    chex.assert_trees_all_equal(again, states)
    chex.assert_trees_all_equal(again_infos, infos)
