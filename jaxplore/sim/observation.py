"""The network input: a 3 x size x size image of the belief, the candidates and the robot.

Paper, section III-B1: the belief grid is grouped into ``R x R`` regions; in each region the counts
of open, occupied and unknown cells are weighted by ``w_open = 0.08``, ``w_occupied = 0.9``,
``w_unknown = 0.02`` and the region takes the class with the largest weighted count; the region
grid is then resized to ``size x size`` by nearest neighbour. The paper's regions are 10 cells of
0.1 m; here a region is ``ObservationConfig.region_m`` metres a side (1 m), so
``R = region_m / resolution`` cells (``ObservationConfig.cells_per_region``: 10 at 0.1 m, 5 at
0.2 m) and the same map gives the same picture at any cell size that divides 1 m. Every function
therefore takes the belief ``resolution`` in metres (a static Python number).

Choices the paper leaves open (all documented here, tested in ``tests/test_observation.py``):

- **Edges.** A grid whose side is not a multiple of ``R`` is padded at its far edges
  (highest rows and columns) with UNKNOWN up to the next multiple, so a partial edge region votes
  with the missing cells counted as unknown (outside the map is unknown to the robot).
- **Cell classes.** ``FREE`` is open, ``OCCUPIED`` is occupied, every other code (``UNKNOWN``)
  is unknown.
- **Ties.** Occupied beats open beats unknown (an obstacle is the detail most costly to lose).
  The weighted counts are compared exactly: the weights are turned into exact fractions at trace
  time (0.08, 0.9, 0.02 = 4/50, 45/50, 1/50), so e.g. 8 occupied vs 90 open cells is a true tie
  (7.2 = 7.2) that goes to occupied, with no floating-point noise deciding it. Weights that have
  no small exact fraction fall back to a float32 comparison.
- **Nearest neighbour.** Image pixel ``p`` (of ``size``) shows region
  ``floor((p + 0.5) * n_regions / size)``, i.e. the region under the pixel's centre (the
  half-pixel mapping of OpenCV / PIL); computed in integers as ``((2p + 1) n) // (2 size)``.
- **Candidates and robot** use the same map: padded grid of ``Hp = n_regions * R``
  cells per side, cell ``r`` (centre ``r + 0.5``) lands in pixel ``floor((r + 0.5) * size / Hp)``,
  the pixel whose area holds the cell's centre. Every candidate lands in exactly one pixel, even
  where the downscaled grid has more regions than pixels (80 m worlds: 80 regions -> 64 pixels).
  Candidates outside the grid or marked invalid are not drawn; the robot is clipped into the grid.
- **Encoding.** Channel 0: free ``value_free`` 0.0, unknown ``value_unknown`` 0.5, occupied
  ``value_occupied`` 1.0 (``ObservationConfig``). Channels 1 and 2: 1.0 at the pixels of the valid
  candidates / of the robot, 0 elsewhere (several candidates in one pixel still give 1.0).
- **Orientation.** Image row 0 is grid row 0, the map's lowest y (docs/design.md#conventions); nothing is
  flipped. A plot of it needs ``origin="lower"``.
- **Shape.** Rows and columns are scaled independently, so a non-square grid (a real map) is
  stretched to the square image; the simulator's grids are square.

Everything is pure ``jax.numpy`` with static shapes: jit- and vmap-able, one compile per grid shape
and config.
"""

from __future__ import annotations

import math
from fractions import Fraction

import jax
import jax.numpy as jnp
import numpy as np

from jaxplore.config import ObservationConfig
from jaxplore.sim.grid import FREE, OCCUPIED, UNKNOWN

# Class order of the vote; argmax returns the first maximum, so this order is the tie-break.
_VOTE_CODES = (OCCUPIED, FREE, UNKNOWN)


def _check_config(cfg: ObservationConfig) -> None:
    weights = (cfg.w_open, cfg.w_occupied, cfg.w_unknown)
    if any(not math.isfinite(w) or w < 0 for w in weights):
        raise ValueError(f"ObservationConfig weights must be finite and >= 0, got {weights}")
    if not any(w > 0 for w in weights):
        raise ValueError("ObservationConfig weights are all 0: the region vote would be meaningless")


def _check_grid(shape: tuple[int, ...]) -> None:
    if len(shape) != 2 or shape[0] < 1 or shape[1] < 1:
        raise ValueError(f"belief must be a non-empty 2-D grid [H, W], got shape {tuple(shape)}")


def _vote_weights(cfg: ObservationConfig, r: int):
    """The vote weights in ``_VOTE_CODES`` order: exact integers if possible (no int32 overflow in
    an ``r x r`` region), else float32."""
    weights = (cfg.w_occupied, cfg.w_open, cfg.w_unknown)
    fractions = [Fraction(w).limit_denominator(10_000) for w in weights]
    exact = all(abs(float(f) - w) <= 1e-12 * max(1.0, abs(w)) for f, w in zip(fractions, weights))
    denominator = math.lcm(*(f.denominator for f in fractions))
    scaled = [int(f * denominator) for f in fractions]
    if exact and max(scaled) * r**2 < 2**31:
        return jnp.asarray(scaled, jnp.int32)
    return jnp.asarray(weights, jnp.float32)


def region_shape(grid_shape: tuple[int, int], cfg: ObservationConfig, resolution: float) -> tuple[int, int]:
    """Regions per side, ``(ceil(H / R), ceil(W / R))`` with ``R = cfg.cells_per_region(resolution)``."""
    r = cfg.cells_per_region(resolution)
    return (-(-grid_shape[0] // r), -(-grid_shape[1] // r))


def region_vote(belief: jax.Array, cfg: ObservationConfig, resolution: float) -> jax.Array:
    """int8[ceil(H/R), ceil(W/R)]: the class code of each ``R x R`` region by the weighted vote.

    ``R = cfg.cells_per_region(resolution)`` (``resolution``: the belief's cell size in metres);
    the edges are padded with UNKNOWN (module doc). Codes are the belief's (``FREE``,
    ``OCCUPIED``, ``UNKNOWN``).
    """
    _check_config(cfg)
    _check_grid(belief.shape)
    r = cfg.cells_per_region(resolution)
    h, w = belief.shape
    hr, wr = region_shape((h, w), cfg, resolution)
    padded = jnp.pad(jnp.asarray(belief), ((0, hr * r - h), (0, wr * r - w)), constant_values=UNKNOWN)
    blocks = padded.reshape(hr, r, wr, r)
    occupied = jnp.sum(blocks == OCCUPIED, axis=(1, 3), dtype=jnp.int32)
    free = jnp.sum(blocks == FREE, axis=(1, 3), dtype=jnp.int32)
    unknown = r * r - occupied - free
    weights = _vote_weights(cfg, r)
    votes = jnp.stack([occupied, free, unknown], axis=-1).astype(weights.dtype) * weights
    winner = jnp.argmax(votes, axis=-1)
    return jnp.asarray(_VOTE_CODES, jnp.int8)[winner]


def nearest_indices(n_src: int, n_dst: int) -> np.ndarray:
    """int32[n_dst]: the source index each destination pixel shows, ``((2p + 1) n_src) // (2 n_dst)``."""
    return ((2 * np.arange(n_dst) + 1) * n_src // (2 * n_dst)).astype(np.int32)


def resize_nearest(image: jax.Array, size: int) -> jax.Array:
    """``image[H, W]`` resized to ``[size, size]`` by nearest neighbour (pixel-centre mapping)."""
    rows = nearest_indices(image.shape[0], size)
    cols = nearest_indices(image.shape[1], size)
    return image[rows][:, cols]


def downscale_belief(belief: jax.Array, cfg: ObservationConfig, resolution: float) -> jax.Array:
    """int8[size, size]: the paper's two-step down-scaling of an int8[H, W] belief of ``resolution`` m cells.

    ``region_vote`` (weighted vote per ``region_m`` region, UNKNOWN padding) then
    ``resize_nearest`` to ``cfg.size``. Codes stay belief codes; ``observe`` turns them to numbers.
    """
    return resize_nearest(region_vote(belief, cfg, resolution), cfg.size)


def cell_to_pixel(
    rc: jax.Array, grid_shape: tuple[int, int], cfg: ObservationConfig, resolution: float
) -> jax.Array:
    """int32[..., 2]: the image pixel ``(row, col)`` holding each grid cell ``(row, col)``.

    ``floor((r + 0.5) * size / Hp)`` per axis with ``Hp`` the padded grid side (module doc). Cells
    outside the grid map outside ``[0, size)``-ish too; callers mask or clip them.
    """
    r = cfg.cells_per_region(resolution)
    hr, wr = region_shape(grid_shape, cfg, resolution)
    padded = jnp.asarray([hr * r, wr * r], jnp.int32)
    rc = jnp.asarray(rc, jnp.int32)
    # floor division of a possibly negative numerator is still a floor, so outside stays outside.
    return jnp.floor_divide((2 * rc + 1) * cfg.size, 2 * padded)


def observe(
    belief: jax.Array,
    robot_rc: jax.Array,
    candidate_rc: jax.Array,
    candidate_valid: jax.Array,
    cfg: ObservationConfig,
    resolution: float,
) -> jax.Array:
    """float32[3, size, size]: the network input (paper, Fig. 2, "Input: 3x64x64").

    Args:
        belief: int8[H, W], belief codes (-1 unknown, 0 free, 100 occupied); any H, W >= 1.
        robot_rc: int32[2], the robot's cell ``(row, col)`` (clipped into the grid).
        candidate_rc: int32[K, 2], the candidate frontier cells ``(row, col)``.
        candidate_valid: bool[K], which candidate slots are real.
        cfg: the observation config (static under jit).
        resolution: the belief's cell size in metres (a Python number, static under jit); with
            ``cfg.region_m`` it gives the region side in cells (a ``ValueError`` unless it divides
            ``region_m``).

    Returns:
        Channel 0: the down-scaled belief encoded as ``value_free`` / ``value_unknown`` /
        ``value_occupied``; channel 1: 1.0 at each valid candidate's pixel; channel 2: 1.0 at the
        robot's pixel. Row 0 = the lowest y (not flipped). See the module doc for every mapping.
    """
    _check_grid(belief.shape)
    candidate_rc = jnp.asarray(candidate_rc, jnp.int32)
    if candidate_rc.ndim != 2 or candidate_rc.shape[-1] != 2:
        raise ValueError(f"candidate_rc must be int[K, 2], got shape {candidate_rc.shape}")
    candidate_valid = jnp.asarray(candidate_valid, bool)
    if candidate_valid.shape != candidate_rc.shape[:1]:
        raise ValueError(
            f"candidate_valid must be bool[{candidate_rc.shape[0]}], got shape {candidate_valid.shape}"
        )
    size = cfg.size
    h, w = belief.shape

    codes = downscale_belief(belief, cfg, resolution)
    grid = jnp.where(
        codes == FREE,
        jnp.float32(cfg.value_free),
        jnp.where(codes == OCCUPIED, jnp.float32(cfg.value_occupied), jnp.float32(cfg.value_unknown)),
    )

    inside = (
        (candidate_rc[:, 0] >= 0)
        & (candidate_rc[:, 0] < h)
        & (candidate_rc[:, 1] >= 0)
        & (candidate_rc[:, 1] < w)
    )
    show = candidate_valid & inside
    cand_px = jnp.clip(cell_to_pixel(candidate_rc, (h, w), cfg, resolution), 0, size - 1)
    flat = cand_px[:, 0] * size + cand_px[:, 1]
    candidates = (
        jnp.zeros(size * size, jnp.float32).at[flat].max(show.astype(jnp.float32)).reshape(size, size)
    )

    robot = jnp.clip(jnp.asarray(robot_rc, jnp.int32), 0, jnp.asarray([h - 1, w - 1], jnp.int32))
    robot_px = cell_to_pixel(robot, (h, w), cfg, resolution)
    robot_img = jnp.zeros((size, size), jnp.float32).at[robot_px[0], robot_px[1]].set(1.0)

    return jnp.stack([grid, candidates, robot_img])
