"""An optional ROS 2 node: ``/scan`` + ``/odom`` in, exploration goals out on ``/goal_pose``.

Run it on the robot (with a ROS 2 installation sourced, so ``rclpy`` imports)::

    python -m jaxplore.bridge.ros2_node --ros-args -p technique:=learned -p decide_period_s:=2.0

It maps with the numpy ``LogOddsMap`` from every scan and the latest odometry (no SLAM of its
own: pair it with a localiser by publishing corrected odometry, or remap ``/odom``), and every
``decide_period_s`` asks the ``Explorer`` for a goal, published as ``geometry_msgs/PoseStamped`` on
``/goal_pose`` (Nav2's default goal topic) and the candidates as ``geometry_msgs/PoseArray`` on
``/frontier_candidates``. Publishing ``std_msgs/String`` "failed" on ``/goal_status`` blacklists the
current goal.

Parameters: ``technique`` (default ``learned``, the shipped w-policy; ``learned_scorer``, the
candidate scorer; or a baseline name, ``jaxplore.study.baselines.TECHNIQUES``), ``policy_path`` (the policy
file for a learned technique; default: that technique's shipped file),
``map_resolution_m`` (0.05), ``decide_period_s`` (2.0), ``frame_id`` (``odom``), ``laser_x_m`` and
``laser_yaw_rad`` (the laser's mounting on the base, default 0).

``rclpy`` is imported only here, when the node is built: jaxplore installs and tests without ROS.
"""

from __future__ import annotations

import math
import sys

from jaxplore.bridge.explorer import Explorer, ExplorerConfig
from jaxplore.bridge.logodds import LogOddsMap
from jaxplore.bridge.messages import LaserScan, Pose2D


def require_rclpy():
    """Import ``rclpy`` or raise ``ImportError`` saying how to get it."""
    try:
        import rclpy  # noqa: F401
    except ImportError as err:
        raise ImportError(
            "the jaxplore ROS 2 node needs rclpy: source a ROS 2 "
            "installation (e.g. `source /opt/ros/jazzy/setup.bash`)"
        ) from err
    return rclpy


def scan_from_msg(msg) -> LaserScan:
    """A ``LaserScan`` from a ``sensor_msgs/msg/LaserScan`` (same field names)."""
    stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
    return LaserScan(
        angle_min=msg.angle_min,
        angle_max=msg.angle_max,
        angle_increment=msg.angle_increment,
        time_increment=msg.time_increment,
        scan_time=msg.scan_time,
        range_min=msg.range_min,
        range_max=msg.range_max,
        ranges=list(msg.ranges),
        intensities=list(msg.intensities),
        stamp=stamp,
        frame_id=msg.header.frame_id,
    )


def pose_from_odometry(msg) -> Pose2D:
    """The planar pose of a ``nav_msgs/msg/Odometry`` (yaw from the quaternion)."""
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    yaw = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
    return Pose2D(p.x, p.y, yaw)


def build_node():
    """The ``rclpy`` node (needs ROS 2)."""
    rclpy = require_rclpy()
    from geometry_msgs.msg import Pose, PoseArray, PoseStamped
    from nav_msgs.msg import Odometry
    from rclpy.node import Node
    from sensor_msgs.msg import LaserScan as LaserScanMsg
    from std_msgs.msg import String

    class ExplorerNode(Node):
        def __init__(self):
            super().__init__("jaxplore_explorer")
            technique = self.declare_parameter("technique", "learned").value
            policy = self.declare_parameter("policy_path", "").value or None
            resolution = self.declare_parameter("map_resolution_m", 0.05).value
            period = self.declare_parameter("decide_period_s", 2.0).value
            self.frame_id = self.declare_parameter("frame_id", "odom").value
            self.laser = Pose2D(
                self.declare_parameter("laser_x_m", 0.0).value,
                0.0,
                self.declare_parameter("laser_yaw_rad", 0.0).value,
            )
            self.mapper = LogOddsMap(resolution_m=resolution)
            self.explorer = Explorer(ExplorerConfig(technique=technique, policy_path=policy))
            self.pose = None
            self.goal = None
            self.create_subscription(LaserScanMsg, "/scan", self.on_scan, 10)
            self.create_subscription(Odometry, "/odom", self.on_odom, 20)
            self.create_subscription(String, "/goal_status", self.on_status, 10)
            self.goal_pub = self.create_publisher(PoseStamped, "/goal_pose", 10)
            self.cand_pub = self.create_publisher(PoseArray, "/frontier_candidates", 10)
            self.create_timer(period, self.decide)

        def on_odom(self, msg):
            self.pose = pose_from_odometry(msg)

        def on_scan(self, msg):
            if self.pose is not None:
                self.mapper.integrate(scan_from_msg(msg), self.pose, self.laser)

        def on_status(self, msg):
            if msg.data.strip().lower() == "failed" and self.goal is not None:
                self.explorer.report_failure(self.goal)

        def decide(self):
            if self.pose is None or self.mapper.shape[0] == 0:
                return
            grid, res, origin = self.mapper.to_occupancy_grid()
            decision = self.explorer.decide(grid, res, origin, self.pose)
            stamp = self.get_clock().now().to_msg()
            cands = PoseArray()
            cands.header.frame_id, cands.header.stamp = self.frame_id, stamp
            for x, y in decision.candidates_xy:
                p = Pose()
                p.position.x, p.position.y, p.orientation.w = float(x), float(y), 1.0
                cands.poses.append(p)
            self.cand_pub.publish(cands)
            if decision.done:
                self.get_logger().info("exploration finished: no reachable frontier left")
                return
            self.goal = decision.goal
            msg = PoseStamped()
            msg.header.frame_id, msg.header.stamp = self.frame_id, stamp
            msg.pose.position.x, msg.pose.position.y = decision.goal.x, decision.goal.y
            msg.pose.orientation.z = math.sin(decision.goal.theta / 2.0)
            msg.pose.orientation.w = math.cos(decision.goal.theta / 2.0)
            self.goal_pub.publish(msg)
            self.get_logger().info(
                f"goal ({decision.goal.x:.2f}, {decision.goal.y:.2f}) by {decision.reason} "
                f"in {1000 * decision.decision_time_s:.0f} ms"
            )

    return rclpy, ExplorerNode


def main(argv=None) -> int:
    rclpy, node_cls = build_node()
    rclpy.init(args=argv if argv is not None else sys.argv)
    node = node_cls()
    try:
        rclpy.spin(node)
    finally:
        node.destroy_node()
        rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
