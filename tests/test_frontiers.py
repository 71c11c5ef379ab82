"""frontiers.py: the frontier mask against scipy, candidates against direct numpy checks."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage

from jaxplore.config import FrontierConfig
from jaxplore.sim import frontiers, grid, planning

RES = 0.1
RANGE_M = 2.0  # a short laser keeps the gain windows small in tests
INFLATION = 1.0


# ------------------------------------------------------------------------------- test worlds
def building(rng, n: int) -> np.ndarray:
    """bool[n, n] ground truth (True = occupied): walls with doors, and boxes."""
    occ = np.zeros((n, n), bool)
    occ[[0, -1], :] = True
    occ[:, [0, -1]] = True
    for _ in range(n // 16):
        at, lo = rng.integers(6, n - 6), rng.integers(0, n // 2)
        hi = lo + rng.integers(n // 3, n)
        door = rng.integers(lo, max(lo + 1, min(hi, n) - 6))
        if rng.random() < 0.5:
            occ[at : at + 2, lo:hi] = True
            occ[at : at + 2, door : door + 6] = False
        else:
            occ[lo:hi, at : at + 2] = True
            occ[door : door + 6, at : at + 2] = False
    for _ in range(n // 4):
        r, c = rng.integers(0, n, 2)
        occ[r : r + rng.integers(1, 5), c : c + rng.integers(1, 5)] = True
    return occ


def explored_belief(rng, occ: np.ndarray, radius: float):
    """A belief after exploring the free cells within ``radius`` steps of a random start.

    Known free = free cells reached by ``radius`` 8-connected steps through free space; known
    occupied = obstacle cells touching them; the rest unknown. Returns ``(int8 belief, start rc)``.
    """
    free = ~occ
    clear = free & ~ndimage.binary_dilation(occ, iterations=2)
    cells = np.argwhere(clear)
    start = cells[rng.integers(len(cells))]
    known = np.zeros_like(free)
    known[tuple(start)] = True
    for _ in range(int(radius)):
        known = ndimage.binary_dilation(known, structure=np.ones((3, 3), bool)) & free
    walls = occ & ndimage.binary_dilation(known, structure=np.ones((3, 3), bool))
    belief = np.full(occ.shape, grid.UNKNOWN, np.int8)
    belief[known] = grid.FREE
    belief[walls] = grid.OCCUPIED
    return belief, start.astype(np.int32)


_field = jax.jit(lambda b, s: planning.distance_field(planning.passable(b, INFLATION), s))


def robot_field(belief, start):
    return _field(jnp.asarray(belief), jnp.asarray(start, jnp.int32))


def reachable_frontier(belief, start) -> np.ndarray:
    mask = np.asarray(frontiers.frontier_mask(jnp.asarray(belief)))
    return mask & np.isfinite(np.asarray(robot_field(belief, start)))


# ----------------------------------------------------------------------------- frontier mask
def reference_frontier(belief: np.ndarray, neighbourhood: int = 4) -> np.ndarray:
    unknown = belief == grid.UNKNOWN
    structure = np.ones((3, 3), bool) if neighbourhood == 8 else ndimage.generate_binary_structure(2, 1)
    return ndimage.binary_dilation(unknown, structure=structure) & (belief == grid.FREE)


_masks = {n: jax.jit(lambda b, n=n: frontiers.frontier_mask(b, n)) for n in (4, 8)}
_mask = _masks[4]


@pytest.mark.parametrize("neighbourhood", [4, 8])
@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), p_unknown=st.floats(0.0, 1.0))
def test_frontier_mask_matches_scipy(neighbourhood, seed, p_unknown):
    rng = np.random.default_rng(seed)
    codes = np.array([grid.UNKNOWN, grid.FREE, grid.OCCUPIED], np.int8)
    rest = 1.0 - p_unknown
    belief = rng.choice(codes, size=(37, 45), p=[p_unknown, 0.8 * rest, 0.2 * rest])
    out = np.asarray(_masks[neighbourhood](jnp.asarray(belief)))
    np.testing.assert_array_equal(out, reference_frontier(belief, neighbourhood))


@pytest.mark.parametrize("neighbourhood", [4, 8])
def test_frontier_mask_on_explored_building(neighbourhood):
    rng = np.random.default_rng(0)
    belief, _ = explored_belief(rng, building(rng, 96), 30)
    out = np.asarray(_masks[neighbourhood](jnp.asarray(belief)))
    np.testing.assert_array_equal(out, reference_frontier(belief, neighbourhood))
    assert out.any()


def test_four_neighbourhood_drops_wall_corners_seen_diagonally():
    # A thick wall whose unknown interior shows at a corner: (1, 1) touches the unknown (2, 2) only
    # diagonally, between two occupied cells, so no beam can reach it; the 8 rule keeps it a
    # frontier for ever, the 4 rule does not.
    belief = np.array(
        [
            [0, 0, 0, 0],
            [0, 0, 100, 100],
            [0, 100, -1, -1],
            [0, 100, -1, -1],
        ],
        np.int8,
    )
    eight = np.asarray(_masks[8](jnp.asarray(belief)))
    assert eight[1, 1] and eight.sum() == 1
    assert not np.asarray(_masks[4](jnp.asarray(belief))).any()
    # An opening in the wall is a real boundary under both rules.
    belief[1, 2] = grid.FREE
    for n in (4, 8):
        assert np.asarray(_masks[n](jnp.asarray(belief)))[1, 2]
    with pytest.raises(ValueError, match="neighbourhood"):
        frontiers.frontier_mask(jnp.asarray(belief), 6)


def test_frontier_hand_built():
    belief = np.full((5, 5), grid.FREE, np.int8)
    belief[2, 2] = grid.UNKNOWN
    belief[0, 0] = grid.OCCUPIED
    expected = np.zeros((5, 5), bool)
    expected[1:4, 1:4] = True
    expected[2, 2] = False  # the unknown cell itself is not a frontier
    np.testing.assert_array_equal(np.asarray(frontiers.frontier_mask(jnp.asarray(belief), 8)), expected)
    expected[[1, 1, 3, 3], [1, 3, 1, 3]] = False  # the corner neighbours
    np.testing.assert_array_equal(np.asarray(frontiers.frontier_mask(jnp.asarray(belief))), expected)
    # the grid border is not unknown space
    assert not np.asarray(frontiers.frontier_mask(jnp.zeros((4, 4), jnp.int8))).any()


# -------------------------------------------------------------------------------- candidates
CFG = FrontierConfig()


def _find(belief, frontier, field, key, cfg=CFG):
    return frontiers.find_candidates(belief, frontier, field, key, cfg, RES, RANGE_M)


_find_jit = jax.jit(_find, static_argnums=4)


def scenario(seed, n=96, radius=None):
    rng = np.random.default_rng(seed)
    belief, start = explored_belief(rng, building(rng, n), radius or rng.uniform(20, 70))
    field = robot_field(belief, start)
    frontier = _mask(jnp.asarray(belief))
    return belief, start, frontier, field


@pytest.mark.parametrize("seed", range(5))
def test_candidates_are_reachable_frontier_cells_with_true_d_and_g(seed):
    belief, start, frontier, field = scenario(seed)
    c = _find_jit(jnp.asarray(belief), frontier, field, jax.random.key(seed))
    valid = np.asarray(c.valid)
    rc = np.asarray(c.rc)
    field = np.asarray(field)
    reach = np.asarray(frontier) & np.isfinite(field)
    assert valid.sum() >= 1
    assert valid[: valid.sum()].all()  # valid slots first
    for (r, col), ok, d, g, size in zip(
        rc, valid, np.asarray(c.distance), np.asarray(c.gain), np.asarray(c.size)
    ):
        if not ok:
            assert (r, col) == (0, 0) and np.isinf(d) and g == 0 and size == 0
            continue
        assert reach[r, col]
        assert d == pytest.approx(field[r, col] * RES, rel=1e-6)
        rows, cols = np.mgrid[: belief.shape[0], : belief.shape[1]]
        disc = (rows - r) ** 2 + (cols - col) ** 2 <= (RANGE_M / RES) ** 2 + 1e-9
        assert g == ((belief == grid.UNKNOWN) & disc).sum()
        assert size >= 1
    # no subsampling here: the sizes add up to the reachable frontier cells of non-noise boundaries
    assert np.asarray(c.size).sum() <= reach.sum()
    assert (
        np.asarray(c.size).sum() >= reach.sum() - 2 * CFG.k_max * 3
    )  # noise: boundaries under 0.3 m = 3 cells


def test_unreachable_boundary_is_not_a_candidate():
    belief = np.full((96, 96), grid.FREE, np.int8)
    belief[:, 48:50] = grid.OCCUPIED  # a wall the robot cannot pass
    belief[10:30, 80:88] = grid.UNKNOWN  # unknown space behind the wall
    belief[60:80, 4:12] = grid.UNKNOWN  # and on the robot's side
    start = np.array([40, 24], np.int32)
    field = robot_field(belief, start)
    c = _find_jit(jnp.asarray(belief), _mask(jnp.asarray(belief)), field, jax.random.key(0))
    valid = np.asarray(c.valid)
    assert valid.sum() == 1
    r, col = np.asarray(c.rc)[0]
    assert col < 48 and 59 <= r <= 80


def test_no_reachable_frontier_gives_no_candidates():
    belief = np.full((96, 96), grid.FREE, np.int8)
    belief[28:42, 68:82] = grid.OCCUPIED
    belief[30:40, 70:80] = grid.UNKNOWN  # an unknown pocket inside a closed box
    belief[31:39, 71:79] = grid.FREE  # ... with free cells inside (frontier, but unreachable)
    field = robot_field(belief, np.array([10, 10], np.int32))
    c = _find_jit(jnp.asarray(belief), _mask(jnp.asarray(belief)), field, jax.random.key(0))
    assert np.asarray(_mask(jnp.asarray(belief))).any()
    assert not np.asarray(c.valid).any()
    assert np.isinf(np.asarray(c.distance)).all()


def test_same_key_same_candidates_vmap_equals_loop_one_trace():
    scenes = [scenario(s) for s in (10, 11, 12)]
    beliefs = jnp.asarray(np.stack([s[0] for s in scenes]))
    masks = jnp.stack([s[2] for s in scenes])
    fields = jnp.stack([s[3] for s in scenes])
    keys = jax.random.split(jax.random.key(5), 3)

    @jax.jit
    @chex.assert_max_traces(n=1)
    def batched(b, m, f, k):
        # ``field_cell_m``: a field in other units (e.g. a coarser planning grid) scales d only.
        one = lambda *a: frontiers.find_candidates(*a, CFG, RES, RANGE_M, field_cell_m=0.25)
        return jax.vmap(one)(b, m, f, k)

    out = batched(beliefs, masks, fields, keys)
    batched(beliefs, masks, fields, keys)  # no retrace
    for i in range(3):
        one = _find_jit(beliefs[i], masks[i], fields[i], keys[i])
        for name in ("rc", "valid", "size", "gain"):
            np.testing.assert_array_equal(np.asarray(getattr(out, name))[i], np.asarray(getattr(one, name)))
        np.testing.assert_allclose(np.asarray(out.distance)[i], np.asarray(one.distance) * 2.5, rtol=1e-6)


def test_gain_radius():
    assert frontiers.gain_radius_cells(FrontierConfig(gain_radius_m=0.5), RES, RANGE_M) == pytest.approx(5.0)
    assert frontiers.gain_radius_cells(CFG, RES, RANGE_M) == pytest.approx(20.0)


def test_bad_inputs_raise():
    b = jnp.zeros((16, 16), jnp.int8)
    m = jnp.zeros((16, 16), bool)
    f = jnp.zeros((16, 16))
    key = jax.random.key(0)
    with pytest.raises(ValueError, match="frontier"):
        frontiers.find_candidates(b, jnp.zeros((8, 8), bool), f, key, CFG, RES, RANGE_M)
    with pytest.raises(ValueError, match="distance_field"):
        frontiers.find_candidates(b, m, jnp.zeros((8, 8)), key, CFG, RES, RANGE_M)
    with pytest.raises(ValueError, match="resolution"):
        frontiers.find_candidates(b, m, f, key, CFG, 0.0, RANGE_M)
    with pytest.raises(ValueError, match="sensor_range"):
        frontiers.find_candidates(b, m, f, key, CFG, RES, -1.0)
    with pytest.raises(ValueError, match="FrontierConfig"):
        frontiers.find_candidates(b, m, f, key, {"k_max": 3}, RES, RANGE_M)
