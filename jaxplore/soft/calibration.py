"""Fit the simulated laser to a real one: sensor calibration by gradient descent on real scans.

The practical use of the soft laser (``jaxplore.soft.soft_lidar``). Given a log with good poses (the
SLAM-corrected Intel and ACES CARMEN logs, say) and a map built from it, find the sensor
parameters (range bias and scale, angular offset, mounting offset, noise) under which the soft
laser, cast through the map from the logged poses, best explains the measured ranges. The fitted
parameters load into ``SensorConfig`` (``load_sensor_config``), so a simulator can train with a
laser model matched to a real one.

Pipeline (``prepare_log`` -> ``fit`` -> ``save_params``):

1. **Split.** Every ``held_every``-th scan is held back: it builds nothing and is used only to
   report the residuals before and after. The map is built from the other scans (so a held-back
   scan's own readings never shaped the map it is scored against), and the fit uses every
   ``fit_every``-th of those, at most ``max_fit_scans``.
2. **Map.** ``jaxplore.bridge.LogOddsMap`` integrates the map scans; ``probability_grid`` turns
   its log-odds into occupancy probabilities: ``p = sigmoid((l - l_mid) / temperature)`` with
   ``l_mid`` halfway between the mapper's free and occupied thresholds, and 1/2 for cells never
   observed (mostly behind walls, where no beam of the log went). A sharp sigmoid rather
   than the raw ``sigmoid(l)``: the raw values of a log-odds map are evidence counts, not
   probabilities (a free cell crossed by a few beams still reads p = 0.3, which would stop a soft
   beam within a few metres of free space).
3. **Loss.** Over the valid returns of the fit scans (``range_min <= z <= range_max`` of the
   model; no returns and invalid readings are skipped), the negative log-likelihood of a robust
   beam model: a Gaussian around the soft laser's expected reading ``E[z]`` with the fitted noise
   ``sigma``, mixed with a uniform density of outliers over ``[0, range_max]`` (people walking
   by, glass, map errors) of fitted weight ``eps``: ``-mean log((1 - eps) N(z; E[z], sigma) +
   eps / range_max)``. Unlike a Huber loss with a free scale, whose scale the outliers inflate,
   the mixture keeps ``sigma`` the spread of the inliers.
4. **Optimiser.** optax Adam with a cosine-decayed learning rate, full batch; parameters are
   ``range_bias_m``, ``log(range_scale)``, ``angle_offset_rad``, ``mount_x_m``, ``mount_y_m``,
   ``log(noise)`` (logs keep scale and noise positive) and ``logit(eps)``; ``fields`` picks which
   sensor parameters are fitted (``eps`` always is).

Reading the result: the fitted noise is the spread of the inlier residuals (sensor noise plus map
and pose errors), an upper bound of the sensor's own. A map built from the same laser bakes that
laser's systematic errors into the walls, so a real-log fit finds the errors that are *not*
consistent across viewpoints (a range scale, an angular offset, a mounting offset), plus the
model-map mismatch of the discretisation: a wall's surface lies anywhere in its occupied cell
while the soft beam stops near the cell's entry, so the fitted bias carries up to half a cell.
The synthetic check (``tests/test_calibration.py``) recovers known parameters exactly on a known
map.
"""

from __future__ import annotations

import dataclasses
import json
import math
import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxplore.config import SensorConfig
from jaxplore.soft.soft_lidar import PARAM_FIELDS, SensorParams, extinction, soft_scan_from_extinction

FIT_FIELDS = PARAM_FIELDS
"""Every parameter ``fit`` can fit (all by default)."""
FORMAT = "jaxplore-sensor-calibration/1"
NOISE_SPEEDUP = 10.0
"""The noise is optimised as ``log(noise) / NOISE_SPEEDUP``: Adam's steps are about the learning
rate in every raw parameter, and the log-noise has to travel ten times further than the others."""


# ---------------------------------------------------------------------------------------- data


@dataclass
class ScanSet:
    """Scans to fit or score, in the grid frame of a map."""

    poses: np.ndarray  # float32[N, 3]: robot poses (x m, y m, yaw rad), metres from the grid corner
    ranges: np.ndarray  # float32[N, n_beams]: measured ranges, metres (REP 117: inf no return, NaN invalid)
    index: np.ndarray = field(
        default_factory=lambda: np.zeros(0, np.int64)
    )  # int64[N]: record numbers in the log

    def __len__(self) -> int:
        return int(self.poses.shape[0])


@dataclass
class CalibrationData:
    """A map and the scans to calibrate against it (``prepare_log``)."""

    prob: np.ndarray  # float32[H, W]: occupancy probabilities of the map, row 0 = lowest y
    resolution: float  # metres per cell
    origin_xy: tuple[float, float]  # map-frame (x, y) of the grid's corner, metres
    sensor: SensorConfig  # the nominal laser: the log's geometry, no calibration
    fit: ScanSet  # scans the parameters are fitted on
    held: ScanSet  # held-back scans, for the residuals only
    source: str = ""


def sensor_from_scan(
    scan, laser_offset=None, decimation: int = 1, range_max_m: float | None = None
) -> SensorConfig:
    """The nominal ``SensorConfig`` of a ``bridge.LaserScan``: same beams, no calibration.

    ``SensorConfig`` centres its beams on the sensor's forward axis, so a scan whose beams are not
    centred (CARMEN's 180 beams from -90 to +89 degrees) gets the difference as its
    ``angle_offset_rad``; the laser's mounting (``laser_offset``, a ``Pose2D``) goes into the
    mounting fields. ``range_max_m`` caps the model's range (default the scan's).
    """
    n = scan.num_beams
    fov = (n - 1) * scan.angle_increment
    theta = 0.0 if laser_offset is None else float(laser_offset.theta)
    r_max = float(scan.range_max if range_max_m is None else min(range_max_m, scan.range_max))
    return SensorConfig(
        fov_deg=math.degrees(fov),
        n_beams=n,
        decimation=decimation,
        range_min_m=float(scan.range_min),
        range_max_m=r_max,
        angle_offset_rad=float(scan.angle_min + fov / 2.0 + theta),
        mount_x_m=0.0 if laser_offset is None else float(laser_offset.x),
        mount_y_m=0.0 if laser_offset is None else float(laser_offset.y),
    )


def probability_grid(
    log_odds: np.ndarray,
    free_thresh: float = 0.196,
    occupied_thresh: float = 0.65,
    temperature: float = 0.1,
    unknown: float = 0.5,
) -> np.ndarray:
    """float32[H, W]: occupancy probabilities of a log-odds map (see the module docstring).

    Observed cells: ``p = sigmoid((l - l_mid) / temperature)``, ``l_mid = (logit(free) +
    logit(occupied)) / 2`` (the defaults are ``LogOddsMap``'s thresholds, so its exported
    OCCUPIED cells read p > 0.99 and its FREE cells p < 0.01). Never observed cells (``l = 0``
    exactly): ``unknown``, as likely occupied as not by default.
    """
    if temperature <= 0:
        raise ValueError(f"temperature must be > 0, got {temperature}")
    if not 0.0 <= unknown <= 1.0:
        raise ValueError(f"unknown must be a probability, got {unknown}")
    logit = lambda p: math.log(p / (1.0 - p))
    mid = 0.5 * (logit(free_thresh) + logit(occupied_thresh))
    lo = np.asarray(log_odds, np.float64)
    p = 0.5 * (1.0 + np.tanh(0.5 * (lo - mid) / temperature))
    return np.where(lo == 0.0, unknown, p).astype(np.float32)


def _scan_set(records: Sequence, index: np.ndarray, origin, decimation: int) -> ScanSet:
    poses = np.array(
        [[r.pose.x - origin[0], r.pose.y - origin[1], r.pose.theta] for r in records], np.float32
    )
    ranges = np.stack([np.asarray(r.scan.ranges, np.float32)[::decimation] for r in records]).astype(
        np.float32
    )
    return ScanSet(poses=poses.reshape(-1, 3), ranges=ranges, index=np.asarray(index, np.int64))


def _posed_records(records: Iterable, max_records: int | None) -> list:
    """The records (of the first ``max_records``) that have a pose."""
    kept = []
    for i, record in enumerate(records):
        if max_records is not None and i >= max_records:
            break
        if record.pose is not None:
            kept.append(record)
    return kept


def _check_log(path, kept: Sequence, held_every: int) -> None:
    """Raise ``ValueError`` unless the posed records are enough scans of one laser, mounted once."""
    if len(kept) < 2 * held_every:
        raise ValueError(f"{path}: {len(kept)} scans with a pose, need at least {2 * held_every}")
    first = kept[0].scan
    same = [
        r
        for r in kept
        if r.scan.num_beams == first.num_beams
        and abs(r.scan.angle_min - first.angle_min) < 1e-9
        and abs(r.scan.angle_increment - first.angle_increment) < 1e-12
    ]
    if len(same) != len(kept):
        raise ValueError(
            f"{path}: scans of differing geometry ({len(kept) - len(same)} differ from the first)"
        )
    offsets = {(r.laser_offset.x, r.laser_offset.y, r.laser_offset.theta) for r in kept}
    if len(offsets) != 1:
        raise ValueError(f"{path}: the laser's mounting changes during the log")


def _split(n: int, held_every: int, fit_every: int, max_fit_scans: int, max_held_scans: int | None):
    """``(held_mask bool[n], fit_index, held_index)``: the split of ``n`` scans (module docstring, 1.)."""
    index = np.arange(n)
    held_mask = index % held_every == held_every // 2
    fit_index = index[~held_mask][::fit_every][:max_fit_scans]
    held_index = index[held_mask]
    if max_held_scans is not None and len(held_index) > max_held_scans:
        held_index = held_index[np.linspace(0, len(held_index) - 1, max_held_scans).round().astype(int)]
    return held_mask, fit_index, held_index


def _build_map(records: Sequence, resolution_m: float, map_temperature: float):
    """``(prob float32[H, W], origin)``: the log-odds map of ``records`` as probabilities, and its
    grid corner in the map frame (metres)."""
    from jaxplore.bridge import BridgeWarning, LogOddsMap

    mapper = LogOddsMap(resolution_m=resolution_m)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BridgeWarning)  # time going backwards etc.: dropped, as on a robot
        for record in records:
            mapper.integrate_record(record)
    prob = probability_grid(
        mapper.log_odds, mapper.config.free_thresh, mapper.config.occupied_thresh, map_temperature
    )
    return prob, mapper.origin


def prepare_log(
    path,
    resolution_m: float = 0.05,
    range_max_m: float = 15.0,
    held_every: int = 10,
    fit_every: int = 10,
    max_fit_scans: int = 60,
    max_held_scans: int | None = 100,
    max_records: int | None = None,
    decimation: int = 1,
    map_temperature: float = 0.1,
    records: Iterable | None = None,
) -> CalibrationData:
    """Read a log, split it, build its map and return the map and scans (see the module docstring).

    Args:
        path: a log ``bridge.read_log`` reads (CARMEN, Mines, ROS bag) whose poses are good.
        resolution_m: map cell size, metres.
        range_max_m: the model's range limit (readings beyond count as no return), metres.
        held_every: every ``held_every``-th scan is held back (>= 2).
        fit_every, max_fit_scans: fit on every ``fit_every``-th map scan, at most this many.
        max_held_scans: score on at most this many held-back scans (evenly spread; None = all).
        max_records: read at most this many records of the log (None = all).
        decimation: use every ``decimation``-th beam.
        map_temperature: sharpness of ``probability_grid``.
        records: records already read (then ``path`` only names them).

    Raises:
        ValueError: a log without poses, scans of differing geometry, or too few scans.
    """
    from jaxplore.bridge import read_log

    if held_every < 2 or fit_every < 1 or max_fit_scans < 1:
        raise ValueError("need held_every >= 2, fit_every >= 1 and max_fit_scans >= 1")
    kept = _posed_records(read_log(path) if records is None else records, max_records)
    _check_log(path, kept, held_every)
    held_mask, fit_index, held_index = _split(len(kept), held_every, fit_every, max_fit_scans, max_held_scans)
    prob, origin = _build_map([r for r, h in zip(kept, held_mask) if not h], resolution_m, map_temperature)
    sensor = sensor_from_scan(kept[0].scan, kept[0].laser_offset, decimation, range_max_m)
    return CalibrationData(
        prob=prob,
        resolution=float(resolution_m),
        origin_xy=(float(origin[0]), float(origin[1])),
        sensor=sensor,
        fit=_scan_set([kept[i] for i in fit_index], fit_index, origin, decimation),
        held=_scan_set([kept[i] for i in held_index], held_index, origin, decimation),
        source=str(path),
    )


# ---------------------------------------------------------------------------------------- model


def valid_returns(ranges, sensor: SensorConfig):
    """bool[...]: measured ranges that are hits the model can explain (``range_min <= z <= range_max``)."""
    ranges = jnp.asarray(ranges)
    return jnp.isfinite(ranges) & (ranges >= sensor.range_min_m) & (ranges <= sensor.range_max_m)


def expected_readings(sigma, poses, params: SensorParams, sensor: SensorConfig, resolution: float):
    """float32[N, n_beams]: the soft laser's expected readings for a batch of poses."""
    return jax.vmap(lambda p: soft_scan_from_extinction(sigma, p, params, sensor, resolution).expected_m)(
        poses
    )


def _to_raw(params: SensorParams) -> dict:
    return {
        "range_bias_m": params.range_bias_m,
        "log_range_scale": jnp.log(params.range_scale),
        "angle_offset_rad": params.angle_offset_rad,
        "mount_x_m": params.mount_x_m,
        "mount_y_m": params.mount_y_m,
        "log_noise_std_m": jnp.log(params.noise_std_m) / NOISE_SPEEDUP,
    }


def _from_raw(raw: dict) -> SensorParams:
    return SensorParams(
        range_bias_m=raw["range_bias_m"],
        range_scale=jnp.exp(raw["log_range_scale"]),
        angle_offset_rad=raw["angle_offset_rad"],
        mount_x_m=raw["mount_x_m"],
        mount_y_m=raw["mount_y_m"],
        noise_std_m=jnp.exp(raw["log_noise_std_m"] * NOISE_SPEEDUP),
    )


_RAW_OF = {
    "range_bias_m": "range_bias_m",
    "range_scale": "log_range_scale",
    "angle_offset_rad": "angle_offset_rad",
    "mount_x_m": "mount_x_m",
    "mount_y_m": "mount_y_m",
    "noise_std_m": "log_noise_std_m",
}


def scan_loss(
    params: SensorParams,
    sigma,
    poses,
    ranges,
    sensor: SensorConfig,
    resolution: float,
    outlier_logit: jax.Array = jnp.float32(-2.0),
) -> jax.Array:
    """float[]: the robust beam model's negative log-likelihood per valid return (module docstring).

    ``outlier_logit`` is ``logit(eps)``, the outliers' share (default: 12 %).
    """
    expected = expected_readings(sigma, poses, params, sensor, resolution)
    valid = valid_returns(ranges, sensor)
    z = jnp.where(valid, ranges, 0.0)
    noise = params.noise_std_m
    log_gauss = -0.5 * ((z - expected) / noise) ** 2 - jnp.log(noise) - 0.5 * math.log(2.0 * math.pi)
    log_uniform = -math.log(sensor.range_max_m)
    log_eps, log_keep = jax.nn.log_sigmoid(outlier_logit), jax.nn.log_sigmoid(-outlier_logit)
    per_beam = -jnp.logaddexp(log_keep + log_gauss, log_eps + log_uniform)
    return jnp.sum(jnp.where(valid, per_beam, 0.0)) / jnp.maximum(jnp.sum(valid), 1)


@dataclass
class FitResult:
    """What ``fit`` found."""

    params: SensorParams  # the fitted parameters
    initial: SensorParams  # where the fit started
    loss: np.ndarray  # float64[steps]: the loss at every step
    fields: tuple[str, ...]  # the fitted parameters' names
    outlier_share: float = float("nan")  # the fitted eps of the beam model


def _fit_inputs(data_or_prob, scans, sensor, resolution):
    """``(prob, scans, sensor, resolution)`` of ``fit``'s two ways of being called."""
    if isinstance(data_or_prob, CalibrationData):
        data = data_or_prob
        return data.prob, data.fit, data.sensor, data.resolution
    if scans is None or sensor is None or resolution is None:
        raise ValueError("fit(prob, scans, sensor, resolution): scans, sensor and resolution are needed")
    return data_or_prob, scans, sensor, resolution


def _check_fit(scans: ScanSet, sensor: SensorConfig, fields, steps: int, learning_rate: float) -> None:
    """Raise ``ValueError`` on unknown fields, bad settings, or scans that cannot be fitted."""
    unknown = set(fields) - set(FIT_FIELDS)
    if unknown:
        raise ValueError(f"unknown parameters to fit: {sorted(unknown)} (choose from {list(FIT_FIELDS)})")
    if steps < 1 or not learning_rate > 0:
        raise ValueError("need steps >= 1 and learning_rate > 0")
    if not np.any(np.asarray(valid_returns(scans.ranges, sensor))):
        raise ValueError("no valid returns to fit (all readings are no returns, invalid or beyond range_max)")
    if np.shape(scans.ranges)[-1] != sensor.num_beams:
        raise ValueError(f"scans have {np.shape(scans.ranges)[-1]} beams, the sensor {sensor.num_beams}")


def _initial_params(prob, scans: ScanSet, sensor: SensorConfig, resolution, fields, initial_noise_m: float):
    """The sensor's parameters, with the noise at the robust spread of their residuals when the
    noise is fitted or the sensor has none (``initial_noise_m`` if no residual is finite)."""
    init = SensorParams.from_config(sensor)
    if "noise_std_m" in fields or sensor.noise_std_m <= 0:
        # Start the noise at the robust spread of the initial residuals (1.4826 MAD): the
        # likelihood's scale is then right from the first step.
        r = residuals(prob, scans, init, sensor, resolution)
        r = r[np.isfinite(r)]
        spread = 1.4826 * float(np.median(np.abs(r - np.median(r)))) if r.size else initial_noise_m
        init = init.replace(noise_std_m=jnp.float32(max(spread, 1e-3)))
    return init


def _adam(loss_fn, raw0: dict, mask: dict, steps: int, learning_rate: float, progress):
    """``(raw, losses)``: ``steps`` full-batch Adam steps on ``loss_fn(raw)`` from ``raw0``, the
    learning rate cosine-decayed to 1 %, each gradient times ``mask`` (0 freezes a parameter)."""
    schedule = optax.cosine_decay_schedule(learning_rate, steps, alpha=0.01)
    optimiser = optax.adam(schedule)

    @jax.jit
    def step(raw, state):
        value, grad = jax.value_and_grad(loss_fn)(raw)
        grad = jax.tree.map(lambda g, m: g * m, grad, mask)
        updates, state = optimiser.update(grad, state, raw)
        return optax.apply_updates(raw, updates), state, value

    raw, state = raw0, optimiser.init(raw0)
    losses = []
    for i in range(steps):
        raw, state, value = step(raw, state)
        losses.append(float(value))
        if progress is not None:
            progress(i, losses[-1])
    return raw, losses


def fit(
    data_or_prob,
    scans: ScanSet | None = None,
    sensor: SensorConfig | None = None,
    resolution: float | None = None,
    *,
    init: SensorParams | None = None,
    fields: Sequence[str] = FIT_FIELDS,
    steps: int = 200,
    learning_rate: float = 3e-3,
    initial_noise_m: float = 0.05,
    progress: Callable[[int, float], None] | None = None,
) -> FitResult:
    """Fit the sensor parameters to measured scans by Adam on ``scan_loss``.

    Call as ``fit(data)`` with a ``CalibrationData`` (fits on ``data.fit``), or as ``fit(prob,
    scans, sensor, resolution)`` with a float[H, W] probability (or bool) grid.

    Args:
        init: starting parameters (default: the sensor's, with the noise at the robust spread of
            the initial residuals when it is fitted or 0; ``initial_noise_m`` if there are none).
        fields: the parameters to fit (the others stay at ``init``); names of ``FIT_FIELDS``.
        steps, learning_rate: Adam steps; the rate decays by a cosine to 1 % of itself.
        progress: called as ``progress(step, loss)`` after every step (e.g. a tqdm update).

    Raises:
        ValueError: unknown fields, no valid returns, or bad settings.
    """
    prob, scans, sensor, resolution = _fit_inputs(data_or_prob, scans, sensor, resolution)
    _check_fit(scans, sensor, fields, steps, learning_rate)
    if init is None:
        init = _initial_params(prob, scans, sensor, resolution, fields, initial_noise_m)
    sigma = extinction(jnp.asarray(prob))
    poses = jnp.asarray(scans.poses, jnp.float32)
    ranges = jnp.asarray(scans.ranges, jnp.float32)
    mask = {raw: jnp.float32(name in fields) for name, raw in _RAW_OF.items()}
    mask["outlier_logit"] = jnp.float32(1.0)
    raw0 = {**_to_raw(init), "outlier_logit": jnp.float32(-2.0)}

    def loss_fn(raw):
        return scan_loss(
            _from_raw(raw), sigma, poses, ranges, sensor, float(resolution), raw["outlier_logit"]
        )

    raw, losses = _adam(loss_fn, raw0, mask, steps, learning_rate, progress)
    return FitResult(
        params=_from_raw(raw),
        initial=init,
        loss=np.asarray(losses),
        fields=tuple(fields),
        outlier_share=float(jax.nn.sigmoid(raw["outlier_logit"])),
    )


def residuals(
    prob, scans: ScanSet, params: SensorParams, sensor: SensorConfig, resolution: float, chunk: int = 16
) -> np.ndarray:
    """float32[N, n_beams]: measured minus expected range (metres), NaN where not a valid return."""
    sigma = extinction(jnp.asarray(prob))
    run = jax.jit(lambda p: expected_readings(sigma, p, params, sensor, float(resolution)))
    out = []
    for start in range(0, len(scans), chunk):  # chunks bound the memory of a long log
        out.append(np.asarray(run(jnp.asarray(scans.poses[start : start + chunk], jnp.float32))))
    expected = np.concatenate(out) if out else np.zeros((0, sensor.num_beams), np.float32)
    valid = np.asarray(valid_returns(scans.ranges, sensor))
    return np.where(valid, scans.ranges - expected, np.nan).astype(np.float32)


def residual_summary(res: np.ndarray) -> dict[str, float]:
    """Median absolute error, mean error, RMS within 0.5 m, and the share of |r| > 0.5 m (metres)."""
    r = res[np.isfinite(res)]
    if r.size == 0:
        return {
            "median_abs_m": float("nan"),
            "mean_m": float("nan"),
            "rms_inlier_m": float("nan"),
            "outlier_share": float("nan"),
            "returns": 0,
        }
    inlier = np.abs(r) <= 0.5
    return {
        "median_abs_m": float(np.median(np.abs(r))),
        "mean_m": float(np.mean(r[inlier])) if inlier.any() else float("nan"),
        "rms_inlier_m": float(np.sqrt(np.mean(r[inlier] ** 2))) if inlier.any() else float("nan"),
        "outlier_share": float(1.0 - inlier.mean()),
        "returns": int(r.size),
    }


# ---------------------------------------------------------------------------------------- files


def save_params(path, params: SensorParams, sensor: SensorConfig | None = None, **extra) -> Path:
    """Write fitted parameters as JSON (``{"format", "params": {field: value}, "sensor": {...}, ...}``).

    ``sensor`` (the nominal laser's geometry) and ``extra`` (e.g. residuals, the log) are stored
    for the record; ``load_sensor_config`` uses only ``params``. Written atomically.
    """
    from jaxplore.files import write_atomic

    doc = {"format": FORMAT, "params": params.as_dict()}
    if sensor is not None:
        doc["sensor"] = dataclasses.asdict(sensor)
    doc.update(extra)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, (json.dumps(doc, indent=2, sort_keys=False, default=float) + "\n").encode())
    return path


def load_params(path) -> dict[str, float]:
    """The ``params`` of a calibration file, checked: a dict of the ``PARAM_FIELDS`` present.

    Raises:
        ValueError: not a calibration file, unknown fields, or values that are not finite numbers.
    """
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise ValueError(f"{path}: not a readable calibration file ({err})") from err
    if not isinstance(doc, dict) or doc.get("format") != FORMAT or not isinstance(doc.get("params"), dict):
        raise ValueError(
            f"{path}: not a jaxplore sensor calibration (format {FORMAT!r} with a 'params' object)"
        )
    params = doc["params"]
    unknown = set(params) - set(PARAM_FIELDS)
    if unknown:
        raise ValueError(f"{path}: unknown parameters {sorted(unknown)}")
    out = {}
    for name, value in params.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ValueError(f"{path}: parameter {name} must be a finite number, got {value!r}")
        out[name] = float(value)
    return out


def load_sensor_config(path, base: SensorConfig | None = None, relative: bool = False) -> SensorConfig:
    """``base`` (default ``SensorConfig()``) with the calibration's parameters, e.g. for training.

    ``relative=False``: the fitted values as they are (the file describes this very laser, e.g.
    its ``angle_offset_rad`` includes the centring of a CARMEN scan's beams). ``relative=True``:
    the fitted *corrections* relative to the fit's starting point (``initial`` in the file),
    applied to ``base``'s own values: bias, angular and mounting offsets add, the scale
    multiplies; the noise is taken as fitted. Use it to carry one laser's errors over to another
    sensor geometry.

    Raises:
        ValueError: a bad file, a relative load from a file without ``initial``, or values
            ``SensorConfig`` refuses (e.g. a scale <= 0).
    """
    values = load_params(path)
    base = SensorConfig() if base is None else base
    if relative:
        doc = json.loads(Path(path).read_text())
        initial = doc.get("initial")
        if not isinstance(initial, dict) or set(values) - set(initial):
            raise ValueError(f"{path}: a relative load needs the fit's 'initial' parameters in the file")
        fitted = values
        values = {}
        for name, value in fitted.items():
            start = float(initial[name])
            if name == "range_scale":
                values[name] = base.range_scale * value / start
            elif name == "noise_std_m":
                values[name] = value
            else:
                values[name] = getattr(base, name) + value - start
    if "noise_std_m" in values:
        values["noise_std_m"] = abs(values["noise_std_m"])
    return dataclasses.replace(base, **values)
