"""Variance-reduction advantages (``TrainConfig.advantage``): GAE and the group (RLOO) baseline.

The estimators are checked against plain numpy transcriptions, the group rollout on the toy
environment (members of a group share their world, groups do not), the wiring through
``learner.make_grad_step`` (GAE with lambda = 1 is the default critic advantage, end to end), a
short A2C run with the group advantage that must learn the toy's best weight, and the config's
validation. One toy environment object and two small networks are shared, so each jitted
function compiles once for the file.
"""

from __future__ import annotations

from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxplore import policy
from jaxplore.policy import NetworkConfig
from jaxplore.training import compiled, learner, losses
from jaxplore.training.config import TrainConfig, config_from_dict, config_to_dict
from jaxplore.training.trajectories import draw_world_keys, group_any, init_runner, make_rollout
from toy_env import ToyConfig, ToyEnv, optimised_training

ENV = ToyEnv(ToyConfig())  # i_max = 5 decisions per episode
NET = NetworkConfig(conv_features=(4, 4, 4, 4), skip_features=4, dense_features=32, lstm_features=32)
TINY = NetworkConfig(conv_features=(4,), skip_features=0, dense_features=8, lstm_features=8)


# ----------------------------------------------------------------------------- numpy references


def np_gae(rewards, values, dones, last_value, gamma, lam):
    """GAE written out step by step, environment by environment."""
    t_len, b_len = rewards.shape
    adv = np.zeros((t_len, b_len))
    for b in range(b_len):
        next_adv, next_value = 0.0, last_value[b]
        for t in reversed(range(t_len)):
            if dones[t, b]:
                next_adv, next_value = 0.0, 0.0  # nothing flows back across an episode's end
            delta = rewards[t, b] + gamma * next_value - values[t, b]
            next_adv = delta + gamma * lam * next_adv
            adv[t, b] = next_adv
            next_value = values[t, b]
    return adv


def np_rloo(returns, valid, group_size, fallback=None, normalise=False):
    """Leave-one-out advantages, member by member: the mean over the other running members."""
    t_len, b_len = returns.shape
    adv = np.zeros((t_len, b_len))
    for t in range(t_len):
        for g in range(0, b_len, group_size):
            members = range(g, g + group_size)
            running = [m for m in members if valid[t, m]]
            for e in running:
                others = [returns[t, m] for m in running if m != e]
                if others:
                    base = np.mean(others)
                else:
                    base = 0.0 if fallback is None else fallback[t, e]
                a = returns[t, e] - base
                if normalise and len(running) >= 2:
                    a /= np.std([returns[t, m] for m in running]) + losses.GROUP_STD_EPS
                adv[t, e] = a
    return adv


# ------------------------------------------------------------------------------------------- GAE


def _random_rollout(seed, t_len=7, b_len=4):
    rng = np.random.default_rng(seed)
    rewards = rng.normal(size=(t_len, b_len)).astype(np.float32)
    values = rng.normal(size=(t_len, b_len)).astype(np.float32)
    last_value = rng.normal(size=(b_len,)).astype(np.float32)
    dones = np.zeros((t_len, b_len), bool)
    dones[2, 0] = dones[5, 0] = True  # two episode ends inside the rollout
    dones[3, 1] = True
    dones[t_len - 1, 2] = True  # the last step ends its episode: last_value unused
    return rewards, values, dones, last_value  # environment 3 runs through: bootstrapped


def test_gae_matches_a_numpy_transcription():
    rewards, values, dones, last_value = _random_rollout(0)
    for gamma, lam in [(0.9, 0.8), (0.99, 0.95), (0.5, 0.0)]:
        got = losses.gae(
            jnp.asarray(rewards), jnp.asarray(values), jnp.asarray(dones), jnp.asarray(last_value), gamma, lam
        )
        np.testing.assert_allclose(
            got, np_gae(rewards, values, dones, last_value, gamma, lam), rtol=1e-5, atol=1e-6
        )


def test_gae_by_hand_and_its_lambda_limits():
    # One environment, 3 steps, episode ends at step 1, gamma 0.5, lambda 0.5, last value 4.
    # delta2 = 1 + 0.5 * 4 - 1 = 2; A2 = 2 (the bootstrap).
    # delta1 = 2 - 1 = 1 (done: no V(s2)); A1 = 1 (nothing flows back from A2).
    # delta0 = 0 + 0.5 * 1 - 2 = -1.5; A0 = -1.5 + 0.25 * 1 = -1.25.
    got = losses.gae(jnp.array([[0.0], [2.0], [1.0]]), jnp.array([[2.0], [1.0], [1.0]]),
                     jnp.array([[False], [True], [False]]), jnp.array([4.0]), 0.5, 0.5)  # fmt: skip
    np.testing.assert_allclose(got[:, 0], [-1.25, 1.0, 2.0], rtol=1e-6)
    rewards, values, dones, last_value = (jnp.asarray(x) for x in _random_rollout(1))
    # lambda = 1: the n-step advantage R - V of the default critic, same done/bootstrap rules.
    n_step = losses.n_step_returns(rewards, dones, last_value, 0.9) - values
    np.testing.assert_allclose(
        losses.gae(rewards, values, dones, last_value, 0.9, 1.0), n_step, rtol=1e-5, atol=1e-5
    )
    # lambda = 0: the one-step TD error r + gamma V(s') - V(s), V(s') = 0 past an episode end.
    next_v = jnp.where(dones, 0.0, jnp.concatenate([values[1:], last_value[None]]))
    np.testing.assert_allclose(
        losses.gae(rewards, values, dones, last_value, 0.9, 0.0),
        rewards + 0.9 * next_v - values,
        rtol=1e-5,
        atol=1e-6,
    )


# ----------------------------------------------------------------------------------- group RLOO


def test_rloo_group_advantage_matches_a_numpy_transcription():
    # 3 steps, 2 groups of 3. Group 0: member 1's episode ended after step 0, member 2's after
    # step 1, so at step 2 member 0 runs alone (the fallback). Group 1: all run throughout.
    returns = np.array(
        [[3.0, 1.0, 2.0, 0.5, 0.7, 0.9], [2.0, 0.0, 1.0, 0.4, 0.8, 0.6], [1.0, 0.0, 0.0, 0.3, 0.1, 0.2]]
    )
    valid = np.ones_like(returns, bool)
    valid[1:, 1] = False
    valid[2:, 2] = False
    fallback = np.full_like(returns, 0.25)
    got = losses.group_advantages(
        jnp.asarray(returns, jnp.float32), jnp.asarray(valid), 3, jnp.asarray(fallback, jnp.float32)
    )
    want = np_rloo(returns, valid, 3, fallback)
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-7)
    # By hand: step 0, member 0: 3 - (1 + 2) / 2 = 1.5; step 1, member 0 (member 1 left out):
    # 2 - 1 = 1; step 2, member 0 alone: 1 - 0.25 (fallback); members that ended get 0.
    np.testing.assert_allclose(
        [got[0, 0], got[1, 0], got[2, 0], got[1, 1], got[2, 2]], [1.5, 1.0, 0.75, 0.0, 0.0], rtol=1e-6
    )
    # Without a fallback the lone member's baseline is 0; normalised: divided by the group's std.
    np.testing.assert_allclose(
        losses.group_advantages(jnp.asarray(returns), jnp.asarray(valid), 3)[2, 0], 1.0
    )
    norm = losses.group_advantages(jnp.asarray(returns), jnp.asarray(valid), 3, normalise=True)
    np.testing.assert_allclose(norm, np_rloo(returns, valid, 3, normalise=True), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(norm[0, 0], 1.5 / (np.std([3.0, 1.0, 2.0]) + losses.GROUP_STD_EPS), rtol=1e-6)
    with pytest.raises(ValueError, match="group_size"):
        losses.group_advantages(jnp.asarray(returns), jnp.asarray(valid), 4)


def test_rloo_is_zero_mean_within_each_group():
    rng = np.random.default_rng(2)
    returns = rng.normal(size=(5, 12)).astype(np.float32)
    valid = np.ones_like(returns, bool)
    adv = np.asarray(losses.group_advantages(jnp.asarray(returns), jnp.asarray(valid), 4))
    np.testing.assert_allclose(adv.reshape(5, 3, 4).sum(-1), 0.0, atol=1e-5)
    # Leave-one-out over G members = G / (G - 1) times the deviation from the group mean.
    group_mean = returns.reshape(5, 3, 4).mean(-1, keepdims=True)
    np.testing.assert_allclose(
        adv.reshape(5, 3, 4), 4 / 3 * (returns.reshape(5, 3, 4) - group_mean), rtol=1e-5, atol=1e-6
    )


def test_the_learner_picks_the_configured_advantage():
    rewards, values, dones, last_value = (jnp.asarray(x) for x in _random_rollout(3, b_len=4))
    traj = SimpleNamespace(reward=rewards, done=dones, valid=jnp.ones_like(dones))
    base = TrainConfig(n_envs=4, gamma=0.9)
    n_step = losses.n_step_returns(rewards, dones, last_value, 0.9)
    ret, adv = learner.policy_advantage(base, traj, values, last_value)
    np.testing.assert_array_equal(ret, n_step)
    assert adv is None  # the default: R - V inside actor_critic_loss, as before
    ret, adv = learner.policy_advantage(
        base.replace(advantage="gae", gae_lambda=0.7), traj, values, last_value
    )
    np.testing.assert_allclose(
        adv, np_gae(*map(np.asarray, (rewards, values, dones, last_value)), 0.9, 0.7), rtol=1e-5, atol=1e-6
    )
    np.testing.assert_allclose(ret, adv + values, rtol=1e-6)  # the value target
    ret, adv = learner.policy_advantage(
        base.replace(advantage="group", group_size=2), traj, values, last_value
    )
    np.testing.assert_array_equal(ret, n_step)
    np.testing.assert_allclose(
        adv, np_rloo(np.asarray(n_step), np.ones((7, 4), bool), 2), rtol=1e-5, atol=1e-6
    )


# ------------------------------------------------------------------------------ group rollouts


def test_group_members_share_their_world_and_groups_do_not():
    # 8 environments in groups of 4, a rollout of i_max = 5 decisions: one whole episode each.
    net = policy.ActorCritic(TINY)
    params = policy.init_params(jax.random.PRNGKey(1), TINY)
    runner = init_runner(ENV, TINY, jax.random.PRNGKey(0), 8, group_size=4)
    rollout = jax.jit(make_rollout(ENV, net, ENV.cfg.i_max, "rollout", "episode", group_size=4))

    def check_groups(obs):
        obs = np.asarray(obs)
        for g in range(2):
            for e in range(4 * g + 1, 4 * g + 4):
                np.testing.assert_array_equal(obs[e], obs[4 * g])
        assert not np.array_equal(obs[0], obs[4])

    first = jax.vmap(ENV.observe)(runner.env_state)
    check_groups(first)
    runner, traj, _, _ = rollout(params, runner)
    check_groups(traj.obs[0])
    # The members' episodes differ only by the sampled w's.
    w = np.asarray(traj.action)
    assert np.all(np.std(w.reshape(5, 2, 4), axis=-1) > 0)
    # Every member finished: the groups restart together on new shared worlds, in step.
    assert np.all(traj.ended[-1]) and np.all(runner.reset) and np.all(runner.env_state.step == 0)
    nxt = jax.vmap(ENV.observe)(runner.env_state)
    check_groups(nxt)
    assert not np.array_equal(np.asarray(nxt[0]), np.asarray(first[0]))
    # A group of 1 draws exactly the keys of the ungrouped draw.
    key = jax.random.PRNGKey(5)
    one = init_runner(ENV, TINY, key, 8, group_size=1).env_state.d
    np.testing.assert_array_equal(one, jax.vmap(ENV.reset)(draw_world_keys(jax.random.split(key)[1], 8)).d)


def test_a_group_restarts_when_any_member_finished():
    mask = jnp.array([False, True, False, False, False, False])
    np.testing.assert_array_equal(group_any(mask, 2), [True, True, False, False, False, False])
    np.testing.assert_array_equal(group_any(mask, 3), [True, True, True, False, False, False])
    np.testing.assert_array_equal(group_any(mask, 1), mask)


# ------------------------------------------------------------------------------- whole learners


def test_gae_with_lambda_one_is_the_critic_step_end_to_end():
    base = TrainConfig(n_envs=4, lr=1e-3, network=TINY)
    gae = base.replace(advantage="gae", gae_lambda=1.0)
    ts, runner = compiled.init_a2c(ENV, base)(jax.random.PRNGKey(0))
    g_c, r_c, m_c = compiled.grad_step(ENV, base)(ts.params, runner)
    g_g, r_g, m_g = compiled.grad_step(ENV, gae)(ts.params, runner)
    for key in ("loss", "policy_loss", "value_loss", "advantage"):
        np.testing.assert_allclose(m_g[key], m_c[key], rtol=1e-4, atol=1e-6, err_msg=key)
    for a, b in zip(jax.tree.leaves(g_g), jax.tree.leaves(g_c)):
        np.testing.assert_allclose(a, b, rtol=1e-3, atol=1e-6)
    np.testing.assert_array_equal(r_g.env_state.d, r_c.env_state.d)  # same rollout
    assert bool(m_g["finite"])


def test_group_a2c_learns_the_known_best_weight():
    # The toy's nearest frontier is always best (w -> 1). Members of a group see the same
    # candidates, so their returns differ only through w: the baseline removes the rest.
    cfg = TrainConfig(n_envs=16, lr=3e-3, advantage="group", group_size=4, network=NET)
    with optimised_training():  # 60 updates: worth compiling at LLVM level 2
        ts, runner = compiled.init_a2c(ENV, cfg)(jax.random.PRNGKey(0))
        update = compiled.update(ENV, cfg)
    rows = []
    for _ in range(60):
        ts, runner, m = update(ts, runner)
        rows.append(
            {k: float(m[k]) for k in ("mean_w", "ep_reward", "advantage", "loss", "episodes")}
            | {"finite": bool(m["finite"])}
        )
    w = np.array([r["mean_w"] for r in rows])
    reward = np.array([r["ep_reward"] for r in rows])
    assert all(r["finite"] and np.isfinite(r["loss"]) for r in rows)
    assert all(r["episodes"] == 16 for r in rows)  # one whole episode per environment and rollout
    assert max(abs(r["advantage"]) for r in rows) < 1e-5  # RLOO: zero mean over each full group
    assert abs(w[:5].mean() - 0.5) < 0.05
    assert w[-20:].mean() > w[:20].mean() + 0.06, (w[:20].mean(), w[-20:].mean())
    assert reward[-20:].mean() > reward[:20].mean()


def test_group_needs_whole_episodes_and_divisible_device_batches():
    with pytest.raises(ValueError, match="whole episodes"):
        learner.make_grad_step(
            ENV, policy.ActorCritic(TINY), TrainConfig(n_envs=4, n_steps=3, advantage="group", group_size=2)
        )
    learner.make_grad_step(
        ENV, policy.ActorCritic(TINY), TrainConfig(n_envs=4, n_steps=7, advantage="group", group_size=2)
    )
    from jaxplore.training.distributed import DataParallel

    dp = DataParallel()
    dp.devices = (jax.devices()[0],) * 4  # stands in for 4 devices: check() only counts them
    dp.check(TrainConfig(n_envs=16, group_size=4))
    with pytest.raises(ValueError, match="each device's batch"):
        dp.check(TrainConfig(n_envs=8, group_size=4))


# ------------------------------------------------------------------------------------- configs


@pytest.mark.parametrize(
    "changes, match",
    [
        (dict(advantage="ppo"), "advantage must be one of"),
        (dict(group_size=0), "group_size must be an int >= 1"),
        (dict(n_envs=16, group_size=3), r"group_size \(3\) must divide n_envs \(16\)"),
        (dict(mode="a3c", n_envs=6, group_size=4), "each A3C thread's batch"),
        (dict(advantage="group"), "group_size >= 2"),
        (dict(advantage="group", group_size=2, reset_at="step"), "reset_at='rollout'"),
        (dict(gae_lambda=1.5), "gae_lambda"),
        (dict(group_normalise="yes"), "group_normalise"),
    ],
)
def test_config_rejects_bad_advantage_settings(changes, match):
    with pytest.raises(ValueError, match=match):
        TrainConfig(**changes)


def test_advantage_fields_round_trip_and_default_to_the_critic():
    cfg = TrainConfig()
    assert (cfg.advantage, cfg.group_size, cfg.gae_lambda, cfg.group_normalise) == ("critic", 1, 0.95, False)
    cfg = TrainConfig(n_envs=8, advantage="group", group_size=4, group_normalise=True)
    assert config_from_dict(TrainConfig, config_to_dict(cfg)) == cfg
    # Group sizes with the other modes are allowed (shared worlds, no group baseline).
    TrainConfig(n_envs=8, group_size=4, advantage="gae", reset_at="step")
