"""Running a training job: the loop around A2C / A3C that logs, evaluates, checkpoints and resumes.

``run_training(env, cfg, run_dir, env_config=...)`` is what ``python -m train`` calls (and what a
notebook can call). A2C: a Python loop over the jitted update (rollout, loss and gradient in
one compiled function, the optimiser step in another: the two A3C uses, so both modes share one
compile); the loop only logs, evaluates and checkpoints between updates.
A3C: the ``A3C`` threads run while this loop drains their metrics and checkpoints snapshots.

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
"""

from __future__ import annotations

import importlib
import json
import math
import queue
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
    load_checkpoint,
    save_checkpoint,
)
from jaxplore.training.config import TEST_AGENT_SEEDS, TrainConfig, config_from_dict, config_to_dict
from jaxplore.training.learner import NonFiniteError, resolve_n_steps
from jaxplore.training.logger import RunLogger, plot_curves

RESUME_OVERRIDABLE = frozenset({"updates", "minutes", "log_every", "checkpoint_every", "eval_every", "n_threads"})
"""TrainConfig fields a resumed run may change; the others must equal the checkpoint's."""

_METRIC_KEYS = (
    "loss", "policy_loss", "value_loss", "entropy", "advantage", "mean_value", "mean_w",
    "grad_norm", "replay_error", "valid_fraction", "episodes", "ep_reward", "ep_distance", "ep_coverage",
)  # fmt: skip


# --------------------------------------------------------------------------- configs and envs


def make_env(env_factory: str, env_config: dict):
    """Build the environment: ``"module:attr"``; the default factory gets an ``EnvConfig``."""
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
    if env_factory == DEFAULT_ENV_FACTORY:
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
        raise ValueError(f"{path}: unknown top-level keys {sorted(unknown)} (expected env, train, env_factory)")
    factory = data.get("env_factory") or DEFAULT_ENV_FACTORY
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
    if ck.env_factory != env_factory:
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
            raise ValueError(f"checkpoint parameter {jax.tree_util.keystr(path)} has shape {s.shape}, the network expects {t.shape}")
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
    progress: bool = True,
    plot: bool = True,
    echo=print,
    parallel="auto",
) -> RunResult:
    """Train ``cfg.updates`` updates (or until ``cfg.minutes``) in ``run_dir``; see the module doc.

    ``env_config`` (a JSON-ready dict) and ``env_factory`` describe ``env`` in the checkpoint, so
    it can be rebuilt by ``load_policy`` and ``--resume``. Raises ``NonFiniteError`` on NaN/inf,
    ``FileNotFoundError`` when resuming without a checkpoint, ``ValueError`` for a resume whose
    configuration does not match the checkpoint's, or a ``parallel`` set-up that cannot run
    ``cfg``. ``parallel``: ``"auto"`` (data-parallel A2C when there is more than one device or
    process), ``None`` (one device) or a ``distributed.DataParallel``.
    """
    from tqdm.auto import tqdm

    run_dir = Path(run_dir)
    par = distributed.resolve(parallel, cfg)
    main = par is None or par.is_main  # the process that logs, evaluates and writes files
    ck = None
    if resume:
        ck = load_checkpoint(run_dir)
        check_resume_compatible(ck, cfg, env_config, env_factory)
    if main:
        run_dir.mkdir(parents=True, exist_ok=True)
    start = ck.update if ck else 0
    prior_wall = float(ck.extra.get("wall_s", 0.0)) if ck else 0.0
    n_steps = resolve_n_steps(env, cfg)
    per_update = cfg.n_envs * n_steps
    if main:
        write_run_config(run_dir / "config.yaml", env_factory, env_config, cfg)

    base_key = jax.random.PRNGKey(cfg.seed)
    ts, runner = (par.init(env, cfg) if par else compiled.init_a2c(env, cfg))(base_key)
    if ck is not None:
        ts = TrainState(
            params=_restore_params(ts.params, ck.params),
            opt_state=ck.restore_opt_state(ts.opt_state),
            update=jnp.int32(ck.update),
        )
        restored = ck.restore_runner(runner) if (cfg.mode == "a2c" and cfg.exact_resume) else None
        fresh = par.init_runner(env, cfg) if par else compiled.init_runner(env, cfg)
        runner = restored if restored is not None else fresh(jax.random.fold_in(base_key, start))
        if par is not None:  # the checkpoint's whole-batch arrays: each process keeps its blocks
            ts, runner = par.put_state(ts), par.put_runner(runner)

    logger = RunLogger(run_dir, resume_update=start if ck else None) if main else _NoLogger()
    bar = tqdm(total=cfg.updates, initial=min(start, cfg.updates), unit="update", disable=not (progress and main), dynamic_ncols=True)
    t0 = time.perf_counter()
    deadline = t0 + 60.0 * cfg.minutes if cfg.minutes else math.inf
    # Throughput counts training only: A2C's pauses for the test agent and checkpoints are left out.
    stats = {"t_first": None, "n_first": start, "thread_updates": None, "paused": 0.0}
    eval_keys = compiled.monitor_keys(cfg.n_eval_worlds) if (cfg.eval_every and main) else None

    def wall():
        return prior_wall + time.perf_counter() - t0

    def rates(u):
        if stats["t_first"] is None or u <= stats["n_first"]:
            return math.nan, math.nan
        dt = time.perf_counter() - stats["t_first"] - stats["paused"]
        ups = (u - stats["n_first"]) / dt
        return ups * per_update, ups

    def log_row(u, m, thread=""):
        dps, ups = rates(u)
        bar.total = progress_total(u, ups, deadline - time.perf_counter(), cfg.updates)  # ETA = the budget's end
        row = {"update": u, "wall_s": wall(), "decisions": u * per_update, "thread": thread, **_floats(m)}
        row.update(decisions_per_s=dps, updates_per_s=ups)
        logger.log_train(row)
        if progress:
            bar.set_postfix(reward=f"{row.get('ep_reward', math.nan):.3f}", w=f"{row.get('mean_w', math.nan):.2f}", refresh=False)

    def log_eval(u, res):
        rows = [
            {"update": u, "wall_s": wall(), "world": TEST_AGENT_SEEDS[0] + i, "reward": float(res.reward[i]),
             "distance": float(res.distance[i]), "coverage": float(res.coverage[i]), "decisions": float(res.decisions[i])}
            for i in range(len(res.reward))
        ]  # fmt: skip
        logger.log_test(rows)

    def checkpoint(params, opt_state, u, key, runner_state):
        if par is not None:  # every process joins the gather of the batch; process 0 writes
            params, opt_state, key, runner_state = par.to_host((params, opt_state, key, runner_state))
            if not main:
                return
        extra = {"wall_s": wall(), "decisions": u * per_update, "thread_updates": stats["thread_updates"]}
        if par is not None:
            extra.update(devices=par.n_devices, processes=par.process_count)
        save_checkpoint(
            run_dir, params=params, opt_state=opt_state, update=u, key=key, train_cfg=cfg,
            env_config=env_config, env_factory=env_factory, runner=runner_state, extra=extra,
        )  # fmt: skip

    stopped_by = "updates"
    u = start
    good = (ts, runner, u)
    a3c = None
    try:
        if cfg.mode == "a2c":
            # The same two compiled functions as the A3C threads (one compile serves both modes);
            # together they are exactly ``a2c.make_update``.
            # Data-parallel: the same two functions compiled with the batch split across devices.
            grad_step, apply = (par.grad_step(env, cfg), par.apply(cfg)) if par else (compiled.grad_step(env, cfg), compiled.apply(cfg))
            evaluate = compiled.evaluate(env, cfg) if eval_keys is not None else None
            to_host = par.to_host if par else jax.device_get
            while u < cfg.updates:
                over = time.perf_counter() > deadline
                if par is not None and math.isfinite(deadline):
                    over = par.agree(over)  # every process stops after the same update
                if over:
                    stopped_by = "minutes"
                    break
                grads, new_runner, m = grad_step(ts.params, runner)
                params, opt_state, params_finite = apply(ts.params, ts.opt_state, grads)
                new_ts = TrainState(params=params, opt_state=opt_state, update=ts.update + 1)
                m, params_finite = to_host((m, params_finite))
                m["finite"] = bool(m["finite"]) and bool(params_finite)
                if not m["finite"]:
                    raise NonFiniteError(
                        f"non-finite loss, gradient or parameters at update {u + 1} (loss={float(m['loss'])}); "
                        f"stopped without saving: {_last_good(run_dir)}"
                    )
                good = (new_ts, new_runner, u + 1)  # one assignment: Ctrl-C never sees half of it
                ts, runner, u = good
                if stats["t_first"] is None:
                    stats["t_first"], stats["n_first"] = time.perf_counter(), u
                    stats["compile_s"] = stats["t_first"] - t0
                if u % cfg.log_every == 0 or u == cfg.updates:
                    log_row(u, m)
                t_pause = time.perf_counter()
                if evaluate is not None and u % cfg.eval_every == 0:  # process 0 only, on its own device
                    log_eval(u, jax.device_get(evaluate(to_host(ts.params) if par else ts.params, eval_keys)))
                if u % cfg.checkpoint_every == 0 and u < cfg.updates:
                    checkpoint(ts.params, ts.opt_state, u, runner.key, runner if cfg.exact_resume else None)
                stats["paused"] += time.perf_counter() - t_pause
                bar.update(1)
        else:
            key = jax.random.fold_in(base_key, start)
            a3c = A3C(env, cfg, ts.params, ts.opt_state, start, key, cfg.updates)
            stats["thread_updates"] = [0] * a3c.n_threads
            a3c.start()
            last_ckpt = start

            def drain():
                while True:
                    try:
                        qu, thread, m, t = a3c.metrics.get_nowait()
                    except queue.Empty:
                        break
                    if stats["t_first"] is None:
                        stats["t_first"], stats["n_first"] = t, qu
                        stats["compile_s"] = t - t0
                    if qu % cfg.log_every == 0 or qu == cfg.updates:
                        log_row(qu, m, thread)
                while True:
                    try:
                        eu, res = a3c.evals.get_nowait()
                    except queue.Empty:
                        break
                    log_eval(eu, res)

            while a3c.alive():
                try:
                    time.sleep(0.05)
                except KeyboardInterrupt:
                    stopped_by = "interrupted"
                    a3c.stop()
                    continue
                drain()
                stats["thread_updates"] = [int(x) for x in a3c.thread_updates]
                if bar.n != min(a3c.update, cfg.updates):
                    bar.n = min(a3c.update, cfg.updates)
                    bar.refresh()
                if a3c.error is not None:
                    break
                if a3c.update // cfg.checkpoint_every > last_ckpt // cfg.checkpoint_every and a3c.update < cfg.updates:
                    p, o, su = a3c.snapshot()
                    checkpoint(p, o, su, jax.random.fold_in(base_key, su), None)
                    last_ckpt = su
                if time.perf_counter() > deadline and a3c.update < cfg.updates:
                    stopped_by = "minutes"
                    a3c.stop()
            a3c.join()  # re-raises a thread's NonFiniteError
            drain()
            stats["thread_updates"] = [int(x) for x in a3c.thread_updates]
            params, opt_state, u = a3c.snapshot()
            final_runner, final_key = None, jax.random.fold_in(base_key, u)
            bar.n = min(u, cfg.updates)
            bar.refresh()
            if a3c.error is not None:
                raise a3c.error
    except KeyboardInterrupt:  # keep the last completed update
        stopped_by = "interrupted"
        if cfg.mode == "a2c":
            ts, runner, u = good
        elif a3c is None:
            params, opt_state, final_runner, final_key = ts.params, ts.opt_state, None, jax.random.fold_in(base_key, u)
        else:
            a3c.stop()
            a3c.join()
            params, opt_state, u = a3c.snapshot()
            final_runner, final_key = None, jax.random.fold_in(base_key, u)
    except NonFiniteError as e:
        if "stopped without saving" not in str(e):
            e = NonFiniteError(f"{e}; stopped without saving: {_last_good(run_dir)}")
        bar.close()
        logger.close()
        raise e
    if cfg.mode == "a2c":
        params, opt_state, final_runner, final_key = ts.params, ts.opt_state, (runner if cfg.exact_resume else None), runner.key
        if par is not None and par.process_count > 1 and stopped_by == "interrupted":
            final_runner = None  # gathering the batch needs every process, which may be gone
    if stopped_by == "minutes":
        bar.total = bar.n = u  # the budget ended it: the bar closes full
        bar.refresh()
    bar.close()
    checkpoint(params, opt_state, u, final_key, final_runner)
    logger.close()
    if par is not None:
        params = jax.tree.map(jnp.asarray, par.to_host(params))
    files = {}
    if main:
        files = {
            "checkpoint": run_dir / CHECKPOINT,
            "policy": run_dir / POLICY,
            "train_csv": logger.train_path,
            "test_csv": logger.test_path,
            "config": run_dir / "config.yaml",
        }
    if plot and main:
        files["curves"] = plot_curves(run_dir)
    dps, ups = rates(u)
    summary = {
        "mode": cfg.mode,
        "start_update": start,
        "update": u,
        "stopped_by": stopped_by,
        "wall_s_total": wall(),
        "wall_s_session": time.perf_counter() - t0,
        "compile_s": stats.get("compile_s"),
        "decisions_per_update": per_update,
        "decisions_per_s": dps,
        "updates_per_s": ups,
        "thread_updates": stats["thread_updates"],
        "devices": par.n_devices if par else 1,
        "processes": par.process_count if par else 1,
        "files": {k: str(v) for k, v in files.items()},
    }
    if main:
        files["summary"] = run_dir / "summary.json"
        files["summary"].write_text(json.dumps(summary, indent=2, default=float))
        summary["files"]["summary"] = str(files["summary"])
    return RunResult(run_dir=run_dir, update=u, params=params, stopped_by=stopped_by, files=files, summary=summary)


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
