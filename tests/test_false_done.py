"""Issue 13: an episode ended "no reachable frontier" with frontiers in sight (69.8 % coverage).

Two mechanisms, each checked against the plain numpy reference ``reference_observability``
(reachable robot centres by BFS, lines of sight by supersampled rays):

1. Mapping: a beam that ends exactly on a grid corner (from a cell centre, every 45-degree beam of
   a 360-degree scanner passes through corners) has a vertical and a horizontal crossing at the
   same distance; the mapper picked the wrong one and marked the *free* cell beside the obstacle
   occupied. On the 64 m dungeon maps at 0.2 m that put false walls in 149 of 150 episodes; in the
   reported one the robot stood on such a cell, its own cell was impassable, the distance field
   infinite everywhere, and the episode ended.
2. The done rule under the body rule: a frontier cell beside an obstacle is no valid robot centre
   (the body would touch the obstacle), so it was "unreachable" and did not count, though a robot
   on the next cell sees the unknown cell beyond; 49 of 150 dungeon episodes run to the end
   stopped with such a wall face in sight.

A dead end narrower than the robot, seen only along its axis, is a known limit (xfail).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxplore import SensorConfig
from jaxplore.sim import lidar, mapping
from jaxplore.sim.grid import FREE, OCCUPIED, UNKNOWN, unknown_belief

RES = 0.2
RING = SensorConfig.lidar_360(n_beams=360, range_max_m=3.0)  # one beam a degree: exact 45-degree beams

_fused = jax.jit(mapping.scan_and_integrate, static_argnames=("sensor", "resolution"))
_scan = jax.jit(lidar.scan_unchecked, static_argnames=("sensor", "resolution"))
_integrate = jax.jit(mapping.integrate_scan_unchecked, static_argnames=("sensor", "resolution"))


def centre_pose(row: int, col: int, yaw: float = 0.0) -> jnp.ndarray:
    return jnp.array([(col + 0.5) * RES, (row + 0.5) * RES, yaw], jnp.float32)


def test_a_beam_through_a_wall_corner_marks_no_free_cell():
    """Hand-worked case of the report: robot at a cell centre, a wall starting one row below it.

    The -135 degree beam from (row 20, col 20) passes exactly through the corner shared by
    (20, 19), (19, 19), (19, 20) and the robot's cell; (19, 20) is wall, the others free. The
    mapper used to mark (20, 19) occupied.
    """
    occ = np.zeros((40, 40), bool)
    occ[19, 20:] = True
    belief, _, _ = _fused(jnp.asarray(occ), unknown_belief(occ.shape), centre_pose(20, 20), RING, RES)
    belief = np.asarray(belief)
    assert belief[20, 19] == FREE  # seen free by the beams beside the corner one
    assert belief[19, 20] == OCCUPIED  # the wall is still mapped, by the beams that end on its face
    assert not np.any((belief == OCCUPIED) & ~occ)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_truly_free_cell_is_never_marked_occupied(seed):
    """Noise-free scans from cell centres (where corner hits are common) in cell-aligned rooms."""
    rng = np.random.default_rng(seed)
    n = 48
    occ = np.zeros((n, n), bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    for _ in range(12):
        r, c = rng.integers(1, n - 6, 2)
        h, w = rng.integers(1, 6, 2)
        occ[r : r + h, c : c + w] = True
    free = np.argwhere(~occ)
    fused = unknown_belief(occ.shape)
    belief = unknown_belief(occ.shape)
    for k in range(6):
        row, col = free[rng.integers(len(free))]
        pose = centre_pose(int(row), int(col), float(rng.integers(-4, 4)) * math.pi / 4)
        fused, _, _ = _fused(jnp.asarray(occ), fused, pose, RING, RES)
        ranges = _scan(jnp.asarray(occ), pose, RING, RES)
        belief, _ = _integrate(belief, pose, ranges, RING, RES)
    fused, belief = np.asarray(fused), np.asarray(belief)
    np.testing.assert_array_equal(fused, belief)  # the fused path and the ranges path agree
    assert not np.any((fused == OCCUPIED) & ~occ), np.argwhere((fused == OCCUPIED) & ~occ)[:5].tolist()
    assert not np.any((fused == FREE) & occ)


# ---------------------------------------------------------------- the done rule on hand-made maps

from jaxplore.config import EnvConfig  # noqa: E402
from jaxplore.sim.env import ExplorationEnv  # noqa: E402
from jaxplore.sim.worlds import World  # noqa: E402
from jaxplore.study import baselines  # noqa: E402
from reference_observability import observable_frontier  # noqa: E402

SMALL_CELLS = 32
SMALL_CFG = EnvConfig(
    size_m=SMALL_CELLS * RES,
    resolution_m=RES,
    sensor=SensorConfig.lidar_360(n_beams=720, range_max_m=8.0),
    coverage_done=1.0,
)


@pytest.fixture(scope="module")
def observe_small():
    """jit of the environment's derivation of frontiers, candidates and done from a belief."""
    env = ExplorationEnv(SMALL_CFG)

    def observe(occupied, belief, pose, visited):
        # Every cell explorable: coverage stays below 1 while a cell is unknown, so only the
        # frontier rule can end the episode here.
        world = World(occupied=occupied, start=pose, explorable=jnp.ones_like(occupied))
        return env.state_from_belief(
            world,
            belief,
            pose,
            visited,
            jax.random.PRNGKey(0),
            step_count=jnp.int32(1),
            travelled=jnp.float32(0.0),
            total_gain=jnp.float32(0.0),
            weighted_gain=jnp.float32(0.0),
        )

    return jax.jit(observe)


def small_room() -> np.ndarray:
    occ = np.zeros((SMALL_CELLS, SMALL_CELLS), bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    return occ


def belief_of(occ: np.ndarray, unknown) -> np.ndarray:
    """int8 belief equal to the truth except the ``unknown`` cells."""
    belief = np.where(occ, OCCUPIED, FREE).astype(np.int8)
    for rc in unknown:
        belief[rc] = UNKNOWN
    return belief


def decide(observe, occ, belief, robot_rc, visited=None):
    """(env state, reference answer) for a robot at the centre of ``robot_rc``."""
    visited = np.zeros(occ.shape, bool) if visited is None else visited
    state = observe(jnp.asarray(occ), jnp.asarray(belief), centre_pose(*robot_rc), jnp.asarray(visited))
    ref = observable_frontier(
        belief, occ, robot_rc, SMALL_CFG.robot_radius_m / RES, SMALL_CFG.sensor.range_max_m / RES
    )
    return state, ref


def test_a_frontier_beside_a_wall_counts_until_the_robot_stood_next_to_it(observe_small):
    """One unknown cell in the bottom wall, (0, 15). Its frontier cell (1, 15) is no valid robot
    centre (the 0.36 m body would touch the wall), but a robot at (2, 15) covers it with its body
    and sees the wall cell: the episode must go on, with a target there; once the robot has
    stopped there (visited) the frontier no longer counts."""
    occ = small_room()
    belief = belief_of(occ, [(0, 15)])
    state, ref = decide(observe_small, occ, belief, (16, 16))
    assert ref.observable and not ref.reachable[1, 15] and ref.reachable[2, 15]
    assert bool(state.frontier_left) and not bool(state.done)
    valid = np.asarray(state.candidates.valid)
    rc = np.asarray(state.candidates.rc)[valid]
    assert valid.sum() == 1 and abs(rc[0, 0] - 1) <= 1 and abs(rc[0, 1] - 15) <= 1  # beside the frontier cell
    assert np.isfinite(np.asarray(state.field)[tuple(rc[0])])  # and reachable
    visited = np.zeros(occ.shape, bool)
    visited[1:4, 14:17] = True  # the stop mask of a stop at (2, 15)
    state, _ = decide(observe_small, occ, belief, (2, 15), visited)
    assert not bool(state.frontier_left) and bool(state.done)


def test_nothing_left_to_see(observe_small):
    """Everything known but a cell walled in on all sides: done, and the reference agrees."""
    occ = small_room()
    occ[9:12, 9:12] = True
    belief = belief_of(occ, [(10, 10)])
    state, ref = decide(observe_small, occ, belief, (20, 20))
    assert not bool(state.frontier_left) and bool(state.done)
    assert not ref.observable


def narrow_dead_end():
    """(truth, belief): a 0.4 m (2-cell) dead end between a box and the bottom wall, rows 1-2 and
    cols 10-14, closed at its right end, its last column unknown."""
    occ = small_room()
    occ[3:5, 10:15] = True  # the box
    occ[1:3, 15] = True  # the closed end
    return occ, belief_of(occ, [(1, 14), (2, 14)])


def test_the_reference_sees_into_a_narrow_dead_end():
    """The robot does not fit into the dead end (no valid centre in it or beside its mouth closer
    than (2, 8)), but from (2, 8) it looks straight along it."""
    occ, belief = narrow_dead_end()
    ref = observable_frontier(
        belief, occ, (16, 16), SMALL_CFG.robot_radius_m / RES, SMALL_CFG.sensor.range_max_m / RES
    )
    assert ref.observable and ref.reachable[2, 8] and not ref.reachable[1:3, 9:15].any()
    assert not ref.reachable[:3, 9].any()


@pytest.mark.xfail(
    strict=True, reason="known limit: a dead end narrower than the robot, seen only along its axis"
)
def test_a_dead_end_narrower_than_the_robot_is_looked_into(observe_small):
    """Its frontier cells (1, 13) and (2, 13) lie 5 cells from the nearest valid robot centre,
    beyond the body of one, so the environment does not count them (a visibility test from the
    reachable cells would)."""
    occ, belief = narrow_dead_end()
    state, _ = decide(observe_small, occ, belief, (16, 16))
    assert bool(state.frontier_left)


# ---------------------------------------------------------------- whole episodes vs the reference

ROOMS_CELLS = 80  # 16 m at 0.2 m
CLOSET = (16, 19, 9, 12)  # rows, cols [start, stop) of a sealed free pocket


def rooms_map() -> np.ndarray:
    """bool[80, 80]: a 3 x 3 grid of cell-aligned rooms (1-cell walls, 1 m doorways) with six boxes
    and a sealed closet (3 x 3 free cells inside a wall ring).

    The layout of the dungeon maps at 0.2 m: every wall lies on grid lines, so beams from cell
    centres end on wall corners all the time.
    """
    occ = np.zeros((ROOMS_CELLS, ROOMS_CELLS), bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    doors = {"row": {47: (32, 48, 63), 63: (12, 48, 71)}, "col": {44: (37, 49, 68), 61: (34, 50, 71)}}
    for row, starts in doors["row"].items():
        occ[row, :] = True
        for s in starts:
            occ[row, s : s + 5] = False
    for col, starts in doors["col"].items():
        occ[:, col] = True
        for s in starts:
            occ[s : s + 5, col] = False
    for r0, r1, c0, c1 in (
        (10, 13, 35, 36),
        (26, 29, 22, 23),
        (26, 28, 73, 74),
        (41, 43, 38, 41),
        (60, 63, 59, 61),
        (73, 75, 34, 36),
    ):
        occ[r0:r1, c0:c1] = True
    occ[CLOSET[0] - 1 : CLOSET[1] + 1, CLOSET[2] - 1 : CLOSET[3] + 1] = True
    occ[CLOSET[0] : CLOSET[1], CLOSET[2] : CLOSET[3]] = False  # sealed: no beam ever gets in
    return occ


# (robot cell, PRNG seed): cases that ended "no frontier" with a wall face in sight before the
# viewpoint rule (``ExplorationEnv.decision_state``), each beside a different obstacle, and held
# false walls before the mapping fix.
START_CASES = [((21, 64), 1), ((26, 7), 0), ((41, 4), 0), ((52, 38), 2), ((7, 48), 2)]

ROOMS_CFG = EnvConfig(
    size_m=ROOMS_CELLS * RES,
    resolution_m=RES,
    sensor=SensorConfig.lidar_360(n_beams=720, range_max_m=8.0),
    coverage_done=1.0,
    i_max=60,
)


@pytest.fixture(scope="module")
def rooms_env():
    env = ExplorationEnv(ROOMS_CFG)
    return env, jax.jit(env.reset), jax.jit(env.step)


def run_cost(reset, step, world, key, max_decisions: int):
    """A plain loop of ``cost`` (nearest frontier) decisions until done; the final state."""
    state = reset(key, world)
    for _ in range(max_decisions):
        if bool(state.done):
            break
        state, _ = step(state, baselines.nearest(state))
    return state


def reference_sees_a_frontier(state, occ, cfg):
    """``reference_observability.observable_frontier`` on a state (robot cell from its pose)."""
    rc = np.floor(np.asarray(state.pose)[1::-1] / cfg.resolution_m).astype(int)
    return observable_frontier(
        np.asarray(state.belief),
        occ,
        rc,
        cfg.robot_radius_m / cfg.resolution_m,
        cfg.sensor.range_max_m / cfg.resolution_m,
        cfg.frontier.neighbourhood,
    )


def rooms_world(start_rc) -> World:
    """The rooms with the robot at the centre of cell ``start_rc``. Every free cell, the sealed
    closet's too, counts as explorable: coverage stays below 1, so episodes end by "no frontier"."""
    occ = rooms_map()
    start = jnp.array([(start_rc[1] + 0.5) * RES, (start_rc[0] + 0.5) * RES, 0.0], jnp.float32)
    return World(occupied=jnp.asarray(occ), start=start, explorable=jnp.asarray(~occ))


@pytest.mark.parametrize("start_rc, seed", START_CASES)
def test_an_episode_ends_only_when_no_frontier_is_observable(rooms_env, start_rc, seed):
    """``cost`` explores the rooms until the environment says no frontier is left; the reference
    must agree (no frontier cell observable from a reachable centre), and the map holds no false
    walls. Each case used to end with a frontier cell beside an obstacle in sight: no valid robot
    centre (the body would touch the obstacle), so it did not count, though a robot next to it sees
    the unknown cell beyond."""
    env, reset, step = rooms_env
    world = rooms_world(start_rc)
    occ = np.asarray(world.occupied)
    state = run_cost(reset, step, world, jax.random.PRNGKey(seed), ROOMS_CFG.i_max)
    assert bool(state.done) and not bool(state.frontier_left)  # "no frontier", not the decision cap
    ref = reference_sees_a_frontier(state, occ, ROOMS_CFG)
    assert not ref.observable, (
        f"ended 'no frontier' at coverage {float(state.coverage):.3f}; the reference sees {ref.witness}"
    )
    assert not np.any((np.asarray(state.belief) == OCCUPIED) & ~occ)
    # The rooms are open: every free cell outside the closet is seen.
    closet = (CLOSET[1] - CLOSET[0]) * (CLOSET[3] - CLOSET[2])
    assert int(np.sum((np.asarray(state.belief) == UNKNOWN) & ~occ)) <= closet


# ---------------------------------------------------------------- the reported map


@pytest.mark.data
@pytest.mark.slow
@pytest.mark.parametrize("coverage_done", [0.99, 1.0])
def test_the_reported_dungeon_episode(data_dir, coverage_done):
    """dungeon/img_13 at 64 m and 0.2 m, the 360-degree 8 m laser, evaluation seed 1000004 (the
    CLI's seed for the fifth map): it ended "no frontier" at 69.8 % after 98 m. Now it reaches the
    coverage target, and run on to the end the reference finds nothing observable left."""
    from jaxplore.sim.worlds import maps

    cfg = EnvConfig(
        size_m=64.0,
        resolution_m=RES,
        sensor=SensorConfig.lidar_360(n_beams=720, range_max_m=8.0),
        coverage_done=coverage_done,
        i_max=300,
    )
    env = ExplorationEnv(cfg)
    world, _ = maps.load_map_for(data_dir / "maps" / "dungeon" / "img_13.png", cfg)
    occ = np.asarray(world.occupied)
    # The key of run_episode's reset, as jaxplore compare gives it (PRNGKey(seed) split in four).
    key = jax.random.split(jax.random.PRNGKey(1_000_004), 4)[0]
    state = run_cost(jax.jit(env.reset), jax.jit(env.step), world, key, cfg.i_max)
    assert bool(state.done) and int(state.step_count) < cfg.i_max
    assert not np.any((np.asarray(state.belief) == OCCUPIED) & ~occ)
    if coverage_done < 1.0:
        assert float(state.coverage) >= coverage_done
    else:
        assert not bool(state.frontier_left)
        ref = reference_sees_a_frontier(state, occ, cfg)
        assert not ref.observable, ref.witness
