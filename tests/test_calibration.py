"""Sensor calibration: recover known parameters from synthetic scans on a known map, improve the
held-back residuals of a real log, and round-trip the fitted parameters through JSON into SensorConfig."""

from __future__ import annotations

import json
import math

import jax
import numpy as np
import pytest

from jaxplore.config import SensorConfig
from jaxplore.sim import lidar
from jaxplore.soft import calibration
from jaxplore.soft.soft_lidar import SensorParams
from test_soft_lidar import RES, random_map, random_poses

TRUE = dict(range_bias_m=0.03, range_scale=1.015, angle_offset_rad=0.02, noise_std_m=0.01)


@pytest.fixture(scope="module")
def synthetic():
    """Scans simulated by the *hard* laser with known calibration errors and noise, on a known map."""
    rng = np.random.default_rng(0)
    occ = random_map(rng, 96)
    nominal = SensorConfig(n_beams=90, fov_deg=270.0, range_max_m=4.5)
    truth = SensorConfig(**{**nominal.__dict__, **TRUE})
    poses = random_poses(rng, occ, 16, 3.0)
    keys = jax.random.split(jax.random.PRNGKey(1), len(poses))
    ranges = np.stack([np.asarray(lidar.scan(occ, p, truth, RES, key=k)) for p, k in zip(poses, keys)])
    scans = calibration.ScanSet(poses=poses, ranges=ranges)
    return occ, nominal, scans


def test_recovers_known_parameters(synthetic):
    occ, nominal, scans = synthetic
    result = calibration.fit(
        occ,
        scans,
        nominal,
        RES,
        steps=150,
        learning_rate=5e-3,
        fields=("range_bias_m", "range_scale", "angle_offset_rad", "noise_std_m"),
    )
    got = result.params.as_dict()
    assert got["range_bias_m"] == pytest.approx(TRUE["range_bias_m"], abs=0.01)  # a tenth of a cell
    assert got["range_scale"] == pytest.approx(TRUE["range_scale"], abs=0.004)
    assert got["angle_offset_rad"] == pytest.approx(TRUE["angle_offset_rad"], abs=0.003)
    assert got["noise_std_m"] == pytest.approx(TRUE["noise_std_m"], rel=0.5)
    assert got["mount_x_m"] == 0.0 and got["mount_y_m"] == 0.0  # not fitted: left alone
    assert result.loss[-1] < result.loss[0]
    before = calibration.residual_summary(calibration.residuals(occ, scans, result.initial, nominal, RES))
    after = calibration.residual_summary(calibration.residuals(occ, scans, result.params, nominal, RES))
    assert after["median_abs_m"] < 0.5 * before["median_abs_m"]
    assert after["median_abs_m"] < 0.015


def test_real_log_held_back_residuals_improve(data_dir, tmp_path):
    data = calibration.prepare_log(
        data_dir / "lidar" / "intel-corrected.log.gz",
        resolution_m=0.1,
        range_max_m=8.0,
        max_records=300,
        held_every=10,
        fit_every=15,
        max_fit_scans=12,
        max_held_scans=20,
        decimation=3,
    )
    assert data.sensor.num_beams == 60 and len(data.fit) == 12 and len(data.held) == 20
    assert not set(data.fit.index) & set(data.held.index)
    result = calibration.fit(data, steps=60, learning_rate=5e-3)
    before = calibration.residual_summary(
        calibration.residuals(data.prob, data.held, result.initial, data.sensor, data.resolution)
    )
    after = calibration.residual_summary(
        calibration.residuals(data.prob, data.held, result.params, data.sensor, data.resolution)
    )
    assert after["median_abs_m"] < 0.85 * before["median_abs_m"]
    p = result.params.as_dict()
    assert all(math.isfinite(v) for v in p.values())
    assert abs(p["range_scale"] - 1.0) < 0.03
    assert abs(p["angle_offset_rad"] - data.sensor.angle_offset_rad) < 0.02
    assert abs(p["range_bias_m"]) < 2 * data.resolution  # mostly the map's discretisation (docstring)
    path = calibration.save_params(
        tmp_path / "intel.json", result.params, data.sensor, held_back=after, initial=result.initial.as_dict()
    )
    loaded = calibration.load_sensor_config(path, base=data.sensor)
    assert loaded.range_scale == pytest.approx(p["range_scale"], rel=1e-6)
    assert loaded.n_beams == data.sensor.n_beams
    hokuyo = SensorConfig.hokuyo_urg04lx(decimation=4)
    moved = calibration.load_sensor_config(path, base=hokuyo, relative=True)  # only the corrections
    assert moved.angle_offset_rad == pytest.approx(
        p["angle_offset_rad"] - data.sensor.angle_offset_rad, abs=1e-6
    )
    assert moved.range_scale == pytest.approx(p["range_scale"], rel=1e-6) and moved.n_beams == hokuyo.n_beams


def test_sensor_from_carmen_scan_geometry():
    from jaxplore.bridge import LaserScan, Pose2D

    scan = LaserScan(
        angle_min=-math.pi / 2,
        angle_max=math.pi / 2 - math.radians(1),
        angle_increment=math.radians(1),
        range_min=0.01,
        range_max=81.83,
        ranges=np.ones(180),
    )
    s = calibration.sensor_from_scan(scan, Pose2D(0.1, -0.02, 0.05), range_max_m=20.0)
    np.testing.assert_allclose(s.beam_angles(), scan.beam_angles() + 0.05, atol=1e-6)
    assert (s.range_max_m, s.mount_x_m, s.mount_y_m) == (20.0, 0.1, -0.02)


def test_probability_grid_thresholds():
    lo = np.array([0.0, -0.4, -1.41, 0.62, 0.85, -2.0, 3.5])
    p = calibration.probability_grid(lo)
    assert p[0] == 0.5  # never observed
    assert p[2] < 0.01 and p[5] < 1e-6  # free: transparent
    assert p[3] > 0.99 and p[4] > 0.99 and p[6] > 0.99  # occupied (map_server thresholds)
    assert 0.4 < p[1] < 0.6  # halfway between the thresholds
    with pytest.raises(ValueError):
        calibration.probability_grid(lo, temperature=0.0)


def test_json_round_trip_into_sensor_config(tmp_path):
    params = SensorParams.from_config(
        SensorConfig(
            range_bias_m=0.012,
            range_scale=0.993,
            angle_offset_rad=-0.004,
            mount_x_m=0.145,
            mount_y_m=0.0,
            noise_std_m=0.02,
        )
    )
    path = calibration.save_params(tmp_path / "sub" / "cal.json", params, SensorConfig(), note="test")
    doc = json.loads(path.read_text())
    assert doc["format"] == calibration.FORMAT and doc["note"] == "test"
    base = SensorConfig.hokuyo_urg04lx(decimation=4)
    loaded = calibration.load_sensor_config(path, base=base)
    assert loaded.n_beams == base.n_beams and loaded.decimation == 4
    for name, value in params.as_dict().items():
        assert getattr(loaded, name) == pytest.approx(value, rel=1e-6)
    assert calibration.load_sensor_config(path).fov_deg == SensorConfig().fov_deg
    with pytest.raises(ValueError, match="initial"):
        calibration.load_sensor_config(path, relative=True)


@pytest.mark.parametrize(
    "content, match",
    [
        ("not json", "readable"),
        ('{"format": "other", "params": {}}', "calibration"),
        ('{"format": "jaxplore-sensor-calibration/1", "params": {"range_bias": 1}}', "unknown"),
        ('{"format": "jaxplore-sensor-calibration/1", "params": {"range_scale": "x"}}', "finite"),
        ('{"format": "jaxplore-sensor-calibration/1", "params": {"range_scale": -1.0}}', "range_scale"),
    ],
)
def test_bad_calibration_files(tmp_path, content, match):
    path = tmp_path / "bad.json"
    path.write_text(content)
    with pytest.raises(ValueError, match=match):
        calibration.load_sensor_config(path)


def test_fit_refuses_bad_requests(synthetic):
    occ, nominal, scans = synthetic
    with pytest.raises(ValueError, match="unknown"):
        calibration.fit(occ, scans, nominal, RES, fields=("gain",))
    empty = calibration.ScanSet(poses=scans.poses[:2], ranges=np.full_like(scans.ranges[:2], np.inf))
    with pytest.raises(ValueError, match="no valid returns"):
        calibration.fit(occ, empty, nominal, RES)
