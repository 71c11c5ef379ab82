"""The machinery behind frontier candidates: frontier blocks, boundary labels, a weighted k-means,
disc counts.

``jaxplore.sim.frontiers.find_candidates`` strings these together; they are public so tests and
notebooks can look inside. Everything has static shapes (masks and weights instead of variable
lengths) and is jit- and vmap-able.

- ``block_stats``: per block of ``B x B`` cells (``B = FrontierConfig.block_cells``), the number of
  frontier cells and the sums of their coordinates (the k-means points are the blocks' centroids,
  weighted).
- ``label_components``: 8-connected components of a mask (here: of the frontier blocks, so pieces of
  one boundary that a missing cell, a thin obstacle or sensor noise would split stay one boundary),
  by min-label propagation with pointer jumping (each iteration takes the smallest label among the
  3 x 3 neighbours, then jumps to that label's own label), which converges in about
  log(boundary length) iterations instead of its length.
- ``kmeans``: weighted Lloyd's algorithm over masked points with a masked set of active centroids.
- ``kmeans_plus_plus`` / ``best_of_restarts``: greedy weighted k-means++ seeding and restarts.
- ``disc_counts``: how many cells of a mask lie within a disc around each of K cells.
- ``coarse_mask``: any-cell-set per block.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxplore.sim import grid


# --------------------------------------------------------------------------------- boundaries
def coarse_mask(mask: jax.Array, block: int) -> jax.Array:
    """bool[ceil(H / block), ceil(W / block)]: whether any cell of each block is set."""
    h, w = mask.shape
    ph, pw = -h % block, -w % block
    padded = jnp.pad(mask.astype(jnp.int8), ((0, ph), (0, pw)))
    out = jax.lax.reduce_window(padded, jnp.int8(0), jax.lax.max, (block, block), (block, block), "VALID")
    return out > 0


def block_stats(mask: jax.Array, block: int) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Per ``block x block`` block of ``mask``: (int32 count, int32 sum of rows, int32 sum of cols)
    of its set cells, each ``[ceil(H / block), ceil(W / block)]``."""
    h, w = mask.shape
    m = jnp.pad(mask.astype(jnp.int32), ((0, -h % block), (0, -w % block)))
    rows = jax.lax.broadcasted_iota(jnp.int32, m.shape, 0)
    cols = jax.lax.broadcasted_iota(jnp.int32, m.shape, 1)
    window = lambda a: jax.lax.reduce_window(a, 0, jax.lax.add, (block, block), (block, block), "VALID")
    return window(m), window(m * rows), window(m * cols)


def label_components(mask: jax.Array, max_iters: int | None = None) -> jax.Array:
    """int32[h, w]: for each set cell, the smallest flat index of its 8-connected component; ``h * w``
    elsewhere (so the labels of two cells are equal exactly when they are connected)."""
    h, w = mask.shape
    n = h * w
    none = np.int32(n)
    max_iters = n if max_iters is None else int(max_iters)
    index = jnp.arange(n, dtype=jnp.int32).reshape(h, w)
    labels0 = jnp.where(mask, index, none)

    def iterate(labels):
        smallest = jax.lax.reduce_window(labels, none, jax.lax.min, (3, 3), (1, 1), ((1, 1), (1, 1)))
        smallest = jnp.where(mask, smallest, none)
        flat = smallest.reshape(-1)
        jumped = flat[jnp.minimum(flat, n - 1)].reshape(h, w)
        return jnp.where(mask, jnp.minimum(smallest, jumped), none)

    labels, _ = grid.fixed_point(iterate, labels0, max_iters)
    return labels


# ------------------------------------------------------------------------------------ k-means
@struct.dataclass
class KMeansResult:
    centroids: jax.Array  # float32[K, 2]: cluster means (row, col); stale for inactive or empty clusters
    assign: jax.Array  # int32[P]: cluster of each point (meaningless where the point is masked)
    mass: jax.Array  # float32[K]: total weight of the points in each cluster
    inertia: jax.Array  # float32: weighted sum of squared distances of the points to their centroid


def _sq_dists(points, centroids):
    """float32[P, K] squared distances, by broadcasting per coordinate (fuses into one loop)."""
    return (points[:, 0:1] - centroids[None, :, 0]) ** 2 + (points[:, 1:2] - centroids[None, :, 1]) ** 2


def _assign(points, weights, centroids, active):
    d2 = jnp.where(active[None, :], _sq_dists(points, centroids), jnp.inf)
    assign = jnp.argmin(d2, axis=1).astype(jnp.int32)
    best = jnp.where(weights > 0, weights * jnp.min(d2, axis=1), 0.0)
    return assign, best


def kmeans(
    points: jax.Array, weights: jax.Array, centroids: jax.Array, active: jax.Array, iters: int
) -> KMeansResult:
    """Weighted Lloyd's algorithm from ``centroids``.

    Args:
        points: float32[P, 2].
        weights: float32[P] >= 0 (0 = the point does not take part; a bool mask works too).
        centroids: float32[K, 2], the initial centroids.
        active: bool[K], which centroid slots are in use (k = ``active.sum()``).
        iters: static number of update steps; an empty cluster keeps its previous centroid.

    The update steps find each point's cluster by comparing with the row minimum instead of an
    ``argmin`` (several times cheaper on a CPU); a point exactly equidistant from two centroids then
    pulls both, which does not change where Lloyd's algorithm converges in practice. The returned
    assignment, weights and inertia use a strict ``argmin``.
    """
    points = points.astype(jnp.float32)
    weights = jnp.asarray(weights).astype(jnp.float32)
    k = centroids.shape[0]
    px, py = points[:, 0:1], points[:, 1:2]
    w = weights[:, None]

    def update(c):
        d2 = jnp.where(active[None, :], _sq_dists(points, c), jnp.inf)
        member = jnp.where(d2 <= jnp.min(d2, axis=1, keepdims=True), w, 0.0)
        mass = jnp.sum(member, axis=0)
        means = jnp.stack([jnp.sum(member * px, axis=0), jnp.sum(member * py, axis=0)], axis=-1)
        return jnp.where((mass > 0)[:, None], means / jnp.maximum(mass, 1e-30)[:, None], c)

    # Stop once an update changes nothing: the update is deterministic, so a fixed point stays one
    # and the remaining iterations would return it unchanged (the result is the same bit for bit).
    centroids, _ = grid.fixed_point(update, centroids.astype(jnp.float32), int(iters))
    assign, best = _assign(points, weights, centroids, active)
    onehot = (assign[:, None] == jnp.arange(k)[None, :]) & (weights > 0)[:, None]
    mass = jnp.sum(jnp.where(onehot, w, 0.0), axis=0)
    return KMeansResult(centroids=centroids, assign=assign, mass=mass, inertia=jnp.sum(best))


def kmeans_plus_plus(
    key: jax.Array, points: jax.Array, weights: jax.Array, active: jax.Array, trials: int = 0
) -> jax.Array:
    """float32[K, 2]: greedy weighted k-means++ seeds (Arthur and Vassilvitskii 2007, as scikit-learn).

    The first seed is drawn with probability ~ weight; each next one is the best, by the remaining
    potential (weighted sum of squared distances to the nearest seed), of ``trials`` candidates
    drawn with probability ~ weight * D^2 (``trials=0``: scikit-learn's ``2 + floor(log k)``). Only
    the ``active`` slots get seeds, in slot order; the others copy the first. Sampling uses the
    Gumbel-max trick with all the noise drawn at once.
    """
    points = points.astype(jnp.float32)
    weights = jnp.asarray(weights).astype(jnp.float32)
    point_mask = weights > 0
    log_w = jnp.log(jnp.where(point_mask, weights, 1.0))
    k, n = active.shape[0], points.shape[0]
    trials = int(trials) if trials else 2 + int(np.log(k))
    trials = max(1, min(trials, n))
    key_first, key_rest = jax.random.split(key)
    by_weight = jnp.where(point_mask, log_w, -jnp.inf)
    first = points[jnp.argmax(by_weight + jax.random.gumbel(key_first, (n,)))]
    d2 = jnp.where(point_mask, jnp.sum((points - first) ** 2, axis=-1), 0.0)
    gumbel = jax.random.gumbel(key_rest, (k, n))

    def body(j, carry):
        seeds, d2 = carry
        logits = jnp.where(point_mask & (d2 > 0), log_w + jnp.log(jnp.maximum(d2, 1e-30)), -jnp.inf)
        # All remaining points coincide with seeds: fall back to picks by weight.
        logits = jnp.where(jnp.any(jnp.isfinite(logits)), logits, by_weight)
        _, picks = jax.lax.top_k(logits + gumbel[j], trials)
        cand = points[picks]  # [T, 2]
        new_d2 = jnp.minimum(d2[None, :], _sq_dists(cand, points))  # [T, n]
        potential = jnp.sum(weights[None, :] * new_d2, axis=1)
        best = jnp.argmin(potential)
        seed = jnp.where(active[j], cand[best], first)
        d2 = jnp.where(active[j], new_d2[best], d2)
        return seeds.at[j].set(seed), d2

    # The active slots are a prefix in practice (``frontiers`` fills them largest first), but any
    # slot pattern works: the loop runs to the last active slot, and the slots after it would only
    # copy ``first`` and leave d2 unchanged.
    last = jnp.max(jnp.where(active, jnp.arange(k), 0))
    seeds, _ = jax.lax.fori_loop(1, last + 1, body, (jnp.broadcast_to(first, (k, 2)), d2))
    return seeds


def best_of_restarts(
    key: jax.Array, points: jax.Array, weights: jax.Array, active: jax.Array, iters: int, restarts: int
) -> KMeansResult:
    """The lowest-inertia weighted k-means run over ``restarts`` greedy k-means++ starts (vmapped)."""
    keys = jax.random.split(key, int(restarts))
    runs = jax.vmap(
        lambda kk: kmeans(points, weights, kmeans_plus_plus(kk, points, weights, active), active, iters)
    )(keys)
    best = jnp.argmin(runs.inertia)
    return jax.tree.map(lambda x: x[best], runs)


# --------------------------------------------------------------------------------- disc counts
def disc_counts(mask: jax.Array, rc: jax.Array, radius_cells: float) -> jax.Array:
    """int32[K]: cells of ``mask`` whose centre lies within ``radius_cells`` of each cell ``rc[k]``.

    Exact disc (cell centres within the radius, the same disc as ``grid.disc_offsets``), counted
    with one window per candidate cut out of the zero-padded mask, so cells beyond the grid count
    as not set. Cost: K * (2 r + 1)^2 reads, independent of the grid size.
    """
    r = int(np.floor(radius_cells))
    offsets = grid.disc_offsets(radius_cells)
    disc = np.zeros((2 * r + 1, 2 * r + 1), np.int8)
    disc[offsets[:, 0] + r, offsets[:, 1] + r] = 1
    padded = jnp.pad(mask.astype(jnp.int8), r)
    disc = jnp.asarray(disc)

    def one(cell):
        window = jax.lax.dynamic_slice(padded, (cell[0], cell[1]), (2 * r + 1, 2 * r + 1))
        return jnp.sum((window * disc).astype(jnp.int32))

    rc = jnp.asarray(rc, jnp.int32)
    h, w = mask.shape
    return jax.vmap(one)(jnp.clip(rc, 0, jnp.array([h - 1, w - 1])))
