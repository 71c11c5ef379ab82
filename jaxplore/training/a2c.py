"""Synchronous batched A2C, PureJaxRL style.

``make_train(env, cfg)`` returns ``train(key)``: a pure function, jit-compiled whole, that scans
``cfg.updates`` updates, each a ``lax.scan`` over the decisions of a rollout of ``cfg.n_envs``
vmapped, auto-resetting environments followed by one optimiser step. ``make_update`` gives the
same update on its own, so a Python loop can drive it and show progress, log and checkpoint
between updates. ``jaxplore.training.run`` (and the CLI) drive the same computation as two
compiled halves, rollout-and-gradient then optimiser step, which the A3C threads share; the
results agree with ``make_train`` to float rounding (tested).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from jaxplore.training.agents import agent_for, network
from jaxplore.training.compile_options import training_jit
from jaxplore.training.config import TrainConfig
from jaxplore.training.learner import make_apply, make_grad_step, make_optimizer
from jaxplore.training.trajectories import Runner, init_runner


@struct.dataclass
class TrainState:
    params: Any  # the policy network's parameters (w-policy or scorer, ``cfg.policy.kind``)
    opt_state: Any  # the optimiser's state
    update: jax.Array  # int32[]: updates applied so far


def init(env, cfg: TrainConfig, key: jax.Array) -> tuple[TrainState, Runner]:
    """Fresh parameters, optimiser state and ``cfg.n_envs`` environments from ``key``."""
    k_params, k_runner = jax.random.split(key)
    runner = init_runner(env, cfg.network, k_runner, cfg.n_envs, cfg.group_size)
    # Initialise on a real observation: on a constant dummy input XLA would constant-fold the
    # whole forward pass at compile time, which is very slow.
    params = agent_for(network(cfg)).init_from_example(k_params, env, runner.env_state, runner.reset)
    opt_state = make_optimizer(cfg).init(params)
    return TrainState(params=params, opt_state=opt_state, update=jnp.int32(0)), runner


def make_update(env, cfg: TrainConfig):
    """``update(train_state, runner) -> (train_state, runner, metrics)``: one A2C update (pure)."""
    grad_step = make_grad_step(env, network(cfg), cfg)
    apply = make_apply(make_optimizer(cfg))

    def update(ts: TrainState, runner: Runner):
        grads, runner, metrics = grad_step(ts.params, runner)
        params, opt_state, params_finite = apply(ts.params, ts.opt_state, grads)
        metrics["finite"] = metrics["finite"] & params_finite
        return TrainState(params=params, opt_state=opt_state, update=ts.update + 1), runner, metrics

    return update


def make_train(env, cfg: TrainConfig):
    """``train(key) -> (train_state, runner, metrics)``, jitted whole; metrics float32[updates]."""
    update = make_update(env, cfg)

    @training_jit
    def train(key):
        ts, runner = init(env, cfg, key)

        def body(carry, _):
            ts, runner = carry
            ts, runner, metrics = update(ts, runner)
            return (ts, runner), metrics

        (ts, runner), metrics = jax.lax.scan(body, (ts, runner), None, length=cfg.updates)
        return ts, runner, metrics

    return train
