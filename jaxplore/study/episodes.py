"""Run whole episodes with a technique inside one compiled program, and log every decision.

A technique here is a ``Chooser``: ``init(key) -> carry`` and ``choose(state, carry, key) -> (slot,
carry, w)``. The carry holds recurrent state (the learned policy's LSTM); the built-in baselines
carry nothing. ``from_baseline`` wraps a ``jaxplore.study.baselines`` function.

``run_episode`` keeps deciding until the episode is done or ``max_decisions`` is reached, with a
``while_loop`` (a batch under ``vmap`` stops when its last episode does), and writes each decision
into fixed-size buffers, so episodes of any length share one compile.

Victims (beyond the paper): ``n_victims`` cells drawn uniformly from the world's explorable free
cells. A victim counts as found once its cell is known in the belief: a cell becomes known only
when a beam reaches it, so that is exactly "within sensor range, in the field of view, with line
of sight" at some scan.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxplore.sim import grid
from jaxplore.sim.env import DecisionInputs, ExplorationEnv
from jaxplore.sim.worlds import World


class Chooser(NamedTuple):
    """A technique with (possibly empty) recurrent state."""

    init: Callable[[jax.Array], Any]
    choose: Callable[[DecisionInputs, Any, jax.Array], tuple[jax.Array, Any, jax.Array]]


def from_baseline(technique) -> Chooser:
    """A ``Chooser`` for a stateless ``technique(state, key) -> slot`` (w is reported as NaN)."""

    def choose(state, carry, key):
        return technique(state, key), carry, jnp.float32(jnp.nan)

    return Chooser(init=lambda key: jnp.zeros((), jnp.float32), choose=choose)


@struct.dataclass
class EpisodeLog:
    """Everything one episode did, decision by decision (T = max_decisions; padded past ``n_steps``)."""

    n_steps: jax.Array  # int32[]: decisions taken
    gain: jax.Array  # float32[T]: g_i, cells
    distance: jax.Array  # float32[T]: d_i, metres
    coverage: jax.Array  # float32[T]: coverage after decision i
    travelled_m: jax.Array  # float32[T]: cumulative distance after decision i
    pose: jax.Array  # float32[T, 3]: pose after decision i
    goal_rc: jax.Array  # int32[T, 2]: the chosen candidate cell of decision i
    w: jax.Array  # float32[T]: the weight the technique used (NaN for rule-based ones)
    n_candidates: jax.Array  # int32[T]: valid candidates at decision i
    victims_found: jax.Array  # int32[T]: victims found after decision i
    initial_coverage: jax.Array  # float32[]: coverage after the reset scan
    initial_victims: jax.Array  # int32[]: victims found by the reset scan
    final_coverage: jax.Array  # float32[]
    explorable_cells: jax.Array  # int32[]
    start: jax.Array  # float32[3]
    belief: jax.Array  # int8[H, W]: the final belief
    victims_rc: jax.Array  # int32[V, 2]
    # The route driven in decision i (``StepInfo.driven_path``), L = ``env.max_path_cells``. None in
    # logs assembled without it (e.g. eval/headroom.py's), whose figures then join the stops.
    driven_path: Optional[jax.Array] = None  # float32[T, L, 2]: (x, y) metres, padded with the stop
    n_driven: Optional[jax.Array] = None  # int32[T]: points of driven_path[i] in use (0 past n_steps)


def driven_route(driven_path, n_driven, n_steps: int) -> np.ndarray:
    """float64[P, 2]: the whole route of a host-side episode, (x, y) metres, start to last stop.

    Joins the first ``n_steps`` decisions' driven paths (``EpisodeLog.driven_path[i, :n_driven[i]]``);
    each begins where the previous one stopped, so that shared point is kept once.
    """
    driven_path, n_driven = np.asarray(driven_path), np.asarray(n_driven)
    if driven_path.ndim != 3 or driven_path.shape[-1] != 2 or n_driven.shape != driven_path.shape[:1]:
        raise ValueError(
            f"driven_path must be float[T, L, 2] with n_driven "
            f"int[T], got {driven_path.shape} and {n_driven.shape}"
        )
    if not 0 <= n_steps <= driven_path.shape[0]:
        raise ValueError(f"n_steps {n_steps} is outside [0, {driven_path.shape[0]}] (the log's decisions)")
    parts = [driven_path[i, (1 if i else 0) : max(int(n_driven[i]), 1)] for i in range(n_steps)]
    return np.concatenate(parts, axis=0).astype(np.float64) if parts else np.zeros((0, 2))


def place_victims(key: jax.Array, world: World, n_victims: int) -> jax.Array:
    """int32[V, 2]: victim cells drawn uniformly (with replacement) from explorable free cells."""
    free = world.explorable & ~world.occupied
    w = free.shape[1]
    logits = jnp.where(free.reshape(-1), 0.0, -jnp.inf)
    flat = jax.random.categorical(key, logits, shape=(n_victims,))
    return jnp.stack([flat // w, flat % w], axis=-1).astype(jnp.int32)


def _found(belief: jax.Array, victims_rc: jax.Array) -> jax.Array:
    return jnp.sum(belief[victims_rc[:, 0], victims_rc[:, 1]] != grid.UNKNOWN, dtype=jnp.int32)


def decision_record(state, next_state, info, victims_rc: jax.Array) -> dict:
    """What an episode log keeps of the decision from ``state`` to ``next_state`` (``info`` its
    ``StepInfo``): ``EpisodeLog``'s per-decision fields except the technique's ``w`` and the driven
    path. A victim is found once its cell is known."""
    return dict(
        gain=info.gain,
        distance=info.distance,
        coverage=info.coverage,
        travelled_m=info.travelled_m,
        pose=info.pose,
        goal_rc=state.candidates.rc[info.chosen],
        n_candidates=jnp.sum(state.candidates.valid, dtype=jnp.int32),
        victims_found=_found(next_state.belief, victims_rc),
    )


def episode_keys(key: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """The keys ``run_episode`` draws from an episode key: reset, victims, the technique's init, the
    decisions (decision ``i`` uses ``fold_in(loop, i)``); a replay of the episode uses the same."""
    key_reset, key_victims, key_chooser, key_loop = jax.random.split(key, 4)
    return key_reset, key_victims, key_chooser, key_loop


def run_episode(
    env: ExplorationEnv,
    chooser: Chooser,
    key: jax.Array,
    world: Optional[World] = None,
    max_decisions: int = 300,
    n_victims: int = 10,
) -> EpisodeLog:
    """One episode of ``chooser`` in ``world`` (or a generated one), until done or ``max_decisions``.

    The same ``key`` and world give the same episode; two techniques given the same key start from
    the same pose in the same world and face the same victims.

    Note: ``env.cfg.i_max`` still ends episodes; pass an env whose ``i_max >= max_decisions`` for
    "run until exploration is finished".
    """
    key_reset, key_victims, key_chooser, key_loop = episode_keys(key)
    state = env.reset(key_reset, world)
    victims_rc = place_victims(key_victims, state.world, n_victims)
    t = max_decisions
    buffers = dict(
        gain=jnp.zeros(t, jnp.float32),
        distance=jnp.zeros(t, jnp.float32),
        coverage=jnp.zeros(t, jnp.float32),
        travelled_m=jnp.zeros(t, jnp.float32),
        pose=jnp.zeros((t, 3), jnp.float32),
        goal_rc=jnp.zeros((t, 2), jnp.int32),
        w=jnp.full(t, jnp.nan, jnp.float32),
        n_candidates=jnp.zeros(t, jnp.int32),
        victims_found=jnp.zeros(t, jnp.int32),
        # Bounded like the planner's path (env.max_path_cells, the longest drive of one decision):
        # 8 bytes a point, e.g. 162 points a decision for a 40 m world at 0.2 m.
        driven_path=jnp.zeros((t, env.max_path_cells, 2), jnp.float32),
        n_driven=jnp.zeros(t, jnp.int32),
    )

    def cond(carry):
        i, state, _, _ = carry
        return (i < t) & ~state.done

    def body(carry):
        i, state, tech_carry, buf = carry
        slot, tech_carry, w = chooser.choose(state, tech_carry, jax.random.fold_in(key_loop, i))
        next_state, info = env.step(state, slot)
        record = dict(
            decision_record(state, next_state, info, victims_rc),
            w=jnp.asarray(w, jnp.float32),
            driven_path=info.driven_path,
            n_driven=info.n_driven,
        )
        buf = {name: buf[name].at[i].set(record[name]) for name in buf}
        return i + 1, next_state, tech_carry, buf

    init = (jnp.int32(0), state, chooser.init(key_chooser), buffers)
    initial_coverage, initial_victims = state.coverage, _found(state.belief, victims_rc)
    n_steps, final, _, buf = jax.lax.while_loop(cond, body, init)
    return EpisodeLog(
        n_steps=n_steps,
        initial_coverage=initial_coverage,
        initial_victims=initial_victims,
        final_coverage=final.coverage,
        explorable_cells=jnp.sum(final.world.explorable, dtype=jnp.int32),
        start=final.world.start,
        belief=final.belief,
        victims_rc=victims_rc,
        **buf,
    )
