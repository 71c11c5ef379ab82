"""The soft filter layer: its zero-temperature limit is the hard filter, its surrogate objective and
gradient match numpy references and finite differences, and bad temperatures are refused."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxplore.sim import env
from jaxplore.sim.frontiers import Candidates
from jaxplore.soft import soft_filter

# Jitted once for the many small calls below (eager dispatch of tiny ops dominates otherwise).
soft_choice = jax.jit(soft_filter.soft_choice)
surrogate = jax.jit(soft_filter.surrogate_objective)
surrogate_grad = jax.jit(soft_filter.surrogate_grad)
hard_objective = jax.jit(soft_filter.hard_objective)
select = jax.jit(env.select)
filter_costs = jax.jit(env.filter_costs)


def make_candidates(distance, gain, valid) -> Candidates:
    k = len(distance)
    valid = np.asarray(valid, bool)
    return Candidates(
        rc=jnp.zeros((k, 2), jnp.int32),
        valid=jnp.asarray(valid),
        size=jnp.asarray(np.where(valid, 10, 0), jnp.int32),
        gain=jnp.asarray(np.where(valid, gain, 0.0), jnp.float32),
        distance=jnp.asarray(np.where(valid, distance, np.inf), jnp.float32),
    )


def random_candidates(seed: int, k: int = 8) -> Candidates:
    rng = np.random.default_rng(seed)
    valid = rng.uniform(size=k) < 0.8
    valid[rng.integers(k)] = True
    return make_candidates(rng.uniform(0.5, 20.0, k), rng.uniform(0.0, 500.0, k), valid)


def numpy_terms(c: Candidates):
    """Plain numpy normalisation: each term over its largest valid value."""
    valid = np.asarray(c.valid)
    d = np.where(valid, np.asarray(c.distance), 0.0)
    g = np.where(valid, np.asarray(c.gain), 0.0)
    return (d / d.max() if d.max() > 0 else 0 * d), (g / g.max() if g.max() > 0 else 0 * g), valid


def numpy_objective_and_grad(c: Candidates, w: float, tau: float):
    d, g, valid = numpy_terms(c)
    cost = w * d + (1 - w) * (1 - g)
    logits = np.where(valid, -cost / tau, -np.inf)
    p = np.exp(logits - logits.max())
    p /= p.sum()
    v = g - d
    dc = d + g - 1.0  # d cost / d w
    j = np.sum(p * v)
    grad = -(np.sum(p * dc * v) - np.sum(p * dc) * np.sum(p * v)) / tau  # -Cov(dc, v) / tau
    return j, grad, p


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), w=st.floats(0.0, 1.0))
def test_zero_temperature_limit_is_the_hard_filter(seed, w):
    c = random_candidates(seed)
    costs = np.asarray(filter_costs(c, jnp.float32(w)))
    order = np.sort(costs[np.isfinite(costs)])
    if len(order) > 1 and order[1] - order[0] < 1e-3:
        return  # a near tie: the limit splits the mass (tested separately)
    hard = int(select(c, jnp.float32(w)))
    p = np.asarray(soft_choice(c, jnp.float32(w), 1e-5))
    assert int(np.argmax(p)) == hard
    assert p[hard] > 0.999
    j = float(surrogate(c, jnp.float32(w), 1e-5))
    assert j == pytest.approx(float(hard_objective(c, jnp.float32(w))), abs=1e-3)


def test_tie_splits_the_mass_in_the_limit():
    c = make_candidates([5.0, 5.0, 10.0], [100.0, 100.0, 10.0], [True, True, True])
    p = np.asarray(soft_choice(c, jnp.float32(0.5), 1e-6))
    np.testing.assert_allclose(p, [0.5, 0.5, 0.0], atol=1e-6)
    assert int(select(c, jnp.float32(0.5))) == 0


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("tau", [0.02, 0.1, 1.0])
def test_objective_and_gradient_match_numpy(seed, tau):
    c = random_candidates(seed)
    w = np.random.default_rng(seed + 100).uniform(0.05, 0.95)
    j_ref, g_ref, p_ref = numpy_objective_and_grad(c, w, tau)
    np.testing.assert_allclose(np.asarray(soft_choice(c, jnp.float32(w), tau)), p_ref, atol=1e-5)
    assert float(surrogate(c, jnp.float32(w), tau)) == pytest.approx(j_ref, abs=1e-5)
    assert float(surrogate_grad(c, w, tau)) == pytest.approx(g_ref, rel=1e-3, abs=1e-4)
    # and a central finite difference of the objective itself
    h = 1e-3
    fd = (float(surrogate(c, jnp.float32(w + h), tau)) - float(surrogate(c, jnp.float32(w - h), tau))) / (
        2 * h
    )
    assert float(surrogate_grad(c, w, tau)) == pytest.approx(fd, rel=2e-2, abs=2e-3)


def test_normalisation_matches_filter_costs():
    # One normalisation for the hard and the soft filter (env.normalised_terms), checked against
    # plain numpy, also where every gain is 0 and where no candidate is valid.
    assert soft_filter.normalised_terms is env.normalised_terms
    no_gain = make_candidates([1.0, 4.0, 2.0], [0.0, 0.0, 0.0], [True, True, False])
    none_valid = make_candidates([1.0, 4.0], [5.0, 3.0], [False, False])
    for c in [random_candidates(seed) for seed in range(5)] + [no_gain, none_valid]:
        d_norm, g_norm = soft_filter.normalised_terms(c)
        d_ref, g_ref, valid = numpy_terms(c)
        np.testing.assert_allclose(np.asarray(d_norm), d_ref, rtol=1e-6, atol=0)
        np.testing.assert_allclose(np.asarray(g_norm), g_ref, rtol=1e-6, atol=0)
        for w in (0.0, 0.3, 1.0):
            cost = np.where(valid, w * d_ref + (1 - w) * (1 - g_ref), np.inf)
            got = np.asarray(filter_costs(c, jnp.float32(w)))
            np.testing.assert_allclose(got, cost, rtol=1e-5, atol=1e-6)
    # Differentiable in the raw distances and gains, with finite gradients even where a maximum is 0.
    for c in (random_candidates(0), no_gain):

        def loss(d, g, c=c):
            d_norm, g_norm = soft_filter.normalised_terms(c.replace(distance=d, gain=g))
            return jnp.sum(d_norm**2 + g_norm)

        grads = jax.grad(loss, argnums=(0, 1))(c.distance, c.gain)
        assert all(np.all(np.isfinite(np.asarray(x))) for x in grads)


def test_hard_gradient_is_zero_almost_everywhere():
    """What the docstring says: the hard choice's objective is flat in w between switches, while
    the soft one has a gradient; at small tau it concentrates at the switching points."""
    c = random_candidates(3)
    ws = np.linspace(0.01, 0.99, 99)
    hard = np.array([float(hard_objective(c, jnp.float32(w))) for w in ws])
    assert np.mean(np.diff(hard) == 0.0) > 0.8  # piecewise constant
    grads = np.array([float(surrogate_grad(c, w, 0.05)) for w in ws])
    assert np.all(np.isfinite(grads)) and np.any(np.abs(grads) > 1e-3)


def test_no_valid_candidate_and_single_candidate():
    none = make_candidates([1.0, 2.0], [5.0, 6.0], [False, False])
    assert np.all(np.asarray(soft_choice(none, jnp.float32(0.5), 0.1)) == 0.0)
    assert float(surrogate(none, jnp.float32(0.5), 0.1)) == 0.0
    assert float(surrogate_grad(none, 0.5, 0.1)) == 0.0
    one = make_candidates([1.0, 2.0], [5.0, 6.0], [False, True])
    np.testing.assert_allclose(np.asarray(soft_choice(one, jnp.float32(0.5), 0.1)), [0.0, 1.0])
    assert float(surrogate_grad(one, 0.5, 0.1)) == pytest.approx(0.0, abs=1e-6)


def test_vmaps_over_a_batch_of_decisions():
    cs = [random_candidates(s) for s in range(4)]
    batch = jax.tree.map(lambda *x: jnp.stack(x), *cs)
    ws = jnp.linspace(0.1, 0.9, 4)
    got = jax.jit(jax.vmap(lambda c, w: surrogate_grad(c, w, 0.1)))(batch, ws)
    want = [float(surrogate_grad(c, float(w), 0.1)) for c, w in zip(cs, ws)]
    np.testing.assert_allclose(np.asarray(got), want, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("tau", [0.0, -1.0, float("nan"), float("inf")])
def test_bad_temperature_raises(tau):
    with pytest.raises(ValueError, match="temperature"):
        soft_filter.soft_choice(random_candidates(0), jnp.float32(0.5), tau)
