"""The robot side of jaxplore: real laser logs and messages in, an occupancy map out (numpy).

Data flow: ``read_log(path)`` streams ``ScanRecord``s (a ``LaserScan`` with ROS field names and
REP 117 semantics, the robot ``Pose2D``, the laser's mounting offset, the stamp) from CARMEN logs,
Mines ``.dat`` files and ROS1 / ROS2 bags; ``LogOddsMap.integrate`` builds the occupancy map,
which exports as an int8 OccupancyGrid (-1/0/100) or a ``map_server`` YAML + PGM pair.

Bad input (broken lines, invalid scans, NaN or jumping poses, time going backwards) is dropped
with a ``BridgeWarning`` that says what was wrong; it never stops a running robot.
"""

from jaxplore.bridge.carmen import read_carmen
from jaxplore.bridge.logodds import LogOddsConfig, LogOddsMap
from jaxplore.bridge.logs import detect_format, read_log
from jaxplore.bridge.mapfile import atomic_write_bytes, save_map_server, save_png
from jaxplore.bridge.messages import BridgeWarning, LaserScan, Pose2D, ScanRecord
from jaxplore.bridge.mines import MinesRig, read_mines
from jaxplore.bridge.rosbag import read_rosbag

__all__ = [
    "BridgeWarning",
    "LaserScan",
    "LogOddsConfig",
    "LogOddsMap",
    "MinesRig",
    "Pose2D",
    "ScanRecord",
    "atomic_write_bytes",
    "detect_format",
    "read_carmen",
    "read_log",
    "read_mines",
    "read_rosbag",
    "save_map_server",
    "save_png",
]
