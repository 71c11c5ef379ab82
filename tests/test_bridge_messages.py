"""LaserScan (ROS fields, REP 117) and Pose2D of the robot bridge."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxplore.bridge import LaserScan, Pose2D, ScanRecord


def make_scan(ranges, angle_min=-1.0, increment=0.5, range_min=0.1, range_max=5.0, **kw):
    ranges = np.asarray(ranges, np.float32)
    return LaserScan(
        angle_min=angle_min,
        angle_max=angle_min + (len(ranges) - 1) * increment,
        angle_increment=increment,
        range_min=range_min,
        range_max=range_max,
        ranges=ranges,
        **kw,
    )


def test_rep117_classes_hand_worked():
    scan = make_scan([np.nan, -np.inf, 0.05, 0.1, 2.0, 5.0, 5.01, np.inf, -1.0])
    hit, no_return = scan.classify()
    assert hit.tolist() == [False, False, False, True, True, True, False, False, False]
    assert no_return.tolist() == [False, False, False, False, False, False, True, True, False]
    angles, ranges = scan.valid_returns()
    np.testing.assert_allclose(angles, [-1.0 + 0.5 * i for i in (3, 4, 5)])
    np.testing.assert_allclose(ranges, [0.1, 2.0, 5.0])
    np.testing.assert_allclose(scan.no_return_angles(), [-1.0 + 0.5 * 6, -1.0 + 0.5 * 7])


def test_beam_angles_follow_ros_definition():
    scan = make_scan(np.ones(681), angle_min=-2.0862, increment=0.0061359)
    angles = scan.beam_angles()
    assert angles.shape == (681,)
    assert angles[0] == pytest.approx(-2.0862)
    assert angles[-1] == pytest.approx(-2.0862 + 680 * 0.0061359)
    np.testing.assert_allclose(np.diff(angles), 0.0061359)


def test_valid_scan_passes_and_off_by_one_length_is_tolerated():
    scan = make_scan(np.ones(10))
    assert scan.validate() is scan
    # drivers that give angle_max one increment past the last beam
    scan.angle_max += scan.angle_increment
    scan.validate()


@pytest.mark.parametrize(
    "change, message",
    [
        (dict(ranges=np.zeros(0, np.float32)), "empty"),
        (dict(ranges=np.ones(25, np.float32)), "25 ranges"),
        (dict(angle_increment=0.0), "angle_increment must be > 0"),
        (dict(angle_increment=-0.5), "clockwise"),
        (dict(range_max=float("nan")), "range_max must be finite"),
        (dict(range_max=0.05), "must exceed range_min"),
        (dict(range_min=-1.0), "range_min must be >= 0"),
        (dict(angle_min=float("inf")), "angle_min must be finite"),
        (dict(stamp=float("nan")), "stamp must be finite"),
        (dict(intensities=np.ones(3, np.float32)), "intensities"),
        (dict(angle_max=-2.0), "below angle_min"),
    ],
)
def test_validate_names_the_problem(change, message):
    scan = make_scan(np.ones(10))
    for name, value in change.items():
        setattr(scan, name, value)
    with pytest.raises(ValueError, match=message):
        scan.validate()


def test_more_than_a_full_turn_is_rejected():
    scan = make_scan(np.ones(20), increment=1.0)
    with pytest.raises(ValueError, match="full turn"):
        scan.validate()


def _matrix(p: Pose2D) -> np.ndarray:
    c, s = math.cos(p.theta), math.sin(p.theta)
    return np.array([[c, -s, p.x], [s, c, p.y], [0, 0, 1]])


poses = st.builds(
    Pose2D,
    st.floats(-50, 50),
    st.floats(-50, 50),
    st.floats(-math.pi, math.pi - 1e-9),
)


@settings(max_examples=25, deadline=None)
@given(poses, poses)
def test_pose_compose_and_inverse_match_homogeneous_matrices(a, b):
    np.testing.assert_allclose(_matrix(a.compose(b)), _matrix(a) @ _matrix(b), atol=1e-9)
    np.testing.assert_allclose(_matrix(a.inverse()), np.linalg.inv(_matrix(a)), atol=1e-9)
    rel = b.relative_to(a)
    back = a.compose(rel)
    assert back.distance_to(b) < 1e-9
    assert abs(math.remainder(back.theta - b.theta, 2 * math.pi)) < 1e-9


def test_pose_coerce_and_record_sensor_pose():
    assert Pose2D.coerce((1, 2, 3)) == Pose2D(1.0, 2.0, 3.0)
    with pytest.raises(ValueError, match="pose must be"):
        Pose2D.coerce((1, 2))
    record = ScanRecord(make_scan([1.0]), Pose2D(1.0, 0.0, math.pi / 2), Pose2D(0.5, 0.0, 0.0))
    sensor = record.sensor_pose()
    assert (sensor.x, sensor.y) == pytest.approx((1.0, 0.5))
    assert ScanRecord(make_scan([1.0]), None).sensor_pose() is None
