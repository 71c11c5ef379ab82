"""The world generator, the explorable area and coverage, against independent references.

Generated worlds are small (20 m at 0.25 m: 80 x 80 cells) and share one compiled generator; the
explorable area is checked against a scipy reference built here (erosion + connected components of
an explicit 8-neighbour graph without corner cutting).
"""

from __future__ import annotations

import hashlib

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from jaxplore import EnvConfig, WorldConfig
from jaxplore.sim import grid
from jaxplore.sim.worlds import (
    World,
    coverage,
    explorable_mask,
    generate,
    generate_batch,
    generator,
    sample_start,
)
from reference_body import clearance as clearance_to_obstacles
from reference_body import footprint_structure

CFG = EnvConfig(size_m=20.0, resolution_m=0.25)
RES = CFG.resolution_m


# ---------------------------------------------------------------- references written for the tests


def components_no_corner_cutting(passable: np.ndarray) -> np.ndarray:
    """int[H, W] component labels (-1 off the passable set) of the 8-neighbour graph in which a
    diagonal step needs both orthogonal neighbours passable."""
    h, w = passable.shape
    index = np.arange(h * w).reshape(h, w)
    rows, cols = [], []
    for dr, dc in [(0, 1), (1, 0), (1, 1), (1, -1)]:
        a = np.zeros_like(passable)
        r0, r1 = 0, h - dr
        c0, c1 = max(0, -dc), w - max(0, dc)
        a[r0:r1, c0:c1] = passable[r0:r1, c0:c1] & passable[r0 + dr : r1 + dr, c0 + dc : c1 + dc]
        if dr and dc:
            a[r0:r1, c0:c1] &= passable[r0 + dr : r1 + dr, c0:c1] & passable[r0:r1, c0 + dc : c1 + dc]
        src = index[a]
        rows.append(src)
        cols.append(src + dr * w + dc)
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(h * w, h * w))
    _, labels = connected_components(graph, directed=False)
    labels = labels.reshape(h, w)
    return np.where(passable, labels, -1)


def reference_explorable(occupied: np.ndarray, start_rc, radius_cells: float) -> np.ndarray:
    """The explorable area as the module docstring defines it, with scipy."""
    free = ~occupied
    disc = footprint_structure(radius_cells)
    centres = ndimage.binary_erosion(free, structure=disc, border_value=0)
    labels = components_no_corner_cutting(centres)
    r, c = start_rc
    if not centres[r, c]:
        return np.zeros_like(occupied)
    reach = labels == labels[r, c]
    swept = ndimage.binary_dilation(reach, structure=disc) & free
    bound = occupied & ndimage.binary_dilation(swept, structure=np.ones((3, 3), bool))
    return swept | bound


def start_rc(start) -> tuple[int, int]:
    start = np.asarray(start)
    return int(np.floor(start[1] / RES)), int(np.floor(start[0] / RES))


# ---------------------------------------------------------------- one compiled generator for all tests


@pytest.fixture(scope="module")
def gen():
    """``generate`` for CFG, compiled once; retracing raises (``chex.assert_max_traces``)."""
    return jax.jit(chex.assert_max_traces(lambda key: generate(key, CFG), n=1))


@pytest.fixture(scope="module")
def worlds(gen):
    """Eight worlds as numpy, with their keys."""
    keys = jax.random.split(jax.random.PRNGKey(7), 8)
    return keys, [jax.tree.map(np.asarray, gen(k)) for k in keys]


def test_one_compile_for_many_keys(gen):
    for seed in range(4):
        jax.block_until_ready(gen(jax.random.PRNGKey(100 + seed)))  # a second trace would raise


def test_world_shapes_and_dtypes(worlds):
    _, ws = worlds
    for w in ws:
        assert isinstance(w, World)
        assert w.occupied.shape == CFG.shape and w.occupied.dtype == bool
        assert w.explorable.shape == CFG.shape and w.explorable.dtype == bool
        assert w.start.shape == (3,) and w.start.dtype == np.float32


def test_deterministic_per_key(gen, worlds):
    keys, ws = worlds
    again = jax.tree.map(np.asarray, gen(keys[3]))
    for a, b in zip(jax.tree.leaves(again), jax.tree.leaves(ws[3])):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(ws[0].occupied, ws[1].occupied)


def test_batch_equals_loop(worlds):
    keys, ws = worlds
    batch = jax.tree.map(np.asarray, generate_batch(keys[:3], CFG))
    for i in range(3):
        for a, b in zip(jax.tree.leaves(batch), jax.tree.leaves(ws[i])):
            np.testing.assert_array_equal(a[i], b)


# The generator's output for the eight ``worlds`` as of issue 16 (the same before and after its
# rewrite of ``_partition``): sha256 of each world's occupied, explorable and start (x, y) bytes, and
# the start yaws in radians.
PINNED_WORLDS_SHA256 = "12a917733e0a90370a50f6d61d8990439715071dcbef383625d4300854929d22"
PINNED_YAWS = [
    -0.22080636,
    -1.97144437,
    1.73962903,
    -1.48426628,
    0.0937129,
    2.75527382,
    -1.54195094,
    1.99965942,
]


@pytest.mark.skipif(jax.default_backend() != "cpu", reason="pinned on the CPU backend the studies ran on")
def test_generator_output_is_pinned(worlds):
    """The generator's output, bit for bit: the studies' per-world data come from these worlds, so a
    change here (a reordered draw, another float expression) must be deliberate, not a side effect.
    Update the pin only with a change that means to make new worlds (and then rerun the studies).

    The yaw ``-pi + 2 pi u`` is compared to 1e-6 rad: whether LLVM contracts it into a fused
    multiply-add depends on the XLA CPU optimisation level (``--xla_backend_optimization_level=0``
    moves some yaws by a float32 ulp or two), and the suite may compile at another level than the
    studies (which run at the default)."""
    _, ws = worlds
    digest = hashlib.sha256()
    for w in ws:
        for a in (w.occupied, w.explorable, w.start[:2]):
            digest.update(np.ascontiguousarray(a).tobytes())
    assert digest.hexdigest() == PINNED_WORLDS_SHA256
    np.testing.assert_allclose([w.start[2] for w in ws], PINNED_YAWS, rtol=0, atol=1e-6)


@pytest.mark.slow
def test_vmap_of_generate_equals_loop(gen, worlds):
    keys, ws = worlds
    batch = jax.tree.map(np.asarray, jax.vmap(gen)(keys[3:5]))
    for i in range(2):
        for a, b in zip(jax.tree.leaves(batch), jax.tree.leaves(ws[3 + i])):
            np.testing.assert_array_equal(a[i], b)


def test_outer_walls_closed(worlds):
    _, ws = worlds
    t = max(1, round(CFG.world.wall_thickness_m / RES))
    for w in ws:
        occ = w.occupied
        assert occ[:t].all() and occ[-t:].all() and occ[:, :t].all() and occ[:, -t:].all()


def test_start_free_with_clearance_and_explorable(worlds):
    _, ws = worlds
    clearance = (CFG.robot_radius_m + CFG.world.start_clearance_m) / RES
    for w in ws:
        r, c = start_rc(w.start)
        assert -np.pi <= w.start[2] < np.pi
        # The body plus the clearance touches no obstacle cell (each counted as its square).
        assert clearance_to_obstacles(np.asarray(w.occupied), np.array([[r + 0.5, c + 0.5]]))[0] > clearance
        # The start lies on a cell centre.
        np.testing.assert_allclose(w.start[:2], [(c + 0.5) * RES, (r + 0.5) * RES], atol=1e-5)
        assert w.explorable[r, c]


def test_explorable_matches_scipy_reference(worlds):
    _, ws = worlds
    radius = CFG.robot_radius_m / RES
    for w in ws:
        expected = reference_explorable(w.occupied, start_rc(w.start), radius)
        np.testing.assert_array_equal(w.explorable, expected)


def test_start_in_largest_region_and_world_mostly_reachable(worlds):
    _, ws = worlds
    radius = CFG.robot_radius_m / RES
    for w in ws:
        centres = ndimage.binary_erosion(~w.occupied, structure=footprint_structure(radius), border_value=0)
        labels = components_no_corner_cutting(centres)
        sizes = np.bincount(labels[labels >= 0])
        r, c = start_rc(w.start)
        assert sizes[labels[r, c]] == sizes.max()
        # Clutter never cuts off most of the building: doors and corridor lanes stay clear.
        assert sizes.max() >= 0.8 * centres.sum()


def test_clutter_present_but_not_overwhelming(worlds):
    _, ws = worlds
    n = CFG.grid_cells
    interior = slice(2, n - 2)
    fractions = [w.occupied[interior, interior].mean() for w in ws]
    assert 0.04 < np.mean(fractions) < 0.4


def test_without_clutter_every_room_is_connected():
    # Walls, doorways and collapse gaps only: every free cell must be reachable (each split wall
    # has a doorway and no later wall blocks one). At 0.25 m the 0.18 m robot disc is one cell, so
    # reachability is connectivity of the free cells.
    cfg = CFG.replace(world=WorldConfig(clutter_density=0.0, breach_prob=0.5))
    structure = jax.jit(jax.vmap(lambda key: generator._occupancy(key, cfg)[0]))
    for occ in np.asarray(structure(jax.random.split(jax.random.PRNGKey(3), 12))):
        assert occ[2:-2, 2:-2].mean() > 0.01  # interior walls exist
        labels = components_no_corner_cutting(~occ)
        assert len(np.unique(labels[labels >= 0])) == 1


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_property_start_valid_and_explorable_consistent(gen, seed):
    w = jax.tree.map(np.asarray, gen(jax.random.PRNGKey(seed)))
    r, c = start_rc(w.start)
    assert not w.occupied[r, c]
    assert w.explorable[r, c]
    # Explorable free cells are free; explorable occupied cells touch explorable free ones.
    free_ex = w.explorable & ~w.occupied
    bound = w.explorable & w.occupied
    assert not (bound & ~ndimage.binary_dilation(free_ex, structure=np.ones((3, 3), bool))).any()
    assert free_ex.sum() > 0.5 * (~w.occupied).sum()


def test_generate_rejects_bad_config():
    with pytest.raises(ValueError, match="EnvConfig"):
        generate(jax.random.PRNGKey(0), "40 m")
    tiny = EnvConfig(size_m=2.0, resolution_m=0.25, robot_radius_m=1.0)
    with pytest.raises(ValueError, match="too small"):
        generate(jax.random.PRNGKey(0), tiny)
    with pytest.raises(ValueError, match="room_min_m"):
        generate(jax.random.PRNGKey(0), CFG.replace(world=WorldConfig(room_min_m=1.0, door_width_m=1.2)))


def test_sample_start_from_given_uniforms_hand_case():
    # 12 x 12 cells of 1 m, a wall down column 3: robot centres (radius 0.4 m: the cell itself) are
    # 20 cells left of it and 70 right. Uniform 0 picks the first candidate cell in row-major order:
    # try 1 takes (1, 1) on the left (20 of 90 centres is not more than half, so it tries again),
    # try 2 the first cell no region reached yet, (1, 4) on the right; the larger region wins.
    occupied = np.ones((12, 12), bool)
    occupied[1:11, 1:11] = False
    occupied[:, 3] = True
    right = ~occupied & (np.arange(12)[None, :] > 3)
    for tries, want_xy, want_reach in [(1, (1.5, 1.5), ~occupied & ~right), (2, (4.5, 1.5), right)]:
        u = jnp.array([0.0] * tries + [0.5])  # the last uniform is the yaw's: -pi + 2 pi 0.5 = 0
        start, reach = sample_start(None, occupied, 1.0, 0.4, 0.0, tries, uniforms=u)
        np.testing.assert_array_equal(np.asarray(start), np.array([*want_xy, 0.0], np.float32))
        np.testing.assert_array_equal(np.asarray(reach), want_reach)


def test_sample_start_rejects_bad_draws():
    occupied = np.zeros((8, 8), bool)
    with pytest.raises(ValueError, match="key or uniforms"):
        sample_start(None, occupied, 1.0, 0.4, 0.0, 2)
    with pytest.raises(ValueError, match=r"shape \(3,\) for 2 tries"):
        sample_start(None, occupied, 1.0, 0.4, 0.0, 2, uniforms=jnp.zeros(2))


def test_world_config_validates():
    with pytest.raises(ValueError, match="corridor_prob"):
        WorldConfig(corridor_prob=1.5)
    with pytest.raises(ValueError, match="breach"):
        WorldConfig(breach_min_m=1.0, breach_max_m=0.5)


def test_clutter_density_knob():
    # More density, more clutter items; and the painted clutter covers about the density asked for.
    slots = [
        generator._clutter_slots(CFG.replace(world=WorldConfig(clutter_density=d)))[:2]
        for d in (0.0, 0.05, 0.2)
    ]
    assert slots[0] == (0.0, 0.0) and all(a < b for a, b in zip(slots[1], slots[2]))
    cfg = CFG.replace(world=WorldConfig(clutter_density=0.2, clutter_variation=0.0))
    lay = generator._Layout.of(cfg)
    _, _, n_boxes, n_rubble = generator._clutter_slots(cfg)

    def paint_one(key):
        u = jax.random.uniform(key, (1 + 5 * n_boxes + 9 * n_rubble,))
        return generator._clutter(
            u[0], u[1 : 1 + 5 * n_boxes].reshape(-1, 5), u[1 + 5 * n_boxes :].reshape(-1, 9), lay, cfg
        )

    paint = jax.jit(jax.vmap(paint_one))
    covered = np.asarray(paint(jax.random.split(jax.random.PRNGKey(1), 4))).mean(axis=(1, 2))
    assert np.all((0.5 * 0.2 < covered) & (covered < 1.5 * 0.2))  # overlaps lower it, rounding raises it


# ---------------------------------------------------------------- explorable_mask on random grids


@pytest.fixture(scope="module")
def mask_fn():
    return explorable_mask  # jit-compiled, resolution and radius static


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), density=st.floats(0.02, 0.3))
def test_explorable_mask_matches_reference_on_random_grids(mask_fn, seed, density):
    rng = np.random.default_rng(seed)
    occupied = rng.random((40, 40)) < density
    occupied |= ndimage.binary_dilation(rng.random((40, 40)) < density / 8, iterations=2)
    free = np.argwhere(~occupied)
    rc = free[rng.integers(len(free))]
    start = np.array([(rc[1] + 0.5) * 0.1, (rc[0] + 0.5) * 0.1, 0.3], np.float32)
    got = np.asarray(mask_fn(jnp.asarray(occupied), jnp.asarray(start), resolution=0.1, robot_radius_m=0.18))
    np.testing.assert_array_equal(got, reference_explorable(occupied, rc, 1.8))


def test_explorable_mask_hand_cases(mask_fn):
    # Two rooms joined by a gap one cell wide: a robot of radius 0 passes, radius 0.18 m does not.
    occ = np.zeros((40, 40), bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[:, 20] = True
    occ[10, 20] = False
    start = jnp.array([0.55, 0.55, 0.0])
    wide = np.asarray(mask_fn(jnp.asarray(occ), start, resolution=0.1, robot_radius_m=0.0))
    assert wide.all()  # every free cell, and every wall cell touches free space here
    narrow = np.asarray(mask_fn(jnp.asarray(occ), start, resolution=0.1, robot_radius_m=0.18))
    assert narrow[:, :20].any() and not (narrow[:, 22:] & ~occ[:, 22:]).any()
    # The unreachable right room's free cells do not count; the dividing wall bounds the left room.
    assert narrow[5, 20] and not narrow[5, 25]
    # A start in an obstacle gives nothing.
    assert not np.asarray(
        mask_fn(jnp.asarray(occ), jnp.array([2.05, 2.05, 0.0]), resolution=0.1, robot_radius_m=0.18)
    ).any()


# ---------------------------------------------------------------- coverage


def test_coverage_hand_computed():
    explorable = np.array([[1, 1, 0], [0, 1, 1]], bool)
    belief = np.array([[0, -1, 100], [100, 100, -1]], np.int8)
    # Known explorable cells: (0,0) free and (1,1) occupied -> 2 of 4. (0,2), (1,0) are known but
    # not explorable, so they add nothing.
    assert float(coverage(belief, explorable)) == pytest.approx(0.5)
    assert float(coverage(belief != grid.UNKNOWN, explorable)) == pytest.approx(0.5)
    assert float(coverage(np.full((2, 3), -1, np.int8), explorable)) == 0.0
    assert float(coverage(np.zeros((2, 3), np.int8), explorable)) == 1.0
    assert float(coverage(belief, np.zeros((2, 3), bool))) == 0.0
    batch = coverage(np.stack([belief, np.zeros_like(belief)]), np.stack([explorable, explorable]))
    np.testing.assert_allclose(np.asarray(batch), [0.5, 1.0])


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_coverage_matches_numpy(seed):
    rng = np.random.default_rng(seed)
    explorable = rng.random((17, 23)) < 0.6
    belief = rng.choice(np.array([-1, 0, 100], np.int8), size=(17, 23))
    expected = ((belief != -1) & explorable).sum() / max(explorable.sum(), 1)
    assert float(coverage(belief, explorable)) == pytest.approx(expected, abs=1e-6)
