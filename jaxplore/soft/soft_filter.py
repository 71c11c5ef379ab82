"""A temperature-controlled soft filter layer and a one-decision surrogate objective for analysis.

The paper's filter layer (``jaxplore.sim.env.select``) turns the actor's weight ``w`` into a frontier:
``argmin_k  c_k(w) = w d_norm_k + (1 - w)(1 - g_norm_k)`` over the valid candidates. As a function
of ``w`` that choice is piecewise constant: its derivative is 0 almost everywhere and undefined
where the argmin switches, so nothing downstream of it can be differentiated with respect to ``w``.

The soft filter replaces the argmin by a softmin with temperature ``tau > 0``::

    pi_k(w, tau) = exp(-c_k / tau) / sum_{valid j} exp(-c_j / tau)      (invalid slots: 0)

As ``tau -> 0`` it puts all its mass on the hard choice (ties: shared among the tied slots, where
``select`` takes the lowest; tested), and it is smooth in ``w`` for every ``tau > 0``.

The **surrogate objective** of one decision is the expected normalised gain minus normalised
distance under that distribution::

    J(w, tau) = sum_k pi_k(w, tau) (g_norm_k - d_norm_k)

with the filter layer's own normalisation (``env.normalised_terms``, each term divided by its
largest valid value). ``surrogate_grad`` gives ``dJ/dw = -(1/tau) Cov_pi(c'_k, g_norm_k - d_norm_k)``
with ``c'_k = dc_k/dw = d_norm_k + g_norm_k - 1`` (computed by autodiff, checked against this formula).

What it can be used for:

- analysis: how sensitive one decision's trade-off between gain and travel is to ``w``, where the
  choice is about to flip (large ``|dJ/dw|`` at small ``tau``), which ``w`` maximises the
  one-step trade-off at a given temperature;
- a differentiable relaxation for experiments (e.g. a smoothed policy or a supervised / imitation
  signal on ``w``), and a sanity check of the actor's outputs against a greedy one-step choice.

What it cannot be used for:

- it is **not** the RL objective: the paper's reward (equation 6) depends on the whole episode
  (cumulative gains weighted by distances, a horizon), on how the map changes after the move, and
  on the next decisions; ``J`` looks at one decision with the current candidates only, and a
  ``w`` that maximises ``J`` greedily is not the optimal policy;
- the gradient is that of the *relaxed* choice: at ``tau -> 0`` it tends to 0 almost everywhere
  (the hard argmin is piecewise constant) and blows up at the switching points; its value depends
  on ``tau``, which has no counterpart in the paper's layer;
- the hard filter's gradient (``tau = 0``) is identically 0 where it exists, which is why A3C /
  A2C treat the filter layer as part of the environment and use the policy-gradient estimator
  instead of back-propagating through the choice.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

# The filter layer's normalisation lives in ``env`` (one place for the hard and the soft filter);
# ``soft_filter.normalised_terms`` is the same function.
from jaxplore.sim.env import filter_costs, normalised_terms
from jaxplore.sim.frontiers import Candidates
from jaxplore.validation import is_traced

_NEG = -1e30  # logit of an invalid slot (finite, so no inf - inf)


def soft_choice(candidates: Candidates, w: jax.Array, tau: jax.Array) -> jax.Array:
    """float32[K]: the softmin distribution over the candidates (0 on invalid slots; all 0 if none is valid).

    Args:
        candidates: ``Candidates`` (``valid bool[K]``, ``distance float32[K]`` m, ``gain float32[K]``).
        w: float32[], the actor's weight on distance, in [0, 1].
        tau: float32[] > 0, the temperature (in units of the cost, which lies in [0, 1]).
    """
    check_temperature(tau)
    valid = candidates.valid
    cost = jnp.where(valid, filter_costs(candidates, w), 0.0)
    logits = jnp.where(valid, -cost / tau, _NEG)
    shifted = logits - jax.lax.stop_gradient(jnp.max(logits))
    e = jnp.where(valid, jnp.exp(shifted), 0.0)
    return e / jnp.maximum(jnp.sum(e), 1e-30)


def surrogate_objective(candidates: Candidates, w: jax.Array, tau: jax.Array) -> jax.Array:
    """float32[]: ``J = sum_k pi_k (g_norm_k - d_norm_k)``, the expected one-step gain minus distance
    (normalised, each in [0, 1], so ``J`` in [-1, 1]) of the soft filter; 0 with no valid candidate."""
    d_norm, g_norm = normalised_terms(candidates)
    return jnp.sum(soft_choice(candidates, w, tau) * (g_norm - d_norm))


def surrogate_grad(candidates: Candidates, w: jax.Array, tau: jax.Array) -> jax.Array:
    """float32[]: ``dJ/dw`` (see the module docstring for what it means and what it does not)."""
    return jax.grad(surrogate_objective, argnums=1)(candidates, jnp.asarray(w, jnp.float32), tau)


def hard_objective(candidates: Candidates, w: jax.Array) -> jax.Array:
    """float32[]: ``g_norm - d_norm`` of the hard filter's
    choice (``env.select``); 0 with no valid candidate."""
    d_norm, g_norm = normalised_terms(candidates)
    k = jnp.argmin(filter_costs(candidates, w))
    return jnp.where(jnp.any(candidates.valid), (g_norm - d_norm)[k], 0.0)


def check_temperature(tau) -> None:
    """Raise ``ValueError`` unless ``tau`` is a positive finite number (call outside jit)."""
    if is_traced(tau):
        return
    t = np.asarray(tau, np.float64)
    if t.shape != () or not np.isfinite(t) or t <= 0:
        raise ValueError(f"temperature tau must be a positive finite scalar, got {tau!r}")
