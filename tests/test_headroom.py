"""eval/headroom.py: the window score by hand, the oracle loop against ``episodes.run_episode``, the
look-ahead against a plain host loop of ``env.step``, and a ``--quick`` run of the script."""

from __future__ import annotations

import csv
import importlib.util
import json
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxplore.config import EnvConfig, FrontierConfig, SensorConfig, WorldConfig
from jaxplore.sim.env import ExplorationEnv
from jaxplore.study import baselines, evaluation
from jaxplore.study.episodes import from_baseline

REPO = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("headroom", REPO / "eval" / "headroom.py")
headroom = importlib.util.module_from_spec(_spec)
sys.modules["headroom"] = headroom
_spec.loader.exec_module(headroom)

TINY = EnvConfig(
    size_m=8.0,
    resolution_m=0.25,
    i_max=30,
    sensor=SensorConfig.lidar_360(n_beams=48, range_max_m=2.5),
    world=WorldConfig(room_min_m=2.5, max_splits=2, clutter_density=0.02),
    frontier=FrontierConfig(k_max=4),
)
T = 12  # decisions per tiny episode at most
WINDOW, CAP = 3.0, 2


def _reference_score(gains, distances, window):
    """sum_j g_j max(window - a_j, 0), a_j = the distance before step j (numpy, float64)."""
    gains, distances = np.asarray(gains, np.float64), np.asarray(distances, np.float64)
    before = np.cumsum(distances) - distances
    return float(np.sum(gains * np.maximum(window - before, 0.0)))


def test_window_score_by_hand():
    score = lambda g, d, w: float(
        headroom.window_score(jnp.asarray(g, jnp.float32), jnp.asarray(d, jnp.float32), w)
    )
    # Steps start at 0, 4 and 7 m of a 10 m window: 10 * 10 + 5 * 6 + 7 * 3.
    assert score([10, 5, 7], [4, 3, 10], 10.0) == pytest.approx(151.0)
    # The look-ahead ended after 5 m (padding): G stays flat to the window's end, 10 * 10 + 5 * 8.
    assert score([10, 5, 0], [2, 3, 0], 10.0) == pytest.approx(140.0)
    # A first drive longer than the window: the later step starts outside it and counts nothing.
    assert score([8, 3], [12, 1], 10.0) == pytest.approx(80.0)
    rng = np.random.default_rng(0)
    for _ in range(20):
        g, d = rng.uniform(0, 100, 6), rng.uniform(0, 12, 6)
        assert score(g, d, 30.0) == pytest.approx(_reference_score(g, d, 30.0), rel=1e-5)


def test_bad_settings_are_named():
    with pytest.raises(ValueError, match="unknown option set"):
        headroom.make_option_masks(ExplorationEnv(TINY), ["w", "frontier"], 0.5)
    with pytest.raises(ValueError, match="window_m"):
        headroom.OracleConfig(window_m=0.0)
    with pytest.raises(ValueError, match="base_w"):
        headroom.OracleConfig(base_w=1.5)


@pytest.fixture(scope="module")
def tiny():
    env = ExplorationEnv(TINY)
    seeds = evaluation.default_eval_seeds(2)
    keys = jnp.stack([jax.random.PRNGKey(s) for s in seeds])
    worlds = env.make_worlds(jax.vmap(lambda k: jax.random.split(k, 4)[0])(keys))
    names = [f"seed_{s}" for s in seeds]
    oc = headroom.OracleConfig(window_m=WINDOW, cap=CAP, chunk=4, workers=2)
    oracles, logs, run = headroom.run_oracles(
        env, ("base", "candidate"), keys, worlds, names, oc, max_decisions=T, n_victims=3
    )
    return dict(env=env, keys=keys, worlds=worlds, names=names, oracles=oracles, logs=logs, run=run)


@pytest.fixture(scope="module")
def h50_episodes(tiny):
    """Hybrid 0.50/0.50's episodes in the tiny worlds, run by the evaluation (the reference)."""
    env = tiny["env"]
    runner = evaluation.make_episode_runner(env, [from_baseline(baselines.hybrid(0.5))], T, 3)
    return evaluation.run_technique(
        env,
        runner,
        0,
        "hybrid_50_50",
        tiny["keys"],
        tiny["names"],
        tiny["worlds"],
        max_decisions=T,
        n_victims=3,
        batch_size=2,
    )


def assert_same_episodes(got_episodes, reference) -> None:
    for got, want in zip(got_episodes, reference):
        assert got.world == want.world and got.n_steps == want.n_steps > 0
        np.testing.assert_allclose(got.gains, want.gains, rtol=1e-6)
        np.testing.assert_allclose(got.distances, want.distances, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(got.coverage, want.coverage, rtol=1e-6)
        assert got.victims_found == want.victims_found
        assert got.explorable_cells == want.explorable_cells


def test_base_replay_is_the_base_rule_episode(tiny, h50_episodes):
    """With the base rule's choice as the only option, the oracle loop replays run_episode's episode."""
    assert_same_episodes(tiny["oracles"]["base_replay"], h50_episodes)
    assert np.all(tiny["logs"]["base_replay"]["n_options"] <= 1)


def test_a_follower_drives_while_the_oracle_labels(tiny, h50_episodes):
    """DAgger's loop: Hybrid 0.50/0.50 drives (``follow``), the candidate oracle labels every state it
    reaches. The episodes are then Hybrid 0.50/0.50's own, and the labels the oracle's choices there."""
    env, rule = tiny["env"], jax.jit(jax.vmap(baselines.hybrid(0.5)))
    followed = []

    def follow(t, states, active, chosen):
        followed.append(t)
        return rule(states)

    oc = headroom.OracleConfig(window_m=WINDOW, cap=CAP, chunk=4, workers=2)
    # The option sets of ``tiny``: the same shapes, so its compiled programs are reused.
    oracles, logs, _ = headroom.run_oracles(
        env,
        ("base", "candidate"),
        tiny["keys"],
        tiny["worlds"],
        tiny["names"],
        oc,
        max_decisions=T,
        n_victims=3,
        follow=follow,
    )
    assert_same_episodes(oracles["candidate_oracle"], h50_episodes)
    d = logs["candidate_oracle"]
    real = np.arange(T)[None, :] < d["n_steps"][:, None]
    assert followed == list(range(max(d["n_steps"])))
    # Driven: the rule's slot; labelled: the oracle's best option, which differs somewhere.
    np.testing.assert_array_equal(d["executed"][real], d["base"][real])
    looked = real & (d["n_options"] > 1)
    assert np.all(d["score"][looked] >= d["base_score"][looked])
    assert np.any(d["chosen"][real] != d["executed"][real])


def test_candidate_oracle_executes_the_best_option_it_scored(tiny):
    logs = tiny["logs"]["candidate_oracle"]
    looked_any = False
    for i, ep in enumerate(tiny["oracles"]["candidate_oracle"]):
        n = ep.n_steps
        looked = logs["n_options"][i, :n] > 1
        looked_any |= bool(looked.any())
        # The base rule's choice is an option: the executed one scores at least as well.
        assert np.all(logs["score"][i, :n][looked] >= logs["base_score"][i, :n][looked])
        # The look-ahead's first step on the copy is the step that was then executed.
        np.testing.assert_allclose(logs["first_gain"][i, :n][looked], np.asarray(ep.gains)[looked], rtol=1e-6)
        # One option: the base rule's choice, without a look-ahead.
        assert np.all(logs["chosen"][i, :n][~looked] == logs["base"][i, :n][~looked])
        assert np.all(np.isnan(logs["score"][i, :n][~looked]))
    assert looked_any
    # One compile of the look-ahead for the whole run.
    assert tiny["run"]["lookahead_traces"] == 1


def test_scores_match_a_host_loop_of_env_step(tiny):
    """The first decision's recorded scores (the base rule's choice and the executed option), against
    env.step driven from Python and the window area in numpy."""
    env, logs = tiny["env"], tiny["logs"]["candidate_oracle"]
    states, _ = headroom._start_rows(env, tiny["keys"], tiny["worlds"], 1, 3)
    step, base = jax.jit(env.step), baselines.hybrid(0.5)
    checked = 0
    for i in range(len(tiny["names"])):
        if logs["n_options"][i, 0] < 2:
            continue
        for slot, recorded in (
            (logs["base"][i, 0], logs["base_score"][i, 0]),
            (logs["chosen"][i, 0], logs["score"][i, 0]),
        ):
            s, info = step(jax.tree.map(lambda x: x[i], states), jnp.int32(slot))
            gains, dists = [float(info.gain)], [float(info.distance)]
            while len(gains) <= CAP and not bool(s.done) and sum(dists) < WINDOW:
                s, info = step(s, base(s))
                gains.append(float(info.gain))
                dists.append(float(info.distance))
            assert recorded == pytest.approx(_reference_score(gains, dists, WINDOW), rel=1e-4)
        checked += 1
    assert checked > 0


# The script end to end at its --quick size (2 worlds of 12 m): the heaviest part of this file.
@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("headroom")
    assert headroom.main(["--quick", "--out", str(out)]) == 0
    with open(out / "headroom_worlds.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return json.loads((out / "headroom.json").read_text()), rows


@pytest.mark.slow
def test_quick_run_writes_its_files(quick):
    payload, rows = quick
    assert len(rows) == 2 and len(payload["config"]["seeds"]) == 2
    expected = set(headroom.REFERENCES) | {"best_single_w", "oracle_fixed_w", "w_oracle", "candidate_oracle"}
    expected |= {headroom.w_name(w) for w in headroom.W_GRID}
    assert expected <= set(rows[0])
    assert {r["technique"] for r in payload["table"]} == expected - {
        headroom.w_name(w) for w in headroom.W_GRID
    }
    # Everything is scored with D_h = the learned policy's distance in that world.
    for i, row in enumerate(rows):
        assert float(row["horizon_m"]) == pytest.approx(
            payload["episodes"]["learned"][i]["travelled_m"], rel=1e-4
        )
    # hybrid_50_50 is the w = 0.5 filter layer: the same episodes.
    assert payload["per_world"]["hybrid_50_50"] == payload["per_world"]["w=0.5"]
    assert payload["wall"]["total_s"] > 0


@pytest.mark.slow
def test_quick_oracles_never_below_the_base_rule(quick):
    payload, _ = quick
    for oracle in ("w_oracle", "candidate_oracle"):
        for world, d in payload["decisions"][oracle].items():
            assert len(d["n_options"]) == next(
                e["n_steps"] for e in payload["episodes"][oracle] if e["world"] == world
            )
            for n, score, base_score, chosen, base in zip(
                d["n_options"], d["score"], d["base_score"], d["chosen"], d["base"]
            ):
                if n > 1:
                    assert score >= base_score
                else:
                    assert chosen == base and score is None
        assert payload["oracles"][oracle]["min_margin_over_base"] >= 0.0
    # The w-oracle's executed candidate is always one that some grid w selects.
    for d in payload["decisions"]["w_oracle"].values():
        assert all(len(ws) >= 1 for ws in d["w_selecting_chosen"])


@pytest.mark.slow
def test_quick_best_fixed_w_per_world(quick):
    payload, rows = quick
    names = [headroom.w_name(w) for w in headroom.W_GRID]
    for row in rows:
        fixed = np.array([float(row[n]) for n in names])
        best = float(row["oracle_fixed_w"])
        assert np.all(best >= fixed - 1e-6) and best == pytest.approx(fixed.max(), abs=1e-6)
        assert float(row[headroom.w_name(float(row["best_w"]))]) == pytest.approx(best, abs=1e-6)
    means = {n: np.mean(payload["per_world"][n]) for n in names}
    assert payload["per_world"]["best_single_w"] == payload["per_world"][max(means, key=means.get)]
