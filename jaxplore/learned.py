"""The learned techniques: a trained policy file as a ``Chooser`` for the evaluation suite.

The paper's w-policy: at every decision the policy sees the 3 x 64 x 64 observation of the
current state, outputs the deterministic weight w (the mean of its Beta distribution) and the
filter layer picks the frontier. The candidate scorer (``jaxplore.scorer``; a file trained with
``policy.kind = "scorer"``) sees the observation and every candidate's features and picks the most
probable valid slot itself (the mode of its Categorical); it has no w, so its chooser reports w as
NaN, as the hand-tuned rules do. The LSTM state is carried from decision to decision within an
episode, starting from zeros.
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp

from jaxplore import scorer
from jaxplore.rollout import Chooser

POLICY_DIR = Path(__file__).resolve().parent / "policies"


def default_policy_path() -> Path:
    """The policy shipped with the package (trained by the command in docs/training.md).

    A strict policy file (``jaxplore.training.checkpoint``): its metadata hold the whole env and
    training configs it was trained with; ``default.yaml`` beside it is generated from them
    (``python -m train export-policy``), never edited by hand.
    """
    return POLICY_DIR / "default.msgpack"


def chooser_from_apply(apply_fn, params, env) -> Chooser:
    """A ``Chooser`` running ``apply_fn`` with ``params`` in ``env``: a ``training.checkpoint``
    ``PolicyApply`` (the w-policy) or ``ScorerApply`` (the candidate scorer, ``apply_fn.kind``)."""
    if getattr(apply_fn, "kind", "weight") == "scorer":
        return _scorer_chooser(apply_fn, params, env)

    def init(key):
        c, h = apply_fn.initial_carry(1)
        return (c[0], h[0])

    def choose(state, carry, key):
        obs = env.observe(state)[None]
        batch_carry = jax.tree.map(lambda x: x[None], carry)
        first = state.step_count == 0
        new_carry, dist, _ = apply_fn(params, batch_carry, obs, first[None])
        w = dist.mean()[0]
        return env.select(state, w), jax.tree.map(lambda x: x[0], new_carry), w

    return Chooser(init=init, choose=choose)


def _scorer_chooser(apply_fn, params, env) -> Chooser:
    """The candidate scorer's ``Chooser``: the most probable valid slot; w reported as NaN."""

    def init(key):
        c, h = apply_fn.initial_carry(1)
        return (c[0], h[0])

    def choose(state, carry, key):
        obs = env.observe(state)[None]
        features = scorer.env_features(env, state)[None]
        batch_carry = jax.tree.map(lambda x: x[None], carry)
        first = state.step_count == 0
        new_carry, dist, _ = apply_fn(
            params, batch_carry, obs, first[None], features, scorer.features_valid(features)
        )
        index = dist.mode()[0]
        return index, jax.tree.map(lambda x: x[0], new_carry), jnp.float32(jnp.nan)

    return Chooser(init=init, choose=choose)


def load_chooser(path, env=None, migrate: bool = False) -> Chooser:
    """A ``Chooser`` for the policy at ``path`` (a policy file, a checkpoint, or a run folder).

    ``env`` defaults to an ``ExplorationEnv`` of the policy's own training config; the observation
    depends only on the belief, the robot and the candidates, so the chooser also works in
    environments of other sizes (pass one, or let the evaluation's env call ``observe``).
    The file is loaded strictly: one whose config lacks fields or has unknown ones raises
    ``ValueError`` naming them, unless ``migrate=True`` (``training.checkpoint.load_policy``).
    """
    from jaxplore.env import ExplorationEnv
    from jaxplore.training.checkpoint import load_policy

    apply_fn, params, env_cfg = load_policy(path, migrate=migrate)
    params = jax.tree.map(jnp.asarray, params)
    return chooser_from_apply(apply_fn, params, env if env is not None else ExplorationEnv(env_cfg))
