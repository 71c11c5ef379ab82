"""The learned techniques: a trained policy file as a ``Chooser`` for the evaluation suite.

Every technique of the registry with a ``policy_file`` (``baselines.POLICY_TECHNIQUES``: ``learned``,
the w-policy, and ``learned_scorer``, the candidate scorer) is loaded here: ``load_technique(name,
path)`` reads ``path`` or the technique's shipped file (``default_policy_path(name)``) and checks
that it holds the kind of policy the technique runs.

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
from typing import Callable, NamedTuple, Optional

import jax
import jax.numpy as jnp

from jaxplore import scorer
from jaxplore.config import EnvConfig
from jaxplore.study.baselines import technique_spec
from jaxplore.study.episodes import Chooser

POLICY_DIR = Path(__file__).resolve().parents[1] / "policies"


def default_policy_path(technique: str = "learned") -> Path:
    """The policy file shipped for ``technique`` (its registry ``policy_file`` in ``jaxplore/policies``).

    ``learned``'s is ``default.msgpack`` (trained by the command in docs/training.md);
    ``learned_scorer``'s is ``scorer.msgpack`` (``train/configs/scorer40.yaml``). A strict policy file
    (``jaxplore.training.checkpoint``): its metadata hold the whole env and training configs it was
    trained with; the ``.yaml`` beside it is generated from them (``python -m train export-policy``),
    never edited by hand. ``ValueError`` for an unknown technique or one without a policy file.
    """
    spec = technique_spec(technique)
    if not spec.needs_policy:
        raise ValueError(f"technique {technique!r} is built in and has no policy file")
    return POLICY_DIR / spec.policy_file


def policy_path(technique: str, path=None) -> Path:
    """``path`` (a policy file, checkpoint or run folder) if given, else ``technique``'s shipped file."""
    return Path(path) if path else default_policy_path(technique)


def require_policy_file(technique: str, path=None) -> Path:
    """``policy_path(technique, path)``; ``FileNotFoundError`` naming it when nothing is there."""
    found = policy_path(technique, path)
    if not found.exists():
        raise FileNotFoundError(
            f"no policy file at {found} for technique {technique!r}: train one (docs/training.md) "
            "or give its path"
        )
    return found


class PolicyTechnique(NamedTuple):
    """A learned technique loaded from its policy file.

    Attributes:
        chooser: its ``Chooser`` (``chooser_from_apply``).
        kind: the file's policy kind, ``"weight"`` (the w-policy) or ``"scorer"``.
        decide: for the scorer, ``decide(state, carry) -> (slot int32[], carry, probs float32[K],
            entropy float32[])``, the very computation of ``chooser.choose`` with the scorer's
            distribution over the K slots and its entropy (nats) besides; None for the w-policy.
    """

    chooser: Chooser
    kind: str
    decide: Optional[Callable] = None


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


def scorer_decide(apply_fn, params, env):
    """The scorer's ``decide(state, carry) -> (slot, carry, probs, entropy)`` (``PolicyTechnique``):
    the most probable valid slot of its Categorical, and that distribution's float32[K]
    probabilities and entropy."""

    def decide(state, carry):
        obs = env.observe(state)[None]
        features = scorer.env_features(env, state)[None]
        batch_carry = jax.tree.map(lambda x: x[None], carry)
        first = state.step_count == 0
        new_carry, dist, _ = apply_fn(
            params, batch_carry, obs, first[None], features, scorer.features_valid(features)
        )
        new_carry = jax.tree.map(lambda x: x[0], new_carry)
        return dist.mode()[0], new_carry, dist.probs()[0], dist.entropy()[0]

    return decide


def _scorer_chooser(apply_fn, params, env) -> Chooser:
    """The candidate scorer's ``Chooser``: the most probable valid slot; w reported as NaN."""
    decide = scorer_decide(apply_fn, params, env)

    def init(key):
        c, h = apply_fn.initial_carry(1)
        return (c[0], h[0])

    def choose(state, carry, key):
        # The probabilities and the entropy are unused here, so jit drops their computation.
        index, new_carry, _, _ = decide(state, carry)
        return index, new_carry, jnp.float32(jnp.nan)

    return Chooser(init=init, choose=choose)


def _load(path, env, migrate: bool):
    """``(apply_fn, params, env)`` of the policy at ``path``; ``env`` defaults to the policy's own."""
    from jaxplore.sim.env import ExplorationEnv
    from jaxplore.training.checkpoint import load_policy

    apply_fn, params, env_cfg = load_policy(path, migrate=migrate)
    params = jax.tree.map(jnp.asarray, params)
    env = env if env is not None else ExplorationEnv(env_cfg)
    cfg = getattr(env, "cfg", None)
    if isinstance(cfg, EnvConfig):
        # The policy observes through ``env``: a region that is not a whole number of its cells would
        # fail at the policy's first decision, after a study's other techniques have run. Say it now.
        cfg.observation.cells_per_region(cfg.resolution_m)
    return apply_fn, params, env


def load_chooser(path, env=None, migrate: bool = False) -> Chooser:
    """A ``Chooser`` for the policy at ``path`` (a policy file, a checkpoint, or a run folder).

    ``env`` defaults to an ``ExplorationEnv`` of the policy's own training config; the observation
    depends only on the belief, the robot and the candidates, so the chooser also works in
    environments of other sizes (pass one, or let the evaluation's env call ``observe``).
    The file is loaded strictly: one whose config lacks fields or has unknown ones raises
    ``ValueError`` naming them, unless ``migrate=True`` (``training.checkpoint.load_policy``).
    """
    return chooser_from_apply(*_load(path, env, migrate))


def load_technique(technique: str, path=None, env=None, migrate: bool = False) -> PolicyTechnique:
    """The learned ``technique`` from ``path`` or its shipped file (``default_policy_path``).

    Loaded as ``load_chooser`` loads (``env``, ``migrate``). ``FileNotFoundError`` when there is no
    file; ``ValueError`` for a technique without a policy file, and for a file holding another kind
    of policy than the technique runs (a w-policy given as ``learned_scorer``'s, or the reverse).
    """
    found = require_policy_file(technique, path)
    apply_fn, params, env = _load(found, env, migrate)
    kind = getattr(apply_fn, "kind", "weight")
    expected = technique_spec(technique).policy_kind
    if kind != expected:
        raise ValueError(
            f"{found} holds a {kind!r} policy (train.policy.kind), but technique {technique!r} runs a "
            f"{expected!r} one"
        )
    decide = scorer_decide(apply_fn, params, env) if kind == "scorer" else None
    return PolicyTechnique(chooser_from_apply(apply_fn, params, env), kind, decide)
