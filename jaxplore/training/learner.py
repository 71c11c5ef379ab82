"""What A2C and A3C share: the optimiser, the rollout-and-gradient step, and the test agent.

``make_grad_step`` is the whole per-learner computation (collect a rollout with the learner's
parameters, compute eqs. 3-5, differentiate); A2C applies its gradient at once, A3C threads apply
theirs to the shared parameters. ``make_evaluate`` is the test agent: the deterministic policy
(mean w, or the scorer's most probable slot) on fixed worlds, one full episode each. ``net`` is
either policy's network (``training.agents``): one code path for both.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax
from flax import struct

from jaxplore.training import losses
from jaxplore.training.agents import agent_for
from jaxplore.training.config import TEST_AGENT_SEEDS, TrainConfig, world_key
from jaxplore.training.trajectories import Runner, episode_metrics, make_rollout


class NonFiniteError(RuntimeError):
    """A loss, gradient or parameter became NaN or infinite (training stops; the last good
    checkpoint is kept)."""


def make_optimizer(cfg: TrainConfig) -> optax.GradientTransformation:
    """Global-norm clipping then Adam (default) or RMSProp, at ``cfg.lr``."""
    if cfg.optimizer == "adam":
        opt = optax.adam(cfg.lr, eps=cfg.eps)
    else:
        opt = optax.rmsprop(cfg.lr, decay=cfg.rmsprop_decay, eps=cfg.eps)
    return optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), opt)


def resolve_n_steps(env, cfg: TrainConfig) -> int:
    """Decisions per rollout: ``cfg.n_steps`` or the episode length ``env.cfg.i_max``."""
    return int(cfg.n_steps or env.cfg.i_max)


def all_finite(tree) -> jax.Array:
    """bool[]: every float leaf of ``tree`` is finite."""
    leaves = [
        jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(tree) if jnp.issubdtype(x.dtype, jnp.floating)
    ]
    return jnp.all(jnp.stack(leaves)) if leaves else jnp.bool_(True)


def check_group_rollout(env, cfg: TrainConfig) -> None:
    """ValueError unless ``advantage="group"`` sees whole episodes: the group baseline compares
    the members' returns to the episode's end, so each rollout must hold every member's whole
    episode (``n_steps`` None or >= ``i_max``; the environment ends an episode by ``i_max``)."""
    i_max = getattr(env.cfg, "i_max", None)
    n_steps = resolve_n_steps(env, cfg)
    if cfg.advantage == "group" and i_max is not None and n_steps < int(i_max):
        raise ValueError(
            f"advantage='group' needs whole episodes in each rollout: n_steps ({n_steps}) must be None "
            f"or >= the episode length i_max ({i_max})"
        )


def policy_advantage(cfg: TrainConfig, traj, values, last_value):
    """``(returns, advantage)`` float32[T, B] for ``cfg.advantage``: the value target and what
    multiplies log pi (``None``: the default ``returns - values``). ``values`` are the loss's V(s)."""
    if cfg.advantage == "gae":
        v = jax.lax.stop_gradient(values)
        adv = losses.gae(traj.reward, v, traj.done, last_value, cfg.gamma, cfg.gae_lambda)
        return adv + v, adv
    returns = losses.n_step_returns(traj.reward, traj.done, last_value, cfg.gamma)
    if cfg.advantage == "group":
        # Whole episodes (check_group_rollout): the returns are Monte Carlo, the last step of each
        # environment ends its episode. A member left running alone falls back on the critic.
        adv = losses.group_advantages(returns, traj.valid, cfg.group_size, values, cfg.group_normalise)
        return returns, adv
    return returns, None


def make_grad_step(env, net, cfg: TrainConfig):
    """``grad_step(params, runner) -> (grads, runner, metrics)``: one rollout and its gradient.

    The policy term uses ``cfg.advantage`` (``policy_advantage``); the environments of a group
    share their worlds (``cfg.group_size``, ``trajectories.make_rollout``)."""
    check_group_rollout(env, cfg)
    rollout = make_rollout(env, net, resolve_n_steps(env, cfg), cfg.reset_at, cfg.reward, cfg.group_size)
    agent = agent_for(net)

    def loss_fn(params, traj, carry0, last_value):
        dist, values = agent.replay(params, carry0, traj)
        log_prob = dist.log_prob(traj.action)
        returns, advantage = policy_advantage(cfg, traj, values, last_value)
        total, parts = losses.actor_critic_loss(
            log_prob, dist.entropy(), values, returns, cfg.value_coef, cfg.entropy_coef, mask=traj.valid,
            advantage=advantage,
        )  # fmt: skip
        parts["mean_value"] = losses.masked_mean(values, traj.valid)
        # The loss re-runs the network over the rollout from its first LSTM state, with the same
        # resets; it must reproduce what the actor computed while acting (0 up to rounding).
        err = jnp.abs(jax.lax.stop_gradient(log_prob) - traj.log_prob)
        parts["replay_error"] = jnp.max(jnp.where(traj.valid, err, 0.0))
        return total, parts

    def grad_step(params, runner: Runner):
        runner, traj, carry0, last_value = rollout(params, runner)
        (loss, parts), grads = jax.value_and_grad(loss_fn, has_aux=True)(params, traj, carry0, last_value)
        metrics = {"loss": loss, **parts, **episode_metrics(traj)}
        metrics["grad_norm"] = _global_norm(grads)
        metrics["finite"] = jnp.isfinite(loss) & all_finite(grads)
        return grads, runner, metrics

    return grad_step


def _global_norm(tree) -> jax.Array:
    norm = getattr(getattr(optax, "tree", None), "norm", None)  # optax >= 0.2.4; global_norm is deprecated
    return norm(tree) if norm is not None else optax.global_norm(tree)


def make_apply(tx: optax.GradientTransformation):
    """``apply(params, opt_state, grads) -> (params, opt_state, finite)``; ``finite``: new params are."""

    def apply(params, opt_state, grads):
        updates, opt_state = tx.update(grads, opt_state, params)
        params = optax.apply_updates(params, updates)
        return params, opt_state, all_finite(params)

    return apply


@struct.dataclass
class EvalResult:
    """The test agent's episodes on its fixed worlds; every field float32[n_worlds]."""

    reward: jax.Array  # float32[n]: the episode's reward (eq. 6)
    distance: jax.Array  # float32[n]: metres travelled
    coverage: jax.Array  # float32[n]: coverage at the end, [0, 1]
    decisions: jax.Array  # float32[n]: decisions until done (or i_max)


def monitor_world_keys(n_worlds: int) -> jax.Array:
    """uint32[n, 2]: the test agent's fixed world keys (seeds ``TEST_AGENT_SEEDS[0] + i``)."""
    return jax.vmap(world_key)(TEST_AGENT_SEEDS[0] + jnp.arange(n_worlds))


def make_evaluate(env, net, max_steps: int | None = None):
    """``evaluate(params, keys) -> EvalResult``: one deterministic episode per world key.

    Each episode runs for at most ``max_steps`` decisions (default ``env.cfg.i_max``); a finished
    environment is frozen (its state stops changing) for the rest of the scan.
    """
    n_steps = int(max_steps or env.cfg.i_max)
    agent = agent_for(net)

    def evaluate(params, keys):
        n = keys.shape[0]
        state = jax.vmap(env.reset)(keys)
        zeros = jnp.zeros((n,), jnp.float32)
        init = (
            state,
            agent.initial_carry(n),
            jnp.ones((n,), bool),
            jnp.zeros((n,), bool),
            zeros,
            zeros,
            zeros,
            zeros,
        )

        def body(c, _):
            state, carry, reset, finished, reward, distance, coverage, decisions = c
            act = agent.act(env, params, carry, state, reset, None)
            carry, index = act.carry, act.index
            new_state, info = jax.vmap(env.step)(state, index)
            live = ~finished
            state = jax.tree.map(lambda a, b: jnp.where(_bcast(live, a), a, b), new_state, state)
            reward = reward + jnp.where(live, info.reward, 0.0)
            distance = distance + jnp.where(live, info.distance, 0.0)
            coverage = jnp.where(live, info.coverage, coverage)
            decisions = decisions + live.astype(jnp.float32)
            finished = finished | info.done
            return (
                state,
                carry,
                jnp.zeros_like(reset),
                finished,
                reward,
                distance,
                coverage,
                decisions,
            ), None

        out, _ = jax.lax.scan(body, init, None, length=n_steps)
        return EvalResult(reward=out[4], distance=out[5], coverage=out[6], decisions=out[7])

    return evaluate


def _bcast(mask, like):
    return mask.reshape(mask.shape + (1,) * (like.ndim - 1))
