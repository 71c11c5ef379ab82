"""The simulated laser, against a fine numpy ray march, an exact numpy grid traversal, and hand-built maps."""

from __future__ import annotations

import math

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import reference_rays
from jaxplore import SensorConfig
from jaxplore.sim import lidar

RES = 0.1
HOKUYO = SensorConfig.hokuyo_urg04lx(decimation=4)  # 171 beams, 240 degrees, 5.6 m
SHORT = SensorConfig.hokuyo_urg04lx(decimation=4, range_max_m=3.0)
RING = SensorConfig.lidar_360(n_beams=360, range_max_m=3.0)


# ---------------------------------------------------------------- references (plain numpy)


def random_box_map(rng, n=64, boxes=12, discs=6):
    """bool[n, n]: outer walls, random boxes and discs (like the simulator's worlds)."""
    occ = np.zeros((n, n), bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    for _ in range(boxes):
        r, c = rng.integers(0, n - 4, 2)
        h, w = rng.integers(1, 8, 2)
        occ[r : r + h, c : c + w] = True
    yy, xx = np.mgrid[:n, :n] + 0.5
    for _ in range(discs):
        cy, cx = rng.uniform(0, n, 2)
        occ |= (yy - cy) ** 2 + (xx - cx) ** 2 < rng.uniform(0.5, 4.0) ** 2
    return occ


def random_free_pose(rng, occ, res=RES):
    return reference_rays.random_free_pose(rng, occ, res)


def origin_and_angles(pose, sensor, res=RES):
    """Sensor origin in cells (float64, with the simulator's
    2 mm nudge off cell boundaries) and beam angles."""
    o = reference_rays.sensor_origin_cells(pose, sensor, res)
    return o, float(pose[2]) + sensor.beam_angles().astype(np.float64)


def fine_march(occ, pose, sensor, res=RES, step_fraction=1 / 20):
    """Ranges (m) by sampling every beam at res/20: the first sample inside an occupied cell."""
    o, ang = origin_and_angles(pose, sensor, res)
    t = np.arange(1, int(sensor.range_max_m / res / step_fraction) + 1) * step_fraction  # cells
    x = o[0] + np.cos(ang)[:, None] * t
    y = o[1] + np.sin(ang)[:, None] * t
    col, row = np.floor(x).astype(int), np.floor(y).astype(int)
    inside = (row >= 0) & (row < occ.shape[0]) & (col >= 0) & (col < occ.shape[1])
    hit = np.zeros(inside.shape, bool)
    hit[inside] = occ[row[inside], col[inside]]
    first = np.where(hit.any(axis=1), t[hit.argmax(axis=1)], np.inf)
    if occ[int(o[1]), int(o[0])]:
        first[:] = 0.0
    return first * res


def exact_traversal(occ, pose, sensor, res=RES):
    """Ranges (m) by an Amanatides-Woo grid walk per beam in float64 (a Python loop).

    Also returns, per beam, the smallest distance (cells) between a crossing before the hit and a
    grid corner, to tell beams whose answer depends on rounding.
    """
    o, ang = origin_and_angles(pose, sensor, res)
    reach = sensor.range_max_m / res
    h, w = occ.shape
    ranges = np.full(len(ang), np.inf)
    corner = np.full(len(ang), np.inf)
    for i, a in enumerate(ang):
        d = np.array([math.cos(a), math.sin(a)])
        cell = np.floor(o).astype(int)
        if occ[cell[1], cell[0]]:
            ranges[i] = 0.0
            continue
        step = np.where(d >= 0, 1, -1)
        nxt = np.where(d >= 0, cell + 1, cell).astype(float)
        with np.errstate(divide="ignore"):
            t_max = np.where(d != 0, (nxt - o) / d, np.inf)
            t_delta = np.where(d != 0, 1 / np.abs(d), np.inf)
        while True:
            axis = int(np.argmin(t_max))
            t = t_max[axis]
            if t > reach:
                break
            p = o + t * d
            corner[i] = min(corner[i], abs(p[1 - axis] - round(p[1 - axis])))
            cell[axis] += step[axis]
            t_max[axis] += t_delta[axis]
            if not (0 <= cell[0] < w and 0 <= cell[1] < h):
                break  # outside is empty space, and a ray that leaves a rectangle never returns
            if occ[cell[1], cell[0]]:
                ranges[i] = t
                break
    return ranges * res, corner


# ---------------------------------------------------------------- shared compiled functions


@pytest.fixture(scope="module")
def true_fn():
    return jax.jit(lidar.true_ranges, static_argnames=("sensor", "resolution"))


def test_within_one_cell_of_a_fine_ray_march_on_random_maps(true_fn):
    rng = np.random.default_rng(0)
    close = total = 0
    for _ in range(30):
        occ = random_box_map(rng)
        pose = random_free_pose(rng, occ)
        ours = np.asarray(true_fn(jnp.asarray(occ), jnp.asarray(pose), HOKUYO, RES))
        ref = fine_march(occ, pose, HOKUYO)
        with np.errstate(invalid="ignore"):  # inf - inf
            close += np.sum((np.isinf(ours) & np.isinf(ref)) | (np.abs(ours - ref) <= RES))
        total += ours.size
        # The march can only miss a hit (a clipped corner), never find one before the true first hit.
        assert np.all(ours <= ref + 1e-4)
    assert close / total >= 0.995, close / total


def test_exact_against_a_float64_grid_walk_on_salt_and_pepper_maps(true_fn):
    """Dense clutter has corners everywhere; away from exact corner passes the ranges agree to float32."""
    rng = np.random.default_rng(1)
    for _ in range(6):
        occ = rng.random((48, 48)) < 0.08
        pose = random_free_pose(rng, occ)
        ours = np.asarray(true_fn(jnp.asarray(occ), jnp.asarray(pose), SHORT, RES))
        ref, corner = exact_traversal(occ, pose, SHORT)
        clear = corner > 1e-3
        assert clear.mean() > 0.9
        with np.errstate(invalid="ignore"):
            same = (np.isinf(ours) & np.isinf(ref)) | (np.abs(ours - ref) < 1e-4)
        assert np.all(same[clear]), np.c_[ours, ref][clear & ~same]


# ---------------------------------------------------------------- hand-built maps


def walled(n=60):
    occ = np.zeros((n, n), bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    return occ


def beam_index(sensor, angle):
    return int(np.argmin(np.abs(sensor.beam_angles() - angle)))


def test_wall_at_a_known_distance():
    occ = np.zeros((60, 60), bool)
    occ[:, 40] = True  # the wall's face is the line x = 4.0 m
    pose = np.array([1.05, 3.05, 0.0], np.float32)
    r = np.asarray(lidar.scan(occ, pose, HOKUYO, RES))
    angles = HOKUYO.beam_angles().astype(np.float64)
    expect = (4.0 - 1.05) / np.cos(angles)
    y_hit = 3.05 + np.tan(angles) * (4.0 - 1.05)
    sees_wall = (np.cos(angles) > 0) & (expect <= HOKUYO.range_max_m) & (y_hit > 0.05) & (y_hit < 5.95)
    assert sees_wall.sum() > 60
    np.testing.assert_allclose(r[sees_wall], expect[sees_wall], atol=1e-4)
    assert r[beam_index(HOKUYO, 0.0)] == pytest.approx(2.95, abs=1e-4)
    # Beams pointing away from the wall leave the grid: outside is empty space, no return.
    assert np.all(np.isinf(r[np.cos(angles) < -0.5]))


def test_beams_run_counter_clockwise_from_minus_half_the_fov():
    occ = np.zeros((60, 60), bool)
    occ[50:, :] = True  # a wall 2 m to the robot's left (+y) when yaw = 0
    pose = np.array([3.05, 3.05, 0.0], np.float32)
    r = np.asarray(lidar.scan(occ, pose, HOKUYO, RES))
    assert math.isclose(HOKUYO.beam_angles()[0], -math.radians(120), rel_tol=1e-6)
    left, right = beam_index(HOKUYO, math.pi / 2), beam_index(HOKUYO, -math.pi / 2)
    assert left > right
    assert r[left] == pytest.approx(5.0 - 3.05, abs=1e-4)
    assert np.isinf(r[right])
    # Turning the robot by +90 degrees puts the wall straight ahead.
    r_turned = np.asarray(lidar.scan(occ, np.array([3.05, 3.05, math.pi / 2], np.float32), HOKUYO, RES))
    assert r_turned[beam_index(HOKUYO, 0.0)] == pytest.approx(5.0 - 3.05, abs=1e-4)


def test_full_circle_option():
    occ = walled(60)  # inner faces at 0.1 m and 5.9 m
    pose = np.array([2.55, 3.05, 0.0], np.float32)
    sensor = SensorConfig.lidar_360(n_beams=360, range_max_m=5.6)
    assert sensor.num_beams == 360
    r = np.asarray(lidar.scan(occ, pose, sensor, RES))
    angles = sensor.beam_angles()
    assert angles[-1] - angles[0] == pytest.approx(math.radians(359), abs=1e-5)  # no repeated beam
    for angle, dist in (
        (0.0, 5.9 - 2.55),
        (math.pi / 2, 5.9 - 3.05),
        (-math.pi / 2, 3.05 - 0.1),
        (-math.pi, 2.55 - 0.1),
    ):
        assert r[beam_index(sensor, angle)] == pytest.approx(dist, abs=1e-4)
    assert np.all(np.isfinite(r))


def test_mount_offset_moves_the_sensor_origin():
    occ = np.zeros((60, 60), bool)
    occ[:, 40] = True
    sensor = SensorConfig.hokuyo_urg04lx(decimation=4, mount_x_m=0.2, mount_y_m=0.1)
    ahead = beam_index(sensor, 0.0)
    r = np.asarray(lidar.scan(occ, np.array([1.05, 3.05, 0.0], np.float32), sensor, RES))
    assert r[ahead] == pytest.approx(4.0 - 1.25, abs=1e-4)
    np.testing.assert_allclose(
        np.asarray(lidar.sensor_origin(jnp.array([1.0, 2.0, math.pi / 2]), sensor)), [0.9, 2.2], atol=1e-6
    )


def test_ranges_are_differentiable_in_the_pose():
    """Exact ranges move with the pose: straight at a wall, d range / d x = -1 / cos(bearing)."""
    occ = np.zeros((60, 60), bool)
    occ[:, 40] = True
    grad = jax.jacobian(lambda p: lidar.true_ranges(jnp.asarray(occ), p, HOKUYO, RES))(
        jnp.array([1.05, 3.05, 0.0])
    )
    for angle in (0.0, 0.3, -0.5):
        i = beam_index(HOKUYO, angle)
        assert float(grad[i, 0]) == pytest.approx(-1.0 / math.cos(HOKUYO.beam_angles()[i]), rel=1e-4)


def test_range_limits_and_rep117_codes():
    occ = np.zeros((60, 60), bool)
    occ[:, 40] = True
    far = np.asarray(lidar.scan(occ, np.array([0.15, 3.05, 0.0], np.float32), SHORT, RES))
    assert np.isinf(far[beam_index(SHORT, 0.0)])  # the wall is 3.85 m away, beyond 3 m
    near = np.asarray(lidar.scan(occ, np.array([3.99, 3.05, 0.0], np.float32), HOKUYO, RES))
    assert np.isnan(near[beam_index(HOKUYO, 0.0)])  # 1 cm < range_min: invalid
    inside = np.asarray(lidar.scan(occ, np.array([4.05, 3.05, 0.0], np.float32), HOKUYO, RES))
    assert np.all(np.isnan(inside))  # a sensor inside an obstacle reads nothing valid


def test_calibration_scale_and_bias():
    occ = walled(60)
    pose = np.array([2.55, 3.05, 0.3], np.float32)
    ideal = np.asarray(lidar.scan(occ, pose, HOKUYO, RES))
    biased = SensorConfig.hokuyo_urg04lx(decimation=4, range_scale=1.1, range_bias_m=0.05)
    r = np.asarray(lidar.scan(occ, pose, biased, RES))
    expect = 1.1 * ideal + 0.05
    expect = np.where(expect > biased.range_max_m, np.inf, expect)
    np.testing.assert_allclose(r, expect, rtol=1e-6)


# ---------------------------------------------------------------- noise and dropout


def test_noise_and_dropout_statistics():
    occ = walled(60)
    pose = np.array([2.55, 3.05, 0.0], np.float32)
    ideal = np.asarray(lidar.scan(occ, pose, HOKUYO, RES))
    noisy = SensorConfig.hokuyo_urg04lx(decimation=4, noise_std_m=0.05, dropout_prob=0.2)
    f = jax.jit(jax.vmap(lambda k: lidar.scan(occ, pose, noisy, RES, key=k)))
    r = np.asarray(f(jax.random.split(jax.random.key(0), 40)))
    dropped = np.isnan(r)
    n = dropped.size
    assert abs(dropped.mean() - 0.2) < 4 * math.sqrt(0.2 * 0.8 / n)
    ok = ~dropped & np.isfinite(ideal)[None, :] & np.isfinite(r)
    residual = (r - ideal[None, :])[ok]
    assert abs(residual.mean()) < 4 * 0.05 / math.sqrt(residual.size)
    assert residual.std() == pytest.approx(0.05, rel=0.05)
    # Same key, same scan; other key, other scan; no key or no noise: deterministic and exact.
    key = jax.random.key(7)
    np.testing.assert_array_equal(
        lidar.scan(occ, pose, noisy, RES, key), lidar.scan(occ, pose, noisy, RES, key)
    )
    assert not np.array_equal(
        lidar.scan(occ, pose, noisy, RES, key),
        lidar.scan(occ, pose, noisy, RES, jax.random.key(8)),
        equal_nan=True,
    )
    np.testing.assert_array_equal(lidar.scan(occ, pose, noisy, RES), ideal)
    np.testing.assert_array_equal(lidar.scan(occ, pose, HOKUYO, RES, key), ideal)


# ---------------------------------------------------------------- batching and compilation


_batched_scan = jax.jit(jax.vmap(lambda o, p: lidar.scan(o, p, SHORT, RES)))


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_vmap_equals_a_loop(seed):
    rng = np.random.default_rng(seed)
    occs = np.stack([random_box_map(rng, 48, boxes=6, discs=3) for _ in range(3)])
    poses = np.stack([random_free_pose(rng, o) for o in occs])
    batched = _batched_scan(occs, poses)
    for o, p, b in zip(occs, poses, np.asarray(batched)):
        np.testing.assert_array_equal(b, lidar.scan(o, p, SHORT, RES))


def test_one_compile_per_shape():
    @jax.jit
    @chex.assert_max_traces(n=1)
    def f(occ, pose, key):
        return lidar.scan(occ, pose, RING, RES, key)

    rng = np.random.default_rng(3)
    for _ in range(3):
        occ = random_box_map(rng, 40, boxes=4, discs=2)
        f(
            jnp.asarray(occ),
            jnp.asarray(random_free_pose(rng, occ)),
            jax.random.key(int(rng.integers(1 << 30))),
        ).block_until_ready()


# ---------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "occ, pose, resolution, match",
    [
        (np.zeros((40, 40), bool), [5.0, 1.0, 0.0], RES, "outside the map"),
        (np.zeros((40, 40), bool), [-0.1, 1.0, 0.0], RES, "outside the map"),
        (np.zeros((40, 40), bool), [1.0, np.nan, 0.0], RES, "finite"),
        (np.zeros((40, 40), bool), [1.0, 1.0], RES, "shape"),
        (np.zeros((40, 30), bool), [1.0, 1.0, 0.0], RES, "square"),
        (np.zeros((40,), bool), [1.0, 1.0, 0.0], RES, "2-D"),
        (np.zeros((0, 0), bool), [1.0, 1.0, 0.0], RES, "empty"),
        (np.zeros((40, 40), bool), [1.0, 1.0, 0.0], 0.0, "resolution"),
        (np.zeros((40, 40), bool), [1.0, 1.0, 0.0], -0.1, "resolution"),
    ],
)
def test_bad_input_is_a_clear_value_error(occ, pose, resolution, match):
    with pytest.raises(ValueError, match=match):
        lidar.scan(occ, np.asarray(pose, np.float32), HOKUYO, resolution)
