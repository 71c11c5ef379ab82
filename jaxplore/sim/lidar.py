"""The simulated planar laser: exact grid ray casting, jit- and vmap-able.

A beam is a half-line from the sensor origin. Instead of marching in small steps, the beam is described by the
grid lines it crosses: the ``k``-th vertical line it crosses lies at a distance that is linear in ``k``, and
so does the ``k``-th horizontal one, and every crossing enters exactly one new cell. So the cells a beam
passes through, with the distance at which it enters each, come in closed form with no loop and no sort
(Amanatides & Woo's traversal, unrolled into one static array of ``crossings_per_beam`` slots per beam: first
its vertical-line crossings, then its horizontal ones). The range is the smallest entry distance among
occupied cells (a ``min``), which is exact: the reading lies on the boundary of the first occupied cell the
beam meets, even where the beam only clips that cell's corner (a ray march with steps of a twentieth of a cell
misses such clips: it is off by more than a cell on about 0.1 % of beams on box-and-disc maps and 0.8 % on
salt-and-pepper clutter; tested against it and against a float64 grid walk). ``SensorConfig.step_fraction`` is
therefore not used here (it is the step of sampled approximations and references).

Conventions and choices (docs/design.md#conventions, REP 117):

- Ranges are metres from the sensor origin, ``pose[:2] + R(yaw) @ (mount_x_m, mount_y_m)``. Beam
  ``i`` points at ``yaw + sensor.beam_angles()[i]`` counter-clockwise (``angle_offset_rad`` is in
  ``beam_angles``).
- ``+inf``: nothing occupied within ``range_max_m`` (no return). ``NaN``: an invalid reading, i.e.
  a dropout, or a reading below ``range_min_m`` (for example a sensor origin inside an obstacle,
  whose true range is 0).
- Outside the grid is empty space: a beam that leaves the grid without hitting anything is a no
  return. (Simulated worlds have outer walls, so this only matters for open real maps.)
- Calibration: a hit at true range ``r`` reads ``range_scale * r + range_bias_m + noise`` with
  Gaussian ``noise`` of ``noise_std_m``; the result is then classified by REP 117 (above
  ``range_max_m`` -> ``inf``, below ``range_min_m`` -> ``NaN``). This models a real laser's
  systematic error; the mapper takes ranges at face value, as a real robot's mapper does.
- The sensor origin is kept at least ``ORIGIN_NUDGE`` cells (2 mm at 0.1 m) from cell boundaries,
  so that no beam starts on a grid line.

API: ``scan`` (checked at the edge, jit/vmap-able), ``scan_unchecked`` (for your own jitted code),
``true_ranges`` (exact distances before the sensor model), ``validate_scan_inputs``,
``sensor_origin``; ``beam_geometry`` / ``beam_crossings`` are the traversal that
``jaxplore.sim.mapping`` shares. Everything takes any leading batch shape or works under ``vmap``.

Speed notes (XLA on CPU): per-beam values are ``materialise``-d before being broadcast over the
crossings (otherwise XLA recomputes them, cosines included, for every crossing), and grid lookups
are one flat gather (batched gathers are several times slower).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from jaxplore.config import SensorConfig
from jaxplore.sim.grid import require_positive_resolution, require_square_grid
from jaxplore.validation import is_traced

ORIGIN_NUDGE = 0.02
"""Least distance, in cells, between the sensor origin and a cell boundary."""
_TINY = 1e-12


def range_cells(sensor: SensorConfig, resolution: float) -> float:
    """The maximum range in cell units."""
    return sensor.range_max_m / resolution


def crossings_per_beam(sensor: SensorConfig, resolution: float) -> int:
    """Static bound on the grid lines one beam crosses within range.

    A beam of ``S`` cells crosses at most ``S |cos| + 1`` vertical and ``S |sin| + 1`` horizontal
    lines, and ``|cos| + |sin| <= sqrt(2)``.
    """
    return int(math.ceil(math.sqrt(2.0) * range_cells(sensor, resolution))) + 2


def window_half_cells(sensor: SensorConfig, resolution: float) -> int:
    """Cells any beam can reach lie within this many cells of the origin cell, on each axis."""
    return int(math.ceil(range_cells(sensor, resolution))) + 1


def sensor_origin(pose: jax.Array, sensor: SensorConfig) -> jax.Array:
    """float32[..., 2]: the sensor origin ``(x, y)`` in metres for robot poses ``(x, y, yaw)``."""
    pose = jnp.asarray(pose, jnp.float32)
    c, s = jnp.cos(pose[..., 2]), jnp.sin(pose[..., 2])
    mx, my = sensor.mount_x_m, sensor.mount_y_m
    return jnp.stack([pose[..., 0] + c * mx - s * my, pose[..., 1] + s * mx + c * my], axis=-1)


def materialise(arrays, token: jax.Array):
    """``arrays`` unchanged, but computed once and stored rather than fused into their consumers.

    XLA fuses element-wise producers into their consumers even where that recomputes them many
    times over: per-beam values broadcast over a beam's crossings were recomputed for every
    crossing (a cosine each time), which made the scan several times slower. Routing the arrays
    through a while loop whose trip count XLA cannot know (it is ``min(token, -1) + 1 <= 0``, so
    the body never runs) forces them into memory once. Differentiable (the identity).
    """
    return _through_loop(arrays, jnp.minimum(jnp.asarray(token, jnp.int32), -1) + 1)


@jax.custom_jvp
def _through_loop(arrays, stop):
    def body(carry):
        i, xs = carry
        return i + 1, jax.tree.map(lambda x: ~x if x.dtype == jnp.bool_ else x + jnp.ones((), x.dtype), xs)

    return jax.lax.while_loop(lambda carry: carry[0] < stop, body, (jnp.int32(0), arrays))[1]


@_through_loop.defjvp
def _through_loop_jvp(primals, tangents):
    # A while loop has no reverse-mode rule; this one is the identity, and so is its derivative.
    return _through_loop(*primals), tangents[0]


def wrap_angle(a: jax.Array) -> jax.Array:
    """Angles wrapped into ``[-pi, pi)`` (``jnp.mod`` is a slow scalar call on CPU; floor is not)."""
    two_pi = 2.0 * jnp.pi
    shifted = a + jnp.pi
    return shifted - two_pi * jnp.floor(shifted / two_pi) - jnp.pi


def beam_geometry(pose: jax.Array, sensor: SensorConfig, resolution: float) -> dict:
    """The shared description of a scan's beams, in cell units, used by ``scan`` and the mapper.

    ``pose`` is float32[..., 3] (any leading batch shape ``...``). Returns a dict with
        cell: int32[..., 2], the ``(row, col)`` of the sensor origin's cell;
        frac: float32[..., 2], the origin inside that cell ``(u, v)`` (x then y), in
            ``[nudge, 1 - nudge]``;
        cos, sin: float32[..., num_beams], the beam directions in the map frame.
    """
    pose = jnp.asarray(pose, jnp.float32)
    origin = sensor_origin(pose, sensor) / resolution
    base = jnp.floor(origin)
    frac = jnp.clip(origin - base, ORIGIN_NUDGE, 1.0 - ORIGIN_NUDGE)
    first = wrap_angle(pose[..., 2] + jnp.float32(sensor.beam_angles()[0]))
    steps = jnp.arange(sensor.num_beams, dtype=jnp.float32) * jnp.float32(sensor.angle_increment_rad)
    angles = first[..., None] + steps
    cell = base[..., ::-1].astype(jnp.int32)
    cos, sin = materialise((jnp.cos(angles), jnp.sin(angles)), jnp.min(cell))
    return {"cell": cell, "frac": frac, "cos": cos, "sin": sin}


def _axis_terms(frac: jax.Array, direction: jax.Array):
    """Per beam and axis: step sign, distance (along the axis) to the first grid line, 1 / |d|."""
    sign = jnp.where(direction >= 0, 1, -1).astype(jnp.int32)
    first = jnp.where(direction >= 0, 1.0 - frac, frac)
    inv = 1.0 / jnp.maximum(jnp.abs(direction), _TINY)
    return sign, first, inv


def beam_crossings(geom: dict, sensor: SensorConfig, resolution: float) -> dict:
    """Every grid-line crossing of every beam within range, and the cell it enters.

    Slot ``j`` of a beam holds its ``(j + 1)``-th vertical-line crossing while ``j < n_x`` (the
    number of vertical lines it crosses within range), and after that its horizontal-line
    crossings in order. Each entry of the dict has shape ``[..., crossings_per_beam, num_beams]``
    (slot-major, so that work over a beam's slots runs across beams in vector lanes):
        ``dist``: float32 distance from the origin in cells; ``row``, ``col``: int32 cell entered;
        ``across``: float32 position along the crossed line, in cells relative to the origin cell
        (its distance to the nearest integer says how close the beam passes to a grid corner);
        ``valid``: the crossing lies within range.
    The origin cell itself (distance 0) is not listed.
    """
    reach = jnp.float32(range_cells(sensor, resolution))
    n_slots = crossings_per_beam(sensor, resolution)
    frac = geom["frac"]
    sx, first_x, inv_x = _axis_terms(frac[..., 0:1], geom["cos"])
    sy, first_y, inv_y = _axis_terms(frac[..., 1:2], geom["sin"])
    n_x = jnp.clip(jnp.floor(reach * jnp.abs(geom["cos"]) - first_x) + 1, 0, n_slots).astype(jnp.int32)
    per_beam = (geom["cos"], geom["sin"], sx, first_x, inv_x, sy, first_y, inv_y, n_x)
    # Materialised: XLA would otherwise recompute these per-beam values for every slot.
    cx, cy, sx, first_x, inv_x, sy, first_y, inv_y, n_x = (
        v[..., None, :] for v in materialise(per_beam, jnp.min(geom["cell"]))
    )
    j = jnp.arange(n_slots, dtype=jnp.int32)[:, None]
    is_x = j < n_x
    k = jnp.where(is_x, j + 1, j + 1 - n_x)
    first = jnp.where(is_x, first_x, first_y)
    inv = jnp.where(is_x, inv_x, inv_y)
    dist = (first + (k - 1).astype(jnp.float32)) * inv
    # A vertical crossing fixes the column and the y position gives the row; vice versa.
    frac = frac[..., None, None, :]
    across = jnp.where(is_x, frac[..., 1], frac[..., 0]) + dist * jnp.where(is_x, cy, cx)
    across_cell = jnp.floor(across).astype(jnp.int32)
    along_cell = jnp.where(is_x, sx, sy) * k
    cell = geom["cell"][..., None, None, :]
    return {
        "dist": dist,
        "row": jnp.where(is_x, across_cell, along_cell) + cell[..., 0],
        "col": jnp.where(is_x, along_cell, across_cell) + cell[..., 1],
        "across": across,
        "valid": dist <= reach,
    }


def _occupied_at(occupied: jax.Array, row: jax.Array, col: jax.Array, batch_ids=None) -> jax.Array:
    """bool: ``occupied[..., row, col]``, ``False`` outside the grid (outside is empty space).

    ``occupied`` is bool[H, W] (shared by the whole batch) or bool[N, H, W] with one grid per scan:
    then ``row``/``col`` have a leading batch axis and ``batch_ids`` (int32[B], default
    ``arange(B)``) says which grid each scan sees. The lookup is one flat gather: XLA's CPU gather
    is several times faster without batch indices.
    """
    h, w = occupied.shape[-2:]
    inside = (row >= 0) & (row < h) & (col >= 0) & (col < w)
    flat = row * w + col
    if occupied.ndim == 3:
        if batch_ids is None:
            batch_ids = jnp.arange(row.shape[0], dtype=jnp.int32)
        flat = flat + (batch_ids * (h * w)).reshape((-1,) + (1,) * (row.ndim - 1))
    flat = jnp.where(inside, flat, 0)
    return jnp.take(occupied.reshape(-1), flat, mode="clip") & inside


def true_ranges_from(
    occupied: jax.Array, geom: dict, cross: dict, resolution: float, batch_ids=None
) -> jax.Array:
    """float32[..., num_beams]: first-hit distance in metres, ``inf`` for none (precomputed geometry)."""
    hit = _occupied_at(occupied, cross["row"], cross["col"], batch_ids) & cross["valid"]
    first = jnp.min(jnp.where(hit, cross["dist"], jnp.inf), axis=-2)
    inside_obstacle = _occupied_at(occupied, geom["cell"][..., 0], geom["cell"][..., 1], batch_ids)
    return jnp.where(inside_obstacle[..., None], 0.0, first) * jnp.float32(resolution)


def true_ranges(occupied: jax.Array, pose: jax.Array, sensor: SensorConfig, resolution: float) -> jax.Array:
    """float32[num_beams]: exact noise-free first-hit distances in metres, ``inf`` for no hit.

    No calibration, noise or REP 117 classification (a sensor inside an obstacle reads 0 here).
    """
    geom = beam_geometry(pose, sensor, resolution)
    return true_ranges_from(occupied, geom, beam_crossings(geom, sensor, resolution), resolution)


def apply_sensor_model(ranges: jax.Array, sensor: SensorConfig, key: jax.Array | None) -> jax.Array:
    """Calibration, noise, dropout and REP 117 classification of true ranges (see module docstring)."""
    hit = jnp.isfinite(ranges)
    measured = ranges * jnp.float32(sensor.range_scale) + jnp.float32(sensor.range_bias_m)
    dropout = jnp.zeros(ranges.shape, bool)
    if key is not None and (sensor.noise_std_m > 0 or sensor.dropout_prob > 0):
        k_noise, k_drop = jax.random.split(key)
        if sensor.noise_std_m > 0:
            measured = measured + jnp.float32(sensor.noise_std_m) * jax.random.normal(k_noise, ranges.shape)
        if sensor.dropout_prob > 0:
            dropout = jax.random.bernoulli(k_drop, sensor.dropout_prob, ranges.shape)
    measured = jnp.where(measured > sensor.range_max_m, jnp.inf, measured)
    measured = jnp.where(hit, measured, jnp.inf)
    invalid = dropout | (measured < sensor.range_min_m)
    return jnp.where(invalid, jnp.nan, measured).astype(jnp.float32)


def scan_unchecked(occupied, pose, sensor: SensorConfig, resolution: float, key=None) -> jax.Array:
    """``scan`` without the input checks, for use inside your own jitted code (same arguments)."""
    return apply_sensor_model(true_ranges(occupied, pose, sensor, resolution), sensor, key)


_scan_jit = jax.jit(scan_unchecked, static_argnames=("sensor", "resolution"))


def validate_scan_inputs(grid, pose, sensor: SensorConfig, resolution) -> None:
    """Raise ``ValueError`` on bad ``scan`` / ``integrate_scan`` inputs (call outside jit).

    Checks the grid (2-D, non-empty, square), the resolution (> 0), the sensor type, the pose
    shape, and, where the pose is a concrete value rather than a traced one, that it is finite and
    inside the map.
    """
    require_square_grid(grid, "grid")
    require_positive_resolution(resolution)
    if not isinstance(sensor, SensorConfig):
        raise ValueError(f"sensor must be a SensorConfig, got {type(sensor).__name__}")
    if np.shape(pose) != (3,):
        raise ValueError(f"pose must be (x, y, yaw) with shape [3], got shape {np.shape(pose)}")
    if is_traced(pose):
        return
    p = np.asarray(pose, np.float64)
    if not np.all(np.isfinite(p)):
        raise ValueError(f"pose must be finite, got {p.tolist()}")
    size = np.asarray(np.shape(grid)[::-1], np.float64) * float(resolution)
    if np.any(p[:2] < 0) or np.any(p[:2] >= size):
        raise ValueError(
            f"pose {p.tolist()} is outside the map, which spans [0, {size[0]:g}) x [0, {size[1]:g}) m"
        )


def scan(occupied, pose, sensor: SensorConfig, resolution: float, key=None) -> jax.Array:
    """Simulated laser ranges from a ground-truth grid.

    Args:
        occupied: bool[H, W] ground truth, ``True`` = occupied (square).
        pose: float32[3] robot pose ``(x, y, yaw)``, metres and radians, map frame.
        sensor: the laser (static under jit).
        resolution: cell size in metres (static under jit).
        key: optional ``jax.random`` key for noise and dropout; ``None`` = noise-free and
            deterministic (as is any key when ``noise_std_m = dropout_prob = 0``).

    Returns:
        float32[sensor.num_beams]: ranges in metres; ``inf`` = no return within ``range_max_m``,
        ``NaN`` = invalid (dropout, or below ``range_min_m``).

    Raises:
        ValueError: on a bad grid, resolution, sensor or pose (see ``validate_scan_inputs``).
    """
    validate_scan_inputs(occupied, pose, sensor, resolution)
    args = (jnp.asarray(occupied, bool), jnp.asarray(pose, jnp.float32))
    if is_traced(pose, occupied):
        return scan_unchecked(*args, sensor, float(resolution), key)
    return _scan_jit(*args, sensor, float(resolution), key)
