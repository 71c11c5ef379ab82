"""The candidate scorer trained by the w-policy's training code (``policy.kind = "scorer"``).

On the toy environment (the nearest candidate is always best): the scorer learns to pick the
nearest slot, its checkpoint round-trips and a resume continues bit for bit, A3C trains it. On
the simulator (``TINY``): it trains on the features of the simulator's state and only ever picks
candidates; a scorer policy file gives valid candidates through ``load_chooser``; strict
loading reads files from before ``TrainConfig.policy`` as the w-policy; data-parallel training
refuses the scorer. One small network and one toy environment keep the compiles few and short.
"""

from __future__ import annotations

import functools
import json
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import serialization

from jaxplore import scorer
from jaxplore.config import EnvConfig
from jaxplore.policy import NetworkConfig
from jaxplore.sim.env import ExplorationEnv
from jaxplore.study.learned import default_policy_path, load_chooser
from jaxplore.training import agents, compiled, distributed
from jaxplore.training.checkpoint import (
    DEFAULT_ENV_FACTORY,
    ScorerApply,
    load_checkpoint,
    load_policy,
    save_policy,
)
from jaxplore.training.config import PolicyConfig, TrainConfig, config_to_dict
from jaxplore.training.run import load_run_config, run_training
from jaxplore.training.trajectories import make_rollout
from tiny_configs import TINY
from toy_env import ToyConfig, ToyEnv, csv_column, csv_rows, reward_eq6, train_on_toy

REPO = Path(__file__).resolve().parents[1]
ENV = ToyEnv(ToyConfig())
NET = NetworkConfig(conv_features=(4, 4, 4, 4), skip_features=4, dense_features=16, lstm_features=16)
POLICY = PolicyConfig(
    kind="scorer", embed_features=16, mlp_features=32, attention_layers=1, attention_heads=2
)
CFG = TrainConfig(
    n_envs=16, lr=5e-3, updates=100, checkpoint_every=50, eval_every=50, n_eval_worlds=4, network=NET,
    policy=POLICY,
)  # fmt: skip


def _run(cfg, path, resume=False):
    return train_on_toy(cfg, path, resume, env=ENV)


_rows, _col = csv_rows, csv_column


@pytest.fixture(scope="module")
def learned(tmp_path_factory):
    """100 A2C updates of the scorer on the toy env (checkpoints at 50 and 100)."""
    return _run(CFG, tmp_path_factory.mktemp("scorer"))


def _toy_episode_rewards(choose, n: int = 64) -> np.ndarray:
    """float[n]: eq. 6 of toy episodes (seeds 0..n-1) where ``choose(state, i) -> slot``, computed
    from the chosen candidates' distances alone (every step gains ``gain_per_step``)."""
    c = ENV.cfg
    out = []
    for seed in range(n):
        state = ENV.reset(jax.random.PRNGKey(seed))
        dists = []
        for i in range(c.i_max):
            idx = int(choose(state, i))
            dists.append(float(state.d[idx]))
            state, _ = ENV.step(state, jnp.int32(idx))
        gains = jnp.full((c.i_max,), c.gain_per_step, jnp.float32)
        out.append(float(reward_eq6(gains, jnp.asarray(dists, jnp.float32), c.horizon_m)))
    return np.asarray(out)


def test_scorer_learns_the_known_best_choice(learned):
    rows = _rows(learned.files["train_csv"])
    assert [int(r["update"]) for r in rows] == list(range(1, CFG.updates + 1))
    assert "chosen_prob" in rows[0] and "mean_w" not in rows[0]
    p, entropy = _col(rows, "chosen_prob"), _col(rows, "entropy")
    # A near-uniform start over the 8 valid slots: probability 1/8, entropy log 8.
    assert abs(p[:5].mean() - 1 / 8) < 0.01 and abs(entropy[0] - math.log(8)) < 0.01
    # Several candidates are nearly as near as the nearest: the choice sharpens, not to one slot.
    assert p[-20:].mean() > 2 * p[:20].mean() and entropy[-20:].mean() < entropy[:20].mean() - 0.4
    # The loss re-runs the scorer on the stored features: the same log-probabilities.
    assert np.nanmax(_col(rows, "replay_error")) < 1e-3
    # The deterministic scorer (the test agent's mode) mostly picks the nearest candidate, and its
    # episodes score most of the way from a random choice to the best rule (always the nearest).
    agent = agents.agent_for(agents.network(CFG))
    act = jax.jit(lambda carry, s, reset: agent.act(ENV, learned.params, carry, s, reset, None))
    carry = [None]

    def learned_choice(state, i):
        batch = jax.tree.map(lambda x: x[None], state)
        carry[0] = agent.initial_carry(1) if i == 0 else carry[0]
        a = act(carry[0], batch, jnp.array([i == 0]))
        carry[0] = a.carry
        return a.index[0]

    nearest = _toy_episode_rewards(lambda s, i: jnp.argmin(s.d))
    rng = np.random.default_rng(0)
    random = _toy_episode_rewards(lambda s, i: rng.integers(ENV.cfg.k))
    picked = _toy_episode_rewards(learned_choice)
    assert picked.mean() > random.mean() + 0.5 * (nearest.mean() - random.mean()), (
        random.mean(), picked.mean(), nearest.mean(),
    )  # fmt: skip


def test_scorer_checkpoint_round_trip(learned):
    ck = load_checkpoint(learned.run_dir)
    assert ck.update == CFG.updates and ck.train_cfg == CFG and ck.train_cfg.policy.kind == "scorer"
    for a, b in zip(jax.tree.leaves(ck.params), jax.tree.leaves(learned.params)):
        np.testing.assert_array_equal(a, b)
    ts, runner = compiled.init_a2c(ENV, CFG)(jax.random.PRNGKey(0))
    assert jax.tree.structure(ck.restore_opt_state(ts.opt_state)) == jax.tree.structure(ts.opt_state)
    assert jax.tree.structure(ck.params) == jax.tree.structure(ts.params)
    # The policy file gives the scorer's apply function: the logits training's network computes.
    apply_fn, params, _ = load_policy(learned.run_dir)
    assert isinstance(apply_fn, ScorerApply) and apply_fn.kind == "scorer" and apply_fn.cfg == CFG.scorer
    state = jax.vmap(ENV.reset)(jax.random.split(jax.random.PRNGKey(7), 3))
    features = jax.vmap(ENV.candidate_features)(state)
    obs, reset = jax.vmap(ENV.observe)(state), jnp.ones((3,), bool)
    _, dist, _ = apply_fn(
        params, apply_fn.initial_carry(3), obs, reset, features, scorer.features_valid(features)
    )
    agent = agents.agent_for(agents.network(CFG))
    expected = agent.act(ENV, learned.params, apply_fn.initial_carry(3), state, reset, None)
    np.testing.assert_array_equal(dist.mode(), expected.index)


def test_scorer_resume_continues_exactly(learned, tmp_path):
    first = _run(CFG.replace(updates=25), tmp_path)
    assert first.update == 25
    resumed = _run(CFG.replace(updates=50), tmp_path, resume=True)
    assert resumed.update == 50
    reference = load_checkpoint(learned.run_dir / "checkpoint.prev.msgpack")  # update 50, uninterrupted
    assert reference.update == 50
    for a, b in zip(jax.tree.leaves(resumed.params), jax.tree.leaves(reference.params)):
        np.testing.assert_array_equal(a, b)
    rows, ref_rows = _rows(resumed.files["train_csv"]), _rows(learned.files["train_csv"])[:50]
    assert [int(r["update"]) for r in rows] == list(range(1, 51))
    for key in ("loss", "chosen_prob", "entropy", "ep_reward"):
        np.testing.assert_array_equal(_col(rows, key), _col(ref_rows, key))
    with pytest.raises(ValueError, match="policy"):
        _run(CFG.replace(updates=60, policy=PolicyConfig()), tmp_path, resume=True)


def test_a3c_trains_the_scorer(learned, tmp_path):
    cfg = CFG.replace(mode="a3c", n_threads=2, updates=6, checkpoint_every=3, eval_every=3)
    result = _run(cfg, tmp_path)
    counts = result.summary["thread_updates"]
    assert result.update == 6 and sum(counts) == 6 and min(counts) >= 1, counts
    assert {r["thread"] for r in _rows(result.files["train_csv"])} == {"0", "1"}
    assert load_checkpoint(tmp_path).train_cfg.policy.kind == "scorer"


def test_data_parallel_refuses_the_scorer():
    dp = distributed.DataParallel(jax.devices()[:1])
    with pytest.raises(ValueError, match="w-policy only.*'scorer'"):
        dp.check(CFG)
    dp.check(CFG.replace(policy=PolicyConfig()))  # the w-policy is accepted


def test_policy_config_refuses_bad_values():
    with pytest.raises(ValueError, match="kind"):
        PolicyConfig(kind="pointer")
    with pytest.raises(ValueError, match="divisible"):
        PolicyConfig(kind="scorer", embed_features=10, attention_heads=4)
    assert TrainConfig().policy.kind == "weight"


def _rewrite_train_config(path: Path, edit) -> None:
    raw = serialization.msgpack_restore(path.read_bytes())
    train = json.loads(raw["train_config"])
    edit(train)
    raw["train_config"] = json.dumps(train)
    path.write_bytes(serialization.msgpack_serialize(raw))


def test_a_file_without_policy_loads_strictly_as_the_w_policy(tmp_path):
    # The shipped policy predates TrainConfig.policy: read strictly, as the w-policy, no notes.
    shipped = load_policy(default_policy_path())
    assert "policy" not in json.loads(shipped.file.raw["train_config"])
    assert shipped.apply_fn.kind == "weight" and shipped.file.train_cfg.policy == PolicyConfig()
    assert shipped.notes == []
    # A file written today holds the policy section; without it, it reads back equal.
    params = jax.tree.map(np.asarray, shipped.params)
    path = save_policy(tmp_path / "p.msgpack", params, shipped.file.train_cfg, shipped.file.env_config)
    assert json.loads(serialization.msgpack_restore(path.read_bytes())["train_config"])["policy"]["kind"] == (
        "weight"
    )
    _rewrite_train_config(path, lambda t: t.pop("policy"))
    assert load_policy(path).file.train_cfg == shipped.file.train_cfg
    # A partial policy section is not implied: strict loading names the missing fields.
    _rewrite_train_config(path, lambda t: t.update(policy={"kind": "scorer"}))
    with pytest.raises(ValueError, match="train.policy.embed_features"):
        load_policy(path)


def test_scorer_trains_on_the_simulator_and_picks_only_candidates(tmp_path):
    env = ExplorationEnv(TINY)
    cfg = TrainConfig(
        n_envs=2, updates=2, checkpoint_every=2, eval_every=0, lr=1e-3, network=NET, policy=POLICY
    )
    env_config = config_to_dict(TINY)
    result = run_training(
        env, cfg, tmp_path, env_config=env_config, env_factory=DEFAULT_ENV_FACTORY, progress=False, plot=False
    )
    rows = _rows(result.files["train_csv"])
    assert [int(r["update"]) for r in rows] == [1, 2]
    assert all(np.isfinite(float(r["loss"])) and 0.0 < float(r["chosen_prob"]) <= 1.0 for r in rows)
    assert max(float(r["replay_error"]) for r in rows) < 1e-3
    # A rollout of the trained scorer: every decision of a running episode with a candidate went
    # to a valid slot, and the stored features are the simulator state's own.
    # Fresh environments from the run's own jitted init (compiled once for the run): built op by op,
    # the resets alone would cost 10 s of compiling every primitive on its own.
    net = agents.network(cfg)
    _, runner = compiled.init_a2c(env, cfg)(jax.random.PRNGKey(4))
    first = jax.vmap(lambda s: scorer.state_features(s, TINY.resolution_m))(runner.env_state)
    _, traj, _, _ = jax.jit(make_rollout(env, net, 3))(result.params, runner)
    np.testing.assert_array_equal(traj.features[0], first)
    valid = np.asarray(scorer.features_valid(traj.features))
    action = np.asarray(traj.action)
    live = np.asarray(traj.valid) & valid.any(axis=-1)
    assert live.any() and np.all(np.take_along_axis(valid, action[..., None], -1)[..., 0][live])


def test_load_chooser_on_a_scorer_file_picks_valid_candidates(tmp_path):
    cfg = TrainConfig(network=NET, policy=POLICY)
    params = scorer.init_params(jax.random.PRNGKey(1), cfg.scorer)
    path = save_policy(tmp_path / "scorer.msgpack", params, cfg, config_to_dict(TINY))
    chooser = load_chooser(path)
    env = ExplorationEnv(TINY)
    assert isinstance(env.cfg, EnvConfig)
    choose, step, observe = jax.jit(chooser.choose), jax.jit(env.step), jax.jit(env.observe)
    # The reference compiled whole too (op by op, flax's apply compiles every primitive alone).
    reference = jax.jit(functools.partial(scorer.step, scorer.CandidateScorer(cfg.scorer)))
    state, carry = jax.jit(env.reset)(jax.random.PRNGKey(3)), chooser.init(jax.random.PRNGKey(0))
    ref_carry = scorer.initial_carry(cfg.scorer, 1)
    for i in range(3):
        valid = np.asarray(state.candidates.valid)
        if not valid.any():
            break
        index, carry, w = choose(state, carry, jax.random.PRNGKey(i))
        assert valid[int(index)] and math.isnan(float(w))
        # Independently: the most probable valid slot of the network on the simulator's features.
        features = scorer.state_features(state, TINY.resolution_m)[None]
        ref_carry, dist, _ = reference(
            params, ref_carry, observe(state)[None], jnp.array([i == 0]), features, valid[None]
        )
        probs = np.where(valid, np.asarray(dist.probs()[0]), -1.0)
        assert int(index) == int(np.argmax(probs))
        state, _ = step(state, index)


def test_scorer_configs_load():
    _, env_cfg, tiny = load_run_config(REPO / "train" / "configs" / "scorer_tiny.yaml")
    assert tiny.policy.kind == "scorer" and tiny.updates <= 10
    _, env40, big = load_run_config(REPO / "train" / "configs" / "scorer40.yaml")
    _, shipped_env, shipped = load_run_config(REPO / "train" / "configs" / "shipped.yaml")
    assert big.policy.kind == "scorer" and env40 == shipped_env
    # Everything but the policy (the hybrid prior included) and the budget mirrors the shipped
    # w-policy's training.
    assert big.policy.prior_w == 0.5 and big.scorer.prior_w == 0.5
    assert big.replace(policy=PolicyConfig(), updates=shipped.updates) == shipped
