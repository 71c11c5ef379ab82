"""Policy files for shipping: export from a run, explicit migration, and the generated YAML sidecar.

- ``export_policy(source, out)``: a strict policy file (``checkpoint.save_policy``) from a run
  folder, checkpoint or policy file, recording where it came from, plus its sidecar.
- ``migrate_policy(old, out, overrides)``: ``old`` read with ``migrate=True`` and written as a
  strict file whose ``migrations`` record the notes of exactly what was changed, plus its sidecar.
- ``write_policy_sidecar(path)``: ``<name>.yaml`` beside ``<name>.msgpack``, generated from the
  file's own metadata only (``sidecar_text``), so it always says what the file holds; a header
  comment says it is generated, by which command the file was written and from which run.
  ``jaxplore/policies/default.yaml`` is this file for the shipped policy (a test regenerates it).

``python -m train export-policy`` / ``migrate-policy`` / ``policy-sidecar`` drive these.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from jaxplore.files import write_atomic
from jaxplore.training import checkpoint

SIDECAR_COMMAND = "python -m train policy-sidecar"


def sidecar_path(path) -> Path:
    """The sidecar of policy file ``path``: the same name with ``.yaml``."""
    return Path(path).with_suffix(".yaml")


def _header(name: str, meta: dict) -> list[str]:
    prov = meta.get("provenance") or {}
    run = prov.get("run") or "not recorded in the file"
    lines = [
        f"# GENERATED from the metadata of {name} (jaxplore.training.write_policy_sidecar): do not edit.",
        "# A hand edit changes nothing the code loads and fails the test that regenerates this file;",
        f"# change the policy file instead, then: {SIDECAR_COMMAND} PATH/TO/{name}",
        f"# policy file written by: {prov.get('command') or 'training (jaxplore.training.run_training)'}",
        f"# from run: {run}" + (f" (update {meta.get('update')})" if meta.get("update") is not None else ""),
    ]
    for m in meta.get("migrations") or []:
        lines.append(
            f"# migrated from {m.get('from')} ({len(m.get('notes') or [])} "
            f"change(s), listed under migrations)"
        )
    return lines


class _SidecarDumper(yaml.SafeDumper):
    """Block style, but a list of plain values on one line (a clone's 142 training worlds, a
    network's layer sizes), so the sidecar stays short enough to read."""


def _represent_list(dumper: yaml.SafeDumper, items: list):
    flat = all(isinstance(x, (int, float, str, bool)) or x is None for x in items)
    return dumper.represent_sequence("tag:yaml.org,2002:seq", items, flow_style=flat and bool(items))


_SidecarDumper.add_representer(list, _represent_list)


def sidecar_text(path) -> str:
    """The YAML sidecar of policy (or checkpoint) file ``path``, from its metadata alone.

    Sections: ``format``, ``kind``, ``update``, ``versions``, ``provenance``, ``migrations``,
    ``env_factory``, ``env`` (the whole env config) and ``train`` (the whole training config,
    ``train.network`` the actor-critic's sizes). Deterministic: the same file gives the same text.
    """
    path = Path(path)
    meta = checkpoint.read_metadata(path)
    body = {
        "format": meta["format"],
        "kind": meta["kind"],
        "update": int(meta["update"]),
        "versions": meta.get("versions") or {},
        "provenance": meta.get("provenance") or {},
        "migrations": meta.get("migrations") or [],
        "env_factory": meta["env_factory"],
        "env": meta["env_config"],
        "train": meta["train_config"],
    }
    # No line wrapping: a note or a command stays on one line (greppable, diffable).
    style = dict(sort_keys=False, default_flow_style=False, allow_unicode=True, width=10_000)
    text = yaml.dump(body, Dumper=_SidecarDumper, **style)
    return "\n".join(_header(path.name, meta)) + "\n" + text


def write_policy_sidecar(path) -> Path:
    """Write ``sidecar_text(path)`` to ``sidecar_path(path)`` (atomically); returns its path."""
    out = sidecar_path(path)
    write_atomic(out, sidecar_text(path).encode())
    return out


def _run_of(ck: checkpoint.Checkpoint, source: Path) -> str | None:
    """The run a file came from: recorded in it, else the run folder it was read from."""
    if ck.provenance.get("run"):
        return ck.provenance["run"]
    return str(source) if source.is_dir() else None


def export_policy(source, out, *, command: str | None = None, run: str | None = None) -> tuple[Path, Path]:
    """Write the policy of ``source`` (run folder, checkpoint or policy file; read strictly) to
    ``out`` with its sidecar; returns ``(policy_path, sidecar_path)``.

    The new file's ``provenance`` records ``command``, ``run`` (default: the run recorded in the
    source, or the folder given), the source file and its update, the versions the source was
    written with and the source's own provenance (how a cloned policy was made, say); its
    ``migrations`` are the source's.
    """
    source = Path(source)
    ck = checkpoint.read_policy(source)
    return _write(ck, out, _provenance(ck, source, command, run), ck.migrations)


def migrate_policy(
    old, out, overrides: dict | None = None, *, command: str | None = None, run: str | None = None
):
    """Re-write ``old`` through ``load_policy(..., migrate=True)`` (``overrides``: fields whose
    true value is known, ``{"env.frontier.neighbourhood": 8}``) as a strict file ``out`` (may be
    ``old`` itself) with its sidecar. The file's ``migrations`` gain one record: ``from``, the old
    ``format`` and ``versions``, ``command`` and ``notes`` (every field converted, set, filled or
    dropped). Returns ``(policy_path, sidecar_path, notes)``.
    """
    old = Path(old)
    ck = checkpoint.read_policy(old, migrate=True, overrides=overrides)
    record = {
        "from": str(old),
        "from_format": ck.format,
        "from_versions": ck.versions or None,
        "command": command,
        "notes": list(ck.notes),
    }
    policy_path, side = _write(ck, out, _provenance(ck, old, command, run), [*ck.migrations, record])
    return policy_path, side, list(ck.notes)


def _provenance(ck: checkpoint.Checkpoint, source: Path, command, run) -> dict:
    return {
        "command": command,
        "run": run or _run_of(ck, source),
        "source": str(ck.path),
        "source_update": ck.update,
        "source_versions": ck.versions or None,
        "source_provenance": ck.provenance or None,
    }


def _write(ck: checkpoint.Checkpoint, out, provenance: dict, migrations: list) -> tuple[Path, Path]:
    out = Path(out)
    checkpoint.save_policy(out, ck.params, ck.train_cfg, ck.env_config, ck.env_factory, update=ck.update,
                           provenance=provenance, migrations=migrations)  # fmt: skip
    return out, write_policy_sidecar(out)
