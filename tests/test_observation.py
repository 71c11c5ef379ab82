"""observation.py against a direct numpy transcription (loops over regions and pixels) and hand cases."""

import math

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxplore.config import ObservationConfig
from jaxplore.sim import observation as O
from jaxplore.sim.grid import FREE, OCCUPIED, UNKNOWN

CFG = ObservationConfig()
RES = 0.1  # belief cells of 0.1 m: the default 1 m regions are the paper's 10 x 10 cells


# --- the numpy transcription of section III-B1 -----------------------------------------------------


def vote_loops(belief, cfg, r=10):
    """Loop over ``r x r`` regions; pad with unknown; weighted
    counts in float64, ties occupied > open > unknown."""
    h, w = belief.shape
    hr, wr = math.ceil(h / r), math.ceil(w / r)
    out = np.zeros((hr, wr), np.int8)
    for i in range(hr):
        for j in range(wr):
            block = belief[i * r : (i + 1) * r, j * r : (j + 1) * r]
            n_occ = int(np.sum(block == OCCUPIED))
            n_free = int(np.sum(block == FREE))
            n_unk = r * r - n_occ - n_free  # cells beyond the grid edge count as unknown
            scores = [
                (cfg.w_occupied * n_occ, OCCUPIED),
                (cfg.w_open * n_free, FREE),
                (cfg.w_unknown * n_unk, UNKNOWN),
            ]
            best = max(s for s, _ in scores)
            out[i, j] = next(code for s, code in scores if s >= best - 1e-9)  # first = priority
    return out


def resize_loops(img, size):
    out = np.zeros((size, size), img.dtype)
    for p in range(size):
        for q in range(size):
            out[p, q] = img[
                int(np.floor((p + 0.5) * img.shape[0] / size)), int(np.floor((q + 0.5) * img.shape[1] / size))
            ]
    return out


def observe_loops(belief, robot, cands, valid, cfg, r=10):
    size = cfg.size
    h, w = belief.shape
    hp, wp = math.ceil(h / r) * r, math.ceil(w / r) * r
    codes = resize_loops(vote_loops(belief, cfg, r), size)
    obs = np.zeros((3, size, size), np.float32)
    value = {FREE: cfg.value_free, UNKNOWN: cfg.value_unknown, OCCUPIED: cfg.value_occupied}
    for p in range(size):
        for q in range(size):
            obs[0, p, q] = value[int(codes[p, q])]
    for (cr, cc), ok in zip(cands, valid):
        if ok and 0 <= cr < h and 0 <= cc < w:
            obs[1, int((cr + 0.5) * size / hp), int((cc + 0.5) * size / wp)] = 1.0
    rr, rc = min(max(robot[0], 0), h - 1), min(max(robot[1], 0), w - 1)
    obs[2, int((rr + 0.5) * size / hp), int((rc + 0.5) * size / wp)] = 1.0
    return obs


def random_belief(rng, shape, region=10):
    """Beliefs whose region mixes vary a lot, so every vote outcome (and near-ties) occurs."""
    h, w = shape
    hr, wr = math.ceil(h / region), math.ceil(w / region)
    p_occ = np.repeat(np.repeat(rng.uniform(0, 0.25, (hr, wr)), region, 0), region, 1)[:h, :w]
    p_free = np.repeat(np.repeat(rng.uniform(0, 1, (hr, wr)), region, 0), region, 1)[:h, :w]
    u = rng.uniform(size=shape)
    belief = np.full(shape, UNKNOWN, np.int8)
    belief[u < p_free * (1 - p_occ)] = FREE
    belief[u > 1 - p_occ] = OCCUPIED
    return belief


@pytest.fixture(scope="module")
def vote():
    return jax.jit(O.region_vote, static_argnames=("cfg", "resolution"))


@pytest.fixture(scope="module")
def downscale():
    return jax.jit(O.downscale_belief, static_argnames=("cfg", "resolution"))


@pytest.fixture(scope="module")
def observe():
    return jax.jit(O.observe, static_argnames=("cfg", "resolution"))


# --- region vote -----------------------------------------------------------------------------------


def region_of(counts, r=10):
    """A single r x r region with the given numbers of occupied / free cells (the rest unknown)."""
    cells = [OCCUPIED] * counts[0] + [FREE] * counts[1]
    cells += [UNKNOWN] * (r * r - len(cells))
    return np.array(cells, np.int8).reshape(r, r)


@pytest.mark.parametrize(
    "n_occ, n_free, want",
    [
        # 5 occupied + 95 open: 0.9 * 5 = 4.5 < 0.08 * 95 = 7.6 -> open (a few obstacle cells lose).
        (5, 95, FREE),
        # 9 occupied + 91 open: 8.1 > 7.28 -> occupied; 8 + 92: 7.2 < 7.36 -> open.
        (9, 91, OCCUPIED),
        (8, 92, FREE),
        # 8 occupied + 90 open + 2 unknown: 7.2 = 7.2, an exact tie -> occupied (tie-break).
        (8, 90, OCCUPIED),
        # 5 occupied + 95 unknown: 4.5 > 1.9 -> occupied.
        (5, 0, OCCUPIED),
        # 20 open + 80 unknown: 1.6 = 1.6, a tie -> open; 19 open + 81 unknown: 1.52 < 1.62 -> unknown.
        (0, 20, FREE),
        (0, 19, UNKNOWN),
        # 1 occupied among 99 unknown: 0.9 < 1.98 -> unknown.
        (1, 0, UNKNOWN),
        (0, 0, UNKNOWN),
    ],
)
def test_vote_hand_cases(vote, n_occ, n_free, want):
    block = region_of((n_occ, n_free))
    rng = np.random.default_rng(n_occ * 100 + n_free)
    block = rng.permutation(block.ravel()).reshape(10, 10)  # where the cells sit does not matter
    assert int(vote(jnp.asarray(block), cfg=CFG, resolution=RES)[0, 0]) == want
    assert int(vote_loops(block, CFG)[0, 0]) == want


def test_vote_pads_edges_with_unknown(vote):
    # A 13 x 13 grid of open cells: the corner region (10, 10) holds 3 x 3 = 9 real open cells and
    # 91 padded unknown ones: 0.72 < 1.82 -> unknown. The edge regions hold 30 open: 2.4 > 1.4 -> open.
    belief = np.full((13, 13), FREE, np.int8)
    got = np.asarray(vote(jnp.asarray(belief), cfg=CFG, resolution=RES))
    np.testing.assert_array_equal(got, [[FREE, FREE], [FREE, UNKNOWN]])


@pytest.mark.parametrize("shape", [(10, 10), (37, 53), (100, 100), (123, 77), (205, 205)])
def test_vote_matches_loops(vote, shape):
    rng = np.random.default_rng(shape[0] * 1000 + shape[1])
    belief = random_belief(rng, shape)
    want = vote_loops(belief, CFG)
    got = np.asarray(vote(jnp.asarray(belief), cfg=CFG, resolution=RES))
    assert got.dtype == np.int8
    np.testing.assert_array_equal(got, want)
    if want.size >= 20:
        assert len(np.unique(want)) == 3  # the test maps exercise every class


def test_vote_other_configs(vote):
    rng = np.random.default_rng(1)
    belief = random_belief(rng, (45, 50), region=4)
    for cfg, r in (
        (ObservationConfig(region_m=0.4, size=16), 4),  # 4 cells of 0.1 m
        (
            ObservationConfig(w_open=1 / 3, w_occupied=0.5, w_unknown=1 / 7),
            10,
        ),  # no small exact fraction: float path
        (ObservationConfig(w_open=1.0, w_occupied=1.0, w_unknown=1.0), 10),  # plain majority
    ):
        np.testing.assert_array_equal(
            np.asarray(vote(jnp.asarray(belief), cfg=cfg, resolution=RES)), vote_loops(belief, cfg, r)
        )
    # The same 0.4 m regions on cells of 0.2 m are 2 x 2 cells.
    np.testing.assert_array_equal(
        np.asarray(vote(jnp.asarray(belief), cfg=ObservationConfig(region_m=0.4), resolution=0.2)),
        vote_loops(belief, CFG, 2),
    )


# --- down-scaling and the observation ---------------------------------------------------------------


def test_nearest_indices_hand_cases():
    # 40 regions (a 40 m world) onto 64 pixels: pixel p shows floor((p + 0.5) * 40 / 64).
    idx = O.nearest_indices(40, 64)
    assert idx[0] == 0 and idx[1] == 0 and idx[2] == 1 and idx[63] == 39
    # 80 regions onto 64: floor((p + .5) * 1.25) = 0, 1, 3, ... skips region 2; none repeated.
    idx = O.nearest_indices(80, 64)
    assert list(idx[:3]) == [0, 1, 3] and idx[63] == 79 and len(set(idx)) == 64
    np.testing.assert_array_equal(O.nearest_indices(64, 64), np.arange(64))


@pytest.mark.parametrize("cells", [200, 205, 400, 600, 800])
def test_downscale_matches_loops(downscale, cells):
    rng = np.random.default_rng(cells)
    belief = random_belief(rng, (cells, cells))
    got = np.asarray(downscale(jnp.asarray(belief), cfg=CFG, resolution=RES))
    assert got.shape == (64, 64)
    np.testing.assert_array_equal(got, resize_loops(vote_loops(belief, CFG), 64))


@pytest.mark.parametrize("shape", [(200, 200), (205, 205), (400, 400), (123, 77), (800, 800)])
def test_observe_matches_loops(observe, shape):
    rng = np.random.default_rng(shape[0] + 7 * shape[1])
    belief = random_belief(rng, shape)
    k = 24
    cands = np.stack([rng.integers(-3, shape[0] + 3, k), rng.integers(-3, shape[1] + 3, k)], 1).astype(
        np.int32
    )
    valid = rng.uniform(size=k) < 0.7
    robot = np.array([rng.integers(0, shape[0]), rng.integers(0, shape[1])], np.int32)
    got = np.asarray(observe(jnp.asarray(belief), robot, cands, valid, cfg=CFG, resolution=RES))
    assert got.shape == (3, 64, 64) and got.dtype == np.float32
    np.testing.assert_array_equal(got, observe_loops(belief, robot, cands, valid, CFG))


def test_observe_hand_built(observe):
    # 400 x 400 cells (a 40 m world at 0.1 m): 40 x 40 regions, Hp = 400, pixel = floor((r + .5) * 64 / 400).
    belief = np.full((400, 400), FREE, np.int8)
    belief[0:10, 390:400] = OCCUPIED  # region (0, 39): lowest y, highest x
    belief[390:400, 0:10] = UNKNOWN  # region (39, 0): highest y, lowest x
    cands = np.array([[0, 0], [399, 399], [200, 100], [201, 101], [5, 5]], np.int32)
    valid = np.array([True, True, True, True, False])
    obs = np.asarray(
        observe(jnp.asarray(belief), np.array([100, 300], np.int32), cands, valid, cfg=CFG, resolution=RES)
    )
    # Pixel p shows region floor((p + .5) * 40 / 64): region 0 -> p = 0, 1 (1.5625 at p = 2 -> 1);
    # region 39 -> p = 62, 63 (61.5 * .625 = 38.4 -> 38 at p = 61).
    want = np.zeros((64, 64), np.float32)
    want[0:2, 62:64] = 1.0  # occupied, not flipped: image row 0 = lowest y
    want[62:64, 0:2] = 0.5  # unknown, at the image's highest rows
    np.testing.assert_array_equal(obs[0], want)
    # Candidates: (0, 0) -> (0, 0); (399, 399) -> (63, 63); (200, 100) -> (32, 16);
    # (201, 101) -> floor(201.5 * .16) = 32, floor(101.5 * .16) = 16: the same pixel; (5, 5) invalid.
    assert set(zip(*np.nonzero(obs[1]))) == {(0, 0), (63, 63), (32, 16)}
    assert obs[1].max() == 1.0
    # Robot (100, 300) -> (floor(100.5 * .16), floor(300.5 * .16)) = (16, 48).
    assert list(zip(*np.nonzero(obs[2]))) == [(16, 48)]


def test_candidate_in_a_skipped_region_is_still_drawn(observe):
    # 800 cells (an 80 m world): 80 regions onto 64 pixels, so the image never shows region 2
    # (cells 20..29), but a candidate at cell 25 still lands in pixel floor(25.5 * 64 / 800) = 2.
    assert 2 not in O.nearest_indices(80, 64)
    belief = np.full((800, 800), FREE, np.int8)
    cand = np.array([[25, 25]], np.int32)
    obs = np.asarray(
        observe(
            jnp.asarray(belief),
            np.array([400, 400], np.int32),
            cand,
            np.array([True]),
            cfg=CFG,
            resolution=RES,
        )
    )
    assert obs[1, 2, 2] == 1.0 and obs[1].sum() == 1.0


def test_robot_outside_is_clipped(observe):
    belief = np.full((200, 200), FREE, np.int8)
    obs = np.asarray(
        observe(
            jnp.asarray(belief),
            np.array([-5, 999], np.int32),
            np.zeros((1, 2), np.int32),
            np.array([False]),
            cfg=CFG,
            resolution=RES,
        )
    )
    assert list(zip(*np.nonzero(obs[2]))) == [(0, 63)] and obs[1].sum() == 0.0


def test_custom_encoding():
    cfg = ObservationConfig(value_free=-1.0, value_unknown=0.0, value_occupied=1.0, size=8)
    belief = np.full((80, 80), UNKNOWN, np.int8)
    belief[:40] = FREE
    obs = np.asarray(
        O.observe(
            jnp.asarray(belief), np.array([0, 0]), np.zeros((0, 2), np.int32), np.zeros(0, bool), cfg, RES
        )
    )
    np.testing.assert_array_equal(obs[0, :4], -1.0)
    np.testing.assert_array_equal(obs[0, 4:], 0.0)


# --- compilation ------------------------------------------------------------------------------------


def test_jit_vmap_and_one_trace_per_shape():
    rng = np.random.default_rng(4)
    batched = jax.jit(jax.vmap(O.observe, in_axes=(0, 0, 0, 0, None, None)), static_argnums=(4, 5))
    for shape in [(120, 120), (95, 95)]:
        chex.clear_trace_counter()  # chex keys its counter by the function's source: reset per shape
        traced = jax.jit(chex.assert_max_traces(O.observe, n=1), static_argnames=("cfg", "resolution"))
        b, k = 3, 8
        beliefs = np.stack([random_belief(rng, shape) for _ in range(b)])
        robots = rng.integers(0, shape[0], (b, 2)).astype(np.int32)
        cands = rng.integers(0, shape[0], (b, k, 2)).astype(np.int32)
        valid = rng.uniform(size=(b, k)) < 0.5
        out = np.asarray(batched(beliefs, robots, cands, valid, CFG, RES))
        for i in range(b):
            one = np.asarray(
                traced(beliefs[i], robots[i], cands[i], valid[i], cfg=CFG, resolution=RES)
            )  # same shape: no retrace
            np.testing.assert_array_equal(out[i], one)
            np.testing.assert_array_equal(one, observe_loops(beliefs[i], robots[i], cands[i], valid[i], CFG))


def test_bad_input():
    with pytest.raises(ValueError, match="2-D"):
        O.downscale_belief(jnp.zeros(10, jnp.int8), CFG, RES)
    with pytest.raises(ValueError, match="candidate_rc"):
        O.observe(
            jnp.zeros((20, 20), jnp.int8),
            jnp.zeros(2, jnp.int32),
            jnp.zeros((3, 3), jnp.int32),
            jnp.zeros(3, bool),
            CFG,
            RES,
        )
    with pytest.raises(ValueError, match="candidate_valid"):
        O.observe(
            jnp.zeros((20, 20), jnp.int8),
            jnp.zeros(2, jnp.int32),
            jnp.zeros((3, 2), jnp.int32),
            jnp.zeros(4, bool),
            CFG,
            RES,
        )
    with pytest.raises(ValueError, match=">= 0"):
        O.region_vote(jnp.zeros((20, 20), jnp.int8), ObservationConfig(w_open=-0.1), RES)
    with pytest.raises(ValueError, match="all 0"):
        O.region_vote(
            jnp.zeros((20, 20), jnp.int8), ObservationConfig(w_open=0.0, w_occupied=0.0, w_unknown=0.0), RES
        )
