"""The probabilistic belief update, whose expected information gain is differentiable in the pose.

``jaxplore.sim.mapping.integrate_scan`` marks cells FREE / OCCUPIED and counts the cells that became
known: an integer, piecewise constant in the pose. Here the same update is taken in expectation
over the soft laser of ``jaxplore.soft.soft_lidar`` (a world of occupancy probabilities, each beam a
distribution over where it stops), so the expected number of newly known cells is a smooth
function of the pose (and of the world's probabilities and the sensor parameters).

The belief (``SoftBelief``) holds, per cell, the occupancy log-odds ``l`` (0 = no information)
and the probability ``known`` that the cell has been observed. For one beam and one cell ``j`` of
its exact traversal (``soft_lidar.traverse``), with ``T_j`` the probability that the beam reaches
the cell and ``w_j`` that it stops in it:

- ``P(seen occupied) = w_j``: the beam ends in the cell (the hard mapper marks it OCCUPIED);
- ``P(seen free) = (T_j - w_j) (1 - exp(-c_j / chord_scale))``: the beam passes through it; the
  chord factor makes a cell that the beam only clips contribute in proportion to the clipped
  length (so nothing jumps when a cell enters or leaves a beam's path, and the gain stays smooth),
  and a cell crossed by ``chord_scale`` cells or more counts fully;
- the beams of a scan observe independently: per cell, ``P(not seen by the scan) = prod over
  beams (1 - P(seen))`` (summed as logs, so a cell crossed by many beams is not over-counted).

Then ``known' = 1 - (1 - known) P(not seen)``, the **expected gain** is ``sum(known' - known)``
(the expected number of cells that go from unknown to known), and the log-odds move by
``l_hit P(seen occupied by the scan) + l_miss P(seen free by the scan)``, clamped smoothly to
``+-l_max`` (``l_max tanh(l / l_max)``: no flat clip, no zero gradient).

What it is for: gradients of the information a scan would gather with respect to where it is
taken (``jax.grad(expected_gain, argnums=pose)``), for analysis, active-sensing experiments or a
differentiable surrogate of the paper's g. What it is not: a replacement for the hard mapper in
the simulator (its cells are fractional and it does not reproduce the OCCUPIED > FREE precedence
exactly), nor a mapper for real scans (use ``jaxplore.bridge.LogOddsMap``). On a 0/1 world from a
free pose its thresholded known set matches ``integrate_scan``'s (Jaccard 0.99, tested >= 0.98),
its classes agree on the cells both know, and its expected gain is within about 1 % of the hard
gain (tested within 3 %; it is a little lower, as clipped corners count only in part).
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxplore.config import SensorConfig
from jaxplore.sim.grid import FREE, OCCUPIED, UNKNOWN
from jaxplore.soft.soft_lidar import (
    SensorParams,
    extinction,
    stop_distribution_from_extinction,
    validate_soft_inputs,
)

_FLOOR = 1e-30  # floor of a probability inside a log (only reached where float32 rounds 1 - p to 0)


@dataclass(frozen=True)
class SoftMapConfig:
    """Settings of the soft belief update.

    Attributes:
        l_hit: log-odds added to a cell the scan certainly sees occupied (2: p = 0.88 from unknown).
        l_miss: log-odds added to a cell the scan certainly sees free (-2: p = 0.12).
        l_max: the log-odds are kept within ``+-l_max`` by ``l_max tanh(l / l_max)``.
        chord_scale: cells; a beam that crosses this much of a cell sees it with probability
            ``1 - 1/e`` (0.1: a beam clipping a corner sees it partly, one crossing it fully).
        known_logodds: ``to_belief`` exports a known cell as OCCUPIED above this log-odds and FREE
            otherwise.
    """

    l_hit: float = 2.0
    l_miss: float = -2.0
    l_max: float = 6.0
    chord_scale: float = 0.1
    known_logodds: float = 0.0

    def __post_init__(self):
        if not self.l_hit > 0:
            raise ValueError(f"SoftMapConfig.l_hit must be > 0, got {self.l_hit}")
        if not self.l_miss < 0:
            raise ValueError(f"SoftMapConfig.l_miss must be < 0, got {self.l_miss}")
        if not self.l_max > 0:
            raise ValueError(f"SoftMapConfig.l_max must be > 0, got {self.l_max}")
        if not self.chord_scale > 0:
            raise ValueError(f"SoftMapConfig.chord_scale must be > 0, got {self.chord_scale}")


@struct.dataclass
class SoftBelief:
    """The probabilistic belief map."""

    log_odds: jax.Array  # float[H, W]: occupancy log-odds, 0 = no information
    known: jax.Array  # float[H, W]: probability that the cell has been observed, in [0, 1]


def unknown_soft_belief(shape: tuple[int, int], dtype=float) -> SoftBelief:
    """A belief with nothing observed."""
    return SoftBelief(log_odds=jnp.zeros(shape, dtype), known=jnp.zeros(shape, dtype))


def from_belief(belief, cfg: SoftMapConfig = SoftMapConfig(), dtype=float) -> SoftBelief:
    """The soft belief of an int8 belief grid: known cells certain, with ``+-l_hit``/``l_miss`` log-odds."""
    belief = jnp.asarray(belief)
    log_odds = jnp.where(belief == OCCUPIED, cfg.l_hit, jnp.where(belief == FREE, cfg.l_miss, 0.0))
    return SoftBelief(log_odds=log_odds.astype(dtype), known=(belief != UNKNOWN).astype(dtype))


def to_belief(soft: SoftBelief, threshold: float = 0.5, cfg: SoftMapConfig = SoftMapConfig()) -> jax.Array:
    """int8[H, W]: UNKNOWN where ``known < threshold``, else OCCUPIED / FREE by the log-odds."""
    occupied = soft.log_odds > cfg.known_logodds
    coded = jnp.where(occupied, jnp.int8(OCCUPIED), jnp.int8(FREE))
    return jnp.where(soft.known >= threshold, coded, jnp.int8(UNKNOWN))


def _log_not(p):
    return jnp.log(jnp.maximum(1.0 - p, _FLOOR))


def scan_observation(
    sigma, pose, params: SensorParams, sensor: SensorConfig, resolution: float, cfg: SoftMapConfig
):
    """Per cell, the log-probabilities that one scan does NOT see it (any / occupied / free).

    Args:
        sigma: float[H, W] extinction of the world (``soft_lidar.extinction(prob)``).
    Returns:
        ``(log_unseen, log_not_hit, log_not_free)``, each float[H, W] (0 where no beam goes).
    """
    dist, tr = stop_distribution_from_extinction(sigma, pose, params, sensor, resolution)
    seen_free = (dist.reach - dist.weight) * -jnp.expm1(-tr.chord / cfg.chord_scale)
    seen_hit = dist.weight
    h, w = sigma.shape
    inside = (tr.row >= 0) & (tr.row < h) & (tr.col >= 0) & (tr.col < w)
    flat = jnp.where(inside, tr.row * w + tr.col, h * w).reshape(-1)  # h * w: dropped
    values = jnp.stack([_log_not(seen_free + seen_hit), _log_not(seen_hit), _log_not(seen_free)], axis=-1)
    summed = jnp.zeros((h * w, 3), values.dtype).at[flat].add(values.reshape(-1, 3), mode="drop")
    summed = summed.reshape(h, w, 3)
    return summed[..., 0], summed[..., 1], summed[..., 2]


def _update(
    belief: SoftBelief,
    sigma,
    pose,
    params: SensorParams,
    sensor: SensorConfig,
    resolution: float,
    cfg: SoftMapConfig,
):
    log_unseen, log_not_hit, log_not_free = scan_observation(sigma, pose, params, sensor, resolution, cfg)
    unseen = jnp.exp(log_unseen)
    known = 1.0 - (1.0 - belief.known) * unseen
    gain = jnp.sum(known - belief.known)
    step = cfg.l_hit * -jnp.expm1(log_not_hit) + cfg.l_miss * -jnp.expm1(log_not_free)
    log_odds = cfg.l_max * jnp.tanh((belief.log_odds + step) / cfg.l_max)
    return SoftBelief(log_odds=log_odds, known=known), gain


def expected_update_from_extinction(
    belief: SoftBelief,
    sigma,
    pose,
    params: SensorParams,
    sensor: SensorConfig,
    resolution: float,
    cfg: SoftMapConfig = SoftMapConfig(),
):
    """``expected_update`` for a precomputed world extinction (unchecked; jit it yourself)."""
    return _update(belief, sigma, pose, params, sensor, resolution, cfg)


def _expected_update(belief, world_prob, pose, params, sensor, resolution, cfg):
    return _update(belief, extinction(world_prob), pose, params, sensor, resolution, cfg)


expected_update_unchecked = jax.jit(_expected_update, static_argnames=("sensor", "resolution", "cfg"))
"""``expected_update`` without input checks and with ``params`` required."""


def expected_update(
    belief: SoftBelief,
    world_prob,
    pose,
    sensor: SensorConfig,
    resolution: float,
    params: SensorParams | None = None,
    cfg: SoftMapConfig = SoftMapConfig(),
):
    """The belief after one scan from ``pose``, in expectation over the soft laser, and its gain.

    Args:
        belief: the ``SoftBelief`` before the scan (float[H, W] fields).
        world_prob: float[H, W] occupancy probabilities of the world (or a bool ground truth).
        pose: float[3] robot pose ``(x, y, yaw)``, metres and radians.
        sensor: the laser (static); its calibration fields are the default ``params``.
        resolution: cell size in metres (static).
        params: differentiable sensor parameters (``None``: from ``sensor``).
        cfg: the update's settings (static).

    Returns:
        ``(SoftBelief, gain)``: the updated belief and float[] the expected number of newly known
        cells, differentiable with respect to the pose, the world and the parameters.

    Raises:
        ValueError: on bad shapes or values.
    """
    validate_soft_inputs(world_prob, pose, sensor, resolution)
    if np.shape(belief.log_odds) != np.shape(world_prob) or np.shape(belief.known) != np.shape(world_prob):
        raise ValueError(
            f"belief fields {np.shape(belief.log_odds)}, {np.shape(belief.known)} must match the world "
            f"{np.shape(world_prob)}"
        )
    world_prob = jnp.asarray(world_prob)
    dtype = jnp.asarray(belief.known).dtype
    pose = jnp.asarray(pose, dtype)
    if params is None:
        params = SensorParams.from_config(sensor, dtype)
    return expected_update_unchecked(belief, world_prob, pose, params, sensor, float(resolution), cfg)


def expected_gain(
    belief: SoftBelief,
    world_prob,
    pose,
    sensor: SensorConfig,
    resolution: float,
    params: SensorParams | None = None,
    cfg: SoftMapConfig = SoftMapConfig(),
) -> jax.Array:
    """float[]: the expected number of cells a scan from
    ``pose`` would make known (see ``expected_update``)."""
    return expected_update(belief, world_prob, pose, sensor, resolution, params, cfg)[1]
