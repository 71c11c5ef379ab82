"""The soft belief update: agreement with the hard mapper on 0/1 worlds, finite-difference checks of
the expected gain's gradient, finiteness where the hard gain is flat, and its invariants."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from jaxplore.config import SensorConfig
from jaxplore.sim import lidar, mapping
from jaxplore.sim.grid import FREE, OCCUPIED, UNKNOWN, unknown_belief
from jaxplore.soft import soft_mapping
from jaxplore.soft.soft_lidar import SensorParams
from jaxplore.soft.soft_mapping import SoftMapConfig, expected_update_unchecked, unknown_soft_belief
from test_soft_lidar import RES, enable_x64, random_map, random_poses

HOKUYO = SensorConfig.hokuyo_urg04lx(decimation=4)


def test_matches_hard_mapper_on_a_01_world():
    """Thresholded known set and classes match ``integrate_scan``; the gain is close to the hard one."""
    rng = np.random.default_rng(0)
    params = SensorParams.from_config(HOKUYO)
    update = jax.jit(lambda b, w, p: expected_update_unchecked(b, w, p, params, HOKUYO, RES, SoftMapConfig()))
    for _ in range(2):
        occ = random_map(rng, 128)
        for pose in random_poses(rng, occ, 3, 2.0):
            ranges = lidar.scan(occ, pose, HOKUYO, RES)
            hard, hard_gain = mapping.integrate_scan(unknown_belief(occ.shape), pose, ranges, HOKUYO, RES)
            soft, gain = update(unknown_soft_belief(occ.shape), jnp.asarray(occ), jnp.asarray(pose))
            hard = np.asarray(hard)
            hard_known = hard != UNKNOWN
            soft_known = np.asarray(soft.known) >= 0.5
            assert (hard_known & soft_known).sum() / (hard_known | soft_known).sum() >= 0.98
            exported = np.asarray(soft_mapping.to_belief(soft))
            both = hard_known & soft_known
            assert np.mean(exported[both] == hard[both]) >= 0.99
            assert float(gain) == pytest.approx(int(hard_gain), rel=0.03)


SENSOR = SensorConfig(
    n_beams=15, fov_deg=300.0, range_max_m=1.5, range_bias_m=0.01, angle_offset_rad=0.05, mount_x_m=0.04
)
CFG = SoftMapConfig()


@jax.jit
def _gain_and_map(args, belief):
    pose, world, params = args
    new, gain = expected_update_unchecked(belief, world, pose, params, SENSOR, RES, CFG)
    return jnp.concatenate(
        [gain[None], jnp.sum(new.log_odds * world)[None], jnp.sum(new.known * world)[None]]
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gain_gradient_matches_finite_differences(seed):
    rng = np.random.default_rng(seed)
    world = 0.01 + rng.uniform(0, 0.3, (28, 28)) ** 3
    world[5:8, 3:24] = rng.uniform(0.6, 0.95, (3, 21))
    known = rng.uniform(0, 1, world.shape) * (rng.uniform(size=world.shape) < 0.3)
    log_odds = rng.normal(0, 1, world.shape) * (known > 0)
    pose = np.array([rng.uniform(0.9, 1.8), rng.uniform(1.0, 1.8), rng.uniform(-np.pi, np.pi)])
    with enable_x64():
        belief = soft_mapping.SoftBelief(log_odds=jnp.asarray(log_odds), known=jnp.asarray(known))
        args = (jnp.asarray(pose), jnp.asarray(world), SensorParams.from_config(SENSOR, jnp.float64))
        f = lambda a: _gain_and_map(a, belief)
        check_grads(f, (args,), order=1, modes=("rev",), eps=1e-6, atol=1e-5, rtol=1e-5)
        grad_pose = jax.grad(lambda p: f((p, args[1], args[2]))[0])(args[0])
        assert float(jnp.abs(grad_pose).sum()) > 1.0  # the gain moves with the pose


FLAT_WORLDS = {
    "empty world": (np.zeros((20, 20)), [1.0, 1.0, 0.3], 0.0),
    "full world": (np.ones((20, 20)), [1.0, 1.0, 0.3], 0.0),
    "inside an obstacle": (np.pad(np.ones((4, 4)), 8), [1.0, 1.0, 0.0], 0.0),
    "everything known": (np.zeros((20, 20)), [1.05, 1.05, 0.0], 1.0),
    "outside the map": (np.eye(20), [3.0, -1.0, 1.0], 0.0),
}


@jax.jit
def _flat_grad(pose, world, params, known):
    def gain(pose, world, params):
        belief = soft_mapping.SoftBelief(log_odds=jnp.zeros_like(world), known=jnp.full_like(world, known))
        return expected_update_unchecked(belief, world, pose, params, SENSOR, RES, CFG)[1]

    return jax.value_and_grad(gain, argnums=(0, 1, 2))(pose, world, params)


@pytest.mark.parametrize("case", sorted(FLAT_WORLDS))
def test_gain_gradient_finite_where_hard_gain_is_flat(case):
    world, pose, known = FLAT_WORLDS[case]
    value, grads = _flat_grad(
        jnp.asarray(pose, jnp.float32),
        jnp.asarray(world, jnp.float32),
        SensorParams.from_config(SENSOR),
        jnp.float32(known),
    )
    assert np.isfinite(float(value))
    if known == 1.0:
        assert float(value) == 0.0
    for leaf in jax.tree.leaves(grads):
        assert np.all(np.isfinite(np.asarray(leaf))), case


def test_invariants_of_repeated_scans():
    """Known never decreases, the gain is >= 0 and at most the unknown cells, and a repeated scan
    from the same pose gains almost nothing."""
    rng = np.random.default_rng(5)
    occ = random_map(rng, 64)
    pose = random_poses(rng, occ, 1, 2.0)[0]
    belief = unknown_soft_belief(occ.shape)
    first, g1 = soft_mapping.expected_update(belief, occ, pose, SENSOR, RES)
    second, g2 = soft_mapping.expected_update(first, occ, pose, SENSOR, RES)
    assert 0.0 < float(g1) <= occ.size
    assert 0.0 <= float(g2) < 0.05 * float(g1)
    assert np.all(np.asarray(second.known) >= np.asarray(first.known) - 1e-7)
    assert np.all(np.abs(np.asarray(second.log_odds)) <= CFG.l_max)
    np.testing.assert_allclose(float(g1), float(np.sum(first.known)), rtol=1e-5)


def test_belief_round_trip():
    codes = np.array([[UNKNOWN, FREE], [OCCUPIED, FREE]], np.int8)
    soft = soft_mapping.from_belief(codes)
    np.testing.assert_array_equal(np.asarray(soft_mapping.to_belief(soft)), codes)


def test_one_compile_per_shape():
    params = SensorParams.from_config(SENSOR)

    @jax.jit
    @chex.assert_max_traces(n=1)
    def gain(world, pose):
        return expected_update_unchecked(
            unknown_soft_belief(world.shape), world, pose, params, SENSOR, RES, CFG
        )[1]

    world = jnp.zeros((24, 24))
    for x in (0.7, 1.1, 1.3):
        gain(world, jnp.array([x, 1.2, 0.1]))


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="must match"):
        soft_mapping.expected_update(
            unknown_soft_belief((5, 6)), np.zeros((5, 5)), [0.2, 0.2, 0.0], SENSOR, RES
        )
    with pytest.raises(ValueError, match="chord_scale"):
        SoftMapConfig(chord_scale=0.0)
