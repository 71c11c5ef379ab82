"""Running a training job: the loop around A2C / A3C that logs, evaluates, checkpoints and resumes.

``run_training(env, cfg, run_dir, env_config=...)`` is what ``python -m train`` calls (and what a
notebook can call). A2C: a Python loop over the jitted update (rollout, loss and gradient in
one compiled function, the optimiser step in another: the two A3C uses, so both modes share one
compile); the loop only logs, evaluates and checkpoints between updates.
A3C: the ``A3C`` threads run while this loop drains their metrics and checkpoints snapshots.

A fresh run (``resume=False``) refuses a folder that already holds a run (its checkpoints or
logs): it would delete that run's logs and leave its checkpoint as the "previous" one, which a
later resume then prefers for its higher update count. ``overwrite=True`` (``--overwrite``)
deletes the earlier run's files first (``RUN_FILES``, ``tb/``); other files stay.

Resume. ``resume=True`` continues from the run folder's newest good checkpoint: parameters,
optimiser state, update count and key (A2C with ``exact_resume``: also every environment's and
LSTM's state), and drops log rows past that update. An A2C run killed at any moment and resumed
ends with the same updates, the same parameters and the same logs as an uninterrupted run; an A3C
run ends with the same number of updates (its thread interleaving is not reproducible anyway).

NaN guard. A non-finite loss, gradient or parameter raises ``NonFiniteError`` before anything is
saved, so the last checkpoint on disk stays the last good one.

Several devices or processes (``parallel``, ``jaxplore.training.distributed``). By default an A2C
run that sees more than one device (or process) trains data-parallel: the same compiled update
with the environment batch split across the devices, equal to the single-device run to float
rounding. Every process runs this loop in step; only process 0 logs, evaluates and writes files.
One device is the backend ``distributed.SingleDevice`` (``DataParallel``'s methods, no sharding),
so both set-ups share one loop.

Test seam. ``JAXPLORE_TEST_HOLD_AT_UPDATE=N`` makes the A2C loop wait for a signal after update N
(``hold_at_update``), so a test can kill or interrupt a run at an update it chooses.
"""

from __future__ import annotations

import importlib
import json
import math
import os
import queue
import shutil
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import yaml
from flax import serialization

from jaxplore.training import compiled, distributed
from jaxplore.training.a2c import TrainState
from jaxplore.training.a3c import A3C
from jaxplore.training.checkpoint import (
    CHECKPOINT,
    DEFAULT_ENV_FACTORY,
    POLICY,
    PREVIOUS,
    STAGED,
    canonical_env_factory,
    load_checkpoint,
    save_checkpoint,
)
from jaxplore.training.config import TEST_AGENT_SEEDS, TrainConfig, config_from_dict, config_to_dict
from jaxplore.training.learner import NonFiniteError, resolve_n_steps
from jaxplore.training.logger import (
    CURVES_PNG,
    SCORER_TRAIN_FIELDS,
    TENSORBOARD_DIR,
    TEST_CSV,
    TRAIN_CSV,
    TRAIN_FIELDS,
    RunLogger,
    plot_curves,
)
from jaxplore.training.trajectories import Runner

SUMMARY = "summary.json"
CONFIG_YAML = "config.yaml"
_HOLDS_A_RUN = (CHECKPOINT, PREVIOUS, STAGED, TRAIN_CSV, TEST_CSV)
"""Files whose presence means the folder holds a run a fresh one would destroy."""
RUN_FILES = (*_HOLDS_A_RUN, POLICY, SUMMARY, CURVES_PNG, CONFIG_YAML)
"""The files a run writes in its folder (besides ``tb/``): what ``overwrite=True`` deletes."""

RESUME_OVERRIDABLE = frozenset(
    {"updates", "minutes", "log_every", "checkpoint_every", "eval_every", "n_threads"}
)
"""TrainConfig fields a resumed run may change; the others must equal the checkpoint's."""

_METRIC_KEYS = (
    "loss", "policy_loss", "value_loss", "entropy", "advantage", "mean_value", "mean_w", "chosen_prob",
    "grad_norm", "replay_error", "valid_fraction", "episodes", "ep_reward", "ep_distance", "ep_coverage",
)  # fmt: skip


# --------------------------------------------------------------------------- configs and envs


def make_env(env_factory: str, env_config: dict):
    """Build the environment: ``"module:attr"``; the default factory gets an ``EnvConfig``."""
    env_factory = canonical_env_factory(env_factory)
    module, _, attr = env_factory.partition(":")
    if not module or not attr:
        raise ValueError(f"env factory must look like 'module:function', got {env_factory!r}")
    try:
        factory = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as e:
        raise ValueError(f"cannot import env factory {env_factory!r}: {e}") from e
    if env_factory == DEFAULT_ENV_FACTORY:
        from jaxplore.config import EnvConfig

        return factory(config_from_dict(EnvConfig, env_config))
    return factory(env_config)


def normalise_env_config(env_factory: str, env_config: dict | None) -> dict:
    """The full ``EnvConfig`` dict (every field, defaults filled) for the default environment."""
    if canonical_env_factory(env_factory) == DEFAULT_ENV_FACTORY:
        from jaxplore.config import EnvConfig

        return config_to_dict(config_from_dict(EnvConfig, env_config))
    return dict(env_config or {})


def load_run_config(path) -> tuple[str, dict, TrainConfig]:
    """``(env_factory, env_config, train_cfg)`` from a YAML file with ``env``, ``train`` and an
    optional ``env_factory`` key (unknown keys are errors)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"config file {path} not found")
    data = yaml.safe_load(path.read_text()) or {}
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a mapping with 'env' and 'train' sections")
    unknown = set(data) - {"env", "train", "env_factory"}
    if unknown:
        raise ValueError(
            f"{path}: unknown top-level keys {sorted(unknown)} (expected env, train, env_factory)"
        )
    factory = canonical_env_factory(data.get("env_factory") or DEFAULT_ENV_FACTORY)
    try:
        train_cfg = config_from_dict(TrainConfig, data.get("train"))
        env_config = normalise_env_config(factory, data.get("env"))
    except (TypeError, ValueError) as e:
        raise ValueError(f"{path}: {e}") from e
    return factory, env_config, train_cfg


def write_run_config(path, env_factory: str, env_config: dict, cfg: TrainConfig) -> Path:
    """Write the resolved configuration as YAML (``--config`` can read it back)."""
    data = {"env_factory": env_factory, "env": env_config, "train": config_to_dict(cfg)}
    Path(path).write_text(yaml.safe_dump(data, sort_keys=False))
    return Path(path)


def check_resume_compatible(ck, cfg: TrainConfig, env_config: dict, env_factory: str) -> None:
    """ValueError naming every field where ``cfg`` or the environment differs from the checkpoint
    in a way a resumed run may not change."""
    old, new = config_to_dict(ck.train_cfg), config_to_dict(cfg)
    diff = sorted(k for k in new if k not in RESUME_OVERRIDABLE and old.get(k) != new[k])
    problems = [f"train.{k}: checkpoint {old.get(k)!r}, now {new[k]!r}" for k in diff]
    if ck.env_factory != canonical_env_factory(env_factory):
        problems.append(f"env_factory: checkpoint {ck.env_factory!r}, now {env_factory!r}")
    if json.loads(json.dumps(ck.env_config)) != json.loads(json.dumps(env_config)):
        problems.append("env config differs from the checkpoint's")
    if problems:
        raise ValueError("cannot resume with a different configuration: " + "; ".join(problems))


# --------------------------------------------------------------------------- the run


@dataclass
class RunResult:
    """What a run produced. ``stopped_by``: ``"updates"`` (done), ``"minutes"`` (budget spent) or
    ``"interrupted"`` (Ctrl-C; the last completed update was checkpointed)."""

    run_dir: Path
    update: int
    params: object
    stopped_by: str
    files: dict[str, Path] = field(default_factory=dict)
    summary: dict = field(default_factory=dict)


def _restore_params(template, saved):
    params = serialization.from_state_dict(template, saved)
    for (path, t), s in zip(jax.tree_util.tree_leaves_with_path(template), jax.tree.leaves(params)):
        if t.shape != s.shape:
            raise ValueError(
                f"checkpoint parameter {jax.tree_util.keystr(path)} "
                f"has shape {s.shape}, the network expects {t.shape}"
            )
    return jax.tree.map(jnp.asarray, params)


def _floats(m: dict) -> dict:
    return {k: float(np.asarray(m[k])) for k in _METRIC_KEYS if k in m}


def progress_total(update: int, updates_per_s: float, seconds_left: float, updates: int) -> int:
    """The progress bar's total: ``updates``, or fewer when the wall-time budget (``seconds_left``,
    ``inf`` without one) ends the run first at the current rate, so the bar's ETA is the real end."""
    if not (math.isfinite(seconds_left) and math.isfinite(updates_per_s)):
        return updates
    reachable = update + int(updates_per_s * max(0.0, seconds_left))
    return max(update, min(updates, reachable))


def run_training(
    env,
    cfg: TrainConfig,
    run_dir,
    *,
    env_config: dict,
    env_factory: str = DEFAULT_ENV_FACTORY,
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = True,
    plot: bool = True,
    echo=print,
    parallel="auto",
) -> RunResult:
    """Train ``cfg.updates`` updates (or until ``cfg.minutes``) in ``run_dir``; see the module doc.

    ``env_config`` (a JSON-ready dict) and ``env_factory`` describe ``env`` in the checkpoint, so
    it can be rebuilt by ``load_policy`` and ``--resume``. Raises ``NonFiniteError`` on NaN/inf,
    ``FileNotFoundError`` when resuming without a checkpoint, ``NotADirectoryError`` for a
    ``run_dir`` that is a file, ``FileExistsError`` for a fresh run into a folder holding a run
    (unless ``overwrite``, which deletes that run's files first: module docstring), ``ValueError``
    for a resume whose configuration does not match the checkpoint's, for ``resume`` with
    ``overwrite``, or for a ``parallel`` set-up that cannot run ``cfg``. ``parallel``: ``"auto"``
    (data-parallel A2C when there is more than one device or process), ``None`` (one device) or a
    ``distributed.DataParallel``.

    Three steps: ``_set_up`` (the run folder, the initial or resumed state, the logs), the loop of
    the mode (``_train_a2c`` or ``_train_a3c``, each returning where it ``_Stopped``), ``_finish``
    (the last checkpoint, the files, ``summary.json``).
    """
    s = _set_up(env, cfg, Path(run_dir), env_config, env_factory, resume, overwrite, progress, parallel)
    train = _train_a2c if cfg.mode == "a2c" else _train_a3c
    try:
        stopped = train(s)
    except NonFiniteError as e:  # nothing of the bad update was saved: the last checkpoint stays
        s.bar.close()
        s.logger.close()
        raise NonFiniteError(f"{e}; stopped without saving: {_last_good(s.run_dir)}") from e
    return _finish(s, stopped, plot)


# --------------------------------------------------------------------------- set-up and resume


@dataclass
class _Throughput:
    """Training speed of this session: timed from the end of its first update (so compiles are
    left out), without the time ``paused`` for the test agent and checkpoints (A2C)."""

    t0: float  # time.perf_counter() when the session's loop began
    per_update: int  # decisions per update
    n_first: int  # update count when the timing starts (the first update of the session)
    t_first: float | None = None  # time.perf_counter() at the end of that update
    paused: float = 0.0  # seconds since t_first spent outside training
    compile_s: float | None = None  # t_first - t0

    def first_update(self, u: int, t: float) -> None:
        """Start timing at update ``u``, finished at time ``t``, unless already started."""
        if self.t_first is None:
            self.t_first, self.n_first, self.compile_s = t, u, t - self.t0

    def rates(self, u: int) -> tuple[float, float]:
        """``(decisions/s, updates/s)`` at update ``u``; NaN before a timed update."""
        if self.t_first is None or u <= self.n_first:
            return math.nan, math.nan
        ups = (u - self.n_first) / (time.perf_counter() - self.t_first - self.paused)
        return ups * self.per_update, ups


@dataclass
class _Session:
    """One session of a run (from its start or resume to its stop): what the steps share."""

    env: object
    cfg: TrainConfig
    run_dir: Path
    env_config: dict
    env_factory: str
    backend: distributed.DataParallel | distributed.SingleDevice
    base_key: jax.Array  # PRNGKey(cfg.seed)
    start: int  # update count at the session's start (the checkpoint's when resuming)
    ts: TrainState  # the state at the start
    runner: Runner  # the environments at the start (A2C)
    logger: object  # RunLogger, or _NoLogger on processes other than 0
    bar: object  # tqdm progress bar
    prior_wall: float  # wall seconds of the sessions before this one
    t0: float
    deadline: float  # time.perf_counter() when the wall-time budget ends (inf without one)
    speed: _Throughput
    eval_keys: object  # the test agent's world keys (process 0, eval_every > 0), else None
    progress: bool
    hold_at: int | None = None  # the test seam's update (hold_at_update), A2C
    thread_updates: list[int] | None = None  # A3C: updates per thread in this session

    def wall(self) -> float:
        """Seconds of training wall time over every session of the run."""
        return self.prior_wall + time.perf_counter() - self.t0

    def budget_spent(self) -> bool:
        """True once the wall-time budget is spent: process 0's answer on every process."""
        over = time.perf_counter() > self.deadline
        return self.backend.agree(over) if math.isfinite(self.deadline) else over

    def log_row(self, u: int, m: dict, thread="") -> None:
        """A row of train.csv for update ``u`` from its metrics ``m``; the bar's total and ETA."""
        dps, ups = self.speed.rates(u)
        self.bar.total = progress_total(u, ups, self.deadline - time.perf_counter(), self.cfg.updates)
        row = {"update": u, "wall_s": self.wall(), "decisions": u * self.speed.per_update, "thread": thread}
        row.update(_floats(m), decisions_per_s=dps, updates_per_s=ups)
        self.logger.log_train(row)
        if self.progress:
            reward = row.get("ep_reward", math.nan)
            if "chosen_prob" in row:  # the scorer: its chosen slot's probability, not a w
                shown = {"p": f"{row['chosen_prob']:.2f}", "entropy": f"{row.get('entropy', math.nan):.2f}"}
            else:
                shown = {"w": f"{row.get('mean_w', math.nan):.2f}"}
            self.bar.set_postfix(reward=f"{reward:.3f}", **shown, refresh=False)

    def log_eval(self, u: int, res) -> None:
        """The test agent's episodes (an ``EvalResult`` on the host) at update ``u``."""
        rows = [
            {"update": u, "wall_s": self.wall(), "world": TEST_AGENT_SEEDS[0] + i,
             "reward": float(res.reward[i]), "distance": float(res.distance[i]),
             "coverage": float(res.coverage[i]), "decisions": float(res.decisions[i])}
            for i in range(len(res.reward))
        ]  # fmt: skip
        self.logger.log_test(rows)

    def checkpoint(self, params, opt_state, u: int, key, runner_state) -> None:
        """Save update ``u`` (``runner_state``: the environments, or None). Data-parallel: every
        process joins the gather of the batch, process 0 writes."""
        params, opt_state, key, runner_state = self.backend.to_host((params, opt_state, key, runner_state))
        if not self.backend.is_main:
            return
        extra = {"wall_s": self.wall(), "decisions": u * self.speed.per_update}
        extra.update(thread_updates=self.thread_updates, **self.backend.checkpoint_info())
        save_checkpoint(
            self.run_dir, params=params, opt_state=opt_state, update=u, key=key, train_cfg=self.cfg,
            env_config=self.env_config, env_factory=self.env_factory, runner=runner_state, extra=extra,
        )  # fmt: skip


def earlier_run_files(run_dir: Path) -> list[str]:
    """The names of the files in ``run_dir`` that show it holds a run (checkpoints, logs)."""
    return [name for name in _HOLDS_A_RUN if (Path(run_dir) / name).exists()]


def _clear_earlier_run(run_dir: Path, overwrite: bool, backend) -> None:
    """Refuse a fresh run into a folder holding a run, or (``overwrite``) delete that run's files."""
    found = earlier_run_files(run_dir)
    # Process 0's view on every process: with a folder that only it can see, the others must not
    # go on into collectives it never joins.
    if not backend.agree(bool(found)):
        return
    if not overwrite:
        raise FileExistsError(
            f"{run_dir} already holds a run ({', '.join(found) or 'on process 0'}): resume it "
            "(resume=True, --resume), train into another folder, or pass overwrite=True (--overwrite) "
            "to delete that run's checkpoints and logs first"
        )
    if backend.is_main:
        for name in RUN_FILES:
            (run_dir / name).unlink(missing_ok=True)
        shutil.rmtree(run_dir / TENSORBOARD_DIR, ignore_errors=True)


def _set_up(
    env, cfg, run_dir: Path, env_config, env_factory, resume, overwrite, progress, parallel
) -> _Session:
    """Check a resume against its checkpoint (a fresh run: that the folder holds no run), write
    config.yaml, build the initial (or resumed) state, open the logs and the progress bar."""
    from tqdm.auto import tqdm

    hold_at = hold_at_update()
    backend = distributed.backend(parallel, cfg)
    main = backend.is_main  # the process that logs, evaluates and writes files
    ck = None
    if run_dir.exists() and not run_dir.is_dir():
        raise NotADirectoryError(f"the run folder {run_dir} is a file: name a folder (new or a run's)")
    if resume and overwrite:
        raise ValueError("resume and overwrite exclude each other: resume continues the run in the folder")
    if resume:
        ck = load_checkpoint(run_dir)
        check_resume_compatible(ck, cfg, env_config, env_factory)
    else:
        _clear_earlier_run(run_dir, overwrite, backend)
    if main:
        run_dir.mkdir(parents=True, exist_ok=True)
        write_run_config(run_dir / CONFIG_YAML, env_factory, env_config, cfg)
    start = ck.update if ck else 0
    base_key = jax.random.PRNGKey(cfg.seed)
    ts, runner = _initial_state(env, cfg, backend, base_key, ck)
    fields = SCORER_TRAIN_FIELDS if cfg.policy.kind == "scorer" else TRAIN_FIELDS
    logger = (
        RunLogger(run_dir, resume_update=start if ck else None, train_fields=fields) if main else _NoLogger()
    )
    shown = progress and main
    bar = tqdm(total=cfg.updates, initial=min(start, cfg.updates), unit="update", disable=not shown,
               dynamic_ncols=True)  # fmt: skip
    t0 = time.perf_counter()
    return _Session(
        env=env, cfg=cfg, run_dir=run_dir, env_config=env_config, env_factory=env_factory, backend=backend,
        base_key=base_key, start=start, ts=ts, runner=runner, logger=logger, bar=bar,
        prior_wall=float(ck.extra.get("wall_s", 0.0)) if ck else 0.0, t0=t0,
        deadline=t0 + 60.0 * cfg.minutes if cfg.minutes else math.inf,
        speed=_Throughput(t0=t0, per_update=cfg.n_envs * resolve_n_steps(env, cfg), n_first=start),
        eval_keys=compiled.monitor_keys(cfg.n_eval_worlds) if (cfg.eval_every and main) else None,
        progress=progress, hold_at=hold_at,
    )  # fmt: skip


def _initial_state(env, cfg: TrainConfig, backend, base_key, ck) -> tuple[TrainState, Runner]:
    """Fresh state from ``base_key``, or the checkpoint ``ck``'s: parameters, optimiser state and
    update count, and (A2C with ``exact_resume``) the environments; other runs get fresh
    environments from ``fold_in(base_key, update)``. Placed on the backend's devices."""
    ts, runner = backend.init(env, cfg)(base_key)
    if ck is None:
        return ts, runner
    ts = TrainState(
        params=_restore_params(ts.params, ck.params),
        opt_state=ck.restore_opt_state(ts.opt_state),
        update=jnp.int32(ck.update),
    )
    restored = ck.restore_runner(runner) if (cfg.mode == "a2c" and cfg.exact_resume) else None
    if restored is None:
        restored = backend.init_runner(env, cfg)(jax.random.fold_in(base_key, ck.update))
    # The checkpoint holds whole-batch arrays: data-parallel, each process keeps its blocks.
    return backend.put_state(ts), backend.put_runner(restored)


# --------------------------------------------------------------------------- the two loops


@dataclass
class _Stopped:
    """Where a loop stopped: the state of its last completed update and why it stopped
    (``"updates"``, ``"minutes"`` or ``"interrupted"``); ``runner``: the environments to save, or None."""

    params: object
    opt_state: object
    update: int
    key: jax.Array
    runner: Runner | None
    stopped_by: str


def _train_a2c(s: _Session) -> _Stopped:
    """The A2C loop: the same two compiled functions as the A3C threads (one compile serves both
    modes; together they are exactly ``a2c.make_update``), on the session's backend. Ctrl-C stops
    it after the last completed update; NaN/inf raises ``NonFiniteError`` before anything of that
    update is logged or saved."""
    cfg, backend = s.cfg, s.backend
    stopped_by = "updates"
    good = (s.ts, s.runner, s.start)  # the last completed update, replaced in one assignment
    try:
        grad_step, apply = backend.grad_step(s.env, cfg), backend.apply(cfg)
        evaluate = compiled.evaluate(s.env, cfg) if s.eval_keys is not None else None
        while good[2] < cfg.updates:
            if s.budget_spent():
                stopped_by = "minutes"
                break
            ts, runner, u = good
            grads, runner, m = grad_step(ts.params, runner)
            params, opt_state, params_finite = apply(ts.params, ts.opt_state, grads)
            m, params_finite = backend.to_host((m, params_finite))
            m["finite"] = bool(m["finite"]) and bool(params_finite)
            if not m["finite"]:
                what = f"update {u + 1} (loss={float(m['loss'])})"
                raise NonFiniteError(f"non-finite loss, gradient or parameters at {what}")
            good = (TrainState(params=params, opt_state=opt_state, update=ts.update + 1), runner, u + 1)
            s.speed.first_update(u + 1, time.perf_counter())
            _after_a2c_update(s, *good, m, evaluate)
            if good[2] == s.hold_at:
                _hold(good[2])
    except KeyboardInterrupt:  # Ctrl-C: keep the last completed update
        stopped_by = "interrupted"
    ts, runner, u = good
    # Gathering the batch needs every process, which may be gone after a Ctrl-C.
    keep_runner = cfg.exact_resume and not (backend.process_count > 1 and stopped_by == "interrupted")
    return _Stopped(ts.params, ts.opt_state, u, runner.key, runner if keep_runner else None, stopped_by)


def _after_a2c_update(s: _Session, ts: TrainState, runner: Runner, u: int, m: dict, evaluate) -> None:
    """Log update ``u``, run the test agent and checkpoint when due (the time they take is left
    out of the throughput), advance the bar."""
    cfg = s.cfg
    if u % cfg.log_every == 0 or u == cfg.updates:
        s.log_row(u, m)
    t_pause = time.perf_counter()
    if evaluate is not None and u % cfg.eval_every == 0:  # process 0 only, on its own device
        s.log_eval(u, jax.device_get(evaluate(s.backend.local(ts.params), s.eval_keys)))
    if u % cfg.checkpoint_every == 0 and u < cfg.updates:
        s.checkpoint(ts.params, ts.opt_state, u, runner.key, runner if cfg.exact_resume else None)
    s.speed.paused += time.perf_counter() - t_pause
    s.bar.update(1)


def _train_a3c(s: _Session) -> _Stopped:
    """The A3C loop: the ``A3C`` threads train while this loop drains their metrics and the test
    agent's results into the logs and checkpoints snapshots. Ctrl-C or the wall-time budget stops
    the threads; the loop then keeps the shared parameters of the last applied update. A thread's
    ``NonFiniteError`` is re-raised."""
    cfg = s.cfg
    key = jax.random.fold_in(s.base_key, s.start)
    a3c = A3C(s.env, cfg, s.ts.params, s.ts.opt_state, s.start, key, cfg.updates)
    s.thread_updates = [0] * a3c.n_threads
    stopped_by = "updates"
    last_checkpoint = s.start
    try:
        a3c.start()
        while a3c.alive():
            time.sleep(0.05)  # the threads train meanwhile
            last_checkpoint = _poll_a3c(s, a3c, last_checkpoint)
            if a3c.error is not None:
                break
            if a3c.update < cfg.updates and s.budget_spent():
                stopped_by = "minutes"
                a3c.stop()
    except KeyboardInterrupt:  # Ctrl-C: stop the threads, keep the last applied update
        stopped_by = "interrupted"
        a3c.stop()
    a3c.join()  # re-raises a thread's NonFiniteError
    _drain_a3c(s, a3c)
    s.thread_updates = [int(x) for x in a3c.thread_updates]
    params, opt_state, u = a3c.snapshot()
    s.bar.n = min(u, cfg.updates)
    s.bar.refresh()
    return _Stopped(params, opt_state, u, jax.random.fold_in(s.base_key, u), None, stopped_by)


def _poll_a3c(s: _Session, a3c: A3C, last_checkpoint: int) -> int:
    """Log what the threads reported, move the bar, and checkpoint a snapshot when the update
    count has crossed a multiple of ``checkpoint_every``; returns the last checkpointed update."""
    _drain_a3c(s, a3c)
    s.thread_updates = [int(x) for x in a3c.thread_updates]
    if s.bar.n != min(a3c.update, s.cfg.updates):
        s.bar.n = min(a3c.update, s.cfg.updates)
        s.bar.refresh()
    every = s.cfg.checkpoint_every
    if a3c.error is None and a3c.update // every > last_checkpoint // every and a3c.update < s.cfg.updates:
        params, opt_state, u = a3c.snapshot()
        s.checkpoint(params, opt_state, u, jax.random.fold_in(s.base_key, u), None)
        return u
    return last_checkpoint


def _drain_a3c(s: _Session, a3c: A3C) -> None:
    """Log every metric row and test-agent result the threads have queued."""
    while True:
        try:
            u, thread, m, t = a3c.metrics.get_nowait()
        except queue.Empty:
            break
        s.speed.first_update(u, t)
        if u % s.cfg.log_every == 0 or u == s.cfg.updates:
            s.log_row(u, m, thread)
    while True:
        try:
            u, res = a3c.evals.get_nowait()
        except queue.Empty:
            break
        s.log_eval(u, res)


# --------------------------------------------------------------------------- the test seam


HOLD_ENV = "JAXPLORE_TEST_HOLD_AT_UPDATE"
"""Test seam: with this environment variable set to N, the A2C loop holds after update N."""

HOLD_MAX_S = 600.0
"""The longest a hold waits for a signal before the run goes on, seconds."""


def hold_at_update(environ=None) -> int | None:
    """The update after which the A2C loop holds (``JAXPLORE_TEST_HOLD_AT_UPDATE``; None when
    unset or empty), so that a test can signal a run at an update it chooses rather than at
    whatever update a poll happens to see. ``environ``: default ``os.environ``.

    The hold comes after update N is completely done (its row logged, the test agent run and the
    checkpoint written when due), and waits for a signal, at most ``HOLD_MAX_S`` seconds: SIGKILL
    kills the run there, SIGINT stops it as Ctrl-C stops an update (saving update N). A3C
    ignores it. Raises ValueError unless the value is a positive integer.
    """
    raw = (os.environ if environ is None else environ).get(HOLD_ENV, "").strip()
    if not raw:
        return None
    try:
        n = int(raw)
    except ValueError:
        n = 0
    if n < 1:
        raise ValueError(f"{HOLD_ENV} must be a positive update number, got {raw!r}")
    return n


def _hold(u: int) -> None:
    """Wait for a signal after update ``u`` (see ``hold_at_update``); a KeyboardInterrupt from
    SIGINT leaves the wait as it would leave an update."""
    note = f"{HOLD_ENV}: holding after update {u} until a signal (at most {HOLD_MAX_S:.0f} s)"
    print(note, file=sys.stderr, flush=True)
    threading.Event().wait(HOLD_MAX_S)  # nothing sets it: only a signal (or the time limit) ends the wait


# --------------------------------------------------------------------------- the finish


def _finish(s: _Session, stopped: _Stopped, plot: bool) -> RunResult:
    """Save the last completed update, close the logs, write the curves and summary.json."""
    u = stopped.update
    if stopped.stopped_by == "minutes":
        s.bar.total = s.bar.n = u  # the budget ended it: the bar closes full
        s.bar.refresh()
    s.bar.close()
    s.checkpoint(stopped.params, stopped.opt_state, u, stopped.key, stopped.runner)
    s.logger.close()
    params = s.backend.local(stopped.params)
    main = s.backend.is_main
    files = {}
    if main:
        files = {
            "checkpoint": s.run_dir / CHECKPOINT,
            "policy": s.run_dir / POLICY,
            "train_csv": s.logger.train_path,
            "test_csv": s.logger.test_path,
            "config": s.run_dir / CONFIG_YAML,
        }
    if plot and main:
        files["curves"] = plot_curves(s.run_dir)
    dps, ups = s.speed.rates(u)
    summary = {
        "mode": s.cfg.mode,
        "start_update": s.start,
        "update": u,
        "stopped_by": stopped.stopped_by,
        "wall_s_total": s.wall(),
        "wall_s_session": time.perf_counter() - s.t0,
        "compile_s": s.speed.compile_s,
        "decisions_per_update": s.speed.per_update,
        "decisions_per_s": dps,
        "updates_per_s": ups,
        "thread_updates": s.thread_updates,
        "devices": s.backend.n_devices,
        "processes": s.backend.process_count,
        "files": {k: str(v) for k, v in files.items()},
    }
    if main:
        files["summary"] = s.run_dir / SUMMARY
        files["summary"].write_text(json.dumps(summary, indent=2, default=float))
        summary["files"]["summary"] = str(files["summary"])
    return RunResult(s.run_dir, u, params, stopped.stopped_by, files=files, summary=summary)


class _NoLogger:
    """What processes other than 0 log to: nothing (process 0 writes the run's files)."""

    train_path = test_path = None

    def log_train(self, row) -> None:
        pass

    def log_test(self, rows) -> None:
        pass

    def close(self) -> None:
        pass


def _last_good(run_dir: Path) -> str:
    try:
        ck = load_checkpoint(run_dir)
    except FileNotFoundError:
        return "no checkpoint had been written yet"
    return f"last good checkpoint {ck.path} (update {ck.update})"
