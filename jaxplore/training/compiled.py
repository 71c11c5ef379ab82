"""Jitted training functions, built once per (environment, configuration) and reused.

A run, a resumed run, the A3C threads and tests in one process share these, so each function
compiles once. The cache key is the environment object and the part of ``TrainConfig`` that
changes the computation (not ``updates``, logging or checkpoint cadence, the seed or the mode).
"""

from __future__ import annotations

import functools

from jaxplore.training import a2c, agents, learner
from jaxplore.training.compile_options import training_jit, training_opt_level
from jaxplore.training.config import TrainConfig


def compute_config(cfg: TrainConfig) -> TrainConfig:
    """``cfg`` with every field that does not change the compiled computation set to a default."""
    return cfg.replace(
        mode="a2c", updates=0, minutes=None, log_every=1, checkpoint_every=1, eval_every=0,
        n_eval_worlds=1, n_threads=None, exact_resume=True, seed=0,
    )  # fmt: skip


def _cached(builder):
    # The optimisation level is part of the key: a program built at one level is not returned to a
    # caller who has since asked for another (``JAXPLORE_TRAINING_OPT_LEVEL``).
    cache = functools.lru_cache(maxsize=32)(lambda _level, *args: builder(*args))

    @functools.wraps(builder)
    def get(*args):
        try:
            return cache(training_opt_level(), *args)
        except TypeError:  # an unhashable environment: build without caching
            return builder(*args)

    get.cache_clear = cache.cache_clear
    return get


@_cached
def _update(env, cfg):
    return training_jit(a2c.make_update(env, cfg))


@_cached
def _grad_step(env, cfg):
    return training_jit(learner.make_grad_step(env, agents.network(cfg), cfg))


@_cached
def _apply(cfg):
    return training_jit(learner.make_apply(learner.make_optimizer(cfg)))


@_cached
def _init_a2c(env, cfg):
    return training_jit(lambda key: a2c.init(env, cfg, key))


@_cached
def _evaluate(env, network, policy, max_steps):
    net = agents.network(TrainConfig(network=network, policy=policy))
    return training_jit(learner.make_evaluate(env, net, max_steps))


def update(env, cfg: TrainConfig):
    """Jitted ``a2c.make_update(env, cfg)``."""
    return _update(env, compute_config(cfg))


def grad_step(env, cfg: TrainConfig):
    """Jitted ``learner.make_grad_step``: ``(params, runner) -> (grads, runner, metrics)``."""
    return _grad_step(env, compute_config(cfg))


def apply(cfg: TrainConfig):
    """Jitted ``learner.make_apply``: ``(params, opt_state, grads) -> (params, opt_state, finite)``."""
    return _apply(compute_config(cfg))


def init_a2c(env, cfg: TrainConfig):
    """Jitted ``key -> (TrainState, Runner)``."""
    return _init_a2c(env, compute_config(cfg))


def init_runner(env, cfg: TrainConfig):
    """``key -> Runner`` with ``cfg.n_envs`` fresh environments.

    It reuses the compiled ``init_a2c`` (the parameters it also makes are dropped): resetting a
    batch of real environments is a large program, and this way it compiles once per run.
    """
    init = init_a2c(env, cfg)
    return lambda key: init(key)[1]


def evaluate(env, cfg: TrainConfig, max_steps: int | None = None):
    """Jitted test agent ``(params, keys) -> EvalResult``."""
    return _evaluate(env, cfg.network, cfg.policy, max_steps)


def monitor_keys(n_worlds: int):
    return learner.monitor_world_keys(n_worlds)
