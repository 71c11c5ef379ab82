"""metrics.py against direct numpy transcriptions of equations (2) and (6) and hand-worked cases."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxplore.sim import metrics


def objective_loops(g, d, horizon):
    """Equation (2) written out with loops, exactly as printed in the paper."""
    n = len(g)
    total = 0.0
    for i in range(n):
        inner = 0.0
        for j in range(i + 1):
            inner += g[j]
        total += inner * d[i]
    return total + (horizon - sum(d)) * sum(g)


def reward_loops(g, d, horizon):
    denom = horizon * sum(g)
    return 0.0 if denom == 0 else objective_loops(g, d, horizon) / denom


episodes = st.integers(1, 12).flatmap(
    lambda n: st.tuples(
        # No subnormals: XLA on the CPU flushes them to zero, and gains are cell counts anyway.
        st.lists(st.floats(0, 500, width=32, allow_subnormal=False), min_size=n, max_size=n),
        st.lists(st.floats(0, 20, width=32, allow_subnormal=False), min_size=n, max_size=n),
        st.floats(0.5, 300, width=32),
    )
)


def test_hand_worked_case():
    # g = [10, 5], d = [2, 3], D_h = 10:
    #   G_1 = 10, G_2 = 15; sum_i G_i d_i = 10*2 + 15*3 = 65
    #   (D_h - sum d) * sum g = (10 - 5) * 15 = 75  ->  objective = 140
    #   reward = 140 / (10 * 15) = 0.9333...
    assert float(metrics.objective([10.0, 5.0], [2.0, 3.0], 10.0)) == pytest.approx(140.0)
    assert float(metrics.episode_reward([10.0, 5.0], [2.0, 3.0], 10.0)) == pytest.approx(140.0 / 150.0)
    # Past the horizon: D_h = 4 -> 65 + (4 - 5) * 15 = 50 (the negative term is kept).
    assert float(metrics.objective([10.0, 5.0], [2.0, 3.0], 4.0)) == pytest.approx(50.0)
    # Order matters: the same steps with the big gain last -> 5*2 + 15*3 + 75 = 130 < 140.
    assert float(metrics.objective([5.0, 10.0], [2.0, 3.0], 10.0)) == pytest.approx(130.0)


def test_all_gain_at_zero_distance_gives_reward_one():
    assert float(metrics.episode_reward([7.0, 0.0], [0.0, 0.0], 50.0)) == pytest.approx(1.0)


def test_zero_gain_gives_zero_reward_not_nan():
    assert float(metrics.episode_reward([0.0, 0.0], [1.0, 2.0], 10.0)) == 0.0
    assert float(metrics.episode_reward([3.0], [1.0], 0.0)) == 0.0
    assert float(metrics.normalised_objective([0.0], [1.0], 10.0)) == 0.0
    assert float(metrics.area_normalised_objective([1.0], [1.0], 10.0, 0.0)) == 0.0
    assert float(metrics.objective(np.zeros(0), np.zeros(0), 10.0)) == 0.0


@settings(max_examples=25, deadline=None)
@given(episodes)
def test_matches_loop_transcription(ep):
    g, d, horizon = ep
    want = objective_loops(np.float64(g), np.float64(d), horizon)
    got = float(metrics.objective(np.array(g), np.array(d), horizon))
    scale = max(1.0, abs(horizon) * sum(g) + sum(g) * sum(d))
    assert got == pytest.approx(want, abs=1e-5 * scale)
    want_r = reward_loops(np.float64(g), np.float64(d), horizon)
    assert float(metrics.episode_reward(np.array(g), np.array(d), horizon)) == pytest.approx(want_r, abs=1e-4)


@settings(max_examples=20, deadline=None)
@given(episodes, st.integers(0, 8), st.integers(0, 2**31 - 1))
def test_masked_equals_truncated(ep, pad, seed):
    g, d, horizon = (np.array(ep[0], np.float32), np.array(ep[1], np.float32), ep[2])
    rng = np.random.default_rng(seed)
    n = len(g) + pad
    mask = np.zeros(n, bool)
    mask[rng.permutation(n)[: len(g)]] = True  # real steps anywhere, not only a prefix
    gp, dp = rng.uniform(0, 999, n).astype(np.float32), rng.uniform(0, 99, n).astype(np.float32)
    gp[mask], dp[mask] = g, d  # garbage in the padded slots must not matter
    for fn in (metrics.objective, metrics.episode_reward, metrics.normalised_objective):
        assert float(fn(gp, dp, horizon, mask)) == pytest.approx(float(fn(g, d, horizon)), rel=1e-5, abs=1e-3)


def test_normalisations():
    g, d, h = [10.0, 5.0], [2.0, 3.0], 10.0
    assert float(metrics.normalised_objective(g, d, h)) == pytest.approx(
        float(metrics.episode_reward(g, d, h))
    )
    assert float(metrics.normalised_objective(g, d, h, total_gain=30.0)) == pytest.approx(140.0 / 300.0)
    assert float(metrics.area_normalised_objective(g, d, h, 1000.0)) == pytest.approx(140.0 / 10000.0)


def running_sums(g, d):
    """float32[N, 3]: the environment's bookkeeping after every step (``env.step``): D += d_i,
    G += g_i, then W += G d_i, as (W, D, G) rows, in float32 as the environment keeps them."""
    weighted = travelled = total = np.float32(0.0)
    rows = []
    for gi, di in zip(np.float32(g), np.float32(d)):
        travelled, total = np.float32(travelled + di), np.float32(total + gi)
        weighted = np.float32(weighted + total * di)
        rows.append((weighted, travelled, total))
    return np.array(rows, np.float32).reshape(-1, 3)


def test_running_sums_hand_worked():
    # The hand-worked episode above: after both steps W = 65, D = 5, G = 15 (D_h = 10).
    rows = running_sums([10.0, 5.0], [2.0, 3.0])
    np.testing.assert_array_equal(rows, [[20.0, 2.0, 10.0], [65.0, 5.0, 15.0]])
    assert float(metrics.objective_from_sums(*rows[-1], 10.0)) == pytest.approx(140.0)
    assert float(metrics.reward_from_sums(*rows[-1], 10.0)) == pytest.approx(140.0 / 150.0)
    assert float(metrics.reward_from_sums(0.0, 3.0, 0.0, 10.0)) == 0.0  # no gain: 0, not NaN
    assert float(metrics.reward_from_objective(140.0, 15.0, 10.0)) == pytest.approx(140.0 / 150.0)


@settings(max_examples=25, deadline=None)
@given(episodes)
def test_running_sum_forms_equal_the_per_step_forms(ep):
    """objective (2) and reward (6) from the running sums (the environment's) equal ``objective`` /
    ``episode_reward`` of the steps so far, after every step of random episodes."""
    g, d, horizon = (np.array(ep[0], np.float32), np.array(ep[1], np.float32), ep[2])
    rows = running_sums(g, d)
    from_sums = np.asarray(metrics.objective_from_sums(rows[:, 0], rows[:, 1], rows[:, 2], horizon))
    rewards = np.asarray(metrics.reward_from_sums(rows[:, 0], rows[:, 1], rows[:, 2], horizon))
    for i in range(len(g)):
        want = float(metrics.objective(g[: i + 1], d[: i + 1], horizon))
        scale = max(1.0, abs(horizon) * float(np.sum(g)) + float(np.sum(g)) * float(np.sum(d)))
        assert float(from_sums[i]) == pytest.approx(want, abs=1e-5 * scale)
        want_r = float(metrics.episode_reward(g[: i + 1], d[: i + 1], horizon))
        assert float(rewards[i]) == pytest.approx(want_r, abs=1e-4)


@settings(max_examples=25, deadline=None)
@given(episodes, st.integers(0, 5000))
def test_dense_terms_sum_to_the_area_normalised_objective(ep, explorable):
    g, d, horizon = (np.array(ep[0], np.float32), np.array(ep[1], np.float32), ep[2])
    travelled_after = np.cumsum(d, dtype=np.float32)
    terms = np.asarray(metrics.dense_term(g, d, travelled_after, horizon, np.int32(explorable)))
    assert terms.dtype == np.float32 and terms.shape == g.shape
    want = float(metrics.area_normalised_objective(g, d, horizon, max(explorable, 1)))
    area = max(1.0, abs(horizon) * float(np.sum(g)) + float(np.sum(g)) * float(np.sum(d)))
    scale = area / (horizon * max(explorable, 1))
    assert float(np.sum(terms, dtype=np.float64)) == pytest.approx(want, abs=1e-5 * scale)
    # By hand: 10 cells revealed after 30 m of a 50 m horizon, in a world of 200 explorable cells.
    by_hand = 10.0 * 20.0 / (50.0 * 200.0)
    assert float(metrics.dense_term(10.0, 5.0, 35.0, 50.0, 200)) == pytest.approx(by_hand)


def test_jit_and_vmap_match_loop():
    rng = np.random.default_rng(3)
    b, n = 6, 9
    g = rng.uniform(0, 100, (b, n)).astype(np.float32)
    d = rng.uniform(0, 5, (b, n)).astype(np.float32)
    h = rng.uniform(10, 60, b).astype(np.float32)
    mask = np.arange(n)[None, :] < rng.integers(1, n + 1, b)[:, None]
    batched = jax.jit(jax.vmap(metrics.episode_reward))(g, d, h, mask)
    for k in range(b):
        m = mask[k]
        want = reward_loops(np.float64(g[k][m]), np.float64(d[k][m]), float(h[k]))
        assert float(batched[k]) == pytest.approx(want, rel=1e-5)
    obj = jax.jit(jax.vmap(metrics.objective))(g, d, h, mask)
    assert obj.shape == (b,)


# --- coverage curves ------------------------------------------------------------------------------


def test_distance_to_coverage_hand_worked():
    d = [0.0, 2.0, 5.0, 9.0]
    c = [0.1, 0.5, 0.8, 0.96]
    # 0.5 is met exactly at point 1 -> 2.0; 0.65 is halfway from 0.5 (2 m) to 0.8 (5 m) -> 3.5 m;
    # 0.9 -> 5 + (0.9 - 0.8) / (0.96 - 0.8) * 4 = 7.5 m; 0.99 never -> inf; 0.05 at the start -> 0.
    assert float(metrics.distance_to_coverage(d, c, 0.5)) == pytest.approx(2.0)
    assert float(metrics.distance_to_coverage(d, c, 0.65)) == pytest.approx(3.5)
    assert float(metrics.distance_to_coverage(d, c, 0.9)) == pytest.approx(7.5)
    assert math.isinf(float(metrics.distance_to_coverage(d, c, 0.99)))
    assert float(metrics.distance_to_coverage(d, c, 0.05)) == 0.0


def test_distance_to_coverage_ignores_padding():
    d = [0.0, 2.0, 5.0, 123.0, 456.0]
    c = [0.1, 0.5, 0.8, 1.0, 1.0]
    mask = [True, True, True, False, False]
    assert math.isinf(float(metrics.distance_to_coverage(d, c, 0.9, mask)))
    assert float(metrics.distance_to_coverage(d, c, 0.65, mask)) == pytest.approx(3.5)


@settings(max_examples=20, deadline=None)
@given(st.integers(2, 15), st.floats(0.0, 1.0), st.integers(0, 2**31 - 1))
def test_distance_to_coverage_against_numpy(n, level, seed):
    rng = np.random.default_rng(seed)
    d = np.cumsum(rng.uniform(0.1, 3.0, n))
    c = np.sort(rng.uniform(0, 1, n))
    got = float(metrics.distance_to_coverage(d, c, level))
    idx = np.nonzero(c >= np.float32(level))[0]
    if len(idx) == 0:
        assert math.isinf(got)
        return
    i = idx[0]
    want = d[0] if i == 0 else np.interp(level, c[i - 1 : i + 1], d[i - 1 : i + 1])
    assert got == pytest.approx(want, rel=1e-4, abs=1e-4)


def test_resample_coverage():
    d = [0.0, 2.0, 2.0, 6.0, 6.0, 6.0]  # a zero-length step and a padded tail repeat distances
    c = [0.0, 0.4, 0.5, 0.9, 0.9, 0.9]
    grid = metrics.distance_grid(8.0, 5)  # 0, 2, 4, 6, 8
    got = np.asarray(metrics.resample_coverage(d, c, grid))
    # at 2 m the later (higher) value holds; 4 m is halfway between 0.5 and 0.9; beyond the end 0.9.
    np.testing.assert_allclose(got, [0.0, 0.5, 0.7, 0.9, 0.9], atol=1e-6)
    assert np.all(np.isfinite(got))
    masked = metrics.resample_coverage([0.0, 2.0, 6.0, 99.0], [0.0, 0.4, 0.9, 1.0], grid, [1, 1, 1, 0])
    np.testing.assert_allclose(np.asarray(masked), [0.0, 0.4, 0.65, 0.9, 0.9], atol=1e-6)


def test_coverage_helpers_jit_vmap():
    rng = np.random.default_rng(0)
    d = np.cumsum(rng.uniform(0.1, 2, (4, 10)), axis=1).astype(np.float32)
    c = np.sort(rng.uniform(0, 1, (4, 10)), axis=1).astype(np.float32)
    grid = jnp.linspace(0, 20, 7)
    out = jax.jit(jax.vmap(metrics.distance_to_coverage, in_axes=(0, 0, None)))(d, c, 0.5)
    for k in range(4):
        assert float(out[k]) == pytest.approx(float(metrics.distance_to_coverage(d[k], c[k], 0.5)))
    curves = jax.jit(jax.vmap(metrics.resample_coverage, in_axes=(0, 0, None)))(d, c, grid)
    assert curves.shape == (4, 7)
    np.testing.assert_allclose(np.asarray(curves[2]), np.interp(np.asarray(grid), d[2], c[2]), atol=1e-6)


def test_distance_grid_rejects_bad_input():
    with pytest.raises(ValueError, match="n_points"):
        metrics.distance_grid(10.0, 1)
    with pytest.raises(ValueError, match="max_distance"):
        metrics.distance_grid(0.0, 10)
