"""planning.py against scipy's Dijkstra, scipy's dilation, and hand-worked grids."""

import math

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage

from jaxplore.sim import grid, planning
from jaxplore.sim.planning_reference import dijkstra_field
from reference_body import footprint_structure

SQRT2 = math.sqrt(2.0)


# ------------------------------------------------------------------------------------ reference
reference_field = dijkstra_field  # scipy Dijkstra on the same graph (jaxplore.sim.planning_reference)


def assert_fields_equal(field, expected):
    field = np.asarray(field)
    np.testing.assert_array_equal(np.isfinite(field), np.isfinite(expected))
    finite = np.isfinite(expected)
    np.testing.assert_allclose(field[finite], expected[finite], rtol=1e-4, atol=1e-4)


def random_start(rng, passable):
    cells = np.argwhere(passable)
    return cells[rng.integers(len(cells))].astype(np.int32)


def serpentine(h: int, w: int, gap: int = 2) -> np.ndarray:
    """One corridor that turns at every row pair: the longest path a grid this size can hold."""
    p = np.zeros((h, w), bool)
    lanes = list(range(1, h - 1, gap))
    for r in lanes:
        p[r, 1 : w - 1] = True
    for k, (a, b) in enumerate(zip(lanes[:-1], lanes[1:])):
        p[a:b, (w - 2) if k % 2 == 0 else 1] = True
    return p


def rooms(rng, n: int) -> np.ndarray:
    """Walls with one door each, and boxes: a small cluttered building."""
    p = np.ones((n, n), bool)
    p[[0, -1], :] = False
    p[:, [0, -1]] = False
    for _ in range(6):
        at, lo = rng.integers(4, n - 4), rng.integers(0, n // 2)
        hi = lo + rng.integers(n // 3, n)
        door = rng.integers(lo, max(lo + 1, min(hi, n) - 3))
        if rng.random() < 0.5:
            p[at, lo:hi] = False
            p[at, door : door + 3] = True
        else:
            p[lo:hi, at] = False
            p[door : door + 3, at] = True
    for _ in range(n // 3):
        r, c = rng.integers(0, n, 2)
        p[r : r + rng.integers(1, 4), c : c + rng.integers(1, 4)] = False
    return p


# ------------------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def field_fn():
    return jax.jit(planning.distance_field)


@pytest.fixture(scope="module")
def path_fn():
    return jax.jit(planning.extract_path, static_argnums=3)


# ------------------------------------------------------------------------------- distance field
@pytest.mark.parametrize("seed", range(6))
def test_random_grids_match_dijkstra(field_fn, seed):
    rng = np.random.default_rng(seed)
    p = rng.random((48, 48)) > 0.3 + 0.05 * seed
    start = random_start(rng, p)
    assert_fields_equal(field_fn(p, start), reference_field(p, start))


@pytest.mark.parametrize("seed", range(4))
def test_rooms_match_dijkstra(field_fn, seed):
    rng = np.random.default_rng(100 + seed)
    p = rooms(rng, 96)
    start = random_start(rng, p)
    assert_fields_equal(field_fn(p, start), reference_field(p, start))


@pytest.mark.parametrize("shape", [(33, 47), (64, 64)])
def test_serpentine_matches_dijkstra(field_fn, shape):
    p = serpentine(*shape)
    start = np.array([1, 1], np.int32)
    expected = reference_field(p, start)
    assert np.isfinite(expected).sum() == p.sum()  # the whole corridor is one path
    assert_fields_equal(field_fn(p, start), expected)


def test_diagonal_staircase_needs_many_turns(field_fn):
    # A staircase of one-cell steps: every step is a turn between two sweep cones.
    n = 48
    p = np.zeros((n, n), bool)
    for k in range(n - 1):
        p[k, k] = p[k, k + 1] = True
    p[n - 1, n - 1] = True
    start = np.array([0, 0], np.int32)
    assert_fields_equal(field_fn(p, start), reference_field(p, start))


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(0.0, 0.6))
def test_property_matches_dijkstra(seed, density):
    rng = np.random.default_rng(seed)
    p = rng.random((32, 32)) >= density
    p[0, 0] = True
    start = np.array([0, 0], np.int32)
    assert_fields_equal(_field32(p, start), reference_field(p, start))


_field32 = jax.jit(planning.distance_field)


def test_straight_corridor():
    p = np.zeros((32, 32), bool)
    p[5, :] = True
    field = np.asarray(_field32(p, np.array([5, 0], np.int32)))
    np.testing.assert_allclose(field[5], np.arange(32, dtype=np.float32))
    assert np.isinf(np.delete(field, 5, axis=0)).all()


def test_open_grid_is_octile_distance():
    p = np.ones((32, 32), bool)
    start = np.array([7, 20])
    field = np.asarray(_field32(p, start.astype(np.int32)))
    dr, dc = np.abs(np.mgrid[:32, :32] - start[:, None, None])
    octile = np.maximum(dr, dc) + (SQRT2 - 1) * np.minimum(dr, dc)
    np.testing.assert_allclose(field, octile, rtol=1e-5)


def test_no_corner_cutting():
    p = np.zeros((32, 32), bool)
    p[3, 3] = p[4, 4] = True  # only a diagonal step would connect them, and it cuts two corners
    field = np.asarray(_field32(p, np.array([3, 3], np.int32)))
    assert field[3, 3] == 0 and np.isinf(field[4, 4])
    p[3, 4] = True  # one orthogonal neighbour is not enough for the diagonal
    field = np.asarray(_field32(p, np.array([3, 3], np.int32)))
    assert field[4, 4] == pytest.approx(2.0)
    p[4, 3] = True
    field = np.asarray(_field32(p, np.array([3, 3], np.int32)))
    assert field[4, 4] == pytest.approx(SQRT2)


def test_unreachable_is_inf():
    p = np.ones((32, 32), bool)
    p[:, 16] = False
    field = np.asarray(_field32(p, np.array([10, 2], np.int32)))
    assert np.isfinite(field[:, :16]).all()
    assert np.isinf(field[:, 16:]).all()


@pytest.mark.parametrize("start", [(4, 4), (-1, 3), (3, 32), (40, 40)])
def test_blocked_or_outside_start_gives_all_inf(start):
    p = np.ones((32, 32), bool)
    p[4, 4] = False
    field = np.asarray(_field32(p, np.array(start, np.int32)))
    assert np.isinf(field).all()


def test_vmap_equals_loop_and_compiles_once():
    rng = np.random.default_rng(7)
    ps = np.stack([rooms(rng, 64) for _ in range(3)])
    starts = np.stack([random_start(rng, p) for p in ps])

    @jax.jit
    @chex.assert_max_traces(n=1)
    def batched(p, s):
        return jax.vmap(planning.distance_field)(p, s)

    out = np.asarray(batched(ps, starts))
    out2 = np.asarray(batched(ps[::-1].copy(), starts[::-1].copy()))  # same shapes: no retrace
    for b in range(3):
        expected = np.asarray(_field64(ps[b], starts[b]))
        np.testing.assert_array_equal(out[b], expected)
        np.testing.assert_array_equal(out2[2 - b], expected)
    # vmap over starts only (passable shared)
    shared = np.asarray(jax.jit(jax.vmap(planning.distance_field, in_axes=(None, 0)))(ps[0], starts))
    np.testing.assert_array_equal(shared[0], out[0])


_field64 = jax.jit(planning.distance_field)


def test_max_sweeps_cap_gives_upper_bounds():
    p = serpentine(33, 47)
    start = np.array([1, 1], np.int32)
    capped, cycles = jax.jit(planning.distance_field_with_cycles, static_argnums=2)(p, start, 4)
    assert int(cycles) == 1
    capped = np.asarray(capped)
    expected = reference_field(p, start)
    finite = np.isfinite(capped)
    assert finite.sum() < np.isfinite(expected).sum()
    assert (capped[finite] >= expected[finite] - 1e-4).all()


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="2-D"):
        planning.distance_field(np.ones((4, 4, 4), bool), np.array([0, 0]))
    with pytest.raises(ValueError, match="start_rc"):
        planning.distance_field(np.ones((4, 4), bool), np.array([0, 0, 0]))
    with pytest.raises(ValueError, match="max_sweeps"):
        planning.distance_field(np.ones((4, 4), bool), np.array([0, 0]), max_sweeps=0)
    with pytest.raises(ValueError, match="inflation"):
        planning.passable(np.zeros((4, 4), np.int8), -1.0)
    with pytest.raises(ValueError, match="max_len"):
        planning.extract_path(np.zeros((4, 4)), np.ones((4, 4), bool), np.array([0, 0]), 0)


# ------------------------------------------------------------------------------------- passable
_passable = jax.jit(planning.passable, static_argnums=1)


@pytest.mark.parametrize("radius", [0.0, 1.0, 1.8, 3.2])
def test_passable_matches_scipy(radius):
    rng = np.random.default_rng(3)
    belief = rng.choice(
        np.array([grid.UNKNOWN, grid.FREE, grid.OCCUPIED], np.int8), size=(40, 40), p=[0.3, 0.65, 0.05]
    )
    body = footprint_structure(radius)  # the cells, as squares, that the robot's disc touches
    expected = (belief == grid.FREE) & ~ndimage.binary_dilation(belief == grid.OCCUPIED, structure=body)
    np.testing.assert_array_equal(np.asarray(_passable(jnp.asarray(belief), radius)), expected)


def test_unknown_is_impassable_but_not_inflated():
    belief = np.full((32, 32), grid.FREE, np.int8)
    belief[:, 20:] = grid.UNKNOWN
    p = np.asarray(_passable(jnp.asarray(belief), 3.2))
    assert p[:, :20].all()  # the frontier column 19 stays passable
    assert not p[:, 20:].any()


# ----------------------------------------------------------------------------------------- paths
def check_path(path, n, p, start, goal, field):
    path = np.asarray(path)
    n = int(n)
    assert tuple(path[0]) == tuple(start)
    assert tuple(path[n - 1]) == tuple(goal)
    assert (path[n:] == goal).all()
    for a, b in zip(path[: n - 1], path[1:n]):
        d = b - a
        assert np.abs(d).max() == 1 and p[tuple(b)]
        if d[0] and d[1]:
            assert p[a[0] + d[0], a[1]] and p[a[0], a[1] + d[1]], "corner cut"
    assert float(planning.path_length(jnp.asarray(path), n)) == pytest.approx(
        float(field[tuple(goal)]), rel=1e-5
    )


@pytest.mark.parametrize("seed", range(4))
def test_path_to_every_kind_of_goal(field_fn, path_fn, seed):
    rng = np.random.default_rng(200 + seed)
    p = rooms(rng, 64)
    start = random_start(rng, p)
    field = np.asarray(field_fn(p, start))
    reachable = np.argwhere(np.isfinite(field))
    for goal in [
        reachable[np.argmax(field[np.isfinite(field)])],
        reachable[rng.integers(len(reachable))],
        start,
    ]:
        path, n = path_fn(field, p, goal.astype(np.int32), 1200)
        check_path(path, n, p, start, goal, field)


def test_serpentine_path_and_truncation(path_fn):
    p = serpentine(33, 47)
    start = np.array([1, 1], np.int32)
    field = np.asarray(_field3347(p, start))
    goal = np.argwhere(p)[np.argmax(np.where(p, field, -1)[p])].astype(np.int32)
    full, n = path_fn(field, p, goal, 1200)
    check_path(full, n, p, start, goal, field)
    assert int(n) > 600
    short, m = path_fn(field, p, goal, 50)
    assert int(m) == 50
    np.testing.assert_array_equal(np.asarray(short), np.asarray(full)[:50])  # the cells nearest the start


_field3347 = jax.jit(planning.distance_field)


def test_unreachable_goal_gives_empty_path(field_fn, path_fn):
    p = np.ones((48, 48), bool)
    p[:, 30] = False
    field = field_fn(p, np.array([5, 5], np.int32))
    for goal in [(5, 40), (5, 30), (-3, 2), (60, 60)]:
        path, n = path_fn(field, p, np.array(goal, np.int32), 20)
        assert int(n) == 0
        assert (np.asarray(path) == goal).all()


def test_path_vmap_equals_loop(field_fn):
    rng = np.random.default_rng(9)
    p = rooms(rng, 48)
    start = random_start(rng, p)
    field = field_fn(p, start)
    goals = np.stack([random_start(rng, p) for _ in range(4)])
    f = lambda g: planning.extract_path(field, p, g, 100)
    paths, ns = jax.jit(jax.vmap(f))(goals)
    for k in range(4):
        path, n = jax.jit(f)(goals[k])
        np.testing.assert_array_equal(np.asarray(paths[k]), np.asarray(path))
        assert int(ns[k]) == int(n)


# -------------------------------------------------------------------------------- coarse planning
_coarse = jax.jit(planning.distance_field_coarse, static_argnums=(2,))


def test_coarsen_passable_matches_numpy():
    p = np.random.default_rng(2).random((37, 42)) > 0.1
    padded = np.zeros((39, 42), bool)
    padded[:37] = p
    expected = padded.reshape(13, 3, 14, 3).all(axis=(1, 3))
    np.testing.assert_array_equal(np.asarray(planning.coarsen_passable(jnp.asarray(p), 3)), expected)


@pytest.mark.parametrize("seed,factor", [(0, 2), (1, 2), (2, 2)])
def test_coarse_field_is_a_reachable_upper_bound(field_fn, path_fn, seed, factor):
    rng = np.random.default_rng(300 + seed)
    p = rooms(rng, 96)
    start = random_start(rng, p)
    exact = np.asarray(field_fn(p, start))
    coarse = np.asarray(_coarse(p, start, factor))
    finite = np.isfinite(coarse)
    assert not (finite & ~np.isfinite(exact)).any()
    assert (coarse[finite] >= exact[finite] - 1e-4).all()
    assert finite.sum() >= 0.8 * np.isfinite(exact).sum()
    # paths on it are valid belief-grid paths no longer than the field says
    cells = np.argwhere(finite)
    for goal in cells[rng.choice(len(cells), 3, replace=False)]:
        path, n = path_fn(coarse, p, goal.astype(np.int32), 1200)
        path, n = np.asarray(path), int(n)
        assert tuple(path[0]) == tuple(start) and tuple(path[n - 1]) == tuple(goal)
        for a, b in zip(path[: n - 1], path[1:n]):
            d = b - a
            assert np.abs(d).max() == 1 and p[tuple(b)]
            if d[0] and d[1]:
                assert p[a[0] + d[0], a[1]] and p[a[0], a[1] + d[1]]
        assert float(planning.path_length(jnp.asarray(path), n)) <= coarse[tuple(goal)] + 1e-3


def test_coarse_field_on_open_grid_is_close():
    p = np.ones((48, 48), bool)
    start = np.array([5, 7], np.int32)
    coarse = np.asarray(_coarse(p, start, 3))
    dr, dc = np.abs(np.mgrid[:48, :48] - start[:, None, None])
    octile = np.maximum(dr, dc) + (SQRT2 - 1) * np.minimum(dr, dc)
    assert (coarse >= octile - 1e-4).all()
    assert (coarse - octile).max() <= 2 * 3 * SQRT2  # at most the detours through two reference cells


def test_coarse_start_next_to_an_obstacle_still_plans():
    p = np.ones((48, 48), bool)
    p[10, 11] = False  # the start's planning cell (3 x 3) is blocked
    start = np.array([10, 10], np.int32)
    coarse = np.asarray(_coarse(p, start, 3))
    assert np.isfinite(coarse[p]).mean() > 0.99


def test_plan_field_dispatch():
    from jaxplore.config import PlanningConfig

    p = serpentine(33, 47)
    start = np.array([1, 1], np.int32)
    exact = planning.plan_field(p, start, PlanningConfig(), 0.1)
    np.testing.assert_array_equal(np.asarray(exact), np.asarray(_field3347(p, start)))
    assert planning.planning_factor(None, 0.1) == 1
    assert planning.planning_factor(0.2, 0.1) == 2
    with pytest.raises(ValueError, match="multiple"):
        planning.planning_factor(0.25, 0.1)
    with pytest.raises(ValueError, match="factor"):
        planning.distance_field_coarse(p, start, 0)
