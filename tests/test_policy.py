"""The actor-critic network, its Beta action distribution, and the LSTM reset at episode starts."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats
from flax import serialization

from jaxplore import policy
from toy_env import ToyConfig, ToyEnv

SMALL = policy.NetworkConfig(conv_features=(4, 4, 4, 4), skip_features=4, dense_features=16, lstm_features=8)


@pytest.fixture(scope="module")
def net_and_params():
    params = policy.init_params(jax.random.PRNGKey(0), SMALL)
    net = policy.ActorCritic(SMALL)
    # A non-zero LSTM so that a wrong reset shows (the default init makes h small but not zero).
    return net, params, jax.jit(net.apply)


def _obs(key, t, b):
    return jax.random.uniform(key, (t, b) + policy.OBS_SHAPE)


CASES = np.array([(1.2, 1.2), (1.7, 5.0), (20.0, 1.3), (3.0, 3.0)], np.float32)


def test_beta_matches_scipy():
    dist = policy.Beta(alpha=jnp.asarray(CASES[:, 0]), beta=jnp.asarray(CASES[:, 1]))
    w = np.array([0.01, 0.2, 0.5, 0.77, 0.99], np.float32)[:, None]
    a, b = CASES[:, 0], CASES[:, 1]
    np.testing.assert_allclose(
        dist.log_prob(jnp.asarray(w)), scipy.stats.beta.logpdf(w, a, b), rtol=1e-4, atol=1e-4
    )
    np.testing.assert_allclose(dist.entropy(), scipy.stats.beta(a, b).entropy(), rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(dist.mean(), a / (a + b), rtol=1e-6)
    np.testing.assert_allclose(dist.mode(), (a - 1) / (a + b - 2), rtol=1e-5)
    samples = np.asarray(jax.jit(jax.vmap(dist.sample))(jax.random.split(jax.random.PRNGKey(1), 4000)))
    assert samples.shape == (4000, len(CASES)) and np.all((samples > 0) & (samples < 1))
    for i, (ai, bi) in enumerate(CASES):
        # Kolmogorov-Smirnov against the exact CDF: fails for a wrong sampler, not by chance.
        assert scipy.stats.kstest(samples[:, i], scipy.stats.beta(ai, bi).cdf).pvalue > 1e-3, (ai, bi)


def test_log_prob_finite_at_the_ends():
    dist = policy.Beta(alpha=jnp.float32(1.5), beta=jnp.float32(4.0))
    assert np.all(np.isfinite(dist.log_prob(jnp.array([0.0, 1.0]))))


def test_shapes_and_ranges(net_and_params):
    net, params, apply = net_and_params
    t, b = 3, 5
    carry, dist, value = apply(
        {"params": params},
        policy.initial_carry(SMALL, b),
        _obs(jax.random.PRNGKey(2), t, b),
        jnp.zeros((t, b), bool),
    )
    assert dist.alpha.shape == dist.beta.shape == value.shape == (t, b)
    assert carry[0].shape == carry[1].shape == (b, SMALL.lstm_features)
    assert np.all(dist.alpha > 1) and np.all(dist.beta > 1)
    w = dist.mean()
    assert np.all((w > 0) & (w < 1))
    # The actor starts near the broad hump alpha = beta = 1 + log 2 around w = 0.5.
    np.testing.assert_allclose(dist.alpha, 1 + np.log(2), atol=0.1)


def test_sequence_equals_step_by_step(net_and_params):
    net, params, apply = net_and_params
    t, b = 5, 3
    obs = _obs(jax.random.PRNGKey(3), t, b)
    reset = jnp.array([[1, 1, 1], [0, 0, 0], [0, 1, 0], [0, 0, 0], [1, 0, 0]], bool)
    carry0 = policy.initial_carry(SMALL, b)
    _, dist_seq, v_seq = apply({"params": params}, carry0, obs, reset)
    carry = carry0
    step = jax.jit(lambda p, c, o, r: policy.step(net, p, c, o, r))
    for i in range(t):
        carry, dist, v = step(params, carry, obs[i], reset[i])
        np.testing.assert_allclose(v, v_seq[i], rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(dist.alpha, dist_seq.alpha[i], rtol=1e-5, atol=1e-6)


def test_lstm_carry_is_zeroed_where_an_episode_starts(net_and_params):
    net, params, apply = net_and_params
    t, b, k = 6, 3, 3
    obs = _obs(jax.random.PRNGKey(4), t, b)
    rnd = jax.random.normal(jax.random.PRNGKey(5), (2, b, SMALL.lstm_features))
    carry0 = (rnd[0], rnd[1])  # a history from "before" that a reset must forget
    reset = jnp.zeros((t, b), bool).at[k, 1].set(True)
    _, _, v = apply({"params": params}, carry0, obs, reset)
    # Environment 1 from step k on must equal a fresh run on obs[k:] from the zero carry.
    _, _, v_fresh = apply(
        {"params": params}, policy.initial_carry(SMALL, b), obs[k:], jnp.zeros((t - k, b), bool)
    )
    np.testing.assert_allclose(v[k:, 1], v_fresh[:, 1], rtol=1e-5, atol=1e-6)
    # Without a reset the old history still matters (so the test above can fail).
    assert np.max(np.abs(v[k:, 0] - v_fresh[:, 0])) > 1e-4
    # Before the reset environment 1 still used its history.
    _, _, v_zero0 = apply({"params": params}, policy.initial_carry(SMALL, b), obs, reset)
    assert np.max(np.abs(v[:k, 1] - v_zero0[:k, 1])) > 1e-4
    # A reset at step 0 makes the initial carry irrelevant.
    all_reset = jnp.zeros((t, b), bool).at[0].set(True)
    _, _, va = apply({"params": params}, carry0, obs, all_reset)
    _, _, vb = apply({"params": params}, policy.initial_carry(SMALL, b), obs, all_reset)
    np.testing.assert_allclose(va, vb, rtol=1e-6, atol=1e-7)


def test_act_glues_network_and_filter_layer(net_and_params):
    net, params, _ = net_and_params
    env = ToyEnv(ToyConfig())
    states = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(6), 4))
    carry = policy.initial_carry(SMALL, 4)
    reset = jnp.ones((4,), bool)
    act = jax.jit(lambda p, c, s, r, k: policy.act(net, env, p, c, s, r, k))
    _, w_det, idx_det, _, _, obs = act(params, carry, states, reset, None)
    _, w_det2, _, _, _, _ = act(params, carry, states, reset, None)
    np.testing.assert_array_equal(w_det, w_det2)  # deterministic: the mean
    _, dist, _ = jax.jit(lambda p, c, o, r: policy.step(net, p, c, o, r))(params, carry, obs, reset)
    np.testing.assert_allclose(w_det, dist.mean(), rtol=1e-6)
    np.testing.assert_array_equal(idx_det, jax.vmap(env.select)(states, w_det))
    _, w1, idx1, lp1, _, _ = act(params, carry, states, reset, jax.random.PRNGKey(7))
    _, w2, _, _, _, _ = act(params, carry, states, reset, jax.random.PRNGKey(8))
    assert not np.allclose(w1, w2)  # stochastic
    np.testing.assert_array_equal(idx1, jax.vmap(env.select)(states, w1))
    np.testing.assert_allclose(lp1, dist.log_prob(w1), rtol=1e-5)


def test_default_network_is_small():
    cfg = policy.NetworkConfig()
    shapes = jax.eval_shape(lambda k: policy.init_params(k, cfg), jax.random.PRNGKey(0))
    n = policy.param_count(shapes)
    zeros = jax.tree.map(lambda s: np.zeros(s.shape, s.dtype), shapes)
    size = len(serialization.msgpack_serialize(zeros))
    assert 50_000 < n < 1_000_000
    # Parameters plus Adam's two moments must stay well under 10 MB in a checkpoint.
    assert 3 * size < 10 * 2**20


def test_bad_network_config():
    with pytest.raises(ValueError, match="conv_features"):
        policy.NetworkConfig(conv_features=())
    with pytest.raises(ValueError, match="lstm_features"):
        policy.NetworkConfig(lstm_features=0)
