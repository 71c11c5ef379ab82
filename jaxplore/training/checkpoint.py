"""Self-describing, atomically written training checkpoints, and ``load_policy``.

A run folder holds:

- ``checkpoint.msgpack``: everything to resume: parameters, optimiser state, update count, the
  learner key, (A2C with ``exact_resume``) the environments' and LSTM's state, the
  ``TrainConfig`` and the environment's config as JSON, and the environment factory.
- ``checkpoint.prev.msgpack``: the checkpoint before it (the last good one if the newest is lost).
- ``policy.msgpack``: parameters and configs only (what evaluation and the robot bridge need).

Every file is written to a temporary file in the same folder, flushed to disk, then moved into
place with ``os.replace``, so a run killed at any moment (even by SIGKILL) leaves a complete file.
Parameters are stored as a nested dict (readable by ``flax.serialization.msgpack_restore`` alone);
the optimiser and runner state as a flat list of leaves, restored against a template of the same
structure.
"""

from __future__ import annotations

import json
import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization

from jaxplore import policy
from jaxplore.training.config import TrainConfig, config_from_dict, config_to_dict

FORMAT = "jaxplore-checkpoint/1"
CHECKPOINT = "checkpoint.msgpack"
PREVIOUS = "checkpoint.prev.msgpack"
POLICY = "policy.msgpack"
DEFAULT_ENV_FACTORY = "jaxplore.env:ExplorationEnv"


def _to_numpy_leaves(tree) -> list:
    out = []
    for x in jax.tree.leaves(tree):
        if jnp.issubdtype(getattr(x, "dtype", np.float32), jax.dtypes.prng_key):
            x = jax.random.key_data(x)
        out.append(np.asarray(x))
    return out


def _from_numpy_leaves(template, leaves: list, what: str):
    t_leaves, treedef = jax.tree.flatten(template)
    if len(t_leaves) != len(leaves):
        raise ValueError(f"checkpoint {what}: {len(leaves)} arrays, but the run expects {len(t_leaves)}")
    out = []
    for i, (t, x) in enumerate(zip(t_leaves, leaves)):
        x = np.asarray(x)
        if jnp.issubdtype(t.dtype, jax.dtypes.prng_key):
            out.append(jax.random.wrap_key_data(jnp.asarray(x), impl=jax.random.key_impl(t)))
            continue
        if tuple(x.shape) != tuple(t.shape):
            raise ValueError(f"checkpoint {what}: array {i} has shape {x.shape}, the run expects {t.shape}")
        out.append(jnp.asarray(x, dtype=t.dtype))
    return jax.tree.unflatten(treedef, out)


def write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that ``path`` is always either the old or the new whole file."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp.{os.getpid()}")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _meta(train_cfg: TrainConfig, env_config: dict, env_factory: str) -> dict:
    return {
        "format": FORMAT,
        "train_config": json.dumps(config_to_dict(train_cfg)),
        "env_config": json.dumps(env_config),
        "env_factory": env_factory,
    }


def save_checkpoint(
    run_dir,
    *,
    params,
    opt_state,
    update: int,
    key,
    train_cfg: TrainConfig,
    env_config: dict,
    env_factory: str = DEFAULT_ENV_FACTORY,
    runner=None,
    extra: dict | None = None,
) -> Path:
    """Write ``checkpoint.msgpack`` (keeping the previous as ``checkpoint.prev.msgpack``) and
    ``policy.msgpack`` in ``run_dir``; returns the checkpoint path."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    meta = _meta(train_cfg, env_config, env_factory)
    params_np = jax.tree.map(np.asarray, serialization.to_state_dict(params))
    blob = {
        **meta,
        "update": int(update),
        "params": params_np,
        "opt_state": _to_numpy_leaves(opt_state),
        "key": _to_numpy_leaves(key),
        "runner": None if runner is None else _to_numpy_leaves(runner),
        "extra": json.dumps(extra or {}),
    }
    data = serialization.msgpack_serialize(blob)
    path = run_dir / CHECKPOINT
    tmp = run_dir / f".{CHECKPOINT}.new"
    write_atomic(tmp, data)
    if path.exists():
        os.replace(path, run_dir / PREVIOUS)
    os.replace(tmp, path)
    save_policy(run_dir / POLICY, params, train_cfg, env_config, env_factory, update=update)
    return path


def save_policy(path, params, train_cfg: TrainConfig, env_config: dict, env_factory: str = DEFAULT_ENV_FACTORY, update: int = 0) -> Path:
    """Write a parameters-and-configs file (no optimiser state): what ``load_policy`` reads."""
    blob = {**_meta(train_cfg, env_config, env_factory), "update": int(update)}
    blob["params"] = jax.tree.map(np.asarray, serialization.to_state_dict(params))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, serialization.msgpack_serialize(blob))
    return path


@dataclass
class Checkpoint:
    """A checkpoint as read from disk; ``restore_*`` put arrays back into the run's structures."""

    path: Path
    update: int
    params: Any  # nested dict of arrays (flax params)
    train_cfg: TrainConfig
    env_config: dict
    env_factory: str
    raw: dict

    def restore_opt_state(self, template):
        return _from_numpy_leaves(template, self.raw["opt_state"], "optimiser state")

    def restore_key(self, template):
        return _from_numpy_leaves(template, self.raw["key"], "key")

    def restore_runner(self, template):
        if self.raw.get("runner") is None:
            return None
        return _from_numpy_leaves(template, self.raw["runner"], "runner state")

    @property
    def extra(self) -> dict:
        return json.loads(self.raw.get("extra") or "{}")


def _read(path: Path) -> Checkpoint:
    raw = serialization.msgpack_restore(Path(path).read_bytes())
    if not isinstance(raw, dict) or raw.get("format") != FORMAT:
        raise ValueError(f"{path} is not a jaxplore checkpoint (format {raw.get('format') if isinstance(raw, dict) else None!r})")
    params = jax.tree.map(jnp.asarray, raw["params"])
    return Checkpoint(
        path=Path(path),
        update=int(raw.get("update", 0)),
        params=params,
        train_cfg=config_from_dict(TrainConfig, json.loads(raw["train_config"]), strict=False),
        env_config=json.loads(raw["env_config"]),
        env_factory=raw.get("env_factory", DEFAULT_ENV_FACTORY),
        raw=raw,
    )


def load_checkpoint(path) -> Checkpoint:
    """Read a checkpoint file, or the newest good one of a run folder.

    In a folder, a damaged ``checkpoint.msgpack`` falls back to ``checkpoint.prev.msgpack`` with a
    warning. Raises ``FileNotFoundError`` when there is none.
    """
    path = Path(path)
    if path.is_file():
        return _read(path)
    if not path.is_dir():
        raise FileNotFoundError(f"no checkpoint at {path}")
    errors = []
    candidates = [path / n for n in (CHECKPOINT, f".{CHECKPOINT}.new", PREVIOUS) if (path / n).is_file()]
    best = None
    for c in candidates:
        try:
            ck = _read(c)
        except Exception as e:  # a torn or foreign file: try the next one
            errors.append(f"{c.name}: {e}")
            continue
        if best is None or ck.update > best.update:
            best = ck
    if not candidates:
        raise FileNotFoundError(f"no checkpoint in {path}")
    if best is None:
        raise FileNotFoundError(f"no readable checkpoint in {path}" + (f" ({'; '.join(errors)})" if errors else ""))
    if errors:
        warnings.warn(f"skipped unreadable checkpoint file(s) in {path}: {'; '.join(errors)}", stacklevel=2)
    return best


@dataclass(frozen=True)
class PolicyApply:
    """``apply_fn(params, carry, obs, reset) -> (carry, Beta, value)`` for one decision of a batch:
    obs float32[B, 3, 64, 64], reset bool[B]. Hashable (a static jit argument)."""

    network: policy.NetworkConfig

    def __call__(self, params, carry, obs, reset):
        return policy.step(policy.ActorCritic(self.network), params, carry, obs, reset)

    def initial_carry(self, batch: int = 1):
        return policy.initial_carry(self.network, batch)


def env_config_object(env_config: dict, env_factory: str = DEFAULT_ENV_FACTORY):
    """An ``EnvConfig`` for the default environment; the dict itself for a custom factory."""
    if env_factory != DEFAULT_ENV_FACTORY:
        return env_config
    from jaxplore.config import EnvConfig

    return config_from_dict(EnvConfig, env_config, strict=False)


def load_policy(path):
    """``(apply_fn, params, env_cfg)`` from a policy file, a checkpoint file, or a run folder.

    ``apply_fn`` is a ``PolicyApply`` (``apply_fn.initial_carry(B)`` gives the zero LSTM state);
    ``env_cfg`` is the ``EnvConfig`` the policy was trained in (a dict for a custom environment).
    """
    path = Path(path)
    if path.is_dir():
        path = path / POLICY if (path / POLICY).is_file() else load_checkpoint(path).path
    ck = _read(path)
    return PolicyApply(ck.train_cfg.network), ck.params, env_config_object(ck.env_config, ck.env_factory)
