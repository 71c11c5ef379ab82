"""CARMEN log reader: ``FLASER``, ``ROBOTLASER1``, ``RAWLASER1``, ``ODOM`` and ``PARAM`` lines.

Formats (tokens after the message name):

* ``FLASER n r_0..r_{n-1} x y theta odom_x odom_y odom_theta ipc_ts [host logger_ts]``: ranges in
  metres; ``x y theta`` is the pose of the laser (SLAM-corrected in the ``*-corrected`` logs),
  ``odom_*`` the raw odometry. Beam ``i`` at ``-pi/2 + i * inc`` in the laser frame, with
  ``inc = pi / (180 k)`` and ``k = max(1, round((n - 1) / 180))``: CARMEN's 180-degree scans with
  180 or 181 beams have 1 degree between beams, 360/361 beams half a degree, and so on.
* ``ROBOTLASER1 type start_angle fov resolution max_range accuracy remission_mode n r.. m rem..
  laser_x laser_y laser_theta robot_x robot_y robot_theta tv rv fwd_safety side_safety turn_axis
  ts host ts``: the geometry is in the line; readings ``>= max_range`` are no return.
* ``RAWLASER1`` as ``ROBOTLASER1`` up to the remissions, then ``ts host ts``; its pose is the
  most recent ``ODOM`` (``None`` before the first).
* ``ODOM x y theta tv rv accel ts host ts``; ``PARAM name value host ts``.
  Other message types (``NEFF``, ``SYNC``, ``TRUEPOS``, ``RLASER``, ...) are ignored.

No-return value of ``FLASER`` (CARMEN writes the laser's maximum reading, e.g. 81.83 m for a SICK
LMS in centimetre mode, or 50.0 after some post-processing), decided in this order:
``max_range_m`` if given; a ``PARAM`` whose name contains ``front_laser_max`` / ``frontlaser_max``;
otherwise a *sentinel*: the largest reading among the first ``probe_scans`` laser lines, if that
exact value occurs at least ``SENTINEL_MIN_REPEATS`` times (real far returns do not repeat to the
centimetre; a saturated sensor does). Readings ``>=`` that value become ``+inf`` (no return) and
it is the scan's ``range_max``. Without any of these, ``range_max = DEFAULT_RANGE_MAX_M`` and no
reading is a no-return.

Laser mounting from ``PARAM robot_frontlaser_offset`` (forward), ``..._side_offset`` and
``..._angular_offset``; the record's ``pose`` is the robot base = laser pose ⊕ offset⁻¹.

Truncated or garbled lines are skipped with a ``BridgeWarning`` naming the line and the problem.
"""

from __future__ import annotations

import math
import re
import warnings
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from jaxplore.bridge.messages import BridgeWarning, LaserScan, Pose2D, ScanRecord
from jaxplore.bridge.textlog import numbered_lines, warn_line

LASER_TAGS = ("FLASER", "ROBOTLASER1", "RAWLASER1")
IGNORED_TAGS = frozenset(
    "NEFF SYNC TRUEPOS RLASER RAWLASER2 RAWLASER3 RAWLASER4 ROBOTLASER2 LASER3 LASER4 SONAR BUMPER "
    "GPSNMEAGGA GPSNMEARMC SCANMARK POSITIONLASER IMU VECTORMOVE ROBOTVELOCITY FOLLOWTRAJECTORY "
    "BASEVELOCITY ARMSTATE ARM TRAJECTORY".split()
)
DEFAULT_RANGE_MAX_M = 81.91
"""SICK LMS 2xx ceiling in centimetre mode (0x1FFF cm), used when a log says nothing about it."""
DEFAULT_RANGE_MIN_M = 0.01
"""CARMEN gives no minimum range; zero and negative readings are error values."""
SENTINEL_MIN_REPEATS = 3

_MAX_PARAM = re.compile(r"front_?laser_max")
_OFFSET_PARAM = re.compile(r"front_?laser_(side_|angular_)?offset$")


def flaser_increment(n: int) -> float:
    """Angle between beams of an ``n``-beam 180-degree CARMEN ``FLASER``, radians."""
    return math.pi / (180.0 * max(1, round((n - 1) / 180.0)))


class _Params:
    def __init__(self):
        self.values: dict[str, str] = {}

    def update(self, name: str, value: str) -> None:
        self.values[name] = value

    def _float(self, pattern: re.Pattern, group: str | None = "") -> float | None:
        for name, value in self.values.items():
            m = pattern.search(name)
            if m and (group == "" or m.group(1) == group):
                try:
                    return float(value)
                except ValueError:
                    return None
        return None

    def front_max_range(self) -> float | None:
        value = self._float(_MAX_PARAM)
        return value if value is not None and math.isfinite(value) and value > 0 else None

    def front_offset(self) -> Pose2D:
        def get(group):
            v = self._float(_OFFSET_PARAM, group)
            return v if v is not None and math.isfinite(v) else 0.0

        return Pose2D(get(None), get("side_"), get("angular_"))


def _probe(path: Path, probe_scans: int) -> tuple[_Params, float | None]:
    """PARAMs before the ``probe_scans``-th laser line and the FLASER sentinel, if any."""
    params = _Params()
    readings = []
    seen = 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BridgeWarning)  # the main pass reports them
        for _, line in numbered_lines(path):
            tokens = line.split()
            if not tokens:
                continue
            if tokens[0] == "PARAM" and len(tokens) >= 3:
                params.update(tokens[1], tokens[2])
            elif tokens[0] == "FLASER":
                try:
                    n = int(tokens[1])
                    readings.append(np.array(tokens[2 : 2 + n], dtype=np.float64))
                except (ValueError, IndexError):
                    pass
                seen += 1
            elif tokens[0] in LASER_TAGS:
                seen += 1
            if seen >= probe_scans:
                break
    sentinel = None
    if readings:
        values = np.concatenate(readings)
        values = values[np.isfinite(values)]
        if values.size:
            top = values.max()
            if np.count_nonzero(values == top) >= SENTINEL_MIN_REPEATS:
                sentinel = float(top)
    return params, sentinel


def _floats(tokens: list[str]) -> np.ndarray:
    return np.array(tokens, dtype=np.float64)


def _scan(angle_min, increment, ranges, range_min, range_max, stamp, frame_id) -> LaserScan:
    ranges = np.asarray(ranges, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        ranges = np.where(ranges >= range_max, np.inf, ranges)
    n = ranges.size
    return LaserScan(
        angle_min=float(angle_min),
        angle_max=float(angle_min + (n - 1) * increment),
        angle_increment=float(increment),
        range_min=float(range_min),
        range_max=float(range_max),
        ranges=ranges.astype(np.float32),
        stamp=float(stamp),
        frame_id=frame_id,
    )


class _LineError(ValueError):
    pass


def _need(tokens, count, what):
    if len(tokens) < count:
        raise _LineError(f"{what} needs at least {count} tokens, has {len(tokens)} (truncated?)")


def _finite_pose(values, what) -> Pose2D:
    if not np.all(np.isfinite(values)):
        raise _LineError(f"{what} is not finite: {values.tolist()}")
    return Pose2D(float(values[0]), float(values[1]), float(values[2]))


def read_carmen(
    path,
    *,
    max_range_m: float | None = None,
    range_min_m: float = DEFAULT_RANGE_MIN_M,
    probe_scans: int = 200,
) -> Iterator[ScanRecord]:
    """Stream the scans of a CARMEN log (plain or gzip) with their poses.

    Args:
        path: the log file.
        max_range_m: override of the FLASER no-return value (see the module docstring).
        range_min_m: the scans' ``range_min``; shorter readings are invalid.
        probe_scans: laser lines read ahead to find PARAMs and the max-range sentinel.

    Yields:
        ``ScanRecord`` with ``pose`` = robot base (corrected where the log is), ``odom`` = the raw
        odometry where the line has it, ``laser_offset`` from the PARAMs or the line.
    """
    path = Path(path)
    params, sentinel = _probe(path, probe_scans)
    last_odom: Pose2D | None = None
    warned_tags: set[str] = set()
    for line_number, line in numbered_lines(path):
        tokens = line.split()
        if not tokens or tokens[0].startswith("#"):
            continue
        tag = tokens[0]
        source = f"{path.name}:{line_number}"
        try:
            if tag == "PARAM":
                _need(tokens, 3, "PARAM")
                params.update(tokens[1], tokens[2])
            elif tag == "ODOM":
                _need(tokens, 8, "ODOM")
                last_odom = _finite_pose(_floats(tokens[1:4]), "ODOM pose")
            elif tag == "FLASER":
                yield _flaser(tokens, params, sentinel, max_range_m, range_min_m, source)
            elif tag == "ROBOTLASER1":
                yield _robotlaser(tokens, range_min_m, source)
            elif tag == "RAWLASER1":
                yield _rawlaser(tokens, range_min_m, last_odom, source)
            elif tag not in IGNORED_TAGS and tag not in warned_tags:
                warned_tags.add(tag)
                warnings.warn(
                    f"{source}: unknown message type {tag[:40]!r}; ignoring lines of this type",
                    BridgeWarning,
                    stacklevel=2,
                )
        except (_LineError, ValueError, IndexError, OverflowError) as err:
            warn_line(path, line_number, f"{tag[:40]}: {err}")


def _count(token: str, what: str) -> int:
    n = int(token)
    if n <= 0 or n > 100_000:
        raise _LineError(f"{what} {n} is not a plausible number of readings")
    return n


def _flaser(tokens, params, sentinel, max_range_m, range_min_m, source) -> ScanRecord:
    _need(tokens, 2, "FLASER")
    n = _count(tokens[1], "FLASER reading count")
    _need(tokens, n + 9, f"FLASER with {n} readings")
    numbers = _floats(tokens[1 : n + 9])
    ranges = numbers[1 : n + 1]
    laser_pose = _finite_pose(numbers[n + 1 : n + 4], "FLASER pose")
    odom = _finite_pose(numbers[n + 4 : n + 7], "FLASER odometry")
    stamp = float(numbers[n + 7])
    if not math.isfinite(stamp):
        raise _LineError(f"FLASER timestamp is {stamp}")
    range_max = max_range_m or params.front_max_range() or sentinel or DEFAULT_RANGE_MAX_M
    offset = params.front_offset()
    scan = _scan(-math.pi / 2.0, flaser_increment(n), ranges, range_min_m, range_max, stamp, "front_laser")
    return ScanRecord(scan, laser_pose.compose(offset.inverse()), offset, stamp, odom, source)


def _laser_block(tokens, what):
    """Geometry and ranges of a ``ROBOTLASER1`` / ``RAWLASER1``; index after the remissions."""
    _need(tokens, 9, what)
    start, fov, resolution, max_range = (float(t) for t in tokens[2:6])
    n = _count(tokens[8], f"{what} reading count")
    _need(tokens, 10 + n, f"{what} with {n} readings")
    ranges = _floats(tokens[9 : 9 + n])
    m = int(tokens[9 + n])
    if m < 0 or m > 100_000:
        raise _LineError(f"{what} remission count {m} is not plausible")
    if not (math.isfinite(start) and math.isfinite(resolution) and resolution > 0):
        raise _LineError(f"{what} has start angle {start} and resolution {resolution}")
    if not (math.isfinite(max_range) and max_range > 0):
        raise _LineError(f"{what} maximum range {max_range} is not a positive number")
    return start, resolution, max_range, ranges, 10 + n + m


def _robotlaser(tokens, range_min_m, source) -> ScanRecord:
    start, resolution, max_range, ranges, j = _laser_block(tokens, "ROBOTLASER1")
    _need(tokens, j + 12, f"ROBOTLASER1 with {len(ranges)} readings")
    laser_pose = _finite_pose(_floats(tokens[j : j + 3]), "ROBOTLASER1 laser pose")
    robot_pose = _finite_pose(_floats(tokens[j + 3 : j + 6]), "ROBOTLASER1 robot pose")
    stamp = float(tokens[j + 11])
    if not math.isfinite(stamp):
        raise _LineError(f"ROBOTLASER1 timestamp is {stamp}")
    scan = _scan(start, resolution, ranges, min(range_min_m, max_range / 2), max_range, stamp, "laser")
    return ScanRecord(scan, robot_pose, laser_pose.relative_to(robot_pose), stamp, None, source)


def _rawlaser(tokens, range_min_m, last_odom, source) -> ScanRecord:
    start, resolution, max_range, ranges, j = _laser_block(tokens, "RAWLASER1")
    _need(tokens, j + 1, f"RAWLASER1 with {len(ranges)} readings")
    stamp = float(tokens[j])
    if not math.isfinite(stamp):
        raise _LineError(f"RAWLASER1 timestamp is {stamp}")
    scan = _scan(start, resolution, ranges, min(range_min_m, max_range / 2), max_range, stamp, "laser")
    return ScanRecord(scan, last_odom, Pose2D(), stamp, last_odom, source)
