"""Small environment configs shared by the test modules (small shapes keep JAX compiles short).

``TINY``: 8 m at 0.25 m (32 x 32 cells), 48 beams of 2.5 m, two splits; whole studies run in
seconds. ``SMALL``: 10 m at 0.25 m (40 x 40 cells), 48 beams of 3 m, four splits; rooms, doors and
clutter enough for real episodes.
"""

from jaxplore.config import EnvConfig, FrontierConfig, SensorConfig, WorldConfig

TINY = EnvConfig(
    size_m=8.0,
    resolution_m=0.25,
    max_scans_per_step=16,
    sensor=SensorConfig.lidar_360(n_beams=48, range_max_m=2.5),
    world=WorldConfig(room_min_m=2.5, max_splits=2, clutter_density=0.02),
    frontier=FrontierConfig(k_max=4, max_frontier_length_m=51.2),  # 128 points of 0.4 m
)

SMALL = EnvConfig(
    size_m=10.0,
    resolution_m=0.25,
    i_max=10,
    max_scans_per_step=16,
    sensor=SensorConfig.lidar_360(n_beams=48, range_max_m=3.0),
    world=WorldConfig(room_min_m=2.5, max_splits=4, clutter_density=0.03),
    frontier=FrontierConfig(k_max=8, max_frontier_length_m=102.4),
)
