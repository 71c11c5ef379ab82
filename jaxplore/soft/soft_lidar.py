"""The differentiable laser: expected ranges over an occupancy-probability grid.

``jaxplore.sim.lidar.scan`` casts beams through a 0/1 grid: its ranges have no derivative with respect
to the map, and a beam that grazes a corner flips between two walls. This module is its soft
counterpart: the world is a grid of occupancy *probabilities*, each beam is a distribution over
where it stops, and the expected reading is differentiable with respect to the probabilities, the
pose and the sensor parameters (``SensorParams``: range bias and scale, angular offset, mounting
offset, noise).

The model (docs/design.md#conventions: metres, radians, ``grid[row, col]``, row 0 = lowest y):

- **Exact traversal.** A beam passes through a sequence of cells; for each it has an entry
  distance ``d_j`` and a chord ``c_j`` (the length of beam inside the cell, truncated at the
  range), in closed form and in order (``traverse``: the ``i``-th cell of a beam follows from how
  many of its first ``i`` grid-line crossings are vertical, a ``floor`` of a linear function of
  ``i``; no loop, no sort, no merge). ``d_j`` and ``c_j`` are continuous in the pose and the beam
  angle, which is where the pose gradient comes from: moving the robot moves the entry point into
  the wall. A cell that enters or leaves a beam's path does so with a chord of 0, so nothing
  jumps on a probability grid.
- **Attenuation (Beer-Lambert).** A cell of occupancy probability ``p`` stops a beam crossing one
  full cell length of it with probability ``p``: its extinction is ``sigma = -log(1 - p)`` per
  cell, so a chord ``c`` stops the beam with probability ``1 - exp(-sigma c)``. ``sigma`` is capped
  at ``SIGMA_MAX`` (a certainly occupied cell), which keeps everything finite at ``p = 1``.
- **Transmittance.** ``T_j = exp(-sum of sigma c over the cells before j)``: the probability that
  the beam reaches cell ``j``. It first stops in cell ``j`` with probability ``w_j = T_j (1 -
  exp(-sigma_j c_j))`` and passes the whole range with ``T_end`` (a no return).
- **Readings.** The beam stops at a continuous true distance ``s``; a stop reads ``range_scale * s
  + range_bias_m``, and a reading above ``range_max_m`` is a no return, as in ``lidar.scan`` (so
  the range in true distance is ``R' = (range_max - bias) / scale``, see ``true_reach_cells``).
  A no return reads ``range_max_m``; ``expected_m`` is the expectation of the reading, in closed
  form: ``E[min(s, R')] = integral_0^R' T(t) dt = sum_j T_j (1 - exp(-sigma_j c_j)) / sigma_j``.
  ``hit_prob = 1 - T_end``; ``hit_range_m`` is the expected reading given a hit.
- **Noise.** Gaussian, ``noise_std_m``. Zero-mean noise does not move the expected reading; it
  enters ``beam_log_likelihood`` (a mixture over the cells, each at its mean stop distance), which
  is differentiable with respect to it.

On a 0/1 grid a beam stops within ``1 / SIGMA_MAX`` (0.04) cells of where ``lidar.scan`` says it
hits, except for a corner clipped by a chord of a few hundredths of a cell, which stops it only
partly; the two agree to within one cell on more than 99.5 % of beams (tested: 99.8 % on
generated 12 m worlds, 99.76 % on maps of rotated boxes and discs, robots 0.2 m from obstacles).

Why not sample the beam at fixed steps and interpolate the grid bilinearly (the usual "soft ray
marching")? It was tried: the bilinear field rounds every convex corner of the grid by about a
fifth of a cell, so beams that graze corners disagree with ``scan`` (2 to 4 % of the beams of
random cluttered maps are off by more than a cell, far from the 0.5 % allowed), and its mean sits
a third of a cell behind every edge. The traversal is exact on a 0/1 grid and still has a nonzero,
correct pose gradient, through ``d_j`` and ``c_j``.

Numerics (tested): no ``argmax``; the only ``floor`` picks the cell, never a weight; every
division is guarded (``1/|cos|``, ``(1 - exp(-x)) / x`` near 0, ``hit_range_m`` where
``hit_prob`` is 0), so gradients are finite everywhere, including where the hard scan is flat
(open space, inside an obstacle, an empty or a full grid, axis-aligned beams).

Outside the grid is empty space, as in ``lidar``. Grids may be rectangular here (real maps).

Cost: about ``sqrt(2) R' / resolution`` cells per beam (as ``lidar.scan``), each with a lookup
(the probability is read at the cell and turned into an extinction there; a bool world is read as
bytes) and one exponential. ``soft_scan`` streams along the beams (a ``lax.scan`` over the cells
that carries the transmittance, nothing stored); its derivatives (``custom_jvp``) go through the
vectorised per-cell form ``stop_distribution`` (every cell of every beam at once, the prefix sum
a matmul with a triangular matrix), which is the same function and three times cheaper to
differentiate than the scan. ``eval/bench_soft.py`` (40 m world, 0.1 m, 171 beams, one pinned
CPU thread of a shared 2-core machine): 1.4 to 2.2 times the hard scan at 1 to 256 robots.
"""

from __future__ import annotations

import dataclasses
import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxplore.config import SensorConfig
from jaxplore.sim.grid import require_positive_resolution
from jaxplore.validation import is_traced

SIGMA_MAX = 27.6
"""Extinction of a certainly occupied cell, per cell length: ``-log(1e-12)``, ``p = 1 - 1e-12``."""

PARAM_FIELDS = ("range_bias_m", "range_scale", "angle_offset_rad", "mount_x_m", "mount_y_m", "noise_std_m")
"""The ``SensorConfig`` fields that are differentiable parameters of the soft laser."""

REACH_MARGIN = 0.05
"""The traversal covers ``(1 + REACH_MARGIN) range_max``, for range scales below 1."""

_TINY = 1e-12
_SERIES = 1e-4  # below this optical depth, closed forms are replaced by their Taylor series


@struct.dataclass
class SensorParams:
    """The continuous sensor parameters, as a pytree of scalars (differentiable, vmap-able).

    Same meaning and units as the ``SensorConfig`` fields of the same names; the rest of the
    sensor (field of view, beam count, range limits) stays static in the ``SensorConfig``.
    """

    range_bias_m: jax.Array  # float[]: additive range bias, metres
    range_scale: jax.Array  # float[]: multiplicative range scale
    angle_offset_rad: jax.Array  # float[]: angular mounting offset, radians (counter-clockwise)
    mount_x_m: jax.Array  # float[]: forward mounting offset from the robot centre, metres
    mount_y_m: jax.Array  # float[]: leftward mounting offset, metres
    noise_std_m: jax.Array  # float[]: Gaussian range noise, metres

    @classmethod
    def from_config(cls, sensor: SensorConfig, dtype=float) -> "SensorParams":
        """The parameters a ``SensorConfig`` holds (``dtype``: float = the default float type)."""
        return cls(**{name: jnp.asarray(getattr(sensor, name), dtype) for name in PARAM_FIELDS})

    def to_config(self, base: SensorConfig) -> SensorConfig:
        """``base`` with these parameter values (concrete values only, not inside jit)."""
        values = self.as_dict()
        values["noise_std_m"] = abs(values["noise_std_m"])
        return dataclasses.replace(base, **values)

    def as_dict(self) -> dict[str, float]:
        return {name: float(getattr(self, name)) for name in PARAM_FIELDS}


@struct.dataclass
class SoftScan:
    """What the soft laser expects to read, per beam."""

    expected_m: jax.Array  # float[n_beams]: expected reading, metres; a no return reads range_max_m
    hit_prob: jax.Array  # float[n_beams]: probability that the beam stops within range
    hit_range_m: (
        jax.Array
    )  # float[n_beams]: expected reading given a hit, metres (range_max_m where hit_prob = 0)


@struct.dataclass
class Traversal:
    """The cells each beam passes through, in the order it enters them (slot 0: the origin cell).

    Slots whose cell lies beyond ``range_max`` have ``chord = 0``.
    """

    entry: jax.Array  # float[n_beams, S]: entry distance, cells
    chord: jax.Array  # float[n_beams, S]: length of beam inside the cell (within range), cells
    row: jax.Array  # int32[n_beams, S]: the cell's row (may lie outside the grid)
    col: jax.Array  # int32[n_beams, S]: the cell's column


def slots_per_beam(sensor: SensorConfig, resolution: float) -> int:
    """Static number of cells examined per beam: a beam of ``R`` cells crosses at most
    ``R (|cos| + |sin|) + 2 <= sqrt(2) R + 2`` grid lines, each into a new cell (``R`` here is
    ``range_max`` with the ``REACH_MARGIN``)."""
    return int(math.ceil(math.sqrt(2.0) * max_reach_cells(sensor, resolution) - 1e-9)) + 3


def max_reach_cells(sensor: SensorConfig, resolution: float) -> float:
    """The longest true distance, in cells, that the traversal covers: ``(1 + REACH_MARGIN) R``."""
    return (1.0 + REACH_MARGIN) * sensor.range_max_m / resolution


def true_reach_cells(params: SensorParams, sensor: SensorConfig, resolution: float) -> jax.Array:
    """float[]: the true distance (cells) that reads ``range_max``: ``(range_max - bias) / scale``.

    A stop beyond it reads more than ``range_max``, a no return (REP 117, as ``lidar.scan``). At
    the cut both read ``range_max``, so the expected reading stays smooth in bias and scale.
    Clipped to ``[0, max_reach_cells]`` (scales and biases that shrink the range by more than the
    margin see no further than it).
    """
    reach = (sensor.range_max_m - params.range_bias_m) / params.range_scale / resolution
    return jnp.clip(reach, 0.0, max_reach_cells(sensor, resolution))


def base_beam_angles(sensor: SensorConfig) -> np.ndarray:
    """float64[num_beams]: beam angles in the sensor frame without the angular offset, radians."""
    return -math.radians(sensor.fov_deg) / 2.0 + np.arange(sensor.num_beams) * sensor.angle_increment_rad


def _float_dtype(x) -> jnp.dtype:
    dtype = jnp.asarray(x).dtype
    return dtype if jnp.issubdtype(dtype, jnp.floating) else jnp.asarray(0.0).dtype


def sensor_origin(pose: jax.Array, params: SensorParams) -> jax.Array:
    """float[2]: the sensor origin ``(x, y)`` in metres for a robot pose ``(x, y, yaw)``."""
    c, s = jnp.cos(pose[2]), jnp.sin(pose[2])
    return jnp.stack(
        [
            pose[0] + c * params.mount_x_m - s * params.mount_y_m,
            pose[1] + s * params.mount_x_m + c * params.mount_y_m,
        ]
    )


def beam_angles(pose: jax.Array, params: SensorParams, sensor: SensorConfig) -> jax.Array:
    """float[num_beams]: map-frame beam angles, radians."""
    return pose[2] + params.angle_offset_rad + jnp.asarray(base_beam_angles(sensor), _float_dtype(pose))


@struct.dataclass
class BeamGeometry:
    """Per-beam constants of the closed-form traversal (see ``traverse``), in cell units."""

    first_x: jax.Array  # float[n_beams, 1]: distance along x to the first vertical line, in cells of x
    first_y: jax.Array  # float[n_beams, 1]: the same along y
    inv_x: jax.Array  # float[n_beams, 1]: 1 / |cos|, beam length per cell of x
    inv_y: jax.Array  # float[n_beams, 1]: 1 / |sin|
    offset: jax.Array  # float[n_beams, 1]: a = (first_x - 1) |tan| - first_y
    inv_slope: jax.Array  # float[n_beams, 1]: 1 / (1 + |tan|)
    step_x: jax.Array  # int32[n_beams, 1]: column step, +1 or -1
    step_y: jax.Array  # int32[n_beams, 1]: row step
    origin_cell: jax.Array  # int32[2]: (row, col) of the sensor origin
    reach: jax.Array  # float[]: true range, cells (``true_reach_cells``)


def beam_geometry(
    pose: jax.Array, params: SensorParams, sensor: SensorConfig, resolution: float
) -> BeamGeometry:
    """The per-beam constants of one scan's traversal."""
    origin = sensor_origin(pose, params) / resolution
    angles = beam_angles(pose, params, sensor)[:, None]
    cos, sin = jnp.cos(angles), jnp.sin(angles)
    cell = jnp.floor(origin)
    frac = origin - cell  # (u, v) inside the origin cell; gradients flow through it
    first_x = jnp.where(cos >= 0, 1.0 - frac[0], frac[0])
    first_y = jnp.where(sin >= 0, 1.0 - frac[1], frac[1])
    inv_x = 1.0 / jnp.maximum(jnp.abs(cos), _TINY)
    inv_y = 1.0 / jnp.maximum(jnp.abs(sin), _TINY)
    t = jnp.abs(sin) * inv_x
    return BeamGeometry(
        first_x=first_x,
        first_y=first_y,
        inv_x=inv_x,
        inv_y=inv_y,
        offset=(first_x - 1.0) * t - first_y,
        inv_slope=1.0 / (1.0 + t),
        step_x=jnp.where(cos >= 0, 1, -1).astype(jnp.int32),
        step_y=jnp.where(sin >= 0, 1, -1).astype(jnp.int32),
        origin_cell=jnp.stack([cell[1], cell[0]]).astype(jnp.int32),
        reach=true_reach_cells(params, sensor, resolution),
    )


def cells_at(geom: BeamGeometry, i) -> Traversal:
    """The ``i``-th cell of every beam (``i``: int32 slot
    numbers, any shape broadcasting with [n_beams, 1])."""
    fi = jnp.asarray(i).astype(geom.first_x.dtype)
    k = jnp.clip(jnp.floor((fi - geom.offset) * geom.inv_slope), 0.0, fi)  # vertical crossings so far
    m = fi - k
    ex = (geom.first_x - 1.0 + k) * geom.inv_x  # d_x(k); <= 0 for k = 0, hence the max with 0
    ey = (geom.first_y - 1.0 + m) * geom.inv_y
    entry = jnp.maximum(jnp.maximum(ex, ey), 0.0)
    exit_ = jnp.minimum(jnp.minimum(ex + geom.inv_x, ey + geom.inv_y), geom.reach)
    chord = jax.nn.relu(exit_ - entry)  # 0 beyond the range, where entry >= reach >= exit
    row = geom.origin_cell[0] + geom.step_y * m.astype(jnp.int32)
    col = geom.origin_cell[1] + geom.step_x * k.astype(jnp.int32)
    return Traversal(entry=entry, chord=chord, row=row, col=col)


def traverse(pose: jax.Array, params: SensorParams, sensor: SensorConfig, resolution: float) -> Traversal:
    """The exact cell traversal of every beam of one scan, in order (see ``Traversal``).

    The ``k``-th vertical crossing lies at ``d_x(k) = (first_x + k - 1) / |cos|`` and the ``m``-th
    horizontal one at ``d_y(m)``. Of the first ``i`` crossings, ``k(i) = min(i, floor((i - a) / (1
    + t)))`` are vertical, with ``t = |tan|`` and ``a = (first_x - 1) t - first_y`` (solve
    ``k + #{m : d_y(m) < d_x(k)} <= i`` for ``k``). So the ``i``-th cell of the beam is
    ``(row0 + sy (i - k), col0 + sx k)``, entered at ``max(d_x(k), d_y(i - k))`` and left at
    ``min(d_x(k + 1), d_y(i - k + 1))``: Amanatides & Woo's traversal in closed form, with no loop,
    sort or gather.
    """
    geom = beam_geometry(pose, params, sensor, resolution)
    return cells_at(geom, jnp.arange(slots_per_beam(sensor, resolution), dtype=jnp.int32)[None, :])


def _extinction_of(prob: jax.Array) -> jax.Array:
    """``-log(1 - p)`` capped at ``SIGMA_MAX``, elementwise, for float or bool ``p``."""
    if prob.dtype == bool:
        return jnp.where(prob, SIGMA_MAX, 0.0).astype(jnp.asarray(0.0).dtype)
    room = 1.0 - prob
    ok = room > math.exp(-SIGMA_MAX)
    return jnp.where(ok, -jnp.log(jnp.where(ok, room, 1.0)), SIGMA_MAX)


def extinction(prob: jax.Array) -> jax.Array:
    """float[H, W]: ``-log(1 - p)`` per cell length, capped at ``SIGMA_MAX`` (bool: 0 / SIGMA_MAX)."""
    return _extinction_of(jnp.asarray(prob))


def _lookup(grid: jax.Array, row: jax.Array, col: jax.Array) -> jax.Array:
    """``grid[row, col]``, and 0 (False) outside the grid (empty space)."""
    h, w = grid.shape
    inside = (row >= 0) & (row < h) & (col >= 0) & (col < w)
    flat = jnp.where(inside, row * w + col, 0)
    # A 1-D index vector (as lidar does): XLA's CPU gather is much faster for it under vmap.
    values = jnp.take(grid.reshape(-1), flat.reshape(-1), mode="clip").reshape(flat.shape)
    return jnp.where(inside, values, jnp.zeros((), grid.dtype))


def _mean_fraction(x):
    """Mean position of an exponential stop within a chord, as a fraction of it, for depth ``x``.

    ``1/x - 1/(exp(x) - 1)``: 1/2 for a transparent cell, 0 for an opaque one. Its series
    ``1/2 - x/12 + x^3/720`` below 0.01, where the closed form cancels badly in float32.
    """
    small = x < 1e-2
    safe = jnp.where(small, 1.0, x)
    return jnp.where(small, 0.5 - x / 12.0 + x**3 / 720.0, 1.0 / safe - 1.0 / jnp.expm1(safe))


@struct.dataclass
class StopDistribution:
    """Where each beam first stops, per cell of its traversal (slot order as in ``Traversal``)."""

    weight: jax.Array  # float[n_beams, S]: probability that the beam first stops in the cell
    reach: jax.Array  # float[n_beams, S]: probability that the beam reaches the cell (T_j)
    depth: jax.Array  # float[n_beams, S]: optical depth sigma * chord of the cell
    mean_stop: jax.Array  # float[n_beams, S]: mean stop distance given a stop in the cell, cells
    integral: jax.Array  # float[n_beams]: E[min(stop, R)] = integral of T over the range, cells
    transmittance: jax.Array  # float[n_beams]: probability of no stop within range


def _inclusive_cumsum(x: jax.Array) -> jax.Array:
    """Cumulative sum over the last axis as a matmul with a triangular matrix.

    On CPU this is several times faster than ``jnp.cumsum`` (an associative scan) for the ~100
    slots of a beam; ``HIGHEST`` precision keeps accelerators from rounding it to TF32 / bf16.
    """
    n = x.shape[-1]
    upper = jnp.triu(jnp.ones((n, n), x.dtype))
    return jnp.matmul(x, upper, precision=jax.lax.Precision.HIGHEST)


def stop_distribution_from_extinction(
    sigma, pose, params: SensorParams, sensor: SensorConfig, resolution: float
):
    """``(StopDistribution, Traversal)`` for a grid of extinctions (see ``extinction``)."""
    return _stop_distribution(lambda r, c: _lookup(sigma, r, c), pose, params, sensor, resolution)


def _stop_distribution(sigma_at, pose, params: SensorParams, sensor: SensorConfig, resolution: float):
    tr = traverse(pose, params, sensor, resolution)
    s = sigma_at(tr.row, tr.col)
    depth = s * tr.chord
    after = _inclusive_cumsum(depth)
    t_before = jnp.exp(depth - after)
    e = jnp.exp(-depth)
    weight = t_before * -jnp.expm1(-depth)  # expm1: exact for thin cells
    integral = t_before * _cell_integral(tr.chord, depth, e)
    mean_stop = tr.entry + tr.chord * _mean_fraction(depth)
    dist = StopDistribution(
        weight=weight,
        reach=t_before,
        depth=depth,
        mean_stop=mean_stop,
        integral=jnp.sum(integral, axis=-1),
        transmittance=jnp.exp(-after[:, -1]),
    )
    return dist, tr


def stop_distribution_and_traversal(
    prob, pose, params: SensorParams, sensor: SensorConfig, resolution: float
):
    """``(StopDistribution, Traversal)`` for a grid of occupancy probabilities (or a bool grid).

    The probabilities are read at the traversed cells and turned into extinctions there, so a
    call costs nothing per cell of the grid (and a bool world is read as bytes, as ``lidar``).
    """
    prob = jnp.asarray(prob)
    return _stop_distribution(
        lambda r, c: _extinction_of(_lookup(prob, r, c)), pose, params, sensor, resolution
    )


def stop_distribution(
    prob, pose, params: SensorParams, sensor: SensorConfig, resolution: float
) -> StopDistribution:
    """Where each beam first stops, for a grid of occupancy probabilities (or a bool grid)."""
    return stop_distribution_and_traversal(prob, pose, params, sensor, resolution)[0]


def _scan_from_distribution(
    dist: StopDistribution, params: SensorParams, sensor: SensorConfig, resolution: float
):
    reach_cells = true_reach_cells(params, sensor, resolution)
    trans = dist.transmittance
    hit_prob = 1.0 - trans
    hit_cells = dist.integral - trans * reach_cells  # E[stop; stop within range], cells
    hit_sum = params.range_scale * hit_cells * resolution + params.range_bias_m * hit_prob
    expected = hit_sum + trans * sensor.range_max_m
    has_hit = hit_prob > 1e-6
    hit_range = jnp.where(has_hit, hit_sum / jnp.where(has_hit, hit_prob, 1.0), sensor.range_max_m)
    return SoftScan(expected_m=expected, hit_prob=hit_prob, hit_range_m=hit_range)


def _cell_integral(chord, depth, e):
    """The integral of T over a cell, per unit of ``T`` at its entry: ``c (1 - exp(-d)) / d``
    (``e = exp(-d)``), with its series below ``d = 1e-3`` where the closed form cancels."""
    small = depth < 1e-3
    return chord * jnp.where(
        small, 1.0 - depth * (0.5 - depth / 6.0), (1.0 - e) / jnp.where(small, 1.0, depth)
    )


def _streamed(sigma_at, pose, params: SensorParams, sensor: SensorConfig, resolution: float, unroll: int = 8):
    """``(integral, transmittance)``, float[n_beams] each, by a scan along the beams' cells.

    The same numbers as ``stop_distribution`` (tested), without materialising a [beams, cells]
    array: the transmittance is carried from cell to cell, so each cell costs one exponential
    and nothing is stored. On a CPU this is 1.5 to 2 times faster than the vectorised form.
    """
    geom = beam_geometry(pose, params, sensor, resolution)
    one = jnp.ones_like(geom.first_x[:, 0])

    def step(carry, i):
        trans, integral = carry
        cell = cells_at(geom, i)
        depth = sigma_at(cell.row, cell.col)[:, 0] * cell.chord[:, 0]
        e = jnp.exp(-depth)
        return (trans * e, integral + trans * _cell_integral(cell.chord[:, 0], depth, e)), None

    slots = jnp.arange(slots_per_beam(sensor, resolution), dtype=jnp.int32)
    (trans, integral), _ = jax.lax.scan(step, (one, 0.0 * one), slots, unroll=unroll)
    return integral, trans


def _sigma_reader(grid, kind: str):
    """The per-cell extinction lookup of a grid of extinctions (``"sigma"``) or probabilities."""
    if kind == "sigma":
        return lambda r, c: _lookup(grid, r, c)
    return lambda r, c: _extinction_of(_lookup(grid, r, c))


@partial(jax.custom_jvp, nondiff_argnums=(3, 4, 5))
def _integral_and_transmittance(
    grid, pose, params: SensorParams, sensor: SensorConfig, resolution: float, kind: str
):
    """``(E[min(stop, R')] in cells, T_end)`` per beam: streamed when evaluated, vectorised when
    differentiated (its derivatives cost a third of the streamed form's, see ``custom_jvp`` below)."""
    return _streamed(_sigma_reader(grid, kind), pose, params, sensor, resolution)


@_integral_and_transmittance.defjvp
def _integral_and_transmittance_jvp(sensor, resolution, kind, primals, tangents):
    # Forward and reverse mode both go through the vectorised form (same function, tested);
    # reverse mode through a 100-step scan would store and replay every step.
    def vectorised(grid, pose, params):
        dist, _ = _stop_distribution(_sigma_reader(grid, kind), pose, params, sensor, resolution)
        return dist.integral, dist.transmittance

    return jax.jvp(vectorised, primals, tangents)


def _scan_from_integral(integral, trans, params: SensorParams, sensor: SensorConfig, resolution: float):
    dist = StopDistribution(
        weight=None, reach=None, depth=None, mean_stop=None, integral=integral, transmittance=trans
    )
    return _scan_from_distribution(dist, params, sensor, resolution)


def soft_scan_from_extinction(
    sigma, pose, params: SensorParams, sensor: SensorConfig, resolution: float
) -> SoftScan:
    """``soft_scan`` for a precomputed ``extinction(prob)`` grid (unchecked; jit it yourself)."""
    integral, trans = _integral_and_transmittance(sigma, pose, params, sensor, resolution, "sigma")
    return _scan_from_integral(integral, trans, params, sensor, resolution)


def soft_scan_batch(
    prob, poses, params: SensorParams, sensor: SensorConfig, resolution: float, chunk: int = 4
) -> SoftScan:
    """The soft scans of a batch of poses, ``chunk`` robots at a time (unchecked; jit it yourself).

    ``prob`` is float[H, W] probabilities or a bool[H, W] world shared by all, or [B, H, W] (a
    world per robot); ``poses`` float[B, 3]. ``lax.map`` over chunks bounds the memory of a large
    batch (and its derivatives' per-cell arrays); forward it runs about as fast as one ``vmap``
    on a CPU (``eval/bench_soft.py``). Returns a ``SoftScan`` with float[B, num_beams] fields.
    """
    one = lambda g, p: _soft_scan(g, p, params, sensor, resolution)
    size = min(chunk, poses.shape[0])
    if prob.ndim == 2:
        return jax.lax.map(lambda p: one(prob, p), poses, batch_size=size)
    return jax.lax.map(lambda x: one(x[0], x[1]), (prob, poses), batch_size=size)


def _soft_scan(prob, pose, params: SensorParams, sensor: SensorConfig, resolution: float) -> SoftScan:
    integral, trans = _integral_and_transmittance(jnp.asarray(prob), pose, params, sensor, resolution, "prob")
    return _scan_from_integral(integral, trans, params, sensor, resolution)


soft_scan_unchecked = jax.jit(_soft_scan, static_argnames=("sensor", "resolution"))
"""``soft_scan`` without input checks and with ``params`` required (for your own jitted code)."""


def _log_likelihood(measured, prob, pose, params: SensorParams, sensor: SensorConfig, resolution: float):
    dist = stop_distribution(prob, pose, params, sensor, resolution)
    reading = params.range_scale * dist.mean_stop * resolution + params.range_bias_m
    sigma = jnp.sqrt(params.noise_std_m**2 + _TINY)
    z = jnp.where(jnp.isfinite(measured), measured, 0.0)[:, None]
    log_normal = -0.5 * ((z - reading) / sigma) ** 2 - jnp.log(sigma) - 0.5 * math.log(2.0 * math.pi)
    log_hit = jax.nn.logsumexp(jnp.log(dist.weight + _TINY) + log_normal, axis=-1)
    hit = jnp.isfinite(measured) & (measured >= sensor.range_min_m) & (measured <= sensor.range_max_m)
    no_return = measured > sensor.range_max_m
    return jnp.where(hit, log_hit, jnp.where(no_return, jnp.log(dist.transmittance + _TINY), 0.0))


beam_log_likelihood_unchecked = jax.jit(_log_likelihood, static_argnames=("sensor", "resolution"))
"""``beam_log_likelihood`` without input checks and with ``params`` required."""


def validate_soft_inputs(prob, pose, sensor: SensorConfig, resolution) -> None:
    """Raise ``ValueError`` on bad ``soft_scan`` inputs (call outside jit)."""
    shape = np.shape(prob)
    if len(shape) != 2 or min(shape) < 1:
        raise ValueError(f"prob must be a non-empty 2-D grid, got shape {shape}")
    require_positive_resolution(resolution)
    if not isinstance(sensor, SensorConfig):
        raise ValueError(f"sensor must be a SensorConfig, got {type(sensor).__name__}")
    if np.shape(pose) != (3,):
        raise ValueError(f"pose must be (x, y, yaw) with shape [3], got shape {np.shape(pose)}")
    if not is_traced(prob):
        p = np.asarray(prob)
        if p.dtype != bool:
            if not np.issubdtype(p.dtype, np.floating):
                raise ValueError(
                    f"prob must be occupancy probabilities (float) or a bool grid, got dtype {p.dtype}"
                )
            if not (np.all(p >= 0.0) and np.all(p <= 1.0)):
                raise ValueError("prob must hold probabilities in [0, 1] (no NaN)")
    if not is_traced(pose) and not np.all(np.isfinite(np.asarray(pose, np.float64))):
        raise ValueError(f"pose must be finite, got {np.asarray(pose).tolist()}")


def _prepare(prob, pose, sensor, params):
    prob = jnp.asarray(prob)
    dtype = _float_dtype(pose) if prob.dtype == bool else prob.dtype
    pose = jnp.asarray(pose, dtype)
    if params is None:
        params = SensorParams.from_config(sensor, dtype)
    return prob, pose, params


def soft_scan(
    prob, pose, sensor: SensorConfig, resolution: float, params: SensorParams | None = None
) -> SoftScan:
    """Expected laser readings over an occupancy-probability grid.

    Args:
        prob: float[H, W] occupancy probabilities in [0, 1] (a bool grid is read as 0 / 1).
        pose: float[3] robot pose ``(x, y, yaw)``, metres and radians, map frame (the grid's corner
            is the origin).
        sensor: the laser's geometry (static); its calibration fields are the default ``params``.
        resolution: cell size in metres (static).
        params: the differentiable sensor parameters; ``None`` = ``SensorParams.from_config(sensor)``.

    Returns:
        ``SoftScan`` with float[sensor.num_beams] fields (see the module docstring).

    Raises:
        ValueError: on a bad grid, resolution, sensor or pose.
    """
    validate_soft_inputs(prob, pose, sensor, resolution)
    prob, pose, params = _prepare(prob, pose, sensor, params)
    return soft_scan_unchecked(prob, pose, params, sensor, float(resolution))


def expected_ranges(
    prob, pose, sensor: SensorConfig, resolution: float, params: SensorParams | None = None
) -> jax.Array:
    """float[num_beams]: ``soft_scan(...).expected_m`` (a no return reads ``range_max_m``)."""
    return soft_scan(prob, pose, sensor, resolution, params).expected_m


def beam_log_likelihood(
    measured, prob, pose, sensor: SensorConfig, resolution: float, params: SensorParams | None = None
):
    """float[num_beams]: log-likelihood of measured ranges (metres) under the soft laser.

    A hit (``range_min <= z <= range_max``) has the density ``sum_j w_j N(z; reading_j, sigma)``,
    a mixture over the cells the beam may stop in, each at its mean stop distance, with ``sigma =
    noise_std_m``; a no return (``z > range_max``, ``+inf``) has the probability ``T_end``; an
    invalid reading (``NaN``, below ``range_min``) contributes 0. Differentiable with respect to
    the map, the pose and every parameter, ``noise_std_m`` included (which must then be > 0).
    """
    validate_soft_inputs(prob, pose, sensor, resolution)
    prob, pose, params = _prepare(prob, pose, sensor, params)
    measured = jnp.asarray(measured, pose.dtype)
    if measured.shape != (sensor.num_beams,):
        raise ValueError(f"measured must have shape [{sensor.num_beams}], got {measured.shape}")
    return beam_log_likelihood_unchecked(measured, prob, pose, params, sensor, float(resolution))
