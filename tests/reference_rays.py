"""Plain numpy pieces shared by the ray-casting references of ``test_lidar`` and ``test_mapping``."""

from __future__ import annotations

import math

import numpy as np

from jaxplore.sim import lidar


def random_free_pose(rng, occ, res: float) -> np.ndarray:
    """float32[3] ``(x m, y m, yaw rad)``: uniform inside a random free cell of bool[H, W] ``occ``."""
    free = np.argwhere(~occ)
    r, c = free[rng.integers(len(free))]
    return np.array(
        [(c + rng.random()) * res, (r + rng.random()) * res, rng.uniform(-math.pi, math.pi)], np.float32
    )


def sensor_origin_cells(pose, sensor, res: float) -> np.ndarray:
    """float64[2] the laser's origin ``(x, y)`` in cells for a robot at ``pose``, with the simulator's
    nudge off cell boundaries (``lidar.ORIGIN_NUDGE`` of a cell), so that no beam starts on a corner."""
    pose = np.asarray(pose, np.float64)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    o = np.array(
        [
            pose[0] + c * sensor.mount_x_m - s * sensor.mount_y_m,
            pose[1] + s * sensor.mount_x_m + c * sensor.mount_y_m,
        ]
    )
    o = o / res
    base = np.floor(o)
    return base + np.clip(o - base, lidar.ORIGIN_NUDGE, 1 - lidar.ORIGIN_NUDGE)
