"""candidates.py against scipy's labelling, scikit-learn's k-means and numpy disc counts."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage
from sklearn.cluster import KMeans

from jaxplore.config import FrontierConfig
from jaxplore.sim import candidates as cand
from jaxplore.sim import frontiers, grid
from test_frontiers import building, explored_belief, reachable_frontier

# -------------------------------------------------------------------------------------- labels
_labels = jax.jit(cand.label_components)


def same_partition(labels: np.ndarray, expected: np.ndarray, mask: np.ndarray) -> None:
    """Two labellings of ``mask`` name the same components (a bijection between their labels)."""
    pairs = set(zip(labels[mask].tolist(), expected[mask].tolist()))
    assert len(pairs) == len({a for a, _ in pairs}) == len({b for _, b in pairs})


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(0.1, 0.6))
def test_labels_match_scipy(seed, density):
    mask = np.random.default_rng(seed).random((40, 40)) < density
    labels = np.asarray(_labels(mask))
    expected, _ = ndimage.label(mask, structure=np.ones((3, 3), bool))
    same_partition(labels, expected, mask)
    assert (labels[~mask] == mask.size).all()
    # the label is the smallest flat index in the component
    for lab in np.unique(labels[mask]):
        assert lab == np.flatnonzero((labels == lab).ravel()).min()


def test_labels_long_spiral():
    # One thin spiral: min-label propagation alone would need its full length in iterations.
    n = 40
    mask = np.zeros((n, n), bool)
    lo, hi = 0, n - 1
    while lo < hi:
        mask[lo, lo : hi + 1] = mask[lo : hi + 1, hi] = mask[hi, lo : hi + 1] = True
        mask[lo + 2 : hi + 1, lo] = True
        mask[lo + 2, lo : lo + 3] = True
        lo, hi = lo + 2, hi - 2
    labels = np.asarray(_labels(mask))
    expected, count = ndimage.label(mask, structure=np.ones((3, 3), bool))
    same_partition(labels, expected, mask)


def test_coarse_mask_matches_numpy():
    mask = np.random.default_rng(0).random((37, 42)) > 0.97
    out = np.asarray(cand.coarse_mask(jnp.asarray(mask), 4))
    padded = np.zeros((40, 44), bool)
    padded[:37, :42] = mask
    np.testing.assert_array_equal(out, padded.reshape(10, 4, 11, 4).any(axis=(1, 3)))


# ------------------------------------------------------------------------------------- k-means
@pytest.mark.parametrize("weighted", [False, True])
def test_lloyd_matches_sklearn_from_the_same_start(weighted):
    rng = np.random.default_rng(4)
    pts = np.concatenate(
        [rng.normal(c, 3.0, (60, 2)) for c in [(10, 10), (40, 15), (25, 45), (60, 60)]]
    ).astype(np.float32)
    w = rng.integers(1, 9, len(pts)).astype(np.float32) if weighted else np.ones(len(pts), np.float32)
    init = pts[rng.choice(len(pts), 4, replace=False)]
    padded = np.zeros((300, 2), np.float32)
    padded[: len(pts)] = pts
    weights = np.zeros(300, np.float32)
    weights[: len(pts)] = w
    active = np.array([True] * 4 + [False] * 4)
    centroids = np.zeros((8, 2), np.float32)
    centroids[:4] = init
    out = _kmeans(jnp.asarray(padded), jnp.asarray(weights), jnp.asarray(centroids), jnp.asarray(active))
    ref = KMeans(n_clusters=4, init=init, n_init=1, max_iter=50, tol=0, algorithm="lloyd").fit(
        pts, sample_weight=w
    )
    np.testing.assert_allclose(np.asarray(out.centroids)[:4], ref.cluster_centers_, atol=1e-3)
    assert float(out.inertia) == pytest.approx(ref.inertia_, rel=1e-4)
    np.testing.assert_allclose(
        np.asarray(out.mass)[:4], np.bincount(ref.labels_, weights=w, minlength=4), rtol=1e-6
    )
    assert float(np.asarray(out.mass)[4:].sum()) == 0
    assert (np.asarray(out.assign)[: len(pts)] < 4).all()


_kmeans = jax.jit(lambda p, w, c, a: cand.kmeans(p, w, c, a, 50))


def test_kmeans_plus_plus_seeds_are_valid_points():
    rng = np.random.default_rng(5)
    pts = rng.uniform(0, 100, (64, 2)).astype(np.float32)
    weights = (np.arange(64) < 20).astype(np.float32) * rng.integers(1, 5, 64)
    active = np.arange(8) < 5
    seeds = np.asarray(jax.jit(cand.kmeans_plus_plus)(jax.random.key(0), pts, weights, active))
    members = {tuple(p) for p in pts[:20]}
    assert all(tuple(s) in members for s in seeds[:5])
    assert len({tuple(s) for s in seeds[:5]}) == 5  # D^2 sampling never repeats a seed
    np.testing.assert_array_equal(seeds[5:], np.broadcast_to(seeds[0], (3, 2)))


RES = 0.1  # cells of 0.1 m: the default 0.4 m blocks are 4 cells, the 0.3 m noise threshold 3 cells
_cluster = jax.jit(frontiers.cluster_frontier, static_argnums=(2, 3))
SMALL = FrontierConfig(
    k_max=4, max_frontier_length_m=51.2
)  # 128 points of 0.4 m; one compile for the hand-built cases


def block_points(mask: np.ndarray, block: int):
    """numpy: centroid and cell count of every block of ``mask`` holding set cells."""
    cells = np.argwhere(mask)
    keys = (cells[:, 0] // block) * (-(-mask.shape[1] // block)) + cells[:, 1] // block
    uniq, inv, counts = np.unique(keys, return_inverse=True, return_counts=True)
    centroids = np.stack([np.bincount(inv, weights=cells[:, d]) / counts for d in (0, 1)], axis=-1)
    return uniq, centroids, counts


@pytest.mark.parametrize("seed", range(6))
def test_inertia_within_ten_percent_of_sklearn(seed):
    rng = np.random.default_rng(seed)
    belief, start = explored_belief(rng, building(rng, 96), radius=rng.uniform(20, 80))
    reach = reachable_frontier(belief, start)
    clustering = _cluster(jnp.asarray(reach), jax.random.key(seed), FrontierConfig(), RES)
    valid = np.asarray(clustering.point_valid)
    pts = np.asarray(clustering.points)[valid].astype(np.float64)
    w = np.asarray(clustering.weights)[valid].astype(np.float64)
    k = int(clustering.k)
    assert k >= 1 and len(pts) >= k
    # the points are the blocks' frontier centroids, weighted by their cells (numpy, directly)
    uniq, centroids, counts = block_points(reach, 4)  # 0.4 m blocks of 0.1 m cells
    used = np.isin(uniq, np.asarray(clustering.blocks)[valid])
    np.testing.assert_allclose(np.sort(w), np.sort(counts[used]))
    ref = KMeans(n_clusters=k, n_init=10, random_state=seed).fit(pts, sample_weight=w)
    assert float(clustering.result.inertia) <= 1.10 * ref.inertia_ + 1e-3
    c = np.asarray(clustering.result.centroids)
    a = np.asarray(clustering.result.assign)[valid]
    assert float(clustering.result.inertia) == pytest.approx(
        (w * ((pts - c[a]) ** 2).sum(-1)).sum(), rel=1e-4
    )
    # and on the frontier cells themselves, against scikit-learn run on the cells
    cells = np.argwhere(reach).astype(np.float64)
    cells = cells[np.isin((cells[:, 0] // 4) * 24 + cells[:, 1] // 4, np.asarray(clustering.blocks)[valid])]
    ours = (((cells[:, None, :] - c[None, np.asarray(clustering.active)]) ** 2).sum(-1)).min(1).sum()
    ref_cells = KMeans(n_clusters=k, n_init=10, random_state=seed).fit(cells)
    assert ours <= 1.10 * ref_cells.inertia_ + 1e-3


def test_one_cluster_per_separate_boundary():
    # Three short frontier segments far apart: k = 3, each cluster exactly one segment.
    mask = np.zeros((64, 64), bool)
    mask[10, 10:30] = True
    mask[30:55, 60] = True
    mask[60, 20:32] = True
    clustering = _cluster(jnp.asarray(mask), jax.random.key(0), SMALL, RES)
    assert int(clustering.k) == 3
    pts = np.asarray(clustering.points)[np.asarray(clustering.point_valid)]
    a = np.asarray(clustering.result.assign)[np.asarray(clustering.point_valid)]
    segment = np.where(pts[:, 0] == 10, 0, np.where(pts[:, 1] == 60, 1, 2))
    same_partition(a, segment, np.ones(len(a), bool))


def test_boundaries_beyond_k_max_join_a_cluster_and_noise_is_dropped():
    mask = np.zeros((64, 64), bool)
    for i in range(6):
        mask[5 + 10 * i, 5:15] = True  # six boundaries of 10 cells
    mask[62, 62] = True  # a single cell: noise (min_cluster_length_m = 0.3 m = 3 cells)
    clustering = _cluster(jnp.asarray(mask), jax.random.key(1), SMALL, RES)
    assert int(clustering.k) == 4
    assert float(np.asarray(clustering.weights).sum()) == 60  # all boundary cells, not the noise cell
    assert float(np.asarray(clustering.result.mass).sum()) == 60


def test_small_boundaries_are_kept_when_nothing_else_is_left():
    mask = np.zeros((64, 64), bool)
    mask[20, 20] = mask[40, 50:52] = True  # two specks shorter than min_cluster_length_m = 0.3 m (3 cells)
    clustering = _cluster(jnp.asarray(mask), jax.random.key(1), SMALL, RES)
    assert int(clustering.k) == 2
    assert float(np.asarray(clustering.weights).sum()) == 3


def test_subsampling_when_more_blocks_than_the_cap():
    mask = np.zeros((64, 64), bool)
    mask[::2, :] = True  # 2048 frontier cells in 256 blocks of 8
    clustering = _cluster(jnp.asarray(mask), jax.random.key(2), SMALL, RES)
    valid = np.asarray(clustering.point_valid)
    assert valid.sum() == 128
    blocks = np.asarray(clustering.blocks)[valid]
    assert len(set(blocks.tolist())) == 128
    np.testing.assert_array_equal(np.asarray(clustering.weights)[valid], 8)
    assert float(clustering.scale) == pytest.approx(2.0)
    again = _cluster(jnp.asarray(mask), jax.random.key(2), SMALL, RES)
    np.testing.assert_array_equal(np.asarray(again.blocks), np.asarray(clustering.blocks))
    other = _cluster(jnp.asarray(mask), jax.random.key(3), SMALL, RES)
    assert set(np.asarray(other.blocks).tolist()) != set(blocks.tolist())


def test_block_stats_match_numpy():
    mask = np.random.default_rng(1).random((37, 42)) > 0.8
    count, sr, sc = (np.asarray(a) for a in cand.block_stats(jnp.asarray(mask), 4))
    uniq, centroids, counts = block_points(mask, 4)
    np.testing.assert_array_equal(count.reshape(-1)[uniq], counts)
    assert count.sum() == mask.sum()
    np.testing.assert_allclose(
        np.stack([sr.reshape(-1)[uniq], sc.reshape(-1)[uniq]], -1) / counts[:, None], centroids
    )


# ---------------------------------------------------------------------------------- disc counts
@pytest.mark.parametrize("radius", [0.0, 1.0, 2.5, 7.3])
def test_disc_counts_match_numpy(radius):
    rng = np.random.default_rng(6)
    mask = rng.random((30, 41)) > 0.5
    rc = np.array([[0, 0], [29, 40], [15, 20], [3, 38], [27, 2]], np.int32)
    out = np.asarray(cand.disc_counts(jnp.asarray(mask), jnp.asarray(rc), radius))
    rows, cols = np.mgrid[:30, :41]
    for k, (r, c) in enumerate(rc):
        inside = (rows - r) ** 2 + (cols - c) ** 2 <= radius**2 + 1e-9
        assert out[k] == (mask & inside).sum()


def test_information_gain_counts_unknown_cells():
    belief = np.full((32, 32), grid.FREE, np.int8)
    belief[:, 16:] = grid.UNKNOWN
    g = np.asarray(frontiers.information_gain(jnp.asarray(belief), jnp.array([[16, 15], [16, 0]]), 3.0))
    rows, cols = np.mgrid[:32, :32]
    disc = (rows - 16) ** 2 + (cols - 15) ** 2 <= 9
    assert g[0] == (disc & (cols >= 16)).sum() and g[1] == 0
