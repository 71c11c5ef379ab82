"""jaxplore.study.animation: a tiny world's movie has one frame per decision (plus the first), and frame k
shows the belief after decision k of the same episode run through ``ExplorationEnv`` directly."""

from __future__ import annotations

import shutil

import jax
import numpy as np
import pytest
from PIL import Image

from jaxplore.sim.env import ExplorationEnv
from jaxplore.study import animation, evaluation, report
from tiny_configs import TINY

T = 20
EVAL = TINY.replace(i_max=max(TINY.i_max, T))  # as evaluation.compare raises i_max
SEED = 1_000_007
TECHNIQUES = ("cost", "utility")


@pytest.fixture(scope="module")
def study():
    choosers = evaluation.resolve_techniques(TECHNIQUES, TINY.resolution_m)
    # Two worlds in one batch, as ``jaxplore compare --animate`` runs them (the movie shows the first).
    return evaluation.compare(
        TINY,
        choosers,
        "cost",
        seeds=[SEED, SEED + 1],
        max_decisions=T,
        n_victims=2,
        batch_size=2,
        n_resamples=10,
        keep_examples=1,
    )


@pytest.fixture(scope="module")
def frames(study):
    return animation.replay_study(study, TINY)


@pytest.fixture(scope="module")
def direct():
    """Each technique's episode driven through ExplorationEnv from Python: beliefs after every decision.

    Keys as ``episodes.run_episode`` draws them, the world as ``evaluation.run_technique`` does."""
    env = ExplorationEnv(EVAL)
    reset, step = jax.jit(env.reset), jax.jit(env.step)
    choosers = evaluation.resolve_techniques(TECHNIQUES, TINY.resolution_m)
    key_reset, _, key_chooser, key_loop = jax.random.split(jax.random.PRNGKey(SEED), 4)
    world = jax.tree.map(lambda x: x[0], env.make_worlds(key_reset[None]))
    out = {}
    for name in TECHNIQUES:
        choose = jax.jit(choosers[name].choose)
        state, carry = reset(key_reset, world), choosers[name].init(key_chooser)
        beliefs = [np.asarray(state.belief)]
        for i in range(T):
            if bool(state.done):
                break
            slot, carry, _ = choose(state, carry, jax.random.fold_in(key_loop, i))
            state, _ = step(state, slot)
            beliefs.append(np.asarray(state.belief))
        out[name] = np.stack(beliefs)
    return out


def test_movie_has_a_frame_per_decision(study, frames, tmp_path):
    path = animation.write_movie(frames, tmp_path / "movie.gif", TINY.size_m)
    longest = max(study.results[n][0].n_steps for n in TECHNIQUES)
    assert longest > 3
    with Image.open(path) as gif:
        assert gif.n_frames == longest + 1
        assert gif.size[0] > 100 and gif.size[1] > 100
    assert path.stat().st_size < 2_000_000


def test_frames_are_the_episode_run_directly(study, frames, direct):
    """Frame k's state (and the belief image drawn) is the belief after decision k of the episode."""
    movie = animation.MovieFigure(frames, TINY.size_m)
    longest = max(ep.n_frames for ep in frames)
    for ep, name in zip(frames, TECHNIQUES):
        assert ep.technique == name
        want = direct[name]
        assert ep.n_frames == len(want) == study.results[name][0].n_steps + 1
        np.testing.assert_array_equal(ep.beliefs, want)
        np.testing.assert_array_equal(ep.beliefs[-1], study.results[name][0].example["belief"])
    for k in range(longest):
        movie.draw(k)
        for image, name in zip(movie.images, TECHNIQUES):
            j = min(k, len(direct[name]) - 1)  # a finished technique stays on its last frame
            np.testing.assert_array_equal(np.asarray(image.get_array()), report.belief_codes(direct[name][j]))


def test_frames_carry_the_route_and_choices(study, frames):
    for ep in frames:
        example = study.results[ep.technique][0].example
        np.testing.assert_allclose(ep.route(ep.n_frames - 1), example["route"], atol=1e-5)
        np.testing.assert_allclose(ep.poses[:, :2], example["poses"][:, :2], atol=1e-5)
        # The chosen slot of frame k is a valid candidate at the cell decision k + 1 drove to.
        chosen_xy = ep.candidates_xy[np.arange(ep.n_frames - 1), ep.chosen[:-1]]
        np.testing.assert_allclose(chosen_xy, (example["goals_rc"][:, ::-1] + 0.5) * TINY.resolution_m)
        assert np.all(ep.valid[np.arange(ep.n_frames - 1), ep.chosen[:-1]])
        assert ep.chosen[-1] == -1 and not ep.valid[-1].any()
        assert np.all(np.diff(ep.travelled_m) >= 0) and ep.coverage[0] == pytest.approx(
            study.results[ep.technique][0].coverage[0]
        )


def test_replay_of_another_episode_is_refused(study):
    env = ExplorationEnv(EVAL)
    goals = study.results["cost"][0].example["goals_rc"].copy()
    goals[0] = (0, 0)  # a border cell is never a candidate
    with pytest.raises(ValueError, match="replay diverged at decision 0"):
        animation.replay(env, jax.random.PRNGKey(SEED), None, goals)


def test_frame_schedule():
    np.testing.assert_array_equal(animation.frame_schedule(5, 10), np.arange(5))
    s = animation.frame_schedule(301, 120)
    assert len(s) == 120 and s[0] == 0 and s[-1] == 300 and np.all(np.diff(s) > 0)
    with pytest.raises(ValueError, match="max_frames >= 2"):
        animation.frame_schedule(5, 1)


def test_movie_file_names():
    with pytest.raises(ValueError, match="must end in .gif or .mp4"):
        animation.movie_writer("movie.avi")
    if shutil.which("ffmpeg") is None:
        with pytest.raises(ValueError, match="needs ffmpeg"):
            animation.movie_writer("movie.mp4")
