"""Log readers of the robot bridge: CARMEN, Mines .dat, ROS1/ROS2 bags, and read_log dispatch."""

import gzip
import math
import warnings

import numpy as np
import pytest

from jaxplore.bridge import BridgeWarning, MinesRig, Pose2D, detect_format, read_log
from jaxplore.bridge.carmen import flaser_increment, read_carmen
from jaxplore.bridge.mines import read_mines
from jaxplore.bridge.rosbag import read_rosbag

# ----------------------------------------------------------------------------- real data


@pytest.mark.data
@pytest.mark.parametrize(
    "name, count, beams, has_pose",
    [
        ("mines-exp1.dat", 756, 682, True),
        ("ccny-hokuyo-demo.bag", 360, 681, False),
        ("intel-corrected.log.gz", 910, 180, True),
        ("aces-corrected.log.gz", 440, 180, True),
    ],
)
def test_every_shared_log_reads(data_dir, name, count, beams, has_pose):
    path = data_dir / "lidar" / name
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        records = list(read_log(path))
    assert len(records) == count
    for record in records:
        record.scan.validate()
        assert record.scan.num_beams == beams
        assert (record.pose is not None) == has_pose
        if has_pose:
            assert record.pose.is_finite()
    stamps = np.array([r.stamp for r in records])
    assert np.all(np.isfinite(stamps))
    messages = [str(w.message) for w in caught if issubclass(w.category, BridgeWarning)]
    if name.endswith(".bag"):
        # the CCNY bag's index is damaged; the reader must say so and read it anyway
        assert any("reading its records sequentially" in m for m in messages)
    else:
        assert messages == []


@pytest.mark.data
def test_real_log_conventions(data_dir):
    lidar = data_dir / "lidar"
    intel = next(iter(read_log(lidar / "intel-corrected.log.gz")))
    assert intel.scan.angle_min == pytest.approx(-math.pi / 2)
    assert intel.scan.angle_increment == pytest.approx(math.pi / 180)
    assert intel.scan.range_max == pytest.approx(81.83)  # the SICK's repeated no-return value
    assert (
        np.isinf(intel.scan.ranges).sum() > 0
        and np.nanmax(intel.scan.ranges[np.isfinite(intel.scan.ranges)]) < 80
    )
    aces = next(iter(read_log(lidar / "aces-corrected.log.gz")))
    assert aces.scan.range_max == pytest.approx(50.0)
    mines = next(iter(read_log(lidar / "mines-exp1.dat")))
    assert mines.scan.angle_min == pytest.approx(-math.radians(120))
    assert mines.scan.angle_max == pytest.approx(math.radians(120))
    assert mines.laser_offset == Pose2D(0.145, 0.0, 0.0)
    hit, no_return = mines.scan.classify()
    assert not no_return.any()  # zeros are invalid, not no-return (see mines.py)
    assert 100 < hit.sum() < 682
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BridgeWarning)
        ccny = next(iter(read_log(lidar / "ccny-hokuyo-demo.bag")))
    assert ccny.scan.range_max == pytest.approx(5.6) and ccny.scan.frame_id == "laser"


# ----------------------------------------------------------------------------- CARMEN

CARMEN_LOG = """\
# CARMEN Logfile
PARAM robot_frontlaser_offset 0.2 nohost 0
FLASER 4 1.0 2.5 81.83 3.0 1.0 2.0 0.5 1.1 2.1 0.6 10.0 host 10.0
ODOM 1.0 2.0 0.5 0 0 0 10.05 host 10.05
NEFF 30
FLASER 4 81.83 2.0 81.83 nan 1.5 2.0 0.5 1.5 2.0 0.5 10.5 host 10.5
"""


def flaser_lines(path):
    return list(read_carmen(path))


def test_carmen_flaser_hand_worked(tmp_path):
    path = tmp_path / "a.log"
    path.write_text(CARMEN_LOG)
    first, second = flaser_lines(path)
    scan = first.scan
    assert scan.num_beams == 4 and scan.validate() is scan
    assert scan.angle_min == pytest.approx(-math.pi / 2)
    assert scan.angle_increment == pytest.approx(math.pi / 180)
    assert scan.range_max == pytest.approx(81.83)  # repeated maximum -> sentinel
    np.testing.assert_array_equal(scan.ranges, np.array([1.0, 2.5, np.inf, 3.0], np.float32))
    assert np.isnan(second.scan.ranges[3])  # NaN stays an invalid reading (REP 117)
    # the line's pose is the laser's; the record's is the robot base, 0.2 m behind it
    assert first.laser_offset == Pose2D(0.2, 0.0, 0.0)
    assert first.pose.x == pytest.approx(1.0 - 0.2 * math.cos(0.5))
    assert first.pose.y == pytest.approx(2.0 - 0.2 * math.sin(0.5))
    assert first.sensor_pose().distance_to(Pose2D(1.0, 2.0, 0.5)) < 1e-12
    assert first.odom == Pose2D(1.1, 2.1, 0.6)
    assert first.stamp == 10.0 and second.stamp == 10.5


def test_carmen_param_max_range_and_gzip(tmp_path):
    text = "PARAM robot_front_laser_max 2.0 nohost 0\n" + CARMEN_LOG
    plain = tmp_path / "b.log"
    plain.write_text(text)
    packed = tmp_path / "b.clf.gz"
    packed.write_bytes(gzip.compress(text.encode()))
    a, b = flaser_lines(plain), flaser_lines(packed)
    assert [r.stamp for r in a] == [r.stamp for r in b]
    np.testing.assert_array_equal(a[0].scan.ranges, b[0].scan.ranges)
    assert a[0].scan.range_max == 2.0
    np.testing.assert_array_equal(a[0].scan.ranges, np.array([1.0, np.inf, np.inf, np.inf], np.float32))


def test_flaser_increment_convention():
    assert flaser_increment(180) == pytest.approx(math.pi / 180)
    assert flaser_increment(181) == pytest.approx(math.pi / 180)
    assert flaser_increment(361) == pytest.approx(math.pi / 360)
    assert flaser_increment(721) == pytest.approx(math.pi / 720)


def test_robotlaser1_and_rawlaser1(tmp_path):
    # start -1.0 rad, fov 2.0, 0.5 rad resolution, max range 4.0; laser 0.3 m ahead of the robot
    robot = (
        "ROBOTLASER1 0 -1.0 2.0 0.5 4.0 0.01 0 5 1.0 4.0 2.0 nan 0.5 0 "
        "1.3 2.0 0.0 1.0 2.0 0.0 0 0 0 0 0 7.0 host 7.0\n"
    )
    raw = "RAWLASER1 0 -1.0 2.0 0.5 4.0 0.01 0 5 1.0 4.5 2.0 3.0 0.5 0 8.0 host 8.0\n"
    odom = "ODOM 5.0 6.0 1.0 0 0 0 7.5 host 7.5\n"
    path = tmp_path / "c.log"
    path.write_text(raw + robot + odom + raw)
    first_raw, rl, later_raw = read_carmen(path)
    assert first_raw.pose is None  # no ODOM yet
    assert later_raw.pose == Pose2D(5.0, 6.0, 1.0)
    scan = rl.scan.validate()
    np.testing.assert_allclose(scan.beam_angles(), [-1.0, -0.5, 0.0, 0.5, 1.0])
    assert scan.range_max == 4.0 and np.isinf(scan.ranges[1])
    assert rl.pose == Pose2D(1.0, 2.0, 0.0)
    assert rl.laser_offset.x == pytest.approx(0.3) and rl.laser_offset.y == pytest.approx(0.0)
    assert rl.stamp == 7.0


def test_carmen_garbled_lines_are_skipped_with_line_numbers(tmp_path):
    lines = CARMEN_LOG.splitlines()
    lines.insert(3, "FLASER 4 1.0 2.0")  # line 4: truncated
    lines.insert(4, "FLASER 4 1.0 2.0 3.0 abc 1 2 0.5 1 2 0.5 11 host 11")  # line 5: not a number
    lines.insert(5, "FLASER 4 1.0 2.0 3.0 4.0 inf 2 0.5 1 2 0.5 12 host 12")  # line 6: pose not finite
    lines.insert(6, "FL@SER 7 7 7")  # line 7: unknown type
    lines.insert(7, "FLASER -3 1 2 3")  # line 8: nonsense count
    path = tmp_path / "bad.log"
    path.write_text("\n".join(lines) + "\n")
    with pytest.warns(BridgeWarning) as caught:
        records = list(read_carmen(path))
    assert len(records) == 2
    text = "\n".join(str(w.message) for w in caught)
    assert "bad.log:4" in text and "truncated" in text
    assert "bad.log:5" in text and "abc" in text
    assert "bad.log:6" in text and "not finite" in text
    assert "bad.log:7" in text and "unknown message type" in text
    assert "bad.log:8" in text


def test_truncated_gzip_keeps_what_was_read(tmp_path):
    body = "".join(f"FLASER 3 1.0 2.0 3.0 {i} 0 0 {i} 0 0 {i}.0 host {i}.0\n" for i in range(2000)).encode()
    packed = gzip.compress(body)
    path = tmp_path / "cut.log.gz"
    path.write_bytes(packed[: len(packed) // 2])
    with pytest.warns(BridgeWarning, match="truncated"):
        records = list(read_log(path))
    assert 0 < len(records) < 2000
    assert [r.stamp for r in records] == [float(i) for i in range(len(records))]


# ----------------------------------------------------------------------------- Mines


def mines_line(t_us, left, right, ranges_mm):
    tokens = [t_us, 0, left, right] + [0] * 20 + list(ranges_mm) + [0]
    return " ".join(str(int(v)) for v in tokens)


def test_mines_odometry_hand_worked(tmp_path):
    ranges = np.full(682, 1000)
    ranges[:10] = 0  # no return / error -> invalid
    ranges[10] = 5  # an error code, below range_min
    rows = [
        mines_line(1_000_000, 100, 200, ranges),
        mines_line(1_100_000, 1100, 1200, ranges),  # both wheels +1000 ticks: straight
        mines_line(1_200_000, 600, 1700, ranges),  # -500 / +500: turn in place
    ]
    path = tmp_path / "m.dat"
    path.write_text("\n".join(rows) + "\n")
    rig = MinesRig()
    a, b, c = read_mines(path, rig)
    per_tick = 2 * math.pi * 0.077 / 2000
    assert a.pose == Pose2D(0.0, 0.0, 0.0)
    assert b.pose.x == pytest.approx(1000 * per_tick) and b.pose.y == pytest.approx(0.0)
    assert c.pose.x == pytest.approx(1000 * per_tick)
    assert c.pose.theta == pytest.approx(1000 * per_tick / (2 * 0.165))
    assert b.stamp == pytest.approx(1.1)
    hit, no_return = a.scan.classify()
    assert not hit[:11].any() and hit[11:].all() and not no_return.any()
    assert a.scan.ranges[11] == pytest.approx(1.0)
    assert a.scan.validate().num_beams == 682
    # README scale (2000 ticks = half a turn) on request
    _, b2, _ = read_mines(path, MinesRig(ticks_per_revolution=4000))
    assert b2.pose.x == pytest.approx(500 * per_tick)


def test_mines_garbled_lines(tmp_path):
    ranges = np.full(682, 1500)
    rows = [
        mines_line(1_000_000, 0, 0, ranges),
        "123 4 5",  # truncated
        mines_line(1_100_000, 50, 50, ranges).replace(" 1500 ", " 15x0 ", 1),  # not a number
        mines_line(1_200_000, 90_000, 90_000, ranges),  # 10 m in 0.1 s: garbled ticks
        mines_line(1_300_000, 100, 100, ranges),
    ]
    path = tmp_path / "g.dat"
    path.write_text("\n".join(rows) + "\n")
    with pytest.warns(BridgeWarning) as caught:
        records = list(read_log(path))
    assert [r.stamp for r in records] == pytest.approx([1.0, 1.3])
    text = "\n".join(str(w.message) for w in caught)
    assert "g.dat:2" in text and "g.dat:3" in text and "g.dat:4" in text and "wheel travel" in text
    assert records[1].pose.x == pytest.approx(100 * 2 * math.pi * 0.077 / 2000)


# ----------------------------------------------------------------------------- ROS bags


def _typestore(ros1: bool):
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.LATEST)
    if "tf2_msgs/msg/TFMessage" not in store.types:
        store.register(
            get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage")
        )
    return store


def _header(store, t, frame, ros1):
    Time = store.types["builtin_interfaces/msg/Time"]
    Header = store.types["std_msgs/msg/Header"]
    stamp = Time(sec=int(t), nanosec=int(round((t - int(t)) * 1e9)))
    return Header(seq=0, stamp=stamp, frame_id=frame) if ros1 else Header(stamp=stamp, frame_id=frame)


def _scan_msg(store, t, ros1, n=5):
    LaserScan = store.types["sensor_msgs/msg/LaserScan"]
    return LaserScan(
        header=_header(store, t, "laser", ros1),
        angle_min=-1.0,
        angle_max=1.0,
        angle_increment=0.5,
        time_increment=0.0,
        scan_time=0.1,
        range_min=0.1,
        range_max=4.0,
        ranges=np.array([1.0, 2.0, np.inf, 0.0, 3.0], np.float32)[:n],
        intensities=np.zeros(0, np.float32),
    )


def _quat(store, yaw):
    Q = store.types["geometry_msgs/msg/Quaternion"]
    return Q(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def _odom_msg(store, t, x, yaw, ros1):
    T = store.types
    pose = T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=x, y=0.0, z=0.0), orientation=_quat(store, yaw)
    )
    twist = T["geometry_msgs/msg/Twist"](
        linear=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
        angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
    )
    return T["nav_msgs/msg/Odometry"](
        header=_header(store, t, "odom", ros1),
        child_frame_id="base_link",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)),
    )


def _tf_msg(store, t, parent, child, x, yaw, ros1):
    T = store.types
    transform = T["geometry_msgs/msg/Transform"](
        translation=T["geometry_msgs/msg/Vector3"](x=x, y=0.0, z=0.0), rotation=_quat(store, yaw)
    )
    stamped = T["geometry_msgs/msg/TransformStamped"](
        header=_header(store, t, parent, ros1), child_frame_id=child, transform=transform
    )
    return T["tf2_msgs/msg/TFMessage"](transforms=[stamped])


def write_bag(path, events, ros1=True):
    """events: (topic, msgtype, t, message); written in time order."""
    store = _typestore(ros1)
    if ros1:
        from rosbags.rosbag1 import Writer

        writer = Writer(path)
    else:
        from rosbags.rosbag2 import Writer

        writer = Writer(path, version=8)
    serialize = store.serialize_ros1 if ros1 else store.serialize_cdr
    with writer:
        connections = {}
        for topic, msgtype, t, message in sorted(events, key=lambda e: e[2]):
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, msgtype, typestore=store)
            writer.write(connections[topic], int(t * 1e9), serialize(message, msgtype))
    return path


def odom_bag_events(ros1):
    store = _typestore(ros1)
    events = [
        (
            "/tf_static",
            "tf2_msgs/msg/TFMessage",
            0.5,
            _tf_msg(store, 0.5, "base_link", "laser", 0.1, 0.0, ros1),
        )
    ]
    for i in range(6):  # robot moving at x = t, yaw = t / 10
        t = 0.95 + 0.1 * i
        events.append(("/odom", "nav_msgs/msg/Odometry", t, _odom_msg(store, t, t, t / 10, ros1)))
    for t in (1.0, 1.2, 1.4):
        events.append(("/scan", "sensor_msgs/msg/LaserScan", t, _scan_msg(store, t, ros1)))
    return events


def test_ros1_bag_with_odometry_and_static_tf(tmp_path):
    path = write_bag(tmp_path / "odom.bag", odom_bag_events(True))
    assert detect_format(path) == "rosbag"
    records = list(read_log(path))
    assert [r.stamp for r in records] == pytest.approx([1.0, 1.2, 1.4])
    for r in records:
        # interpolated between odometry samples 0.05 s either side
        assert r.pose.x == pytest.approx(r.stamp, abs=1e-6)
        assert r.pose.theta == pytest.approx(r.stamp / 10, abs=1e-6)
        assert r.laser_offset.x == pytest.approx(0.1)
        hit, no_return = r.scan.validate().classify()
        assert hit.tolist() == [True, True, False, False, True] and no_return.tolist() == [
            False,
            False,
            True,
            False,
            False,
        ]


def test_ros2_bag_with_tf_poses(tmp_path):
    store = _typestore(False)
    events = [
        (
            "/tf_static",
            "tf2_msgs/msg/TFMessage",
            0.1,
            _tf_msg(store, 0.1, "base_link", "laser", 0.2, math.pi, False),
        )
    ]
    for i in range(8):
        t = 0.9 + 0.1 * i
        events.append(
            ("/tf", "tf2_msgs/msg/TFMessage", t, _tf_msg(store, t, "odom", "base_link", 2 * t, 0.0, False))
        )
    for t in (1.05, 1.25):
        events.append(("/scan", "sensor_msgs/msg/LaserScan", t, _scan_msg(store, t, False)))
    path = write_bag(tmp_path / "ros2bag", events, ros1=False)
    records = list(read_log(path))
    assert len(records) == 2
    storage = next(path.glob("*.db3"))  # the storage file inside the bag folder reads the same
    assert [r.stamp for r in read_log(storage)] == [r.stamp for r in records]
    for r in records:
        assert r.pose.x == pytest.approx(2 * r.stamp, abs=1e-6)
        assert r.laser_offset.x == pytest.approx(0.2) and abs(r.laser_offset.theta) == pytest.approx(math.pi)


def test_scans_only_bag_has_no_poses(tmp_path):
    store = _typestore(True)
    events = [
        ("/scan", "sensor_msgs/msg/LaserScan", 1 + 0.1 * i, _scan_msg(store, 1 + 0.1 * i, True))
        for i in range(4)
    ]
    records = list(read_rosbag(write_bag(tmp_path / "scans.bag", events)))
    assert len(records) == 4 and all(r.pose is None for r in records)


def test_damaged_ros1_bag_falls_back_to_sequential_reading(tmp_path):
    path = write_bag(tmp_path / "good.bag", odom_bag_events(True))
    data = path.read_bytes()
    # cut into the index records after the (only) chunk: rosbags cannot open it any more
    cut = tmp_path / "noindex.bag"
    cut.write_bytes(data[: data.rfind(b"op=\x04") - 40])
    with pytest.warns(BridgeWarning) as caught:
        records = list(read_log(cut))
    text = " ".join(str(w.message) for w in caught)
    assert "reading its records sequentially" in text and "stopped reading at a damaged record" in text
    reference = list(read_log(path))
    assert len(records) == len(reference) == 3
    for a, b in zip(records, reference):
        assert a.stamp == b.stamp and a.pose == b.pose and a.laser_offset == b.laser_offset
        np.testing.assert_array_equal(a.scan.ranges, b.scan.ranges)
    # cut inside the chunk: nothing complete to read, but no crash either
    inside = tmp_path / "cut_chunk.bag"
    inside.write_bytes(data[: data.find(b"op=\x05") + 2000])
    with pytest.warns(BridgeWarning) as caught:
        assert list(read_log(inside)) == []
    assert any("damaged record" in str(w.message) for w in caught)


def test_detect_format_errors(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        detect_format(tmp_path / "missing.log")
    junk = tmp_path / "junk.txt"
    junk.write_text("hello world\n")
    with pytest.raises(ValueError, match="not a recognised log"):
        read_log(junk)
    with pytest.raises(ValueError, match="folder without metadata.yaml"):
        detect_format(tmp_path)
