"""Robot-side message types: a laser scan, a planar pose, and one record of a log.

``LaserScan`` mirrors ROS ``sensor_msgs/LaserScan`` (same field names, same meaning, SI units) and
implements REP 117 for the readings:

* ``NaN``, ``-inf`` and finite values below ``range_min`` are **invalid** and dropped (the Hokuyo
  driver reports its error codes as tiny ranges; the CCNY bag uses ``0.0``);
* ``+inf`` and values above ``range_max`` are **no return**: the beam saw nothing within range,
  so it clears free space up to the range limit but marks nothing occupied;
* everything in ``[range_min, range_max]`` is a **hit**.

Beam ``i`` points at ``angle_min + i * angle_increment`` counter-clockwise in the sensor frame.

These are plain numpy containers: constructing one never raises for bad *values* (a live robot
must be able to hold a broken message long enough to drop it with a warning); ``validate()`` says
what is wrong.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


class BridgeWarning(UserWarning):
    """A bad message or log line was dropped (the text says what was wrong and where)."""


def _wrap(angle: float) -> float:
    """Angle in radians wrapped to [-pi, pi) (unchanged, bit for bit, when already inside)."""
    if -math.pi <= angle < math.pi:
        return angle
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class Pose2D:
    """A planar pose: position ``(x, y)`` in metres and heading ``theta`` in radians (REP 103)."""

    x: float = 0.0
    y: float = 0.0
    theta: float = 0.0

    @classmethod
    def coerce(cls, pose) -> "Pose2D":
        """A ``Pose2D`` from a ``Pose2D`` or any 3-sequence ``(x, y, theta)``; ValueError otherwise."""
        if isinstance(pose, Pose2D):
            return pose
        try:
            values = np.asarray(pose, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError) as err:
            raise ValueError(f"pose must be a Pose2D or (x, y, theta), got {pose!r}") from err
        if values.shape != (3,):
            raise ValueError(f"pose must be a Pose2D or (x, y, theta), got {values.size} numbers")
        return cls(float(values[0]), float(values[1]), float(values[2]))

    def is_finite(self) -> bool:
        return bool(math.isfinite(self.x) and math.isfinite(self.y) and math.isfinite(self.theta))

    def compose(self, other: "Pose2D") -> "Pose2D":
        """``self ⊕ other``: ``other`` (given in this pose's frame) expressed in the outer frame."""
        c, s = math.cos(self.theta), math.sin(self.theta)
        return Pose2D(
            self.x + c * other.x - s * other.y,
            self.y + s * other.x + c * other.y,
            _wrap(self.theta + other.theta),
        )

    def inverse(self) -> "Pose2D":
        c, s = math.cos(self.theta), math.sin(self.theta)
        return Pose2D(-c * self.x - s * self.y, s * self.x - c * self.y, _wrap(-self.theta))

    def relative_to(self, base: "Pose2D") -> "Pose2D":
        """This pose expressed in the frame of ``base`` (``base⁻¹ ⊕ self``)."""
        return base.inverse().compose(self)

    def distance_to(self, other: "Pose2D") -> float:
        return math.hypot(self.x - other.x, self.y - other.y)

    def as_array(self) -> np.ndarray:
        """float64[3]: ``(x, y, theta)``."""
        return np.array([self.x, self.y, self.theta], dtype=np.float64)


def _float32_vector(values) -> np.ndarray:
    array = np.asarray(values, dtype=np.float32)
    return array.reshape(-1) if array.ndim == 0 else array


@dataclass(kw_only=True)
class LaserScan:
    """One planar laser scan, as ROS ``sensor_msgs/LaserScan`` (field names and meaning).

    Attributes:
        angle_min: angle of the first beam, radians, counter-clockwise in the sensor frame.
        angle_max: angle of the last beam, radians.
        angle_increment: angle between beams, radians (> 0; clockwise scanners must be reversed).
        time_increment: seconds between beams (0 if unknown).
        scan_time: seconds between scans (0 if unknown).
        range_min: shortest valid range, metres; shorter readings are invalid (REP 117).
        range_max: longest valid range, metres; longer readings mean no return.
        ranges: float32[n] readings in metres (NaN / inf allowed, see the module docstring).
        intensities: float32[n] or float32[0].
        stamp: acquisition time of the first beam, seconds (the ROS header stamp).
        frame_id: the sensor frame (the ROS header frame_id).
    """

    angle_min: float
    angle_max: float
    angle_increment: float
    range_min: float
    range_max: float
    ranges: np.ndarray
    time_increment: float = 0.0
    scan_time: float = 0.0
    intensities: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    stamp: float = 0.0
    frame_id: str = "laser"

    def __post_init__(self):
        self.ranges = _float32_vector(self.ranges)
        self.intensities = _float32_vector(self.intensities)

    @property
    def num_beams(self) -> int:
        return int(self.ranges.size)

    def validate(self) -> "LaserScan":
        """Raise ``ValueError`` naming the first problem found; return ``self`` when the scan is usable.

        Length check: ROS drivers disagree on whether ``angle_max`` is the last beam or one past it,
        so ``len(ranges)`` may differ by one from ``(angle_max - angle_min) / angle_increment + 1``;
        anything further off is an error.
        """
        n = self.ranges.size
        if self.ranges.ndim != 1:
            raise ValueError(f"LaserScan.ranges must be 1-D, got shape {self.ranges.shape}")
        if n == 0:
            raise ValueError("LaserScan is empty: no ranges")
        for name in (
            "angle_min",
            "angle_max",
            "angle_increment",
            "range_min",
            "range_max",
            "time_increment",
            "scan_time",
            "stamp",
        ):
            value = getattr(self, name)
            try:
                finite = math.isfinite(value)
            except TypeError:
                raise ValueError(f"LaserScan.{name} must be a number, got {value!r}") from None
            if not finite:
                raise ValueError(f"LaserScan.{name} must be finite, got {value}")
        if self.angle_increment <= 0.0:
            hint = (
                " (a clockwise scan: reverse ranges and swap angle_min/angle_max)"
                if self.angle_increment < 0
                else ""
            )
            raise ValueError(f"LaserScan.angle_increment must be > 0, got {self.angle_increment}{hint}")
        if self.angle_max < self.angle_min:
            raise ValueError(f"LaserScan.angle_max {self.angle_max} is below angle_min {self.angle_min}")
        span_beams = (self.angle_max - self.angle_min) / self.angle_increment + 1.0
        if not span_beams < 1e9:
            raise ValueError(f"LaserScan angles imply {span_beams:.3g} beams; angle_increment is too small")
        expected = int(round(span_beams))
        if abs(n - expected) > 1:
            raise ValueError(
                f"LaserScan has {n} ranges, but angle_min {self.angle_min:.6g} to angle_max "
                f"{self.angle_max:.6g} at increment {self.angle_increment:.6g} gives {expected} beams"
            )
        if (n - 1) * self.angle_increment > 2.0 * math.pi + self.angle_increment:
            raise ValueError(
                f"LaserScan spans {(n - 1) * self.angle_increment:.4g} rad, more than a full turn"
            )
        if self.range_min < 0.0:
            raise ValueError(f"LaserScan.range_min must be >= 0, got {self.range_min}")
        if self.range_max <= self.range_min:
            raise ValueError(f"LaserScan.range_max {self.range_max} must exceed range_min {self.range_min}")
        if self.intensities.ndim != 1 or self.intensities.size not in (0, n):
            raise ValueError(f"LaserScan.intensities has {self.intensities.size} values for {n} ranges")
        return self

    def beam_angles(self) -> np.ndarray:
        """float64[n]: beam angles in the sensor frame, ``angle_min + i * angle_increment``."""
        return self.angle_min + np.arange(self.ranges.size, dtype=np.float64) * self.angle_increment

    def classify(self) -> tuple[np.ndarray, np.ndarray]:
        """REP 117 classes: ``(hit: bool[n], no_return: bool[n])``; the rest are invalid.

        hit: ``range_min <= r <= range_max``. no_return: ``r = +inf`` or ``r > range_max``.
        invalid: ``NaN``, ``-inf``, ``r < range_min``.
        """
        r = self.ranges
        with np.errstate(invalid="ignore"):
            hit = (r >= self.range_min) & (r <= self.range_max)
            no_return = r > self.range_max  # +inf included; NaN compares False
        return hit, no_return

    def valid_returns(self) -> tuple[np.ndarray, np.ndarray]:
        """``(angles float64[k], ranges float32[k])`` of the beams that hit something."""
        hit, _ = self.classify()
        return self.beam_angles()[hit], self.ranges[hit]

    def no_return_angles(self) -> np.ndarray:
        """float64[m]: angles of the beams that saw nothing within ``range_max``."""
        _, no_return = self.classify()
        return self.beam_angles()[no_return]


@dataclass
class ScanRecord:
    """One scan of a log with the robot's pose when it was taken.

    Attributes:
        scan: the laser scan (ranges in metres, REP 117 conventions).
        pose: pose of the robot base in the odometry / map frame at ``stamp``; ``None`` when the
            log has no pose source (a bag with scans only).
        laser_offset: pose of the sensor in the robot base frame.
        stamp: seconds (the scan's acquisition time).
        odom: raw wheel odometry of the robot base when the log gives it separately from ``pose``
            (CARMEN's corrected logs), else ``None``.
        source: where the record came from, for messages (e.g. ``"intel.log.gz:123"``).
    """

    scan: LaserScan
    pose: Pose2D | None
    laser_offset: Pose2D = field(default_factory=Pose2D)
    stamp: float = 0.0
    odom: Pose2D | None = None
    source: str = ""

    def sensor_pose(self) -> Pose2D | None:
        """Pose of the sensor in the odometry / map frame, or ``None`` without a robot pose."""
        return None if self.pose is None else self.pose.compose(self.laser_offset)
