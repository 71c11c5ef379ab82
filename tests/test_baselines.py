"""The classic techniques on hand-built states whose right answer is known."""

from __future__ import annotations

import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxplore.sim.env import EnvState, select
from jaxplore.sim.frontiers import Candidates
from jaxplore.sim.worlds import World
from jaxplore.study import baselines

RES = 0.1


def make_state(xy_m, valid=None, gain=None, distance=None, size=None, pose=(5.05, 5.05, 0.0)) -> EnvState:
    """A state whose candidates sit in the cells holding ``xy_m`` (robot on a cell centre, like them)."""
    xy = np.asarray(xy_m, np.float64)
    k = len(xy)
    rc = np.stack([np.floor(xy[:, 1] / RES), np.floor(xy[:, 0] / RES)], axis=-1).astype(np.int32)
    pose = jnp.asarray(pose, jnp.float32)
    default_d = np.linalg.norm(xy - np.asarray(pose[:2]), axis=-1)
    cands = Candidates(
        rc=jnp.asarray(rc),
        valid=jnp.asarray(np.ones(k, bool) if valid is None else valid),
        size=jnp.asarray(np.full(k, 10) if size is None else size, jnp.int32),
        gain=jnp.asarray(np.full(k, 100.0) if gain is None else gain, jnp.float32),
        distance=jnp.asarray(default_d if distance is None else distance, jnp.float32),
    )
    z = jnp.zeros((4, 4), bool)
    return EnvState(
        world=World(occupied=z, start=pose, explorable=z),
        belief=jnp.zeros((4, 4), jnp.int8),
        pose=pose,
        field=jnp.zeros((4, 4)),
        candidates=cands,
        visited=z,
        frontier_left=jnp.bool_(True),
        coverage=jnp.float32(0.5),
        step_count=jnp.int32(0),
        travelled_m=jnp.float32(0),
        total_gain=jnp.float32(0),
        weighted_gain=jnp.float32(0),
        done=jnp.bool_(False),
        key=jax.random.PRNGKey(0),
    )


def choose(name, state, seed=0):
    return int(jax.jit(baselines.get_technique(name, RES))(state, jax.random.PRNGKey(seed)))


def test_cost_picks_shortest_path_not_straight_line():
    # Slot 1 is nearer in a straight line but its path is longer (a wall in between).
    state = make_state([(8.0, 5.0), (6.0, 5.0), (5.0, 9.0)], distance=[3.0, 7.0, 4.0])
    assert choose("cost", state) == 0


def test_utility_picks_largest_gain_ignoring_invalid():
    state = make_state([(8, 5), (6, 5), (5, 9)], gain=[10, 50, 999], valid=[True, True, False])
    assert choose("utility", state) == 1


@pytest.mark.parametrize("name, expected", [("hybrid_75_25", 0), ("hybrid_50_50", 0), ("hybrid_25_75", 1)])
def test_hybrids_trade_distance_against_gain(name, expected):
    # d = [2, 10] -> d_norm [0.2, 1]; g = [40, 100] -> g_norm [0.4, 1].
    # cost(w) = w d_norm + (1 - w)(1 - g_norm): slot 0 = 0.2 w + 0.6 (1 - w), slot 1 = w.
    # w = 0.75: 0.30 vs 0.75; w = 0.5: 0.40 vs 0.50; w = 0.25: 0.50 vs 0.25.
    state = make_state([(7, 5), (15, 5)], distance=[2.0, 10.0], gain=[40.0, 100.0])
    assert choose(name, state) == expected


def test_policy_first_clockwise_from_heading():
    # Robot at (5, 5) facing +x (yaw 0). Candidates: left (+y, 90 deg CCW = 270 deg clockwise),
    # behind (180), right (-y, 90 deg clockwise), slightly left of ahead (10 deg CCW = 350 clockwise).
    state = make_state([(5, 8), (2, 5), (5, 2), (8, 5.5)])
    assert choose("policy", state) == 2  # the right-hand one comes first clockwise
    # Facing -y (yaw -90 deg): "behind" (-x) is now 90 deg clockwise, "right" (-y) is ahead at 0.
    state = make_state([(5, 8), (2, 5), (5, 2), (8, 5.5)], pose=(5.05, 5.05, -math.pi / 2))
    assert choose("policy", state) == 2
    state = make_state([(5, 8), (2, 5), (8, 5.5)], pose=(5.05, 5.05, -math.pi / 2))
    assert choose("policy", state) == 1


def test_policy_ignores_candidates_beyond_10_m_then_falls_back_to_random():
    # Robot at (5, 17) facing +x. Slot 0 is 90 deg clockwise but 13 m away; slot 1 is behind
    # (180 deg clockwise) 4 m away: the first clockwise *within 10 m* is slot 1.
    state = make_state([(5, 4), (1, 17)], pose=(5.05, 17.05, 0.0))
    assert choose("policy", state) == 1
    near = make_state([(5, 8), (1, 17)], pose=(5.05, 17.05, 0.0))  # slot 0 now 9 m away
    assert choose("policy", near) == 0
    far = make_state([(30, 5), (5, 30), (-20, 5)])
    picks = {choose("policy", far, seed) for seed in range(24)}
    assert picks <= {0, 1, 2} and len(picks) >= 2, "no candidate within 10 m: a random one"


def test_policy_exactly_ahead_comes_first():
    state = make_state([(5, 3), (9, 5)])
    assert choose("policy", state) == 1


def test_explore_lite_rule():
    # cost = 3 * straight-line distance - 1 * size * resolution.
    # slot 0: 3 * 2 - 0.1 * 10 = 5; slot 1: 3 * 3 - 0.1 * 50 = 4 -> slot 1.
    state = make_state([(7, 5), (5, 8)], size=[10, 50])
    assert choose("explore_lite", state) == 1
    state = make_state([(7, 5), (5, 8)], size=[10, 30])  # 5 vs 6 -> slot 0
    assert choose("explore_lite", state) == 0


def test_random_is_uniform_over_valid():
    state = make_state([(6, 5), (7, 5), (8, 5), (9, 5)], valid=[True, False, True, True])
    counts = np.bincount([choose("random", state, s) for s in range(90)], minlength=4)
    assert counts[1] == 0
    assert np.all(counts[[0, 2, 3]] > 15)


def test_ties_go_to_the_lowest_slot():
    state = make_state([(7, 5), (5, 7), (3, 5)], distance=[2.0, 2.0, 2.0], gain=[5.0, 5.0, 5.0])
    for name in ("cost", "utility", "hybrid_50_50"):
        assert choose(name, state) == 0


def test_every_technique_vmaps():
    states = jax.tree.map(lambda *x: jnp.stack(x), make_state([(7, 5), (5, 8)]), make_state([(5, 8), (7, 5)]))
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    for name in baselines.BASELINES:
        out = jax.vmap(baselines.get_technique(name, RES))(states, keys)
        assert out.shape == (2,) and out.dtype == jnp.int32


def test_unknown_technique_names_the_choices():
    with pytest.raises(ValueError, match="unknown technique 'nearest'.*hybrid_75_25"):
        baselines.get_technique("nearest", RES)


# ------------------------------------------------------------------------------------ registry


def test_registry_lists_every_technique_once_in_the_study_order():
    names = list(baselines.TECHNIQUES)
    assert names == [
        "learned",
        "learned_scorer",
        "cost",
        "utility",
        "hybrid_75_25",
        "hybrid_50_50",
        "hybrid_25_75",
        "policy",
        "explore_lite",
        "random",
    ]
    assert all(spec.name == name for name, spec in baselines.TECHNIQUES.items())
    assert baselines.POLICY_TECHNIQUES == tuple(names[:2])
    assert baselines.BASELINES == tuple(names[2:])
    assert baselines.PAPER_BASELINES == tuple(names[2:8])
    for spec in baselines.TECHNIQUES.values():
        assert spec.description and "\n" not in spec.description
    with pytest.raises(TypeError):
        baselines.TECHNIQUES["mine"] = baselines.TECHNIQUES["cost"]  # read-only


@pytest.mark.parametrize(
    "name, file, kind",
    [("learned", "default.msgpack", "weight"), ("learned_scorer", "scorer.msgpack", "scorer")],
)
def test_learned_techniques_are_registered_with_their_policy_files(name, file, kind):
    from jaxplore.study import learned

    spec = baselines.technique_spec(name)
    assert spec.needs_policy and spec.build is None and spec.weight is None
    assert (spec.policy_file, spec.policy_kind) == (file, kind)
    # The package's policies folder (jaxplore/policies), beside study/ where ``learned`` lives.
    assert learned.default_policy_path(name) == Path(learned.__file__).parents[1] / "policies" / file
    assert learned.default_policy_path(name).is_file()
    with pytest.raises(ValueError, match=f"'{name}' needs a policy file"):
        baselines.get_technique(name, RES)


def test_only_the_learned_techniques_have_policy_files():
    from jaxplore.study import learned

    assert learned.default_policy_path() == learned.default_policy_path("learned")
    for name in baselines.BASELINES:
        spec = baselines.TECHNIQUES[name]
        assert not spec.needs_policy and spec.policy_file is None and spec.policy_kind is None
        with pytest.raises(ValueError, match=f"technique '{name}' is built in and has no policy file"):
            learned.default_policy_path(name)
    with pytest.raises(
        ValueError, match="unknown technique 'a3c'; choose from: learned, learned_scorer, cost"
    ):
        baselines.technique_spec("a3c")
    # An entry is built in or backed by a policy file, never both nor neither.
    with pytest.raises(ValueError, match="exactly one of build and policy_file"):
        baselines.TechniqueSpec(
            "both", "", build=baselines.hybrid, policy_file="x.msgpack", policy_kind="weight"
        )
    with pytest.raises(ValueError, match="exactly one of build and policy_file"):
        baselines.TechniqueSpec("neither", "")
    with pytest.raises(ValueError, match="policy_kind goes with policy_file"):
        baselines.TechniqueSpec("kindless", "", policy_file="x.msgpack")


def test_registered_weights_are_the_filter_layer_weights_of_the_choices():
    # Each registered weight w picks what the filter layer picks at that w, on random states
    # (distinct distances and gains, so no ties); the hybrids are named after theirs.
    weighted = {n: s.weight for n, s in baselines.TECHNIQUES.items() if s.weight is not None}
    assert weighted == {
        "cost": 1.0,
        "utility": 0.0,
        "hybrid_75_25": 0.75,
        "hybrid_50_50": 0.5,
        "hybrid_25_75": 0.25,
    }
    for name, w in weighted.items():
        if name.startswith("hybrid"):
            assert baselines.hybrid_name(w) == name
    rng = np.random.default_rng(0)
    states = [
        make_state(
            rng.uniform(1, 9, (5, 2)),
            distance=rng.permutation(5) + 1.0,
            gain=(rng.permutation(5) + 1.0) * 20,
            valid=rng.uniform(size=5) < 0.8,
        )
        for _ in range(6)
    ]
    filter_layer = jax.jit(lambda s, w: select(s.candidates, w))
    for state in states:
        for name, w in weighted.items():
            assert choose(name, state) == int(filter_layer(state, jnp.float32(w))), (name, w)
