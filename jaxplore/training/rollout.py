"""Collecting decisions: a batch of auto-resetting environments driven by the actor-critic.

PureJaxRL style: the runner state is a pytree carried through ``lax.scan`` over the decision
steps, the environments are ``vmap``-ed, and the LSTM carry is zeroed inside the network where an
episode begins (``reset``, the previous step's ``done``). A finished episode restarts at once on a
world drawn from the learner seed range (``config.LEARNER_SEEDS``).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from jaxplore import policy
from jaxplore.training.config import LEARNER_SEEDS, world_key


@struct.dataclass
class Runner:
    """What carries over from one rollout to the next, for ``B`` environments."""

    env_state: Any  # batched environment state (leading axis B)
    carry: tuple  # LSTM (c, h), each float32[B, lstm_features]
    reset: jax.Array  # bool[B]: the next decision is the first of an episode
    ep_distance: jax.Array  # float32[B]: metres travelled so far in each running episode
    key: jax.Array  # uint32[2]: the learner's key


@struct.dataclass
class Trajectory:
    """One rollout of ``T`` decisions in ``B`` environments; every field float32/bool[T, B, ...]."""

    obs: jax.Array  # float32[T, B, 3, 64, 64]: observation before the decision
    reset: jax.Array  # bool[T, B]: the decision is the first of an episode (LSTM reset)
    w: jax.Array  # float32[T, B]: the weight w in (0, 1) that was sampled
    log_prob: jax.Array  # float32[T, B]: log pi(w | s) under the behaviour parameters
    value: jax.Array  # float32[T, B]: V(s) under the behaviour parameters
    reward: jax.Array  # float32[T, B]: eq. 6 at an episode's last step, else 0
    done: jax.Array  # bool[T, B]: the decision ended its episode
    distance: jax.Array  # float32[T, B]: d_i, metres
    gain: jax.Array  # float32[T, B]: g_i, cells
    coverage: jax.Array  # float32[T, B]: coverage after the decision, [0, 1]
    ep_distance: jax.Array  # float32[T, B]: metres travelled in the episode up to this decision


def draw_world_keys(key: jax.Array, n: int) -> jax.Array:
    """uint32[n, 2]: reset keys of ``n`` worlds drawn from the learner seed range."""
    seeds = jax.random.randint(key, (n,), LEARNER_SEEDS[0], LEARNER_SEEDS[1])
    return jax.vmap(world_key)(seeds)


def init_runner(env, net_cfg: policy.NetworkConfig, key: jax.Array, n_envs: int) -> Runner:
    """``n_envs`` fresh episodes on learner-range worlds, zero LSTM state."""
    key, sub = jax.random.split(key)
    env_state = jax.vmap(env.reset)(draw_world_keys(sub, n_envs))
    return Runner(
        env_state=env_state,
        carry=policy.initial_carry(net_cfg, n_envs),
        reset=jnp.ones((n_envs,), bool),
        ep_distance=jnp.zeros((n_envs,), jnp.float32),
        key=key,
    )


def make_rollout(env, net: policy.ActorCritic, n_steps: int):
    """``rollout(params, runner) -> (runner, traj, carry0, last_value)``, pure and jit-able.

    ``carry0`` is the LSTM state before the first step (the loss re-runs the network from it);
    ``last_value`` float32[B] is V of the state after the last step (the n-step bootstrap).
    """

    def rollout(params, runner: Runner):
        def one_step(r: Runner, _):
            key, k_act, k_reset = jax.random.split(r.key, 3)
            n = r.reset.shape[0]
            carry, w, index, log_prob, value, obs = policy.act(net, env, params, r.carry, r.env_state, r.reset, k_act)
            env_state, info = jax.vmap(env.step_autoreset)(r.env_state, index, draw_world_keys(k_reset, n))
            ep_distance = r.ep_distance + info.distance
            step = Trajectory(
                obs=obs,
                reset=r.reset,
                w=w,
                log_prob=log_prob,
                value=value,
                reward=info.reward.astype(jnp.float32),
                done=info.done,
                distance=info.distance.astype(jnp.float32),
                gain=info.gain.astype(jnp.float32),
                coverage=info.coverage.astype(jnp.float32),
                ep_distance=ep_distance,
            )
            r = Runner(
                env_state=env_state,
                carry=carry,
                reset=info.done,
                ep_distance=jnp.where(info.done, 0.0, ep_distance),
                key=key,
            )
            return r, step

        carry0 = runner.carry
        runner, traj = jax.lax.scan(one_step, runner, None, length=n_steps)
        obs = jax.vmap(env.observe)(runner.env_state)
        _, _, last_value = policy.step(net, params, runner.carry, obs, runner.reset)
        return runner, traj, carry0, last_value

    return rollout


def episode_metrics(traj: Trajectory) -> dict:
    """Means over the episodes that ended in ``traj``: reward, distance (m), final coverage, count."""
    done = traj.done.astype(jnp.float32)
    episodes = jnp.sum(done)
    denom = jnp.maximum(episodes, 1.0)
    nan = jnp.float32(jnp.nan)
    some = episodes > 0
    return {
        "episodes": episodes,
        "ep_reward": jnp.where(some, jnp.sum(traj.reward * done) / denom, nan),
        "ep_distance": jnp.where(some, jnp.sum(traj.ep_distance * done) / denom, nan),
        "ep_coverage": jnp.where(some, jnp.sum(traj.coverage * done) / denom, nan),
        "mean_w": jnp.mean(traj.w),
    }
