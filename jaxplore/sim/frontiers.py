"""Frontiers and the candidate locations the robot chooses between (paper, section III-B1).

**Frontier cells.** The paper splits the map into an open layer and an unknown layer, dilates the
unknown layer and ANDs it with the open layer: ``frontier_mask(belief, 8)`` does exactly that with a
3 x 3 dilation, so a frontier cell is a free cell with an unknown 8-neighbour. The default is the
4-neighbourhood (``FrontierConfig.neighbourhood``), which leaves out wall corners whose unknown
interior shows only diagonally (see ``frontier_mask``).

**Candidates, one location per boundary.** "Frontier boundaries are then clustered using k-means to
represent individual locations, with each location representing a single boundary." The paper does
not say how k was chosen; here k comes from the boundaries themselves (``find_candidates``):

1. Only *reachable* frontier cells take part (finite robot distance field): a boundary the robot
   cannot get to is no choice at all, and leaving it out keeps the ``K`` slots for real options.
2. The grid is cut into blocks of ``link_m`` metres a side (``B = FrontierConfig.block_cells``
   cells: 4 at 0.1 m, 2 at 0.2 m, so the blocks cover the same ground at either resolution); each
   block holding frontier cells becomes one k-means point at the centroid of those cells, weighted
   by their number. For k-means this is the same objective up to the (constant) scatter inside the
   blocks, at a fraction of the points: a boundary is a thin line, so a B x B block holds about B
   of its cells. At most ``FrontierConfig.max_points`` blocks (``max_frontier_length_m /
   link_m``) are used, a uniform random subset (by ``key``) when there are more (``size`` is then
   scaled back to cells).
3. Connected boundaries = 8-connected frontier blocks (``candidates.label_components``), so pieces
   of one boundary closer than about a block are one boundary. Boundaries shorter than
   ``min_cluster_length_m`` (frontier cells times the resolution) are dropped as noise; the
   ``k_max`` largest give k and seed one centroid each at their mean; the blocks of boundaries
   beyond ``k_max`` stay and join the nearest cluster. (When every boundary is below that length,
   they are all kept: they are then the remaining frontier, not noise next to it.)
4. Weighted k-means (Lloyd, ``kmeans_iters`` steps) from those seeds; with ``kmeans_inits > 1``,
   greedy k-means++ restarts with the same k compete on a random subset of the blocks and the
   start with the lowest within-cluster inertia is refined on all of them (plain k-means practice:
   one seed per boundary is a good start, but a long curved boundary next to several small ones
   is a local minimum that the restarts get out of).
5. Each location is snapped to a frontier cell of its cluster: the one nearest the centroid inside
   the member block nearest the centroid (a cell the robot can reach and stand on; the centroid of a
   curved boundary may lie in an obstacle).

**Information gain g** of a location: the number of unknown cells whose centres lie within
``gain_radius_m`` of it (a disc; default the sensor's maximum range, what one scan from there could
reveal at most), counted exactly for all candidates at once (``candidates.disc_counts``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxplore.config import FrontierConfig
from jaxplore.sim import candidates as cand
from jaxplore.sim import grid

_SEED_POINTS = 256  # points the k-means++ restarts draw their seeds from


def frontier_mask(belief: jax.Array, neighbourhood: int = 4) -> jax.Array:
    """bool[H, W]: free cells with an unknown neighbour. Cells beyond the grid count as not unknown.

    ``neighbourhood = 8`` is the paper's operation exactly (the unknown layer dilated 3 x 3, AND the
    free layer). ``neighbourhood = 4`` (the default, as explore_lite does) counts only the four
    edge neighbours. The difference is the free cells that touch the unknown only at a corner: in a
    building those are almost all corners of walls whose unknown *interior* shows through
    diagonally (``##?`` above ``F#``), which no beam can ever reach. Under the 8 rule they stay
    frontiers for ever and robots spend most of a long episode driving to them for nothing; under
    the 4 rule a real boundary loses nothing, because a diagonal unknown cell whose two in-between
    cells are not both occupied is an edge neighbour of one of them (or of this cell).

    Args:
        belief: int8[H, W] with the codes of ``jaxplore.sim.grid``.
        neighbourhood: 4 or 8 (static).
    """
    if neighbourhood not in (4, 8):
        raise ValueError(f"frontier neighbourhood must be 4 or 8, got {neighbourhood}")
    # Shifted ORs: the same result as a binary dilation, several times cheaper than a
    # reduce_window on a CPU.
    unknown = belief == grid.UNKNOWN
    rows = unknown | grid.shift(unknown, 1, 0) | grid.shift(unknown, -1, 0)
    if neighbourhood == 8:
        dilated = rows | grid.shift(rows, 0, 1) | grid.shift(rows, 0, -1)
    else:
        dilated = rows | grid.shift(unknown, 0, 1) | grid.shift(unknown, 0, -1)
    return dilated & (belief == grid.FREE)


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
    """What ``cluster_frontier`` found: the block points and the k-means over them (tests, plots)."""

    points: jax.Array  # float32[P, 2]: centroid (row, col) of the frontier cells of each used block
    weights: jax.Array  # float32[P]: frontier cells in each block; 0 = slot unused (or noise)
    blocks: jax.Array  # int32[P]: flat index of the block on the coarse grid of block_cells blocks
    k: jax.Array  # int32: number of clusters (boundaries kept, at most K)
    active: jax.Array  # bool[K]: cluster slots in use
    result: cand.KMeansResult  # the winning (weighted) k-means run
    scale: jax.Array  # float32: frontier cells per selected cell (>= 1; 1 when no block was left out)

    @property
    def point_valid(self) -> jax.Array:
        """bool[P]: slots holding a block that takes part."""
        return self.weights > 0


def gain_radius_cells(cfg: FrontierConfig, resolution: float, sensor_range_m: float) -> float:
    """The information-gain radius in cells (``cfg.gain_radius_m``, or the sensor range)."""
    radius_m = cfg.gain_radius_m if cfg.gain_radius_m is not None else sensor_range_m
    return float(radius_m) / float(resolution)


def information_gain(belief: jax.Array, rc: jax.Array, radius_cells: float) -> jax.Array:
    """float32[K]: unknown cells whose centres lie within ``radius_cells`` of each cell ``rc[k]``."""
    return cand.disc_counts(belief == grid.UNKNOWN, rc, radius_cells).astype(jnp.float32)


def cluster_frontier(
    frontier: jax.Array, key: jax.Array, cfg: FrontierConfig, resolution: float
) -> Clustering:
    """Steps 2-4 of the module docstring on a bool[H, W] mask of (reachable) frontier cells.

    ``cfg`` and ``resolution`` (the cell size in metres, a Python number) are static: they give the
    block side in cells, the number of point slots ``P = min(cfg.max_points, blocks)`` and the
    noise threshold in cells.
    """
    block, k_max = cfg.block_cells(resolution), cfg.k_max
    key_sample, key_init = jax.random.split(key)

    # 2. Blocks as weighted points; at most P of them (a uniform random subset beyond).
    count, sum_r, sum_c = cand.block_stats(frontier, block)
    occupied = count > 0
    n_blocks = count.size
    p_take = min(cfg.max_points, n_blocks)
    score = jnp.where(occupied.reshape(-1), 1.0 + jax.random.uniform(key_sample, (n_blocks,)), 0.0)
    top, blocks = jax.lax.top_k(score, p_take)
    blocks = blocks.astype(jnp.int32)
    taken = top > 0
    cells = jnp.where(taken, count.reshape(-1)[blocks], 0)
    weights = cells.astype(jnp.float32)
    points = jnp.stack([sum_r.reshape(-1)[blocks], sum_c.reshape(-1)[blocks]], axis=-1).astype(jnp.float32)
    points = points / jnp.maximum(cells, 1)[:, None].astype(jnp.float32)
    scale = jnp.sum(count).astype(jnp.float32) / jnp.maximum(jnp.sum(cells), 1).astype(jnp.float32)

    # 3. Boundaries = connected occupied blocks; sizes in (estimated) frontier cells.
    labels = cand.label_components(occupied).reshape(-1)
    point_label = jnp.where(taken, labels[blocks], n_blocks)
    boundary_cells = jax.ops.segment_sum(weights, point_label, num_segments=n_blocks + 1)[:n_blocks] * scale
    big_enough = boundary_cells >= cfg.min_boundary_cells(resolution)
    # Small boundaries are noise only while a real one exists: when nothing else is left they are
    # the remaining frontier, and dropping them would leave a robot with no candidate at all.
    big_enough = jnp.where(jnp.any(big_enough), big_enough, boundary_cells > 0)
    weights = jnp.where(taken & big_enough[jnp.minimum(point_label, n_blocks - 1)], weights, 0.0)
    top_cells, top_labels = jax.lax.top_k(jnp.where(big_enough, boundary_cells, 0.0), min(k_max, n_blocks))
    if top_cells.shape[0] < k_max:  # fewer blocks than slots: pad the slot arrays
        top_cells = jnp.pad(top_cells, (0, k_max - top_cells.shape[0]))
        top_labels = jnp.pad(top_labels, (0, k_max - top_labels.shape[0]))
    active = top_cells > 0
    k = jnp.sum(active.astype(jnp.int32))
    sums = jax.ops.segment_sum(points * weights[:, None], point_label, num_segments=n_blocks + 1)
    seeds = sums[top_labels] / jnp.maximum(top_cells / scale, 1e-30)[:, None]

    # 4. Lloyd from the boundary seeds and from several greedy k-means++ starts with the same k, all
    # on a prefix of the points (``top_k`` returned them in random order, valid ones first, so the
    # prefix is a uniform random subset, and all of them when there are few); the start with the
    # lowest inertia there is then refined on all points.
    n_seed = min(p_take, _SEED_POINTS)
    start = seeds
    if cfg.kmeans_inits > 1:
        sub_points, sub_weights = points[:n_seed], weights[:n_seed]
        boundary = cand.kmeans(sub_points, sub_weights, seeds, active, cfg.kmeans_iters)
        restart = cand.best_of_restarts(
            key_init, sub_points, sub_weights, active, cfg.kmeans_iters, cfg.kmeans_inits - 1
        )
        start = jnp.where(restart.inertia < boundary.inertia, restart.centroids, boundary.centroids)
    result = cand.kmeans(points, weights, start, active, cfg.kmeans_iters)
    return Clustering(
        points=points, weights=weights, blocks=blocks, k=k, active=active, result=result, scale=scale
    )


def _snap(frontier: jax.Array, clustering: Clustering, block: int) -> tuple[jax.Array, jax.Array]:
    """(int32[K, 2] frontier cell nearest each centroid within its nearest member block, bool[K])."""
    res = clustering.result
    k_max = res.centroids.shape[0]
    d2 = cand._sq_dists(clustering.points, res.centroids)  # [P, K]
    member = clustering.point_valid[:, None] & (res.assign[:, None] == jnp.arange(k_max)[None, :])
    nearest = clustering.blocks[jnp.argmin(jnp.where(member, d2, jnp.inf), axis=0)]
    has = jnp.any(member, axis=0) & clustering.active
    h, w = frontier.shape
    wb = -(-w // block)
    padded = jnp.pad(frontier, ((0, -h % block), (0, -w % block)))
    offsets = np.stack(np.meshgrid(np.arange(block), np.arange(block), indexing="ij"), -1).reshape(-1, 2)

    def in_block(b, centroid):
        corner = jnp.stack([b // wb, b % wb]) * block
        cells = corner[None, :] + offsets
        window = jax.lax.dynamic_slice(padded, (corner[0], corner[1]), (block, block)).reshape(-1)
        dist = jnp.sum((cells.astype(jnp.float32) - centroid) ** 2, axis=-1)
        return cells[jnp.argmin(jnp.where(window, dist, jnp.inf))]

    return jax.vmap(in_block)(nearest, res.centroids).astype(jnp.int32), has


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
    clustering = cluster_frontier(reach, key, cfg, resolution)
    rc, valid = _snap(reach, clustering, cfg.block_cells(resolution))
    # Valid first (k-means can empty a cluster that lies between two others), the largest first.
    counts = jnp.where(valid, clustering.result.mass, -1.0)
    order = jnp.argsort(-counts, stable=True)
    rc, valid, counts = rc[order], valid[order], counts[order]
    rc = jnp.where(valid[:, None], rc, 0).astype(jnp.int32)
    size = jnp.where(valid, jnp.round(counts.astype(jnp.float32) * clustering.scale), 0).astype(jnp.int32)
    gain = jnp.where(
        valid, information_gain(belief, rc, gain_radius_cells(cfg, resolution, sensor_range_m)), 0.0
    )
    cell_m = float(resolution if field_cell_m is None else field_cell_m)
    distance = jnp.where(valid, field[rc[:, 0], rc[:, 1]] * cell_m, jnp.inf)
    return Candidates(
        rc=rc, valid=valid, size=size, gain=gain.astype(jnp.float32), distance=distance.astype(jnp.float32)
    )
