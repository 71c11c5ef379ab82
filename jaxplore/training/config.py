"""``TrainConfig``: every knob of A2C / A3C training, and the split of world seeds.

World seeds. An environment is reset with ``world_key(seed) = jax.random.PRNGKey(seed)``; the key
fixes the world and the start pose. Training only ever uses seeds in ``TRAIN_SEEDS = [0, 10**6)``:
the actor-learners draw from ``[0, 999_000)`` and the test agent (training monitor) uses the fixed
block ``[999_000, 10**6)``. Evaluation (the comparison and scalability studies) must use seeds
``>= EVAL_SEED_START = 10**6``, so it runs on worlds the policy never trained on.

Dicts. ``config_to_dict`` / ``config_from_dict`` turn any (nested) frozen config dataclass into
JSON-ready dicts and back, so checkpoints and YAML files describe themselves.
``config_dict_mismatch`` names (as dotted paths) the fields a dict lacks or has in excess, and
``complete_config_dict`` fills / drops them with a note for each: what strict policy loading and
its explicit migration use (``jaxplore.training.checkpoint``).

Policy kinds. ``TrainConfig.policy`` (a ``PolicyConfig``) says which network is trained: the
paper's w-policy (``kind="weight"``, the default: ``policy.ActorCritic``, a Beta over w, then the
filter layer) or the candidate scorer (``kind="scorer"``: ``scorer.CandidateScorer``, a
Categorical over the candidate slots). Both share ``TrainConfig.network`` (the scorer's trunk and
LSTM) and the whole training code. Files written before the field existed hold no ``policy``:
``IMPLIED_WHEN_ABSENT`` says that its absence means the w-policy (module ``checkpoint``).
"""

from __future__ import annotations

import copy
import dataclasses
import json
import os
import typing
from dataclasses import dataclass, field

import jax

from jaxplore.policy import NetworkConfig
from jaxplore.scorer import ScorerConfig, ScorerSizes
from jaxplore.validation import require, require_fields

TRAIN_SEEDS = (0, 1_000_000)
"""World seeds ``[lo, hi)`` reserved for training (actor-learners and the test agent)."""
LEARNER_SEEDS = (0, 999_000)
"""World seeds the actor-learners draw their episodes from."""
TEST_AGENT_SEEDS = (999_000, 1_000_000)
"""World seeds of the test agent's fixed monitoring worlds (its world ``i`` is seed ``999_000 + i``)."""
EVAL_SEED_START = 1_000_000
"""The first seed evaluation may use; every seed below it may have been trained on."""


ADVANTAGES = ("critic", "gae", "group")
"""The policy-gradient advantages ``TrainConfig.advantage`` may name (see ``losses``)."""


POLICY_KINDS = ("weight", "scorer")
"""What ``PolicyConfig.kind`` may name: the paper's w-policy, or the candidate scorer."""


@dataclass(frozen=True)
class PolicyConfig(ScorerSizes):
    """Which policy training builds, and the scorer's own sizes.

    Attributes:
        kind: ``"weight"`` (default: the paper's CNN-LSTM choosing w for the filter layer) or
            ``"scorer"`` (``jaxplore.scorer.CandidateScorer``, choosing the candidate slot itself).
        (the rest): the scorer's sizes and its optional hybrid-rule prior (``scorer.ScorerSizes``;
            unused by the w-policy). Its trunk and LSTM are ``TrainConfig.network``.
    """

    kind: str = "weight"

    def __post_init__(self):
        require(
            self.kind in POLICY_KINDS,
            f"PolicyConfig.kind must be one of {', '.join(map(repr, POLICY_KINDS))}, got {self.kind!r}",
        )
        super().__post_init__()

    def scorer_config(self, network: NetworkConfig) -> ScorerConfig:
        """The ``ScorerConfig`` of these sizes on the trunk ``network``."""
        return ScorerConfig(network=network, **self.sizes())


IMPLIED_WHEN_ABSENT = {"policy": {"kind": "weight"}}
"""``TrainConfig`` fields a stored training config may lack, and what their absence means.

``policy`` was added after policy files and run folders existed; every file written before it
trained the paper's w-policy, so a file without ``train.policy`` is read (strictly, without a
migration note) as ``PolicyConfig(kind="weight")`` with the scorer sizes at their defaults, which
the w-policy never reads. A file that holds ``policy`` must hold all of its fields."""


def world_key(seed) -> jax.Array:
    """The reset key of world ``seed`` (an int, or a traced int32 inside jit)."""
    return jax.random.PRNGKey(seed)


@dataclass(frozen=True)
class TrainConfig:
    """How to train (the paper's values where it gives them).

    Attributes:
        mode: ``"a2c"`` (synchronous, batched, one jitted update) or ``"a3c"`` (asynchronous
            actor-learner threads, as in the paper).
        n_envs: environments per learner: the whole batch in A2C, each thread's batch in A3C (the
            paper: 1 environment per thread).
        n_steps: decisions per rollout (the n of the n-step return); ``None`` = the episode length
            ``i_max``, so with the paper's reward at the episode's end every rollout sees it.
        reset_at: when finished episodes restart: ``"rollout"`` (default; finished environments
            wait frozen, left out of the loss, and all restart when the rollout ends: one costly
            reset per rollout) or ``"step"`` (auto-reset at every decision). See
            ``trajectories.make_rollout``.
        reward: what the learner is paid: ``"episode"`` (the paper: eq. 6 on the last decision of
            an episode) or ``"dense"`` (each decision's own term of objective (2), normalised by
            D_h and the world's explorable cells; the same objective with immediate credit, see
            ``trajectories.dense_reward``). Logs always show eq. 6.
        advantage: what multiplies the policy's log-probability (``losses``): ``"critic"``
            (default: the n-step return minus the learned V, eq. 5), ``"gae"`` (the generalised
            advantage estimate with ``gae_lambda``; value target advantage + V) or ``"group"``
            (RLOO: the return minus the mean return of the other members of its group at the
            same step, who play the same world from the same start, so the world's variance
            cancels; needs ``group_size >= 2``, ``reset_at="rollout"`` and whole episodes in each
            rollout, ``n_steps`` None or >= ``i_max``). The critic is trained in every mode (with
            ``"group"`` only for logging and as the baseline of a member left running alone).
        group_size: environments per group, ``G``: environments ``[g G, (g + 1) G)`` reset on
            the same world key whenever their group resets (at a rollout's end, all together:
            with ``reset_at="rollout"`` a group restarts when any member has finished, so an
            unfinished member's episode is cut there, bootstrapped, as at any rollout's end).
            ``G`` must divide ``n_envs`` (in A3C each thread's batch; data-parallel: each device's
            batch, checked by ``distributed.DataParallel``). ``G > 1`` with ``"critic"`` or
            ``"gae"`` only makes worlds shared (fewer distinct worlds per update, no variance
            gain); with ``reset_at="step"`` members share a world when they reset at the same
            decision (always, for episodes of fixed length).
        gae_lambda: GAE's lambda in [0, 1] (``advantage="gae"``; 1 = the n-step advantage).
        group_normalise: divide the group advantage by the std of the group's returns at that
            step (GRPO-style; a per-group rescale, not strictly unbiased).
        updates: gradient updates in total (A3C: summed over all threads).
        minutes: optional wall-time budget; the run stops (and checkpoints) when it is spent.
        gamma: discount (paper: 0.99).
        lr: learning rate (paper: 1e-4).
        optimizer: ``"adam"`` (default: robust to the reward scale) or ``"rmsprop"`` (the original
            A3C's shared RMSProp, ``rmsprop_decay``, ``eps``).
        rmsprop_decay: RMSProp's squared-gradient decay.
        eps: the optimiser's epsilon.
        max_grad_norm: gradients are clipped to this global norm (``optax.clip_by_global_norm``).
        value_coef: weight of the value loss.
        entropy_coef: weight of the entropy bonus.
        n_threads: A3C actor-learner threads; ``None`` = ``os.cpu_count()`` (paper: 10).
        seed: the run's seed (initial parameters and every world seed drawn in training).
        log_every: updates between CSV log rows.
        checkpoint_every: updates between checkpoints (and one at the end).
        eval_every: updates between test-agent evaluations (0 = none).
        n_eval_worlds: fixed worlds of the test agent (seeds ``TEST_AGENT_SEEDS[0] + i``).
        exact_resume: A2C checkpoints also hold the environments' and LSTM's state and the key, so
            a resumed run continues bit for bit as if uninterrupted (costs checkpoint size).
        network: the actor-critic's sizes (with ``policy.kind="scorer"``: the scorer's trunk and LSTM).
        policy: which policy is trained (``PolicyConfig``: the w-policy by default, or the scorer).
    """

    mode: str = "a2c"
    n_envs: int = 16
    n_steps: int | None = None
    reset_at: str = "rollout"
    reward: str = "episode"
    advantage: str = "critic"
    group_size: int = 1
    gae_lambda: float = 0.95
    group_normalise: bool = False
    updates: int = 1000
    minutes: float | None = None
    gamma: float = 0.99
    lr: float = 1e-4
    optimizer: str = "adam"
    rmsprop_decay: float = 0.99
    eps: float = 1e-5
    max_grad_norm: float = 0.5
    value_coef: float = 0.5
    entropy_coef: float = 0.01
    n_threads: int | None = None
    seed: int = 0
    log_every: int = 1
    checkpoint_every: int = 50
    eval_every: int = 50
    n_eval_worlds: int = 8
    exact_resume: bool = True
    network: NetworkConfig = field(default_factory=NetworkConfig)
    policy: PolicyConfig = field(default_factory=PolicyConfig)

    def __post_init__(self):
        self._check_choices()
        require_fields(self, ("n_envs", "log_every", "checkpoint_every"), ">= 1", lambda v: v >= 1)
        self._check_groups()
        require_fields(self, ("n_steps", "n_threads"), ">= 1 or None", lambda v: v is None or v >= 1)
        counts = ("updates", "seed", "eval_every", "value_coef", "entropy_coef")
        require_fields(self, counts, ">= 0", lambda v: v >= 0)
        require_fields(self, ("lr", "max_grad_norm"), "> 0", lambda v: v > 0)
        require_fields(self, ("minutes",), "> 0 or None", lambda v: v is None or v > 0)
        require_fields(self, ("gamma", "gae_lambda"), "in [0, 1]", lambda v: 0.0 <= v <= 1.0)
        n_test_worlds = TEST_AGENT_SEEDS[1] - TEST_AGENT_SEEDS[0]
        require_fields(
            self, ("n_eval_worlds",), f"in [1, {n_test_worlds}]", lambda v: 1 <= v <= n_test_worlds
        )

    def _check_choices(self) -> None:
        """The fields that name one of a few options."""
        for name, options in (
            ("mode", ("a2c", "a3c")),
            ("optimizer", ("adam", "rmsprop")),
            ("reset_at", ("rollout", "step")),
            ("reward", ("episode", "dense")),
            ("advantage", ADVANTAGES),
        ):
            value = getattr(self, name)
            require(
                value in options,
                f"TrainConfig.{name} must be one of {', '.join(map(repr, options))}, got {value!r}",
            )
        require(
            isinstance(self.group_normalise, bool),
            f"TrainConfig.group_normalise must be true or false, got {self.group_normalise!r}",
        )

    def _check_groups(self) -> None:
        """``group_size`` against the batch, and what ``advantage="group"`` needs."""
        require(
            isinstance(self.group_size, int) and self.group_size >= 1,
            f"TrainConfig.group_size must be an int >= 1, got {self.group_size!r}",
        )
        batch = "n_envs, each A3C thread's batch," if self.mode == "a3c" else "n_envs"
        require(
            self.n_envs % self.group_size == 0,
            f"TrainConfig.group_size ({self.group_size}) must divide {batch} ({self.n_envs}): the "
            f"environments form n_envs / group_size groups",
        )
        if self.advantage == "group":
            require(
                self.group_size >= 2,
                f"TrainConfig with advantage='group' needs group_size >= 2 (a leave-one-out baseline), "
                f"got {self.group_size}",
            )
            require(
                self.reset_at == "rollout",
                f"TrainConfig with advantage='group' needs reset_at='rollout' (with 'step' the members of "
                f"a group reset at different decisions and stop sharing their world), got {self.reset_at!r}",
            )

    @property
    def scorer(self) -> ScorerConfig:
        """The candidate scorer's ``ScorerConfig`` (trunk ``network``, sizes from ``policy``)."""
        return self.policy.scorer_config(self.network)

    @property
    def threads(self) -> int:
        """The number of A3C actor-learner threads this config runs."""
        return self.n_threads or os.cpu_count() or 1

    def replace(self, **changes) -> "TrainConfig":
        return dataclasses.replace(self, **changes)


def config_to_dict(cfg) -> dict:
    """A (nested) config dataclass -> a JSON-ready dict (tuples become lists)."""
    return dataclasses.asdict(cfg)


def config_from_dict(cls, data: dict | None, strict: bool = True):
    """Build config dataclass ``cls`` from a (nested) dict; missing fields keep their defaults.

    Unknown keys raise ``ValueError`` when ``strict`` (a typo in a YAML file), else are ignored
    (a checkpoint written by a newer version).
    """
    if data is not None and not isinstance(data, dict):
        raise ValueError(f"{cls.__name__}: expected a mapping, got {type(data).__name__}")
    data = dict(data or {})
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown and strict:
        raise ValueError(f"{cls.__name__} has no field(s) {unknown}; known: {sorted(names)}")
    kwargs = {}
    for name in names & set(data):
        value = data[name]
        sub = _dataclass_in(hints[name])
        if sub is not None and isinstance(value, dict):
            value = config_from_dict(sub, value, strict)
        elif isinstance(value, list):
            value = tuple(value)
        kwargs[name] = value
    return cls(**kwargs)


def _dataclass_in(hint):
    """The dataclass type inside a type hint like ``X`` or ``X | None``, else None."""
    if dataclasses.is_dataclass(hint):
        return hint
    for arg in typing.get_args(hint):
        if dataclasses.is_dataclass(arg):
            return arg
    return None


def _field_defaults(cls) -> dict:
    """``{field: default}`` of config dataclass ``cls`` as JSON-ready values (nested configs as
    dicts); a field without a default is left out."""
    out = {}
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            value = f.default
        elif f.default_factory is not dataclasses.MISSING:
            value = f.default_factory()
        else:
            continue
        out[f.name] = config_to_dict(value) if dataclasses.is_dataclass(value) else value
    return out


def config_dict_mismatch(cls, data: dict, prefix: str) -> tuple[list[str], list[str]]:
    """``(missing, unknown)``: dotted paths (``prefix.section.field``) of the fields of config
    dataclass ``cls`` that ``data`` lacks, and of the keys of ``data`` that ``cls`` has no field for.

    Nested configs are compared field by field when ``data`` holds them as a dict; a nested
    config missing as a whole is one missing path (``env.frontier``). Both lists are sorted.
    """
    if not isinstance(data, dict):
        raise ValueError(f"{prefix}: expected a mapping of {cls.__name__} fields, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    missing = [f"{prefix}.{n}" for n in names if n not in data]
    unknown = [f"{prefix}.{k}" for k in data if k not in names]
    for n in names:
        sub = _dataclass_in(hints[n])
        if sub is not None and isinstance(data.get(n), dict):
            m, u = config_dict_mismatch(sub, data[n], f"{prefix}.{n}")
            missing += m
            unknown += u
    return sorted(missing), sorted(unknown)


def complete_config_dict(
    cls, data: dict, prefix: str, defaults: dict | None = None
) -> tuple[dict, list[str]]:
    """``data`` with every field of ``cls`` it lacks set to today's default and every key ``cls``
    has no field for dropped; and one note per change (``"env.frontier.neighbourhood: missing,
    filled with today's default 4"``), in the order of ``config_dict_mismatch``'s paths.

    ``defaults`` (JSON-ready, nested) overrides the fields' own defaults (a parent's default
    instance of a nested config). Pure: ``data`` is not modified. Raises ``ValueError`` for a
    missing field that has no default.
    """
    if not isinstance(data, dict):
        raise ValueError(f"{prefix}: expected a mapping of {cls.__name__} fields, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    defaults = {**_field_defaults(cls), **(defaults or {})}
    out, notes = {}, []
    for f in dataclasses.fields(cls):
        path = f"{prefix}.{f.name}"
        if f.name not in data:
            if f.name not in defaults:
                raise ValueError(f"{path}: missing and has no default; give its value")
            out[f.name] = copy.deepcopy(defaults[f.name])
            notes.append(f"{path}: missing, filled with today's default {json.dumps(defaults[f.name])}")
            continue
        value, sub = data[f.name], _dataclass_in(hints[f.name])
        if sub is not None and isinstance(value, dict):
            sub_defaults = defaults.get(f.name) if isinstance(defaults.get(f.name), dict) else None
            value, sub_notes = complete_config_dict(sub, value, path, sub_defaults)
            notes += sub_notes
        out[f.name] = copy.deepcopy(value)
    for key in data:
        if key not in out:
            notes.append(
                f"{prefix}.{key}: unknown to this jaxplore, dropped (was "
                f"{json.dumps(data[key], default=repr)})"
            )
    return out, sorted(notes, key=lambda n: n.split(":", 1)[0])
