"""The decision-level environment: random rollouts and their invariants, oracles (jit, vmap and one
compile per shape: the environment contract, tests/test_env_contract.py)."""

from __future__ import annotations

from collections import deque

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import ndimage

from jaxplore.config import EnvConfig, FrontierConfig, SensorConfig, WorldConfig
from jaxplore.sim import grid, metrics, planning
from jaxplore.sim.env import ExplorationEnv, filter_costs, select
from jaxplore.sim.frontiers import Candidates
from jaxplore.sim.worlds import World, explorable_mask
from reference_body import clearance, valid_centres
from tiny_configs import SMALL


@pytest.fixture(scope="module")
def env():
    return ExplorationEnv(SMALL)


@pytest.fixture(scope="module")
def reset_fn(env):
    return jax.jit(env.reset)


@pytest.fixture(scope="module")
def step_fn(env):
    return jax.jit(env.step)


def random_valid(state, rng) -> int:
    valid = np.flatnonzero(np.asarray(state.candidates.valid))
    return int(rng.choice(valid)) if valid.size else 0


def reachable_frontier_numpy(
    belief: np.ndarray, robot_rc, inflation_cells: float, visited: np.ndarray
) -> bool:
    """Independent check: BFS over known-free cells outside inflated obstacles reaches a frontier.

    Frontier cells near a place the robot stopped at (``visited``) are unobservable by definition.
    """
    free = belief == grid.FREE
    passable = valid_centres(np.pad(belief == grid.OCCUPIED, 8), inflation_cells)[8:-8, 8:-8] & free
    # The robot's own cell stays passable; the free cells under its body too if it stands where no
    # valid centre is (never in the simulator).
    if not passable[robot_rc]:
        passable[robot_rc] = free[robot_rc]
    # The default 4-neighbourhood frontier rule (FrontierConfig.neighbourhood).
    frontier = (
        free
        & ndimage.binary_dilation(belief == grid.UNKNOWN, structure=ndimage.generate_binary_structure(2, 1))
        & ~visited
    )
    h, w = belief.shape
    seen = np.zeros_like(passable)
    if not passable[robot_rc]:
        return False
    queue = deque([robot_rc])
    seen[robot_rc] = True
    while queue:
        rr, cc = queue.popleft()
        if frontier[rr, cc]:
            return True
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                nr, nc = rr + dr, cc + dc
                if (dr or dc) and 0 <= nr < h and 0 <= nc < w and passable[nr, nc] and not seen[nr, nc]:
                    if dr and dc and not (passable[rr + dr, cc] and passable[rr, cc + dc]):
                        continue
                    seen[nr, nc] = True
                    queue.append((nr, nc))
    return False


def rollout(reset_fn, step_fn, key, rng, max_steps=40):
    state = reset_fn(key)
    states, infos = [state], []
    for _ in range(max_steps):
        if bool(state.done):
            break
        state, info = step_fn(state, jnp.int32(random_valid(state, rng)))
        states.append(state)
        infos.append(info)
    return states, infos


@pytest.fixture(scope="module")
def episodes(reset_fn, step_fn):
    rng = np.random.default_rng(0)
    return [rollout(reset_fn, step_fn, jax.random.PRNGKey(seed), rng) for seed in range(2)]


def test_reset_state_shapes(env, reset_fn):
    state = reset_fn(jax.random.PRNGKey(1))
    assert state.belief.shape == SMALL.shape and state.belief.dtype == jnp.int8
    assert state.field.shape == SMALL.shape
    assert state.candidates.rc.shape == (SMALL.frontier.k_max, 2)
    assert state.pose.shape == (3,)
    assert int(state.step_count) == 0 and float(state.travelled_m) == 0.0
    assert 0.0 < float(state.coverage) < 1.0
    assert bool(jnp.any(state.candidates.valid))


def test_random_rollout_invariants(episodes):
    for states, infos in episodes:
        assert bool(states[-1].done), "every episode ends within i_max"
        assert len(infos) <= SMALL.i_max
        occupied = np.asarray(states[0].world.occupied)
        previous_cov = -1.0
        for state in states:
            rc = np.asarray(grid.world_to_cell(state.pose[:2], SMALL.resolution_m))
            assert not occupied[rc[0], rc[1]], "robot stands in an obstacle"
            belief = np.asarray(state.belief)
            assert belief[rc[0], rc[1]] == grid.FREE, "robot stands on a cell not known free"
            assert not np.any((belief == grid.FREE) & occupied), "a truly occupied cell was marked free"
            assert set(np.unique(belief)) <= {grid.UNKNOWN, grid.FREE, grid.OCCUPIED}
            cov = float(state.coverage)
            assert cov >= previous_cov - 1e-7, "coverage decreased"
            previous_cov = cov


def test_step_bookkeeping_and_reward(episodes):
    for states, infos in episodes:
        gains = np.array([float(i.gain) for i in infos])
        distances = np.array([float(i.distance) for i in infos])
        np.testing.assert_allclose(float(states[-1].travelled_m), distances.sum(), rtol=1e-5)
        # Gain of each step = change in known cells.
        for before, after, info in zip(states[:-1], states[1:], infos):
            known = lambda s: int(np.sum(np.asarray(s.belief) != grid.UNKNOWN))
            assert known(after) - known(before) == int(info.gain)
        rewards = np.array([float(i.reward) for i in infos])
        assert np.all(rewards[:-1] == 0.0)
        expected = float(metrics.episode_reward(gains, distances, SMALL.horizon_m))
        np.testing.assert_allclose(rewards[-1], expected, rtol=1e-4, atol=1e-6)
        np.testing.assert_allclose(
            float(infos[-1].objective), float(metrics.objective(gains, distances, SMALL.horizon_m)), rtol=1e-4
        )


def test_never_falsely_done(env, episodes):
    for states, _ in episodes:
        last = states[-1]
        if int(last.step_count) >= SMALL.i_max or float(last.coverage) >= SMALL.coverage_done:
            continue
        rc = tuple(np.asarray(grid.world_to_cell(last.pose[:2], SMALL.resolution_m)))
        assert not reachable_frontier_numpy(
            np.asarray(last.belief), rc, env.planning_inflation_cells, np.asarray(last.visited)
        )
    # And while not done, a frontier is reachable.
    for states, _ in episodes:
        for state in states[:-1]:
            rc = tuple(np.asarray(grid.world_to_cell(state.pose[:2], SMALL.resolution_m)))
            assert reachable_frontier_numpy(
                np.asarray(state.belief), rc, env.planning_inflation_cells, np.asarray(state.visited)
            )


def test_drive_reaches_goal_and_distance_matches_field(env, reset_fn, step_fn):
    state = reset_fn(jax.random.PRNGKey(5))
    slot = int(
        np.argmin(np.where(np.asarray(state.candidates.valid), np.asarray(state.candidates.distance), np.inf))
    )
    goal_rc = np.asarray(state.candidates.rc[slot])
    expected_m = float(state.candidates.distance[slot])
    new, info = step_fn(state, jnp.int32(slot))
    np.testing.assert_array_equal(np.asarray(grid.world_to_cell(new.pose[:2], SMALL.resolution_m)), goal_rc)
    # The path starts at the exact pose rather than the cell centre: within one cell of the field's length.
    assert abs(float(info.distance) - expected_m) <= SMALL.resolution_m * 1.5


def test_visited_marks_every_stop(episodes):
    for states, _ in episodes:
        for state in states:
            rc = np.asarray(grid.world_to_cell(state.pose[:2], SMALL.resolution_m))
            assert bool(state.visited[rc[0], rc[1]])
        assert np.all(np.asarray(states[-1].visited) >= np.asarray(states[0].visited))


def test_heading_follows_the_path(episodes):
    # Each arrival faces along the last segment driven: the heading changes along a rollout.
    for states, infos in episodes:
        moved = [i for i in infos if float(i.distance) > 0.5]
        if len(moved) >= 2:
            assert len({round(float(i.pose[2]), 3) for i in moved}) > 1


def test_step_on_finished_episode_is_noop(reset_fn, step_fn, episodes):
    last = episodes[0][0][-1]
    again, info = step_fn(last, jnp.int32(0))
    chex.assert_trees_all_equal(again, last)
    assert float(info.distance) == 0.0 and float(info.gain) == 0.0 and float(info.reward) == 0.0


def test_invalid_action(env, reset_fn, step_fn):
    state = reset_fn(jax.random.PRNGKey(2))
    valid = np.asarray(state.candidates.valid)
    with pytest.raises(ValueError, match="out of range"):
        env.check_action(state, SMALL.frontier.k_max)
    if not valid.all():
        bad = int(np.flatnonzero(~valid)[0])
        with pytest.raises(ValueError, match="not a valid candidate"):
            env.check_action(state, bad)
    # Inside jit an invalid index drives to the nearest valid candidate instead.
    _, info = step_fn(state, jnp.int32(99))
    nearest = int(np.argmin(np.where(valid, np.asarray(state.candidates.distance), np.inf)))
    assert int(info.chosen) == nearest


def test_state_from_another_config_is_rejected(reset_fn):
    state = reset_fn(jax.random.PRNGKey(0))
    other = ExplorationEnv(SMALL.replace(size_m=8.0))
    with pytest.raises(ValueError, match="another config"):
        other.step(state, jnp.int32(0))


def test_fixed_map_corridor_explored_fully():
    """A hand-built world: one straight corridor; the robot must walk it and see it all."""
    cfg = SMALL.replace(i_max=30)
    h = cfg.grid_cells
    occupied = np.ones((h, h), bool)
    occupied[18:23, 2:38] = False  # a 1.25 m wide, 9 m long corridor
    start = jnp.array([0.8, 5.1, 0.0], jnp.float32)
    world = World(
        occupied=jnp.asarray(occupied),
        start=start,
        explorable=explorable_mask(jnp.asarray(occupied), start, cfg.resolution_m, cfg.robot_radius_m),
    )
    env = ExplorationEnv(cfg, world_fn=lambda key: world)
    reset, step = jax.jit(env.reset), jax.jit(env.step)
    state = reset(jax.random.PRNGKey(0))
    steps, max_x = 0, 0.0
    while not bool(state.done):
        state, _ = step(state, env.select(state, jnp.float32(1.0)))
        steps += 1
        max_x = max(max_x, float(state.pose[0]))
        assert steps <= cfg.i_max
    assert float(state.coverage) >= cfg.coverage_done - 1e-6 or not bool(state.frontier_left)
    assert float(state.coverage) > 0.97
    assert max_x > 6.5  # it drove down the corridor


def test_robot_stops_before_an_obstacle_it_had_not_seen():
    """A path planned along an unknown cell that is truly a box: the robot stops before its body
    would touch the box, on the last path cell clear of it, and the box is then known."""
    cfg = EnvConfig(
        size_m=6.0,
        resolution_m=0.1,
        i_max=5,
        max_scans_per_step=16,
        sensor=SensorConfig.lidar_360(n_beams=64, range_max_m=3.0),
        frontier=FrontierConfig(k_max=4),
    )
    h = cfg.grid_cells
    occupied = np.zeros((h, h), bool)
    occupied[[0, -1], :] = occupied[:, [0, -1]] = True
    occupied[31, 40] = True  # the box, beside the path
    start = jnp.array([1.05, 3.05, 0.0], jnp.float32)  # cell (30, 10)
    world = World(
        occupied=jnp.asarray(occupied),
        start=start,
        explorable=explorable_mask(jnp.asarray(occupied), start, cfg.resolution_m, cfg.robot_radius_m),
    )
    env = ExplorationEnv(cfg, world_fn=lambda key: world)
    state = jax.jit(env.reset)(jax.random.PRNGKey(0))
    state = state.replace(
        belief=state.belief.at[31, 40].set(grid.UNKNOWN)
    )  # not seen when the path was planned
    path = (
        jnp.zeros((env.max_path_cells, 2), jnp.int32)
        .at[:41]
        .set(jnp.stack([jnp.full(41, 30), jnp.arange(10, 51)], -1))
    )
    drive = jax.jit(env._drive)
    belief, pose, _, distance = drive(state, path, jnp.int32(41), jnp.bool_(True), jax.random.PRNGKey(1))
    # Radius 1.8 cells: from (30, 38) the box's square is hypot(0.5, 1.5) = 1.58 cells away (the body
    # touches it), from (30, 37) hypot(0.5, 2.5) = 2.55: stop on (30, 37).
    np.testing.assert_array_equal(np.asarray(grid.world_to_cell(pose[:2], cfg.resolution_m)), [30, 37])
    np.testing.assert_allclose(float(distance), 2.7, atol=1e-4)
    assert int(belief[31, 40]) == grid.OCCUPIED
    # A known obstacle is the planner's business (the footprint rule lets a robot leave a wall).
    known = state.replace(belief=state.belief.at[31, 40].set(grid.OCCUPIED))
    _, _, _, distance = drive(known, path, jnp.int32(41), jnp.bool_(True), jax.random.PRNGKey(1))
    np.testing.assert_allclose(float(distance), 4.0, atol=1e-4)
    # Without the box the same path is driven to its end (the 4 m drive limit is not reached).
    free_world = world.replace(occupied=world.occupied.at[31, 40].set(False))
    state = state.replace(world=free_world)
    _, _, _, distance = drive(state, path, jnp.int32(41), jnp.bool_(True), jax.random.PRNGKey(1))
    np.testing.assert_allclose(float(distance), 4.0, atol=1e-4)


@pytest.mark.parametrize("resolution", [0.1, 0.2])
def test_robot_body_never_overlaps_a_true_obstacle(resolution):
    """In cluttered worlds with random choices: at every stop, and at every point of every path it
    drove, the body's exact clearance to every truly occupied cell exceeds the robot radius (each
    cell counted as its square), and it stops on a valid centre of its belief."""
    cfg = SMALL.replace(
        resolution_m=resolution,
        size_m=8.0,
        i_max=12,
        world=WorldConfig(room_min_m=2.5, max_splits=3, clutter_density=0.08),
    )
    env = ExplorationEnv(cfg)
    reset, step = jax.jit(env.reset), jax.jit(env.step)
    radius = cfg.robot_radius_m / resolution
    rng = np.random.default_rng(0)
    stops = 0
    path_of = jax.jit(
        lambda s, i: planning.extract_path(
            s.field, env.passable(s.belief, s.pose), s.candidates.rc[i], env.max_path_cells
        )
    )
    for seed in range(2):
        states, infos = rollout(reset, step, jax.random.PRNGKey(seed), rng, max_steps=cfg.i_max)
        occupied = np.asarray(states[0].world.occupied)
        for before, state, info in zip(states[:-1], states[1:], infos):
            # The driven path: the straight segments from the pose before through the centres of
            # the planned path's cells (as ``_drive`` follows them), up to the distance driven.
            path, n = (np.asarray(x) for x in path_of(before, info.chosen))
            pts = np.concatenate([np.asarray(before.pose[1::-1])[None] / resolution, path[1:n] + 0.5])
            arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
            s_cells = np.linspace(0.0, float(info.distance) / resolution, 400)
            driven = np.stack([np.interp(s_cells, arc, pts[:, 0]), np.interp(s_cells, arc, pts[:, 1])], -1)
            np.testing.assert_allclose(driven[-1], np.asarray(state.pose[1::-1]) / resolution, atol=1e-3)
            assert clearance(occupied, driven).min() > radius, f"seed {seed}: the body hit an obstacle"
            r, c = np.asarray(grid.world_to_cell(state.pose[:2], cfg.resolution_m))
            # It stands on a valid centre of its own belief: the escape rule of ``env.passable`` is
            # never needed in the simulator.
            assert bool(np.asarray(planning.passable(state.belief, env.planning_inflation_cells))[r, c])
            stops += 1
    assert stops >= 6


@pytest.mark.parametrize(
    "start, fill, message",
    [
        ((5.0, 5.0, 0.0), True, "no free space"),
        ((0.1, 0.1, 0.0), False, "inside an obstacle"),
        ((50.0, 5.0, 0.0), False, "outside"),
        ((float("nan"), 5.0, 0.0), False, "finite"),
    ],
)
def test_bad_worlds_are_rejected(env, start, fill, message):
    h = SMALL.grid_cells
    occupied = (
        np.ones((h, h), bool) if fill else np.pad(np.zeros((h - 2, h - 2), bool), 1, constant_values=True)
    )
    world = World(
        occupied=jnp.asarray(occupied),
        start=jnp.asarray(start, jnp.float32),
        explorable=jnp.asarray(~occupied),
    )
    with pytest.raises(ValueError, match=message):
        env.reset(jax.random.PRNGKey(0), world)


def test_filter_layer_by_hand():
    cands = Candidates(
        rc=jnp.zeros((4, 2), jnp.int32),
        valid=jnp.array([True, True, True, False]),
        size=jnp.ones(4, jnp.int32),
        gain=jnp.array([10.0, 40.0, 20.0, 1000.0]),
        distance=jnp.array([2.0, 8.0, 4.0, 0.1]),
    )
    # d_norm = [.25, 1, .5], g_norm = [.25, 1, .5]
    # w=1: nearest -> 0; w=0: most gain -> 1; w=0.5: costs [.5, .5, .5] tie -> lowest slot 0.
    assert int(select(cands, jnp.float32(1.0))) == 0
    assert int(select(cands, jnp.float32(0.0))) == 1
    costs = np.asarray(filter_costs(cands, jnp.float32(0.25)))
    np.testing.assert_allclose(costs[:3], [0.25 * 0.25 + 0.75 * 0.75, 0.25, 0.25 * 0.5 + 0.75 * 0.5])
    assert np.isinf(costs[3])
    assert int(select(cands, jnp.float32(0.25))) == 1
