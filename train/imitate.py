"""Imitation of the look-ahead w-oracle: per-decision labels in training worlds, and behaviour cloning.

Why: whole-episode RL gives one scalar advantage for 100+ decisions, so a policy never learns
*when* to change w (the shipped one outputs 0.578 at every decision). The w-oracle of
``eval/headroom.py`` (greedy true-world look-ahead over the candidates some grid w selects, base
rule Hybrid 0.50/0.50, 30 m window, cap 6) gains +3.7 % over the best fixed w in the comparison
worlds, and it gives a label at every decision.

(``--oracle candidate`` labels with the candidate oracle instead, for the candidate scorer: every
label file also keeps the scorer's own features at each decision, the base rule's slot and every
option's windowed score; ``train/imitate_scorer.py`` clones the scorer on them. ``--follow POLICY``
makes the labels DAgger's: that policy drives, the oracle labels every state it reaches, so a
clone is taught where it goes itself rather than only where the oracle went.)

``labels``: the w-oracle (``headroom.run_oracles`` with the option set ``w``, unchanged) in
*training* worlds (seeds below ``evaluation.EVAL_SEED_START``) in the shipped policy's own env
config (40 m, 0.2 m, decimation 4, i_max 160). At every decision the hook ``on_decision`` records
the observation the ActorCritic sees (3 x 64 x 64, values {0, 0.5, 1} stored exactly as uint8
{0, 1, 2}) and the candidates (valid, path distance, gain: the filter layer's whole input), in
episode order; the oracle's own log gives the chosen slot, the grid ws that select it
(``selected_by``) and the number of distinct options. One ``seed_XXXXXXX.npz`` per world, written
atomically, so a killed run resumes by skipping the worlds already written; ``labels.json`` beside
them records the settings they were labelled with, and a run into the folder with other settings
(another oracle, look-ahead or driving policy) is refused, naming the difference.

``clone``: behaviour cloning of the shipped network on those labels. The label of a decision is
the exact interval of w over which the filter layer selects the oracle's candidate
(``selecting_interval``: every cost is linear in w, so a candidate wins on one interval), widened
to the selecting grid ws; the loss is ``-log P_Beta(w in [lo, hi])`` (Gauss-Legendre quadrature of
the density, differentiable in both concentrations, which ``betainc`` is not in JAX), averaged
over the informative decisions (more than one distinct option; elsewhere every w is right). The
LSTM is unrolled over each episode from a zero state, as the evaluation runs it. Worlds are split
into training and validation (``--val-fraction``); reported: validation loss, and how often the
policy's mean w selects the oracle's candidate against fixed ws (0.578, the shipped policy's).

``evaluate``: the cloned policy against the shipped one, Hybrid 0.50/0.50 and w = 0.6 on the
comparison worlds (seeds from 1,000,000; D_h = the shipped policy's distance, as headroom).

    python train/imitate.py labels --worlds 200 --out runs/imitate/labels
    python train/imitate.py clone --labels runs/imitate/labels --out runs/imitate/bc --minutes 15
    python train/imitate.py evaluate --policy runs/imitate/bc/policy.msgpack --worlds 8
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import importlib.util
import json
import os
import sys
import time
from pathlib import Path
from typing import NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxplore import scorer
from jaxplore.files import write_atomic
from jaxplore.policy import ActorCritic, initial_carry
from jaxplore.sim.env import ExplorationEnv, select
from jaxplore.study import evaluation, learned, statistics
from jaxplore.training.compile_options import training_jit
from jaxplore.training.config import TRAIN_SEEDS

REPO = Path(__file__).resolve().parents[1]
FIXED_W = 0.578
"""The shipped policy's w (``eval/policy_weights.py``: 0.578 at every decision, std 0.004)."""
OBS_LEVELS = 2
"""Observation values are multiples of 1/2 (free 0, unknown 0.5, occupied 1; marks 0 or 1)."""


def eval_module(name: str):
    """``eval/<name>.py`` as a module, loaded once (``eval`` is a folder of scripts, not a package)."""
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, REPO / "eval" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def load_headroom():
    """``eval/headroom.py``: the w-oracle (``run_oracles``) and its settings."""
    return eval_module("headroom")


# ------------------------------------------------------------------------------------ labels
def encode_obs(obs: np.ndarray) -> np.ndarray:
    """float[..., 3, S, S] observations -> uint8 codes ``obs * 2``; ``ValueError`` unless exact."""
    codes = np.rint(np.asarray(obs, np.float32) * OBS_LEVELS)
    if (
        not np.array_equal(codes / OBS_LEVELS, obs)
        or codes.min(initial=0) < 0
        or codes.max(initial=0) > OBS_LEVELS
    ):
        raise ValueError("observation values are not in {0, 0.5, 1}: they cannot be stored exactly as uint8")
    return codes.astype(np.uint8)


def decode_obs(codes) -> jax.Array:
    """uint8 codes -> float32 observations (the inverse of ``encode_obs``)."""
    return jnp.asarray(codes, jnp.float32) / OBS_LEVELS


class Cands(NamedTuple):
    """The filter layer's input of stored decisions: valid bool[..., K], distance float32[..., K] (m),
    gain float32[..., K] (cells); what ``env.select`` reads of a ``Candidates``."""

    valid: jax.Array
    distance: jax.Array
    gain: jax.Array


def selecting_interval(valid: np.ndarray, distance: np.ndarray, gain: np.ndarray, chosen: np.ndarray):
    """The exact interval of w in [0, 1] over which the filter layer selects ``chosen``.

    The cost ``w d_n + (1 - w)(1 - g_n)`` of candidate j is linear in w, so ``chosen`` (c) beats j
    where ``(g_j - g_c) + w ((d_c + g_c) - (d_j + g_j)) <= 0``: a half-line each; their
    intersection with [0, 1] is one interval (ties, measure zero, are ignored).

    Args:
        valid: bool[N, K]; distance, gain: float[N, K] (the raw values; normalised here as
            ``env.normalised_terms`` does); chosen: int[N] slots.
    Returns:
        ``(lo, hi)`` float64[N]; ``lo > hi`` where the chosen slot wins nowhere (an invalid slot).
    """
    valid = np.asarray(valid, bool)
    d = np.where(valid, np.asarray(distance, np.float64), 0.0)
    g = np.where(valid, np.asarray(gain, np.float64), 0.0)
    d_max, g_max = d.max(axis=1, keepdims=True), g.max(axis=1, keepdims=True)
    d_n = np.divide(d, d_max, out=np.zeros_like(d), where=d_max > 0)
    g_n = np.divide(g, g_max, out=np.zeros_like(g), where=g_max > 0)
    rows = np.arange(d.shape[0])
    c = np.asarray(chosen)
    a = g_n - g_n[rows, c][:, None]
    b = (d_n[rows, c] + g_n[rows, c])[:, None] - (d_n + g_n)
    others = valid & (np.arange(d.shape[1])[None, :] != c[:, None])
    with np.errstate(divide="ignore", invalid="ignore"):
        root = -a / b
    upper = np.where(others & (b > 0), root, np.inf).min(axis=1)
    lower = np.where(others & (b < 0), root, -np.inf).max(axis=1)
    never = (others & (b == 0) & (a > 0)).any(axis=1) | ~valid[rows, c]
    lo, hi = np.maximum(lower, 0.0), np.minimum(upper, 1.0)
    return np.where(never, 1.0, lo), np.where(never, 0.0, hi)


def label_interval(selected_by: np.ndarray, lo: np.ndarray, hi: np.ndarray, ws=None, min_width: float = 0.01):
    """The cloning target ``[lo, hi]`` (float32[N] each): the exact interval widened to the selecting
    grid ws (float32 ties can move a boundary onto a grid point), at least ``min_width`` wide, in [0, 1].

    ``selected_by`` bool[N, n_w] over ``ws`` (default ``headroom.W_GRID``); a row with none uses the exact
    interval.
    """
    ws = np.asarray(load_headroom().W_GRID if ws is None else ws, np.float64)
    sel = np.asarray(selected_by, bool)
    any_sel = sel.any(axis=1)
    g_lo = np.where(sel, ws[None, :], np.inf).min(axis=1)
    g_hi = np.where(sel, ws[None, :], -np.inf).max(axis=1)
    lo = np.where(any_sel, np.minimum(lo, g_lo), lo)
    hi = np.where(any_sel, np.maximum(hi, g_hi), hi)
    mid, half = (lo + hi) / 2, np.maximum((hi - lo) / 2, min_width / 2)
    return np.clip(mid - half, 0.0, 1.0).astype(np.float32), np.clip(mid + half, 0.0, 1.0).astype(np.float32)


class Recorder:
    """``on_decision`` hook of ``headroom.run_oracles``:
    each row's observation and candidates per decision."""

    def __init__(self, env: ExplorationEnv, n_rows: int, max_decisions: int):
        k, side = env.cfg.frontier.k_max, env.cfg.observation.size
        self.obs = np.zeros((n_rows, max_decisions, 3, side, side), np.uint8)
        self.valid = np.zeros((n_rows, max_decisions, k), bool)
        self.distance = np.zeros((n_rows, max_decisions, k), np.float32)
        self.gain = np.zeros((n_rows, max_decisions, k), np.float32)
        self.features = np.zeros((n_rows, max_decisions, k, scorer.NUM_FEATURES), np.float32)
        res = env.cfg.resolution_m
        self._fn = jax.jit(
            jax.vmap(
                lambda s: (
                    env.observe(s),
                    s.candidates.valid,
                    s.candidates.distance,
                    s.candidates.gain,
                    scorer.state_features(s, res),
                )
            )
        )

    def __call__(self, t: int, states, active: np.ndarray) -> None:
        obs, valid, distance, gain, features = jax.device_get(self._fn(states))
        self.obs[active, t] = encode_obs(obs[active])
        self.valid[active, t], self.distance[active, t], self.gain[active, t] = (
            valid[active],
            distance[active],
            gain[active],
        )
        self.features[active, t] = features[active]


class Follower:
    """``follow`` hook of ``headroom.run_oracles`` (DAgger): a learned policy drives and the oracle
    only labels the states it reaches, so the labels cover where the learner goes, not only where
    the oracle goes.

    At each decision every row runs the ``Chooser``'s ``choose`` (``vmapped_choose``: its jitted,
    vmapped form; each row its own LSTM state, reset by the episode's first step as in an
    evaluation); with probability ``beta`` a row drives to the oracle's slot instead (``beta = 0``:
    the learner always drives). ``n_driven`` / ``n_oracle`` count the decisions.
    """

    def __init__(self, init, vmapped_choose, n_rows: int, beta: float = 0.0, seed: int = 0):
        if not 0.0 <= beta <= 1.0:
            raise ValueError(f"the follower's beta (oracle share) must be in [0, 1], got {beta}")
        keys = jax.random.split(jax.random.PRNGKey(seed), n_rows)
        self.carry = jax.vmap(init)(keys)
        self._keys, self.beta, self._choose = keys, float(beta), vmapped_choose
        self._rng = np.random.default_rng(seed)
        self.n_driven = self.n_oracle = 0

    def __call__(self, t: int, states, active: np.ndarray, chosen: np.ndarray) -> np.ndarray:
        slot, self.carry, _ = self._choose(states, self.carry, self._keys)
        slot = np.asarray(slot, np.int32)
        oracle = self._rng.random(slot.shape[0]) < self.beta
        executed = np.where(oracle, chosen, slot).astype(np.int32)
        self.n_driven += int(active.size)
        self.n_oracle += int(oracle[active].sum())
        return executed


@functools.lru_cache(maxsize=2)
def follow_program(path: str, env: ExplorationEnv):
    """``(init, vmapped choose)`` of the policy at ``path`` in ``env``, loaded and jitted once for
    every batch of worlds a labelling run makes."""
    chooser = learned.load_chooser(path, env=env)
    return chooser.init, jax.jit(jax.vmap(chooser.choose))


def label_paths(folders: Sequence) -> list[Path]:
    """The label files (``seed_*.npz``) of every folder in ``folders`` (e.g. a first round's labels
    and DAgger's), in order; ``ValueError`` naming the folders if there are none."""
    paths = [p for folder in folders for p in sorted(Path(folder).glob("seed_*.npz"))]
    if not paths:
        raise ValueError(f"no label files (seed_*.npz) in {', '.join(map(str, folders))}")
    return paths


def world_path(out: Path, seed: int) -> Path:
    return Path(out) / f"seed_{seed:07d}.npz"


def _save_world(path: Path, arrays: dict) -> None:
    # Written under a temporary name, then renamed: a killed run never leaves a half world that
    # the resume would take as done.
    tmp = path.with_name(path.stem + ".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, path)


LABEL_SETTINGS = "labels.json"
"""The settings a label folder's worlds were labelled with (``label_settings``), beside them."""


def label_settings(env, oc, *, max_decisions, n_victims, option_set, follow, follow_beta) -> dict:
    """Everything that changes a world's labels, as JSON data: the oracle and its look-ahead, the
    policy that drives (DAgger), the caps, the environment. Not the oracle's ``chunk`` or
    ``workers``: they only schedule the same work."""
    settings = {
        "oracle": option_set,
        "follow": "" if follow is None else str(follow),
        "follow_beta": float(follow_beta),
        "base_w": float(oc.base_w),
        "window_m": float(oc.window_m),
        "lookahead_cap": int(oc.cap),
        "max_decisions": int(max_decisions),
        "n_victims": int(n_victims),
        "env": dataclasses.asdict(env.cfg),
    }
    return json.loads(json.dumps(settings))  # tuples as lists, as they read back


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        out.update(_flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {f"{prefix}{k}": v})
    return out


def check_label_folder(out: Path, settings: dict) -> None:
    """Refuse to add worlds to a label folder labelled with other settings (a resume that forgot
    ``--follow`` would mix the teacher's trajectories with DAgger's), naming each difference, and
    write ``labels.json`` where it is missing. A folder from before that file is checked against
    what its label files record themselves (oracle, follow, follow_beta); one without label files
    takes the new settings."""
    path, existing = out / LABEL_SETTINGS, sorted(out.glob("seed_*.npz"))
    if existing:
        if path.is_file():
            old, new = _flat(json.loads(path.read_text())), _flat(settings)
            keys = set(old) | set(new)
        else:
            with np.load(existing[0]) as f:
                old = {k: f[k].item() for k in ("oracle", "follow", "follow_beta") if k in f.files}
            new, keys = _flat(settings), set(old)
        differ = sorted(k for k in keys if old.get(k) != new.get(k))
        if differ:
            shown = "; ".join(f"{k}: {old.get(k)!r} there, {new.get(k)!r} now" for k in differ[:6])
            more = f" and {len(differ) - 6} more" if len(differ) > 6 else ""
            raise ValueError(
                f"{out} holds labels made with other settings ({shown}{more}): resume with the same "
                "options, or label into another folder"
            )
        if path.is_file():
            return
    write_atomic(path, json.dumps(settings, indent=2).encode())


def check_train_seeds(seeds: Sequence[int]) -> list[int]:
    """The seeds as ints; ``ValueError`` if any lies outside the training range (evaluation worlds)."""
    seeds = [int(s) for s in seeds]
    bad = [s for s in seeds if not TRAIN_SEEDS[0] <= s < TRAIN_SEEDS[1]]
    if bad:
        raise ValueError(
            f"label seeds {bad[:5]} are outside the training "
            f"range {TRAIN_SEEDS}: never label evaluation worlds"
        )
    return seeds


def label_worlds(
    env: ExplorationEnv,
    seeds: Sequence[int],
    out,
    oc,
    *,
    max_decisions: int,
    batch: int = 2,
    n_victims: int = 10,
    option_set: str = "w",
    follow=None,
    follow_beta: float = 0.0,
    log=print,
) -> dict:
    """Run an oracle (``option_set``: ``"w"``, the w-oracle, or ``"candidate"``, the candidate oracle
    of ``eval/headroom.py``) in the worlds of ``seeds`` (``batch`` together) and write one npz per world.

    ``follow`` (a policy file's path): DAgger labels, the policy drives (``Follower``, the oracle's
    slot with probability ``follow_beta``) and the oracle labels every state it reaches; each file
    then keeps the driven slots as ``executed`` and the policy's path as ``follow``.

    Worlds whose file exists are skipped (resume), in a folder labelled with the same settings
    (``check_label_folder``: ``ValueError`` otherwise). Returns ``{"labelled": [...], "skipped": [...],
    "wall_s": ..., "per_world_s": ...}``.
    """
    hr = load_headroom()
    seeds, out = check_train_seeds(seeds), Path(out)
    out.mkdir(parents=True, exist_ok=True)
    settings = label_settings(
        env, oc, max_decisions=max_decisions, n_victims=n_victims, option_set=option_set, follow=follow,
        follow_beta=follow_beta,
    )  # fmt: skip
    check_label_folder(out, settings)
    todo = [s for s in seeds if not world_path(out, s).exists()]
    skipped = [s for s in seeds if s not in todo]
    t0 = time.perf_counter()
    for lo in range(0, len(todo), batch):
        group, t_batch = todo[lo : lo + batch], time.perf_counter()
        keys = jnp.stack([jax.random.PRNGKey(s) for s in group])
        # The worlds exactly as evaluation.run_technique (and headroom) draw them for these keys.
        worlds = env.make_worlds(jax.vmap(lambda k: jax.random.split(k, 4)[0])(keys))
        rec = Recorder(env, len(group), max_decisions)
        follower = None
        if follow is not None:
            follower = Follower(*follow_program(str(follow), env), len(group), follow_beta, seed=group[0])
        results, logs, _ = hr.run_oracles(
            env,
            (option_set,),
            keys,
            worlds,
            [f"seed_{s}" for s in group],
            oc,
            max_decisions=max_decisions,
            n_victims=n_victims,
            on_decision=rec,
            follow=follower,
        )
        name = hr.ORACLE_NAMES[option_set]
        d, eps = logs[name], results[name]
        wall = time.perf_counter() - t_batch
        for r, seed in enumerate(group):
            n = int(d["n_steps"][r])
            _save_world(
                world_path(out, seed),
                dict(
                    seed=seed,
                    n_steps=n,
                    obs=rec.obs[r, :n],
                    valid=rec.valid[r, :n],
                    distance=rec.distance[r, :n],
                    gain=rec.gain[r, :n],
                    features=rec.features[r, :n],
                    oracle=option_set,
                    chosen=d["chosen"][r, :n],
                    executed=d["executed"][r, :n],
                    follow="" if follow is None else str(follow),
                    follow_beta=follow_beta,
                    base=d["base"][r, :n],
                    selected_by=d["selected_by"][r, :n],
                    n_options=d["n_options"][r, :n],
                    score=d["score"][r, :n],
                    base_score=d["base_score"][r, :n],
                    option_score=d["option_score"][r, :n],
                    step_gain=np.asarray(eps[r].gains, np.float32),
                    step_distance=np.asarray(eps[r].distances, np.float32),
                    final_coverage=eps[r].final_coverage,
                    wall_s=wall / len(group),
                ),
            )
        driven = "" if follower is None else f", the oracle drove {follower.n_oracle} of {follower.n_driven}"
        log(
            f"labelled {group}: {wall:.0f} s ({wall / len(group):.0f} s a world), "
            f"{int(d['n_steps'].sum())} decisions{driven}, load {os.getloadavg()[0]:.1f}"
        )
    wall = time.perf_counter() - t0
    return {"labelled": todo, "skipped": skipped, "wall_s": wall, "per_world_s": wall / max(len(todo), 1)}


# --------------------------------------------------------------------------------- dataset
@dataclasses.dataclass
class Dataset:
    """Episodes padded to T decisions: obs uint8[N, T, 3, S, S], step (a real decision) bool[N, T],
    informative bool[N, T], lo / hi float32[N, T] (the label interval), chosen int32[N, T] (the
    oracle's slot), cands (``Cands`` of [N, T, K]), seeds int[N]; base int32[N, T] (the base rule's
    slot), gain_over_base float32[N, T] (the oracle's windowed score minus the base rule's, cells *
    m; 0 at one-option decisions), features float32[N, T, K, F] (``scorer.state_features``) and
    option_score float32[N, T, K] (every option's windowed score, NaN in slots that were no option
    and at one-option decisions); each None for label files without it."""

    obs: np.ndarray
    step: np.ndarray
    informative: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    chosen: np.ndarray
    cands: Cands
    seeds: np.ndarray
    base: np.ndarray | None = None
    gain_over_base: np.ndarray | None = None
    features: np.ndarray | None = None
    option_score: np.ndarray | None = None

    def take(self, idx) -> "Dataset":
        arrays = {
            f.name: None if getattr(self, f.name) is None else getattr(self, f.name)[idx]
            for f in dataclasses.fields(self)
            if f.name != "cands"
        }
        return Dataset(**arrays, cands=Cands(*(c[idx] for c in self.cands)))


def load_dataset(paths: Sequence[Path]) -> Dataset:
    """The label files of ``paths`` as one padded ``Dataset`` (``ValueError`` if there are none, or
    if they mix files with and without scorer features)."""
    if not paths:
        raise ValueError("no label files (seed_*.npz) to load")
    files = [dict(np.load(p)) for p in paths]
    with_features = {"features" in f for f in files}
    with_scores = {"option_score" in f for f in files}
    if len(with_features) > 1 or len(with_scores) > 1:
        raise ValueError(
            "label files mix ones with scorer features or option scores and ones without: label them again"
        )
    n, t = len(files), max(int(f["n_steps"]) for f in files)
    k = files[0]["valid"].shape[-1]
    obs = np.zeros((n, t) + files[0]["obs"].shape[1:], np.uint8)
    step, informative = np.zeros((n, t), bool), np.zeros((n, t), bool)
    lo, hi, chosen = np.zeros((n, t), np.float32), np.ones((n, t), np.float32), np.zeros((n, t), np.int32)
    base, gain_over_base = np.zeros((n, t), np.int32), np.zeros((n, t), np.float32)
    valid, distance, gain = (
        np.zeros((n, t, k), bool),
        np.zeros((n, t, k), np.float32),
        np.zeros((n, t, k), np.float32),
    )
    features = np.zeros((n, t, k, scorer.NUM_FEATURES), np.float32) if with_features == {True} else None
    option_score = np.full((n, t, k), np.nan, np.float32) if with_scores == {True} else None
    for i, f in enumerate(files):
        m = int(f["n_steps"])
        obs[i, :m], step[i, :m], informative[i, :m] = f["obs"], True, f["n_options"] > 1
        exact = selecting_interval(f["valid"], f["distance"], f["gain"], f["chosen"])
        lo[i, :m], hi[i, :m] = label_interval(f["selected_by"], *exact)
        chosen[i, :m], valid[i, :m], distance[i, :m], gain[i, :m] = (
            f["chosen"],
            f["valid"],
            f["distance"],
            f["gain"],
        )
        base[i, :m], gain_over_base[i, :m] = f["base"], np.nan_to_num(f["score"] - f["base_score"])
        if features is not None:
            features[i, :m] = f["features"]
        if option_score is not None:
            option_score[i, :m] = f["option_score"]
    return Dataset(
        obs,
        step,
        informative,
        lo,
        hi,
        chosen,
        Cands(valid, distance, gain),
        np.array([int(f["seed"]) for f in files]),
        base,
        gain_over_base,
        features,
        option_score,
    )


def split_worlds(n: int, val_fraction: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Indices ``(train, val)`` of ``n`` worlds, ``round(n * val_fraction)`` (at least 1) for validation."""
    if n < 2 or not 0 < val_fraction < 1:
        raise ValueError(f"need >= 2 worlds and 0 < val_fraction < 1, got {n} and {val_fraction}")
    order = np.random.default_rng(seed).permutation(n)
    n_val = min(max(1, round(n * val_fraction)), n - 1)
    return np.sort(order[n_val:]), np.sort(order[:n_val])


# ------------------------------------------------------------------------------- cloning
GL_NODES, GL_WEIGHTS = (jnp.asarray(a, jnp.float32) for a in np.polynomial.legendre.leggauss(24))


def interval_log_mass(dist, lo: jax.Array, hi: jax.Array) -> jax.Array:
    """``log P(lo <= w <= hi)`` under the Beta ``dist`` (shapes [...]), by 24-point Gauss-Legendre
    quadrature of the density on [lo, hi]: exact for the density's smooth hump to float32 accuracy
    while the interval is not much wider than the hump's narrowest scale, and differentiable in both
    concentrations (JAX's ``betainc`` has no gradient in them)."""
    half = (hi - lo)[..., None] / 2
    x = (lo + hi)[..., None] / 2 + half * GL_NODES
    log_pdf = jax.vmap(lambda xi: dist.log_prob(xi), in_axes=-1, out_axes=-1)(x)
    return jax.nn.logsumexp(log_pdf + jnp.log(half * GL_WEIGHTS), axis=-1)


def episodes_time_major(obs_codes: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Stored episodes as a recurrent network takes them: obs uint8[B, T, 3, S, S] -> float32
    observations [T, B, 3, S, S] and reset bool[T, B] (True at the first decision only: padding
    steps after an episode's end only follow it, they never precede a real one)."""
    b, t = obs_codes.shape[:2]
    return jnp.swapaxes(decode_obs(obs_codes), 0, 1), jnp.zeros((t, b), bool).at[0].set(True)


def batch_major(tree):
    """Every [T, B, ...] leaf of ``tree`` as [B, T, ...]."""
    return jax.tree.map(lambda a: jnp.swapaxes(a, 0, 1), tree)


def unroll(net: ActorCritic, params, obs_codes: jax.Array):
    """The policy over whole episodes from a zero LSTM state: obs uint8[B, T, 3, 64, 64] ->
    ``Beta`` [B, T]."""
    obs, reset = episodes_time_major(obs_codes)
    _, dist, _ = net.apply({"params": params}, initial_carry(net.cfg, obs.shape[1]), obs, reset)
    return batch_major(dist)


_unroll_jit = jax.jit(unroll, static_argnums=0)


def bc_loss(net: ActorCritic, params, obs_codes, lo, hi, weight) -> jax.Array:
    """Mean ``-log P_Beta(w in [lo, hi])`` over the decisions with ``weight`` (float32[B, T]: 1 on
    informative real decisions, 0 elsewhere)."""
    dist = unroll(net, params, obs_codes)
    nll = -interval_log_mass(dist, lo, hi)
    return jnp.sum(nll * weight) / jnp.maximum(jnp.sum(weight), 1.0)


def make_update(loss_fn, optimiser):
    """A jitted ``(params, opt_state, *inputs) -> (params, opt_state, loss)``: one optimiser step on
    ``loss_fn(params, *inputs)``."""
    import optax

    def update(params, opt_state, *inputs):
        loss, grads = jax.value_and_grad(loss_fn)(params, *inputs)
        updates, opt_state = optimiser.update(grads, opt_state, params)
        return optax.apply_updates(params, updates), opt_state, loss

    return training_jit(update)


def make_bc_step(net: ActorCritic, optimiser):
    """A jitted ``(params, opt_state, obs, lo, hi, weight) -> (params, opt_state, loss)``."""
    return make_update(lambda p, obs, lo, hi, weight: bc_loss(net, p, obs, lo, hi, weight), optimiser)


def selects(cands: Cands, w: jax.Array) -> jax.Array:
    """int32[...]: the slot the filter layer picks at weight
    w (float32[...]) for stored candidates [..., K]."""
    flat = jax.tree.map(lambda a: a.reshape((-1, a.shape[-1])), cands)
    return jax.vmap(select)(flat, jnp.broadcast_to(w, cands.valid.shape[:-1]).reshape(-1)).reshape(
        cands.valid.shape[:-1]
    )


def _weight(data: Dataset) -> np.ndarray:
    return (data.step & data.informative).astype(np.float32)


def evaluate_bc(
    net: ActorCritic, params, data: Dataset, batch: int = 8, fixed_ws=(FIXED_W, 0.5, 0.6, 0.7)
) -> dict:
    """Loss and agreement on ``data``'s informative decisions: ``loss`` (mean NLL), ``agree`` (the
    mean w selects the oracle's candidate), ``agree_fixed`` per w of ``fixed_ws``, the best fixed w
    in 0.3..0.9 (``best_fixed_w``, ``agree_best_fixed``: in-sample), ``mean_w``/``std_w``."""
    weight = _weight(data)
    nll, hit, ws = [], [], []
    for lo in range(0, len(data.seeds), batch):
        part = data.take(slice(lo, lo + batch))
        # Compiled once per network and batch shape, not once per validation.
        dist = _unroll_jit(net, params, jnp.asarray(part.obs))
        nll.append(np.asarray(-interval_log_mass(dist, jnp.asarray(part.lo), jnp.asarray(part.hi))))
        hit.append(np.asarray(selects(jax.tree.map(jnp.asarray, part.cands), dist.mean())) == part.chosen)
        ws.append(np.asarray(dist.mean()))
    nll, hit, ws = np.concatenate(nll), np.concatenate(hit), np.concatenate(ws)
    m = weight > 0
    cands = jax.tree.map(jnp.asarray, data.cands)
    agree_at = lambda w: float((np.asarray(selects(cands, jnp.float32(w))) == data.chosen)[m].mean())
    fixed = {f"{w:.3f}": agree_at(w) for w in fixed_ws}
    # The best fixed w in hindsight on these same decisions (0.01 steps): what adaptation must beat.
    fine = {round(w, 2): agree_at(w) for w in np.arange(0.3, 0.91, 0.01)}
    best_w = max(fine, key=fine.get)
    return {
        "decisions": int(m.sum()),
        "loss": float(nll[m].mean()),
        "agree": float(hit[m].mean()),
        "agree_fixed": fixed,
        "best_fixed_w": best_w,
        "agree_best_fixed": fine[best_w],
        "mean_w": float(ws[m].mean()),
        "std_w": float(ws[m].std()),
    }


class Cloning(NamedTuple):
    """What behaviour cloning of one kind of policy needs: ``update`` from an optimiser (as
    ``make_update``), ``inputs(part) -> tuple`` of a ``Dataset``'s arrays for it, and
    ``evaluate(params, data) -> dict``, and ``criterion(report) -> float`` of that dict, the lower
    the better (by default its ``loss``): the best epoch is kept."""

    update: object
    inputs: object
    evaluate: object
    criterion: object = lambda report: report["loss"]


def weight_cloning(net: ActorCritic) -> Cloning:
    """Cloning of the w-policy: ``bc_loss`` (the Beta mass of the label interval)."""
    return Cloning(
        update=lambda optimiser: make_bc_step(net, optimiser),
        inputs=lambda part: tuple(map(jnp.asarray, (part.obs, part.lo, part.hi, _weight(part)))),
        evaluate=lambda params, data: evaluate_bc(net, params, data),
    )


def clone(
    how: Cloning,
    params,
    train: Dataset,
    val: Dataset,
    *,
    lr: float = 1e-4,
    batch: int = 8,
    minutes: float = 10.0,
    max_epochs: int = 100,
    seed: int = 0,
    log=print,
):
    """Behaviour cloning from ``params``: Adam (gradient norm clipped at 0.5) on the loss of ``how``
    (``weight_cloning`` for the w-policy) over shuffled batches of whole episodes, validated after
    every epoch; returns ``(best params by the validation criterion, history)``."""
    import optax

    optimiser = optax.chain(optax.clip_by_global_norm(0.5), optax.adam(lr))
    opt_state, step = optimiser.init(params), how.update(optimiser)
    rng = np.random.default_rng(seed)
    history = [{"epoch": 0, "val": how.evaluate(params, val)}]
    best, best_loss, t0 = params, how.criterion(history[0]["val"]), time.perf_counter()
    log(f"epoch 0: val {history[0]['val']}")
    for epoch in range(1, max_epochs + 1):
        losses = []
        for idx in np.array_split(rng.permutation(len(train.seeds)), max(1, len(train.seeds) // batch)):
            params, opt_state, loss = step(params, opt_state, *how.inputs(train.take(np.sort(idx))))
            losses.append(float(loss))
        row = {
            "epoch": epoch,
            "train_loss": float(np.mean(losses)),
            "val": how.evaluate(params, val),
            "wall_s": time.perf_counter() - t0,
        }
        history.append(row)
        log(f"epoch {epoch}: train {row['train_loss']:.4f} val {row['val']} ({row['wall_s']:.0f} s)")
        if how.criterion(row["val"]) < best_loss:
            best, best_loss = params, how.criterion(row["val"])
        if time.perf_counter() - t0 > 60 * minutes:
            break
    return best, history


def clone_with_args(how: Cloning, params, train: Dataset, val: Dataset, args):
    """``clone`` with the options of ``add_clone_arguments``, logging to stdout."""
    return clone(
        how,
        params,
        train,
        val,
        lr=args.lr,
        batch=args.batch,
        minutes=args.minutes,
        max_epochs=args.epochs,
        seed=args.split_seed,
        log=lambda m: print(m, flush=True),
    )


# ------------------------------------------------------------------------------------ CLI
def shipped_env_config():
    """The shipped policy's own env config (the simulator it was trained in: i_max 160)."""
    from jaxplore.training.checkpoint import load_policy

    return load_policy(learned.default_policy_path()).env_cfg


def enable_compile_cache(path: Path) -> None:
    """A persistent XLA cache: every batch of worlds re-traces the oracle's programs (headroom builds
    them per run), which then load instead of compiling again."""
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


def cmd_labels(args) -> int:
    if args.worlds < 1 or args.batch < 1:
        raise ValueError(f"--worlds and --batch must be >= 1, got {args.worlds} and {args.batch}")
    if args.follow is None and args.follow_beta != 0.0:
        raise ValueError("--follow-beta needs --follow POLICY (the policy that drives the rest of the time)")
    if args.follow is not None and not Path(args.follow).exists():
        raise ValueError(f"--follow {args.follow}: no such policy file or run folder")
    hr = load_headroom()
    cfg = shipped_env_config()
    max_decisions = cfg.i_max if args.max_decisions is None else args.max_decisions
    if not 1 <= max_decisions <= cfg.i_max:
        raise ValueError(
            f"--max-decisions must be in [1, the shipped config's i_max {cfg.i_max}], got {max_decisions}"
        )
    enable_compile_cache(Path(args.out) / ".xla_cache")
    oc = hr.OracleConfig.from_args(args)
    seeds = check_train_seeds(range(args.seed_start, args.seed_start + args.worlds))
    env = ExplorationEnv(cfg)
    print(
        f"labels ({args.oracle} oracle): {len(seeds)} training worlds from seed {args.seed_start}, "
        f"{cfg.size_m:.0f} m at {cfg.resolution_m} m, <= {max_decisions} "
        f"decisions, window {oc.window_m:g} m, cap {oc.cap}, base w {oc.base_w}"
        + (f"; {args.follow} drives (oracle share {args.follow_beta:g})" if args.follow else ""),
        flush=True,
    )
    deadline = time.time() + 60 * args.minutes if args.minutes else None
    done = {"labelled": [], "skipped": []}
    for lo in range(0, len(seeds), args.batch):
        if deadline is not None and time.time() > deadline:
            print(f"time budget of {args.minutes} min reached", flush=True)
            break
        part = label_worlds(
            env,
            seeds[lo : lo + args.batch],
            args.out,
            oc,
            max_decisions=max_decisions,
            batch=args.batch,
            option_set=args.oracle,
            follow=args.follow,
            follow_beta=args.follow_beta,
            log=lambda m: print(m, flush=True),
        )
        done["labelled"] += part["labelled"]
        done["skipped"] += part["skipped"]
    print(f"labelled {len(done['labelled'])} worlds, skipped {len(done['skipped'])} already done", flush=True)
    return 0


def write_json(path: Path, payload) -> None:
    from jaxplore.study.report import atomic_write_text

    atomic_write_text(path, json.dumps(payload, indent=1))


def cmd_clone(args) -> int:
    from jaxplore.training.checkpoint import load_policy

    shipped = load_policy(learned.default_policy_path())
    paths = label_paths(args.labels)
    data = load_dataset(paths)
    train_idx, val_idx = split_worlds(len(paths), args.val_fraction, args.split_seed)
    train, val = data.take(train_idx), data.take(val_idx)
    print(
        f"clone: {len(train_idx)} training worlds ({int(_weight(train).sum())} informative decisions), "
        f"{len(val_idx)} validation worlds ({int(_weight(val).sum())})",
        flush=True,
    )
    net = ActorCritic(shipped.apply_fn.network)
    params = jax.tree.map(jnp.asarray, shipped.params)
    best, history = clone_with_args(weight_cloning(net), params, train, val, args)
    final = evaluate_bc(net, best, val)
    write_clone(args, "python train/imitate.py", shipped, best, data, (train_idx, val_idx), history, final)
    return 0


def write_clone(args, script: str, shipped, best, data: Dataset, split, history, final) -> None:
    """The cloned ``policy.msgpack`` (``shipped``'s configs, ``best`` parameters, the provenance:
    command, start, labels, worlds) and ``clone.json`` (the settings, the split, the history, the
    final validation) in ``args.out``; both written atomically."""
    from jaxplore.training.checkpoint import save_policy

    out = Path(args.out)
    provenance = {
        "command": " ".join([script] + sys.argv[1:]),
        "cloned_from": str(shipped.file.path),
        "labels": [str(folder) for folder in args.labels],
        "worlds": [int(s) for s in data.seeds],
    }
    save_policy(
        out / "policy.msgpack",
        best,
        shipped.file.train_cfg,
        shipped.file.env_config,
        shipped.file.env_factory,
        update=shipped.file.update,
        provenance=provenance,
    )
    train_idx, val_idx = split
    write_json(
        out / "clone.json",
        {
            "config": vars(args) | {"fn": None},
            "train_seeds": data.seeds[train_idx].tolist(),
            "val_seeds": data.seeds[val_idx].tolist(),
            "history": history,
            "best_val": final,
        },
    )
    print(f"best validation: {final}\nwrote {out / 'policy.msgpack'} and {out / 'clone.json'}", flush=True)


def comparison_env_config():
    """The ``EnvConfig`` episodes are scored in here, as ``eval/headroom.py`` and the comparison
    study run them: 40 m worlds at 0.2 m, the Hokuyo laser decimated by 4."""
    from jaxplore.cli import env_config

    return env_config(40.0, 0.2, 4)


def evaluate_in_comparison_worlds(args, techniques_for) -> int:
    """Run ``techniques_for(env)`` (a dict of choosers with ``learned``, whose distance is D_h, and
    ``imitation`` among them) in ``args.worlds`` comparison worlds as ``eval/headroom.py`` does
    (40 m, 0.2 m, decimation 4); print each technique's mean, CI, difference from ``imitation``,
    better/worse counts and Wilcoxon p, and write ``evaluate.json`` (the table and per-world values)
    to ``args.out``."""
    cfg = comparison_env_config()
    seeds = evaluation.check_eval_seeds(evaluation.default_eval_seeds(args.worlds, args.seed_start))
    techniques = techniques_for(ExplorationEnv(cfg))
    t0 = time.perf_counter()
    study = load_headroom().compare_in_worlds(
        cfg, techniques, seeds, args.max_decisions, args.batch, args.bootstrap
    )
    wall = time.perf_counter() - t0
    names, scores = list(techniques), study.scores()
    table = statistics.comparison_table(scores, names, "imitation", n_resamples=args.bootstrap)
    print(f"{len(seeds)} comparison worlds, D_h = learned's distance, {wall:.0f} s, load {os.getloadavg()}")
    # comparison_table's mean_difference is reference - technique: here imitation minus each row.
    header = ("technique", "mean", "95% CI", "imitation - it", "better/worse", "p")
    print("{:<15} {:>7} {:>17} {:>15} {:>13} {:>9}".format(*header))
    mine = scores[:, names.index("imitation")]
    for r in table:
        p = "" if r["p"] is None else statistics.format_p(r["p"])
        diff = "" if r["mean_difference"] is None else f"{r['mean_difference']:+.4f}"
        column = scores[:, names.index(r["technique"])]
        wins = f"{int((mine > column).sum())}/{int((mine < column).sum())}"
        print(
            f"{r['technique']:<15} {r['mean']:7.4f} [{r['ci_low']:6.3f}, {r['ci_high']:6.3f}] "
            f"{diff:>15} {wins:>13} {p:>9}"
        )
    write_json(
        Path(args.out) / "evaluate.json",
        {
            "seeds": seeds,
            "table": table,
            "per_world": {n: scores[:, i].tolist() for i, n in enumerate(names)},
            "wall_s": wall,
            "load_average": list(os.getloadavg()),
            "policy": str(args.policy),
        },
    )
    return 0


def cmd_evaluate(args) -> int:
    from jaxplore.study import baselines
    from jaxplore.study.episodes import from_baseline

    return evaluate_in_comparison_worlds(
        args,
        lambda env: {
            "learned": learned.load_chooser(learned.default_policy_path(), env=env),
            "imitation": learned.load_chooser(args.policy, env=env),
            "hybrid_50_50": from_baseline(baselines.hybrid(0.5)),
            "w=0.6": from_baseline(baselines.hybrid(0.6)),
        },
    )


def add_clone_arguments(p: argparse.ArgumentParser, runs: str, minutes: float) -> None:
    """The ``clone`` options: labels from ``runs``/labels, the policy to ``runs``/bc."""
    p.add_argument(
        "--labels",
        nargs="+",
        default=[f"{runs}/labels"],
        help=f"label folders, their files taken together (default {runs}/labels)",
    )
    p.add_argument("--out", default=f"{runs}/bc")
    p.add_argument("--val-fraction", type=float, default=0.15)
    p.add_argument("--split-seed", type=int, default=0)
    p.add_argument("--lr", type=float, default=1e-4)
    p.add_argument("--batch", type=int, default=8, help="episodes per update (default 8)")
    p.add_argument("--epochs", type=int, default=100)
    p.add_argument(
        "--minutes",
        type=float,
        default=minutes,
        help=f"stop after the epoch that passes this (default {minutes:g})",
    )


def add_evaluate_arguments(p: argparse.ArgumentParser, runs: str, batch: int) -> None:
    """The ``evaluate`` options: comparison worlds, the report to ``runs``/eval."""
    p.add_argument("--policy", required=True)
    p.add_argument("--worlds", type=int, default=8)
    p.add_argument("--seed-start", type=int, default=evaluation.EVAL_SEED_START)
    p.add_argument("--max-decisions", type=int, default=300, help="as eval/headroom.py (default 300)")
    p.add_argument("--batch", type=int, default=batch, help=f"worlds run together (default {batch})")
    p.add_argument("--bootstrap", type=int, default=10_000)
    p.add_argument("--out", default=f"{runs}/eval")


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = p.add_subparsers(dest="command", required=True)
    lab = sub.add_parser("labels", help="oracle labels in training worlds")
    lab.add_argument(
        "--oracle",
        choices=("w", "candidate"),
        default="w",
        help="w: the w-oracle (labels for the w-policy); candidate: the candidate oracle (for the scorer)",
    )
    lab.add_argument("--worlds", type=int, default=100)
    lab.add_argument("--seed-start", type=int, default=0, help="first training seed (default 0)")
    lab.add_argument(
        "--max-decisions", type=int, default=None, help="default: the shipped config's i_max (160)"
    )
    load_headroom().add_oracle_arguments(lab, chunk=2)
    lab.add_argument(
        "--workers", type=int, default=2, help="threads running the look-ahead chunks (default 2)"
    )
    lab.add_argument("--batch", type=int, default=2, help="worlds run together (default 2)")
    lab.add_argument("--minutes", type=float, default=None, help="stop starting new batches after this long")
    lab.add_argument(
        "--follow",
        default=None,
        metavar="POLICY",
        help="DAgger: this policy file drives and the oracle labels the states it reaches",
    )
    lab.add_argument(
        "--follow-beta",
        type=float,
        default=0.0,
        help="with --follow: the share of decisions driven by the oracle instead (default 0)",
    )
    lab.add_argument("--out", default="runs/imitate/labels")
    lab.set_defaults(fn=cmd_labels)
    cl = sub.add_parser("clone", help="behaviour cloning of the shipped network on the labels")
    add_clone_arguments(cl, "runs/imitate", minutes=10.0)
    cl.set_defaults(fn=cmd_clone)
    ev = sub.add_parser(
        "evaluate", help="the cloned policy against learned, H50 and w = 0.6 on comparison worlds"
    )
    add_evaluate_arguments(ev, "runs/imitate", batch=8)
    ev.set_defaults(fn=cmd_evaluate)
    return p.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    return eval_module("harness").run_command(args.fn, args)


if __name__ == "__main__":
    sys.exit(main())
