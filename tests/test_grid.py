"""grid.py against plain-Python references: BFS flood fill, disc dilation, coordinates."""

from collections import deque

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import ndimage

from jaxplore.sim import grid


def bfs_fill(passable: np.ndarray, seeds: np.ndarray) -> np.ndarray:
    """8-connected BFS, a diagonal step needs both orthogonal neighbours passable."""
    h, w = passable.shape
    out = np.zeros_like(passable)
    queue = deque()
    for r, c in zip(*np.nonzero(seeds & passable)):
        out[r, c] = True
        queue.append((r, c))
    while queue:
        r, c = queue.popleft()
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                rr, cc = r + dr, c + dc
                if (dr, dc) == (0, 0) or not (0 <= rr < h and 0 <= cc < w):
                    continue
                if not passable[rr, cc] or out[rr, cc]:
                    continue
                if dr and dc and not (passable[r + dr, c] and passable[r, c + dc]):
                    continue
                out[rr, cc] = True
                queue.append((rr, cc))
    return out


@pytest.fixture(scope="module")
def fill():
    return jax.jit(grid.flood_fill)


@pytest.mark.parametrize("seed", range(8))
def test_flood_fill_matches_bfs(fill, seed):
    rng = np.random.default_rng(seed)
    passable = rng.random((33, 47)) > 0.38
    seeds = np.zeros_like(passable)
    seeds[rng.integers(33, size=2), rng.integers(47, size=2)] = True
    np.testing.assert_array_equal(np.asarray(fill(passable, seeds)), bfs_fill(passable, seeds))


def test_flood_fill_winding_corridor(fill):
    # A serpentine: one corridor that turns many times; the fill must reach its far end.
    passable = np.zeros((33, 47), bool)
    for r in range(1, 32, 2):
        passable[r, 1:46] = True
    for i, r in enumerate(range(2, 31, 2)):
        passable[r, 45 if i % 2 == 0 else 1] = True
    seeds = np.zeros_like(passable)
    seeds[1, 1] = True
    out = np.asarray(fill(passable, seeds))
    np.testing.assert_array_equal(out, passable)


def test_no_corner_cutting(fill):
    passable = np.array([[1, 0], [0, 1]], bool)
    seeds = np.array([[1, 0], [0, 0]], bool)
    assert np.asarray(fill(passable, seeds)).sum() == 1


@pytest.mark.parametrize("radius", [0.0, 1.0, 1.5, 2.3, 6.0])
def test_dilate_matches_scipy(radius):
    rng = np.random.default_rng(1)
    mask = rng.random((40, 40)) > 0.97
    offsets = grid.disc_offsets(radius)
    r = int(np.floor(radius))
    structure = np.zeros((2 * r + 1, 2 * r + 1), bool)
    structure[offsets[:, 0] + r, offsets[:, 1] + r] = True
    expected = ndimage.binary_dilation(mask, structure=structure)
    np.testing.assert_array_equal(np.asarray(grid.dilate(jnp.asarray(mask), radius)), expected)


def test_dilate_box_matches_scipy():
    rng = np.random.default_rng(2)
    mask = rng.random((30, 20)) > 0.9
    expected = ndimage.binary_dilation(mask, structure=np.ones((3, 3), bool))
    np.testing.assert_array_equal(np.asarray(grid.dilate_box(jnp.asarray(mask))), expected)


def test_coordinates_follow_occupancy_grid_convention():
    # x -> column, y -> row, origin at the corner of cell (0, 0).
    rc = grid.world_to_cell(jnp.array([[0.25, 1.05], [0.0, 0.0]]), 0.1)
    np.testing.assert_array_equal(np.asarray(rc), [[10, 2], [0, 0]])
    np.testing.assert_allclose(
        np.asarray(grid.cell_to_world(jnp.array([10, 2]), 0.1)), [0.25, 1.05], atol=1e-6
    )


def test_shift_moves_content():
    a = jnp.arange(12).reshape(3, 4)
    out = np.asarray(grid.shift(a, 1, -1, fill=-1))
    assert out[1, 0] == a[0, 1] and out[0, 0] == -1 and out[2, 3] == -1


@pytest.mark.parametrize("bad", [np.zeros((3, 4)), np.zeros((0, 0)), np.zeros(5)])
def test_require_square_grid_rejects(bad):
    with pytest.raises(ValueError):
        grid.require_square_grid(bad)


@pytest.mark.parametrize("bad", [0, -0.1, float("nan"), "x"])
def test_require_positive_resolution_rejects(bad):
    with pytest.raises(ValueError, match="resolution"):
        grid.require_positive_resolution(bad)


@pytest.mark.parametrize("radius", [0.0, 0.9, 1.5, 1.8, 3.0, 6.2])
def test_disc_and_footprint_around_equal_the_dilated_cell(radius):
    shape = (13, 11)
    rows, cols = np.arange(shape[0])[:, None], np.arange(shape[1])[None, :]
    for rc in [(6, 5), (0, 0), (12, 10), (-2, 4), (3, 14), (-20, -20)]:
        one = jnp.asarray((rows == rc[0]) & (cols == rc[1]))
        cell = jnp.asarray(rc, jnp.int32)
        np.testing.assert_array_equal(
            np.asarray(grid.disc_around(cell, radius, shape)), np.asarray(grid.dilate(one, radius))
        )
        got = np.asarray(grid.footprint_around(cell, radius, shape))
        np.testing.assert_array_equal(got, np.asarray(grid.dilate_footprint(one, radius)))
        # Independent reference for a cell inside the grid: scipy's dilation of the one-cell mask.
        if 0 <= rc[0] < shape[0] and 0 <= rc[1] < shape[1]:
            structure = grid.offsets_structure(grid.footprint_offsets(radius))
            ref = ndimage.binary_dilation(np.asarray(one), structure=structure)
            np.testing.assert_array_equal(got, ref)


def test_offsets_around_other_shapes_fall_back_to_the_dilation():
    offsets = np.array([[0, -2], [0, 2], [1, 0]])  # row 0 is not contiguous
    shape = (6, 7)
    one = jnp.zeros(shape, bool).at[2, 3].set(True)
    got = grid.offsets_around(jnp.array([2, 3]), offsets, shape)
    np.testing.assert_array_equal(np.asarray(got), np.asarray(grid.dilate_offsets(one, offsets)))
    assert int(got.sum()) == 3
    assert not bool(grid.offsets_around(jnp.array([2, 3]), np.zeros((0, 2), int), shape).any())


# ------------------------------------------------------------------------------ fixed_point
def _count_to_five(x):
    return jnp.minimum(x + 1, 5)


def test_fixed_point_hand_worked():
    # 0 -> 1 -> 2 -> 3 -> 4 -> 5 changes five times; the sixth step returns 5 unchanged and stops.
    x, n = jax.jit(lambda x0: grid.fixed_point(_count_to_five, x0, 100))(jnp.int32(0))
    assert (int(x), int(n)) == (5, 6)
    # Starting at the fixed point: one step, which changes nothing.
    x, n = grid.fixed_point(_count_to_five, jnp.int32(5), 100)
    assert (int(x), int(n)) == (5, 1)


@pytest.mark.parametrize("cap, expected", [(0, 0), (1, 1), (3, 3), (6, 5), (7, 5)])
def test_fixed_point_honours_the_cap(cap, expected):
    # At most ``cap`` steps: 0 -> 1 -> ... stops at min(cap, 5) after min(cap, 6) steps.
    x, n = grid.fixed_point(_count_to_five, jnp.int32(0), cap)
    assert (int(x), int(n)) == (expected, min(cap, 6))


def test_fixed_point_traced_cap_and_nan():
    # A traced cap works like a static one; a NaN compares unequal to itself, so it never converges.
    run = jax.jit(lambda cap: grid.fixed_point(lambda x: x, jnp.float32(jnp.nan), cap))
    x, n = run(jnp.int32(4))
    assert np.isnan(float(x)) and int(n) == 4


def test_fixed_point_pytree_runs_until_every_leaf_is_unchanged():
    # (a, b) -> (a // 2, b + [a > 0]) from (20, 0): a = 10, 5, 2, 1, 0 while b counts those 5 halvings;
    # b keeps changing as long as a does, and the sixth step changes neither.
    def step(state):
        a, b = state["a"], state["b"]
        return {"a": a // 2, "b": b + (a > 0).astype(jnp.int32)}

    out, n = grid.fixed_point(step, {"a": jnp.int32(20), "b": jnp.zeros(3, jnp.int32)}, 50)
    assert int(out["a"]) == 0 and out["b"].tolist() == [5, 5, 5] and int(n) == 6


def test_fixed_point_under_vmap_counts_each_element():
    # Each element stops after its own steps (5 - x0 changes plus one) and keeps its value.
    x, n = jax.vmap(lambda x0: grid.fixed_point(_count_to_five, x0, 100))(jnp.array([0, 3, 5], jnp.int32))
    assert x.tolist() == [5, 5, 5] and n.tolist() == [6, 3, 1]
