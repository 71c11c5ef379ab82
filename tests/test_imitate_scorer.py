"""train/imitate_scorer.py: the scorer's cloning loss learns a labelled slot, the decision weights by
hand, and the agreement report on hand-worked candidates (a fresh scorer's mode is its prior's rule)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import SimpleNamespace

import jax
import numpy as np
import pytest

from jaxplore import policy, scorer
from jaxplore.sim.env import ExplorationEnv
from jaxplore.study import baselines, learned
from jaxplore.study.episodes import from_baseline
from jaxplore.training.checkpoint import load_policy
from tiny_configs import TINY
from tiny_policies import write_scorer_file

REPO = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("imitate_scorer", REPO / "train" / "imitate_scorer.py")
imitate_scorer = importlib.util.module_from_spec(_spec)
sys.modules["imitate_scorer"] = imitate_scorer
_spec.loader.exec_module(imitate_scorer)
imitate = imitate_scorer.load_imitate()

TRUNK = policy.NetworkConfig(conv_features=(4, 4, 4, 4), skip_features=4, dense_features=16, lstm_features=8)
CFG = scorer.ScorerConfig(
    network=TRUNK, embed_features=8, mlp_features=16, attention_layers=1, attention_heads=2, prior_w=0.5
)
N, T, K = 2, 2, 4

# The hand-worked candidates of test_imitate: (d_n, g_n) = A (1, 1), B (0.2, 0.2), C (0.6, 0.85),
# slot 3 empty. Hybrid 0.50/0.50's costs: A 0.5, B 0.5, C 0.375, so the prior's mode is C (slot 2).
HAND_FEATURES = np.zeros((K, scorer.NUM_FEATURES), np.float32)
for _slot, (_d, _g) in enumerate([(1.0, 1.0), (0.2, 0.2), (0.6, 0.85)]):
    HAND_FEATURES[_slot, [0, 1, 2]] = 1.0, _d, _g


def hand_data(chosen, base, option_score=None) -> "imitate.Dataset":
    valid = HAND_FEATURES[:, 0] > 0
    tile = lambda a: np.broadcast_to(a, (N, T) + a.shape).copy()
    return imitate.Dataset(
        obs=np.ones((N, T, 3, 64, 64), np.uint8),
        step=np.ones((N, T), bool),
        informative=np.ones((N, T), bool),
        lo=np.zeros((N, T), np.float32),
        hi=np.ones((N, T), np.float32),
        chosen=np.asarray(chosen, np.int32),
        cands=imitate.Cands(tile(valid), tile(np.ones(K, np.float32)), tile(np.ones(K, np.float32))),
        seeds=np.arange(N),
        base=np.asarray(base, np.int32),
        gain_over_base=np.zeros((N, T), np.float32),
        features=tile(HAND_FEATURES),
        option_score=option_score,
    )


@pytest.fixture(scope="module")
def fresh():
    params = scorer.init_params(jax.random.PRNGKey(0), CFG)
    return scorer.CandidateScorer(CFG), params


def test_fresh_scorer_agreement_by_hand(fresh):
    net, params = fresh
    # The oracle chose C three times and A once; the base rule chose C each time (its prior's mode).
    data = hand_data(chosen=[[2, 2], [2, 0]], base=[[2, 2], [2, 2]])
    r = imitate_scorer.evaluate_scorer(net, params, data, batch=1)
    assert r["decisions"] == 4 and r["agree"] == 0.75 and r["agree_base"] == 0.75
    assert r["mode_is_base"] == 1.0
    # Probabilities of the prior alone: softmax(-cost / 0.05) over A, B, C = exp(-10), exp(-10), exp(-7.5).
    logits = np.array([-10.0, -10.0, -7.5])
    p = np.exp(logits - logits.max()) / np.exp(logits - logits.max()).sum()
    assert r["loss"] == pytest.approx(-(3 * np.log(p[2]) + np.log(p[0])) / 4, rel=1e-4)
    assert r["entropy"] == pytest.approx(-(p * np.log(p)).sum(), rel=1e-4)
    assert "value_gain" not in r


def test_value_gain_by_hand(fresh):
    net, params = fresh
    # Windowed scores of A, B, C (slot 3 no option). The scorer's mode is C everywhere (its prior).
    scores = np.array(
        [
            [[100.0, 50.0, 80.0, np.nan], [10.0, 20.0, 40.0, np.nan]],
            [[60.0, 60.0, 60.0, np.nan], [0] * 3 + [np.nan]],
        ],
        np.float32,
    )
    data = hand_data(chosen=[[0, 2], [2, 2]], base=[[1, 1], [0, 2]], option_score=scores)
    data.informative[1, 1] = False
    r = imitate_scorer.evaluate_scorer(net, params, data)
    # Three decisions: (C - base) / best = (80 - 50) / 100, (40 - 20) / 40, (60 - 60) / 60;
    # the oracle's own (best - base) / best = 0.5, 0.5, 0.
    assert r["value_gain"] == pytest.approx((0.3 + 0.5 + 0.0) / 3)
    assert r["oracle_gain"] == pytest.approx((0.5 + 0.5 + 0.0) / 3)


def test_soft_targets_by_hand():
    scores = np.full((N, T, K), np.nan, np.float32)
    scores[0, 0, :3] = 100.0, 95.0, 50.0
    data = hand_data(chosen=[[0, 1], [2, 0]], base=np.zeros((N, T)), option_score=scores)
    q = imitate_scorer.targets(data, "soft", temperature=0.05)
    # exp((s - 100) / 5): 1, e^-1, e^-10, normalised; the other decisions have no scores: one-hot.
    e = np.exp([0.0, -1.0, -10.0])
    np.testing.assert_allclose(q[0, 0], np.append(e / e.sum(), 0.0), rtol=1e-6)
    np.testing.assert_array_equal(q[0, 1], [0, 1, 0, 0])
    np.testing.assert_array_equal(q[1, 0], [0, 0, 1, 0])
    np.testing.assert_array_equal(imitate_scorer.targets(data, "oracle")[0, 0], [1, 0, 0, 0])
    with pytest.raises(ValueError, match="temperature"):
        imitate_scorer.targets(data, "soft", temperature=0.0)
    with pytest.raises(ValueError, match="target"):
        imitate_scorer.targets(data, "best")
    data.option_score = None
    with pytest.raises(ValueError, match="option scores"):
        imitate_scorer.targets(data, "soft")


def test_cloning_loss_learns_the_labelled_slot(fresh):
    import optax

    net, params = fresh
    # Labels that leave the prior: B (slot 1) everywhere; one decision does not count.
    data = hand_data(chosen=np.ones((N, T)), base=np.full((N, T), 2))
    data.informative[1, 1] = False
    how = imitate_scorer.scorer_cloning(net, select="value")
    optimiser = optax.adam(3e-2)
    step, opt_state = how.update(optimiser), optimiser.init(params)
    inputs = how.inputs(data)
    first = float(imitate_scorer.scorer_loss(net, params, *inputs))
    for _ in range(25):
        params, opt_state, _ = step(params, opt_state, *inputs)
    assert float(imitate_scorer.scorer_loss(net, params, *inputs)) < 0.25 * first
    r = imitate_scorer.evaluate_scorer(net, params, data)
    assert r["decisions"] == 3 and r["agree"] == 1.0 and r["mode_is_base"] == 0.0


def test_decision_weights_by_hand():
    data = SimpleNamespace(
        step=np.array([[True, True, True, False]]),
        informative=np.array([[True, True, False, True]]),
        gain_over_base=np.array([[0.0, 4.0, 8.0, 2.0]], np.float32),
    )
    np.testing.assert_array_equal(imitate_scorer.decision_weights(data), [[1, 1, 0, 0]])
    # gap: 1 + gap / (mean of the counted positive gaps, 4): only decision 1 has one.
    np.testing.assert_allclose(imitate_scorer.decision_weights(data, "gap"), [[1, 2, 0, 0]])
    with pytest.raises(ValueError, match="weighting"):
        imitate_scorer.decision_weights(data, "square")


def test_labels_without_features_are_refused():
    data = hand_data(chosen=np.zeros((N, T)), base=np.zeros((N, T)))
    data.features = None
    with pytest.raises(ValueError, match="--oracle candidate"):
        imitate_scorer.evaluate_scorer(None, None, data)
    with pytest.raises(ValueError, match="select"):
        imitate_scorer.scorer_cloning(None, select="agree")
    value = imitate_scorer.scorer_cloning(None, select="value")
    with pytest.raises(ValueError, match="option scores"):
        value.criterion({"loss": 1.0})


def test_label_summary_by_hand(tmp_path):
    # Three decisions, two informative: the oracle kept the base rule once (gain 0) and once left it
    # for a score of 80 against 60 ((80 - 60) / 80 = 0.25).
    np.savez(
        tmp_path / "seed_0000007.npz",
        seed=7,
        n_steps=3,
        n_options=np.array([1, 5, 5]),
        score=np.array([np.nan, 50.0, 80.0]),
        base_score=np.array([np.nan, 50.0, 60.0]),
        chosen=np.array([0, 2, 3]),
        base=np.array([0, 2, 1]),
    )
    csv = imitate_scorer.label_summary([tmp_path / "seed_0000007.npz"])
    assert csv == "seed,decisions,informative,oracle_is_base,oracle_gain\n7,3,2,0.5000,0.1250\n"


# ------------------------------------------------------------------ tune-prior: the prior's temperature
@pytest.fixture(scope="module")
def prior_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("prior") / "scorer.msgpack"
    path = write_scorer_file(path, actor_scale=30.0, prior_w=0.5)
    return path, load_policy(path)


def test_a_prior_temperature_changes_only_the_prior(prior_file):
    """logits(T1) - logits(T2) = -cost (1 / T1 - 1 / T2) on the valid slots, cost = the filter
    layer's 0.5 d_n + 0.5 (1 - g_n) (worked in numpy): the learned part and the file's other
    settings stay as they were."""
    _, loaded = prior_file
    cfg_a, apply_a = imitate_scorer.with_prior_temperature(loaded, 0.02)
    cfg_b, apply_b = imitate_scorer.with_prior_temperature(loaded, 0.2)
    assert cfg_a.policy.prior_temperature == 0.02 and cfg_b.policy.prior_temperature == 0.2
    assert cfg_a.replace(policy=loaded.file.train_cfg.policy) == loaded.file.train_cfg
    params = jax.tree.map(np.asarray, loaded.params)
    rng = np.random.default_rng(3)
    k = 4
    features = np.zeros((1, k, scorer.NUM_FEATURES), np.float32)
    features[0, :, 3:] = rng.uniform(0, 1, (k, scorer.NUM_FEATURES - 3))
    features[0, :3, 0] = 1.0
    features[0, :3, 1:3] = [(1.0, 1.0), (0.2, 0.2), (0.6, 0.85)]
    valid = features[..., 0] > 0
    obs = rng.uniform(0, 1, (1, 3, 64, 64)).astype(np.float32)
    logits = []
    for apply in (apply_a, apply_b):
        _, dist, _ = apply(params, apply.initial_carry(1), obs, np.ones(1, bool), features, valid)
        logits.append(np.asarray(dist.logits)[0, :3])
    cost = 0.5 * features[0, :3, 1] + 0.5 * (1.0 - features[0, :3, 2])
    np.testing.assert_allclose(logits[0] - logits[1], -cost * (1 / 0.02 - 1 / 0.2), rtol=1e-4)


def test_tuning_refuses_comparison_worlds_and_scorers_without_a_prior(prior_file, tmp_path):
    assert imitate_scorer.tuning_seeds(3, 900_000) == [900_000, 900_001, 900_002]
    with pytest.raises(ValueError, match="training worlds"):
        imitate_scorer.tuning_seeds(3, 999_999)
    with pytest.raises(ValueError, match="--worlds"):
        imitate_scorer.tuning_seeds(1, 0)
    no_prior = load_policy(write_scorer_file(tmp_path / "plain.msgpack"))
    with pytest.raises(ValueError, match="no hybrid-rule prior"):
        imitate_scorer.with_prior_temperature(no_prior, 0.05)
    with pytest.raises(ValueError, match="w-policy"):
        imitate_scorer.with_prior_temperature(load_policy(learned.default_policy_path()), 0.05)
    path, loaded = prior_file
    with pytest.raises(ValueError, match="temperatures"):
        imitate_scorer.tune_prior_temperature(loaded, [0.05, 0.0], None, [0, 1], {"x": None})
    # The command line refuses before any episode runs or anything is written.
    out = tmp_path / "tuned"
    with pytest.raises(ValueError, match="training worlds"):
        imitate_scorer.cmd_tune_prior(
            imitate_scorer.parse_args(
                ["tune-prior", "--policy", str(path), "--seed-start", "1000000", "--out", str(out)]
            )
        )
    assert not out.exists()
    # Nor may it write over the file it tunes (a run folder's policy.msgpack, given as the file or
    # as the folder). A tiny run settles it quickly should the refusal ever fail.
    run = tmp_path / "run"
    run.mkdir()
    (run / "policy.msgpack").write_bytes(path.read_bytes())
    before = (run / "policy.msgpack").read_bytes()
    for given in (run / "policy.msgpack", run):
        with pytest.raises(ValueError, match="overwrite the policy being tuned"):
            imitate_scorer.cmd_tune_prior(
                imitate_scorer.parse_args(
                    ["tune-prior", "--policy", str(given), "--out", str(run), "--worlds", "2"]
                    + ["--max-decisions", "1", "--temperatures", "0.05"]
                )
            )
    assert (run / "policy.msgpack").read_bytes() == before
    assert sorted(run.iterdir()) == [run / "policy.msgpack"]


def test_a_prior_near_zero_temperature_is_the_rule(prior_file):
    """At a temperature near 0 the prior outweighs any learned logit: the scorer's episodes are
    Hybrid 0.50/0.50's, world by world (the filter layer's reference run beside it)."""
    _, loaded = prior_file
    env = ExplorationEnv(TINY.replace(i_max=6))
    per_world, best = imitate_scorer.tune_prior_temperature(
        loaded,
        [1e-5, 100.0],
        env,
        [5, 6],
        {"hybrid_50_50": from_baseline(baselines.hybrid(0.5))},
        max_decisions=6,
        batch=2,
    )
    assert set(per_world) == {"hybrid_50_50", "T=1e-05", "T=100"}
    assert per_world["T=1e-05"] == per_world["hybrid_50_50"]
    assert all(len(v) == 2 for v in per_world.values())
    means = {t: np.mean(per_world[imitate_scorer.temperature_name(t)]) for t in (1e-5, 100.0)}
    assert best == max(means, key=means.get)
