"""The soft (expected-range) laser: agreement with the hard scan, an independent numpy reference of
the attenuation model, finite-difference gradient checks, and finiteness where the hard scan is flat."""

from __future__ import annotations

import math

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.ndimage as ndi
from jax.test_util import check_grads

from jaxplore.config import SensorConfig
from jaxplore.sim import lidar
from jaxplore.soft import soft_lidar
from jaxplore.soft.soft_lidar import SensorParams

RES = 0.1


def enable_x64():
    """64-bit floats inside a ``with`` block only (finite differences need them)."""
    manager = getattr(jax, "enable_x64", None)
    if manager is None:  # older jax
        from jax.experimental import enable_x64 as manager
    return manager(True)


def random_map(rng: np.random.Generator, n: int) -> np.ndarray:
    """bool[n, n]: outer walls, rotated boxes and discs (jagged edges and corners on purpose)."""
    occ = np.zeros((n, n), bool)
    occ[:2] = occ[-2:] = True
    occ[:, :2] = occ[:, -2:] = True
    yy, xx = np.mgrid[0:n, 0:n] + 0.5
    for _ in range(n // 8):
        cx, cy = rng.uniform(5, n - 5, 2)
        a = rng.uniform(0, np.pi)
        hw, hh = rng.uniform(1, 8, 2)
        u = np.cos(a) * (xx - cx) + np.sin(a) * (yy - cy)
        v = -np.sin(a) * (xx - cx) + np.cos(a) * (yy - cy)
        occ |= (np.abs(u) < hw) & (np.abs(v) < hh)
    for _ in range(n // 12):
        cx, cy = rng.uniform(5, n - 5, 2)
        occ |= (xx - cx) ** 2 + (yy - cy) ** 2 < rng.uniform(0.5, 4) ** 2
    return occ


def random_poses(rng, occ, count, clearance_cells):
    free = np.argwhere(ndi.distance_transform_edt(~occ) >= clearance_cells)
    cells = free[rng.choice(len(free), count)]
    return np.stack(
        [
            (cells[:, 1] + rng.uniform(0, 1, count)) * RES,
            (cells[:, 0] + rng.uniform(0, 1, count)) * RES,
            rng.uniform(-np.pi, np.pi, count),
        ],
        axis=1,
    ).astype(np.float32)


def agreement(sensor: SensorConfig, maps, rng, poses_per_map=30, clearance_cells=2.0) -> float:
    """Fraction of beams where soft and hard agree: a hit within one cell, or both no return."""
    params = SensorParams.from_config(sensor)
    hard = jax.jit(jax.vmap(lambda o, p: lidar.scan_unchecked(o, p, sensor, RES), (None, 0)))
    soft = jax.jit(
        jax.vmap(lambda o, p: soft_lidar.soft_scan_unchecked(o, p, params, sensor, RES), (None, 0))
    )
    ok = []
    for occ in maps:
        poses = jnp.asarray(random_poses(rng, occ, poses_per_map, clearance_cells))
        h = np.asarray(hard(jnp.asarray(occ), poses))
        s = soft(jnp.asarray(occ), poses)
        hp, hr = np.asarray(s.hit_prob), np.asarray(s.hit_range_m)
        assert not np.isnan(h).any()  # the clearance keeps sensors out of obstacles
        hit = np.isfinite(h)
        ok.append(np.where(hit, (hp > 0.5) & (np.abs(hr - np.where(hit, h, 0.0)) <= RES), hp < 0.5).ravel())
    return float(np.concatenate(ok).mean())


def test_agrees_with_hard_scan_on_random_maps():
    rng = np.random.default_rng(0)
    maps = [random_map(rng, 128) for _ in range(5)]
    sensor = SensorConfig.hokuyo_urg04lx(decimation=4)  # 171 beams, 5.6 m
    assert agreement(sensor, maps, rng) >= 0.995


def test_agrees_with_hard_scan_with_calibration_parameters():
    """Bias, scale, angular offset and mounting mean the same as in ``lidar.scan``."""
    rng = np.random.default_rng(1)
    maps = [random_map(rng, 96) for _ in range(3)]
    sensor = SensorConfig(
        n_beams=121,
        fov_deg=360.0,
        range_max_m=4.0,
        range_bias_m=0.04,
        range_scale=1.02,
        angle_offset_rad=0.3,
        mount_x_m=0.07,
        mount_y_m=-0.05,
    )
    assert agreement(sensor, maps, rng, clearance_cells=3.0) >= 0.995


def reference_expected_range(prob, pose, sensor: SensorConfig, dt_cells=5e-5):
    """Plain numpy: march each beam in tiny steps through the per-cell extinction -log(1 - p),
    integrate the transmittance T(t) over [0, R'] (E[min(stop, R')]), and apply scale and bias.
    R' = (range_max - bias) / scale is the true distance that reads range_max (beyond: no return)."""
    sigma = -np.log(np.maximum(1.0 - prob, np.exp(-soft_lidar.SIGMA_MAX)))
    h, w = prob.shape
    x0 = pose[0] + math.cos(pose[2]) * sensor.mount_x_m - math.sin(pose[2]) * sensor.mount_y_m
    y0 = pose[1] + math.sin(pose[2]) * sensor.mount_x_m + math.cos(pose[2]) * sensor.mount_y_m
    reach = (sensor.range_max_m - sensor.range_bias_m) / sensor.range_scale / RES
    t = (np.arange(int(round(reach / dt_cells))) + 0.5) * dt_cells
    out = []
    start = pose[2] + sensor.angle_offset_rad - math.radians(sensor.fov_deg) / 2
    for a in start + np.arange(sensor.num_beams) * sensor.angle_increment_rad:
        col = np.floor(x0 / RES + t * math.cos(a)).astype(int)
        row = np.floor(y0 / RES + t * math.sin(a)).astype(int)
        inside = (row >= 0) & (row < h) & (col >= 0) & (col < w)
        s = np.where(inside, sigma[np.clip(row, 0, h - 1), np.clip(col, 0, w - 1)], 0.0)
        tau = np.cumsum(s * dt_cells)
        trans = np.exp(-(tau - 0.5 * s * dt_cells))  # T at the step midpoint
        integral = np.sum(trans) * dt_cells
        t_end = np.exp(-tau[-1])
        hit_cells = integral - t_end * reach
        hit_reading = sensor.range_scale * hit_cells * RES + sensor.range_bias_m * (1 - t_end)
        out.append(hit_reading + t_end * sensor.range_max_m)
    return np.array(out)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_expected_range_matches_numpy_ray_march(seed):
    rng = np.random.default_rng(seed)
    prob = rng.uniform(0, 1, (24, 24)) ** 4  # mostly clear, some dense cells
    prob[rng.uniform(size=prob.shape) < 0.05] = 1.0
    sensor = SensorConfig(
        n_beams=13,
        fov_deg=300.0,
        range_max_m=1.5,
        range_bias_m=0.02,
        range_scale=0.97,
        angle_offset_rad=0.1,
        mount_x_m=0.05,
        mount_y_m=0.02,
    )
    pose = np.array([rng.uniform(0.8, 1.6), rng.uniform(0.8, 1.6), rng.uniform(-np.pi, np.pi)])
    with enable_x64():
        got = np.asarray(soft_lidar.soft_scan(jnp.asarray(prob), jnp.asarray(pose), sensor, RES).expected_m)
    want = reference_expected_range(prob, pose, sensor)
    np.testing.assert_allclose(got, want, atol=2e-5)  # the march converges to it as dt -> 0


def test_streamed_and_vectorised_forms_agree():
    """``soft_scan`` streams along the beams; ``stop_distribution`` (likelihood, mapping) keeps
    every cell. Same model, same numbers."""
    rng = np.random.default_rng(7)
    prob = rng.uniform(0, 1, (40, 40)) ** 3
    sensor = SensorConfig(n_beams=33, fov_deg=360.0, range_max_m=2.5, range_scale=1.01, range_bias_m=-0.01)
    params = SensorParams.from_config(sensor)
    pose = jnp.array([2.03, 1.97, 0.3])
    streamed = soft_lidar.soft_scan(prob, pose, sensor, RES)
    dist = soft_lidar.stop_distribution(jnp.asarray(prob, jnp.float32), pose, params, sensor, RES)
    vectorised = soft_lidar._scan_from_distribution(dist, params, sensor, RES)
    np.testing.assert_allclose(np.asarray(streamed.expected_m), np.asarray(vectorised.expected_m), atol=2e-5)
    np.testing.assert_allclose(np.asarray(streamed.hit_prob), np.asarray(vectorised.hit_prob), atol=1e-6)
    np.testing.assert_allclose(
        np.asarray(jnp.sum(dist.weight, -1)), np.asarray(vectorised.hit_prob), atol=1e-5
    )


def test_head_on_wall_derivatives():
    """A wall at x = 2 m, robot heading +x: d range / d x = -1, / d bias = 1, / d scale = range."""
    occ = np.zeros((40, 40), bool)
    occ[:, 20:] = True
    sensor = SensorConfig(n_beams=3, fov_deg=20.0, range_max_m=3.0)
    params = SensorParams.from_config(sensor)
    pose = jnp.array([0.83, 2.04, 0.0])

    def centre(pose, params):
        return soft_lidar.soft_scan_unchecked(jnp.asarray(occ), pose, params, sensor, RES).expected_m[1]

    value = centre(pose, params)
    assert abs(float(value) - (2.0 - 0.83)) < 0.01
    g_pose, g_params = jax.grad(centre, argnums=(0, 1))(pose, params)
    np.testing.assert_allclose(np.asarray(g_pose), [-1.0, 0.0, 0.0], atol=1e-3)
    assert abs(float(g_params.range_bias_m) - 1.0) < 1e-3
    assert abs(float(g_params.range_scale) - float(value)) < 0.01
    assert abs(float(g_params.mount_x_m) + 1.0) < 1e-3


def _random_scene(rng):
    prob = 0.01 + rng.uniform(0, 0.35, (32, 32)) ** 2  # away from 0: the checks step by +-eps
    prob[8:11, 4:26] = rng.uniform(0.6, 0.95, (3, 22))
    prob[14:28, 22:24] = rng.uniform(0.5, 0.9, (14, 2))
    pose = np.array([rng.uniform(0.9, 2.0), rng.uniform(1.3, 2.0), rng.uniform(-np.pi, np.pi)])
    return prob, pose


GRAD_SENSOR = SensorConfig(
    n_beams=17,
    fov_deg=270.0,
    range_max_m=1.8,
    range_bias_m=0.01,
    range_scale=1.01,
    angle_offset_rad=0.02,
    mount_x_m=0.03,
    mount_y_m=-0.02,
    noise_std_m=0.03,
)


@jax.jit
def _soft_outputs(args, measured):
    """Expected readings, hit ranges and beam log-likelihoods as one vector (one gradient check)."""
    pose, prob, params = args
    s = soft_lidar.soft_scan_unchecked(prob, pose, params, GRAD_SENSOR, RES)
    ll = soft_lidar.beam_log_likelihood_unchecked(measured, prob, pose, params, GRAD_SENSOR, RES)
    return jnp.concatenate([s.expected_m, s.hit_range_m, ll])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gradients_match_finite_differences(seed):
    """Pose, map and every sensor parameter, at random points (x64 inside the test only)."""
    rng = np.random.default_rng(seed)
    prob, pose = _random_scene(rng)
    n = GRAD_SENSOR.num_beams
    with enable_x64():
        params = SensorParams.from_config(GRAD_SENSOR, jnp.float64)
        args = (jnp.asarray(pose), jnp.asarray(prob), params)
        measured = _soft_outputs(args, jnp.zeros(n))[:n] + jnp.asarray(rng.normal(0, 0.03, n))
        f = lambda a: _soft_outputs(a, measured)
        check_grads(f, (args,), order=1, modes=("rev",), eps=1e-6, atol=1e-5, rtol=1e-5)
        # Forward mode too, for the pose and parameters (the map has too many inputs for it).
        check_grads(
            lambda p, s: f((p, args[1], s)),
            (args[0], params),
            order=1,
            modes=("fwd",),
            eps=1e-6,
            atol=1e-5,
            rtol=1e-5,
        )
        # The pose gradient is not zero (which a nearest-cell lookup at fixed samples would give).
        jac = jax.jacrev(lambda p: f((p, args[1], params))[:n])(args[0])
        assert float(jnp.abs(jac).sum()) > 1.0


FLAT_CASES = {
    "empty grid": (np.zeros((20, 20)), [1.0, 1.0, 0.3]),
    "full grid": (np.ones((20, 20)), [1.0, 1.0, 0.3]),
    "inside an obstacle": (np.pad(np.ones((4, 4)), 8), [1.0, 1.0, 0.0]),
    "axis-aligned, on a cell corner": (np.pad(np.ones((2, 20)), ((0, 18), (0, 0))), [1.0, 1.0, 0.0]),
    "beams straight up": (np.zeros((20, 20)), [1.05, 1.05, math.pi / 2]),
    "outside the grid": (np.eye(20), [3.0, -1.0, 1.0]),
}


FLAT_SENSOR = SensorConfig(n_beams=24, fov_deg=360.0, range_max_m=1.5, noise_std_m=0.02)


@jax.jit
def _flat_value_and_grad(pose, prob, params):
    def total(pose, prob, params):
        s = soft_lidar.soft_scan_unchecked(prob, pose, params, FLAT_SENSOR, RES)
        ll = soft_lidar.beam_log_likelihood_unchecked(s.expected_m, prob, pose, params, FLAT_SENSOR, RES)
        return jnp.sum(s.expected_m) + jnp.sum(s.hit_range_m) + jnp.sum(s.hit_prob) + jnp.sum(ll)

    return jax.value_and_grad(total, argnums=(0, 1, 2))(pose, prob, params)


@pytest.mark.parametrize("case", sorted(FLAT_CASES))
def test_gradients_finite_where_hard_scan_is_flat(case):
    prob, pose = FLAT_CASES[case]
    params = SensorParams.from_config(FLAT_SENSOR)
    value, grads = _flat_value_and_grad(
        jnp.asarray(pose, jnp.float32), jnp.asarray(prob, jnp.float32), params
    )
    assert np.isfinite(float(value))
    for leaf in jax.tree.leaves(grads):
        assert np.all(np.isfinite(np.asarray(leaf))), case


def test_no_return_and_hit_probability():
    sensor = SensorConfig(n_beams=8, fov_deg=360.0, range_max_m=1.0)
    s = soft_lidar.soft_scan(np.zeros((30, 30)), [1.5, 1.5, 0.0], sensor, RES)
    np.testing.assert_allclose(np.asarray(s.expected_m), 1.0, atol=1e-6)  # reads range_max
    np.testing.assert_allclose(np.asarray(s.hit_prob), 0.0, atol=1e-6)
    np.testing.assert_allclose(np.asarray(s.hit_range_m), 1.0)
    half = np.full((30, 30), 0.5)  # each cell length stops half the beams: T(R) = 0.5 ** 10
    s = soft_lidar.soft_scan(half, [1.5, 1.5, 0.0], sensor, RES)
    np.testing.assert_allclose(np.asarray(s.hit_prob), 1.0 - 0.5**10, rtol=1e-4)


def test_likelihood_is_a_normalised_density():
    """Inside a box, the hit density integrates over the valid ranges to the hit probability."""
    rng = np.random.default_rng(3)
    prob = rng.uniform(0, 0.002, (30, 30))  # few stops near 0, whose density would spill below range_min
    prob[6:24, 5:7] = prob[6:24, 23:25] = prob[5:7, 6:24] = prob[23:25, 6:24] = 0.97
    sensor = SensorConfig(n_beams=5, fov_deg=200.0, range_max_m=2.0, noise_std_m=0.05)
    pose = jnp.array([1.45, 1.55, 0.4])
    params = SensorParams.from_config(sensor)
    prob = jnp.asarray(prob)
    z = jnp.linspace(sensor.range_min_m, sensor.range_max_m, 4001)
    dens = jax.vmap(
        lambda r: jnp.exp(
            soft_lidar.beam_log_likelihood_unchecked(jnp.full((5,), r), prob, pose, params, sensor, RES)
        )
    )(z)
    trapezoid = getattr(np, "trapezoid", None) or np.trapz  # numpy < 2 has only trapz
    mass = trapezoid(np.asarray(dens), np.asarray(z), axis=0)
    hit_prob = np.asarray(soft_lidar.soft_scan_unchecked(prob, pose, params, sensor, RES).hit_prob)
    assert np.all(hit_prob > 0.99)
    np.testing.assert_allclose(mass, hit_prob, atol=0.01)


def test_vmap_equals_loop_and_one_compile():
    sensor = SensorConfig(n_beams=16, fov_deg=360.0, range_max_m=1.0)
    params = SensorParams.from_config(sensor)
    rng = np.random.default_rng(4)
    prob = jnp.asarray(rng.uniform(0, 1, (24, 24)) ** 3)
    poses = jnp.asarray(np.c_[rng.uniform(0.5, 1.9, (4, 2)), rng.uniform(-3, 3, 4)])

    @jax.jit
    @chex.assert_max_traces(n=1)
    def one(pose):
        return soft_lidar._soft_scan(prob, pose, params, sensor, RES).expected_m

    loop = np.stack([np.asarray(one(p)) for p in poses])
    vmapped = jax.jit(jax.vmap(lambda p: soft_lidar._soft_scan(prob, p, params, sensor, RES).expected_m))
    batched = np.asarray(vmapped(poses))
    np.testing.assert_allclose(batched, loop, rtol=1e-6, atol=1e-6)
    for grids in (prob, jnp.stack([prob] * len(poses))):  # shared, and one world per robot
        chunked = soft_lidar.soft_scan_batch(grids, poses, params, sensor, RES, chunk=3).expected_m
        np.testing.assert_allclose(np.asarray(chunked), loop, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize(
    "prob, pose, match",
    [
        (np.zeros(5), [0.1, 0.1, 0.0], "2-D"),
        (np.zeros((5, 5)), [0.1, 0.1], "shape"),
        (np.full((5, 5), 1.5), [0.1, 0.1, 0.0], "probabilities"),
        (np.full((5, 5), np.nan), [0.1, 0.1, 0.0], "probabilities"),
        (np.zeros((5, 5), np.int32), [0.1, 0.1, 0.0], "dtype"),
        (np.zeros((5, 5)), [np.nan, 0.1, 0.0], "finite"),
    ],
)
def test_bad_inputs_raise(prob, pose, match):
    with pytest.raises(ValueError, match=match):
        soft_lidar.soft_scan(prob, pose, SensorConfig(), RES)


def test_params_round_trip_through_config():
    sensor = SensorConfig(
        range_bias_m=0.01,
        range_scale=1.02,
        angle_offset_rad=-0.03,
        mount_x_m=0.1,
        mount_y_m=0.2,
        noise_std_m=0.01,
    )
    back = SensorParams.from_config(sensor).to_config(SensorConfig())
    for name in soft_lidar.PARAM_FIELDS:
        assert getattr(back, name) == pytest.approx(getattr(sensor, name), rel=1e-6)
    assert back.n_beams == sensor.n_beams and back.fov_deg == sensor.fov_deg
