"""Frontiers and the candidate locations the robot chooses between (paper, section III-B1).

**Frontier cells.** The paper splits the map into an open layer and an unknown layer, dilates the
unknown layer and ANDs it with the open layer: ``frontier_mask`` does exactly that with a 3 x 3
dilation, so a frontier cell is a free cell with an unknown 8-neighbour.

**Candidates, one location per boundary.** "Frontier boundaries are then clustered using k-means to
represent individual locations, with each location representing a single boundary." The paper does
not say how k was chosen; here k comes from the boundaries themselves (``find_candidates``):

1. Only *reachable* frontier cells take part (finite robot distance field): a boundary the robot
   cannot get to is no choice at all, and leaving it out keeps the ``K`` slots for real options.
2. At most ``max_frontier_points`` of them are used, a uniform random subset (by ``key``) when
   there are more (``size`` is scaled back to cells).
3. Connected boundaries are labelled on blocks of ``link_cells`` cells (``candidates.coarse_mask`` + ``candidates.label_components``).
   Boundaries with fewer than ``min_cluster_cells`` cells are dropped as noise; the ``k_max`` largest
   give k and seed one centroid each at their mean; the points of boundaries beyond ``k_max`` stay
   and join the nearest cluster.
4. k-means (Lloyd, ``kmeans_iters`` steps) from those seeds; with ``kmeans_inits > 1`` further
   k-means++ starts with the same k run too and the lowest within-cluster inertia wins (plain
   k-means practice; the boundary seeding alone usually wins or ties).
5. Each location is snapped to the frontier cell of its cluster nearest the centroid (a cell the
   robot can reach and stand on; a centroid of a curved boundary may lie in an obstacle).

**Information gain g** of a location: the number of unknown cells whose centres lie within
``gain_radius_m`` of it (a disc; default the sensor's maximum range, what one scan from there could
reveal at most), counted exactly for all candidates at once (``candidates.disc_counts``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxplore import candidates as cand
from jaxplore import grid
from jaxplore.config import FrontierConfig

_SEED_POINTS = 256  # points the k-means++ restarts draw their seeds from


def frontier_mask(belief: jax.Array) -> jax.Array:
    """bool[H, W]: free cells with at least one unknown 8-neighbour (unknown layer dilated 3 x 3,
    AND the free layer). Cells beyond the grid count as not unknown.

    Args:
        belief: int8[H, W] with the codes of ``jaxplore.grid``.
    """
    return grid.dilate_box(belief == grid.UNKNOWN, 1) & (belief == grid.FREE)


@struct.dataclass
class Candidates:
    """``K = FrontierConfig.k_max`` candidate frontier locations; invalid slots are masked.

    Valid slots come first, the largest boundary first. Invalid slots hold ``rc = (0, 0)``,
    ``size = 0``, ``gain = 0`` and ``distance = inf``.
    """

    rc: jax.Array  # int32[K, 2]: (row, col) on the belief grid, a reachable frontier cell
    valid: jax.Array  # bool[K]: slot holds a candidate
    size: jax.Array  # int32[K]: frontier cells in the cluster (scaled up when the points were subsampled)
    gain: jax.Array  # float32[K]: unknown cells within the gain radius (information gain g)
    distance: jax.Array  # float32[K]: path distance from the robot in metres (d); inf when invalid


@struct.dataclass
class Clustering:
    """What ``cluster_frontier`` found: the points and the k-means over them (for tests and plots)."""

    points: jax.Array  # int32[P, 2]: the frontier cells used, (row, col)
    point_valid: jax.Array  # bool[P]: which of the P slots hold a point that takes part
    k: jax.Array  # int32: number of clusters (boundaries kept, at most K)
    active: jax.Array  # bool[K]: cluster slots in use
    result: cand.KMeansResult  # the winning k-means run
    scale: jax.Array  # float32: frontier cells per point (>= 1; 1 when nothing was subsampled)


def gain_radius_cells(cfg: FrontierConfig, resolution: float, sensor_range_m: float) -> float:
    """The information-gain radius in cells (``cfg.gain_radius_m``, or the sensor range)."""
    radius_m = cfg.gain_radius_m if cfg.gain_radius_m is not None else sensor_range_m
    return float(radius_m) / float(resolution)


def information_gain(belief: jax.Array, rc: jax.Array, radius_cells: float) -> jax.Array:
    """float32[K]: unknown cells whose centres lie within ``radius_cells`` of each cell ``rc[k]``."""
    return cand.disc_counts(belief == grid.UNKNOWN, rc, radius_cells).astype(jnp.float32)


def cluster_frontier(frontier: jax.Array, key: jax.Array, cfg: FrontierConfig) -> Clustering:
    """Steps 2-4 of the module docstring on a mask of (reachable) frontier cells."""
    h, w = frontier.shape
    p_max, k_max = cfg.max_frontier_points, cfg.k_max
    key_sample, key_init = jax.random.split(key)

    # 2. A uniform random subset of at most P cells: the P largest random scores among frontier cells.
    flat = frontier.reshape(-1)
    score = jnp.where(flat, 1.0 + jax.random.uniform(key_sample, flat.shape), 0.0)
    p_take = min(p_max, h * w)
    top, index = jax.lax.top_k(score, p_take)
    point_valid = top > 0
    points = jnp.stack([index // w, index % w], axis=-1).astype(jnp.int32)
    n_frontier = jnp.sum(flat.astype(jnp.int32))
    n_points = jnp.sum(point_valid.astype(jnp.int32))
    scale = n_frontier.astype(jnp.float32) / jnp.maximum(n_points, 1).astype(jnp.float32)

    # 3. Boundaries on coarse blocks; sizes in (estimated) frontier cells.
    block = cfg.link_cells
    labels = cand.label_components(cand.coarse_mask(frontier, block))
    n_blocks = labels.size
    point_label = labels[points[:, 0] // block, points[:, 1] // block]
    point_label = jnp.where(point_valid, point_label, n_blocks)
    counts = jax.ops.segment_sum(point_valid.astype(jnp.int32), point_label, num_segments=n_blocks + 1)[:n_blocks]
    cells = counts.astype(jnp.float32) * scale
    big_enough = cells >= cfg.min_cluster_cells
    point_valid = point_valid & big_enough[jnp.minimum(point_label, n_blocks - 1)]
    ranked = jnp.where(big_enough, counts, 0)
    top_counts, top_labels = jax.lax.top_k(ranked, min(k_max, n_blocks))
    if top_counts.shape[0] < k_max:  # fewer blocks than slots: pad the slot arrays
        pad = k_max - top_counts.shape[0]
        top_counts = jnp.pad(top_counts, (0, pad))
        top_labels = jnp.pad(top_labels, (0, pad))
    active = top_counts > 0
    k = jnp.sum(active.astype(jnp.int32))

    fpoints = points.astype(jnp.float32)
    sums = jax.ops.segment_sum(fpoints * point_valid[:, None], point_label, num_segments=n_blocks + 1)
    seeds = sums[top_labels] / jnp.maximum(top_counts, 1)[:, None].astype(jnp.float32)

    # 4. Lloyd from the boundary seeds and from several greedy k-means++ starts with the same k, all
    # on a prefix of the points (``top_k`` returned them in random order, valid ones first, so the
    # prefix is a uniform random subset, and all of them when there are few); the start with the
    # lowest inertia there is then refined on all points.
    n_seed = min(p_take, _SEED_POINTS)
    sub_points, sub_valid = fpoints[:n_seed], point_valid[:n_seed]
    start = seeds
    if cfg.kmeans_inits > 1:
        boundary = cand.kmeans(sub_points, sub_valid, seeds, active, cfg.kmeans_iters)
        restart = cand.best_of_restarts(key_init, sub_points, sub_valid, active, cfg.kmeans_iters, cfg.kmeans_inits - 1)
        start = jnp.where(restart.inertia < boundary.inertia, restart.centroids, boundary.centroids)
    result = cand.kmeans(fpoints, point_valid, start, active, cfg.kmeans_iters)
    return Clustering(points=points, point_valid=point_valid, k=k, active=active, result=result, scale=scale)


def _snap(clustering: Clustering) -> tuple[jax.Array, jax.Array]:
    """(int32[K, 2] member point nearest each centroid, bool[K] cluster has a member)."""
    res = clustering.result
    k_max = res.centroids.shape[0]
    pts = clustering.points.astype(jnp.float32)
    d2 = jnp.sum((pts[:, None, :] - res.centroids[None, :, :]) ** 2, axis=-1)  # [P, K]
    member = clustering.point_valid[:, None] & (res.assign[:, None] == jnp.arange(k_max)[None, :])
    nearest = jnp.argmin(jnp.where(member, d2, jnp.inf), axis=0)
    has = jnp.any(member, axis=0) & clustering.active
    return clustering.points[nearest], has


def _check_inputs(belief, frontier, field, cfg, resolution, sensor_range_m) -> None:
    shape = np.shape(belief)
    if len(shape) != 2:
        raise ValueError(f"find_candidates: belief must be 2-D [H, W], got shape {shape}")
    for name, arr in (("frontier", frontier), ("distance_field_cells", field)):
        if np.shape(arr) != shape:
            raise ValueError(f"find_candidates: {name} has shape {np.shape(arr)}, the belief {shape}")
    if not isinstance(cfg, FrontierConfig):
        raise ValueError(f"find_candidates: cfg must be a FrontierConfig, got {type(cfg).__name__}")
    grid.require_positive_resolution(resolution)
    if not (np.isfinite(float(sensor_range_m)) and float(sensor_range_m) > 0):
        raise ValueError(f"find_candidates: sensor_range_m must be > 0, got {sensor_range_m}")


def find_candidates(
    belief: jax.Array,
    frontier: jax.Array,
    distance_field_cells: jax.Array,
    key: jax.Array,
    cfg: FrontierConfig,
    resolution: float,
    sensor_range_m: float,
    *,
    field_cell_m: float | None = None,
) -> Candidates:
    """Candidate frontier locations with their size, information gain g and path distance d.

    Args:
        belief: int8[H, W] belief grid.
        frontier: bool[H, W], normally ``frontier_mask(belief)``.
        distance_field_cells: float32[H, W], the robot's distance field in cells
            (``planning.distance_field``); ``inf`` = unreachable. Only reachable frontier cells are
            clustered, and ``distance = field[rc] * field_cell_m``.
        key: ``jax.random`` key (subsampling and k-means++ restarts).
        cfg: ``FrontierConfig`` (static).
        resolution: belief cell size in metres (a Python number).
        sensor_range_m: the laser's maximum range, the default gain radius (a Python number).
        field_cell_m: metres per unit of the field; default ``resolution``.

    Returns:
        ``Candidates`` with ``K = cfg.k_max`` slots (see the module docstring for the method).
    """
    _check_inputs(belief, frontier, distance_field_cells, cfg, resolution, sensor_range_m)
    field = jnp.asarray(distance_field_cells, jnp.float32)
    reach = jnp.asarray(frontier, bool) & jnp.isfinite(field)
    clustering = cluster_frontier(reach, key, cfg)
    rc, valid = _snap(clustering)
    # Valid first (k-means can empty a cluster that lies between two others), the largest first.
    counts = jnp.where(valid, clustering.result.counts, -1)
    order = jnp.argsort(-counts, stable=True)
    rc, valid, counts = rc[order], valid[order], counts[order]
    rc = jnp.where(valid[:, None], rc, 0).astype(jnp.int32)
    size = jnp.where(valid, jnp.round(counts.astype(jnp.float32) * clustering.scale), 0).astype(jnp.int32)
    gain = jnp.where(valid, information_gain(belief, rc, gain_radius_cells(cfg, resolution, sensor_range_m)), 0.0)
    cell_m = float(resolution if field_cell_m is None else field_cell_m)
    distance = jnp.where(valid, field[rc[:, 0], rc[:, 1]] * cell_m, jnp.inf)
    return Candidates(rc=rc, valid=valid, size=size, gain=gain.astype(jnp.float32), distance=distance.astype(jnp.float32))
