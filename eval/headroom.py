"""Headroom: how much could any policy that picks w (or the candidate itself) gain in the comparison worlds?

The comparison study (``jaxplore compare``) scores the learned policy level with Hybrid 0.75/0.25
and 0.50/0.50. Before more training, this script measures ceilings in the same worlds (evaluation
seeds from 1,000,000, the same config as ``jaxplore compare --resolution 0.2``: 40 m worlds,
171 beams, every episode until exploration is finished or ``--max-decisions``), all scored by the
paper's Fig. 6 value with the same ``D_h`` per world as the comparison (the learned policy's
distance; ``evaluation.score_against_reference``):

(c) references: ``learned`` (the shipped policy), ``hybrid_75_25``, ``hybrid_50_50``, ``cost``;
(a) fixed w: the filter layer with w in {0, 0.1, ..., 1}, one episode each. ``oracle_fixed_w`` is
    the best of them in each world, ``best_single_w`` the grid w with the best mean over all
    worlds (chosen on these same worlds, so both are in-sample). ``hybrid_50_50`` *is* w = 0.5:
    the same program, so its episodes are reused, not run twice;
(b) per-decision oracles that look ahead in the true world with the simulator itself: at every
    decision each option is tried on a copy of the state (``env.step`` under ``vmap``, the state's
    own key, so the copy's first step is exactly the step that is then executed), followed by the
    base rule (Hybrid ``--base-w``, default 0.50/0.50) for a look-ahead window, and the option
    with the best windowed score is executed:

    - ``w_oracle``: the options are the distinct candidates that some w of the grid selects;
    - ``candidate_oracle``: every valid candidate.

    The base rule's own choice is always among the options, so an oracle never scores a decision
    below the base rule's windowed score; on a tie it keeps the base rule's choice. A decision
    with one option only is executed without a look-ahead.

Windowed score (why): objective (2) is the area under the cumulative gain G(s) against distance
s (a step's gain counts from the start of its drive) up to ``D_h``. An option is scored by that
area over the *same distance window* for every option, from the distance travelled so far,
``s0``, to ``s0 + Delta`` (``--window-m``), of the gain made from this decision on:
``sum_j g_j * max(Delta - a_j, 0)``, ``a_j`` = the look-ahead distance before step j. It is computed
exactly with ``metrics.objective`` on the look-ahead's gains and its distances clipped at
``Delta``. The look-ahead takes as many base-rule decisions as covering ``Delta`` needs, at most
``--lookahead-cap``; if the cap is reached first, or the episode ends, G is held flat to the end
of the window (as objective (2) holds it after the last step). The fraction of look-aheads that hit
the cap is reported. Defaults: ``Delta = 30 m``, about one longest drive of one decision (32 m)
or 3-5 typical ones (6-11 m at 0.2 m): a window much shorter than a drive would not see what a
long drive reveals, a much longer one scores mostly the base rule's continuation. Cap 6: on 3
worlds, cap 4 left 18 % of the w-oracle's look-aheads short of the window (7 % of the candidate
oracle's), cap 6 2 % (1 %) at the same cost. These oracles cheat, they see the true world: an
upper-bound-ish ceiling, not a bound (greedy, with a fixed continuation rule, on a windowed
surrogate of the objective: a more accurate look-ahead can even score lower, the candidate oracle
made 0.838 on 3 worlds with cap 4 and 0.829 with cap 6).

Report: per technique the mean Fig. 6 value with a bootstrap 95 % CI, and its mean gain over the
best hybrid (the better mean of ``hybrid_75_25`` and ``best_single_w``) with a paired bootstrap
95 % CI and the Wilcoxon signed-rank p against it (``statistics.comparison_table``); the same for
the area-normalised objective (a common denominator per world, where the Fig. 6 value divides by
each episode's own total gain). The oracles' diagnostics: look-ahead decisions, options per
decision, decisions that left the base rule, capped look-aheads.

Cost: every option look-ahead is up to ``1 + cap`` full decisions, in ``--chunk``-sized vmapped
batches (one compile), ``--workers`` chunks at a time in threads, options sorted by their path
distance so that drives of similar length share a chunk. Small chunks are cheapest on a CPU: a
vmapped while loop runs as long as its longest member (measured on 40 m worlds, CPU time per
option, 55 options of 3 worlds: chunk 2 or 4 sorted 1.0, 8 sorted 1.25, 16 sorted 1.8, 16 in row
order 2.2, chunk 1 1.7). The candidate oracle tries ~24 candidates a decision and dominates. On the
2-core machine (3 worlds of 40 m, others' load 5-9: 232 CPU-s, 358 s wall) a world cost about
51 CPU-s (13 for its 14 reference and fixed-w episodes, 38 for the two oracles) plus about 80 CPU-s
of compiles once, so the default 20 worlds should take 12-18 min on 2 idle cores (1.5 to 1 core
busy); the wall and CPU time of each phase are printed and written.
``--quick``: 2 worlds of 12 m, 20 decisions (the test).

Outputs in ``--out`` (default ``results/headroom``): ``headroom.json`` (config, tables, per-world
values, oracle diagnostics, per-decision oracle logs) and ``headroom_worlds.csv`` (one row per
world: D_h, the best fixed w, every technique's Fig. 6 value).

    python eval/headroom.py [--worlds 20] [--max-decisions 300] [--window-m 30] [--lookahead-cap 6]
                            [--resolution 0.2] [--chunk 4] [--out results/headroom] [--quick]
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import importlib.util
import io
import json
import math
import os
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Optional, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxplore.cli import env_config
from jaxplore.sim import grid, metrics
from jaxplore.sim.env import EnvState, ExplorationEnv, select
from jaxplore.study import baselines, evaluation, learned, statistics
from jaxplore.study.episodes import EpisodeLog, decision_record, from_baseline, place_victims
from jaxplore.study.evaluation import EpisodeResult
from jaxplore.study.report import atomic_write_text

# eval/harness.py, the set-up every eval script shares, loaded from beside this file (its docstring: why).
_spec = importlib.util.spec_from_file_location("harness", Path(__file__).with_name("harness.py"))
harness = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(harness)

W_GRID = tuple(round(0.1 * i, 1) for i in range(11))
"""The fixed weights of (a) and the w-oracle's options."""

OPTION_SETS = ("w", "candidate", "base")
"""Option sets of the per-decision oracle: ``w`` (candidates some grid w selects), ``candidate``
(every valid one), ``base`` (the base rule's choice only: the oracle loop then replays the base
rule, a check of the loop against ``episodes.run_episode``)."""

ORACLE_NAMES = {"w": "w_oracle", "candidate": "candidate_oracle", "base": "base_replay"}
REFERENCES = ("learned", "hybrid_75_25", "hybrid_50_50", "cost")
QUICK = dict(
    worlds=2,
    size=12.0,
    max_decisions=20,
    window_m=6.0,
    lookahead_cap=2,
    chunk=4,
    bootstrap=200,
    out="results/headroom_quick",
)


def w_name(w: float) -> str:
    return f"w={w:.1f}"


# --------------------------------------------------------------------------- jitted pieces
def window_score(gains: jax.Array, distances: jax.Array, window_m: float) -> jax.Array:
    """The area under the look-ahead's cumulative gain over the first ``window_m`` metres.

    Args:
        gains: float32[N] g_j of the look-ahead's steps (cells; padding 0).
        distances: float32[N] d_j (metres; padding 0).
        window_m: Delta, metres.
    Returns:
        float32[] cell-metres: ``sum_j g_j * max(Delta - a_j, 0)`` with ``a_j = sum_{i<j} d_i``, i.e.
        objective (2) with ``D_h = Delta`` on the distances clipped at Delta (G flat after the last step).
    """
    reached = jnp.minimum(jnp.cumsum(distances), window_m)
    clipped = jnp.diff(reached, prepend=0.0)
    return metrics.objective(gains, clipped, window_m)


def make_option_masks(env: ExplorationEnv, option_sets: Sequence[str], base_w: float, ws=W_GRID):
    """A jitted ``fn(states[R], set_index int32[R]) -> (mask, base, by_w, distance)``.

    Shapes: ``mask`` bool[R, K], ``base`` int32[R], ``by_w`` int32[R, n_w], ``distance`` float32[R, K].

    ``mask``: the options of each row's option set (``OPTION_SETS``), always including the base
    rule's choice ``base``; ``by_w``: the slot each grid w selects; ``distance``: the candidates' path
    distances (m).
    """
    unknown = [s for s in option_sets if s not in OPTION_SETS]
    if unknown:
        raise ValueError(f"unknown option set(s) {unknown}; choose from {OPTION_SETS}")
    ws = jnp.asarray(ws, jnp.float32)

    def one(state: EnvState, set_index):
        cands = state.candidates
        k = cands.valid.shape[0]
        by_w = jax.vmap(lambda w: select(cands, w))(ws)
        base = select(cands, jnp.float32(base_w))
        table = {
            "w": jnp.zeros(k, bool).at[by_w].set(True),
            "candidate": jnp.ones(k, bool),
            "base": jnp.zeros(k, bool),
        }
        masks = jnp.stack([table[s] for s in option_sets])
        mask = (masks[set_index] | (jnp.arange(k) == base)) & cands.valid
        return mask, base, by_w, cands.distance

    return jax.jit(jax.vmap(one))


class Lookahead:
    """The look-ahead of options, jitted: ``lookahead(states[R], rows int32[P], slots int32[P])`` returns
    ``(score, base_steps, capped, first_gain)``, each [P].

    Option p: on a copy of ``states[rows[p]]``, drive to candidate ``slots[p]``, then follow the base
    rule until the look-ahead has covered ``window_m`` metres, the episode ends or ``cap`` base
    decisions were taken; ``score`` = ``window_score`` (cell-metres), ``base_steps`` = base decisions
    taken, ``capped`` = stopped by the cap short of the window, ``first_gain`` = the option's own g.
    ``traces`` counts the traces (one compile per argument shape: a run of the oracles makes one).
    """

    def __init__(self, env: ExplorationEnv, base_w: float, window_m: float, cap: int):
        self.env, self.base, self.window_m, self.n = (
            env,
            baselines.hybrid(base_w),
            float(window_m),
            int(cap) + 1,
        )
        self.traces = 0
        self._jitted = jax.jit(self._options)

    def __call__(self, states: EnvState, rows: jax.Array, slots: jax.Array):
        return self._jitted(states, rows, slots)

    def _options(self, states, rows, slots):
        self.traces += 1
        picked = jax.tree.map(lambda x: x[rows], states)
        return jax.vmap(self._one)(picked, slots)

    def _one(self, state: EnvState, slot):
        env, base, n, window_m = self.env, self.base, self.n, self.window_m

        def cond(c):
            i, s, _, d = c
            return (i == 0) | ((i < n) & ~s.done & (jnp.sum(d) < window_m))

        def body(c):
            # One env.step in the program (half the compile of a separate first step): the option
            # first, then the base rule.
            i, s, g, d = c
            s, inf = env.step(s, jnp.where(i == 0, slot, base(s)))
            return i + 1, s, g.at[i].set(inf.gain), d.at[i].set(inf.distance)

        zeros = jnp.zeros(n, jnp.float32)
        i, s, g, d = jax.lax.while_loop(cond, body, (jnp.int32(0), state, zeros, zeros))
        capped = (i == n) & ~s.done & (jnp.sum(d) < window_m)
        return window_score(g, d, window_m), i - 1, capped, g[0]


def make_advance(env: ExplorationEnv):
    """A jitted ``fn(states[R], slots int32[R], victims_rc int32[R, V, 2]) -> (states, record)``: one
    decision per row, and what ``episodes.run_episode`` logs of it."""

    def one(state: EnvState, slot, victims_rc):
        nxt, info = env.step(state, slot)
        record = decision_record(state, nxt, info, victims_rc)
        return nxt, record

    return jax.jit(jax.vmap(one))


# ------------------------------------------------------------------------------ host loop
@dataclasses.dataclass
class OracleConfig:
    """The oracles' knobs (see the module docstring)."""

    base_w: float = 0.5
    window_m: float = 30.0
    cap: int = 6
    chunk: int = 4
    workers: int = 2

    def __post_init__(self):
        if not 0.0 <= self.base_w <= 1.0:
            raise ValueError(f"base_w must be in [0, 1], got {self.base_w}")
        if not self.window_m > 0:
            raise ValueError(f"window_m must be > 0, got {self.window_m}")
        if self.cap < 0 or self.chunk < 1 or self.workers < 1:
            raise ValueError(
                f"need lookahead cap >= 0, chunk >= 1, workers >= 1; "
                f"got {self.cap}, {self.chunk}, {self.workers}"
            )

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> "OracleConfig":
        """From the options of ``add_oracle_arguments`` and ``--workers``."""
        return cls(
            base_w=args.base_w,
            window_m=args.window_m,
            cap=args.lookahead_cap,
            chunk=args.chunk,
            workers=args.workers,
        )


def add_oracle_arguments(p: argparse.ArgumentParser, *, chunk: int = 4) -> None:
    """The oracles' options (``OracleConfig`` but ``workers``), here and in ``train/imitate.py labels``."""
    p.add_argument("--window-m", type=float, default=30.0, help="look-ahead window Delta, m (default 30)")
    p.add_argument(
        "--lookahead-cap", type=int, default=6, help="base-rule decisions per look-ahead at most (default 6)"
    )
    p.add_argument(
        "--base-w", type=float, default=0.5, help="the base rule's w (default 0.5: Hybrid 0.50/0.50)"
    )
    p.add_argument(
        "--chunk", type=int, default=chunk, help=f"option look-aheads per vmapped call (default {chunk})"
    )


def _evaluate(
    lookahead: Lookahead, states, rows: np.ndarray, slots: np.ndarray, chunk: int, pool
) -> tuple[np.ndarray, ...]:
    """Look-ahead of every (row, slot) option, ``chunk`` at a time (the last chunk padded with the first
    option), the chunks spread over ``pool``'s threads."""
    n = rows.size
    pad = -n % chunk
    rows = np.concatenate([rows, np.repeat(rows[:1], pad)]).astype(np.int32)
    slots = np.concatenate([slots, np.repeat(slots[:1], pad)]).astype(np.int32)

    def run(lo):
        return jax.device_get(
            lookahead(states, jnp.asarray(rows[lo : lo + chunk]), jnp.asarray(slots[lo : lo + chunk]))
        )

    starts = list(range(0, rows.size, chunk))
    # The first call compiles: in this thread, before the worker threads share the compiled program.
    first = [run(starts.pop(0))] if lookahead.traces == 0 else []
    outs = first + list(pool.map(run, starts))
    return tuple(np.concatenate([o[j] for o in outs])[:n] for j in range(4))


def _choose(mask, base, distance, rows_active, ev, decisions, t):
    """Per row: the option with the best windowed score (ties: the base rule's choice), logged at ``t``."""
    chosen = base.copy()
    options = [(r, np.flatnonzero(mask[r])) for r in rows_active]
    for r, slots in options:
        decisions["n_options"][r, t] = slots.size
    looked = [(r, s) for r, s in options if s.size > 1]
    if not looked:
        return chosen
    rows = np.concatenate([np.full(s.size, r) for r, s in looked])
    slots = np.concatenate([s for _, s in looked])
    # Options of similar drive length share a chunk: a vmapped drive loop runs as long as the
    # chunk's longest (measured on 40 m worlds: 20 % less CPU time than in row order).
    order = np.argsort(distance[rows, slots], kind="stable")
    inverse = np.argsort(order)
    score, steps, capped, first_gain = (x[inverse] for x in ev(rows[order], slots[order]))
    lo = 0
    for r, s in looked:
        sc = score[lo : lo + s.size]
        base_i = int(np.flatnonzero(s == base[r])[0])
        best_i = base_i if sc[base_i] == sc.max() else int(np.argmax(sc))
        chosen[r] = s[best_i]
        decisions["score"][r, t], decisions["base_score"][r, t] = sc[best_i], sc[base_i]
        decisions["option_score"][r, t, s] = sc
        decisions["first_gain"][r, t] = first_gain[lo + best_i]
        decisions["capped"][r, t] = capped[lo : lo + s.size].mean()
        decisions["base_steps"][r, t] = steps[lo : lo + s.size].mean()
        lo += s.size
    return chosen


def _buffers(n_rows: int, t: int, n_w: int, k: int) -> tuple[dict, dict]:
    log = dict(
        gain=np.zeros((n_rows, t), np.float32),
        distance=np.zeros((n_rows, t), np.float32),
        coverage=np.zeros((n_rows, t), np.float32),
        travelled_m=np.zeros((n_rows, t), np.float32),
        pose=np.zeros((n_rows, t, 3), np.float32),
        goal_rc=np.zeros((n_rows, t, 2), np.int32),
        w=np.full((n_rows, t), np.nan, np.float32),
        n_candidates=np.zeros((n_rows, t), np.int32),
        victims_found=np.zeros((n_rows, t), np.int32),
    )
    nan = lambda: np.full((n_rows, t), np.nan)
    decisions = dict(
        n_options=np.zeros((n_rows, t), np.int32),
        score=nan(),
        base_score=nan(),
        # Every option's windowed score (NaN where a slot was no option, or at one-option decisions).
        option_score=np.full((n_rows, t, k), np.nan, np.float32),
        first_gain=nan(),
        capped=nan(),
        base_steps=nan(),
        chosen=np.zeros((n_rows, t), np.int32),
        # The slot driven to: the oracle's choice, or a follower's (``run_oracles``'s ``follow``).
        executed=np.zeros((n_rows, t), np.int32),
        base=np.zeros((n_rows, t), np.int32),
        selected_by=np.zeros((n_rows, t, n_w), bool),
    )
    return log, decisions


def _w_used(by_w: np.ndarray, chosen: int, base_w: float) -> float:
    """The grid w closest to ``base_w`` that selects ``chosen`` (NaN if none does)."""
    ws = np.asarray(W_GRID)[by_w == chosen]
    return float(ws[np.argmin(np.abs(ws - base_w))]) if ws.size else float("nan")


def _start_rows(env: ExplorationEnv, keys: jax.Array, worlds, n_sets: int, n_victims: int):
    """Reset states and victims of every (option set, world) row, keyed as ``episodes.run_episode``."""
    row_keys = jnp.concatenate([keys] * n_sets)
    row_worlds = jax.tree.map(lambda x: jnp.concatenate([x] * n_sets), worlds)
    split = jax.vmap(lambda k: jax.random.split(k, 4))(row_keys)
    states = jax.jit(jax.vmap(env.reset))(split[:, 0], row_worlds)
    victims = jax.jit(jax.vmap(lambda k, w: place_victims(k, w, n_victims)))(split[:, 1], states.world)
    return states, victims


def _initial_counts(states: EnvState, victims) -> tuple[np.ndarray, np.ndarray]:
    """Per row: the coverage and the victims already seen at the reset (as ``episodes.run_episode``)."""
    seen = jax.vmap(lambda s, v: jnp.sum(s.belief[v[:, 0], v[:, 1]] != grid.UNKNOWN, dtype=jnp.int32))
    return jax.device_get((states.coverage, seen(states, victims)))


def _log_decision(
    log, decisions, t: int, active, record, chosen, executed, base, by_w, w_rows, base_w: float
) -> None:
    """Decision ``t`` of every ``active`` row into the episode log and the oracle's decision log;
    ``w_rows`` bool[R]: rows of the ``w`` option set (their log gets the grid w that was followed)."""
    for r in active:
        for name in record:
            log[name][r, t] = record[name][r]
        if w_rows[r]:
            log["w"][r, t] = _w_used(by_w[r], executed[r], base_w)
        decisions["chosen"][r, t], decisions["base"][r, t] = chosen[r], base[r]
        decisions["executed"][r, t] = executed[r]
        decisions["selected_by"][r, t] = by_w[r] == chosen[r]


def run_oracles(
    env: ExplorationEnv,
    option_sets: Sequence[str],
    keys: jax.Array,
    worlds,
    world_names: Sequence[str],
    oc: OracleConfig,
    *,
    max_decisions: int,
    n_victims: int = 10,
    log_every: int = 0,
    on_decision=None,
    follow=None,
):
    """Episodes of the per-decision oracles (``OPTION_SETS``) in every world, all in one host loop.

    Rows are (option set, world) pairs; every decision looks ahead for all rows' options together.
    ``env`` must allow ``max_decisions`` decisions (``i_max``), as in ``evaluation.compare``.
    ``on_decision(t, states, active)``, if given, is called before decision ``t`` is executed with
    the batched ``EnvState`` it is taken in and the int rows still running (e.g. to record the
    policy's observation for imitation, ``train/imitate.py``); it does not change the run.
    ``follow(t, states, active, chosen) -> int[R]``, if given, returns the slots driven to instead of
    the oracle's ``chosen`` (DAgger: a learner drives, the oracle labels the states it reaches); the
    decision logs keep the oracle's choice as ``chosen`` and the driven slot as ``executed``, and the
    episode results are then the follower's episodes.

    Returns:
        ``({oracle name: [EpisodeResult per world]}, {oracle name: decision logs [n_worlds, T]}, run)``;
        ``run`` has ``wall_s`` and ``lookahead_traces`` (1: one compile for the whole run).
    """
    n_sets, n_worlds = len(option_sets), int(keys.shape[0])
    states, victims = _start_rows(env, keys, worlds, n_sets, n_victims)
    set_index = jnp.repeat(jnp.arange(n_sets, dtype=jnp.int32), n_worlds)
    w_rows = np.repeat([name == "w" for name in option_sets], n_worlds)
    masks_fn, advance = make_option_masks(env, option_sets, oc.base_w), make_advance(env)
    lookahead = Lookahead(env, oc.base_w, oc.window_m, oc.cap)
    t0 = time.perf_counter()
    initial = _initial_counts(states, victims)
    log, decisions = _buffers(n_sets * n_worlds, max_decisions, len(W_GRID), env.cfg.frontier.k_max)
    n_steps = np.zeros(n_sets * n_worlds, np.int32)
    with ThreadPoolExecutor(max_workers=oc.workers) as pool:
        for t in range(max_decisions):
            active = np.flatnonzero(~np.asarray(states.done))
            if active.size == 0:
                break
            mask, base, by_w, distance = jax.device_get(masks_fn(states, set_index))
            ev = lambda rows, slots, states=states: _evaluate(lookahead, states, rows, slots, oc.chunk, pool)
            chosen = _choose(mask, base, distance, active, ev, decisions, t)
            if on_decision is not None:
                on_decision(t, states, active)
            executed = chosen if follow is None else np.asarray(follow(t, states, active, chosen), np.int32)
            states, record = advance(states, jnp.asarray(executed, jnp.int32), victims)
            _log_decision(
                log,
                decisions,
                t,
                active,
                jax.device_get(record),
                chosen,
                executed,
                base,
                by_w,
                w_rows,
                oc.base_w,
            )
            n_steps[active] += 1
            if log_every and t % log_every == 0:
                elapsed = time.perf_counter() - t0
                print(
                    f"  oracle decision {t}: {active.size} episodes running, {elapsed:.0f} s", file=sys.stderr
                )
    wall = time.perf_counter() - t0
    final = jax.device_get(states)
    results, logs = {}, {}
    for o, name in enumerate(option_sets):
        rows = range(o * n_worlds, (o + 1) * n_worlds)
        results[ORACLE_NAMES[name]] = [
            evaluation.summarise(
                _episode_log(log, final, victims, initial, n_steps, r),
                ORACLE_NAMES[name],
                world_names[r - o * n_worlds],
                wall / n_worlds,
            )
            for r in rows
        ]
        logs[ORACLE_NAMES[name]] = {k: v[o * n_worlds : (o + 1) * n_worlds] for k, v in decisions.items()}
        logs[ORACLE_NAMES[name]]["n_steps"] = n_steps[o * n_worlds : (o + 1) * n_worlds]
    return results, logs, {"wall_s": wall, "lookahead_traces": lookahead.traces}


def _episode_log(log: dict, final: EnvState, victims, initial, n_steps, r: int) -> EpisodeLog:
    """Row ``r``'s episode as the ``EpisodeLog`` that ``episodes.run_episode`` would have written."""
    return EpisodeLog(
        n_steps=n_steps[r],
        initial_coverage=initial[0][r],
        initial_victims=initial[1][r],
        final_coverage=final.coverage[r],
        explorable_cells=np.sum(final.world.explorable[r], dtype=np.int32),
        start=final.world.start[r],
        belief=final.belief[r],
        victims_rc=np.asarray(victims[r]),
        **{name: buf[r] for name, buf in log.items()},
    )


def run_fixed(cfg, seeds: Sequence[int], args, policy_path: Optional[str] = None) -> evaluation.StudyResult:
    """(a) and (c): the references and every grid w, through ``evaluation.compare`` (D_h = learned)."""
    techniques = {
        "learned": learned.load_chooser(policy_path or learned.default_policy_path(), env=ExplorationEnv(cfg))
    }
    techniques.update(evaluation.resolve_techniques(["hybrid_75_25", "cost"], cfg.resolution_m))
    techniques.update({w_name(w): from_baseline(baselines.hybrid(w)) for w in W_GRID})
    return compare_in_worlds(
        cfg,
        techniques,
        seeds,
        args.max_decisions,
        args.batch,
        args.bootstrap,
        victims=args.victims,
        workers=args.workers,
    )


def compare_in_worlds(
    cfg,
    techniques: dict,
    seeds: Sequence[int],
    max_decisions: int,
    batch: int,
    bootstrap: int,
    victims=10,
    workers=2,
) -> evaluation.StudyResult:
    """``techniques`` in the worlds of ``seeds`` as the headroom study runs them: ``evaluation.compare``
    with D_h = the ``learned`` technique's distance, no example episodes kept."""
    return evaluation.compare(
        cfg,
        techniques,
        "learned",
        seeds=seeds,
        max_decisions=max_decisions,
        n_victims=victims,
        batch_size=batch,
        n_resamples=bootstrap,
        keep_examples=0,
        workers=workers,
    )


# ------------------------------------------------------------------------------- analysis
def assemble(
    fixed: dict[str, list[EpisodeResult]], oracles: dict[str, list[EpisodeResult]]
) -> dict[str, list[EpisodeResult]]:
    """All episodes by technique, ``hybrid_50_50`` = the w = 0.5 episodes; ``ValueError`` if worlds differ."""
    results = dict(fixed)
    results["hybrid_50_50"] = [dataclasses.replace(ep, technique="hybrid_50_50") for ep in fixed[w_name(0.5)]]
    for name, eps in oracles.items():
        for ep, ref in zip(eps, fixed["learned"]):
            if ep.world != ref.world or ep.explorable_cells != ref.explorable_cells:
                raise ValueError(
                    f"{name} ran in another world than the comparison: {ep.world} with "
                    f"{ep.explorable_cells} explorable cells, not {ref.world} with {ref.explorable_cells}"
                )
        results[name] = eps
    return results


def headroom_columns(results: dict[str, list[EpisodeResult]], key: str) -> tuple[dict[str, np.ndarray], dict]:
    """Per-world scores of every reported technique (``key``:
    an ``EpisodeResult`` field), and the fixed-w summary.

    Returns ``(columns, fixed)``: ``columns`` name -> float[n_worlds] (references, the best single w,
    the per-world best fixed w, the oracles; plus every grid w); ``fixed`` has ``best_single_w``,
    ``best_w_per_world`` and the best hybrid's name (the
    better mean of ``hybrid_75_25`` and the best single w).
    """
    values = lambda name: np.array([getattr(ep, key) for ep in results[name]], np.float64)
    grid_scores = np.stack([values(w_name(w)) for w in W_GRID], axis=1)  # [n_worlds, n_w]
    best_single = int(np.argmax(grid_scores.mean(axis=0)))
    columns = {name: values(name) for name in REFERENCES}
    columns["best_single_w"] = grid_scores[:, best_single]
    columns["oracle_fixed_w"] = grid_scores.max(axis=1)
    columns.update({name: values(name) for name in ORACLE_NAMES.values() if name in results})
    best_hybrid = max(("hybrid_75_25", "best_single_w"), key=lambda n: columns[n].mean())
    grid_columns = {w_name(w): grid_scores[:, j] for j, w in enumerate(W_GRID)}
    fixed = {
        "best_single_w": W_GRID[best_single],
        "best_w_per_world": [W_GRID[j] for j in np.argmax(grid_scores, axis=1)],
        "best_hybrid": best_hybrid,
    }
    return {**columns, **grid_columns}, fixed


def headroom_table(columns: dict[str, np.ndarray], reference: str, n_resamples: int) -> list[dict]:
    """``statistics.comparison_table`` rows against ``reference`` (the best hybrid), plus each row's
    mean gain over it (``gain``) with a paired bootstrap 95 % CI (``gain_ci_low``, ``gain_ci_high``)."""
    names = list(columns)
    scores = np.stack([columns[n] for n in names], axis=1)
    rows = statistics.comparison_table(scores, names, reference, n_resamples=n_resamples)
    for row in rows:
        diff = columns[row["technique"]] - columns[reference]
        row["gain"] = float(diff.mean())
        row["gain_ci_low"], row["gain_ci_high"] = statistics.bootstrap_ci(diff, n_resamples)
    return rows


def oracle_diagnostics(logs: dict) -> dict:
    """Per oracle: decisions, how many looked ahead, options per look-ahead, deviations from the base
    rule, capped look-aheads, base decisions per look-ahead, the worst score margin over the base rule."""
    out = {}
    for name, d in logs.items():
        real = np.arange(d["n_options"].shape[1])[None, :] < d["n_steps"][:, None]
        looked = real & (d["n_options"] > 1)
        n_looked = int(looked.sum())
        margin = (d["score"] - d["base_score"])[looked]
        out[name] = {
            "decisions": int(real.sum()),
            "looked_ahead": n_looked,
            "option_evaluations": int(d["n_options"][looked].sum()),
            "mean_options": float(d["n_options"][looked].mean()) if n_looked else 0.0,
            "deviated_from_base": int((real & (d["chosen"] != d["base"])).sum()),
            "capped_fraction": float(d["capped"][looked].mean()) if n_looked else 0.0,
            "mean_base_steps": float(d["base_steps"][looked].mean()) if n_looked else 0.0,
            "min_margin_over_base": float(margin.min()) if n_looked else 0.0,
        }
    return out


def _clean(x):
    """JSON-ready: numpy to lists, non-finite floats to None."""
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    if isinstance(x, (np.floating, float)):
        return float(x) if np.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


def decision_logs_json(logs: dict, world_names: Sequence[str]) -> dict:
    """Per oracle and world, the per-decision lists (length = that episode's decisions)."""
    out = {}
    for name, d in logs.items():
        out[name] = {}
        for i, world in enumerate(world_names):
            n = int(d["n_steps"][i])
            entry = {
                k: d[k][i, :n]
                for k in (
                    "n_options",
                    "score",
                    "base_score",
                    "first_gain",
                    "capped",
                    "base_steps",
                    "chosen",
                    "base",
                )
            }
            entry["w_selecting_chosen"] = [
                [w for w, hit in zip(W_GRID, row) if hit] for row in d["selected_by"][i, :n]
            ]
            out[name][world] = entry
    return out


def worlds_csv(columns: dict[str, np.ndarray], fixed: dict, results, seeds) -> str:
    """One row per world: seed, D_h, the best fixed w, every technique's Fig. 6 value."""
    buf = io.StringIO()
    writer = csv.writer(buf)
    names = list(columns)
    writer.writerow(["world", "seed", "horizon_m", "best_w"] + names)
    for i, ep in enumerate(results["learned"]):
        writer.writerow(
            [ep.world, seeds[i], f"{ep.horizon_m:.3f}", f"{fixed['best_w_per_world'][i]:.1f}"]
            + [f"{columns[n][i]:.6f}" for n in names]
        )
    return buf.getvalue()


def grid_summary(columns: dict[str, np.ndarray], n_resamples: int) -> list[dict]:
    """Mean and bootstrap 95 % CI of every grid w."""
    rows = []
    for w in W_GRID:
        col = columns[w_name(w)]
        low, high = statistics.bootstrap_ci(col, n_resamples)
        rows.append({"w": w, "mean": float(col.mean()), "ci_low": low, "ci_high": high})
    return rows


def format_report(table: list[dict], area: list[dict], grid_rows: list[dict], fixed: dict, diag: dict) -> str:
    """The printed tables: Fig. 6 value, gain over the best
    hybrid, area-normalised objective, fixed w, oracles."""
    area_mean = {r["technique"]: r["mean"] for r in area}
    lines = [
        f"Fig. 6 value (D_h = learned's distance); gain over the best hybrid = {fixed['best_hybrid']}"
        f" (best single w = {fixed['best_single_w']:.1f})",
        f"{'technique':<18} {'mean':>7} {'95% CI':>17} {'gain':>8} "
        f"{'gain 95% CI':>19} {'p (Wilcoxon)':>12} {'area-norm':>9}",
    ]
    for r in table:
        p = "" if r["p"] is None else statistics.format_p(r["p"])
        lines.append(
            f"{r['technique']:<18} {r['mean']:7.3f} [{r['ci_low']:6.3f}, {r['ci_high']:6.3f}] "
            f"{r['gain']:+8.3f} [{r['gain_ci_low']:+7.3f}, {r['gain_ci_high']:+7.3f}] {p:>12} "
            f"{area_mean[r['technique']]:9.3f}"
        )
    lines.append("fixed w:  " + "  ".join(f"{r['w']:.1f}: {r['mean']:.3f}" for r in grid_rows))
    lines.append("best w per world: " + " ".join(f"{w:.1f}" for w in fixed["best_w_per_world"]))
    for name, d in diag.items():
        lines.append(
            f"{name}: {d['decisions']} decisions, {d['looked_ahead']} looked ahead "
            f"({d['mean_options']:.1f} options each, {d['mean_base_steps']:.1f} "
            f"base decisions a look-ahead, {100 * d['capped_fraction']:.0f} % "
            f"capped), {d['deviated_from_base']} deviated from the base rule"
        )
    return "\n".join(lines)


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="example: python eval/headroom.py --worlds 10 --out results/headroom",
    )
    p.add_argument(
        "--worlds", type=int, default=20, help="comparison worlds, seeds from --seed-start (default 20)"
    )
    p.add_argument(
        "--seed-start",
        type=int,
        default=evaluation.EVAL_SEED_START,
        help="first evaluation seed (default 1000000)",
    )
    p.add_argument("--size", type=float, default=40.0, help="world side, m (default 40)")
    p.add_argument("--resolution", type=float, default=0.2, help="cell, m (default 0.2, the comparison's)")
    p.add_argument("--decimation", type=int, default=4, help="every k-th Hokuyo beam (default 4, as compare)")
    p.add_argument(
        "--max-decisions", type=int, default=300, help="decisions per episode at most (default 300)"
    )
    add_oracle_arguments(p)
    p.add_argument(
        "--workers",
        type=int,
        default=2,
        help="threads: techniques in compare, chunks in the oracles (default 2)",
    )
    p.add_argument(
        "--batch",
        type=int,
        default=None,
        help="episodes run together per technique (default: equal batches of at most 10, so none is padded)",
    )
    p.add_argument("--victims", type=int, default=10, help="victims per world (default 10, as compare)")
    p.add_argument("--bootstrap", type=int, default=10_000, help="bootstrap resamples (default 10000)")
    p.add_argument("--policy", default=None, help="policy for 'learned' (default: the shipped one)")
    p.add_argument("--out", default="results/headroom", help="output folder (default results/headroom)")
    p.add_argument(
        "--quick", action="store_true", help="a test size: " + ", ".join(f"{k}={v}" for k, v in QUICK.items())
    )
    args = p.parse_args(argv)
    if args.quick:
        # The quick sizes replace the defaults only; options given on the command line still win.
        p.set_defaults(**QUICK)
        args = p.parse_args(argv)
    if args.worlds < 2:
        p.error(f"--worlds must be >= 2 (the statistics pair worlds), got {args.worlds}")
    if args.batch is None:
        # run_technique pads a short last batch to the batch size: equal batches waste nothing.
        args.batch = math.ceil(args.worlds / math.ceil(args.worlds / 10))
    return args


def study_settings(args) -> tuple[OracleConfig, object, list[int], Path]:
    """(oracle knobs, env config, seeds, policy path) of the options; ``ValueError`` on bad ones."""
    oc = OracleConfig.from_args(args)
    cfg = env_config(args.size, args.resolution, args.decimation)
    seeds = evaluation.check_eval_seeds(evaluation.default_eval_seeds(args.worlds, args.seed_start))
    policy = Path(args.policy) if args.policy else learned.default_policy_path()
    if not policy.exists():
        raise ValueError(f"no policy at {policy} for the 'learned' reference (pass --policy PATH)")
    return oc, cfg, seeds, policy


def comparison_oracles(cfg, seeds, oc: OracleConfig, args, world_names):
    """``run_oracles`` (``w`` and ``candidate``) in the comparison's worlds of ``seeds``."""
    env = ExplorationEnv(cfg.replace(i_max=max(cfg.i_max, args.max_decisions)))
    keys = jnp.stack([jax.random.PRNGKey(s) for s in seeds])
    # The worlds exactly as run_technique draws them for these keys.
    worlds = env.make_worlds(jax.vmap(lambda k: jax.random.split(k, 4)[0])(keys))
    return run_oracles(
        env,
        ("w", "candidate"),
        keys,
        worlds,
        world_names,
        oc,
        max_decisions=args.max_decisions,
        n_victims=args.victims,
        log_every=25,
    )


def analyse(results: dict[str, list[EpisodeResult]], n_resamples: int) -> dict:
    """Every table of the report: per-world columns (Fig. 6 value and area-normalised), the fixed-w
    summary, the two tables against the best hybrid, the grid-w means."""
    evaluation.score_against_reference(results, "learned")
    columns, fixed = headroom_columns(results, "normalised_objective")
    area_columns, _ = headroom_columns(results, "area_normalised_objective")
    main_names = [n for n in columns if not n.startswith("w=")]
    return {
        "columns": columns,
        "area_columns": area_columns,
        "fixed": fixed,
        "table": headroom_table({n: columns[n] for n in main_names}, fixed["best_hybrid"], n_resamples),
        "area": headroom_table({n: area_columns[n] for n in main_names}, fixed["best_hybrid"], n_resamples),
        "grid_rows": grid_summary(columns, n_resamples),
    }


EPISODE_FIELDS = (
    "world",
    "n_steps",
    "travelled_m",
    "final_coverage",
    "total_gain",
    "normalised_objective",
    "gains",
    "distances",
)
"""What ``headroom.json`` keeps of every episode."""


def run(args) -> int:
    """The whole study (module docstring); writes ``headroom.json`` and ``headroom_worlds.csv``."""
    clock = harness.Clock()
    oc, cfg, seeds, policy = study_settings(args)
    print(
        f"headroom: {args.worlds} worlds of {cfg.size_m:.0f} m at "
        f"{cfg.resolution_m} m, <= {args.max_decisions} decisions; "
        f"window {oc.window_m:g} m, cap {oc.cap}, base w {oc.base_w}",
        file=sys.stderr,
    )
    study = run_fixed(cfg, seeds, args, policy)
    t_fixed, cpu_fixed = clock.wall, clock.cpu
    print(f"references and {len(W_GRID)} fixed w: {t_fixed:.0f} s", file=sys.stderr)
    oracles, logs, oracle_run = comparison_oracles(cfg, seeds, oc, args, study.worlds)
    t_oracles = oracle_run["wall_s"]
    results = assemble(study.results, oracles)
    tables = analyse(results, args.bootstrap)
    diag = oracle_diagnostics(logs)
    wall = clock.wall
    timing = {
        "cpu_s": clock.cpu,
        "cpu_fixed_and_references_s": cpu_fixed,
        "load_average": harness.load_average(),
        "fixed_and_references_s": t_fixed,
        "oracles_s": t_oracles,
        "total_s": wall,
        "per_world_s": wall / len(seeds),
        "oracles_per_world_s": t_oracles / len(seeds),
        "lookahead_traces": oracle_run["lookahead_traces"],
        "fixed_per_world_s": t_fixed / len(seeds),
    }
    out = Path(args.out)
    payload = {
        "config": {
            **vars(args),
            "size_m": cfg.size_m,
            "resolution_m": cfg.resolution_m,
            "seeds": seeds,
            "w_grid": list(W_GRID),
            "reference": "learned",
        },
        "wall": timing,
        "fixed": tables["fixed"],
        "table": tables["table"],
        "area_table": tables["area"],
        "fixed_w": tables["grid_rows"],
        "per_world": tables["columns"],
        "per_world_area": tables["area_columns"],
        "oracles": diag,
        "decisions": decision_logs_json(logs, study.worlds),
        "episodes": {
            t: [{k: getattr(ep, k) for k in EPISODE_FIELDS} for ep in eps] for t, eps in results.items()
        },
    }
    atomic_write_text(out / "headroom.json", json.dumps(_clean(payload), indent=1))
    atomic_write_text(
        out / "headroom_worlds.csv", worlds_csv(tables["columns"], tables["fixed"], results, seeds)
    )
    print(format_report(tables["table"], tables["area"], tables["grid_rows"], tables["fixed"], diag))
    print(
        f"wall time: {wall:.0f} s ({wall / len(seeds):.1f} s a world: references + fixed w {t_fixed:.0f} s, "
        f"oracles {t_oracles:.0f} s); CPU time {timing['cpu_s']:.0f} s; load average {os.getloadavg()[0]:.1f}"
    )
    print(f"wrote {out / 'headroom.json'} and {out / 'headroom_worlds.csv'}")
    return 0


def main(argv=None) -> int:
    return harness.run_command(run, parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
