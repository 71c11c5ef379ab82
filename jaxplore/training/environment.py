"""What training needs from an environment: the ``Environment`` protocol.

``jaxplore.training`` reaches an environment only through these members, so any object that has
them can be trained on: the simulator (``jaxplore.sim.env.ExplorationEnv``), the tests' toy environment
(``tests/toy_env.py``) and the per-device wrapper of data-parallel training
(``training.distributed.PerDeviceEnv``). ``tests/test_env_contract.py`` checks the first two
against it. The protocol is structural: an environment does not import or subclass it, so the
environment layer stays below training.

What the trainer relies on beyond the signatures:

- Every method is a pure function of arrays and pytrees: it jits, and ``vmap``s over a leading batch
  axis of states, keys, indices and weights (the rollout runs ``jax.vmap(env.step)`` and so on).
- Shapes are static: a state of one environment always has the same pytree structure and shapes, and
  ``observe`` always returns the same float32[C, S, S] (the network is built on one example
  observation, ``a2c.init``), so each program compiles once.
- ``step`` on a finished episode changes nothing and reports ``done`` again with no reward, gain or
  distance: the rollout freezes finished environments that way (``make_rollout``'s ``reset_at``).
- The same key gives the same episode (``reset``), and ``step_autoreset(state, index, key)`` is
  ``step`` followed, where the episode ended, by ``reset(key)``.
- The environment is hashable: compiled programs are cached per environment (``training.compiled``).
- ``reward="dense"`` (``make_rollout``) also reads ``info.travelled_m`` (float32[], metres driven in
  the episode after the step) and ``state.world.explorable`` (bool[H, W]): the simulator has them,
  the toy environment does not.

One optional member, for the candidate scorer (``TrainConfig.policy.kind = "scorer"``):
``candidate_features(state) -> float32[K, F]``, the scorer's per-slot input (the columns of
``scorer.candidate_features``; column 0, ``valid``, is 1 exactly in the slots that hold a
candidate, and the index it picks is passed to ``step``). The toy environment has it; where it is
absent, ``scorer.env_features`` reads the features from a simulator state
(``scorer.state_features`` at ``cfg.resolution_m``). The w-policy never calls it.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import jax


@runtime_checkable
class EpisodeConfig(Protocol):
    """The part of an environment's config training reads."""

    @property
    def i_max(self) -> int:
        """Decisions per episode at most: a rollout's default length (``TrainConfig.n_steps`` None),
        and what the group advantage checks ``n_steps`` against."""
        ...

    @property
    def horizon_m(self) -> float:
        """``D_h`` of equations (2) and (6), metres (the dense reward's horizon)."""
        ...


class StepInfo(Protocol):
    """What one decision reports (batched along with the state under ``vmap``)."""

    reward: jax.Array  # float32[]: the paper's eq. (6) on the step that ends the episode, else 0
    done: jax.Array  # bool[]: the episode has ended (on this step or before)
    gain: jax.Array  # float32[]: g_i, cells that became known
    distance: jax.Array  # float32[]: d_i, metres driven
    coverage: jax.Array  # float32[]: coverage after the step, in [0, 1]


@runtime_checkable
class Environment(Protocol):
    """A decision-level environment training can run (see the module docstring)."""

    @property
    def cfg(self) -> EpisodeConfig:
        """The environment's config (at least ``i_max`` and ``horizon_m``)."""
        ...

    def reset(self, key: jax.Array) -> Any:
        """A new episode's state from ``key`` (uint32[2])."""
        ...

    def step(self, state: Any, candidate_index: jax.Array) -> tuple[Any, StepInfo]:
        """One decision: go to candidate slot ``candidate_index`` (int32[])."""
        ...

    def step_autoreset(self, state: Any, candidate_index: jax.Array, key: jax.Array) -> tuple[Any, StepInfo]:
        """``step``, then ``reset(key)`` where the episode ended."""
        ...

    def observe(self, state: Any) -> jax.Array:
        """float32[C, S, S]: the network input of ``state`` (one shape for every state)."""
        ...

    def select(self, state: Any, w: jax.Array) -> jax.Array:
        """int32[]: the candidate slot the filter layer picks at weight ``w`` (float32[] in [0, 1])."""
        ...


METHODS = ("reset", "step", "step_autoreset", "observe", "select")
OPTIONAL_METHODS = ("candidate_features",)
"""Members only the candidate scorer uses (see the module docstring); not checked."""
CONFIG_FIELDS = ("i_max", "horizon_m")


def require_environment(env) -> None:
    """``ValueError`` naming what ``env`` lacks of the ``Environment`` protocol (nothing when it has
    it all): the methods, a ``cfg`` with ``i_max`` and ``horizon_m``, and a hash."""
    missing = [name for name in METHODS if not callable(getattr(env, name, None))]
    cfg = getattr(env, "cfg", None)
    if cfg is None:
        missing.append("cfg")
    else:
        missing += [f"cfg.{name}" for name in CONFIG_FIELDS if not hasattr(cfg, name)]
    if type(env).__hash__ is None:
        missing.append("__hash__")
    if missing:
        raise ValueError(
            f"{type(env).__name__} is not a training environment (jaxplore.training.environment."
            f"Environment): it lacks {', '.join(missing)}"
        )
