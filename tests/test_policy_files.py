"""Self-describing, strict policy files: metadata, strict refusal, explicit migration, the
generated sidecar, the export / migrate commands, and the shipped policy end to end."""

from __future__ import annotations

import importlib.metadata
import json
import re
import warnings
from pathlib import Path

import jax
import numpy as np
import optax
import pytest
import yaml
from flax import serialization

import jaxplore.config
from jaxplore import policy
from jaxplore.config import EnvConfig, FrontierConfig, SensorConfig
from jaxplore.policy import NetworkConfig
from jaxplore.study import learned
from jaxplore.training import checkpoint, policy_files
from jaxplore.training.checkpoint import (
    PolicyMigrationWarning,
    load_checkpoint,
    load_policy,
    package_versions,
    save_checkpoint,
    save_policy,
)
from jaxplore.training.config import TrainConfig, config_from_dict, config_to_dict

REPO = Path(__file__).resolve().parents[1]
NET = NetworkConfig(conv_features=(4, 4, 4, 4), skip_features=4, dense_features=16, lstm_features=16)
TRAIN = TrainConfig(n_envs=4, lr=3e-4, updates=10, network=NET)
ENV = EnvConfig(
    size_m=12.0, resolution_m=0.2, sensor=SensorConfig(decimation=4), frontier=FrontierConfig(neighbourhood=8)
)


@pytest.fixture(scope="module")
def params():
    return policy.init_params(jax.random.PRNGKey(3), NET)


@pytest.fixture
def policy_file(tmp_path, params):
    return save_policy(
        tmp_path / "p.msgpack", params, TRAIN, config_to_dict(ENV), update=7, provenance={"run": "runs/x"}
    )


def _edit(path: Path, out: Path, section: str, edit) -> Path:
    """Copy policy file ``path`` to ``out`` with ``edit(dict)`` applied to its ``section`` JSON
    (``env_config`` or ``train_config``): a file as an older or newer jaxplore would write it."""
    raw = serialization.msgpack_restore(path.read_bytes())
    data = json.loads(raw[section])
    edit(data)
    raw[section] = json.dumps(data)
    out.write_bytes(serialization.msgpack_serialize(raw))
    return out


def _old_file(policy_file: Path) -> Path:
    """Two fields missing (one env, one network) and two unknown (env, train)."""

    def env(d):
        del d["frontier"]["neighbourhood"]
        d["sensor"]["beam_width_deg"] = 0.5

    def train(d):
        del d["network"]["lstm_features"]
        d["baseline"] = "none"

    tmp = _edit(policy_file, policy_file.with_name("half.msgpack"), "env_config", env)
    return _edit(tmp, policy_file.with_name("old.msgpack"), "train_config", train)


MISSING = {"env.frontier.neighbourhood", "train.network.lstm_features"}
UNKNOWN = {"env.sensor.beam_width_deg", "train.baseline"}


def _leaves_equal(a, b) -> bool:
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    return len(la) == len(lb) and all(x.dtype == y.dtype and np.array_equal(x, y) for x, y in zip(la, lb))


def _paths(notes) -> set:
    return {n.split(":", 1)[0] for n in notes}


# ----------------------------------------------------------------------------- round trips


def test_policy_round_trip_keeps_params_configs_and_metadata(policy_file, params):
    apply_fn, loaded, env_cfg = lp = load_policy(policy_file)
    assert _leaves_equal(loaded, params)
    assert env_cfg == ENV and apply_fn.network == NET and lp.file.train_cfg == TRAIN
    ck = lp.file
    assert (ck.update, ck.kind, ck.format, ck.notes, ck.migrations) == (
        7,
        "policy",
        checkpoint.FORMAT,
        [],
        [],
    )
    assert ck.versions == {"jaxplore": importlib.metadata.version("jaxplore"), "jax": jax.__version__,
                           "flax": importlib.metadata.version("flax")}  # fmt: skip
    assert ck.provenance == {"run": "runs/x"}
    # The metadata are plain JSON inside the msgpack: any msgpack reader sees the whole configs.
    raw = serialization.msgpack_restore(policy_file.read_bytes())
    assert json.loads(raw["env_config"]) == json.loads(json.dumps(config_to_dict(ENV)))
    assert json.loads(raw["train_config"])["network"]["lstm_features"] == 16


def test_a_file_naming_the_environment_by_its_old_module_loads_and_builds_it(tmp_path, params):
    """Files written before the package was grouped (the shipped ones among them) name the default
    environment ``jaxplore.env:ExplorationEnv``: they load strictly, resume, and build today's env."""
    from jaxplore.sim.env import ExplorationEnv
    from jaxplore.training.run import check_resume_compatible, make_env

    legacy = "jaxplore.env:ExplorationEnv"
    assert checkpoint.DEFAULT_ENV_FACTORY == "jaxplore.sim.env:ExplorationEnv"
    env = {"size_m": 12.0, "resolution_m": 0.2}  # partial: filled from EnvConfig, as the default's is
    opt_state = optax.adam(1e-3).init(params)
    path = save_checkpoint(tmp_path, params=params, opt_state=opt_state, update=3, key=jax.random.PRNGKey(0),
                           train_cfg=TRAIN, env_config=env, env_factory=legacy)  # fmt: skip
    assert checkpoint.read_metadata(path)["env_factory"] == legacy  # the file is shown as it is
    ck = load_checkpoint(tmp_path)
    assert ck.env_factory == checkpoint.DEFAULT_ENV_FACTORY
    assert ck.env_config == config_to_dict(EnvConfig(size_m=12.0, resolution_m=0.2))
    check_resume_compatible(ck, ck.train_cfg, ck.env_config, legacy)
    built = make_env(legacy, ck.env_config)
    assert isinstance(built, ExplorationEnv) and built.cfg == EnvConfig(size_m=12.0, resolution_m=0.2)
    shipped = [checkpoint.read_metadata(learned.default_policy_path(t))["env_factory"] for t in SHIPPED]
    assert set(shipped) <= {legacy, checkpoint.DEFAULT_ENV_FACTORY}


def test_checkpoint_round_trip_carries_the_same_metadata(tmp_path, params):
    opt = optax.adam(1e-3)
    opt_state = opt.init(params)
    key = jax.random.PRNGKey(11)
    save_checkpoint(tmp_path, params=params, opt_state=opt_state, update=5, key=key, train_cfg=TRAIN,
                    env_config=config_to_dict(ENV))  # fmt: skip
    ck = load_checkpoint(tmp_path)
    assert ck.kind == "checkpoint" and ck.update == 5 and ck.train_cfg == TRAIN
    assert checkpoint.env_config_object(ck.env_config) == ENV
    assert ck.versions == package_versions() and ck.provenance == {"run": str(tmp_path)}
    assert _leaves_equal(ck.params, params)
    assert _leaves_equal(ck.restore_opt_state(opt_state), opt_state)
    np.testing.assert_array_equal(ck.restore_key(key), key)
    pol = load_policy(tmp_path)  # the run folder's policy.msgpack
    assert pol.file.kind == "policy" and pol.env_cfg == ENV and _leaves_equal(pol.params, params)


def test_a_partial_env_dict_is_stored_whole(tmp_path, params):
    # The environment was built from the defaults of the fields a caller left out: they are written.
    path = save_policy(tmp_path / "p.msgpack", params, TRAIN, {"size_m": 12.0, "frontier": {"k_max": 8}})
    env = load_policy(path).env_cfg
    assert env == EnvConfig(size_m=12.0, frontier=FrontierConfig(k_max=8))
    with pytest.raises(ValueError, match="no field"):
        save_policy(tmp_path / "q.msgpack", params, TRAIN, {"size_metres": 12.0})


def test_complete_format_1_file_still_loads(policy_file, tmp_path):
    raw = serialization.msgpack_restore(policy_file.read_bytes())
    for key in ("kind", "versions", "provenance", "migrations"):
        del raw[key]
    raw["format"] = "jaxplore-checkpoint/1"
    old = tmp_path / "v1.msgpack"
    old.write_bytes(serialization.msgpack_serialize(raw))
    ck = checkpoint.read_policy(old)
    assert ck.format == "jaxplore-checkpoint/1" and ck.kind == "policy" and ck.versions == {}
    assert checkpoint.env_config_object(ck.env_config) == ENV


# ------------------------------------------------------------------------ strict and migrate


def test_strict_loading_names_every_missing_and_unknown_field(policy_file):
    old = _old_file(policy_file)
    with pytest.raises(ValueError) as err:
        load_policy(old)
    msg = str(err.value)
    for name in MISSING | UNKNOWN:
        assert name in msg
    assert "missing field(s) env.frontier.neighbourhood, train.network.lstm_features" in msg
    assert "unknown field(s) env.sensor.beam_width_deg, train.baseline" in msg
    assert "python -m train migrate-policy" in msg and "migrate=True" in msg
    with pytest.raises(ValueError, match="env.frontier.neighbourhood"):
        learned.load_chooser(old)


def test_migrate_fills_drops_and_reports_exactly_those_fields(policy_file):
    old = _old_file(policy_file)
    with pytest.warns(PolicyMigrationWarning) as caught:
        lp = load_policy(old, migrate=True)
    assert _paths(lp.notes) == MISSING | UNKNOWN and len(lp.notes) == 4
    message = str(caught[0].message)
    assert all(name in message for name in MISSING | UNKNOWN)
    # Missing fields took today's defaults (not what the file was written with: 8 and 16).
    assert lp.env_cfg.frontier.neighbourhood == FrontierConfig().neighbourhood == 4
    assert lp.apply_fn.network.lstm_features == NetworkConfig().lstm_features
    assert lp.env_cfg.replace(frontier=ENV.frontier) == ENV  # nothing else changed
    # A known true value is supplied explicitly; the rest is as before.
    with pytest.warns(PolicyMigrationWarning):
        fixed = load_policy(
            old, migrate=True, overrides={"env.frontier.neighbourhood": 8, "train.network.lstm_features": 16}
        )
    assert fixed.env_cfg == ENV and fixed.apply_fn.network == NET
    assert [n for n in fixed.notes if "explicitly" in n] == [
        "env.frontier.neighbourhood: missing, set to 8 (given explicitly)",
        "train.network.lstm_features: missing, set to 16 (given explicitly)",
    ]
    # An override never contradicts a recorded value, and must name a real field.
    with pytest.raises(ValueError, match="records env.size_m = 12.0"):
        load_policy(old, migrate=True, overrides={"env.size_m": 20.0})
    with pytest.raises(ValueError, match="has no field 'neighborhood'"):
        load_policy(old, migrate=True, overrides={"env.frontier.neighborhood": 8})
    with pytest.raises(ValueError, match="migrate=True"):
        load_policy(old, overrides={"env.frontier.neighbourhood": 8})


def test_a_complete_file_migrates_with_no_notes(policy_file):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no PolicyMigrationWarning either
        lp = load_policy(policy_file, migrate=True)
    assert lp.notes == [] and lp.env_cfg == ENV


def test_migrate_runs_upgrade_env_dict_first(policy_file, monkeypatch):
    # A stand-in for the cell-count -> metres upgrade: it must see the file's own dict (before any
    # default is filled in) and its notes come first; the missing field is filled after it.
    seen = []

    def upgrade(env):
        seen.append(json.loads(json.dumps(env)))
        out = json.loads(json.dumps(env))
        out["frontier"]["k_max"] = out["frontier"].pop("old_slots")
        return out, ["frontier.old_slots = 12 -> frontier.k_max = 12"]

    monkeypatch.setattr(jaxplore.config, "upgrade_env_dict", upgrade)

    def make_old(d):
        d["frontier"]["old_slots"] = d["frontier"].pop("k_max")
        del d["frontier"]["neighbourhood"]

    old = _edit(policy_file, policy_file.with_name("cells.msgpack"), "env_config", make_old)
    with pytest.raises(
        ValueError, match=r"missing field\(s\) env.frontier.k_max, env.frontier.neighbourhood"
    ):
        load_policy(old)
    assert seen == []  # strict loading never upgrades
    with pytest.warns(PolicyMigrationWarning):
        lp = load_policy(old, migrate=True)
    assert (
        "neighbourhood" not in seen[0]["frontier"] and seen[0]["frontier"]["old_slots"] == ENV.frontier.k_max
    )
    assert lp.notes[0] == "env (upgrade_env_dict): frontier.old_slots = 12 -> frontier.k_max = 12"
    assert _paths(lp.notes[1:]) == {"env.frontier.neighbourhood"}
    assert lp.env_cfg.frontier.k_max == ENV.frontier.k_max


def test_resume_from_an_incomplete_checkpoint_is_refused(tmp_path, params, capsys):
    from train.__main__ import main

    run = tmp_path / "run"
    save_checkpoint(
        run,
        params=params,
        opt_state=optax.adam(1e-3).init(params),
        update=3,
        key=jax.random.PRNGKey(0),
        train_cfg=TRAIN,
        env_config=config_to_dict(ENV),
    )
    _edit(run / "checkpoint.msgpack", run / "checkpoint.msgpack", "train_config", lambda d: d.pop("gamma"))
    with pytest.raises(ValueError, match="train.gamma"):
        load_checkpoint(run)
    assert main(["--out", str(run), "--resume", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "missing field(s) train.gamma" in err and "cannot be resumed from a migrated checkpoint" in err


def test_cli_refuses_an_old_policy_unless_told_to_migrate(policy_file, capsys):
    from jaxplore import cli

    old = _old_file(policy_file)
    args = [
        "compare",
        "--techniques",
        "learned",
        "cost",
        "--reference",
        "cost",
        "--worlds",
        "1",
        "--policy",
        str(old),
    ]
    assert cli.main(args) == 2  # refused while loading, before any episode runs
    assert (
        "missing field(s) env.frontier.neighbourhood, train.network.lstm_features" in capsys.readouterr().err
    )
    cfg = cli.env_config(12.0, 0.2, 4)
    with pytest.raises(ValueError, match="env.sensor.beam_width_deg"):
        cli._techniques(["learned"], cfg, str(old))
    with pytest.warns(PolicyMigrationWarning, match="train.baseline"):
        choosers = cli._techniques(["learned", "cost"], cfg, str(old), migrate_policy=True)
    assert set(choosers) == {"learned", "cost"}


# ------------------------------------------------------------------ commands and the sidecar


def test_migrate_policy_command_records_its_notes(policy_file, capsys):
    from train.__main__ import main

    old = _old_file(policy_file)
    new = old.with_name("new.msgpack")
    with pytest.warns(PolicyMigrationWarning):
        code = main(["migrate-policy", str(old), "--out", str(new), "--set", "env.frontier.neighbourhood=8"])
    assert code == 0
    ck = checkpoint.read_policy(new)  # strict: the new file is complete
    assert ck.env_config == json.loads(json.dumps(config_to_dict(ENV)))
    [record] = ck.migrations
    assert record["from"] == str(old) and record["from_versions"] == package_versions()
    assert (
        record["command"]
        == f"python -m train migrate-policy {old} --out {new} --set env.frontier.neighbourhood=8"
    )
    assert _paths(record["notes"]) == MISSING | UNKNOWN
    assert "env.frontier.neighbourhood: missing, set to 8 (given explicitly)" in record["notes"]
    assert ck.provenance["run"] == "runs/x" and ck.provenance["source_update"] == 7 and ck.update == 7
    assert _leaves_equal(ck.params, load_policy(policy_file).params)
    out = capsys.readouterr().out
    assert "4 change(s)" in out and str(new.with_suffix(".yaml")) in out
    side = yaml.safe_load(new.with_suffix(".yaml").read_text())
    assert side["migrations"][0]["notes"] == record["notes"] and side["env"]["frontier"]["neighbourhood"] == 8


def test_export_policy_writes_a_strict_file_and_its_sidecar(tmp_path, params, capsys):
    from train.__main__ import main

    run = tmp_path / "run"
    save_checkpoint(
        run,
        params=params,
        opt_state=optax.adam(1e-3).init(params),
        update=9,
        key=jax.random.PRNGKey(0),
        train_cfg=TRAIN,
        env_config=config_to_dict(ENV),
    )
    out = tmp_path / "ship" / "default.msgpack"
    assert main(["export-policy", str(run), "--out", str(out)]) == 0
    ck = checkpoint.read_policy(out)
    assert ck.provenance["run"] == str(run) and ck.provenance["source"] == str(run / "policy.msgpack")
    assert ck.provenance["command"] == f"python -m train export-policy {run} --out {out}" and ck.update == 9
    assert _leaves_equal(ck.params, params) and checkpoint.env_config_object(ck.env_config) == ENV
    text = out.with_suffix(".yaml").read_text()
    assert text == policy_files.sidecar_text(out)
    header = [line for line in text.splitlines() if line.startswith("#")]
    assert "GENERATED" in header[0] and "do not edit" in header[0]
    assert any(f"written by: python -m train export-policy {run}" in line for line in header)
    assert any(f"from run: {run} (update 9)" in line for line in header)
    data = yaml.safe_load(text)
    assert data["env"] == json.loads(json.dumps(config_to_dict(ENV)))
    assert data["train"] == json.loads(json.dumps(config_to_dict(TRAIN)))
    assert data["versions"] == package_versions() and data["update"] == 9
    # Exported again, the file keeps how its source was made (a clone's command, labels, worlds).
    again = tmp_path / "again.msgpack"
    assert main(["export-policy", str(out), "--out", str(again)]) == 0
    assert checkpoint.read_policy(again).provenance["source_provenance"] == ck.provenance
    # An old file is refused by export (strict) with the names of the fields.
    old = _old_file(out)
    assert main(["export-policy", str(old), "--out", str(tmp_path / "x.msgpack")]) == 2
    assert "env.frontier.neighbourhood" in capsys.readouterr().err


def test_version_falls_back_to_pyproject(monkeypatch):
    def not_installed(name):
        raise importlib.metadata.PackageNotFoundError(name)

    monkeypatch.setattr(importlib.metadata, "version", not_installed)
    expected = re.search(r'^version\s*=\s*"([^"]+)"', (REPO / "pyproject.toml").read_text(), re.M).group(1)
    assert checkpoint.jaxplore_version() == expected


# --------------------------------------------------------------------------- the shipped policy


SHIPPED = {
    # technique: (the config that reproduces its shipped file, its run folder, the policy kind)
    "learned": ("shipped.yaml", "default_run", "weight"),
    "learned_scorer": ("scorer40.yaml", "scorer_run", "scorer"),
}


@pytest.mark.parametrize("technique", sorted(SHIPPED))
def test_shipped_sidecar_is_generated_from_the_shipped_file(technique):
    path = learned.default_policy_path(technique)
    committed = path.with_suffix(".yaml").read_text()
    assert committed == policy_files.sidecar_text(path), (
        f"{path.with_suffix('.yaml')} differs from what its policy file generates: do not edit it by hand; "
        f"run `python -m train policy-sidecar {path}`"
    )


def test_every_learned_technique_ships_a_policy():
    from jaxplore.study.baselines import POLICY_TECHNIQUES

    assert set(POLICY_TECHNIQUES) == set(SHIPPED)


@pytest.mark.parametrize("technique", sorted(SHIPPED))
def test_shipped_policy_loads_strictly_and_its_config_is_committed(technique):
    """Each shipped policy is a file of today's format (no migration) of its technique's kind, and its
    train/configs file builds exactly the env and training config it records (its update count
    included); its run folder ends at the same update with the same env."""
    config_name, run_name, kind = SHIPPED[technique]
    path = learned.default_policy_path(technique)
    lp = load_policy(path)
    assert lp.file.migrations == [] and lp.file.train_cfg.policy.kind == kind
    shipped = yaml.safe_load((REPO / "train" / "configs" / config_name).read_text())
    env = config_from_dict(EnvConfig, shipped["env"], strict=True)
    assert env == lp.env_cfg
    assert config_from_dict(TrainConfig, shipped["train"], strict=True) == lp.file.train_cfg.replace(
        minutes=None, updates=lp.file.update
    )
    run = REPO / "jaxplore" / "policies" / run_name
    summary = json.loads((run / "summary.json").read_text())
    assert summary["update"] == lp.file.update == shipped["train"]["updates"]
    assert (
        yaml.safe_load((run / "config.yaml").read_text())["env"]
        == yaml.safe_load(path.with_suffix(".yaml").read_text())["env"]
    )
    rows = (run / "train.csv").read_text().splitlines()
    assert int(rows[-1].split(",")[0]) == lp.file.update and len(rows) == lp.file.update + 1


def test_shipped_scorer_is_the_clone_its_run_folder_records():
    """The shipped scorer is the candidate-oracle clone of the A2C-trained scorer in its run folder:
    the file's recorded cloning names exactly the worlds of ``clone/clone.json``'s split and of
    ``clone/labels.csv``, the command with the settings that file records, and it keeps the A2C
    run's configs; its parameters differ from the A2C run's own file, which load as a scorer too."""
    path = learned.default_policy_path("learned_scorer")
    run = REPO / "jaxplore" / "policies" / "scorer_run"
    shipped, prior = load_policy(path), load_policy(run / "policy.msgpack")
    cloning = shipped.file.provenance["source_provenance"]
    record = json.loads((run / "clone" / "clone.json").read_text())
    label_seeds = [int(line.split(",")[0]) for line in (run / "clone" / "labels.csv").read_text().split()[1:]]
    assert sorted(cloning["worlds"]) == sorted(record["train_seeds"] + record["val_seeds"]) == label_seeds
    settings = record["config"]
    for flag, key in (("--target", "target"), ("--weighting", "weighting"), ("--select", "select")):
        assert f"{flag} {settings[key]}" in cloning["command"]
    assert float(re.search(r"--lr (\S+)", cloning["command"]).group(1)) == settings["lr"]
    assert shipped.file.train_cfg == prior.file.train_cfg and shipped.env_cfg == prior.env_cfg
    assert prior.file.train_cfg.policy.kind == "scorer" and prior.file.update == shipped.file.update
    pairs = zip(jax.tree.leaves(shipped.params), jax.tree.leaves(prior.params))
    assert any(not np.array_equal(a, b) for a, b in pairs)


def _house() -> np.ndarray:
    """bool[60, 60] occupied: a 12 x 12 m building at 0.2 m (outer walls, a wall at x = 6 m with a
    door, a wall at y = 6 m on each side with a door): four rooms."""
    occ = np.zeros((60, 60), bool)
    occ[:2, :] = occ[-2:, :] = occ[:, :2] = occ[:, -2:] = True
    occ[:, 29:31] = True
    occ[26:34, 29:31] = False
    occ[29:31, :29] = occ[29:31, 31:] = True
    occ[29:31, 10:16] = occ[29:31, 44:50] = False
    return occ


def _scan(occ: np.ndarray, known: np.ndarray, x: float, y: float, res: float, range_m: float = 5.6) -> None:
    """Mark known (in place) every cell within ``range_m`` of (x, y) m whose centre the robot sees
    (no occupied cell other than itself on the straight line, 80 samples) and the first obstacle
    cell on every line that is blocked. A plain numpy sensor,
    independent of ``jaxplore.sim.lidar``."""
    rows, cols = np.mgrid[0 : occ.shape[0], 0 : occ.shape[1]]
    cx, cy = (cols + 0.5) * res, (rows + 0.5) * res
    near = np.nonzero(np.hypot(cx - x, cy - y) <= range_m)
    t = np.linspace(0.0, 1.0, 80)[None, :]
    pr = np.floor((y + (cy[near][:, None] - y) * t) / res).astype(int)
    pc = np.floor((x + (cx[near][:, None] - x) * t) / res).astype(int)
    blocked = occ[pr, pc] & ~((pr == near[0][:, None]) & (pc == near[1][:, None]))
    seen = ~blocked.any(axis=1)
    known[near[0][seen], near[1][seen]] = True
    # A beam aimed past an obstacle ends in the first obstacle cell it meets, and maps it (so a
    # wall seen at a grazing angle becomes known, as with a real laser).
    hit = blocked.any(axis=1)
    first = np.argmax(blocked, axis=1)
    known[pr[hit, first[hit]], pc[hit, first[hit]]] = True


def _jaxplore(args: list[str]) -> None:
    """Run the ``jaxplore`` command line in this process (the same ``cli.main`` the console script
    calls), so ``scale`` reuses ``compare``'s compiled episode of ``learned``."""
    from jaxplore import cli

    assert cli.main(args) == 0


def test_shipped_policy_explores_in_compare_scale_and_the_explorer(tmp_path):
    """The shipped files, loaded strictly, drive ``learned`` (and ``learned_scorer``) through
    ``jaxplore compare``, ``learned`` through ``jaxplore scale``, and both through the robot-side
    ``Explorer`` at a small size: they explore, and they beat ``random`` on the normalised objective."""
    from jaxplore.bridge import Pose2D
    from jaxplore.bridge.explorer import Explorer, ExplorerConfig

    small = ["--resolution", "0.2", "--max-decisions", "8", "--victims", "2", "--batch", "2"]
    _jaxplore(["compare", "--techniques", *SHIPPED, "random", "--reference", "learned", "--worlds", "2",
               "--size", "12", "--seed-start", "1120000", "--bootstrap", "100", "--out", str(tmp_path / "c"),
               *small])  # fmt: skip
    episodes = json.loads((tmp_path / "c" / "results.json").read_text())["episodes"]
    for technique in SHIPPED:
        for ep in episodes[technique]:
            assert ep["final_coverage"] >= ep["coverage"][0] + 0.3, (technique, ep["coverage"])
        # Eight decisions see more than half of a 12 m building (the policies make short trips).
        assert np.mean([ep["final_coverage"] for ep in episodes[technique]]) >= 0.5, technique
    objective = {t: np.mean([ep["normalised_objective"] for ep in eps]) for t, eps in episodes.items()}
    assert min(objective["learned"], objective["learned_scorer"]) > objective["random"], objective

    # scale on the same two worlds (its seeds are --seed-start + 10,000 x size): the same episodes.
    _jaxplore(["scale", "--sizes", "12", "--worlds", "2", "--technique", "learned", "--seed-start", "1000000",
               "--out", str(tmp_path / "s"), *small])  # fmt: skip
    [row] = json.loads((tmp_path / "s" / "scale.json").read_text())["rows"]
    assert row["final_coverage"] == pytest.approx(
        np.mean([ep["final_coverage"] for ep in episodes["learned"]]), abs=1e-6
    )

    # The Explorer in a four-room house with a numpy sensor: every goal is known free floor, and
    # a few decisions see most of the house.
    for technique in SHIPPED:
        _explore_the_house(Explorer(ExplorerConfig(technique=technique, bucket_cells=64)), technique, Pose2D)


def _explore_the_house(explorer, technique: str, pose_type) -> None:
    res, occ = 0.2, _house()
    known = np.zeros_like(occ)
    x, y = 1.5, 1.5
    _scan(occ, known, x, y, res)
    start = (known & ~occ).sum() / (~occ).sum()
    for _ in range(5):
        codes = np.where(known, np.where(occ, 100, 0), -1).astype(np.int8)
        d = explorer.decide(codes, res, (0.0, 0.0, 0.0), pose_type(x, y, 0.0))
        assert not d.done, technique
        if technique == "learned":
            assert d.reason == "learned policy" and 0.0 < d.w < 1.0
        else:
            assert d.reason == "learned scorer" and 0.0 < d.chosen_prob <= 1.0 and d.entropy >= 0.0
        r, c = int(d.goal.y // res), int(d.goal.x // res)
        assert known[r, c] and not occ[r, c]
        x, y = d.goal.x, d.goal.y
        _scan(occ, known, x, y, res)
    coverage = (known & ~occ).sum() / (~occ).sum()
    assert start < 0.3 and coverage > start + 0.4, (technique, start, coverage)
