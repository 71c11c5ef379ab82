"""Classic frontier-selection techniques the paper compares against, plus two more.

Every technique is a pure function ``choose(state: EnvState, key) -> int32[]`` (a candidate slot),
jit- and vmap-able over environment states, so the evaluation suite runs all of them in the same
compiled episode loop. ``TECHNIQUES`` names them; ``get_technique(name)`` looks one up.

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

from typing import Callable

import jax
import jax.numpy as jnp

from jaxplore import grid
from jaxplore.env import EnvState, select

Technique = Callable[[EnvState, jax.Array], jax.Array]

POLICY_RADIUS_M = 10.0
EXPLORE_LITE_POTENTIAL_SCALE = 3.0
EXPLORE_LITE_GAIN_SCALE = 1.0


def _argmin_valid(values: jax.Array, valid: jax.Array) -> jax.Array:
    return jnp.argmin(jnp.where(valid, values, jnp.inf)).astype(jnp.int32)


def nearest(state: EnvState, key: jax.Array | None = None) -> jax.Array:
    """Cost: the valid candidate with the shortest path distance."""
    return _argmin_valid(state.candidates.distance, state.candidates.valid)


def utility(state: EnvState, key: jax.Array | None = None) -> jax.Array:
    """Utility: the valid candidate with the largest information gain."""
    return _argmin_valid(-state.candidates.gain, state.candidates.valid)


def hybrid(weight_distance: float) -> Technique:
    """Hybrid: the filter layer with ``w = weight_distance`` (and ``1 - w`` on information gain)."""

    def choose(state: EnvState, key: jax.Array | None = None) -> jax.Array:
        return select(state.candidates, jnp.float32(weight_distance))

    choose.__name__ = f"hybrid_{int(round(weight_distance * 100))}_{int(round((1 - weight_distance) * 100))}"
    return choose


def _offsets_m(state: EnvState, resolution: float) -> jax.Array:
    """float32[K, 2]: (dx, dy) from the robot to every candidate, metres."""
    return grid.cell_to_world(state.candidates.rc, resolution) - state.pose[:2]


def uniform_random(state: EnvState, key: jax.Array) -> jax.Array:
    """Random: a uniformly random valid candidate."""
    logits = jnp.where(state.candidates.valid, 0.0, -jnp.inf)
    any_valid = jnp.any(state.candidates.valid)
    return jnp.where(any_valid, jax.random.categorical(key, logits), 0).astype(jnp.int32)


def clockwise_policy(resolution: float, radius_m: float = POLICY_RADIUS_M) -> Technique:
    """Policy: from the heading, the first valid candidate clockwise within ``radius_m``; else random.

    The clockwise angle of a candidate is ``(yaw - bearing) mod 2 pi`` in [0, 2 pi): 0 straight
    ahead, growing to the right. A candidate exactly ahead comes first.
    """

    def choose(state: EnvState, key: jax.Array) -> jax.Array:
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

    def choose(state: EnvState, key: jax.Array | None = None) -> jax.Array:
        distance = jnp.linalg.norm(_offsets_m(state, resolution), axis=-1)
        size_m = state.candidates.size.astype(jnp.float32) * resolution
        return _argmin_valid(potential_scale * distance - gain_scale * size_m, state.candidates.valid)

    choose.__name__ = "explore_lite"
    return choose


PAPER_BASELINES = ("cost", "utility", "hybrid_75_25", "hybrid_50_50", "hybrid_25_75", "policy")
"""The six techniques of the paper's comparison, in its order."""

BASELINES = PAPER_BASELINES + ("explore_lite", "random")
"""Every built-in technique (the learned policy joins through ``jaxplore.evaluation``)."""


def get_technique(name: str, resolution: float) -> Technique:
    """The built-in technique called ``name`` for a belief grid of ``resolution`` metres a cell."""
    table: dict[str, Callable[[], Technique]] = {
        "cost": lambda: nearest,
        "utility": lambda: utility,
        "hybrid_75_25": lambda: hybrid(0.75),
        "hybrid_50_50": lambda: hybrid(0.50),
        "hybrid_25_75": lambda: hybrid(0.25),
        "policy": lambda: clockwise_policy(resolution),
        "explore_lite": lambda: explore_lite(resolution),
        "random": lambda: uniform_random,
    }
    if name not in table:
        raise ValueError(f"unknown technique {name!r}; the built-in ones are: {', '.join(BASELINES)}")
    return table[name]()
