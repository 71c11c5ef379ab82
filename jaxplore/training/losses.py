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
):
    """Total loss and its parts from per-step float32[T, B] log pi(a|s), H[pi], V(s) and returns R.

    ``mask`` bool[T, B] (optional) keeps only the valid decisions in every mean. Returns
    ``(total, {"policy_loss", "value_loss", "entropy", "advantage"})``; the advantage is the mean
    ``R - V``.
    """
    returns = jax.lax.stop_gradient(returns)
    advantage = returns - values
    policy_loss = -masked_mean(log_prob * jax.lax.stop_gradient(advantage), mask)
    value_loss = 0.5 * masked_mean(jnp.square(advantage), mask)
    mean_entropy = masked_mean(entropy, mask)
    total = policy_loss + value_coef * value_loss - entropy_coef * mean_entropy
    parts = {
        "policy_loss": policy_loss,
        "value_loss": value_loss,
        "entropy": mean_entropy,
        "advantage": masked_mean(advantage, mask),
    }
    return total, parts
