"""The robot's body never overlaps an obstacle: footprint, passable grid, explorable area, gaps.

References: ``tests/reference_body.py`` (exact clearance by brute force, and a scipy
distance-transform estimate on a supersampled grid).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxplore.sim import grid, planning
from jaxplore.sim.worlds import explorable
from reference_body import centre_clearance, centre_clearance_edt, reachable, valid_centres

RADIUS_M = 0.18  # Turtlebot 2
RESOLUTIONS = (0.05, 0.1, 0.2)


def test_footprint_by_hand():
    # 0.18 m at 0.2 m cells = 0.9 cells: the 3 x 3 block (the corner square is 0.707 cells away).
    np.testing.assert_array_equal(grid.offsets_structure(grid.footprint_offsets(0.9)), np.ones((3, 3), bool))
    # 1.8 cells (0.1 m): 5 x 5 minus its corners ((2, 2) is 2.12 cells away, (2, 1) 1.58).
    expected = np.ones((5, 5), bool)
    expected[[0, 0, -1, -1], [0, -1, 0, -1]] = False
    np.testing.assert_array_equal(grid.offsets_structure(grid.footprint_offsets(1.8)), expected)
    # Radius 0: the cell itself. Touching counts (1.5 cells reaches the square two cells away).
    np.testing.assert_array_equal(grid.footprint_offsets(0.0), [[0, 0]])
    assert [2, 0] in grid.footprint_offsets(0.15 / 0.1).tolist()
    with pytest.raises(ValueError, match="radius_cells"):
        grid.footprint_offsets(-1.0)


def random_belief(rng, size, p_occupied):
    codes = np.array([grid.UNKNOWN, grid.FREE, grid.OCCUPIED], np.int8)
    return rng.choice(codes, size=(size, size), p=[0.2, 0.8 - p_occupied, p_occupied])


@pytest.mark.parametrize("resolution", RESOLUTIONS)
def test_passable_matches_distance_transform(resolution):
    """A cell is passable iff it is known free and its centre's clearance to every known obstacle
    square exceeds the radius: exactly (brute force), and within the tolerance of a scipy EDT."""
    rng = np.random.default_rng(int(resolution * 100))
    radius = RADIUS_M / resolution
    belief = random_belief(rng, 36, 0.04)
    occupied = belief == grid.OCCUPIED
    got = np.asarray(jax.jit(planning.passable, static_argnums=1)(jnp.asarray(belief), radius))
    # Beyond the belief's edge nothing is known, so nothing is an obstacle there: pad with free.
    exact = centre_clearance(np.pad(occupied, 8))[8:-8, 8:-8]
    free = belief == grid.FREE
    np.testing.assert_array_equal(got, free & (exact > radius + 1e-9))
    edt, tol = centre_clearance_edt(np.pad(occupied, 8))
    edt = edt[8:-8, 8:-8]
    assert not np.any(got & (edt <= radius)), "passable although the EDT says the body touches an obstacle"
    assert np.all(got[free & (edt > radius + tol)]), "impassable although the EDT says the body is clear"


@pytest.mark.parametrize("resolution", RESOLUTIONS)
def test_explorable_centres_match_reference(resolution):
    rng = np.random.default_rng(7)
    occupied = rng.random((30, 30)) < 0.05
    radius = RADIUS_M / resolution
    got = np.asarray(explorable.clear_cells(jnp.asarray(occupied), radius))
    np.testing.assert_array_equal(got, valid_centres(occupied, radius))


def gap_passes(n_cells: int, resolution: float) -> bool:
    """Whether a robot crosses a wall (three cells thick) through a gap of ``n_cells`` free cells."""
    h = 24 + n_cells
    belief = np.full((h, 30), grid.FREE, np.int8)
    belief[:, 13:16] = grid.OCCUPIED
    belief[12 : 12 + n_cells, 13:16] = grid.FREE
    p = np.asarray(planning.passable(jnp.asarray(belief), RADIUS_M / resolution))
    field = np.asarray(planning.distance_field(jnp.asarray(p), jnp.array([h // 2, 3])))
    crossed = bool(np.isfinite(field[h // 2, 26]))
    assert crossed == bool(reachable(p, (h // 2, 3))[h // 2, 26])
    return crossed


@pytest.mark.parametrize("resolution", RESOLUTIONS)
def test_smallest_gap_passes_largest_blocked(resolution):
    """Every gap at least the diameter plus one cell wide passes; none narrower than the diameter.
    In between, exactly the rule of ``planning.passable``'s docstring."""
    radius = RADIUS_M / resolution
    must_pass = math.ceil((2 * RADIUS_M + resolution) / resolution - 1e-9)
    must_block = math.ceil(2 * RADIUS_M / resolution - 1e-9) - 1  # the widest gap under the diameter
    assert gap_passes(must_pass, resolution)
    assert not gap_passes(must_block, resolution)
    for n in range(max(must_block, 1), must_pass + 1):
        best = max(min(j + 0.5, n - j - 0.5) for j in range(n))
        assert gap_passes(n, resolution) == (best > radius + 1e-9), n


def test_robot_keeps_its_own_cell_and_escapes_only_when_stuck():
    """Beside a wall the real robot's own cell (not a valid centre) and the free cells under its
    body become passable; a robot on a valid centre gets nothing extra."""
    from jaxplore.config import EnvConfig, FrontierConfig, SensorConfig
    from jaxplore.sim.env import ExplorationEnv

    cfg = EnvConfig(
        size_m=4.0,
        resolution_m=0.1,
        sensor=SensorConfig.lidar_360(n_beams=16, range_max_m=2.0),
        frontier=FrontierConfig(k_max=4),
    )
    env = ExplorationEnv(cfg)
    belief = np.full(cfg.shape, grid.FREE, np.int8)
    belief[:, 20] = grid.OCCUPIED
    plain = np.asarray(planning.passable(jnp.asarray(belief), env.planning_inflation_cells))
    stuck_pose = jnp.array([1.95, 1.05, 0.0])  # cell (10, 19), beside the wall
    got = np.asarray(env.passable(jnp.asarray(belief), stuck_pose))
    assert got[10, 19] and got[10, 18] and not plain[10, 19]
    expected = plain.copy()
    for dr, dc in grid.footprint_offsets(env.planning_inflation_cells):
        expected[10 + dr, 19 + dc] |= belief[10 + dr, 19 + dc] == grid.FREE
    np.testing.assert_array_equal(got, expected)
    assert not got[:, 20].any(), "no cell of the wall became passable"
    clear_pose = jnp.array([1.05, 1.05, 0.0])  # cell (10, 10), far from the wall
    np.testing.assert_array_equal(np.asarray(env.passable(jnp.asarray(belief), clear_pose)), plain)
