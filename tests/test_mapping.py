"""The belief update, against a plain numpy grid walk, and its invariants."""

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
from jaxplore.sim import lidar, mapping
from jaxplore.sim.grid import FREE, OCCUPIED, UNKNOWN, unknown_belief

RES = 0.1
SHORT = SensorConfig.hokuyo_urg04lx(decimation=4, range_max_m=3.0)  # 171 beams; window 63 cells
RING = SensorConfig.lidar_360(n_beams=180, range_max_m=2.0, mount_x_m=0.07, mount_y_m=-0.03)
N = 96  # cells a side: the 63-cell window moves and is clamped at the edges


# ---------------------------------------------------------------- plain numpy reference


def random_map(rng, n=N, density=0.03, boxes=10):
    occ = rng.random((n, n)) < density
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    for _ in range(boxes):
        r, c = rng.integers(0, n - 4, 2)
        h, w = rng.integers(1, 9, 2)
        occ[r : r + h, c : c + w] = True
    return occ


def random_free_pose(rng, occ, res=RES):
    return reference_rays.random_free_pose(rng, occ, res)


def walk(pose, sensor, res=RES):
    """Per beam, the cells a float64 Amanatides-Woo walk enters within range, in order.

    Yields ``(cells, entry, corner)`` lists per beam: entry distance (cells) and the distance of
    the entry point from the nearest grid corner. The origin gets the simulator's 2 mm nudge.
    """
    o = reference_rays.sensor_origin_cells(pose, sensor, res)
    reach = sensor.range_max_m / res
    out = []
    for a in pose[2] + sensor.beam_angles().astype(np.float64):
        d = np.array([math.cos(a), math.sin(a)])
        cell = np.floor(o).astype(int)
        step = np.where(d >= 0, 1, -1)
        with np.errstate(divide="ignore"):
            t_max = np.where(d != 0, (np.where(d >= 0, cell + 1, cell) - o) / d, np.inf)
            t_delta = np.where(d != 0, 1 / np.abs(d), np.inf)
        cells, entry, corner = [(int(cell[1]), int(cell[0]))], [0.0], [np.inf]
        while True:
            axis = int(np.argmin(t_max))
            t = t_max[axis]
            if t > reach:
                break
            p = o + t * d
            cell[axis] += step[axis]
            t_max[axis] += t_delta[axis]
            cells.append((int(cell[1]), int(cell[0])))
            entry.append(t)
            corner.append(abs(p[1 - axis] - round(p[1 - axis])))
        out.append((cells, np.array(entry), np.array(corner)))
    return out


def reference_marks(shape, walked, ranges, sensor, res=RES, slack=1e-3, corner_tol=0.0):
    """(free, occupied) bool masks one scan gives by the documented rule, in float64.

    ``walked`` is ``walk(pose, sensor)``; ``slack`` and ``corner_tol`` (cells) loosen or tighten
    the rule where float32 rounding may decide.
    """
    free = np.zeros(shape, bool)
    occupied = np.zeros(shape, bool)
    reach_max = sensor.range_max_m / res
    valid_any = False
    for (cells, entry, corner), r in zip(walked, np.asarray(ranges, np.float64)):
        if np.isnan(r) or r < sensor.range_min_m:
            continue
        valid_any = True
        no_return = r > sensor.range_max_m
        reach = reach_max if no_return else r / res
        for (row, col), t, cd in zip(cells[1:], entry[1:], corner[1:]):
            if t < reach - slack and cd >= corner_tol and 0 <= row < shape[0] and 0 <= col < shape[1]:
                free[row, col] = True
        if not no_return:
            last = [cell for cell, t in zip(cells, entry) if t <= reach + 1e-3][-1]
            if 0 <= last[0] < shape[0] and 0 <= last[1] < shape[1]:
                occupied[last] = True
    if valid_any:
        row, col = cells[0]
        if 0 <= row < shape[0] and 0 <= col < shape[1]:
            free[row, col] = True
    return free & ~occupied, occupied


# ---------------------------------------------------------------- shared compiled functions

_scan = jax.jit(lidar.scan_unchecked, static_argnames=("sensor", "resolution"))
_integrate = jax.jit(mapping.integrate_scan_unchecked, static_argnames=("sensor", "resolution"))
_fused = jax.jit(mapping.scan_and_integrate, static_argnames=("sensor", "resolution"))


def assert_same_marks(belief, pose, ranges, sensor):
    walked = walk(pose, sensor)
    free_loose, occ_ref = reference_marks(belief.shape, walked, ranges, sensor, slack=0.5e-3)
    free_strict, _ = reference_marks(belief.shape, walked, ranges, sensor, slack=2e-3, corner_tol=1e-3)
    occ = belief == OCCUPIED
    free = belief == FREE
    differ = occ != occ_ref
    assert differ.sum() <= max(1, occ_ref.sum() // 500), (differ.sum(), occ_ref.sum())
    ok = ~differ
    assert np.all(free[ok] <= free_loose[ok])  # marks only cells the beams pass through
    assert np.all(free_strict[ok] <= free[ok])  # and every one of them but rounding cases
    assert free_strict.sum() > 0.97 * free_loose.sum()
    assert np.all((belief == UNKNOWN) | free | occ)


def test_scan_ranges_mark_the_reference_cells():
    rng = np.random.default_rng(0)
    for i in range(4):
        occ = random_map(rng)
        pose = random_free_pose(rng, occ)
        if i == 0:  # near a corner of the grid: the window is clamped
            occ[1:4, 1:4] = False
            pose = np.array([0.15, 0.25, 0.7], np.float32)
        sensor = SHORT if i % 2 else RING
        ranges = np.asarray(_scan(jnp.asarray(occ), jnp.asarray(pose), sensor, RES))
        belief, gain = _integrate(
            unknown_belief(occ.shape), jnp.asarray(pose), jnp.asarray(ranges), sensor, RES
        )
        belief = np.asarray(belief)
        assert_same_marks(belief, pose, ranges, sensor)
        assert int(gain) == np.sum(belief != UNKNOWN)


def test_grid_smaller_than_the_window():
    rng = np.random.default_rng(2)
    occ = random_map(rng, n=24, density=0.05, boxes=2)
    pose = random_free_pose(rng, occ)
    ranges = np.asarray(_scan(jnp.asarray(occ), jnp.asarray(pose), SHORT, RES))
    belief, gain = _integrate(unknown_belief(occ.shape), jnp.asarray(pose), jnp.asarray(ranges), SHORT, RES)
    assert_same_marks(np.asarray(belief), pose, ranges, SHORT)
    assert not np.any((np.asarray(belief) == FREE) & occ)


def test_arbitrary_ranges_mark_the_reference_cells():
    """Ranges as a real laser gives them: anywhere inside cells, with every REP 117 code."""
    rng = np.random.default_rng(1)
    for _ in range(3):
        pose = np.array([rng.uniform(1, 8.5), rng.uniform(1, 8.5), rng.uniform(-3, 3)], np.float32)
        ranges = rng.uniform(0.0, 3.3, SHORT.num_beams).astype(np.float32)
        codes = rng.random(SHORT.num_beams)
        ranges[codes < 0.05] = np.nan
        ranges[(codes >= 0.05) & (codes < 0.1)] = np.inf
        ranges[(codes >= 0.1) & (codes < 0.13)] = -np.inf
        ranges[(codes >= 0.13) & (codes < 0.16)] = 0.01  # below range_min
        belief, _ = _integrate(unknown_belief((N, N)), jnp.asarray(pose), jnp.asarray(ranges), SHORT, RES)
        assert_same_marks(np.asarray(belief), pose, ranges, SHORT)


# ---------------------------------------------------------------- invariants

POSES_ON_THE_LATTICE = st.tuples(st.integers(12, 84), st.integers(12, 84), st.integers(-8, 8))


@settings(max_examples=12, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(0.0, 0.3), POSES_ON_THE_LATTICE)
def test_a_truly_occupied_cell_is_never_marked_free(seed, density, lattice):
    """Noise-free scans, including poses exactly on cell corners and beams along grid diagonals."""
    rng = np.random.default_rng(seed)
    occ = random_map(rng, density=density)
    col, row, eighth = lattice
    occ[row - 1 : row + 1, col - 1 : col + 1] = False
    poses = [np.array([col * RES, row * RES, eighth * math.pi / 4], np.float32)] + [
        random_free_pose(rng, occ) for _ in range(3)
    ]
    for sensor in (SHORT, RING):
        belief = unknown_belief(occ.shape)
        fused = unknown_belief(occ.shape)
        for pose in poses:
            ranges = _scan(jnp.asarray(occ), jnp.asarray(pose), sensor, RES)
            belief, _ = _integrate(belief, jnp.asarray(pose), ranges, sensor, RES)
            fused, _, _ = _fused(jnp.asarray(occ), fused, jnp.asarray(pose), sensor, RES)
        assert not np.any((np.asarray(belief) == FREE) & occ)
        np.testing.assert_array_equal(belief, fused)


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_gain_is_the_change_in_known_cells(seed):
    rng = np.random.default_rng(seed)
    belief = unknown_belief((N, N))
    for _ in range(4):
        pose = np.array([rng.uniform(0, 9.6), rng.uniform(0, 9.6), rng.uniform(-3, 3)], np.float32)
        ranges = np.where(
            rng.random(SHORT.num_beams) < 0.2, np.nan, rng.uniform(0.0, 3.5, SHORT.num_beams)
        ).astype(np.float32)
        before = int(mapping.count_known(belief))
        new, gain = _integrate(belief, jnp.asarray(pose), jnp.asarray(ranges), SHORT, RES)
        assert int(gain) == int(mapping.count_known(new)) - before
        # OCCUPIED > FREE > UNKNOWN: known cells never become unknown, occupied ones stay occupied.
        assert np.all(np.asarray(new) >= np.asarray(belief))
        belief = new


def test_invalid_beams_change_nothing():
    belief = unknown_belief((N, N)).at[40:45, 40:45].set(FREE)
    pose = jnp.array([4.25, 4.25, 0.3])
    ranges = jnp.array([np.nan, -np.inf, 0.0, 0.01] * 42 + [np.nan] * 3, jnp.float32)
    new, gain = _integrate(belief, pose, ranges, SHORT, RES)
    np.testing.assert_array_equal(new, belief)
    assert int(gain) == 0


def test_no_return_beams_clear_up_to_the_range_limit_and_mark_nothing_occupied():
    pose = np.array([4.85, 4.85, 0.0], np.float32)
    for value in (np.inf, 3.5):  # +inf and beyond range_max are both "no return"
        ranges = jnp.full((SHORT.num_beams,), value, jnp.float32)
        belief, gain = _integrate(unknown_belief((N, N)), jnp.asarray(pose), ranges, SHORT, RES)
        belief = np.asarray(belief)
        assert not np.any(belief == OCCUPIED)
        free = np.argwhere(belief == FREE)
        centres = (free[:, ::-1] + 0.5) * RES
        assert np.max(np.hypot(*(centres - pose[:2]).T)) <= SHORT.range_max_m + RES
        for angle in SHORT.beam_angles()[::17]:
            x, y = pose[:2] + (SHORT.range_max_m - 0.5 * RES) * np.array([math.cos(angle), math.sin(angle)])
            assert belief[int(y / RES), int(x / RES)] == FREE
        assert int(gain) == len(free)


def test_hits_mark_the_cell_they_end_in_and_occupied_cells_stay_occupied():
    occ = np.zeros((N, N), bool)
    occ[:, 60] = True  # the wall's face at x = 6.0 m
    pose = jnp.array([4.05, 4.05, 0.0])
    ranges = _scan(jnp.asarray(occ), pose, SHORT, RES)
    belief, _ = _integrate(unknown_belief((N, N)), pose, ranges, SHORT, RES)
    belief = np.asarray(belief)
    assert np.all(belief[35:46, 60] == OCCUPIED)
    assert np.all(belief[40, 41:60] == FREE)
    assert np.all(belief[:, 61:] == UNKNOWN)  # nothing behind the wall
    # A beam later ending beyond an occupied cell does not clear it.
    across = jnp.full((SHORT.num_beams,), np.inf, jnp.float32)
    again, _ = _integrate(jnp.asarray(belief), jnp.array([3.05, 4.05, 0.0]), across, SHORT, RES)
    assert np.all(np.asarray(again)[35:46, 60] == OCCUPIED)


def test_known_mask_and_count_known():
    belief = jnp.array([[UNKNOWN, FREE], [OCCUPIED, UNKNOWN]], jnp.int8)
    np.testing.assert_array_equal(mapping.known_mask(belief), [[False, True], [True, False]])
    assert int(mapping.count_known(belief)) == 2
    assert int(mapping.count_known(unknown_belief((200, 150)).at[0:130, 0:7].set(FREE))) == 130 * 7


# ---------------------------------------------------------------- batching and compilation


def _batch(rng, b):
    occs = np.stack([random_map(rng, density=0.02, boxes=5) for _ in range(b)])
    poses = np.stack([random_free_pose(rng, o) for o in occs])
    beliefs = np.stack([np.asarray(unknown_belief((N, N)))] * b)
    beliefs[:, :10, :10] = FREE
    return occs, poses, beliefs


_vmapped_integrate = jax.jit(jax.vmap(lambda b, p, r: mapping.integrate_scan(b, p, r, SHORT, RES)))


def test_a_vmapped_loop_traces_the_batched_scan_once(monkeypatch):
    """A vmapped ``while_loop`` of scans (as a drive inside a vmapped episode) calls the hand-batched
    rule on every pass of its batching fixed point; the batch is traced once, not once a pass, and
    the loop's beliefs equal a Python loop of single scans."""
    calls = []
    real = mapping._scan_integrate_chunk

    def counting(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(mapping, "_scan_integrate_chunk", counting)
    sensor = SensorConfig.lidar_360(n_beams=17, range_max_m=1.3)  # a shape no other test traces
    rng = np.random.default_rng(11)
    occ = jnp.asarray(random_map(rng, n=24, boxes=2))
    poses = jnp.asarray([random_free_pose(rng, np.asarray(occ)) for _ in range(3)], jnp.float32)

    def drive(pose):
        def body(c):
            i, belief = c
            moved = pose + jnp.stack([0.05 * i, 0.0, 0.0])
            belief, _, _ = mapping.scan_and_integrate(occ, belief, moved, sensor, RES)
            return i + 1, belief

        return jax.lax.while_loop(lambda c: c[0] < 3, body, (jnp.float32(0), unknown_belief((24, 24))))[1]

    got = jax.jit(jax.vmap(drive))(poses)
    assert len(calls) == 2, f"the scan batch was traced {len(calls)} times"  # one scan, one batch
    for pose, belief in zip(poses, got):
        want = unknown_belief((24, 24))
        for i in range(3):
            want, _, _ = mapping.scan_and_integrate(
                occ, want, pose + jnp.asarray([0.05 * i, 0.0, 0.0]), sensor, RES
            )
        np.testing.assert_array_equal(np.asarray(belief), np.asarray(want))


def test_vmap_equals_a_loop():
    rng = np.random.default_rng(5)
    occs, poses, beliefs = _batch(rng, 9)  # not a multiple of the chunk size
    keys = jax.random.split(jax.random.key(0), 9)
    noisy = SensorConfig.hokuyo_urg04lx(decimation=4, range_max_m=3.0, noise_std_m=0.03, dropout_prob=0.1)
    ranges = np.stack(
        [
            np.asarray(_scan(jnp.asarray(o), jnp.asarray(p), noisy, RES, k))
            for o, p, k in zip(occs, poses, keys)
        ]
    )
    out, gains = _vmapped_integrate(beliefs, poses, ranges)
    for i in range(9):
        one, gain = _integrate(
            jnp.asarray(beliefs[i]), jnp.asarray(poses[i]), jnp.asarray(ranges[i]), SHORT, RES
        )
        np.testing.assert_array_equal(out[i], one)
        assert int(gains[i]) == int(gain)
    # The fused path with per-world grids and keys gives the same ranges (to float32 rounding: it
    # is compiled differently) and beliefs as the loop.
    fused = jax.jit(jax.vmap(lambda o, b, p, k: mapping.scan_and_integrate(o, b, p, noisy, RES, k)))
    f_out, f_gains, f_ranges = fused(occs, beliefs, poses, keys)
    np.testing.assert_allclose(f_ranges, ranges, rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(f_out, out)
    np.testing.assert_array_equal(f_gains, gains)


def test_vmap_with_shared_world_unbatched_belief_and_nested_batches():
    rng = np.random.default_rng(6)
    occs, poses, _ = _batch(rng, 6)
    world = occs[0]
    poses = np.stack([random_free_pose(rng, world) for _ in range(6)])
    belief = unknown_belief((N, N))
    shared = jax.jit(jax.vmap(lambda p: mapping.scan_and_integrate(world, belief, p, SHORT, RES), in_axes=0))
    out, gains, ranges = shared(poses)
    nested = jax.jit(jax.vmap(jax.vmap(lambda p: mapping.scan_and_integrate(world, belief, p, SHORT, RES))))
    n_out, n_gains, _ = nested(poses.reshape(2, 3, 3))
    for i in range(6):
        one, gain, r = _fused(jnp.asarray(world), belief, jnp.asarray(poses[i]), SHORT, RES)
        np.testing.assert_array_equal(out[i], one)
        np.testing.assert_allclose(ranges[i], r, rtol=1e-5, atol=1e-6)
        np.testing.assert_array_equal(n_out.reshape(6, N, N)[i], one)
        assert int(n_gains.reshape(6)[i]) == int(gain) == int(gains[i])


@pytest.mark.skipif(not hasattr(jax, "shard_map"), reason="jax.shard_map not available")
def test_works_inside_shard_map():
    """As in data-parallel training: each device runs the vmapped update on its shard."""
    from jax.sharding import Mesh, PartitionSpec

    rng = np.random.default_rng(8)
    occs, poses, beliefs = _batch(rng, 3)
    mesh = Mesh(np.array(jax.devices()[:1]), ("b",))
    spec = PartitionSpec("b")
    step = jax.vmap(lambda o, b, p: mapping.scan_and_integrate(o, b, p, SHORT, RES)[:2])
    sharded = jax.jit(jax.shard_map(step, mesh=mesh, in_specs=(spec,) * 3, out_specs=(spec, spec)))
    out, gains = sharded(occs, beliefs, poses)
    for i in range(3):
        one, gain, _ = _fused(
            jnp.asarray(occs[i]), jnp.asarray(beliefs[i]), jnp.asarray(poses[i]), SHORT, RES
        )
        np.testing.assert_array_equal(out[i], one)
        assert int(gains[i]) == int(gain)


def test_one_compile_per_shape():
    @jax.jit
    @chex.assert_max_traces(n=1)
    def step(occ, belief, pose):
        ranges = lidar.scan(occ, pose, SHORT, RES)
        return mapping.integrate_scan(belief, pose, ranges, SHORT, RES)

    rng = np.random.default_rng(7)
    belief = unknown_belief((N, N))
    for _ in range(3):
        occ = random_map(rng)
        belief, _ = step(jnp.asarray(occ), belief, jnp.asarray(random_free_pose(rng, occ)))


# ---------------------------------------------------------------- bad input


def test_bad_input_is_a_clear_value_error():
    belief = unknown_belief((40, 40))
    good = (belief, np.array([1.0, 1.0, 0.0], np.float32), np.ones(SHORT.num_beams, np.float32))
    cases = [
        ((belief, good[1], np.ones(SHORT.num_beams - 1, np.float32)), "ranges must have shape"),
        ((belief, np.array([9.0, 1.0, 0.0], np.float32), good[2]), "outside the map"),
        ((unknown_belief((40, 30)), good[1], good[2]), "square"),
        ((np.zeros((40, 40), np.int32), good[1], good[2]), "int8"),
        ((np.zeros((0, 0), np.int8), good[1], good[2]), "empty"),
    ]
    for args, match in cases:
        with pytest.raises(ValueError, match=match):
            mapping.integrate_scan(*args, SHORT, RES)
    with pytest.raises(ValueError, match="resolution"):
        mapping.integrate_scan(*good, SHORT, 0.0)
    mapping.integrate_scan(*good, SHORT, RES)  # and the good case passes
