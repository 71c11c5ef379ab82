"""Classic frontier-selection techniques the paper compares against, plus two more.

Every technique is a pure function ``choose(state, key) -> int32[]`` (a candidate slot; ``state`` an
``env.EnvState`` or a robot's ``env.DecisionState``),
jit- and vmap-able over environment states, so the evaluation suite runs all of them in the same
compiled episode loop.

``TECHNIQUES`` is the one registry of technique names (after gymnax's and Jumanji's
``registration``): a ``TechniqueSpec`` per name with its one-line description, the filter layer's
weight where it has one, and how to build its chooser. The evaluation suite, the command line and
the robot-side ``Explorer`` all read it; ``get_technique(name, resolution)`` builds one. The
learned techniques are registered too, but their choosers need a policy file
(``jaxplore.study.learned.load_technique``), so their entries have no builder; each names its shipped
file in ``jaxplore/policies/`` instead (``POLICY_TECHNIQUES``):

- ``learned``: the paper's w-policy (``default.msgpack``).
- ``learned_scorer``: the candidate scorer (``jaxplore.scorer``, beyond the paper), which picks the
  candidate itself (``scorer.msgpack``; where a technique's file is absent it is skipped).

- ``cost``: the nearest frontier by path distance (paper: "Cost").
- ``utility``: the largest information gain (paper: "Utility").
- ``hybrid_75_25``, ``hybrid_50_50``, ``hybrid_25_75``: the filter layer with a fixed weight on
  distance cost (0.75, 0.5, 0.25) and the rest on information gain (paper: "Hybrid").
- ``policy``: starting from the robot's heading, the first frontier clockwise within 10 m (straight
  line from the robot); if none lies within 10 m, a uniformly random one (paper: "Policy", after
  its ref. [8]).
- ``explore_lite``: the rule of ROS ``explore_lite``: cost = potential_scale * (straight-line distance
  to the frontier, m) - gain_scale * (frontier size, m = cells * resolution), potential_scale 3,
  gain_scale 1; the lowest cost wins.
- ``random``: a uniformly random valid frontier.

Ties go to the lowest slot everywhere (``argmin`` / ``argmax`` semantics). With no valid
candidate every technique returns slot 0, which the environment treats as a no-op on a finished
episode.
"""

from __future__ import annotations

import types
from dataclasses import dataclass
from typing import Callable, Mapping, Optional

import jax
import jax.numpy as jnp

from jaxplore.sim import grid
from jaxplore.sim.env import DecisionInputs, select

Technique = Callable[[DecisionInputs, jax.Array], jax.Array]

POLICY_RADIUS_M = 10.0
EXPLORE_LITE_POTENTIAL_SCALE = 3.0
EXPLORE_LITE_GAIN_SCALE = 1.0


def _argmin_valid(values: jax.Array, valid: jax.Array) -> jax.Array:
    return jnp.argmin(jnp.where(valid, values, jnp.inf)).astype(jnp.int32)


def nearest(state: DecisionInputs, key: jax.Array | None = None) -> jax.Array:
    """Cost: the valid candidate with the shortest path distance."""
    return _argmin_valid(state.candidates.distance, state.candidates.valid)


def utility(state: DecisionInputs, key: jax.Array | None = None) -> jax.Array:
    """Utility: the valid candidate with the largest information gain."""
    return _argmin_valid(-state.candidates.gain, state.candidates.valid)


def hybrid_name(weight_distance: float) -> str:
    """The name of the hybrid with ``w = weight_distance``: ``hybrid_<100 w>_<100 (1 - w)>``, e.g.
    ``hybrid_75_25``."""
    return f"hybrid_{int(round(weight_distance * 100))}_{int(round((1 - weight_distance) * 100))}"


def hybrid(weight_distance: float) -> Technique:
    """Hybrid: the filter layer with ``w = weight_distance`` (and ``1 - w`` on information gain)."""

    def choose(state: DecisionInputs, key: jax.Array | None = None) -> jax.Array:
        return select(state.candidates, jnp.float32(weight_distance))

    choose.__name__ = hybrid_name(weight_distance)
    return choose


def _offsets_m(state: DecisionInputs, resolution: float) -> jax.Array:
    """float32[K, 2]: (dx, dy) from the robot to every candidate, metres."""
    return grid.cell_to_world(state.candidates.rc, resolution) - state.pose[:2]


def uniform_random(state: DecisionInputs, key: jax.Array) -> jax.Array:
    """Random: a uniformly random valid candidate."""
    logits = jnp.where(state.candidates.valid, 0.0, -jnp.inf)
    any_valid = jnp.any(state.candidates.valid)
    return jnp.where(any_valid, jax.random.categorical(key, logits), 0).astype(jnp.int32)


def clockwise_policy(resolution: float, radius_m: float = POLICY_RADIUS_M) -> Technique:
    """Policy: from the heading, the first valid candidate clockwise within ``radius_m``; else random.

    The clockwise angle of a candidate is ``(yaw - bearing) mod 2 pi`` in [0, 2 pi): 0 straight
    ahead, growing to the right. A candidate exactly ahead comes first.
    """

    def choose(state: DecisionInputs, key: jax.Array) -> jax.Array:
        offset = _offsets_m(state, resolution)
        bearing = jnp.arctan2(offset[:, 1], offset[:, 0])
        clockwise = jnp.mod(state.pose[2] - bearing, 2.0 * jnp.pi)
        near = state.candidates.valid & (jnp.linalg.norm(offset, axis=-1) <= radius_m)
        first = _argmin_valid(clockwise, near)
        return jnp.where(jnp.any(near), first, uniform_random(state, key)).astype(jnp.int32)

    choose.__name__ = "policy"
    return choose


def explore_lite(
    resolution: float,
    potential_scale: float = EXPLORE_LITE_POTENTIAL_SCALE,
    gain_scale: float = EXPLORE_LITE_GAIN_SCALE,
) -> Technique:
    """explore_lite: lowest ``potential_scale * distance_m - gain_scale * size_m``."""

    def choose(state: DecisionInputs, key: jax.Array | None = None) -> jax.Array:
        distance = jnp.linalg.norm(_offsets_m(state, resolution), axis=-1)
        size_m = state.candidates.size.astype(jnp.float32) * resolution
        return _argmin_valid(potential_scale * distance - gain_scale * size_m, state.candidates.valid)

    choose.__name__ = "explore_lite"
    return choose


@dataclass(frozen=True)
class TechniqueSpec:
    """One registered technique.

    Attributes:
        name: what the command line, the studies and ``ExplorerConfig.technique`` call it.
        description: one line for people (paper names in brackets).
        weight: the filter layer's weight ``w`` on distance that the technique's choice amounts to,
            reported as its w by the robot-side ``Explorer``: the hybrids' fixed weight, 1 for
            ``cost`` (distance only), 0 for ``utility`` (gain only); None for the rules that are no
            filter-layer weight and for the learned techniques (the w-policy's w is its own, per
            decision; the scorer has none).
        build: ``build(resolution) -> Technique`` for a belief grid of ``resolution`` metres a
            cell; None when the chooser needs a policy file.
        paper: one of the techniques of the paper's comparison.
        policy_file: for a technique whose chooser is a trained policy, the name of its shipped
            policy file in ``jaxplore/policies/`` (``jaxplore.study.learned.default_policy_path``; the file
            may be absent until one is trained); None for the built-in techniques.
        policy_kind: the kind of policy its file must hold (``TrainConfig.policy.kind``: ``"weight"``
            for the w-policy, ``"scorer"`` for the candidate scorer); None with ``policy_file``.

    Exactly one of ``build`` and ``policy_file`` is given (``ValueError`` otherwise).
    """

    name: str
    description: str
    weight: Optional[float] = None
    build: Optional[Callable[[float], Technique]] = None
    paper: bool = False
    policy_file: Optional[str] = None
    policy_kind: Optional[str] = None

    def __post_init__(self):
        if (self.build is None) == (self.policy_file is None):
            raise ValueError(f"technique {self.name!r}: give exactly one of build and policy_file")
        if (self.policy_kind is None) != (self.policy_file is None):
            raise ValueError(f"technique {self.name!r}: policy_kind goes with policy_file, and only with it")

    @property
    def needs_policy(self) -> bool:
        """True when the chooser is built from a policy file (``policy_file``) rather than by ``build``."""
        return self.policy_file is not None


def _hybrid_spec(weight_distance: float) -> TechniqueSpec:
    gain_share = 1.0 - weight_distance
    return TechniqueSpec(
        hybrid_name(weight_distance),
        f"the filter layer with w = {weight_distance:g} on distance, {gain_share:g} on gain (paper: Hybrid)",
        weight=weight_distance,
        build=lambda resolution: hybrid(weight_distance),
        paper=True,
    )


_REGISTRY = (
    TechniqueSpec(
        "learned",
        "the trained CNN-LSTM policy choosing w at every decision (paper: A3C); needs a policy file",
        policy_file="default.msgpack",
        policy_kind="weight",
    ),
    TechniqueSpec(
        "learned_scorer",
        "the candidate scorer choosing the frontier itself (beyond the paper); needs a policy file",
        policy_file="scorer.msgpack",
        policy_kind="scorer",
    ),
    TechniqueSpec(
        "cost",
        "the nearest frontier by path distance (paper: Cost)",
        weight=1.0,
        build=lambda resolution: nearest,
        paper=True,
    ),
    TechniqueSpec(
        "utility",
        "the frontier with the largest information gain (paper: Utility)",
        weight=0.0,
        build=lambda resolution: utility,
        paper=True,
    ),
    _hybrid_spec(0.75),
    _hybrid_spec(0.50),
    _hybrid_spec(0.25),
    TechniqueSpec(
        "policy",
        f"the first frontier clockwise from the heading within {POLICY_RADIUS_M:g} m, "
        "else a random one (paper: Policy)",
        build=clockwise_policy,
        paper=True,
    ),
    TechniqueSpec(
        "explore_lite",
        f"ROS explore_lite's rule: the lowest {EXPLORE_LITE_POTENTIAL_SCALE:g} x "
        f"straight-line distance - {EXPLORE_LITE_GAIN_SCALE:g} x frontier size (m)",
        build=explore_lite,
    ),
    TechniqueSpec("random", "a uniformly random valid frontier", build=lambda resolution: uniform_random),
)

TECHNIQUES: Mapping[str, TechniqueSpec] = types.MappingProxyType({spec.name: spec for spec in _REGISTRY})
"""Every technique by name, in the order the studies list them (read-only)."""

PAPER_BASELINES = tuple(name for name, spec in TECHNIQUES.items() if spec.paper)
"""The six techniques of the paper's comparison, in its order."""

BASELINES = tuple(name for name, spec in TECHNIQUES.items() if not spec.needs_policy)
"""Every built-in technique, i.e. every one with a builder (the learned ones need a policy file)."""

POLICY_TECHNIQUES = tuple(name for name, spec in TECHNIQUES.items() if spec.needs_policy)
"""Every technique whose chooser is a trained policy file (``TechniqueSpec.policy_file``)."""


def technique_spec(name: str) -> TechniqueSpec:
    """The registry entry called ``name``; ``ValueError`` naming the registered ones otherwise."""
    if name not in TECHNIQUES:
        raise ValueError(f"unknown technique {name!r}; choose from: {', '.join(TECHNIQUES)}")
    return TECHNIQUES[name]


def get_technique(name: str, resolution: float) -> Technique:
    """The built-in technique called ``name`` for a belief grid of ``resolution`` metres a cell.

    ``ValueError`` for an unknown name (naming the built-in ones) and for a learned technique, whose
    chooser needs a policy file (``jaxplore.study.learned.load_technique``).
    """
    spec = TECHNIQUES.get(name)
    if spec is None:
        raise ValueError(f"unknown technique {name!r}; the built-in ones are: {', '.join(BASELINES)}")
    if spec.needs_policy:
        raise ValueError(
            f"technique {name!r} needs a policy file: build its chooser with "
            f"jaxplore.study.learned.load_technique({name!r}, path)"
        )
    return spec.build(resolution)
