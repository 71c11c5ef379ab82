"""The candidate scorer: its features, its masked categorical choice, equivariance, the LSTM reset."""

from __future__ import annotations

import functools
import math
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxplore import policy, scorer
from jaxplore.sim.env import filter_costs, normalised_terms, select
from jaxplore.sim.frontiers import Candidates

TRUNK = policy.NetworkConfig(conv_features=(4, 4, 4, 4), skip_features=4, dense_features=16, lstm_features=8)
TINY = scorer.ScorerConfig(
    network=TRUNK, embed_features=8, mlp_features=16, attention_layers=1, attention_heads=2
)
T, B, K, F = 2, 2, 5, scorer.NUM_FEATURES


@pytest.fixture(scope="module")
def net_and_params():
    params = scorer.init_params(jax.random.PRNGKey(0), TINY)
    # A larger actor than the near-zero init, so that the logits differ visibly between slots.
    params = {**params, "actor": jax.tree.map(lambda a: a * 300.0, params["actor"])}
    net = scorer.CandidateScorer(TINY)
    return jax.jit(functools.partial(scorer.step, net)), params, jax.jit(net.apply)


def _inputs(seed, valid):
    keys = jax.random.split(jax.random.PRNGKey(seed), 2)
    obs = jax.random.uniform(keys[0], (T, B) + policy.OBS_SHAPE)
    features = jax.random.normal(keys[1], (T, B, K, F))
    valid = jnp.asarray(valid, bool)
    return obs, jnp.where(valid[..., None], features, 0.0), valid


VALID = np.array([[[1, 0, 1, 1, 0], [1, 1, 1, 1, 1]], [[0, 0, 1, 0, 1], [1, 0, 0, 0, 0]]], bool)


def _candidates(rc, valid, size, gain, distance):
    return Candidates(
        rc=jnp.asarray(rc, jnp.int32),
        valid=jnp.asarray(valid, bool),
        size=jnp.asarray(size, jnp.int32),
        gain=jnp.asarray(gain, jnp.float32),
        distance=jnp.asarray(distance, jnp.float32),
    )


# One compiled program per call pattern (op-by-op dispatch compiles every primitive on its own).
_features = jax.jit(scorer.candidate_features, static_argnums=(3, 5))


def test_features_hand_worked():
    # 0.5 m cells; the robot at the centre of cell (10, 10) = (5.25, 5.25) m, heading +y.
    cands = _candidates(
        rc=[(16, 10), (4, 10), (10, 14), (0, 0)],  # 3 m ahead, 3 m behind, 2 m to the right, invalid
        valid=[True, True, True, False],
        size=[20, 8, 12, 0],
        gain=[400.0, 100.0, 200.0, 0.0],
        distance=[4.0, 3.0, 2.5, np.inf],
    )
    visited = np.zeros((24, 24), bool)
    visited[5, 10] = True  # 0.5 m from the one behind
    visited[0, 1] = True  # beside the invalid slot: it must stay all zeros
    pose = jnp.array([5.25, 5.25, math.pi / 2])
    got = _features(cands, pose, jnp.int32(7), 0.5, jnp.asarray(visited), 1.0)
    # valid, d_norm, g_norm, d / 20 m, g * 0.25 m^2 / 100 m^2, forward / 20, left / 20, cos, sin,
    # size * 0.5 m / 10 m, near visited, 7 / 100
    expected = np.array(
        [
            [1, 4 / 4, 400 / 400, 4 / 20, 1.0, 3 / 20, 0, 1, 0, 1.0, 0, 0.07],
            [1, 3 / 4, 100 / 400, 3 / 20, 0.25, -3 / 20, 0, -1, 0, 0.4, 1, 0.07],
            [1, 2.5 / 4, 200 / 400, 2.5 / 20, 0.5, 0, -2 / 20, 0, -1, 0.6, 0, 0.07],
            [0] * 12,
        ],
        np.float32,
    )
    assert got.shape == (4, scorer.NUM_FEATURES) and got.dtype == jnp.float32
    np.testing.assert_allclose(got, expected, atol=1e-6)
    # Without a stop history (a real robot) only the visited-nearby column changes.
    alone = scorer.state_features(SimpleNamespace(candidates=cands, pose=pose, step_count=jnp.int32(7)), 0.5)
    near = scorer.FEATURE_NAMES.index("near_visited")
    np.testing.assert_array_equal(np.delete(alone, near, 1), np.delete(got, near, 1))
    assert not np.any(alone[:, near])


def test_features_follow_the_filter_layer():
    rng = np.random.default_rng(3)
    for _ in range(5):
        valid = rng.random(8) < 0.7
        valid[0] = True
        cands = _candidates(
            rng.integers(0, 40, (8, 2)) * valid[:, None],
            valid,
            rng.integers(1, 50, 8) * valid,
            np.where(valid, rng.uniform(0, 900, 8), 0),
            np.where(valid, rng.uniform(0.5, 30, 8), np.inf),
        )
        feats = np.asarray(_features(cands, jnp.array([3.0, 4.0, 1.0]), jnp.int32(2), 0.25))
        d_norm, g_norm = normalised_terms(cands)
        np.testing.assert_array_equal(feats[:, 1], d_norm)
        np.testing.assert_array_equal(feats[:, 2], g_norm)
        for w in (0.0, 0.3, 0.8, 1.0):
            cost = np.where(valid, w * feats[:, 1] + (1 - w) * (1 - feats[:, 2]), np.inf)
            assert int(select(cands, jnp.float32(w))) == int(np.argmin(cost))
        assert np.all(feats[~valid] == 0) and np.all(feats[valid, 0] == 1)


def test_feature_inputs_refused():
    cands = _candidates([(1, 1)], [True], [3], [5.0], [1.0])
    with pytest.raises(ValueError, match="pose must be float32"):
        scorer.candidate_features(cands, jnp.zeros(2), 0, 0.1)
    with pytest.raises(ValueError, match="near_visited_m"):
        scorer.candidate_features(cands, jnp.zeros(3), 0, 0.1, near_visited_m=-1.0)
    batched = jax.tree.map(lambda a: a[None], cands)
    with pytest.raises(ValueError, match="one decision"):
        scorer.candidate_features(batched, jnp.zeros(3), 0, 0.1)


@pytest.mark.parametrize(
    "overrides, field",
    [
        ({"embed_features": 0}, "ScorerConfig.embed_features"),
        ({"mlp_features": -2}, "ScorerConfig.mlp_features"),
        ({"attention_heads": 0}, "ScorerConfig.attention_heads"),
        ({"attention_layers": -1}, "ScorerConfig.attention_layers"),
        ({"attention_layers": 1.5}, "ScorerConfig.attention_layers"),
        ({"embed_features": 10, "attention_heads": 4}, "ScorerConfig.embed_features must be divisible"),
        ({"network": {"lstm_features": 8}}, "ScorerConfig.network"),
        ({"prior_w": 1.5}, "ScorerConfig.prior_w"),
        ({"prior_w": float("nan")}, "ScorerConfig.prior_w"),
        ({"prior_w": 0.5, "prior_temperature": 0.0}, "ScorerConfig.prior_temperature"),
    ],
)
def test_config_refuses_bad_sizes(overrides, field):
    with pytest.raises(ValueError, match=field):
        scorer.ScorerConfig(**overrides)


def test_prior_starts_at_the_hybrid_rule():
    # A fresh scorer with the prior is the filter layer's softmax: its mode is env.select's
    # candidate and its probabilities softmax(-filter_costs / temperature), whatever the map shows.
    w, tau = 0.5, 0.05
    cfg = scorer.ScorerConfig(**{**TINY.__dict__, "prior_w": w, "prior_temperature": tau})
    params = scorer.init_params(jax.random.PRNGKey(4), cfg)
    step = jax.jit(functools.partial(scorer.step, scorer.CandidateScorer(cfg)))
    rng = np.random.default_rng(5)
    cands = []
    for _ in range(B):
        valid = rng.random(K) < 0.8
        valid[1] = True
        cands.append(
            _candidates(
                rng.integers(0, 40, (K, 2)) * valid[:, None],
                valid,
                rng.integers(1, 50, K) * valid,
                np.where(valid, rng.uniform(0, 900, K), 0),
                np.where(valid, rng.uniform(0.5, 30, K), np.inf),
            )
        )
    feats = jnp.stack([_features(c, jnp.array([3.0, 4.0, 1.0]), jnp.int32(2), 0.25) for c in cands])
    valid = jnp.stack([c.valid for c in cands])
    obs = jax.random.uniform(jax.random.PRNGKey(6), (B,) + policy.OBS_SHAPE)
    _, dist, _ = step(params, scorer.initial_carry(cfg, B), obs, jnp.ones(B, bool), feats, valid)
    for b, c in enumerate(cands):
        cost = np.asarray(filter_costs(c, jnp.float32(w)), np.float64)
        expected = np.where(c.valid, np.exp(-(cost - cost[c.valid].min()) / tau), 0.0)
        probs = np.asarray(dist.probs()[b])
        np.testing.assert_allclose(probs, expected / expected.sum(), rtol=1e-4, atol=1e-7)
        assert int(dist.mode()[b]) == int(select(c, jnp.float32(w)))


def test_invalid_slots_get_nothing(net_and_params):
    _, params, apply = net_and_params
    obs, feats, valid = _inputs(1, VALID)
    carry0 = scorer.initial_carry(TINY, B)
    _, dist, value = apply({"params": params}, carry0, obs, jnp.ones((T, B), bool), feats, valid)
    probs = np.asarray(dist.probs())
    assert dist.logits.shape == (T, B, K) and value.shape == (T, B)
    assert np.all(probs[~VALID] == 0) and np.all(np.asarray(dist.logits)[~VALID] == scorer.MASKED_LOGIT)
    np.testing.assert_allclose(probs.sum(-1), 1.0, rtol=1e-6)
    assert np.ptp(probs[0, 1]) > 1e-3  # the scorer does tell the candidates apart
    draws = np.asarray(jax.vmap(dist.sample)(jax.random.split(jax.random.PRNGKey(2), 500)))
    assert np.all(np.take_along_axis(np.broadcast_to(VALID, (500,) + VALID.shape), draws[..., None], -1))
    assert np.all(np.take_along_axis(VALID, np.asarray(dist.mode())[..., None], -1))
    # The valid slots' logits and the value do not depend on what the invalid slots hold.
    noise = jax.random.normal(jax.random.PRNGKey(4), feats.shape) * (~valid[..., None])
    _, dist2, value2 = apply({"params": params}, carry0, obs, jnp.ones((T, B), bool), feats + noise, valid)
    np.testing.assert_array_equal(dist2.logits, dist.logits)
    np.testing.assert_array_equal(value2, value)


def test_sample_follows_the_probabilities():
    logits = jnp.array([0.5, scorer.MASKED_LOGIT, -1.0, 1.2])
    dist = scorer.Categorical(logits=logits, valid=jnp.array([True, False, True, True]))
    draws = np.asarray(jax.vmap(dist.sample)(jax.random.split(jax.random.PRNGKey(5), 20000)))
    counts = np.bincount(draws, minlength=4)
    p = np.exp([0.5, -np.inf, -1.0, 1.2]) / np.exp([0.5, -1.0, 1.2]).sum()
    assert counts[1] == 0
    # Binomial standard errors are below 0.0036 here: 5 of them is no chance failure.
    np.testing.assert_allclose(counts / draws.size, p, atol=0.018)
    np.testing.assert_allclose(dist.entropy(), -np.sum(p[p > 0] * np.log(p[p > 0])), rtol=1e-5)


def test_one_valid_slot_and_none():
    raw = jnp.array([[0.3, 7.0, -2.0], [0.3, 7.0, -2.0]])
    valid = jnp.array([[False, True, False], [False, False, False]])

    def terms(raw):
        dist = scorer.Categorical(logits=jnp.where(valid, raw, scorer.MASKED_LOGIT), valid=valid)
        return dist.log_prob(dist.mode()), dist.entropy(), dist

    log_prob, entropy, dist = terms(raw)
    np.testing.assert_array_equal(dist.probs()[0], [0.0, 1.0, 0.0])
    assert float(log_prob[0]) == 0.0 and float(entropy[0]) == 0.0
    assert int(dist.mode()[0]) == 1 and int(dist.sample(jax.random.PRNGKey(0))[0]) == 1
    # No valid slot (a finished episode): slot 0, a finite log-probability, no entropy.
    assert int(dist.mode()[1]) == 0 and int(dist.sample(jax.random.PRNGKey(0))[1]) == 0
    assert np.isfinite(log_prob[1]) and float(entropy[1]) == 0.0
    grad = jax.jit(jax.grad(lambda r: jnp.sum(terms(r)[0] + terms(r)[1])))(raw)
    assert np.all(np.isfinite(grad))


def test_logits_permute_with_the_candidates(net_and_params):
    _, params, apply = net_and_params
    obs, feats, valid = _inputs(6, VALID)
    # The decision index column is the same in every slot of a decision, as candidate_features makes it.
    feats = feats.at[..., scorer.FEATURE_NAMES.index("decision")].set(0.05 * valid)
    carry0 = scorer.initial_carry(TINY, B)
    reset = jnp.ones((T, B), bool)
    _, dist, value = apply({"params": params}, carry0, obs, reset, feats, valid)
    perm = np.array([3, 0, 4, 1, 2])
    _, dist_p, value_p = apply({"params": params}, carry0, obs, reset, feats[:, :, perm], valid[:, :, perm])
    np.testing.assert_allclose(dist_p.logits, dist.logits[:, :, perm], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(value_p, value, rtol=1e-5, atol=1e-6)


def test_lstm_reset_and_memory(net_and_params):
    one, params, apply = net_and_params
    obs, feats, valid = _inputs(7, np.ones((T, B, K), bool))
    # Two environments with different first observations, then the same second decision.
    obs = obs.at[1, 1].set(obs[1, 0])
    feats = feats.at[:, 1].set(feats[:, 0])
    carry0 = jax.tree.map(lambda z: z + 0.5, scorer.initial_carry(TINY, B))  # shows a missed reset
    _, fresh, fresh_value = one(
        params, scorer.initial_carry(TINY, B), obs[1], jnp.zeros(B, bool), feats[1], valid[1]
    )

    reset = jnp.array([[True, True], [True, True]])
    _, dist, value = apply({"params": params}, carry0, obs, reset, feats, valid)
    np.testing.assert_allclose(dist.logits[1], fresh.logits, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(value[1], fresh_value, rtol=1e-6, atol=1e-6)

    kept = jnp.array([[True, True], [False, False]])
    carry, dist, value = apply({"params": params}, carry0, obs, kept, feats, valid)
    assert np.max(np.abs(dist.logits[1, 0] - dist.logits[1, 1])) > 1e-4
    assert abs(float(value[1, 0] - value[1, 1])) > 1e-5
    assert carry[0].shape == (B, TRUNK.lstm_features)


def test_one_slot_network(net_and_params):
    # No parameter depends on K: the same parameters score a single slot, with certainty.
    one, params, _ = net_and_params
    obs = jnp.zeros((B,) + policy.OBS_SHAPE)
    _, dist, value = one(
        params,
        scorer.initial_carry(TINY, B),
        obs,
        jnp.ones(B, bool),
        jnp.ones((B, 1, F)),
        jnp.ones((B, 1), bool),
    )
    assert dist.logits.shape == (B, 1) and np.isfinite(value).all()
    np.testing.assert_array_equal(dist.probs(), 1.0)


def _shapes(cfg_net, *inputs):
    tree = jax.eval_shape(lambda: cfg_net.init(jax.random.PRNGKey(0), *inputs)["params"])
    return {jax.tree_util.keystr(p): x.shape for p, x in jax.tree_util.tree_leaves_with_path(tree)}


def test_parameter_count_and_shared_trunk():
    cfg = scorer.ScorerConfig()
    carry, obs, reset = (
        scorer.initial_carry(cfg, 1),
        jnp.zeros((1, 1) + policy.OBS_SHAPE),
        jnp.zeros((1, 1), bool),
    )
    feats, valid = jnp.zeros((1, 1, 2, F)), jnp.ones((1, 1, 2), bool)
    mine = _shapes(scorer.CandidateScorer(cfg), carry, obs, reset, feats, valid)
    paper = _shapes(policy.ActorCritic(cfg.network), carry, obs, reset)
    trunk = {k: v for k, v in paper.items() if not k.startswith(("['actor']", "['critic']"))}
    assert {k: mine[k] for k in trunk} == trunk  # the same trunk names and shapes as the w-policy

    e, m, lstm, h = cfg.embed_features, cfg.mlp_features, cfg.network.lstm_features, cfg.attention_heads
    block = 2 * 2 * e + 3 * (e * h * (e // h) + e) + (e * e + e) + (e * m + m) + (m * e + e)
    heads = (
        (F * m + m)
        + (m * e + e)
        + (lstm * e + e)
        + cfg.attention_layers * block
        + 2 * e
        + (e + 1)
        + (lstm + e + 1)
    )
    count = sum(math.prod(s) for s in mine.values())
    assert count == sum(math.prod(s) for s in trunk.values()) + heads
    print(f"CandidateScorer(ScorerConfig()): {count} parameters, {4 * count / 1e6:.2f} MB as float32")
    assert count == 506_866 and 4 * count < 10e6  # the module docstring's number
