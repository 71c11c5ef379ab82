"""The actor-critic losses of the paper (eqs. 3-5), shared by A2C and A3C.

For a rollout of ``T`` decisions in ``B`` environments the n-step return of step ``i`` is

    R_i = sum_{j=0}^{k-1} gamma^j r_{i+j} + gamma^k V(s_{i+k})

where ``k`` runs to the end of the rollout or to the end of the episode, whichever is first: at a
step that ends its episode nothing is bootstrapped; after the last collected step the return is
bootstrapped with V of the state that follows it. The advantage (eq. 5) is ``A_i = R_i - V(s_i)``.

Losses (means over all T * B steps):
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


def actor_critic_loss(
    log_prob: jax.Array,
    entropy: jax.Array,
    values: jax.Array,
    returns: jax.Array,
    value_coef: float,
    entropy_coef: float,
):
    """Total loss and its parts from per-step float32[T, B] log pi(a|s), H[pi], V(s) and returns R.

    Returns ``(total, {"policy_loss", "value_loss", "entropy", "advantage"})``; the advantage is the
    mean ``R - V``.
    """
    returns = jax.lax.stop_gradient(returns)
    advantage = returns - values
    policy_loss = -jnp.mean(log_prob * jax.lax.stop_gradient(advantage))
    value_loss = 0.5 * jnp.mean(jnp.square(advantage))
    mean_entropy = jnp.mean(entropy)
    total = policy_loss + value_coef * value_loss - entropy_coef * mean_entropy
    parts = {
        "policy_loss": policy_loss,
        "value_loss": value_loss,
        "entropy": mean_entropy,
        "advantage": jnp.mean(advantage),
    }
    return total, parts
