"""ROS1 / ROS2 bag reader: ``sensor_msgs/LaserScan`` with poses from ``nav_msgs/Odometry`` or tf.

Messages are read and deserialised by the ``rosbags`` package (pure Python, no ROS needed).

Poses: the robot base pose at each scan's header stamp, linearly interpolated (shortest arc for
the heading) between the two pose samples around it, from the first ``nav_msgs/Odometry`` topic
(or ``odom_topic``), else from ``/tf`` transforms ``odom_frame -> base_frame``. A scan is held
back until a pose sample at or after its stamp arrives (or ``max_wait_s`` of bag time passes),
so the reader still streams. Scans further than ``pose_tolerance_s`` from any pose sample, and
every scan of a bag without a pose source, get ``pose=None``.

``laser_offset``: the chain of static (or latest) tf transforms from the base frame to the scan's
``frame_id``; the identity when the bag has none.

Damaged ROS1 bags: when ``rosbags`` cannot open a bag (a broken index, e.g. the CCNY demo bag whose
first index record states a wrong length, or a bag cut short while recording), the reader warns
and walks the file's records sequentially instead, reading every complete chunk.
"""

from __future__ import annotations

import bisect
import bz2
import math
import struct
import warnings
from collections import deque
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from jaxplore.bridge.messages import BridgeWarning, LaserScan, Pose2D, ScanRecord

LASERSCAN = "sensor_msgs/msg/LaserScan"
ODOMETRY = "nav_msgs/msg/Odometry"
TFMESSAGE = "tf2_msgs/msg/TFMessage"
ROS1_MAGIC = b"#ROSBAG V2.0\n"


def _normalize_type(msgtype: str) -> str:
    """``sensor_msgs/LaserScan`` (ROS1) -> ``sensor_msgs/msg/LaserScan`` (rosbags' names)."""
    parts = msgtype.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else msgtype


def _frame(name: str) -> str:
    return name.lstrip("/")


def _stamp(header) -> float:
    return float(header.stamp.sec) + 1e-9 * float(header.stamp.nanosec)


def _yaw(q) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def _transform_pose(t) -> Pose2D:
    return Pose2D(float(t.translation.x), float(t.translation.y), _yaw(t.rotation))


# --------------------------------------------------------------------------- raw message sources


def _rosbags_messages(path: Path) -> Iterator[tuple[str, str, int, object]]:
    """``(topic, msgtype, bag_time_ns, message)`` through ``rosbags.highlevel.AnyReader``."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    wanted = (LASERSCAN, ODOMETRY, TFMESSAGE)
    # bags without embedded definitions (older rosbag2) use the newest ROS 2 LTS types
    default = get_typestore(getattr(Stores, "LATEST", None) or Stores.ROS2_HUMBLE)
    with AnyReader([path], default_typestore=default) as reader:
        connections = [c for c in reader.connections if c.msgtype in wanted]
        for index, (connection, time_ns, raw) in enumerate(reader.messages(connections=connections)):
            try:
                message = reader.deserialize(raw, connection.msgtype)
            except Exception as err:  # one corrupt message must not end the log
                warnings.warn(
                    f"{path.name}: message {index} on {connection.topic} undecodable ({err}); skipped",
                    BridgeWarning,
                    stacklevel=3,
                )
                continue
            yield connection.topic, connection.msgtype, time_ns, message


class _BagFormatError(ValueError):
    pass


def _fields(buffer: bytes) -> dict[str, bytes]:
    out, i = {}, 0
    while i < len(buffer):
        if i + 4 > len(buffer):
            raise _BagFormatError("record header field cut short")
        (size,) = struct.unpack_from("<I", buffer, i)
        item = buffer[i + 4 : i + 4 + size]
        if len(item) != size or b"=" not in item:
            raise _BagFormatError("malformed record header field")
        name, value = item.split(b"=", 1)
        out[name.decode("ascii", "replace")] = value
        i += 4 + size
    return out


def _records(buffer, start: int, end: int, name: str) -> Iterator[tuple[dict, int, int]]:
    """``(header, data_start, data_len)`` of the records in ``buffer[start:end]``.

    Index-data records are stepped over by the length their own header implies (12 bytes an entry
    in version 1), not the stated data length, which is the field a damaged index gets wrong.
    """
    pos = start
    while pos < end:
        if pos + 4 > end:
            raise _BagFormatError(f"record at byte {pos} cut short")
        (header_len,) = struct.unpack_from("<I", buffer, pos)
        if pos + 8 + header_len > end:
            raise _BagFormatError(f"record header at byte {pos} runs past the end")
        header = _fields(bytes(buffer[pos + 4 : pos + 4 + header_len]))
        data_start = pos + 8 + header_len
        (data_len,) = struct.unpack_from("<I", buffer, pos + 4 + header_len)
        op = header.get("op", b"\xff")[:1]
        if op == b"\x04" and "count" in header:
            implied = 12 * struct.unpack("<I", header["count"][:4])[0]
            if implied != data_len:
                data_len = implied
        if data_start + data_len > end:
            raise _BagFormatError(f"record at byte {pos} runs past the end ({name} truncated?)")
        yield header, data_start, data_len
        pos = data_start + data_len


def _decompress(compression: bytes, data: bytes) -> bytes:
    if compression == b"none":
        return data
    if compression == b"bz2":
        return bz2.decompress(data)
    if compression == b"lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    raise _BagFormatError(f"unsupported chunk compression {compression!r}")


def _sequential_ros1_messages(path: Path) -> Iterator[tuple[str, str, int, object]]:
    """ROS1 messages read record by record, without the bag's index (for damaged bags)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    typestore = get_typestore(Stores.ROS1_NOETIC)
    data = memoryview(path.read_bytes())
    if bytes(data[: len(ROS1_MAGIC)]) != ROS1_MAGIC:
        raise ValueError(f"{path}: not a ROS1 v2.0 bag")
    connections: dict[int, tuple[str, str]] = {}

    def add_connection(header: dict, body: bytes) -> None:
        conn = struct.unpack("<I", header["conn"][:4])[0]
        fields = _fields(body)
        msgtype = _normalize_type(fields.get("type", b"").decode())
        if msgtype in (LASERSCAN, ODOMETRY, TFMESSAGE) and conn not in connections:
            definition = fields.get("message_definition", b"").decode("utf-8", "replace")
            if definition:
                try:
                    typestore.register(get_types_from_msg(definition, msgtype))
                except Exception:  # a standard type already registered, or an odd definition
                    pass
            connections[conn] = (header["topic"].decode("utf-8", "replace"), msgtype)

    index = 0
    try:
        for header, start, length in _records(data, len(ROS1_MAGIC), len(data), path.name):
            op = header.get("op", b"")[:1]
            if op == b"\x07":
                add_connection(header, bytes(data[start : start + length]))
            elif op == b"\x05":
                chunk = _decompress(header.get("compression", b"none"), bytes(data[start : start + length]))
                for inner, s, n in _records(chunk, 0, len(chunk), path.name):
                    inner_op = inner.get("op", b"")[:1]
                    if inner_op == b"\x07":
                        add_connection(inner, chunk[s : s + n])
                    elif inner_op == b"\x02":
                        conn = struct.unpack("<I", inner["conn"][:4])[0]
                        if conn not in connections:
                            continue
                        sec, nsec = struct.unpack("<II", inner["time"][:8])
                        topic, msgtype = connections[conn]
                        index += 1
                        try:
                            message = typestore.deserialize_ros1(chunk[s : s + n], msgtype)
                        except Exception as err:
                            warnings.warn(
                                f"{path.name}: message {index} on {topic} undecodable ({err}); skipped",
                                BridgeWarning,
                                stacklevel=3,
                            )
                            continue
                        yield topic, msgtype, sec * 10**9 + nsec, message
    except (_BagFormatError, struct.error, KeyError, OSError, ValueError) as err:
        warnings.warn(
            f"{path.name}: stopped reading at a damaged record ({err})", BridgeWarning, stacklevel=3
        )


def _ros1_messages(path: Path) -> Iterator[tuple[str, str, int, object]]:
    try:
        from rosbags.highlevel import AnyReader

        with AnyReader([path]):
            pass
    except Exception as err:  # rosbags raises assorted errors (even AssertionError) on damaged bags
        warnings.warn(
            f"{path.name}: rosbags cannot open it ({type(err).__name__}: {err or 'no detail'}); "
            "reading its records sequentially instead",
            BridgeWarning,
            stacklevel=3,
        )
        yield from _sequential_ros1_messages(path)
        return
    yield from _rosbags_messages(path)


# --------------------------------------------------------------------------- poses


class _PoseTrack:
    """Time-ordered pose samples with interpolation."""

    def __init__(self, max_samples: int = 100_000):
        self.times: list[float] = []
        self.poses: list[Pose2D] = []
        self.max_samples = max_samples

    def add(self, t: float, pose: Pose2D) -> None:
        if not (math.isfinite(t) and pose.is_finite()):
            return
        if self.times and t < self.times[-1]:
            return  # out-of-order sample; interpolation needs monotone time
        self.times.append(t)
        self.poses.append(pose)
        if len(self.times) > self.max_samples:
            del self.times[: self.max_samples // 2]
            del self.poses[: self.max_samples // 2]

    @property
    def last_time(self) -> float:
        return self.times[-1] if self.times else -math.inf

    def at(self, t: float, tolerance: float) -> Pose2D | None:
        if not self.times:
            return None
        i = bisect.bisect_left(self.times, t)
        if i < len(self.times) and self.times[i] == t:
            return self.poses[i]
        if i == 0 or i == len(self.times):
            j = 0 if i == 0 else len(self.times) - 1
            return self.poses[j] if abs(self.times[j] - t) <= tolerance else None
        t0, t1 = self.times[i - 1], self.times[i]
        p0, p1 = self.poses[i - 1], self.poses[i]
        if t1 - t0 > 2.0 * tolerance:
            nearest = i - 1 if t - t0 <= t1 - t else i
            return self.poses[nearest] if abs(self.times[nearest] - t) <= tolerance else None
        a = (t - t0) / (t1 - t0)
        dtheta = math.remainder(p1.theta - p0.theta, 2.0 * math.pi)
        return Pose2D(
            p0.x + a * (p1.x - p0.x),
            p0.y + a * (p1.y - p0.y),
            math.remainder(p0.theta + a * dtheta, 2.0 * math.pi),
        )


def _laser_scan(message) -> LaserScan:
    return LaserScan(
        angle_min=float(message.angle_min),
        angle_max=float(message.angle_max),
        angle_increment=float(message.angle_increment),
        time_increment=float(message.time_increment),
        scan_time=float(message.scan_time),
        range_min=float(message.range_min),
        range_max=float(message.range_max),
        ranges=np.asarray(message.ranges, dtype=np.float32),
        intensities=np.asarray(message.intensities, dtype=np.float32),
        stamp=_stamp(message.header),
        frame_id=_frame(message.header.frame_id),
    )


def _chain(transforms: dict[str, tuple[str, Pose2D]], base: str | None, frame: str) -> Pose2D | None:
    """Pose of ``frame`` in ``base`` through the child -> (parent, pose) table, or None."""
    pose, current = Pose2D(), frame
    for _ in range(32):
        if current == base:
            return pose
        if current not in transforms:
            return None
        parent, link = transforms[current]
        pose = link.compose(pose)
        current = parent
    return None


class _BagPoses:
    """The pose side of a bag: the robot's pose track (from Odometry or tf, whichever gives the
    first usable sample), the tf links between frames, and the ``ScanRecord`` of a scan."""

    def __init__(self, name: str, odom_topic, odom_frame: str, base_frame, pose_tolerance_s: float):
        self.name, self.odom_topic, self.odom_frame, self.base_frame = (
            name,
            odom_topic,
            odom_frame,
            base_frame,
        )
        self.pose_tolerance_s = pose_tolerance_s
        self.track = _PoseTrack()
        self.links: dict[str, tuple[str, Pose2D]] = {}
        self.source: str | None = None  # "odom" or "tf", fixed by the first usable sample
        self.warned_offset = False

    def add_odometry(self, topic: str, message) -> None:
        """A ``nav_msgs/Odometry`` sample, unless poses come from tf or another odometry topic."""
        if self.source not in (None, "odom") or self.odom_topic not in (None, topic):
            return
        self.odom_topic, self.source = topic, "odom"
        if self.base_frame is None:
            self.base_frame = _frame(message.child_frame_id) or "base_link"
        p = message.pose.pose
        self.track.add(
            _stamp(message.header), Pose2D(float(p.position.x), float(p.position.y), _yaw(p.orientation))
        )

    def add_tf(self, message) -> None:
        """A ``tf2_msgs/TFMessage``: ``odom_frame -> base`` transforms are poses, the others links."""
        for t in message.transforms:
            parent, child = _frame(t.header.frame_id), _frame(t.child_frame_id)
            if parent == self.odom_frame and self.source in (None, "tf") and self.base_frame in (None, child):
                self.source, self.base_frame = "tf", child
                self.track.add(_stamp(t.header), _transform_pose(t.transform))
            elif parent != self.odom_frame:
                self.links[child] = (parent, _transform_pose(t.transform))

    def record(self, scan: LaserScan, source: str) -> ScanRecord:
        """``scan`` with the pose at its stamp and the laser's offset from the base."""
        base = self.base_frame
        pose = self.track.at(scan.stamp, self.pose_tolerance_s) if self.source else None
        offset = _chain(self.links, base, scan.frame_id) if base else None
        if offset is None:
            if pose is not None and base and scan.frame_id != base and not self.warned_offset:
                self.warned_offset = True
                warnings.warn(
                    f"{self.name}: no transform from {base!r} to {scan.frame_id!r}; "
                    "assuming the laser sits at the robot base",
                    BridgeWarning,
                    stacklevel=3,
                )
            offset = Pose2D()
        return ScanRecord(scan, pose, offset, scan.stamp, None, source)


def _open_bag(path: Path) -> tuple[Iterator[tuple[str, str, int, object]], str]:
    """``(messages, name)``: the message stream of a ROS1 bag file or a ROS2 bag folder (or a
    file inside one), and the bag's name."""
    if path.is_file() and path.suffix != ".bag" and (path.parent / "metadata.yaml").exists():
        path = path.parent
    if path.is_dir():
        return _rosbags_messages(path), path.name
    with open(path, "rb") as f:
        if f.read(len(ROS1_MAGIC)) != ROS1_MAGIC:
            raise ValueError(f"{path}: not a ROS1 v2.0 bag (no '#ROSBAG V2.0' header)")
    return _ros1_messages(path), path.name


def read_rosbag(
    path,
    *,
    scan_topic: str | None = None,
    odom_topic: str | None = None,
    odom_frame: str = "odom",
    base_frame: str | None = None,
    pose_tolerance_s: float = 0.2,
    max_wait_s: float = 1.0,
) -> Iterator[ScanRecord]:
    """Stream a ROS1 ``.bag`` file or a ROS2 bag folder as ``ScanRecord``s.

    Args:
        path: a ROS1 bag file, or a ROS2 bag directory (or a file inside it).
        scan_topic: LaserScan topic to read; default every LaserScan topic.
        odom_topic: Odometry topic for poses; default the first one in the bag.
        odom_frame: fixed frame of tf-based poses.
        base_frame: robot base frame; default the Odometry's ``child_frame_id`` or the child of
            the first ``odom_frame`` transform in ``/tf``.
        pose_tolerance_s: furthest a pose sample may be from a scan's stamp to be used.
        max_wait_s: bag time a scan waits for a later pose sample before it is resolved.
    """
    messages, name = _open_bag(Path(path))
    poses = _BagPoses(name, odom_topic, odom_frame, base_frame, pose_tolerance_s)
    pending: deque[tuple[LaserScan, str]] = deque()
    count = 0
    for topic, msgtype, time_ns, message in messages:
        bag_time = time_ns * 1e-9
        if msgtype == LASERSCAN and (scan_topic is None or topic == scan_topic):
            count += 1
            scan = _laser_scan(message)
            if scan.stamp == 0.0:
                scan.stamp = bag_time
            pending.append((scan, f"{name}:{topic}#{count}"))
        elif msgtype == ODOMETRY:
            poses.add_odometry(topic, message)
        elif msgtype == TFMESSAGE:
            poses.add_tf(message)
        # A scan waits for a pose sample at or after its stamp, or max_wait_s of bag time.
        while pending and (
            pending[0][0].stamp <= poses.track.last_time or bag_time - pending[0][0].stamp > max_wait_s
        ):
            yield poses.record(*pending.popleft())
    while pending:
        yield poses.record(*pending.popleft())
