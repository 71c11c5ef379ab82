"""Configs are resolution-independent: the same belief at 0.1 m and at 0.2 m cells gives the same
candidates and the same observation, up to the rounding of its cells.

The 0.2 m belief is the 2 x 2 conservative reduction of the 0.1 m one (numpy, below): occupied if
any of the four cells is, free only if all four are, else unknown - what a robot's map reduced to
a coarser grid looks like (``jaxplore.bridge.explorer.reduce_to_planning_grid``).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from jaxplore.config import EnvConfig, FrontierConfig, ObservationConfig
from jaxplore.sim import frontiers, grid, planning
from jaxplore.sim import observation as O

RANGE_M = 2.0  # gain radius: a short laser keeps the gain windows small


# ------------------------------------------------------------------------------ the scene
def rooms_belief() -> tuple[np.ndarray, np.ndarray]:
    """A half-explored floor at 0.1 m: ``(int8[160, 160] belief, int32[2] robot cell)``.

    16 x 16 m, walls 0.2 m thick on even cells. Three southern rooms A | B | C (x 1.2-6, 6.2-11,
    11.2-15.8 m; y < 8 m): A (the robot's, with a box) and B are known, C only within 0.8 m of its
    door from B (an arc of scan range, not cell-aligned). The frontier boundaries: two 1 m doors
    from A to the unknown north 0.8 m apart, one from B, the arc in C, and a 0.5 m breach in A's
    west wall to the unknown beyond it (5 cells at 0.1 m, 2 at 0.2 m).
    """
    n = 160
    occ = np.zeros((n, n), bool)
    occ[:2, :] = occ[-2:, :] = occ[:, :2] = occ[:, -2:] = True
    occ[80:82, :] = True  # the wall between south and north
    occ[:80, 10:12] = occ[:80, 60:62] = occ[:80, 110:112] = True  # west of A, A | B, B | C
    occ[40:45, 10:12] = False  # the breach
    occ[30:40, 60:62] = False  # door A-B
    occ[50:60, 110:112] = False  # door B-C
    occ[80:82, 20:30] = occ[80:82, 38:48] = False  # two doors from A to the north, 0.8 m apart
    occ[80:82, 90:100] = False  # door from B to the north
    occ[14:20, 36:44] = True  # a box in A
    rows, cols = np.mgrid[:n, :n]
    known = np.zeros((n, n), bool)
    known[:82, 10:112] = True  # A and B with their walls and doorways
    known |= (np.hypot(rows - 54.5, cols - 111.5) <= 8.0) & (cols >= 110)  # C near its door
    belief = np.where(known, np.where(occ, grid.OCCUPIED, grid.FREE), grid.UNKNOWN).astype(np.int8)
    return belief, np.array([50, 20], np.int32)


def coarsen(belief: np.ndarray, f: int = 2) -> np.ndarray:
    """int8[H / f, W / f]: the conservative f x f reduction (module docstring)."""
    h, w = belief.shape
    blocks = belief.reshape(h // f, f, w // f, f)
    occupied = (blocks == grid.OCCUPIED).any(axis=(1, 3))
    free = (blocks == grid.FREE).all(axis=(1, 3))
    return np.where(occupied, grid.OCCUPIED, np.where(free, grid.FREE, grid.UNKNOWN)).astype(np.int8)


def candidates_at(belief: np.ndarray, robot_rc: np.ndarray, res: float, cfg, key=0):
    """numpy dict of the valid candidates: ``xy`` (m, cell centres), ``gain``, ``size``, ``distance`` (m)."""
    # Passable = known free (no inflation: the robot's size is another test's business).
    field = planning.distance_field(jnp.asarray(belief == grid.FREE), jnp.asarray(robot_rc))
    mask = frontiers.frontier_mask(jnp.asarray(belief))
    c = jax.device_get(_find(jnp.asarray(belief), mask, field, jax.random.key(key), cfg, res))
    valid = np.asarray(c.valid)
    return {
        "xy": (np.asarray(c.rc)[valid][:, ::-1] + 0.5) * res,
        "gain": np.asarray(c.gain)[valid].astype(float),
        "size": np.asarray(c.size)[valid].astype(float),
        "distance": np.asarray(c.distance)[valid].astype(float),
    }


def _find_impl(belief, mask, field, key, cfg, res):
    return frontiers.find_candidates(belief, mask, field, key, cfg, res, RANGE_M)


_find = jax.jit(_find_impl, static_argnums=(4, 5))


def match(fine: dict, coarse: dict) -> dict:
    """The pairing of the two candidate sets with the least total offset, and how far apart they are.

    Returns metres (``offset``: per pair), square metres (gain as unknown area), metres of frontier
    (size times the resolution) and path metres, each as the largest relative or absolute gap.
    """
    cost = np.linalg.norm(fine["xy"][:, None, :] - coarse["xy"][None, :, :], axis=-1)
    i, j = linear_sum_assignment(cost)
    gain_f, gain_c = fine["gain"][i] * 0.1**2, coarse["gain"][j] * 0.2**2
    len_f, len_c = fine["size"][i] * 0.1, coarse["size"][j] * 0.2
    return {
        "pairs": len(i),
        "offset_m": cost[i, j],
        "gain_rel": np.abs(gain_c - gain_f) / np.maximum(gain_f, 1e-9),
        "length_rel": np.abs(len_c - len_f) / np.maximum(len_f, 1e-9),
        "distance_m": np.abs(coarse["distance"][j] - fine["distance"][i]),
    }


# --------------------------------------------------------------------------- candidates
@pytest.fixture(scope="module")
def both_resolutions():
    belief, robot = rooms_belief()
    fine = candidates_at(belief, robot, 0.1, FrontierConfig())
    coarse = candidates_at(coarsen(belief), robot // 2, 0.2, FrontierConfig())
    return fine, coarse


def test_the_scene_has_the_boundaries_it_was_built_for(both_resolutions):
    fine, _ = both_resolutions
    # One candidate per boundary (they are short and far apart, so k-means keeps them whole).
    want = np.array([[2.5, 8.15], [4.3, 8.15], [9.5, 8.15], [12.0, 5.5], [1.05, 4.25]])  # doors, arc, breach
    assert len(fine["xy"]) == len(want)
    near = np.linalg.norm(fine["xy"][:, None] - want[None], axis=-1).min(axis=0)
    assert near.max() <= 0.7, near


def test_same_candidates_at_0_1_and_0_2_m(both_resolutions):
    fine, coarse = both_resolutions
    assert len(coarse["xy"]) == len(fine["xy"])
    m = match(fine, coarse)
    assert m["pairs"] == len(fine["xy"])
    # Each 0.2 m candidate lies within about a block (0.4 m) of one at 0.1 m (measured: 0.16 m at
    # most; with the old counts of cells, 0.8 m blocks and a 0.6 m noise threshold at 0.2 m, the two
    # close doors were one candidate and the breach none: 3 candidates for 5) ...
    assert m["offset_m"].max() <= 0.45, m["offset_m"]
    # ... sees the same unknown area within its gain radius (cells times the cell area: 3 % apart),
    # has about the same boundary length (cells times the resolution: the reduction shortens the
    # breach from 0.5 to 0.4 m) and path distance (0.1 m apart).
    assert m["gain_rel"].max() <= 0.10, m["gain_rel"]
    assert m["length_rel"].max() <= 0.25, m["length_rel"]
    assert m["distance_m"].max() <= 0.3, m["distance_m"]


def test_derived_cell_counts_follow_the_resolution():
    cfg = FrontierConfig()
    assert (cfg.block_cells(0.1), cfg.block_cells(0.2), cfg.block_cells(0.05), cfg.block_cells(1.0)) == (
        4,
        2,
        8,
        1,
    )
    assert cfg.block_cells(0.15) == 3  # 2.67 cells rounds to 3
    assert cfg.min_boundary_cells(0.1) == pytest.approx(3.0, rel=1e-5)
    assert cfg.min_boundary_cells(0.2) == pytest.approx(1.5, rel=1e-5)
    assert cfg.min_boundary_cells(0.1) <= 3.0  # a boundary exactly 0.3 m long is kept
    assert cfg.max_points == 512  # 204.8 m of 0.4 m blocks, at any resolution
    assert FrontierConfig(link_m=0.8, max_frontier_length_m=409.6).max_points == 512
    assert FrontierConfig(max_frontier_length_m=204.9).max_points == 513
    obs = ObservationConfig()
    assert [obs.cells_per_region(r) for r in (0.05, 0.1, 0.2, 0.25, 0.5, 1.0)] == [20, 10, 5, 4, 2, 1]
    # EnvConfig built directly at 0.2 m now has 1 m observation regions (5 cells), no adaptation.
    env = EnvConfig(resolution_m=0.2)
    assert env.observation.cells_per_region(env.resolution_m) == 5
    assert env.frontier.block_cells(env.resolution_m) == 2


# -------------------------------------------------------------------------- observation
_observe = jax.jit(O.observe, static_argnums=(4, 5))
_vote = jax.jit(O.region_vote, static_argnums=(1, 2))


def test_block_world_gives_the_identical_picture():
    # A belief whose classes are constant on 1 m squares: every region is one class at either
    # resolution, so the two pictures are equal exactly.
    rng = np.random.default_rng(3)
    codes = rng.choice(
        np.array([grid.FREE, grid.OCCUPIED, grid.UNKNOWN], np.int8), size=(16, 16), p=[0.6, 0.2, 0.2]
    )
    fine = np.kron(codes, np.ones((10, 10), np.int8)).astype(np.int8)
    coarse = coarsen(fine)
    np.testing.assert_array_equal(coarse, np.kron(codes, np.ones((5, 5), np.int8)))
    cfg = ObservationConfig()
    cands_fine = np.array([[12, 31], [87, 140], [151, 3], [60, 60]], np.int32)
    valid = np.array([True, True, True, False])
    a = np.asarray(_observe(jnp.asarray(fine), np.array([40, 121], np.int32), cands_fine, valid, cfg, 0.1))
    b = np.asarray(
        _observe(jnp.asarray(coarse), np.array([20, 60], np.int32), cands_fine // 2, valid, cfg, 0.2)
    )
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(
        a[0].reshape(16, 4, 16, 4)[:, 0, :, 0],
        np.vectorize({grid.FREE: 0.0, grid.UNKNOWN: 0.5, grid.OCCUPIED: 1.0}.get)(codes),
    )  # 16 regions onto 64 pixels: 4 each
    # A cell's pixel holds its centre; the 0.2 m cell's centre is up to 0.05 m off the 0.1 m one's.
    for ch in (1, 2):
        pa, pb = np.argwhere(a[ch]), np.argwhere(b[ch])
        assert len(pa) == len(pb) and np.abs(pa - pb).max() <= 1


def test_rooms_give_the_same_picture_up_to_vote_rounding():
    belief, robot = rooms_belief()
    coarse = coarsen(belief)
    cfg = ObservationConfig()
    va = np.asarray(_vote(jnp.asarray(belief), cfg, 0.1))
    vb = np.asarray(_vote(jnp.asarray(coarse), cfg, 0.2))
    assert va.shape == vb.shape == (16, 16)
    # A 1 m region of one class at 0.1 m is the same class at 0.2 m: only mixed regions may differ.
    blocks = belief.reshape(16, 10, 16, 10)
    uniform = (blocks == blocks[:, :1, :, :1]).all(axis=(1, 3))
    np.testing.assert_array_equal(va[uniform], vb[uniform])
    agree = np.mean(va == vb)
    assert agree >= 0.9, agree
    a = np.asarray(
        _observe(jnp.asarray(belief), robot, np.zeros((1, 2), np.int32), np.zeros(1, bool), cfg, 0.1)
    )
    b = np.asarray(
        _observe(jnp.asarray(coarse), robot // 2, np.zeros((1, 2), np.int32), np.zeros(1, bool), cfg, 0.2)
    )
    assert np.mean(a[0] == b[0]) >= 0.9
    assert np.abs(np.argwhere(a[2]) - np.argwhere(b[2])).max() <= 1


def test_region_not_a_multiple_of_the_resolution_raises():
    belief = jnp.zeros((30, 30), jnp.int8)
    with pytest.raises(ValueError, match="region_m .* whole multiple .* 0.3"):
        O.region_vote(belief, ObservationConfig(), 0.3)
    with pytest.raises(ValueError, match="region_m"):
        O.observe(
            belief,
            jnp.zeros(2, jnp.int32),
            jnp.zeros((1, 2), jnp.int32),
            jnp.zeros(1, bool),
            ObservationConfig(),
            0.15,
        )
    with pytest.raises(ValueError, match="region_m"):
        ObservationConfig(region_m=0.1).cells_per_region(0.3)  # less than one cell
    with pytest.raises(ValueError, match="resolution"):
        ObservationConfig().cells_per_region(0.0)
