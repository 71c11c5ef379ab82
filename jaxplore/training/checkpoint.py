"""Self-describing, atomically written training checkpoints and policy files; strict loading.

A run folder holds:

- ``checkpoint.msgpack``: everything to resume: parameters, optimiser state, update count, the
  learner key, (A2C with ``exact_resume``) the environments' and LSTM's state, and the metadata
  below.
- ``checkpoint.prev.msgpack``: the checkpoint before it (the last good one if the newest is lost).
- ``policy.msgpack``: parameters and the metadata only (what evaluation and the robot bridge need).

Metadata (every file; JSON strings inside the msgpack, so any msgpack reader can show them):
``format``, ``kind`` (``"checkpoint"`` or ``"policy"``), ``update``, ``env_factory``,
``env_config`` (the whole environment config: every field, for the default factory), ``train_config``
(the whole ``TrainConfig``, its ``network`` the actor-critic's sizes), ``versions`` (the jaxplore,
jax and flax versions that wrote the file), ``provenance`` (the run, and the command that wrote the
file when it was not training) and ``migrations`` (one record per explicit migration the file went
through, with the notes of what it changed; empty for a file training wrote).

Strict loading. ``load_policy`` and ``load_checkpoint`` refuse a file whose env (default factory)
or training config lacks a field this jaxplore has, or has one it does not know: a ``ValueError``
names every such field (``env.frontier.neighbourhood``) and says how to migrate. Loading it anyway
would give the missing fields today's defaults, which may build another environment than the one
the policy learned in. ``migrate=True`` is the explicit migration: the env dict goes through
``jaxplore.config.upgrade_env_dict`` (old cell-count fields to metres), then ``overrides`` supply
fields whose true value is known, then any field still missing gets today's default and unknown
ones are dropped; every change is a note (``Checkpoint.notes``, a ``PolicyMigrationWarning``).
``python -m train migrate-policy`` writes such a load into a new file that records the notes.
One documented exception, not a migration: a training config without ``policy`` (every file
written before the candidate scorer, all of them w-policies) is read as the w-policy
(``config.IMPLIED_WHEN_ABSENT``), strictly and with no note; a partial ``policy`` is refused.

Both policy kinds (``TrainConfig.policy.kind``) are stored the same way; ``load_policy`` returns
a ``PolicyApply`` for the w-policy and a ``ScorerApply`` for the candidate scorer.

Every file is written to a temporary file in the same folder, flushed to disk, then moved into
place with ``os.replace``, so a run killed at any moment (even by SIGKILL) leaves a complete file.
Parameters are stored as a nested dict (readable by ``flax.serialization.msgpack_restore`` alone);
the optimiser and runner state as a flat list of leaves, restored against a template of the same
structure.
"""

from __future__ import annotations

import copy
import dataclasses
import importlib.metadata
import json
import os
import typing
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import flax
import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization

from jaxplore import policy, scorer
from jaxplore.files import write_atomic
from jaxplore.training.config import (
    IMPLIED_WHEN_ABSENT,
    TrainConfig,
    _dataclass_in,
    complete_config_dict,
    config_dict_mismatch,
    config_from_dict,
    config_to_dict,
)

FORMAT = "jaxplore-checkpoint/2"
READABLE_FORMATS = ("jaxplore-checkpoint/1", FORMAT)
"""Formats ``load_*`` read: /1 files have no versions, provenance nor migrations (their configs
are checked all the same)."""
CHECKPOINT = "checkpoint.msgpack"
PREVIOUS = "checkpoint.prev.msgpack"
STAGED = f".{CHECKPOINT}.new"  # the new checkpoint before the previous one is rotated out
POLICY = "policy.msgpack"
DEFAULT_ENV_FACTORY = "jaxplore.sim.env:ExplorationEnv"
# The default environment's name before the package was grouped into sim/, study/ and soft/
# (jaxplore 0.2): files written then, the shipped policies among them, still load and resume.
LEGACY_ENV_FACTORIES = {"jaxplore.env:ExplorationEnv": DEFAULT_ENV_FACTORY}
_JSON_KEYS = ("env_config", "train_config", "versions", "provenance", "migrations")


def canonical_env_factory(env_factory: str) -> str:
    """Today's name of an env factory (``"module:attr"``): a legacy name of the default environment
    becomes ``DEFAULT_ENV_FACTORY``; any other name is returned as it is."""
    return LEGACY_ENV_FACTORIES.get(env_factory, env_factory)


class PolicyMigrationWarning(UserWarning):
    """A file was loaded with ``migrate=True`` and changed; the message names every change."""


def jaxplore_version() -> str:
    """The installed jaxplore's version; the repository's ``pyproject.toml`` one when it is not
    installed (a source checkout on ``PYTHONPATH``); ``"unknown"`` when neither is found."""
    try:
        return importlib.metadata.version("jaxplore")
    except importlib.metadata.PackageNotFoundError:
        pass
    import tomllib

    try:
        text = (Path(__file__).resolve().parents[2] / "pyproject.toml").read_text()
        return str(tomllib.loads(text)["project"]["version"])
    except (OSError, KeyError, ValueError):  # no file, no [project] version, or bad TOML
        return "unknown"


def package_versions() -> dict:
    """``{"jaxplore", "jax", "flax"}`` versions of this process (what a file is written with)."""
    return {"jaxplore": jaxplore_version(), "jax": jax.__version__, "flax": flax.__version__}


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


def _env_schema(env_factory: str):
    """The config class of the environment's dict (``EnvConfig``), or None for a custom factory
    (whose dict has no schema here: it is stored and returned as it is)."""
    if canonical_env_factory(env_factory) != DEFAULT_ENV_FACTORY:
        return None
    from jaxplore.config import EnvConfig

    return EnvConfig


def _whole_env_config(env_config: dict, env_factory: str) -> dict:
    """The env dict with every field (JSON-ready), as the environment was built from it: a
    missing field is the default ``ExplorationEnv(config_from_dict(...))`` used; an unknown one
    is an error."""
    schema = _env_schema(env_factory)
    if schema is None:
        return json.loads(json.dumps(env_config or {}))
    return json.loads(json.dumps(config_to_dict(config_from_dict(schema, env_config))))


def _meta(
    train_cfg: TrainConfig, env_config: dict, env_factory: str, *, kind: str, provenance=None, migrations=None
) -> dict:
    return {
        "format": FORMAT,
        "kind": kind,
        "train_config": json.dumps(config_to_dict(train_cfg)),
        "env_config": json.dumps(_whole_env_config(env_config, env_factory)),
        "env_factory": env_factory,
        "versions": json.dumps(package_versions()),
        "provenance": json.dumps(provenance or {}),
        "migrations": json.dumps(list(migrations or [])),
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
    ``policy.msgpack`` in ``run_dir``; returns the checkpoint path. Both record ``run_dir`` as
    the run they came from."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    provenance = {"run": str(run_dir)}
    meta = _meta(train_cfg, env_config, env_factory, kind="checkpoint", provenance=provenance)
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
    tmp = run_dir / STAGED
    write_atomic(tmp, data)
    if path.exists():
        os.replace(path, run_dir / PREVIOUS)
    os.replace(tmp, path)
    save_policy(
        run_dir / POLICY, params, train_cfg, env_config, env_factory, update=update, provenance=provenance
    )
    return path


def save_policy(
    path,
    params,
    train_cfg: TrainConfig,
    env_config: dict,
    env_factory: str = DEFAULT_ENV_FACTORY,
    update: int = 0,
    *,
    provenance: dict | None = None,
    migrations: list | None = None,
) -> Path:
    """Write a parameters-and-metadata file (no optimiser state): what ``load_policy`` reads.

    ``env_config`` is stored whole (the default factory's missing fields as the defaults the
    environment was built with); ``provenance`` (``run``, ``command``, ...) and ``migrations``
    (the records of ``python -m train migrate-policy``) are stored as given.
    """
    blob = {
        **_meta(
            train_cfg, env_config, env_factory, kind="policy", provenance=provenance, migrations=migrations
        )
    }
    blob["update"] = int(update)
    blob["params"] = jax.tree.map(np.asarray, serialization.to_state_dict(params))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, serialization.msgpack_serialize(blob))
    return path


@dataclass
class Checkpoint:
    """A checkpoint or policy file as read from disk; ``restore_*`` put arrays back into the
    run's structures.

    ``env_config`` is the JSON dict the environment is built from (every field, for the default
    factory); ``notes`` what this load changed (``migrate=True``; empty otherwise);
    ``migrations`` the migrations recorded in the file itself.
    """

    path: Path
    update: int
    params: Any  # nested dict of arrays (flax params)
    train_cfg: TrainConfig
    env_config: dict
    env_factory: str
    raw: dict
    format: str = FORMAT
    kind: str = "checkpoint"
    versions: dict = field(default_factory=dict)
    provenance: dict = field(default_factory=dict)
    migrations: list = field(default_factory=list)
    notes: list = field(default_factory=list)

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


def _parse(path: Path) -> dict:
    """The raw msgpack dict of a jaxplore file; ValueError for a foreign or damaged one."""
    raw = serialization.msgpack_restore(Path(path).read_bytes())
    fmt = raw.get("format") if isinstance(raw, dict) else None
    if fmt not in READABLE_FORMATS:
        raise ValueError(
            f"{path} is not a jaxplore checkpoint or policy file (format {fmt!r}; this jaxplore reads "
            f"{', '.join(READABLE_FORMATS)})"
        )
    for key in ("env_config", "train_config", "params"):
        if key not in raw:
            raise ValueError(f"{path}: no {key!r} in the file")
    return raw


def _kind(raw: dict) -> str:
    """``"checkpoint"`` or ``"policy"`` (a /1 file has no ``kind``: only checkpoints hold an optimiser)."""
    return raw.get("kind") or ("checkpoint" if "opt_state" in raw else "policy")


def read_metadata(path) -> dict:
    """The metadata of a policy or checkpoint file, JSON fields decoded, without the arrays and
    without any check of the configs (what ``write_policy_sidecar`` shows)."""
    raw = _parse(Path(path))
    meta = {k: v for k, v in raw.items() if k not in ("params", "opt_state", "key", "runner", "extra")}
    for key in _JSON_KEYS:
        if key in meta:
            meta[key] = json.loads(meta[key])
    meta["kind"] = _kind(raw)
    meta.setdefault("env_factory", DEFAULT_ENV_FACTORY)
    meta.setdefault("update", 0)
    return meta


def _schema_at(cls, keys: list[str], path: str) -> None:
    """ValueError unless ``keys`` name a field of config class ``cls`` (nested configs walked)."""
    for i, key in enumerate(keys):
        if cls is None or not dataclasses.is_dataclass(cls):
            raise ValueError(f"{path}: {'.'.join(keys[:i])} is not a section")
        names = [f.name for f in dataclasses.fields(cls)]
        if key not in names:
            raise ValueError(f"{path}: {cls.__name__} has no field {key!r}; known: {', '.join(names)}")
        cls = _dataclass_in(typing.get_type_hints(cls)[key])


def _apply_overrides(sections: dict, schemas: dict, overrides: dict) -> list[str]:
    """Set each ``"section.a.b": value`` of ``overrides`` in ``sections`` (in place); only a field
    the file lacks may be set (a value it records is never contradicted). Returns the notes."""
    notes = []
    for path, value in overrides.items():
        section, *keys = str(path).split(".")
        if section not in sections or not keys:
            raise ValueError(f"override {path!r}: expected SECTION.FIELD with SECTION env or train")
        if schemas[section] is not None:
            _schema_at(schemas[section], keys, path)
        target = sections[section]
        for part in keys[:-1]:
            target = target.setdefault(part, {})
            if not isinstance(target, dict):
                raise ValueError(f"override {path!r}: {part} is not a section in the file")
        if keys[-1] in target:
            if target[keys[-1]] != value:
                raise ValueError(f"override {path}={value!r}: the file records "
                                 f"{path} = {target[keys[-1]]!r}; a migration only "
                                 f"supplies fields the file lacks")  # fmt: skip
            continue
        target[keys[-1]] = copy.deepcopy(value)
        notes.append(f"{path}: missing, set to {json.dumps(value)} (given explicitly)")
    return notes


def _upgrade_env(env: dict, path: Path) -> tuple[dict, list[str]]:
    """The env dict through ``jaxplore.config.upgrade_env_dict`` (old cell counts to metres), and
    its notes marked as the upgrade's."""
    from jaxplore.config import upgrade_env_dict

    try:
        upgraded, notes = upgrade_env_dict(env)
    except ValueError as e:
        raise ValueError(f"{path}: cannot migrate its env config: {e}") from e
    return upgraded, [f"env (upgrade_env_dict): {n}" for n in notes]


def _strict_message(path: Path, kind: str, versions: dict, missing: list, unknown: list) -> str:
    parts = []
    if missing:
        parts.append(f"missing field(s) {', '.join(missing)}")
    if unknown:
        parts.append(f"unknown field(s) {', '.join(unknown)}")
    writer = f"jaxplore {versions['jaxplore']}" if versions.get("jaxplore") else "an older jaxplore"
    how = (
        f"Migrate it explicitly: `python -m train migrate-policy {path} --out NEW.msgpack [--set "
        f"env.FIELD=VALUE ...]` (give with --set every missing field whose true value you know; the rest get "
        f"today's defaults, unknown ones are dropped, and the new file records every change), or load it "
        f"with load_policy(path, migrate=True) / load_checkpoint(path, migrate=True)."
    )
    if kind == "checkpoint":
        how += " A training run cannot be resumed from a migrated checkpoint (--resume is strict)."
    return (
        f"{path} was written by {writer} and its configuration does not match this jaxplore "
        f"({jaxplore_version()}): {'; '.join(parts)}. Loading it with today's defaults could build another "
        f"environment than the one the policy learned in. {how}"
    )


def _configs(
    raw: dict, path: Path, migrate: bool, overrides: dict | None
) -> tuple[TrainConfig, dict, list[str]]:
    """``(train_cfg, env_config, notes)`` of a parsed file, strictly or through the migration."""
    factory = canonical_env_factory(raw.get("env_factory", DEFAULT_ENV_FACTORY))
    sections = {"env": json.loads(raw["env_config"]), "train": json.loads(raw["train_config"])}
    if isinstance(sections["train"], dict):
        sections["train"] = _implied(sections["train"])
    schemas = {"env": _env_schema(factory), "train": TrainConfig}
    notes: list[str] = []
    if overrides and not migrate:
        raise ValueError("overrides are part of a migration: pass migrate=True")
    if migrate:
        if schemas["env"] is not None:
            sections["env"], up = _upgrade_env(sections["env"], path)
            notes += up
        notes += _apply_overrides(sections, schemas, dict(overrides or {}))
    missing, unknown = [], []
    for name, schema in schemas.items():
        if schema is None:
            continue
        if migrate:
            sections[name], filled = complete_config_dict(schema, sections[name], name)
            notes += filled
        else:
            m, u = config_dict_mismatch(schema, sections[name], name)
            missing, unknown = missing + m, unknown + u
    if missing or unknown:
        versions = json.loads(raw.get("versions") or "{}")
        raise ValueError(_strict_message(path, _kind(raw), versions, missing, unknown))
    try:
        train_cfg = config_from_dict(TrainConfig, sections["train"])
        env_config = _whole_env_config(sections["env"], factory)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{path}: {e}") from e
    return train_cfg, env_config, notes


def _implied(train: dict) -> dict:
    """The stored training dict with each field of ``IMPLIED_WHEN_ABSENT`` it lacks set to what
    its absence means, completed with that section's defaults (a file from before the field)."""
    out = dict(train)
    for name, implied in IMPLIED_WHEN_ABSENT.items():
        if name not in out:
            cls = _dataclass_in(typing.get_type_hints(TrainConfig)[name])
            out[name] = config_to_dict(config_from_dict(cls, implied))
    return out


def _checkpoint(raw: dict, path: Path, migrate: bool = False, overrides: dict | None = None) -> Checkpoint:
    train_cfg, env_config, notes = _configs(raw, path, migrate, overrides)
    if notes:
        warnings.warn(
            f"{path} migrated ({len(notes)} change(s)): " + "; ".join(notes),
            PolicyMigrationWarning,
            stacklevel=3,
        )
    return Checkpoint(
        path=Path(path),
        update=int(raw.get("update", 0)),
        params=jax.tree.map(jnp.asarray, raw["params"]),
        train_cfg=train_cfg,
        env_config=env_config,
        env_factory=canonical_env_factory(raw.get("env_factory", DEFAULT_ENV_FACTORY)),
        raw=raw,
        format=raw["format"],
        kind=_kind(raw),
        versions=json.loads(raw.get("versions") or "{}"),
        provenance=json.loads(raw.get("provenance") or "{}"),
        migrations=json.loads(raw.get("migrations") or "[]"),
        notes=notes,
    )


def _read(path: Path, migrate: bool = False, overrides: dict | None = None) -> Checkpoint:
    return _checkpoint(_parse(path), Path(path), migrate, overrides)


def load_checkpoint(path, migrate: bool = False, overrides: dict | None = None) -> Checkpoint:
    """Read a checkpoint (or policy) file, or the newest good checkpoint of a run folder.

    In a folder, a damaged or foreign ``checkpoint.msgpack`` falls back to
    ``checkpoint.prev.msgpack`` with a warning. Raises ``FileNotFoundError`` when there is none,
    and ``ValueError`` (naming every field) when the newest readable file's configuration lacks
    fields or has unknown ones, unless ``migrate=True`` (see the module docstring; ``overrides``,
    ``{"env.frontier.neighbourhood": 8}``, supplies missing fields whose true value is known).
    """
    path = Path(path)
    if path.is_file():
        return _read(path, migrate, overrides)
    if not path.is_dir():
        raise FileNotFoundError(f"no checkpoint at {path}")
    errors = []
    candidates = [path / n for n in (CHECKPOINT, STAGED, PREVIOUS) if (path / n).is_file()]
    best = None
    for c in candidates:
        try:
            raw = _parse(c)
            update = int(raw.get("update", 0))
        except Exception as e:  # a torn or foreign file: try the next one
            errors.append(f"{c.name}: {e}")
            continue
        if best is None or update > best[0]:
            best = (update, c, raw)
    if not candidates:
        raise FileNotFoundError(f"no checkpoint in {path}")
    if best is None:
        raise FileNotFoundError(
            f"no readable checkpoint in {path}" + (f" ({'; '.join(errors)})" if errors else "")
        )
    if errors:
        warnings.warn(f"skipped unreadable checkpoint file(s) in {path}: {'; '.join(errors)}", stacklevel=2)
    return _checkpoint(best[2], best[1], migrate, overrides)


@dataclass(frozen=True)
class PolicyApply:
    """``apply_fn(params, carry, obs, reset) -> (carry, Beta, value)`` for one decision of a batch:
    obs float32[B, 3, 64, 64], reset bool[B]. Hashable (a static jit argument)."""

    network: policy.NetworkConfig
    kind = "weight"

    def __call__(self, params, carry, obs, reset):
        return policy.step(policy.ActorCritic(self.network), params, carry, obs, reset)

    def initial_carry(self, batch: int = 1):
        return policy.initial_carry(self.network, batch)


@dataclass(frozen=True)
class ScorerApply:
    """``apply_fn(params, carry, obs, reset, features, valid) -> (carry, Categorical, value)`` for
    one decision of a batch of the candidate scorer: obs float32[B, 3, 64, 64], reset bool[B],
    features float32[B, K, F] (``scorer.candidate_features``), valid bool[B, K]. Hashable."""

    cfg: scorer.ScorerConfig
    kind = "scorer"

    def __call__(self, params, carry, obs, reset, features, valid):
        return scorer.step(scorer.CandidateScorer(self.cfg), params, carry, obs, reset, features, valid)

    def initial_carry(self, batch: int = 1):
        return scorer.initial_carry(self.cfg, batch)


def apply_of(train_cfg: TrainConfig) -> PolicyApply | ScorerApply:
    """The one-decision apply function of the policy ``train_cfg`` trains (``policy.kind``)."""
    if train_cfg.policy.kind == "scorer":
        return ScorerApply(train_cfg.scorer)
    return PolicyApply(train_cfg.network)


def env_config_object(env_config: dict, env_factory: str = DEFAULT_ENV_FACTORY):
    """An ``EnvConfig`` for the default environment (unknown fields are an error); the dict
    itself for a custom factory."""
    schema = _env_schema(env_factory)
    if schema is None:
        return env_config
    return config_from_dict(schema, env_config)


@dataclass(frozen=True, eq=False)
class LoadedPolicy:
    """What ``load_policy`` returns: unpacks as ``apply_fn, params, env_cfg``; ``file`` is the
    ``Checkpoint`` read, ``notes`` what a ``migrate=True`` load changed (empty otherwise)."""

    apply_fn: PolicyApply | ScorerApply
    params: Any
    env_cfg: Any
    file: Checkpoint

    def __iter__(self):
        return iter((self.apply_fn, self.params, self.env_cfg))

    def __getitem__(self, i):
        return (self.apply_fn, self.params, self.env_cfg)[i]

    def __len__(self) -> int:
        return 3

    @property
    def notes(self) -> list:
        return self.file.notes


def policy_file_path(path) -> Path:
    """The file ``load_policy(path)`` reads: ``path`` itself, or a run folder's ``policy.msgpack``
    (its newest good checkpoint when there is none)."""
    path = Path(path)
    if path.is_dir():
        return path / POLICY if (path / POLICY).is_file() else load_checkpoint(path).path
    return path


def read_policy(path, migrate: bool = False, overrides: dict | None = None) -> Checkpoint:
    """The ``Checkpoint`` of a policy file, a checkpoint file, or a run folder, read strictly
    (``migrate=False``) or through the explicit migration; see ``load_policy``."""
    path = Path(path)
    if path.is_dir() and not (path / POLICY).is_file():
        return load_checkpoint(path, migrate, overrides)
    return _read(policy_file_path(path), migrate, overrides)


def load_policy(path, migrate: bool = False, overrides: dict | None = None) -> LoadedPolicy:
    """``(apply_fn, params, env_cfg)`` from a policy file, a checkpoint file, or a run folder.

    ``apply_fn`` is a ``PolicyApply`` for the w-policy, a ``ScorerApply`` for the candidate scorer
    (``apply_fn.kind`` says which; ``apply_fn.initial_carry(B)`` gives the zero LSTM state);
    ``env_cfg`` is the ``EnvConfig`` the policy was trained in (a dict for a custom environment).

    Strict by default: a file whose env or training config (network included) lacks fields of
    this jaxplore, or has fields it does not know, raises ``ValueError`` naming every one.
    ``migrate=True`` loads it through the explicit migration (module docstring): the result's
    ``.notes`` list exactly what was changed, and a ``PolicyMigrationWarning`` names them.
    """
    ck = read_policy(path, migrate, overrides)
    return LoadedPolicy(
        apply_of(ck.train_cfg), ck.params, env_config_object(ck.env_config, ck.env_factory), ck
    )
