"""A2C / A3C on the toy environment: losses, learning, test agent, checkpoints, resume, NaN guard.

One small network and one toy environment object are shared by every test, so each jitted
function compiles once for the whole file (``jaxplore.training.compiled`` caches them).
"""

from __future__ import annotations

import math
import shutil
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxplore.config import EnvConfig
from jaxplore.policy import NetworkConfig
from jaxplore.training import a2c, compiled, losses
from jaxplore.training.a3c import A3C
from jaxplore.training.checkpoint import load_checkpoint, load_policy, save_checkpoint
from jaxplore.training.config import (
    EVAL_SEED_START,
    LEARNER_SEEDS,
    TEST_AGENT_SEEDS,
    TRAIN_SEEDS,
    TrainConfig,
    config_from_dict,
    config_to_dict,
)
from jaxplore.training.learner import NonFiniteError, monitor_world_keys
from jaxplore.training.run import load_run_config, run_training
from toy_env import FACTORY, ToyConfig, ToyEnv, csv_column, csv_rows, train_on_toy

ENV = ToyEnv(ToyConfig())
NET = NetworkConfig(conv_features=(4, 4, 4, 4), skip_features=4, dense_features=32, lstm_features=32)
CFG = TrainConfig(
    n_envs=16, lr=3e-3, updates=120, checkpoint_every=60, eval_every=60, n_eval_worlds=4, network=NET
)


def _run(cfg, path, resume=False, overwrite=False):
    return train_on_toy(cfg, path, resume, env=ENV, overwrite=overwrite)


_rows, _col = csv_rows, csv_column


@pytest.fixture(scope="module")
def learned(tmp_path_factory):
    """120 A2C updates on the toy env (checkpoints at 60 and 120)."""
    return _run(CFG, tmp_path_factory.mktemp("learn"))


# ------------------------------------------------------------------------------------ losses


def test_n_step_returns_by_hand():
    # One episode ending inside the rollout, one running past it (bootstrapped), gamma 0.9.
    rewards = jnp.array([[1.0, 0.0], [2.0, 0.0], [3.0, 1.0]])
    dones = jnp.array([[False, False], [True, False], [False, False]])
    last_value = jnp.array([10.0, 4.0])
    got = losses.n_step_returns(rewards, dones, last_value, 0.9)
    # env 0: R2 = 3 + 0.9 * 10 = 12; R1 = 2 (episode ends, no bootstrap); R0 = 1 + 0.9 * 2 = 2.8
    # env 1: R2 = 1 + 0.9 * 4 = 4.6; R1 = 0.9 * 4.6 = 4.14; R0 = 0.9 * 4.14 = 3.726
    np.testing.assert_allclose(got, [[2.8, 3.726], [2.0, 4.14], [12.0, 4.6]], rtol=1e-6)


def test_paper_reward_at_the_end_is_discounted_back():
    # Eq. 5 with the paper's reward: r = 0 except at the last step N; A_i = gamma^(N-i) r_N - V_i.
    n, gamma, r_n = 5, 0.99, 0.8
    rewards = jnp.zeros((n, 1)).at[-1, 0].set(r_n)
    dones = jnp.zeros((n, 1), bool).at[-1, 0].set(True)
    got = losses.n_step_returns(rewards, dones, jnp.array([123.0]), gamma)
    np.testing.assert_allclose(got[:, 0], [gamma ** (n - 1 - i) * r_n for i in range(n)], rtol=1e-6)


def test_actor_critic_loss_by_hand():
    log_prob = jnp.array([[-1.0, 0.5], [0.2, -0.3]])
    entropy = jnp.array([[0.1, 0.2], [0.3, 0.4]])
    values = jnp.array([[0.5, 1.0], [0.0, 2.0]])
    returns = jnp.array([[1.0, 0.0], [1.0, 2.0]])
    total, parts = losses.actor_critic_loss(
        log_prob, entropy, values, returns, value_coef=0.5, entropy_coef=0.1
    )
    adv = np.array([[0.5, -1.0], [1.0, 0.0]])
    pol = -np.mean(np.array([[-1.0, 0.5], [0.2, -0.3]]) * adv)  # = -(-0.5 - 0.5 + 0.2 + 0) / 4 = 0.2
    val = 0.5 * np.mean(adv**2)  # = 0.5 * 2.25 / 4 = 0.28125
    np.testing.assert_allclose(parts["policy_loss"], 0.2, rtol=1e-6)
    np.testing.assert_allclose(pol, 0.2, rtol=1e-6)
    np.testing.assert_allclose(parts["value_loss"], val, rtol=1e-6)
    np.testing.assert_allclose(parts["entropy"], 0.25, rtol=1e-6)
    np.testing.assert_allclose(total, 0.2 + 0.5 * 0.28125 - 0.1 * 0.25, rtol=1e-6)
    # Gradients: eq. 3 (d/d log pi = -A / N, the advantage held fixed) and eq. 4 (d/dV = -c (R - V) / N).
    g_lp, g_v = jax.grad(
        lambda lp, v: losses.actor_critic_loss(lp, entropy, v, returns, 0.5, 0.1)[0], argnums=(0, 1)
    )(log_prob, values)
    np.testing.assert_allclose(g_lp, -adv / 4, rtol=1e-6)
    np.testing.assert_allclose(g_v, -0.5 * adv / 4, rtol=1e-6)


# ----------------------------------------------------------------------------------- rollout


@pytest.mark.parametrize("reset_at", ["rollout", "step"])
def test_rollout_resets_and_masks(reset_at):
    # i_max = 5 decisions per episode, rollouts of 7: the episode ends at step 4 of the first.
    from jaxplore import policy
    from jaxplore.training.trajectories import init_runner, make_rollout

    env = ToyEnv(ToyConfig())
    net = policy.ActorCritic(NET)
    runner = init_runner(env, NET, jax.random.PRNGKey(0), 2)
    params = policy.init_params(jax.random.PRNGKey(1), NET)
    rollout = jax.jit(make_rollout(env, net, 7, reset_at))
    runner, traj, _, _ = rollout(params, runner)
    np.testing.assert_array_equal(traj.ended[:, 0], [0, 0, 0, 0, 1, 0, 0])
    np.testing.assert_array_equal(
        traj.reset[:, 0], [1, 0, 0, 0, 0, 1, 0] if reset_at == "step" else [1, 0, 0, 0, 0, 0, 0]
    )
    if reset_at == "rollout":
        # Frozen after the end: invalid, nothing gained or driven, no bootstrap through them.
        np.testing.assert_array_equal(traj.valid[:, 0], [1, 1, 1, 1, 1, 0, 0])
        assert np.all(traj.done[5:]) and np.all(traj.distance[5:] == 0) and np.all(traj.reward[5:] == 0)
        # Every environment restarts when the rollout ends, with a zeroed LSTM at its first decision.
        assert np.all(runner.reset) and np.all(runner.env_state.step == 0) and np.all(runner.ep_distance == 0)
    else:
        assert np.all(traj.valid)
        assert not np.any(runner.reset) and np.all(runner.env_state.step == 2)
    np.testing.assert_allclose(traj.ep_distance[4], np.sum(traj.distance[:5], axis=0), rtol=1e-6)
    assert np.all(traj.reward[4] > 0) and np.all(traj.reward[:4] == 0)


def test_dense_reward_sums_to_the_area_normalised_objective():
    # On the real environment: one rollout covering whole episodes; the dense rewards of an
    # episode add up to objective (2) / (D_h x explorable cells), computed by jaxplore.sim.metrics.
    from jaxplore import policy
    from jaxplore.sim import metrics
    from jaxplore.sim.env import ExplorationEnv
    from jaxplore.training.trajectories import dense_reward, init_runner, make_rollout

    env = ExplorationEnv(EnvConfig(size_m=8.0, resolution_m=0.25, i_max=4))
    # Jitted: op by op, the resets would compile every primitive on its own (slower than one program).
    runner = jax.jit(lambda key: init_runner(env, NET, key, 2))(jax.random.PRNGKey(3))
    explorable = np.asarray(jnp.sum(runner.env_state.world.explorable, axis=(-2, -1)), np.float64)
    params = policy.init_params(jax.random.PRNGKey(1), NET)
    _, traj, _, _ = jax.jit(make_rollout(env, policy.ActorCritic(NET), 4, "rollout", "dense"))(params, runner)
    assert traj.valid.any(axis=0).all()
    for b in range(2):
        valid = np.asarray(traj.valid[:, b])
        objective = metrics.objective(traj.gain[:, b], traj.distance[:, b], env.cfg.horizon_m, mask=valid)
        expected = float(objective) / (env.cfg.horizon_m * explorable[b])
        np.testing.assert_allclose(float(jnp.sum(traj.reward[:, b])), expected, rtol=1e-4, atol=1e-7)
        # The paper's eq. 6 is still what is logged, on the step that ends the episode.
        ended = np.asarray(traj.ended[:, b])
        if ended.any():
            eq6 = metrics.episode_reward(traj.gain[:, b], traj.distance[:, b], env.cfg.horizon_m, mask=valid)
            np.testing.assert_allclose(float(traj.episode_reward[:, b][ended][0]), float(eq6), rtol=1e-4)
    # By hand: 10 cells revealed after 30 of a 50 m horizon, in a world of 200 explorable cells.
    np.testing.assert_allclose(
        dense_reward(jnp.float32(10.0), jnp.float32(5.0), jnp.float32(35.0), 50.0, jnp.int32(200)),
        10.0 * 20.0 / (50.0 * 200.0),
        rtol=1e-6,
    )
    with pytest.raises(ValueError, match="reward"):
        make_rollout(env, policy.ActorCritic(NET), 4, "rollout", "sparse")
    with pytest.raises(ValueError, match="reward"):
        TrainConfig(reward="sparse")


def test_masked_loss_ignores_invalid_steps_even_if_nan():
    lp, ent, v, ret = (jnp.array([[0.5], [jnp.nan]]) for _ in range(4))
    mask = jnp.array([[True], [False]])
    total, parts = losses.actor_critic_loss(lp, ent, v, ret, 0.5, 0.01, mask=mask)
    np.testing.assert_allclose(parts["entropy"], 0.5)
    np.testing.assert_allclose(parts["value_loss"], 0.0)
    assert np.isfinite(total)


# ---------------------------------------------------------------------------------- learning


def test_policy_learns_the_known_best_weight(learned):
    rows = _rows(learned.files["train_csv"])
    assert [int(r["update"]) for r in rows] == list(range(1, 121))
    w, vloss, reward = _col(rows, "mean_w"), _col(rows, "value_loss"), _col(rows, "ep_reward")
    # The nearest frontier is always best in the toy world, so w must climb toward 1 from ~0.5.
    assert abs(w[:5].mean() - 0.5) < 0.05
    assert w[-20:].mean() > w[:20].mean() + 0.08, (w[:20].mean(), w[-20:].mean())
    assert vloss[-20:].mean() < 0.5 * vloss[:10].mean()
    assert np.nanmean(reward[-20:]) > np.nanmean(reward[:20])
    # The loss re-runs the rollout from its first LSTM state with the same resets: identical.
    assert np.nanmax(_col(rows, "replay_error")) < 1e-3
    assert np.all(_col(rows, "episodes") == CFG.n_envs)  # n_steps = i_max: one episode per env


def test_test_agent_logs_fixed_worlds_deterministically(learned):
    rows = _rows(learned.files["test_csv"])
    assert sorted({int(r["update"]) for r in rows}) == [60, 120]
    assert sorted({int(r["world"]) for r in rows}) == [TEST_AGENT_SEEDS[0] + i for i in range(4)]
    assert all(0.0 < float(r["reward"]) <= 1.0 and float(r["distance"]) > 0 for r in rows)
    evaluate = compiled.evaluate(ENV, CFG)
    keys = monitor_world_keys(4)
    a, b = evaluate(learned.params, keys), evaluate(learned.params, keys)
    np.testing.assert_array_equal(a.reward, b.reward)
    np.testing.assert_array_equal(a.decisions, ENV.cfg.i_max)
    last = [r for r in rows if int(r["update"]) == 120]
    np.testing.assert_allclose([float(r["reward"]) for r in last], a.reward, rtol=1e-5)


# ------------------------------------------------------------------------------- checkpoints


def test_checkpoint_round_trip(learned):
    ck = load_checkpoint(learned.run_dir)
    assert ck.update == 120 and ck.train_cfg == CFG and ck.env_factory == FACTORY
    for a, b in zip(jax.tree.leaves(ck.params), jax.tree.leaves(learned.params)):
        np.testing.assert_array_equal(a, b)
    ts, runner = compiled.init_a2c(ENV, CFG)(jax.random.PRNGKey(0))
    opt = ck.restore_opt_state(ts.opt_state)
    assert jax.tree.structure(opt) == jax.tree.structure(ts.opt_state)
    assert ck.restore_runner(runner).env_state.d.shape == runner.env_state.d.shape
    assert load_checkpoint(learned.run_dir / "checkpoint.prev.msgpack").update == 60
    apply_fn, params, env_cfg = load_policy(learned.run_dir)
    assert env_cfg == {}  # a custom factory's config comes back as its dict
    obs = jax.vmap(ENV.observe)(runner.env_state)[:2]
    carry, dist, value = jax.jit(apply_fn)(params, apply_fn.initial_carry(2), obs, jnp.ones((2,), bool))
    assert dist.mean().shape == value.shape == (2,)
    assert learned.files["policy"].stat().st_size < 1_000_000


def test_resume_continues_exactly(learned, tmp_path):
    first = _run(CFG.replace(updates=30), tmp_path)
    assert first.update == 30
    resumed = _run(CFG.replace(updates=60), tmp_path, resume=True)
    assert resumed.update == 60
    reference = load_checkpoint(learned.run_dir / "checkpoint.prev.msgpack")  # update 60, uninterrupted
    for a, b in zip(jax.tree.leaves(resumed.params), jax.tree.leaves(reference.params)):
        np.testing.assert_array_equal(a, b)
    rows, ref_rows = _rows(resumed.files["train_csv"]), _rows(learned.files["train_csv"])[:60]
    assert [int(r["update"]) for r in rows] == list(range(1, 61))
    for key in ("loss", "mean_w", "ep_reward"):
        np.testing.assert_array_equal(_col(rows, key), _col(ref_rows, key))
    with pytest.raises(ValueError, match="n_envs"):
        _run(CFG.replace(updates=70, n_envs=4), tmp_path, resume=True)


def test_a_fresh_run_refuses_a_folder_holding_a_run(learned, tmp_path):
    """A fresh run into an earlier run's folder used to delete that run's logs and rotate its
    checkpoint (update 120) to checkpoint.prev, which a resume then preferred over the new run's own
    (update 4). Refused now, every file left as it was; ``overwrite`` deletes the earlier run first,
    so the folder holds the new run alone and a resume continues the new run."""
    run = tmp_path / "run"
    shutil.copytree(learned.run_dir, run)
    files = lambda: {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()}  # noqa: E731
    before = files()
    with pytest.raises(FileExistsError, match=r"already holds a run \(checkpoint.msgpack, checkpoint.prev"):
        _run(CFG.replace(updates=4), run)
    assert files() == before
    with pytest.raises(ValueError, match="exclude each other"):
        _run(CFG.replace(updates=4), run, resume=True, overwrite=True)
    assert files() == before

    fresh = _run(CFG.replace(updates=4, checkpoint_every=2, eval_every=0), run, overwrite=True)
    assert fresh.update == 4 and load_checkpoint(run).update == 4
    assert load_checkpoint(run / "checkpoint.prev.msgpack").update == 2  # the new run's, not update 120
    assert [int(r["update"]) for r in _rows(run / "train.csv")] == [1, 2, 3, 4]
    assert _rows(run / "test_agent.csv") == []  # the earlier run's test-agent rows went with it
    resumed = _run(CFG.replace(updates=6, checkpoint_every=2, eval_every=0), run, resume=True)
    assert resumed.update == 6
    assert [int(r["update"]) for r in _rows(run / "train.csv")] == list(range(1, 7))
    # A folder without a run (a fresh one, or one with unrelated files) needs no overwrite.
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    _run(CFG.replace(updates=1, eval_every=0), tmp_path / "other")
    assert (tmp_path / "other" / "notes.txt").read_text() == "mine"


def test_damaged_checkpoint_falls_back_to_the_previous(learned, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(learned.run_dir, run)
    (run / "checkpoint.msgpack").write_bytes(b"\x00garbage")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ck = load_checkpoint(run)
    assert ck.update == 60 and any("unreadable" in str(w.message) for w in caught)
    with pytest.raises(FileNotFoundError):
        load_checkpoint(tmp_path / "nothing-here")
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        _run(CFG, tmp_path / "empty", resume=True)


def test_nan_stops_and_keeps_the_last_good_checkpoint(learned, tmp_path):
    ck = load_checkpoint(learned.run_dir)
    ts, template = compiled.init_a2c(ENV, CFG)(jax.random.PRNGKey(0))
    runner = ck.restore_runner(template)
    # An environment that starts producing NaN distances (so NaN rewards and observations).
    poisoned = runner.replace(
        env_state=runner.env_state.replace(d=jnp.full_like(runner.env_state.d, jnp.nan))
    )
    save_checkpoint(
        tmp_path, params=ck.params, opt_state=ck.restore_opt_state(ts.opt_state), update=ck.update,
        key=runner.key, train_cfg=CFG, env_config={}, env_factory=FACTORY, runner=poisoned,
    )  # fmt: skip
    before = (tmp_path / "checkpoint.msgpack").read_bytes()
    with pytest.raises(NonFiniteError, match=r"update 121.*last good checkpoint .*update 120"):
        _run(CFG.replace(updates=130), tmp_path, resume=True)
    assert (tmp_path / "checkpoint.msgpack").read_bytes() == before


# ---------------------------------------------------------------------------------------- A3C


def test_a3c_two_threads_both_apply_updates(learned, tmp_path):
    cfg = CFG.replace(mode="a3c", n_threads=2, updates=16, checkpoint_every=6, eval_every=8)
    result = _run(cfg, tmp_path)
    counts = result.summary["thread_updates"]
    assert result.update == 16 and sum(counts) == 16 and min(counts) >= 1, counts
    rows = _rows(result.files["train_csv"])
    assert sorted(int(r["update"]) for r in rows) == list(range(1, 17))
    assert {r["thread"] for r in rows} == {"0", "1"}
    # The test agent evaluated the shared parameters once they had passed update 8 (when exactly
    # depends on thread timing).
    evaluated = {int(r["update"]) for r in _rows(result.files["test_csv"])}
    assert evaluated and min(evaluated) >= 8, evaluated
    assert load_checkpoint(tmp_path).update == 16
    # Resume: the update count continues from the checkpoint and ends at the new target.
    resumed = _run(cfg.replace(updates=24), tmp_path, resume=True)
    assert resumed.update == 24 and sum(resumed.summary["thread_updates"]) == 8
    assert load_checkpoint(tmp_path).update == 24
    # The shared parameters moved: the threads' updates were applied to them.
    moved = [
        float(np.max(np.abs(a - b)))
        for a, b in zip(jax.tree.leaves(resumed.params), jax.tree.leaves(result.params))
    ]
    assert max(moved) > 0


def test_a3c_nan_guard(learned):
    cfg = CFG.replace(mode="a3c", n_threads=2, updates=4)
    ts, _ = compiled.init_a2c(ENV, cfg)(jax.random.PRNGKey(0))
    bad = jax.tree.map(lambda x: jnp.full_like(x, jnp.nan), ts.params)
    a3c = A3C(ENV, cfg.replace(eval_every=0), bad, ts.opt_state, 0, jax.random.PRNGKey(1), 4)
    a3c.start()
    with pytest.raises(NonFiniteError, match="A3C thread"):
        a3c.join(timeout=300)
    assert a3c.update == 0


@pytest.mark.slow
def test_make_train_is_pure_and_matches_the_update_loop(learned):
    cfg = CFG.replace(updates=3)
    ts_scan, _, metrics = a2c.make_train(ENV, cfg)(jax.random.PRNGKey(cfg.seed))
    ts, runner = compiled.init_a2c(ENV, cfg)(jax.random.PRNGKey(cfg.seed))
    update = compiled.update(ENV, cfg)
    losses_loop = []
    for _ in range(3):
        ts, runner, m = update(ts, runner)
        losses_loop.append(float(m["loss"]))
    assert int(ts_scan.update) == 3
    np.testing.assert_allclose(metrics["loss"], losses_loop, rtol=1e-4, atol=1e-6)
    for a, b in zip(jax.tree.leaves(ts_scan.params), jax.tree.leaves(ts.params)):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6)


# ------------------------------------------------------------------------------------ configs


def test_seed_ranges_are_disjoint_from_evaluation():
    assert TRAIN_SEEDS == (0, EVAL_SEED_START)
    assert LEARNER_SEEDS[1] == TEST_AGENT_SEEDS[0] and TEST_AGENT_SEEDS[1] == TRAIN_SEEDS[1]
    assert TrainConfig().gamma == 0.99 and TrainConfig().lr == 1e-4


def test_config_dicts_round_trip():
    cfg = CFG.replace(n_steps=7, minutes=1.5)
    assert config_from_dict(TrainConfig, config_to_dict(cfg)) == cfg
    env = EnvConfig.paper()
    assert config_from_dict(EnvConfig, config_to_dict(env)) == env
    with pytest.raises(ValueError, match="no field"):
        config_from_dict(TrainConfig, {"learning_rate": 1.0})
    with pytest.raises(ValueError, match="mode"):
        TrainConfig(mode="ppo")


@pytest.mark.parametrize("name", ["paper", "tiny", "a2c40", "toy", "shipped", "dense40", "group40"])
def test_shipped_configs_load(name):
    from pathlib import Path

    factory, env_config, cfg = load_run_config(
        Path(__file__).parents[1] / "train" / "configs" / f"{name}.yaml"
    )
    if name == "paper":
        assert cfg.mode == "a3c" and cfg.n_threads == 10 and cfg.lr == 1e-4 and cfg.gamma == 0.99
        env = config_from_dict(EnvConfig, env_config)
        assert env.size_m == 40.0 and env.i_max == 30
    if name == "group40":
        assert (cfg.advantage, cfg.group_size, cfg.n_envs, cfg.reset_at, cfg.n_steps) == (
            "group",
            4,
            16,
            "rollout",
            None,
        )
    assert (factory == FACTORY) == (name == "toy")


def test_progress_bar_total_follows_the_wall_time_budget():
    from jaxplore.training.run import progress_total

    # No budget (or no rate yet): the bar runs to cfg.updates.
    assert progress_total(10, 2.0, math.inf, 1000) == 1000
    assert progress_total(10, math.nan, 60.0, 1000) == 1000
    # 0.5 updates/s with 120 s left: 60 more updates, so the ETA is the budget's end.
    assert progress_total(10, 0.5, 120.0, 1000) == 70
    # The budget outlasts the updates: cfg.updates bounds it; past the deadline: where it is now.
    assert progress_total(10, 5.0, 1e6, 1000) == 1000
    assert progress_total(10, 0.5, -3.0, 1000) == 10


def test_a_wall_time_budget_stops_the_run_and_fills_its_progress_bar(tmp_path, capsys):
    cfg = CFG.replace(updates=100_000, minutes=0.1, checkpoint_every=100_000, eval_every=0)
    result = run_training(ENV, cfg, tmp_path, env_config={}, env_factory=FACTORY, progress=True, plot=False)
    assert result.stopped_by == "minutes" and 0 < result.update < cfg.updates
    bar = capsys.readouterr().err.strip().splitlines()[-1].split("\r")[-1]
    assert f"{result.update}/{result.update}" in bar  # the bar's total is the budget's, not 100,000
