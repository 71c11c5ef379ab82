"""train/imitate.py: the selecting interval by hand, the interval mass against scipy, the cloning loss
decreasing on a tiny synthetic dataset, and the label generation (its labels against the filter
layer, its observations against ``env.observe``, its resume)."""

from __future__ import annotations

import importlib.util
import json
import shutil
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from jaxplore import scorer
from jaxplore.policy import ActorCritic, Beta, NetworkConfig, init_params
from jaxplore.sim.env import ExplorationEnv
from tiny_configs import TINY
from tiny_policies import write_scorer_file

REPO = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("imitate", REPO / "train" / "imitate.py")
imitate = importlib.util.module_from_spec(_spec)
sys.modules["imitate"] = imitate
_spec.loader.exec_module(imitate)
# ``train/imitate_scorer.py``, loaded once; it shares this ``imitate`` module.
_spec = importlib.util.spec_from_file_location("imitate_scorer", REPO / "train" / "imitate_scorer.py")
imitate_scorer = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(imitate_scorer)

W_GRID = tuple(round(0.1 * i, 1) for i in range(11))

# Three candidates, worked by hand. Maxima d = 10 m, g = 100 cells, so (d_n, g_n) = A (1, 1),
# B (0.2, 0.2), C (0.6, 0.85); costs w d_n + (1 - w)(1 - g_n): A = w, B = 0.8 - 0.6 w,
# C = 0.15 + 0.45 w. A is cheapest up to w = 0.15 / 0.55 = 3/11, C up to 0.65 / 1.05 = 13/21, then B.
HAND = dict(
    valid=np.array([[True, True, True, False]]),
    distance=np.array([[10.0, 2.0, 6.0, np.inf]], np.float32),
    gain=np.array([[100.0, 20.0, 85.0, 0.0]], np.float32),
)
HAND_INTERVALS = {0: (0.0, 3 / 11), 2: (3 / 11, 13 / 21), 1: (13 / 21, 1.0)}
HAND_GRID = {0: (0.0, 0.1, 0.2), 2: (0.3, 0.4, 0.5, 0.6), 1: (0.7, 0.8, 0.9, 1.0)}


@pytest.mark.parametrize("slot", [0, 1, 2])
def test_selecting_interval_by_hand(slot):
    lo, hi = imitate.selecting_interval(HAND["valid"], HAND["distance"], HAND["gain"], np.array([slot]))
    assert (lo[0], hi[0]) == pytest.approx(HAND_INTERVALS[slot], abs=1e-6)
    # The filter layer itself picks this slot exactly at the grid ws worked out by hand.
    cands = imitate.Cands(*(jnp.asarray(HAND[k]) for k in ("valid", "distance", "gain")))
    picked = [int(imitate.selects(cands, jnp.float32(w))[0]) for w in W_GRID]
    assert tuple(w for w, p in zip(W_GRID, picked) if p == slot) == HAND_GRID[slot]
    selected_by = np.array([[w in HAND_GRID[slot] for w in W_GRID]])
    # The cloning target: the exact interval, already containing its grid ws.
    L, H = imitate.label_interval(selected_by, lo, hi, ws=W_GRID)
    assert (L[0], H[0]) == pytest.approx(HAND_INTERVALS[slot], abs=1e-6)


def test_invalid_slot_wins_nowhere_and_targets_widen():
    lo, hi = imitate.selecting_interval(HAND["valid"], HAND["distance"], HAND["gain"], np.array([3]))
    assert lo[0] > hi[0]
    # A grid w that selects a slot outside its float64 interval (a float32 tie) widens the target;
    # a degenerate interval gets the minimum width around its middle.
    L, H = imitate.label_interval(
        np.array([[False] * 5 + [True] + [False] * 5]), np.array([0.52]), np.array([0.6]), ws=W_GRID
    )
    assert (L[0], H[0]) == pytest.approx((0.5, 0.6))
    L, H = imitate.label_interval(
        np.zeros((1, 11), bool), np.array([0.3]), np.array([0.3]), ws=W_GRID, min_width=0.02
    )
    assert (L[0], H[0]) == pytest.approx((0.29, 0.31))


def test_observation_codes_round_trip_and_reject_other_values():
    obs = np.array([0.0, 0.5, 1.0, 1.0], np.float32).reshape(1, 4)
    codes = imitate.encode_obs(obs)
    assert codes.dtype == np.uint8 and codes.tolist() == [[0, 1, 2, 2]]
    np.testing.assert_array_equal(np.asarray(imitate.decode_obs(codes)), obs)
    with pytest.raises(ValueError, match="0.5"):
        imitate.encode_obs(np.array([0.25], np.float32))


def test_interval_mass_matches_scipy():
    a, b = jnp.array([1.5, 3.0, 20.0]), jnp.array([2.0, 7.0, 15.0])
    lo, hi = jnp.array([0.1, 0.0, 0.5]), jnp.array([0.4, 0.62, 0.6])
    got = np.exp(np.asarray(imitate.interval_log_mass(Beta(a, b), lo, hi)))
    want = stats.beta.cdf(hi, a, b) - stats.beta.cdf(lo, a, b)
    np.testing.assert_allclose(got, want, rtol=1e-4)
    assert np.all(np.isfinite(jax.grad(lambda x: imitate.interval_log_mass(Beta(x, b), lo, hi).sum())(a)))


def test_bc_loss_decreases_on_tiny_synthetic_data():
    import optax

    cfg = NetworkConfig(
        conv_features=(4, 4), first_kernel=3, skip_features=2, dense_features=8, lstm_features=8
    )
    net = ActorCritic(cfg)
    params = init_params(jax.random.PRNGKey(0), cfg, (3, 16, 16))
    rng = np.random.default_rng(0)
    obs = jnp.asarray(rng.integers(0, 3, (2, 5, 3, 16, 16)), jnp.uint8)
    # Targets that need the policy to move its w away from 0.5 (the start's mean): high intervals.
    lo, hi = jnp.full((2, 5), 0.8), jnp.full((2, 5), 0.95)
    weight = jnp.ones((2, 5)).at[1, 4].set(0.0)
    step = imitate.make_bc_step(net, optax.adam(1e-2))
    opt_state = optax.adam(1e-2).init(params)
    first = float(imitate.bc_loss(net, params, obs, lo, hi, weight))
    for _ in range(30):
        params, opt_state, loss = step(params, opt_state, obs, lo, hi, weight)
    last = float(imitate.bc_loss(net, params, obs, lo, hi, weight))
    assert last < 0.5 * first
    assert float(imitate.unroll(net, params, obs).mean().mean()) > 0.7


def test_split_and_seed_checks():
    train, val = imitate.split_worlds(20, 0.15)
    assert len(val) == 3 and len(train) == 17 and not set(train) & set(val)
    with pytest.raises(ValueError, match="training range"):
        imitate.check_train_seeds([5, 1_000_000])


def test_labels_command_refuses_no_worlds(capsys):
    assert imitate.main(["labels", "--worlds", "0"]) == 2
    assert "--worlds and --batch must be >= 1, got 0" in capsys.readouterr().err
    assert imitate.main(["labels", "--max-decisions", "0"]) == 2  # 0 no longer means the shipped i_max
    assert "--max-decisions must be in [1, the shipped config's i_max 160], got 0" in capsys.readouterr().err


@pytest.fixture(scope="module")
def labelled(tmp_path_factory):
    hr = imitate.load_headroom()
    env = ExplorationEnv(TINY.replace(i_max=5))
    oc = hr.OracleConfig(window_m=3.0, cap=1, chunk=2, workers=2)
    out = tmp_path_factory.mktemp("labels")
    first = imitate.label_worlds(
        env, [3, 4], out, oc, max_decisions=5, batch=2, n_victims=2, log=lambda m: None
    )
    candidate_out = tmp_path_factory.mktemp("candidate_labels")
    imitate.label_worlds(
        env, [3], candidate_out, oc, max_decisions=5, n_victims=2, option_set="candidate", log=lambda m: None
    )
    # DAgger: a scorer (untrained, its actor scaled so its choices differ from the rule's) drives.
    follower = write_scorer_file(tmp_path_factory.mktemp("follower") / "scorer.msgpack", actor_scale=30.0)
    dagger_out = tmp_path_factory.mktemp("dagger_labels")
    imitate.label_worlds(
        env,
        [3],
        dagger_out,
        oc,
        max_decisions=5,
        n_victims=2,
        option_set="candidate",
        follow=follower,
        log=lambda m: None,
    )
    return dict(
        env=env,
        oc=oc,
        out=out,
        first=first,
        candidate_out=candidate_out,
        follower=follower,
        dagger_out=dagger_out,
    )


def reset_state(env, seed: int):
    """The state of the first decision in world ``seed`` (the same key split as the oracle)."""
    reset_key = jax.random.split(jax.random.PRNGKey(seed), 4)[0]
    world = jax.tree.map(lambda x: x[0], env.make_worlds(reset_key[None]))
    return jax.jit(env.reset)(reset_key, world)


def test_labels_agree_with_the_filter_layer_and_observe(labelled):
    env, out = labelled["env"], labelled["out"]
    assert labelled["first"]["labelled"] == [3, 4]
    f = dict(np.load(imitate.world_path(out, 3)))
    n = int(f["n_steps"])
    assert n >= 2 and f["obs"].shape == (n, 3, 64, 64) and f["selected_by"].shape == (n, 11)
    cands = imitate.Cands(*(jnp.asarray(f[k]) for k in ("valid", "distance", "gain")))
    by_w = np.stack([np.asarray(imitate.selects(cands, jnp.float32(w))) for w in W_GRID], axis=1)
    np.testing.assert_array_equal(f["selected_by"], by_w == f["chosen"][:, None])
    assert np.all(f["selected_by"].any(axis=1))  # the w-oracle only picks what some grid w selects
    np.testing.assert_array_equal(f["n_options"], [len(set(row)) for row in by_w])
    # The first observation and scorer features are those of the reset state.
    state = reset_state(env, 3)
    np.testing.assert_array_equal(np.asarray(imitate.decode_obs(f["obs"][0])), np.asarray(env.observe(state)))
    features = jax.jit(scorer.state_features, static_argnums=1)(state, env.cfg.resolution_m)
    np.testing.assert_array_equal(f["features"][0], np.asarray(features))
    assert str(f["oracle"]) == "w"


def test_candidate_oracle_labels(labelled):
    env = labelled["env"]
    f = dict(np.load(imitate.world_path(labelled["candidate_out"], 3)))
    n = int(f["n_steps"])
    assert str(f["oracle"]) == "candidate" and n >= 2
    rows = np.arange(n)
    # Every valid candidate is an option; the chosen one is valid and never scores below the base rule.
    np.testing.assert_array_equal(f["n_options"], f["valid"].sum(axis=1))
    assert np.all(f["valid"][rows, f["chosen"]]) and np.all(f["score"] >= f["base_score"])
    np.testing.assert_array_equal(f["features"][..., 0] > 0.5, f["valid"])
    # Every option's windowed score: finite exactly in the valid slots, the chosen one's the best.
    looked = f["n_options"] > 1
    np.testing.assert_array_equal(np.isfinite(f["option_score"][looked]), f["valid"][looked])
    np.testing.assert_array_equal(f["option_score"][rows, f["chosen"]][looked], f["score"][looked])
    np.testing.assert_array_equal(f["option_score"][rows, f["base"]][looked], f["base_score"][looked])
    assert np.all(np.nanmax(f["option_score"][looked], axis=1) == f["score"][looked])
    # The same world and start as the w-oracle's labels: the same first decision state.
    w_labels = dict(np.load(imitate.world_path(labelled["out"], 3)))
    np.testing.assert_array_equal(f["features"][0], w_labels["features"][0])
    data = imitate.load_dataset([imitate.world_path(labelled["candidate_out"], 3)])
    np.testing.assert_allclose(data.gain_over_base[0, :n], f["score"] - f["base_score"])
    np.testing.assert_array_equal(data.base[0, :n], f["base"])
    assert data.features.shape == (1, n, env.cfg.frontier.k_max, scorer.NUM_FEATURES)


def test_dagger_labels_are_the_oracles_choices_where_the_learner_drove(labelled):
    from jaxplore.training.checkpoint import load_policy

    f = dict(np.load(imitate.world_path(labelled["dagger_out"], 3)))
    n = int(f["n_steps"])
    assert n >= 2 and str(f["follow"]) == str(labelled["follower"]) and float(f["follow_beta"]) == 0.0
    # What drove is the scorer's mode, replayed on the recorded inputs as the cloning unrolls it.
    pol = load_policy(labelled["follower"])
    dist = imitate_scorer.unroll(
        scorer.CandidateScorer(pol.apply_fn.cfg), pol.params, jnp.asarray(f["obs"][None]), f["features"][None]
    )
    np.testing.assert_array_equal(f["executed"], np.asarray(dist.mode())[0])
    assert np.all(f["valid"][np.arange(n), f["executed"]])
    # The labels are still the oracle's best option at each state reached, here not always driven.
    looked = f["n_options"] > 1
    assert np.all(f["score"][looked] >= f["base_score"][looked])
    assert np.any(f["chosen"] != f["executed"])
    # The same world and start: the first decision is the plain oracle's first decision.
    plain = dict(np.load(imitate.world_path(labelled["candidate_out"], 3)))
    np.testing.assert_array_equal(f["features"][0], plain["features"][0])
    assert f["chosen"][0] == plain["chosen"][0]


def test_dagger_round_clones_from_the_follower_on_both_label_folders(labelled, tmp_path):
    """``imitate_scorer.py clone --init`` the follower, on the plain and the DAgger labels together."""
    from jaxplore.training.checkpoint import load_policy

    folders = [str(labelled["candidate_out"]), str(labelled["dagger_out"])]
    assert [p.parent for p in imitate.label_paths(folders)] == [Path(f) for f in folders]
    with pytest.raises(ValueError, match="no label files"):
        imitate.label_paths([tmp_path])
    args = ["clone", "--labels", *folders, "--init", str(labelled["follower"]), "--out", str(tmp_path / "bc")]
    assert imitate_scorer.main(args + ["--epochs", "1", "--val-fraction", "0.5", "--batch", "1"]) == 0
    cloned = load_policy(tmp_path / "bc" / "policy.msgpack")
    assert cloned.file.provenance["cloned_from"] == str(labelled["follower"])
    assert cloned.file.provenance["labels"] == folders
    record = json.loads((tmp_path / "bc" / "clone.json").read_text())
    assert len(record["history"]) == 2 and record["best_val"]["decisions"] > 0
    # Cloning starts from a scorer only.
    w_policy = REPO / "jaxplore" / "policies" / "default.msgpack"
    refused = imitate_scorer.parse_args(["clone", "--labels", *folders, "--init", str(w_policy)])
    with pytest.raises(ValueError, match="w-policy"):
        imitate_scorer.cmd_clone(refused)


def test_labels_refuse_a_follower_share_without_a_follower(tmp_path):
    with pytest.raises(ValueError, match="needs --follow"):
        imitate.cmd_labels(imitate.parse_args(["labels", "--follow-beta", "0.5", "--out", str(tmp_path)]))
    with pytest.raises(ValueError, match="no such policy"):
        imitate.cmd_labels(imitate.parse_args(["labels", "--follow", str(tmp_path / "none.msgpack")]))
    assert not list(tmp_path.iterdir())  # refused before anything was written


def test_follower_mixes_by_beta():
    # A stand-in chooser: slot 3 always; the carry counts its calls.
    choose = jax.jit(jax.vmap(lambda state, carry, key: (jnp.int32(3), carry + 1, jnp.float32(0.0))))
    init = lambda key: jnp.int32(0)
    states, active, oracle = jnp.zeros(4), np.arange(4), np.array([0, 1, 2, 0], np.int32)
    learner = imitate.Follower(init, choose, 4, beta=0.0)
    np.testing.assert_array_equal(learner(0, states, active, oracle), [3, 3, 3, 3])
    np.testing.assert_array_equal(learner(1, states, active[:2], oracle), [3, 3, 3, 3])
    assert learner.n_driven == 6 and learner.n_oracle == 0 and np.all(np.asarray(learner.carry) == 2)
    np.testing.assert_array_equal(
        imitate.Follower(init, choose, 4, beta=1.0)(0, states, active, oracle), oracle
    )
    mixed = imitate.Follower(init, choose, 4, beta=0.5, seed=1)
    for t in range(50):
        got = mixed(t, states, active, oracle)
        assert np.all((got == 3) | (got == oracle))
    assert 60 < mixed.n_oracle < 140 and mixed.n_driven == 200
    with pytest.raises(ValueError, match="beta"):
        imitate.Follower(init, choose, 4, beta=1.5)


def test_label_generation_resumes(labelled):
    again = imitate.label_worlds(
        labelled["env"],
        [3, 4, 5],
        labelled["out"],
        labelled["oc"],
        max_decisions=5,
        batch=2,
        n_victims=2,
        log=lambda m: None,
    )
    assert again["skipped"] == [3, 4] and again["labelled"] == [5]
    assert sorted(p.name for p in labelled["out"].glob("seed_*.npz")) == [
        f"seed_000000{s}.npz" for s in (3, 4, 5)
    ]
    data = imitate.load_dataset(sorted(labelled["out"].glob("seed_*.npz")))
    assert data.seeds.tolist() == [3, 4, 5] and data.obs.dtype == np.uint8
    assert np.all(data.lo[data.step] <= data.hi[data.step])


def test_a_label_folder_refuses_other_settings(labelled, tmp_path):
    """``labels.json`` records what a folder's worlds were labelled with. Adding worlds with another
    driver (a DAgger resume that forgot ``--follow``) or another look-ahead is refused, naming the
    difference, before anything is written; the oracle's chunk and workers may change."""
    env, oc, common = labelled["env"], labelled["oc"], dict(max_decisions=5, n_victims=2, log=lambda m: None)
    saved = json.loads((labelled["out"] / imitate.LABEL_SETTINGS).read_text())
    assert saved["oracle"] == "w" and saved["follow"] == "" and saved["window_m"] == 3.0
    assert saved["env"]["i_max"] == 5 and saved["lookahead_cap"] == 1
    dagger = labelled["dagger_out"]
    before = sorted(p.name for p in dagger.iterdir())
    with pytest.raises(ValueError, match=r"follow: '.*scorer.msgpack' there, '' now"):
        imitate.label_worlds(env, [6], dagger, oc, option_set="candidate", **common)
    wider = imitate.load_headroom().OracleConfig(window_m=4.0, cap=1, chunk=2)
    with pytest.raises(ValueError, match=r"window_m: 3.0 there, 4.0 now"):
        imitate.label_worlds(
            env, [6], dagger, wider, option_set="candidate", follow=labelled["follower"], **common
        )
    assert sorted(p.name for p in dagger.iterdir()) == before
    rescheduled = imitate.load_headroom().OracleConfig(window_m=3.0, cap=1, chunk=4, workers=1)
    assert imitate.label_worlds(env, [3], labelled["out"], rescheduled, **common)["skipped"] == [3]

    # A folder from before labels.json: checked against what its label files record.
    legacy = tmp_path / "legacy"
    legacy.mkdir()
    shutil.copy(imitate.world_path(labelled["candidate_out"], 3), legacy)
    with pytest.raises(ValueError, match=r"oracle: 'candidate' there, 'w' now"):
        imitate.label_worlds(env, [3], legacy, oc, **common)
    assert not (legacy / imitate.LABEL_SETTINGS).exists()
    assert imitate.label_worlds(env, [3], legacy, oc, option_set="candidate", **common)["skipped"] == [3]
    assert json.loads((legacy / imitate.LABEL_SETTINGS).read_text())["oracle"] == "candidate"


def test_label_files_of_two_formats_are_not_mixed(labelled, tmp_path):
    # A file written before the labels carried the scorer's features loads for the w-policy alone.
    old = {k: v for k, v in np.load(imitate.world_path(labelled["out"], 3)).items() if k != "features"}
    np.savez(tmp_path / "seed_0000003.npz", **old)
    assert imitate.load_dataset([tmp_path / "seed_0000003.npz"]).features is None
    with pytest.raises(ValueError, match="mix"):
        imitate.load_dataset([tmp_path / "seed_0000003.npz", imitate.world_path(labelled["out"], 4)])


def test_evaluate_bc_agreement_by_hand():
    # Two episodes of two decisions over the hand-worked candidates; the oracle chose C (slot 2)
    # three times and A (slot 0) once. C wins for w in [3/11, 13/21], A below 3/11.
    cfg = NetworkConfig(
        conv_features=(4, 4), first_kernel=3, skip_features=2, dense_features=8, lstm_features=8
    )
    net = ActorCritic(cfg)
    params = init_params(jax.random.PRNGKey(1), cfg, (3, 16, 16))
    tile = lambda a: np.broadcast_to(a, (2, 2) + a.shape[1:]).copy()
    chosen = np.array([[2, 2], [2, 0]], np.int32)
    lo, hi = imitate.selecting_interval(
        tile(HAND["valid"]).reshape(4, 4),
        tile(HAND["distance"]).reshape(4, 4),
        tile(HAND["gain"]).reshape(4, 4),
        chosen.reshape(-1),
    )
    data = imitate.Dataset(
        obs=np.ones((2, 2, 3, 16, 16), np.uint8),
        step=np.ones((2, 2), bool),
        informative=np.ones((2, 2), bool),
        lo=lo.reshape(2, 2).astype(np.float32),
        hi=hi.reshape(2, 2).astype(np.float32),
        chosen=chosen,
        cands=imitate.Cands(tile(HAND["valid"]), tile(HAND["distance"]), tile(HAND["gain"])),
        seeds=np.array([0, 1]),
    )
    r = imitate.evaluate_bc(net, params, data, batch=1, fixed_ws=(0.2, 0.578, 0.7))
    assert r["decisions"] == 4
    assert r["agree_fixed"] == {"0.200": 0.25, "0.578": 0.75, "0.700": 0.0}
    assert r["best_fixed_w"] == pytest.approx(0.3) and r["agree_best_fixed"] == 0.75
    assert 3 / 11 < r["mean_w"] < 13 / 21 and r["agree"] == 0.75  # a fresh head's w is about 0.5: C
