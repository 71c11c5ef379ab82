"""The Gymnasium adapter (``jaxplore.gym``): Gymnasium's own checker, equality with the pure-JAX
environment and with ``jaxplore compare``, terminated vs truncated, the vector env, one compile."""

from __future__ import annotations

import re
import subprocess
import sys
import warnings
from pathlib import Path

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")
from gymnasium.utils.env_checker import check_env  # noqa: E402

from jaxplore import gym as jgym  # noqa: E402
from jaxplore.config import EnvConfig, FrontierConfig, SensorConfig, WorldConfig  # noqa: E402
from jaxplore.sim import metrics  # noqa: E402
from jaxplore.sim.env import ExplorationEnv, select  # noqa: E402
from jaxplore.sim.worlds import World, explorable_mask  # noqa: E402
from jaxplore.study import evaluation, viz  # noqa: E402

REPO = Path(__file__).resolve().parents[1]

# 10 m at 0.2 m (50 x 50 cells), a 240-degree 3 m laser of 32 beams, 6 candidate slots: several
# valid candidates at most decisions (so the action matters), 12 decisions per episode.
SMALL = EnvConfig(
    size_m=10.0,
    resolution_m=0.2,
    i_max=12,
    max_scans_per_step=12,
    sensor=SensorConfig(fov_deg=240.0, n_beams=32, range_max_m=3.0),
    world=WorldConfig(room_min_m=2.5, max_splits=4, clutter_density=0.03),
    frontier=FrontierConfig(k_max=6, max_frontier_length_m=40.0, kmeans_inits=2),
)
SEED = evaluation.EVAL_SEED_START
K = SMALL.frontier.k_max
N_VEC = 3  # every vector env here has 3 robots: one compiled shape


@pytest.fixture(scope="module")
def core():
    """The one ``ExplorationEnv`` every adapter here runs on: its jitted functions are built with
    ``chex.assert_max_traces(n=1)`` around each, so any retrace anywhere in this module fails."""
    original = jgym._jit
    jgym._jit = lambda fn: jax.jit(chex.assert_max_traces(fn, n=1))
    chex.clear_trace_counter()
    env = ExplorationEnv(SMALL)
    jgym.compiled(env)  # built (not yet traced) under the checking wrapper
    jgym._jit = original
    yield env
    jgym.compiled.cache_clear()


@pytest.fixture(scope="module")
def direct(core):
    """The pure environment jitted directly, without the adapter."""
    return jax.jit(core.reset), jax.jit(core.step)


def compare_world(core, seed):
    """World ``seed`` and its reset key exactly as ``evaluation.run_technique`` / ``run_episode`` get them."""
    key = jax.random.split(jax.random.PRNGKey(seed), 4)[0]
    world = jax.tree.map(lambda x: x[0], core.make_worlds(key[None]))
    return key, world


def rooms_world() -> World:
    """Two rooms joined by a door, walled in: 4 m x 8 m each inside a 10 m map, the robot in the left one."""
    occ = np.zeros(SMALL.shape, bool)
    occ[:5, :] = occ[-5:, :] = occ[:, :5] = occ[:, -5:] = True  # 1 m of wall all round
    occ[:, 24:26] = True  # the dividing wall at x = 4.8 .. 5.2 m
    occ[22:28, 24:26] = False  # the door, y = 4.4 .. 5.6 m
    start = jnp.array([2.5, 2.5, 0.0], jnp.float32)
    explorable = explorable_mask(jnp.asarray(occ), start, SMALL.resolution_m, SMALL.robot_radius_m)
    return World(occupied=jnp.asarray(occ), start=start, explorable=explorable)


def run_adapter(env, seed, actions, options=None):
    """Reset on ``seed`` and take ``actions`` (a list of actions, or a callable ``obs -> action``)
    until the episode ends; returns the per-step records."""
    obs, info = env.reset(seed=seed, options=options)
    records = [dict(obs=obs, info=info)]
    i = 0
    while True:
        action = actions(obs) if callable(actions) else actions[i]
        obs, reward, terminated, truncated, info = env.step(action)
        records.append(
            dict(
                obs=obs,
                info=info,
                reward=reward,
                terminated=terminated,
                truncated=truncated,
                action=action,
                pose=np.asarray(env.state.pose),
            )
        )
        i += 1
        if terminated or truncated:
            return records


# ------------------------------------------------------------------------------------ checker
@pytest.mark.parametrize("action_mode", jgym.ACTION_MODES)
def test_check_env_passes(core, action_mode):
    # Through gymnasium.make, so the checker also builds the env from its spec (render modes, close).
    env = gymnasium.make(jgym.ENV_ID, env=SMALL, action_mode=action_mode, render_mode="rgb_array").unwrapped
    assert isinstance(env, jgym.ExplorationGymEnv) and env.spec.id == jgym.ENV_ID
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checker warns about anything doubtful: none here
        check_env(env)
    assert isinstance(
        env.action_space, gymnasium.spaces.Box if action_mode == "weight" else gymnasium.spaces.Discrete
    )
    obs, _ = env.reset(seed=SEED)
    assert obs["picture"].shape == (3, 64, 64) and obs["candidates"].shape == (
        K,
        len(jgym.CANDIDATE_FEATURES),
    )
    assert obs["valid"].shape == (K,) and obs in env.observation_space


# ------------------------------------------------------------------ same episode as the pure env
@pytest.mark.parametrize("action_mode", jgym.ACTION_MODES)
def test_random_episode_equals_the_pure_environment(core, direct, action_mode):
    """A random agent through the adapter and the same choices through ``ExplorationEnv``: the
    same world, rewards, coverage, poses, gains and end; the observation is the policy's."""
    reset, step = direct
    rng = np.random.default_rng(3)
    env = jgym.ExplorationGymEnv(core, action_mode=action_mode, reward="episode")

    def agent(obs):
        if action_mode == "weight":
            return rng.uniform(0.0, 1.0, size=1).astype(np.float32)
        return int(rng.choice(np.flatnonzero(obs["valid"])))

    records = run_adapter(env, SEED + 1, agent)
    key, world = compare_world(core, SEED + 1)
    state = reset(key, world)
    np.testing.assert_array_equal(np.asarray(env.state.world.occupied), np.asarray(world.occupied))
    np.testing.assert_array_equal(records[0]["obs"]["picture"], np.asarray(core.observe(state)))
    assert records[0]["info"]["coverage"] == pytest.approx(float(state.coverage), abs=0)
    chosen_differs = 0
    for rec in records[1:]:
        slot = (
            select(state.candidates, jnp.float32(rec["action"][0]))
            if action_mode == "weight"
            else rec["action"]
        )
        state, info = step(state, slot)
        assert rec["reward"] == float(info.reward)
        assert rec["info"]["coverage"] == float(info.coverage) and rec["info"]["gain"] == float(info.gain)
        assert rec["info"]["chosen"] == int(info.chosen) and rec["info"]["step_count"] == int(info.step_count)
        np.testing.assert_array_equal(rec["pose"], np.asarray(info.pose))
        np.testing.assert_array_equal(rec["obs"]["picture"], np.asarray(core.observe(state)))
        np.testing.assert_array_equal(rec["obs"]["valid"], np.asarray(state.candidates.valid).astype(np.int8))
        assert rec["terminated"] or rec["truncated"] or not bool(state.done)
        chosen_differs += int(info.chosen) != 0
    assert bool(state.done) and (records[-1]["terminated"] or records[-1]["truncated"])
    assert chosen_differs > 0, "the random agent never left slot 0: the test would not see a wrong mapping"
    # Eq. (6) at the end, from the episode's gains and distances (metrics, an independent path).
    gains = [r["info"]["gain"] for r in records[1:]]
    distances = [r["info"]["distance"] for r in records[1:]]
    assert records[-1]["reward"] == pytest.approx(
        float(metrics.normalised_objective(gains, distances, SMALL.horizon_m)), rel=1e-5
    )
    assert all(r["reward"] == 0.0 for r in records[1:-1])


def test_candidate_features_are_what_the_filter_layer_weighs(core):
    """The feature columns against plain numpy: d / max d, g / max g over the valid slots, raw
    distance and gain, the offset to the candidate cell's centre, the cluster size; zero rows
    for invalid slots. The filter layer's choice is the argmin of the cost built from them."""
    env = jgym.ExplorationGymEnv(core)
    obs, _ = env.reset(seed=SEED + 2)
    for _ in range(3):
        obs, *_ = env.step(np.array([0.3], np.float32))
    cand = jax.device_get(env.state.candidates)
    pose = np.asarray(env.state.pose, np.float64)
    valid = np.asarray(cand.valid)
    assert valid.sum() >= 2
    feats = obs["candidates"].astype(np.float64)
    col = {name: feats[:, i] for i, name in enumerate(jgym.CANDIDATE_FEATURES)}
    d, g = np.asarray(cand.distance, np.float64), np.asarray(cand.gain, np.float64)
    np.testing.assert_allclose(col["distance_norm"][valid], d[valid] / d[valid].max(), atol=1e-6)
    np.testing.assert_allclose(col["gain_norm"][valid], g[valid] / g[valid].max(), atol=1e-6)
    np.testing.assert_allclose(col["distance_m"][valid], d[valid], rtol=1e-6)
    np.testing.assert_allclose(col["gain_cells"][valid], g[valid], rtol=1e-6)
    rc = np.asarray(cand.rc, np.float64)
    np.testing.assert_allclose(
        col["dx_m"][valid], (rc[valid, 1] + 0.5) * SMALL.resolution_m - pose[0], atol=1e-5
    )
    np.testing.assert_allclose(
        col["dy_m"][valid], (rc[valid, 0] + 0.5) * SMALL.resolution_m - pose[1], atol=1e-5
    )
    np.testing.assert_array_equal(col["size_cells"][valid], np.asarray(cand.size)[valid])
    assert np.all(feats[~valid] == 0.0)
    for w in (0.0, 0.3, 0.7, 1.0):
        cost = np.where(valid, w * col["distance_norm"] + (1 - w) * (1 - col["gain_norm"]), np.inf)
        assert int(np.argmin(cost)) == int(select(env.state.candidates, jnp.float32(w)))


def test_dense_reward_sums_to_the_area_normalised_objective(core):
    """``reward="dense"``: the episode's rewards sum to objective (2) / (D_h E), checked by numpy
    and by ``metrics.area_normalised_objective``; the same episode pays eq. (6) in info."""
    env = jgym.ExplorationGymEnv(core, reward="dense")
    records = run_adapter(env, SEED + 3, lambda obs: np.array([0.5], np.float32))
    rewards = np.array([r["reward"] for r in records[1:]])
    gains = np.array([r["info"]["gain"] for r in records[1:]], np.float64)
    distances = np.array([r["info"]["distance"] for r in records[1:]], np.float64)
    explorable = int(np.sum(np.asarray(env.state.world.explorable)))
    before = np.concatenate([[0.0], np.cumsum(distances)[:-1]])
    np.testing.assert_allclose(
        rewards, gains * (SMALL.horizon_m - before) / (SMALL.horizon_m * explorable), rtol=1e-5
    )
    total = float(metrics.area_normalised_objective(gains, distances, SMALL.horizon_m, explorable))
    assert rewards.sum() == pytest.approx(total, rel=1e-5)
    assert records[-1]["info"]["reward_episode"] == pytest.approx(
        float(metrics.normalised_objective(gains, distances, SMALL.horizon_m)), rel=1e-5
    )


def test_seed_gives_the_world_and_episode_of_jaxplore_compare(core):
    """``reset(seed=s)`` then w = 0.5 at every decision is Hybrid 50/50's episode in world ``s`` of
    ``evaluation.compare`` (the function behind ``jaxplore compare``): gains, distances, coverage
    and poses."""
    techniques = evaluation.resolve_techniques(["hybrid_50_50"], SMALL.resolution_m)
    study = evaluation.compare(
        SMALL,
        techniques,
        "hybrid_50_50",
        seeds=[SEED + 4],
        max_decisions=SMALL.i_max,
        n_victims=1,
        batch_size=1,
        n_resamples=10,
        keep_examples=1,
        workers=1,
    )
    episode = study.results["hybrid_50_50"][0]
    env = jgym.ExplorationGymEnv(core)
    records = run_adapter(env, SEED + 4, lambda obs: np.array([0.5], np.float32))
    assert len(records) - 1 == episode.n_steps
    np.testing.assert_allclose([r["info"]["gain"] for r in records[1:]], episode.gains, rtol=1e-6)
    np.testing.assert_allclose([r["info"]["distance"] for r in records[1:]], episode.distances, rtol=1e-6)
    np.testing.assert_allclose(
        [records[0]["info"]["coverage"]] + [r["info"]["coverage"] for r in records[1:]],
        episode.coverage,
        rtol=1e-6,
    )
    np.testing.assert_allclose(
        np.stack([r["pose"] for r in records[1:]]), episode.example["poses"][1:], atol=1e-5
    )
    np.testing.assert_allclose(np.asarray(env.state.world.start), episode.example["poses"][0], atol=0)


# -------------------------------------------------------------------------- terminated / truncated
def test_a_finished_exploration_is_terminated_not_truncated(core, direct):
    """The hand-made two-room world explored by the nearest frontier until done: every step
    before the last has both flags False, the last is terminated (not truncated) and the
    environment agrees the task is finished (coverage reached or no frontier). The injected
    world is the episode's world, and the episode equals ``ExplorationEnv.reset(key, world)``."""
    world = rooms_world()
    env = jgym.ExplorationGymEnv(core, action_mode="candidate")

    def nearest(obs):
        distance = np.where(
            obs["valid"] == 1, obs["candidates"][:, jgym.CANDIDATE_FEATURES.index("distance_m")], np.inf
        )
        return int(np.argmin(distance))

    records = run_adapter(env, SEED, nearest, options={"world": world})
    np.testing.assert_array_equal(np.asarray(env.state.world.occupied), np.asarray(world.occupied))
    assert all(not r["terminated"] and not r["truncated"] for r in records[1:-1])
    last = records[-1]
    assert last["terminated"] and not last["truncated"]
    assert len(records) - 1 < SMALL.i_max
    state = env.state
    assert float(state.coverage) >= SMALL.coverage_done or not bool(state.frontier_left)
    assert last["reward"] > 0.0  # eq. (6) paid at the end
    # The same world through the pure environment: the same first scan.
    reset, _ = direct
    pure = reset(jax.random.split(jax.random.PRNGKey(SEED), 4)[0], world)
    np.testing.assert_array_equal(records[0]["obs"]["picture"], np.asarray(core.observe(pure)))
    # A step after the end changes nothing and repeats the flags, with reward 0.
    obs, reward, terminated, truncated, info = env.step(0)
    assert (reward, terminated, truncated) == (0.0, True, False) and info["step_count"] == last["info"][
        "step_count"
    ]


def test_the_decision_cap_alone_truncates(core):
    """Generated worlds need more than ``i_max`` = 12 decisions with these 3 m scans: the 12th
    step is truncated (not terminated), exploration is not finished, and eq. (6) is paid."""
    env = jgym.ExplorationGymEnv(core)
    records = run_adapter(env, SEED + 5, lambda obs: np.array([0.5], np.float32))
    last = records[-1]
    assert len(records) - 1 == SMALL.i_max
    assert last["truncated"] and not last["terminated"]
    assert float(env.state.coverage) < SMALL.coverage_done and bool(env.state.frontier_left)
    assert last["reward"] > 0.0


def test_end_flags_on_hand_made_states(core, direct):
    """The split of the done rule: the task finished (coverage, or no frontier) is terminated
    even on the i_max-th decision; the cap alone is truncated; a running episode is neither."""
    reset, _ = direct
    state = reset(*compare_world(core, SEED))
    cases = [  # (done, frontier_left, coverage, step_count) -> (terminated, truncated)
        ((False, True, 0.5, 3), (False, False)),
        ((True, True, 0.5, SMALL.i_max), (False, True)),
        ((True, True, 0.995, SMALL.i_max), (True, False)),
        ((True, False, 0.5, SMALL.i_max), (True, False)),
        ((True, False, 0.5, 4), (True, False)),
        ((True, True, 0.995, 4), (True, False)),
    ]
    for (done, left, coverage, steps), expected in cases:
        s = state.replace(
            done=jnp.bool_(done),
            frontier_left=jnp.bool_(left),
            coverage=jnp.float32(coverage),
            step_count=jnp.int32(steps),
        )
        flags = tuple(bool(f) for f in jgym.end_flags(SMALL, s))
        assert flags == expected, (done, left, coverage, steps)


# ---------------------------------------------------------------------------------- vector env
def test_vector_env_equals_single_envs(core):
    """Three environments in one vmapped call equal three single environments with seeds s + i
    and the same actions, through the end of the first episodes and the next-step autoreset
    (reward 0, flags False, the first observation of world ``infos["world_seed"][i]``)."""
    n = N_VEC
    venv = jgym.ExplorationVectorEnv(n, core, reward="dense")
    singles = [jgym.ExplorationGymEnv(core, reward="dense") for _ in range(n)]
    assert venv.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.NEXT_STEP
    obs, infos = venv.reset(seed=SEED + 6)
    assert obs in venv.observation_space
    single_obs = [e.reset(seed=SEED + 6 + i)[0] for i, e in enumerate(singles)]
    for i, o in enumerate(single_obs):
        for key in o:
            np.testing.assert_allclose(
                obs[key][i], o[key], atol=1e-6, err_msg=f"{key} of env {i} after reset"
            )
    rng = np.random.default_rng(5)
    pending = np.zeros(n, bool)
    autoresets = 0
    for t in range(SMALL.i_max + 3):
        actions = rng.uniform(0.0, 1.0, size=(n, 1)).astype(np.float32)
        obs, rewards, terminated, truncated, infos = venv.step(actions)
        assert rewards.shape == (n,) and terminated.dtype == bool and truncated.dtype == bool
        for i, env in enumerate(singles):
            if pending[i]:
                o, _ = env.reset(seed=int(infos["world_seed"][i]))
                r, te, tr = 0.0, False, False
                assert not infos["_chosen"][i] and infos["_coverage"][i]
                autoresets += 1
            else:
                o, r, te, tr, info = env.step(actions[i])
                assert infos["chosen"][i] == info["chosen"] and infos["_chosen"][i]
            for key in o:
                np.testing.assert_allclose(
                    obs[key][i], o[key], atol=1e-6, err_msg=f"{key} of env {i} at step {t}"
                )
            assert rewards[i] == pytest.approx(r, abs=1e-7) and (terminated[i], truncated[i]) == (te, tr)
            np.testing.assert_allclose(np.asarray(venv.states.pose[i]), np.asarray(env.state.pose), atol=1e-5)
        pending = terminated | truncated
    assert autoresets >= n  # every environment went through an autoreset


def test_vector_env_injected_worlds_and_render(core):
    """``options={"world": World}`` puts one world in every environment; ``render`` gives one
    image per environment."""
    venv = gymnasium.make_vec(jgym.ENV_ID, N_VEC, env=SMALL, action_mode="candidate", render_mode="rgb_array")
    assert isinstance(venv, jgym.ExplorationVectorEnv)
    world = rooms_world()
    obs, _ = venv.reset(seed=SEED, options={"world": world})
    for i in range(N_VEC):
        np.testing.assert_array_equal(np.asarray(venv.states.world.occupied[i]), np.asarray(world.occupied))
    frames = venv.render()
    assert len(frames) == N_VEC and frames[0].dtype == np.uint8 and frames[0].ndim == 3
    obs, *_ = venv.step(np.zeros(N_VEC, np.int64))
    assert obs in venv.observation_space


# ------------------------------------------------------------------------------------- render
def test_render_draws_the_belief_robot_and_candidates(core):
    env = jgym.ExplorationGymEnv(core, render_mode="rgb_array", render_scale=4)
    env.reset(seed=SEED + 2)
    env.step(np.array([0.5], np.float32))
    image = env.render()
    s = jax.device_get(env.state)
    h, w = SMALL.shape
    assert image.shape == (h * 4, w * 4, 3) and image.dtype == np.uint8

    def pixel(x, y):  # the image is north up: row 0 is the top of the map
        return image[h * 4 - 1 - int(y / SMALL.resolution_m * 4), int(x / SMALL.resolution_m * 4)]

    np.testing.assert_array_equal(pixel(s.pose[0], s.pose[1]), [255, 0, 0])
    blue = np.round(np.array(jgym._CANDIDATE_RGB) * 255).astype(np.uint8)
    rc = np.asarray(s.candidates.rc)[np.asarray(s.candidates.valid)]
    assert len(rc)
    for r, c in rc:
        centre = ((c + 0.5) * SMALL.resolution_m, (r + 0.5) * SMALL.resolution_m)
        if np.hypot(centre[0] - s.pose[0], centre[1] - s.pose[1]) > 1.0:  # not under the robot
            np.testing.assert_array_equal(pixel(*centre), blue)
    # Away from the markers the picture is viz.belief_image's, flipped north up and scaled.
    reference = np.round(viz.belief_image(s.belief)[::-1] * 255).astype(np.uint8)
    scaled = image[::4, ::4]
    marked = np.any(scaled != reference, axis=-1)
    assert marked.mean() < 0.05
    assert {tuple(p) for p in scaled[marked]} <= {(255, 0, 0), tuple(blue)}
    with pytest.warns(UserWarning, match="render_mode"):
        assert jgym.ExplorationGymEnv(core).render() is None


# ---------------------------------------------------------------------------------- bad input
def test_bad_arguments_give_clear_errors(core):
    with pytest.raises(ValueError, match="action_mode"):
        jgym.ExplorationGymEnv(core, action_mode="slot")
    with pytest.raises(ValueError, match="reward"):
        jgym.ExplorationGymEnv(core, reward="sparse")
    with pytest.raises(ValueError, match="render_mode"):
        jgym.ExplorationGymEnv(core, render_mode="human")
    with pytest.raises(ValueError, match="EnvConfig or an ExplorationEnv"):
        jgym.ExplorationGymEnv("small")
    with pytest.raises(ValueError, match="num_envs"):
        jgym.ExplorationVectorEnv(0, core)
    env = jgym.ExplorationGymEnv(core)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.array([0.5], np.float32))
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=-1)
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=2**32)
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(seed=SEED, options={"map": None})
    with pytest.raises(ValueError, match="shape"):
        small = rooms_world()
        env.reset(
            seed=SEED,
            options={
                "world": World(
                    occupied=small.occupied[:40], start=small.start, explorable=small.explorable[:40]
                )
            },
        )
    with pytest.raises(ValueError, match="inside an obstacle"):
        env.reset(seed=SEED, options={"world": rooms_world().replace(start=jnp.array([0.1, 0.1, 0.0]))})
    env.reset(seed=SEED)
    for bad in (1.5, -0.1, float("nan")):
        with pytest.raises(ValueError, match=r"\[0, 1\]"):
            env.step(np.array([bad], np.float32))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.array([0.2, 0.3], np.float32))
    cand = jgym.ExplorationGymEnv(core, action_mode="candidate")
    cand.reset(seed=SEED)
    for bad in (K, -1):
        with pytest.raises(ValueError, match=rf"outside Discrete\({K}\)"):
            cand.step(bad)
    with pytest.raises(ValueError, match="integer slot"):
        cand.step(1.0)
    venv = jgym.ExplorationVectorEnv(N_VEC, core)
    with pytest.raises(ValueError, match=f"seeds for {N_VEC}"):
        venv.reset(seed=[1, 2])
    venv.reset(seed=SEED)
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.full((N_VEC + 1, 1), 0.5, np.float32))
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        venv.step(np.full((N_VEC, 1), 2.0, np.float32))


def test_an_invalid_slot_follows_the_documented_rule(core):
    """A candidate slot in range but not valid drives to the nearest valid candidate (reported)."""
    env = jgym.ExplorationGymEnv(core, action_mode="candidate")
    obs, _ = env.reset(seed=SEED + 1)
    while obs["valid"].all():
        obs, *_ = env.step(0)
    invalid = int(np.flatnonzero(obs["valid"] == 0)[0])
    distance = np.where(
        obs["valid"] == 1, obs["candidates"][:, jgym.CANDIDATE_FEATURES.index("distance_m")], np.inf
    )
    _, _, _, _, info = env.step(invalid)
    assert info["chosen"] == int(np.argmin(distance))


# --------------------------------------------------------------------------- packaging, README
def test_compiled_once_per_environment(core):
    """Everything above ran on one compile of each function: a second trace of any of them
    raises inside ``chex.assert_max_traces(n=1)``. Here more seeds, worlds, action types and
    instances on top, all without a retrace."""
    env = jgym.ExplorationGymEnv(core, action_mode="candidate")
    env.reset(seed=7)
    env.step(np.int64(1))
    env.step(2)
    env.reset(seed=SEED, options={"world": rooms_world()})
    weight = jgym.ExplorationGymEnv(SMALL)  # a new core equal to ``core``: the same compiled functions
    assert weight._fns is env._fns
    weight.reset()
    weight.step([0.25])
    weight.step(np.float64(0.75))
    venv = jgym.ExplorationVectorEnv(N_VEC, core)
    venv.reset()
    for _ in range(3):
        venv.step(np.full((N_VEC,), 0.5))


def test_gymnasium_is_optional():
    """The core package imports without gymnasium; ``jaxplore.gym`` then says how to install it."""
    code = (
        "import sys; sys.modules['gymnasium'] = None\n"
        "import jaxplore, jaxplore.sim.env, jaxplore.study.evaluation, jaxplore.cli, jaxplore.training\n"
        "try:\n    import jaxplore.gym\nexcept ImportError as e:\n    print('ERROR:', e)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=300,
        env={**__import__("os").environ, "PYTHONPATH": str(REPO)},
    )
    assert out.returncode == 0, out.stderr
    assert 'pip install -e ".[gym]"' in out.stdout


def test_readme_example_runs(core, monkeypatch):
    """The README's Gymnasium example, run as written except that the environment it builds is
    this module's small one (the example's own 20 m world would compile for minutes)."""
    text = (REPO / "README.md").read_text()
    section = text.split("## Gymnasium", 1)[1]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    real = jgym.ExplorationGymEnv
    monkeypatch.setattr(jgym, "ExplorationGymEnv", lambda env=None, **kw: real(core, **kw))
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)
    assert 0.0 < namespace["info"]["coverage"] <= 1.0
