"""Collecting decisions: a batch of auto-resetting environments driven by the policy network.

PureJaxRL style: the runner state is a pytree carried through ``lax.scan`` over the decision
steps, the environments are ``vmap``-ed, and the LSTM carry is zeroed inside the network where an
episode begins (``reset``: True on the first decision after a reset). Finished episodes restart on
worlds drawn from the learner seed range (``config.LEARNER_SEEDS``), at the end of the rollout
or at once (``make_rollout``'s ``reset_at``). An environment is anything with the members of
``training.environment.Environment`` (the simulator, the tests' toy environment). The network is
the paper's w-policy or the candidate scorer (``training.agents``: the same rollout for both).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from jaxplore import policy
from jaxplore.sim import metrics
from jaxplore.training.agents import agent_for
from jaxplore.training.config import LEARNER_SEEDS, world_key
from jaxplore.training.environment import Environment, require_environment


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
    valid: jax.Array  # bool[T, B]: the environment was in a running episode (else frozen, ignored)
    action: jax.Array  # float32[T, B] the sampled weight w in (0, 1), or int32[T, B] the scorer's slot
    log_prob: jax.Array  # float32[T, B]: log pi(action | s) under the behaviour parameters
    value: jax.Array  # float32[T, B]: V(s) under the behaviour parameters
    reward: jax.Array  # float32[T, B]: the training reward (``make_rollout``'s ``reward``)
    episode_reward: (
        jax.Array
    )  # float32[T, B]: eq. 6 at an episode's last step, else 0 (logged whatever the training reward)
    done: jax.Array  # bool[T, B]: no bootstrapping past this step (episode ended, or invalid)
    ended: jax.Array  # bool[T, B]: this valid decision ended its episode
    distance: jax.Array  # float32[T, B]: d_i, metres
    gain: jax.Array  # float32[T, B]: g_i, cells
    coverage: jax.Array  # float32[T, B]: coverage after the decision, [0, 1]
    ep_distance: jax.Array  # float32[T, B]: metres travelled in the episode up to this decision
    features: Any = None  # float32[T, B, K, F]: the scorer's candidate features; None for the w-policy


def draw_world_keys(key: jax.Array, n: int) -> jax.Array:
    """uint32[n, 2]: reset keys of ``n`` worlds drawn from the learner seed range."""
    seeds = jax.random.randint(key, (n,), LEARNER_SEEDS[0], LEARNER_SEEDS[1])
    return jax.vmap(world_key)(seeds)


def draw_group_world_keys(key: jax.Array, n: int, group_size: int = 1) -> jax.Array:
    """uint32[n, 2]: ``n / group_size`` learner-range world keys, each repeated for the
    ``group_size`` consecutive environments of its group (same world, same start).

    ``group_size = 1`` is exactly ``draw_world_keys(key, n)``."""
    if group_size == 1:
        return draw_world_keys(key, n)
    if group_size < 1 or n % group_size:
        raise ValueError(
            f"group_size ({group_size}) must be >= 1 and divide the number of environments ({n})"
        )
    return jnp.repeat(draw_world_keys(key, n // group_size), group_size, axis=0)


def group_any(mask: jax.Array, group_size: int) -> jax.Array:
    """bool[B]: True for every member of a group (``group_size`` consecutive entries of bool[B]
    ``mask``) where the mask is True for some member."""
    if group_size == 1:
        return mask
    return jnp.repeat(jnp.any(mask.reshape(-1, group_size), axis=1), group_size)


def init_runner(
    env: Environment, net_cfg: policy.NetworkConfig, key: jax.Array, n_envs: int, group_size: int = 1
) -> Runner:
    """``n_envs`` fresh episodes on learner-range worlds, zero LSTM state (of the trunk ``net_cfg``,
    ``TrainConfig.network``, for either policy); the members of each group of ``group_size``
    consecutive environments share a world (``draw_group_world_keys``)."""
    require_environment(env)
    key, sub = jax.random.split(key)
    env_state = jax.vmap(env.reset)(draw_group_world_keys(sub, n_envs, group_size))
    return Runner(
        env_state=env_state,
        carry=policy.initial_carry(net_cfg, n_envs),
        reset=jnp.ones((n_envs,), bool),
        ep_distance=jnp.zeros((n_envs,), jnp.float32),
        key=key,
    )


RESET_MODES = ("rollout", "step")
REWARDS = ("episode", "dense")


def dense_reward(gain, distance, travelled_after, horizon_m, explorable_cells):
    """float32[...]: one decision's share of objective (2), ``g_i (D_h - D_(i-1)) / (D_h E)``
    (``metrics.dense_term``, the formula's one source).

    These rewards sum over an episode to the objective divided by ``D_h E``: the area-normalised
    objective of the comparison study, which ranks techniques as the paper's Fig. 6 value does.
    ``E`` (the world's explorable cells) is fixed per world, unlike eq. (6)'s own total gain, so
    each decision is paid for its own gain at once.
    """
    return metrics.dense_term(gain, distance, travelled_after, horizon_m, explorable_cells)


def make_rollout(
    env: Environment,
    net,
    n_steps: int,
    reset_at: str = "rollout",
    reward: str = "episode",
    group_size: int = 1,
):
    """``rollout(params, runner) -> (runner, traj, carry0, last_value)``, pure and jit-able.

    ``net`` is the policy network (``training.agents.network``: ``ActorCritic``, its
    ``distributed.PerEnvNet``, or ``scorer.CandidateScorer``).

    ``reward`` is what the learner is paid: ``"episode"`` (the paper) = eq. (6) on an episode's
    last decision and 0 before it; ``"dense"`` = each decision's own term of objective (2)
    (``dense_reward``): the same objective, with the credit for a decision given at the decision.

    ``reset_at`` says when finished episodes restart on a fresh world:

    - ``"rollout"`` (default): a finished environment stays frozen (``env.step`` leaves a done
      state unchanged; those steps are marked invalid and left out of the loss) until the rollout
      ends, then every finished environment is reset at once. Under ``vmap`` a reset is computed
      for every environment whenever any resets, and a reset (world generation, first scan,
      frontiers) costs more than a decision (about 2.6 decisions on 40 m worlds), so this pays for
      one reset per rollout instead of one per step. With ``n_steps = i_max`` every episode then
      fits one rollout exactly: an update per episode, as in the paper.
    - ``"step"``: ``env.step_autoreset`` at every decision (no frozen steps, a reset's cost each).

    ``group_size = G > 1``: environments ``[g G, (g + 1) G)`` form a group whose members restart
    on one shared world key (same world, same start). With ``"rollout"`` a group restarts as a
    whole at the rollout's end when any member has finished (members still running are cut there;
    with ``n_steps >= i_max`` every member has finished, so each rollout is one whole episode per
    environment, the members in step). With ``"step"`` the key of each decision is shared within
    the group, so members share a world when they reset at the same decision.

    ``carry0`` is the LSTM state before the first step (the loss re-runs the network from it);
    ``last_value`` float32[B] is V of the state after the last step (the n-step bootstrap; unused
    where that step ended the episode).
    """
    if reset_at not in RESET_MODES:
        raise ValueError(f"reset_at must be one of {RESET_MODES}, got {reset_at!r}")
    if reward not in REWARDS:
        raise ValueError(f"reward must be one of {REWARDS}, got {reward!r}")
    require_environment(env)
    per_step = reset_at == "step"

    agent = agent_for(net)

    def rollout(params, runner: Runner):
        one_step = _decision_step(env, agent, params, per_step, reward, group_size)
        carry0 = runner.carry
        no_one_finished = jnp.zeros_like(runner.reset)
        (runner, finished), traj = jax.lax.scan(one_step, (runner, no_one_finished), None, length=n_steps)
        last_value = agent.value(env, params, runner.carry, runner.env_state, runner.reset)
        if not per_step:
            runner = _restart_finished(env, runner, finished, group_size)
        return runner, traj, carry0, last_value

    return rollout


def _decision_step(env, agent, params, per_step: bool, reward: str, group_size: int):
    """The ``lax.scan`` body of ``make_rollout``: ``((runner, finished), _) -> ((runner, finished),
    Trajectory of one decision)``, where ``finished`` bool[B] marks the environments whose episode
    ended earlier in this rollout (``reset_at="rollout"``: frozen until it ends); ``agent`` is a
    ``training.agents`` agent."""

    def one_step(c, _):
        r, finished = c
        key, k_act, k_reset = jax.random.split(r.key, 3)
        n = r.reset.shape[0]
        live = ~finished
        act = agent.act(env, params, r.carry, r.env_state, r.reset, k_act)
        index = act.index
        if per_step:
            keys = draw_group_world_keys(k_reset, n, group_size)
            env_state, info = jax.vmap(env.step_autoreset)(r.env_state, index, keys)
            next_reset, finished = info.done, finished
        else:
            env_state, info = jax.vmap(env.step)(r.env_state, index)
            next_reset, finished = jnp.zeros_like(r.reset), finished | info.done
        ended = info.done & live
        distance = jnp.where(live, info.distance, 0.0).astype(jnp.float32)
        ep_distance = r.ep_distance + distance
        paper_reward = jnp.where(live, info.reward, 0.0).astype(jnp.float32)
        if reward == "dense":
            paid = jnp.where(live, _dense_paid(env, r.env_state, info), 0.0)
        else:
            paid = paper_reward
        step = Trajectory(
            obs=act.obs,
            reset=r.reset,
            valid=live,
            action=act.action,
            log_prob=act.log_prob,
            value=act.value,
            reward=paid.astype(jnp.float32),
            episode_reward=paper_reward,
            done=ended | ~live,
            ended=ended,
            distance=distance,
            gain=jnp.where(live, info.gain, 0.0).astype(jnp.float32),
            coverage=info.coverage.astype(jnp.float32),
            ep_distance=ep_distance,
            features=act.features,
        )
        r = Runner(
            env_state=env_state,
            carry=act.carry,
            reset=next_reset,
            ep_distance=jnp.where(ended, 0.0, ep_distance),
            key=key,
        )
        return (r, finished), step

    return one_step


def _dense_paid(env, env_state, info) -> jax.Array:
    """float32[B]: each decision's dense reward (``dense_reward``), in the world of that decision
    (``env_state`` before the step: its ``world.explorable`` cells)."""
    explorable = jnp.sum(env_state.world.explorable, axis=(-2, -1))
    return dense_reward(info.gain, info.distance, info.travelled_m, env.cfg.horizon_m, explorable)


def _restart_finished(env, runner: Runner, finished: jax.Array, group_size: int) -> Runner:
    """``reset_at="rollout"``'s end: every group with a finished member restarts on a fresh world
    (the others carry on); their next decision is the first of an episode."""
    key, k_reset = jax.random.split(runner.key)
    restart = group_any(finished, group_size)
    fresh = jax.vmap(env.reset)(draw_group_world_keys(k_reset, finished.shape[0], group_size))
    env_state = jax.tree.map(lambda f, s: jnp.where(_bcast(restart, s), f, s), fresh, runner.env_state)
    ep_distance = runner.ep_distance if group_size == 1 else jnp.where(restart, 0.0, runner.ep_distance)
    return runner.replace(env_state=env_state, reset=restart, ep_distance=ep_distance, key=key)


def _bcast(mask, like):
    return mask.reshape(mask.shape + (1,) * (like.ndim - 1))


def _masked_mean(x, mask):
    return jnp.sum(jnp.where(mask, x, 0.0)) / jnp.maximum(jnp.sum(mask), 1)


def episode_metrics(traj: Trajectory) -> dict:
    """Means over the episodes that ended in ``traj``: reward, distance (m), final coverage, count;
    and over the valid decisions, the w-policy's mean w (``mean_w``) or the scorer's mean
    probability of the slot it chose (``chosen_prob``; its entropy is the loss's ``entropy``)."""
    ended = traj.ended
    episodes = jnp.sum(ended.astype(jnp.float32))
    nan = jnp.float32(jnp.nan)
    some = episodes > 0
    return {
        "episodes": episodes,
        "ep_reward": jnp.where(some, _masked_mean(traj.episode_reward, ended), nan),
        "ep_distance": jnp.where(some, _masked_mean(traj.ep_distance, ended), nan),
        "ep_coverage": jnp.where(some, _masked_mean(traj.coverage, ended), nan),
        **action_metrics(traj),
        "valid_fraction": jnp.mean(traj.valid.astype(jnp.float32)),
    }


ACTION_METRICS = {"weight": "mean_w", "scorer": "chosen_prob"}
"""The action metric ``episode_metrics`` reports for each policy kind."""


def action_metrics(traj: Trajectory) -> dict:
    """``{"mean_w": ...}`` of a w-policy's rollout, ``{"chosen_prob": ...}`` of a scorer's (its
    features are stored): means over the valid decisions."""
    if traj.features is None:
        return {"mean_w": _masked_mean(traj.action, traj.valid)}
    return {"chosen_prob": _masked_mean(jnp.exp(traj.log_prob), traj.valid)}
