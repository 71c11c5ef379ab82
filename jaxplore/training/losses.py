"""The actor-critic losses of the paper (eqs. 3-5), shared by A2C and A3C.

For a rollout of ``T`` decisions in ``B`` environments the n-step return of step ``i`` is

    R_i = sum_{j=0}^{k-1} gamma^j r_{i+j} + gamma^k V(s_{i+k})

where ``k`` runs to the end of the rollout or to the end of the episode, whichever is first: at a
step that ends its episode nothing is bootstrapped; after the last collected step the return is
bootstrapped with V of the state that follows it. The advantage (eq. 5) is ``A_i = R_i - V(s_i)``.

Losses (means over the valid steps of the T * B; a step is invalid where its environment had
already finished its episode and waits, frozen, for the reset at the end of the rollout):
    policy  = -log pi(a_i | s_i) * stop_gradient(A_i)        (gradient = eq. 3)
    value   = 0.5 * (stop_gradient(R_i) - V(s_i))^2          (gradient = eq. 4: -A_i grad V)
    entropy = H[pi(. | s_i)]                                 (a bonus: subtracted)
    total   = policy + value_coef * value - entropy_coef * entropy

Other advantages for the policy term (``TrainConfig.advantage``; the value loss keeps its own
target):

- ``gae``: the generalised advantage estimate (Schulman et al. 2016),
  ``A_i = sum_j (gamma lambda)^j delta_{i+j}`` with ``delta_i = r_i + gamma V(s_{i+1}) - V(s_i)``,
  cut at episode ends as the n-step return is; the value target is ``A_i + V(s_i)``. lambda = 1
  gives the n-step advantage ``R_i - V(s_i)``, lambda = 0 the one-step TD error.
- ``group``: a critic-free, leave-one-out baseline (RLOO, Kool et al. 2019) over ``G`` environments
  that play the same world from the same start: ``A_i^e = R_i^e - mean_{e' != e} R_i^{e'}`` (the
  other members' returns at the same step index), optionally divided by the group's std. The
  world-to-world variance of the return cancels, as it does not with a learned V.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def n_step_returns(rewards: jax.Array, dones: jax.Array, last_value: jax.Array, gamma: float) -> jax.Array:
    """float32[T, B] n-step returns from rewards float32[T, B], dones bool[T, B], last_value float32[B].

    ``dones[i]`` is True where step ``i`` ended its episode (then ``R_i = r_i``).
    """

    def back(next_return, x):
        r, d = x
        ret = r + gamma * jnp.where(d, 0.0, next_return)
        return ret, ret

    _, returns = jax.lax.scan(back, last_value, (rewards, dones), reverse=True)
    return returns


def gae(
    rewards: jax.Array, values: jax.Array, dones: jax.Array, last_value: jax.Array, gamma: float, lam: float
) -> jax.Array:
    """float32[T, B] generalised advantages from rewards, V(s) float32[T, B], dones bool[T, B] and
    last_value float32[B] (V of the state after the last step).

    The conventions of ``n_step_returns``: where ``dones[i]`` nothing is bootstrapped past step
    ``i`` (neither V(s_{i+1}) nor later deltas); the last step bootstraps with ``last_value``.
    ``values`` should be held fixed (``stop_gradient``) by the caller.
    """

    def back(nxt, x):
        next_value, next_adv = nxt
        r, v, d = x
        keep = jnp.where(d, 0.0, 1.0)
        delta = r + gamma * keep * next_value - v
        adv = delta + gamma * lam * keep * next_adv
        return (v, adv), adv

    init = (last_value, jnp.zeros_like(last_value))
    _, adv = jax.lax.scan(back, init, (rewards, values, dones), reverse=True)
    return adv


GROUP_STD_EPS = 1e-6
"""Added to a group's std before dividing by it (``group_advantages(normalise=True)``)."""


def group_advantages(
    returns: jax.Array,
    valid: jax.Array,
    group_size: int,
    fallback: jax.Array | None = None,
    normalise: bool = False,
) -> jax.Array:
    """float32[T, B] leave-one-out (RLOO) advantages of returns float32[T, B] over groups.

    Environments ``[g G, (g + 1) G)`` form group ``g`` (``G = group_size`` divides ``B``); step
    index ``i`` of every member is the same decision of its episode (the members start together).
    At step ``i`` the baseline of member ``e`` is the mean of ``returns[i]`` over the *other*
    members still running there (``valid``); members whose episode already ended are left out
    (their return 0 would pull the baseline down for the members still running). The baseline never
    uses ``e``'s own episode, and the members' episodes are independent given the world, so
    ``E[grad log pi * A]`` is the policy gradient: unbiased. Where no other member runs, the
    baseline is ``fallback[i, e]`` (e.g. the critic's V(s), a state-only baseline, also unbiased),
    or 0 without one. Where every member runs, the advantages of a group sum to 0 at each step.

    ``normalise``: divide by the std of the running members' returns (population std, plus
    ``GROUP_STD_EPS``; not where ``e`` runs alone). It rescales each group and step (as GRPO does);
    the scale uses ``e``'s own return, so it is not strictly unbiased. Invalid steps get 0.
    """
    t, b = returns.shape
    if group_size < 1 or b % group_size:
        raise ValueError(f"group_size ({group_size}) must be >= 1 and divide the batch ({b})")
    shape = (t, b // group_size, group_size)
    r = jnp.where(valid, returns, 0.0).reshape(shape)
    v = valid.reshape(shape).astype(returns.dtype)
    total, count = jnp.sum(r, -1, keepdims=True), jnp.sum(v, -1, keepdims=True)
    others = count - v
    baseline = (total - r) / jnp.maximum(others, 1.0)
    fb = (
        jnp.zeros(shape, returns.dtype)
        if fallback is None
        else jax.lax.stop_gradient(fallback).reshape(shape)
    )
    adv = r - jnp.where(others > 0, baseline, fb)
    if normalise:
        mean = total / jnp.maximum(count, 1.0)
        var = jnp.sum(v * jnp.square(r - mean), -1, keepdims=True) / jnp.maximum(count, 1.0)
        # A member running alone has no spread to divide by (its std is 0): it keeps its scale.
        adv = adv / jnp.where(count >= 2, jnp.sqrt(var) + GROUP_STD_EPS, 1.0)
    return jnp.where(valid, adv.reshape(t, b), 0.0)


def masked_mean(x: jax.Array, mask: jax.Array | None) -> jax.Array:
    """Mean of ``x`` over the True entries of ``mask`` (all entries when None); 0 for none.

    ``where`` rather than a product, so NaN in an excluded entry cannot leak in."""
    if mask is None:
        return jnp.mean(x)
    return jnp.sum(jnp.where(mask, x, 0.0)) / jnp.maximum(jnp.sum(mask), 1)


def actor_critic_loss(
    log_prob: jax.Array,
    entropy: jax.Array,
    values: jax.Array,
    returns: jax.Array,
    value_coef: float,
    entropy_coef: float,
    mask: jax.Array | None = None,
    advantage: jax.Array | None = None,
):
    """Total loss and its parts from per-step float32[T, B] log pi(a|s), H[pi], V(s) and returns R.

    ``mask`` bool[T, B] (optional) keeps only the valid decisions in every mean. ``advantage``
    float32[T, B] (optional) is what the policy term multiplies (GAE, a group baseline); by
    default it is ``R - V``. The value loss always regresses V on ``R``. Returns
    ``(total, {"policy_loss", "value_loss", "entropy", "advantage"})``; the advantage is the mean
    of the policy's advantage.
    """
    returns = jax.lax.stop_gradient(returns)
    td = returns - values
    advantage = td if advantage is None else advantage
    policy_loss = -masked_mean(log_prob * jax.lax.stop_gradient(advantage), mask)
    value_loss = 0.5 * masked_mean(jnp.square(td), mask)
    mean_entropy = masked_mean(entropy, mask)
    total = policy_loss + value_coef * value_loss - entropy_coef * mean_entropy
    parts = {
        "policy_loss": policy_loss,
        "value_loss": value_loss,
        "entropy": mean_entropy,
        "advantage": masked_mean(advantage, mask),
    }
    return total, parts
