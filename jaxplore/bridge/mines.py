"""Reader of the Mines ParisTech / BreezySLAM URG-04LX ``.dat`` logs (laser + wheel encoders).

One scan per line, whitespace-separated: token 0 the time in microseconds, token 1 unknown,
tokens 2 and 3 the cumulative left and right wheel encoder ticks, tokens 4-23 other robot values
(ignored), tokens 24-705 the 682 ranges in millimetres from -120 to +120 degrees counter-clockwise,
and a trailing 0.

Readings of 0 mm: the URG-04LX reports 0 (and values 1-19) for *both* "nothing in range" and
measurement errors, so a 0 cannot tell free space from a fault. They are kept as ``0.0`` m, which
REP 117 classifies as invalid (below ``range_min`` = 0.02 m) and the mapper drops, exactly like the
ROS driver's error readings in the CCNY bag. Clearing free space from them would be a guess.

Odometry (differential drive; the rig of ``MinesRig``): each wheel's travel is
``ticks * 2 pi wheel_radius / ticks_per_revolution``, the heading is
``theta = (d_right - d_left) / (2 * half_axle)`` of the travels since the first line, and the
position integrates the mean travel along the mid-step heading. The pose is that of the axle
centre, starting at (0, 0, 0); the laser sits ``laser_forward_m`` ahead of it.

Encoder scale: the data README reads "2000 ticks = 180 degrees of wheel rotation", but the scans
disagree: ICP between scans 3 apart (234 pairs of ``mines-exp1.dat``) finds the robot moved 1.89
times (median) as far as that scale says, and turned 1.63 times as much, and the map built with it
is incoherent, while with 2000 ticks per full turn (360 degrees) the room's walls line up.
BreezySLAM, where the log comes from, converts ``ticks * 180 / 2000`` to degrees but then uses
``r * (a_left + a_right)`` for the travel and ``r / half_axle * (a_right - a_left)`` for the turn,
each twice the textbook formula, i.e. effectively 2000 ticks a revolution. So the default is
``ticks_per_revolution = 2000``; ``MinesRig(ticks_per_revolution=4000)`` gives the README's scale.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from jaxplore.bridge.messages import LaserScan, Pose2D, ScanRecord
from jaxplore.bridge.textlog import numbered_lines, warn_line


@dataclass(frozen=True)
class MinesRig:
    """Geometry of the Mines CoreSLAM robot and its URG-04LX (values from the data README)."""

    wheel_radius_m: float = 0.077
    half_axle_m: float = 0.165
    ticks_per_revolution: float = 2000.0
    laser_forward_m: float = 0.145
    n_beams: int = 682
    fov_deg: float = 240.0
    range_min_m: float = 0.02
    range_max_m: float = 5.6
    first_range_token: int = 24
    max_step_m: float = 1.0
    """A wheel travelling further than this between two lines means a garbled line (skipped)."""

    @property
    def metres_per_tick(self) -> float:
        return 2.0 * math.pi * self.wheel_radius_m / self.ticks_per_revolution


def read_mines(path, rig: MinesRig = MinesRig()) -> Iterator[ScanRecord]:
    """Stream the scans of a Mines ``.dat`` log with wheel-odometry poses of the robot base."""
    path = Path(path)
    fov = math.radians(rig.fov_deg)
    increment = fov / (rig.n_beams - 1)
    offset = Pose2D(rig.laser_forward_m, 0.0, 0.0)
    first = rig.first_range_token
    last = first + rig.n_beams
    ticks0 = None  # (left, right) at the first good line
    prev_d = None  # (d_left, d_right) travels at the previous good line
    x = y = 0.0
    for line_number, line in numbered_lines(path):
        tokens = line.split()
        if not tokens:
            continue
        if len(tokens) not in (last, last + 1):
            warn_line(
                path, line_number, f"expected {last + 1} tokens, got {len(tokens)} (truncated or garbled)"
            )
            continue
        try:
            stamp = int(tokens[0]) * 1e-6
            left, right = int(tokens[2]), int(tokens[3])
            ranges_mm = np.array(tokens[first:last], dtype=np.float64)
        except ValueError as err:
            warn_line(path, line_number, f"unparsable number ({err})")
            continue
        if not np.all(np.isfinite(ranges_mm)):
            warn_line(path, line_number, "non-finite range values")
            continue
        if ticks0 is None:
            ticks0 = (left, right)
            prev_d = (0.0, 0.0)
        d_left = (left - ticks0[0]) * rig.metres_per_tick
        d_right = (right - ticks0[1]) * rig.metres_per_tick
        step_left, step_right = d_left - prev_d[0], d_right - prev_d[1]
        if max(abs(step_left), abs(step_right)) > rig.max_step_m:
            warn_line(
                path,
                line_number,
                f"wheel travel of {max(abs(step_left), abs(step_right)):.3g} m since the previous line "
                f"exceeds {rig.max_step_m} m (garbled encoder ticks)",
            )
            continue
        theta_prev = (prev_d[1] - prev_d[0]) / (2.0 * rig.half_axle_m)
        theta = (d_right - d_left) / (2.0 * rig.half_axle_m)
        step = 0.5 * (step_left + step_right)
        heading = 0.5 * (theta_prev + theta)
        x += step * math.cos(heading)
        y += step * math.sin(heading)
        prev_d = (d_left, d_right)
        scan = LaserScan(
            angle_min=-fov / 2.0,
            angle_max=fov / 2.0,
            angle_increment=increment,
            range_min=rig.range_min_m,
            range_max=rig.range_max_m,
            ranges=(ranges_mm * 1e-3).astype(np.float32),
            scan_time=0.1,
            time_increment=0.1 / 1024.0,  # URG-04LX: 1024 steps a turn at 10 Hz
            stamp=stamp,
            frame_id="laser",
        )
        pose = Pose2D(x, y, math.remainder(theta, 2.0 * math.pi))
        yield ScanRecord(scan, pose, offset, stamp, pose, f"{path.name}:{line_number}")
