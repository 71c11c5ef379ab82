"""The robot-side Explorer: map reduction, goals, done, blacklist, repeat fallback, bad input, replay."""

from __future__ import annotations

import json
import logging
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import ndimage

from jaxplore import scorer
from jaxplore.bridge import Pose2D
from jaxplore.bridge import explorer as explorer_module
from jaxplore.bridge.explorer import (
    CORE_CACHE_SIZE,
    CoreCache,
    Explorer,
    ExplorerConfig,
    reduce_to_planning_grid,
)
from jaxplore.sim import grid
from jaxplore.sim.env import ExplorationEnv
from jaxplore.training.checkpoint import load_policy
from tiny_policies import SCORER_TRAIN, write_scorer_file

RES = 0.05


def reduce_reference(occ: np.ndarray, f: int) -> np.ndarray:
    h, w = occ.shape
    out = np.full(((h + f - 1) // f, (w + f - 1) // f), grid.UNKNOWN, np.int8)
    for r in range(out.shape[0]):
        for c in range(out.shape[1]):
            block = np.full((f, f), grid.UNKNOWN)
            part = occ[r * f : (r + 1) * f, c * f : (c + 1) * f]
            block[: part.shape[0], : part.shape[1]] = part
            if (block >= 50).any():
                out[r, c] = grid.OCCUPIED
            elif ((block >= 0) & (block < 50)).all():
                out[r, c] = grid.FREE
    return out


@pytest.mark.parametrize("factor", [1, 2, 3])
def test_reduce_to_planning_grid_matches_reference(factor):
    rng = np.random.default_rng(factor)
    occ = rng.choice(np.array([-1, 0, 0, 0, 30, 70, 100], np.int8), size=(23, 17))
    np.testing.assert_array_equal(reduce_to_planning_grid(occ, factor), reduce_reference(occ, factor))


@pytest.mark.parametrize("factor", [1, 4])
def test_reduce_to_planning_grid_other_dtypes(factor):
    # Values outside int8's codes keep their class: below 0 and NaN unknown, 50 and above occupied.
    rng = np.random.default_rng(7)
    values = np.array([-5, -1, -0.5, 0, 10, 49.5, 50, 99, 120, 300, np.nan])
    wide = rng.choice(values, size=(21, 19))
    as_codes = np.where(~(wide >= 0), -1, np.where(wide >= 50, 100, 0)).astype(np.int8)
    expected = reduce_reference(as_codes, factor)
    np.testing.assert_array_equal(reduce_to_planning_grid(wide, factor), expected)
    ints = rng.choice(np.array([-7, -1, 0, 49, 50, 200], np.int64), size=(21, 19))
    as_codes = np.where(ints < 0, -1, np.where(ints >= 50, 100, 0)).astype(np.int8)
    np.testing.assert_array_equal(reduce_to_planning_grid(ints, factor), reduce_reference(as_codes, factor))


def room_map(open_side: bool) -> np.ndarray:
    """A 5.4 x 4 m known room at 0.05 m; with ``open_side`` its east wall has a 1 m gap to unknown."""
    occ = np.full((100, 120), grid.UNKNOWN, np.int8)
    occ[10:90, 10:118] = grid.OCCUPIED
    occ[12:88, 12:116] = grid.FREE
    if open_side:
        occ[40:60, 116:118] = grid.FREE  # the gap; beyond it (cols >= 118) is unknown
    return occ


@pytest.fixture(scope="module")
def explorer_cfg():
    return ExplorerConfig(technique="cost", bucket_cells=64, k_max=4)


def test_goal_at_the_only_frontier(explorer_cfg):
    ex = Explorer(explorer_cfg)
    d = ex.decide(room_map(True), RES, (0.0, 0.0, 0.0), Pose2D(2.0, 2.5, 0.0))
    assert not d.done and d.goal is not None
    # The frontier is the gap at x = 5.8-5.9 m, y = 2.0-3.0 m.
    assert 5.4 <= d.goal.x <= 6.0 and 1.9 <= d.goal.y <= 3.1
    assert len(d.candidates_xy) >= 1 and np.all(np.isfinite(d.distance_m))
    assert d.decision_time_s > 0 and d.planning_shape == (64, 64)
    assert set(d.stage_s) == {"map", "core", "choose", "other"} and min(d.stage_s.values()) >= 0
    assert sum(d.stage_s.values()) == pytest.approx(d.decision_time_s, rel=1e-6)
    # The path distance is at least the straight line.
    assert d.distance_m[d.chosen] >= np.hypot(d.goal.x - 2.0, d.goal.y - 2.5) - 0.2


def test_done_only_without_reachable_frontier(explorer_cfg):
    ex = Explorer(explorer_cfg)
    d = ex.decide(room_map(False), RES, (0.0, 0.0, 0.0), Pose2D(2.0, 2.5, 0.0))
    assert d.done and d.goal is None and "no reachable frontier" in d.reason


def test_origin_offsets_the_goal(explorer_cfg):
    ex = Explorer(explorer_cfg)
    d = ex.decide(room_map(True), RES, (-10.0, 5.0, 0.0), Pose2D(-8.0, 7.5, 0.0))
    assert -4.6 <= d.goal.x <= -4.0 and 6.9 <= d.goal.y <= 8.1


def two_frontier_map() -> np.ndarray:
    occ = room_map(True)
    occ[88:90, 30:50] = grid.FREE  # a second gap in the north wall, at x = 1.5-2.5 m
    return occ


def test_blacklist_and_repeat_fallback(explorer_cfg):
    ex = Explorer(explorer_cfg)
    occ = two_frontier_map()
    pose = Pose2D(2.0, 3.6, 0.0)  # near the north gap
    first = ex.decide(occ, RES, (0, 0, 0), pose)
    assert first.goal.y > 4.0  # nearest: the north gap
    # The same map again: the goal repeats without progress -> the other frontier.
    second = ex.decide(occ, RES, (0, 0, 0), pose)
    assert "fallback" in second.reason and second.goal.x > 5.4
    # Reporting the north goal as unreachable keeps it out afterwards.
    ex.reset()
    ex.report_failure(first.goal)
    third = ex.decide(occ, RES, (0, 0, 0), pose)
    assert third.goal.x > 5.4


def test_core_is_the_decision_state_of_the_map(explorer_cfg):
    # The core is the simulator's ExplorationEnv.decision_state on the padded planning grid, with
    # no World: its frontier is the 4-neighbourhood rule on that grid (scipy reference), its
    # targets are reachable, and "done" is decided on them.
    ex = Explorer(explorer_cfg)
    square, offset, pose = ex._planning_grid(room_map(True), RES, (0.0, 0.0, 0.0), Pose2D(2.0, 2.5, 0.0))
    core = explorer_module._core(explorer_cfg.env_config(square.shape[0]))
    local = jnp.array([pose.x - offset[0], pose.y - offset[1], pose.theta], jnp.float32)
    state = core(jnp.asarray(square), local, jax.random.PRNGKey(0), jnp.int32(3))
    unknown_beside = ndimage.binary_dilation(square == grid.UNKNOWN, ndimage.generate_binary_structure(2, 1))
    np.testing.assert_array_equal(np.asarray(state.frontier), (square == grid.FREE) & unknown_beside)
    targets, field = np.asarray(state.targets), np.asarray(state.field)
    assert targets.any() and bool(state.frontier_left) and np.all(np.isfinite(field[targets]))
    rc = np.asarray(state.candidates.rc)[np.asarray(state.candidates.valid)]
    assert len(rc) >= 1 and np.all(np.isfinite(field[rc[:, 0], rc[:, 1]]))
    assert int(state.step_count) == 3 and bool(state.passable[int(local[1] / 0.2), int(local[0] / 0.2)])


def test_compiled_cores_are_a_bounded_lru(monkeypatch):
    cfgs = [ExplorerConfig(technique="cost", k_max=k).env_config(16) for k in (2, 3, 4)]
    cache = CoreCache(maxsize=2)
    first = cache.get(cfgs[0])
    cache.get(cfgs[1])
    assert cache.get(cfgs[0]) is first  # a hit: the very jitted core, with its compiled program
    cache.get(cfgs[2])  # a miss beyond maxsize drops the least recently used, cfgs[1]
    assert len(cache) == 2 and cfgs[0] in cache and cfgs[2] in cache and cfgs[1] not in cache
    assert cache.get(cfgs[0]) is first
    with pytest.raises(ValueError, match="maxsize"):
        CoreCache(0)
    # The explorers' shared cache keeps CORE_CACHE_SIZE cores however many grid sizes it meets.
    monkeypatch.setattr(explorer_module, "_CORES", CoreCache(CORE_CACHE_SIZE))
    sides = [16 * (i + 1) for i in range(CORE_CACHE_SIZE + 3)]
    for side in sides:
        explorer_module._core(cfgs[0].replace(size_m=side * 0.2))
    assert len(explorer_module._CORES) == CORE_CACHE_SIZE
    assert cfgs[0].replace(size_m=sides[-1] * 0.2) in explorer_module._CORES
    assert cfgs[0].replace(size_m=sides[0] * 0.2) not in explorer_module._CORES


def test_a_decision_on_a_known_grid_size_compiles_nothing(explorer_cfg, caplog):
    ex = Explorer(explorer_cfg)
    ex.decide(room_map(True), RES, (0.0, 0.0, 0.0), Pose2D(2.0, 2.5, 0.0))
    core = explorer_module._core(explorer_cfg.env_config(64))
    caplog.clear()
    with jax.log_compiles(), caplog.at_level(logging.WARNING):
        # Another map of the same 64-cell planning grid, another pose: the cached core runs as is.
        d = ex.decide(two_frontier_map(), RES, (0.0, 0.0, 0.0), Pose2D(2.0, 3.6, 0.0))
    assert not d.done and d.planning_shape == (64, 64)
    compiles = [r.getMessage() for r in caplog.records if r.name.startswith("jax")]
    assert compiles == []
    assert explorer_module._core(explorer_cfg.env_config(64)) is core


@pytest.mark.parametrize("planning_m, cells_for_0_8_m2", [(0.2, 20), (0.1, 80)])
def test_progress_is_an_area_at_any_planning_resolution(planning_m, cells_for_0_8_m2):
    # min_progress_m2 = 0.8 m^2 is 20 planning cells of 0.2 m and 80 of 0.1 m: a repeated goal
    # counts as "no progress" below that area gained, whatever the cell size.
    ex = Explorer(ExplorerConfig(technique="cost", planning_resolution_m=planning_m))
    ex._last_goal, ex._known_at_last_goal = (1.0, 1.0), 1000
    assert ex._is_repeat((1.1, 1.0), 1000 + cells_for_0_8_m2 - 1)
    assert not ex._is_repeat((1.1, 1.0), 1000 + cells_for_0_8_m2)
    assert not ex._is_repeat((2.0, 1.0), 1000)  # not near the last goal: no repeat at all


def test_config_lengths_are_checked():
    with pytest.raises(ValueError, match="min_progress_m2"):
        ExplorerConfig(min_progress_m2=-1.0)
    # The learned policy's 1 m observation regions need a planning cell that divides 1 m.
    with pytest.raises(ValueError, match="region_m .* 0.3"):
        ExplorerConfig(planning_resolution_m=0.3)
    assert ExplorerConfig(technique="cost", planning_resolution_m=0.3).env_config(64).resolution_m == 0.3
    assert ExplorerConfig().env_config(64).observation.cells_per_region(0.2) == 5


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(pose=Pose2D(float("nan"), 1.0, 0.0)), "not finite"),
        (dict(pose=Pose2D(50.0, 1.0, 0.0)), "outside the map"),
        (dict(origin=(0.0, 0.0, 0.5)), "yaw must be 0"),
        (dict(resolution=0.03), "whole multiple"),
        (dict(resolution=0.0), "resolution"),
        (dict(occupancy=np.zeros((0, 0), np.int8)), "non-empty"),
    ],
)
def test_bad_input_is_named(explorer_cfg, kwargs, message):
    ex = Explorer(explorer_cfg)
    args = dict(occupancy=room_map(True), resolution=RES, origin=(0.0, 0.0, 0.0), pose=Pose2D(2.0, 2.5, 0.0))
    args.update(kwargs)
    with pytest.raises(ValueError, match=message):
        ex.decide(args["occupancy"], args["resolution"], args["origin"], args["pose"])


def test_unknown_technique():
    with pytest.raises(
        ValueError, match="unknown technique 'astar'; choose from: learned, learned_scorer, cost"
    ):
        Explorer(technique="astar")


@pytest.mark.parametrize(
    "technique, weight", [("hybrid_25_75", 0.25), ("utility", 0.0), ("explore_lite", None)]
)
def test_decision_reports_the_registered_weight(technique, weight):
    # The weight a decision reports is the registry's (baselines.TECHNIQUES), and its costs are the
    # filter layer's at that weight, whose minimum the technique chose; a rule without one reports NaN.
    occ = two_frontier_map()
    occ[12:50, 60:62] = grid.OCCUPIED  # a wall inside the room: the two frontiers' distances differ more
    ex = Explorer(ExplorerConfig(technique=technique, bucket_cells=64, k_max=4))
    d = ex.decide(occ, RES, (0, 0, 0), Pose2D(4.0, 3.6, 1.0))
    assert d.reason == technique and len(d.cost) >= 2
    assert math.isnan(d.chosen_prob) and math.isnan(d.entropy)  # no distribution over candidates
    if weight is None:
        assert math.isnan(d.w) and np.all(np.isnan(d.cost))
        return
    assert d.w == weight
    d_norm, g_norm = d.distance_m / d.distance_m.max(), d.gain / d.gain.max()
    np.testing.assert_allclose(d.cost, weight * d_norm + (1 - weight) * (1 - g_norm), rtol=1e-5, atol=1e-6)
    assert d.chosen == int(np.argmin(d.cost))


def test_replay_real_hokuyo_log(data_dir, tmp_path):
    from jaxplore.bridge.replay import replay

    result = replay(
        data_dir / "lidar" / "mines-exp1.dat", tmp_path, decide_every=40, technique="cost", max_scans=160
    )
    assert result.scans == 160 and result.decisions == result.integrated // 40 >= 3
    for path in result.paths.values():
        assert path.exists() and path.stat().st_size > 0
    summary = json.loads(result.paths["json"].read_text())
    assert summary["decisions"] == result.decisions and summary["latency_s"]["median"] > 0
    from jaxplore.sim.worlds.maps import read_map

    back = read_map(result.paths["yaml"])
    assert back.occupied.shape[0] > 10


def test_ros2_node_is_optional_and_converts_messages():
    from types import SimpleNamespace as NS

    from jaxplore.bridge import ros2_node

    try:
        import rclpy  # noqa: F401
    except ImportError:
        with pytest.raises(ImportError, match="source a ROS 2 installation"):
            ros2_node.require_rclpy()
    header = NS(stamp=NS(sec=12, nanosec=500_000_000), frame_id="laser")
    msg = NS(
        header=header,
        angle_min=-1.0,
        angle_max=1.0,
        angle_increment=0.5,
        time_increment=0.0,
        scan_time=0.1,
        range_min=0.02,
        range_max=5.6,
        ranges=[1.0, float("inf"), 0.0, 2.0, 3.0],
        intensities=[],
    )
    scan = ros2_node.scan_from_msg(msg).validate()
    assert scan.num_beams == 5 and scan.stamp == pytest.approx(12.5) and scan.frame_id == "laser"
    yaw = 0.7
    odom = NS(
        pose=NS(
            pose=NS(
                position=NS(x=1.0, y=-2.0, z=0.0),
                orientation=NS(x=0.0, y=0.0, z=np.sin(yaw / 2), w=np.cos(yaw / 2)),
            )
        )
    )
    pose = ros2_node.pose_from_odometry(odom)
    assert (pose.x, pose.y) == (1.0, -2.0) and pose.theta == pytest.approx(yaw)


@pytest.fixture(scope="module")
def scorer_file(tmp_path_factory):
    """A tiny untrained scorer's policy file, its actor scaled up so its logits differ visibly."""
    return write_scorer_file(tmp_path_factory.mktemp("scorer") / "scorer.msgpack", actor_scale=100.0)


def _learned_config(technique: str, policy_path=None) -> ExplorerConfig:
    return ExplorerConfig(technique=technique, policy_path=policy_path, bucket_cells=64, k_max=4)


def _memory_decisions(cfg: ExplorerConfig):
    """``(fresh, later, again)``: one map and pose decided by a fresh explorer, by one that decided
    on an earlier map first, and by that one again after ``reset()``."""
    first_map, pose = two_frontier_map(), Pose2D(2.0, 3.0, 0.0)
    second_map = first_map.copy()
    second_map[40:60, 118:126] = grid.FREE  # the robot has seen a little past the east gap
    fresh = Explorer(cfg).decide(second_map, RES, (0.0, 0.0, 0.0), pose)
    ex = Explorer(cfg)
    ex.decide(first_map, RES, (0.0, 0.0, 0.0), Pose2D(4.0, 2.5, 0.0))
    later = ex.decide(second_map, RES, (0.0, 0.0, 0.0), pose)
    ex.reset()
    return fresh, later, ex.decide(second_map, RES, (0.0, 0.0, 0.0), pose)


@pytest.mark.parametrize("technique, reported", [("learned", "w"), ("learned_scorer", "chosen_prob")])
def test_learned_explorers_keep_their_memory_between_decisions(technique, reported, request):
    # The LSTM carries the exploration's history: the same map and pose after another decision
    # give the w-policy another w, and the scorer another probability, than the first decision of
    # a fresh explorer, with the very same candidates; reset() forgets it again. (Before the fix
    # every decision restarted the LSTM.)
    path = request.getfixturevalue("scorer_file") if technique == "learned_scorer" else None
    fresh, later, again = _memory_decisions(_learned_config(technique, path))
    np.testing.assert_allclose(later.candidates_xy, fresh.candidates_xy)
    np.testing.assert_allclose(again.candidates_xy, fresh.candidates_xy)
    assert len(fresh.candidates_xy) == 2
    assert abs(getattr(later, reported) - getattr(fresh, reported)) > 1e-4
    assert getattr(again, reported) == pytest.approx(getattr(fresh, reported), abs=1e-6)


def test_scorer_explorer_reports_the_scorers_own_choice(scorer_file):
    # A goal of the scorer on a map with two frontiers: its slot, probability and entropy are those
    # of the network itself on the explorer's decision state (independently: scorer.step on the
    # state's features, fresh LSTM), and it reports no w, hence no filter-layer cost.
    cfg = _learned_config("learned_scorer", str(scorer_file))
    occ, pose = two_frontier_map(), Pose2D(4.0, 3.0, 0.0)
    ex = Explorer(cfg)
    d = ex.decide(occ, RES, (0.0, 0.0, 0.0), pose)
    assert not d.done and d.reason == "learned scorer"
    assert math.isnan(d.w) and np.all(np.isnan(d.cost))
    square, offset, p = ex._planning_grid(occ, RES, (0.0, 0.0, 0.0), pose)
    local = jnp.array([p.x - offset[0], p.y - offset[1], p.theta], jnp.float32)
    key = jax.random.split(jax.random.PRNGKey(cfg.seed))[1]  # the explorer's first decision key
    state = explorer_module._core(cfg.env_config(64))(jnp.asarray(square), local, key, jnp.int32(0))
    valid = np.asarray(state.candidates.valid)
    xy = (np.asarray(state.candidates.rc)[:, ::-1] + 0.5) * cfg.planning_resolution_m + offset
    np.testing.assert_allclose(d.candidates_xy, xy[valid])
    _, params, _ = load_policy(scorer_file)
    env = ExplorationEnv(cfg.env_config(64))
    _, dist, _ = scorer.step(
        scorer.CandidateScorer(SCORER_TRAIN.scorer),
        params,
        scorer.initial_carry(SCORER_TRAIN.scorer, 1),
        env.observe(state)[None],
        jnp.array([True]),
        scorer.state_features(state, cfg.planning_resolution_m)[None],
        jnp.asarray(valid)[None],
    )
    probs = np.asarray(dist.probs()[0])[valid]
    assert len(probs) == 2 and d.chosen == int(np.argmax(probs))
    np.testing.assert_allclose([d.goal.x, d.goal.y], d.candidates_xy[d.chosen])
    assert d.chosen_prob == pytest.approx(probs.max(), abs=1e-6) and 0.5 <= d.chosen_prob < 1.0
    assert d.entropy == pytest.approx(-np.sum(probs * np.log(probs)), abs=1e-6)


def test_learned_explorer_without_its_policy_file_says_so(monkeypatch, tmp_path):
    # A learned technique's shipped file absent (here: an empty policy folder): the explorer is
    # refused when built, naming the file, not at its first decision; the rules need none.
    from jaxplore.study import learned

    monkeypatch.setattr(learned, "POLICY_DIR", tmp_path)
    for technique, name in [("learned", "default.msgpack"), ("learned_scorer", "scorer.msgpack")]:
        with pytest.raises(
            FileNotFoundError, match=f"no policy file at .*{name} for technique '{technique}'"
        ):
            Explorer(technique=technique)
    Explorer(technique="cost")  # built without any policy file
