"""The benchmark scripts' bad input: a usage error naming the option (exit code 2), not a traceback
partway through a run. ``bench_sim`` and ``bench_training`` are loaded in-process (their imports set
nothing up); ``bench_explorer`` pins its process to one core when loaded, so it runs as a child
process. And ``bench_sim --devices 2`` against one device: the same scans, the same cells known."""

from __future__ import annotations

import argparse
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _script(name: str):
    spec = importlib.util.spec_from_file_location(name, REPO / "eval" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


harness = _script("harness")


def test_require_positive_names_the_first_bad_option(capsys):
    p = argparse.ArgumentParser(prog="bench")
    harness.require_positive(p, batches=[1, 16], scans=4)  # all fine: returns
    with pytest.raises(SystemExit) as exit_info:
        harness.require_positive(p, batches=[1, 16, 0, -2], scans=4)
    assert exit_info.value.code == 2
    assert "--batches must be > 0, got 0" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        harness.require_positive(p, batches=[1], numpy_scans=-1.5)
    assert "--numpy-scans must be > 0, got -1.5" in capsys.readouterr().err


@pytest.mark.parametrize(
    "script,argv,message",
    [
        ("bench_sim", ["--batches", "1,-1"], "--batches must be > 0, got -1"),
        ("bench_sim", ["--batches", "1,x"], "--batches must be comma-separated whole numbers"),
        ("bench_sim", ["--scans", "0"], "--scans must be > 0, got 0"),
        ("bench_sim", ["--devices", "0"], "--devices must be > 0, got 0"),
        ("bench_training", ["--devices", "1", "0"], "--devices must be > 0, got 0"),
        ("bench_training", ["--threads", "0"], "--threads must be > 0, got 0"),
        ("bench_training", ["--updates", "1"], "--updates must be at least 2"),
    ],
)
def test_bench_scripts_refuse_bad_sizes(script, argv, message, capsys):
    with pytest.raises(SystemExit) as exit_info:
        _script(script).main(argv)
    assert exit_info.value.code == 2 and message in capsys.readouterr().err


def test_bench_explorer_refuses_a_zero_resolution():
    child = subprocess.run(
        [sys.executable, str(REPO / "eval" / "bench_explorer.py"), "--resolutions", "0.2", "0"],
        capture_output=True, text=True, timeout=120, cwd=REPO,
    )  # fmt: skip
    assert child.returncode == 2 and "--resolutions must be > 0, got 0.0" in child.stderr, child.stderr[-500:]


def test_bench_sim_refuses_more_devices_than_there_are():
    with pytest.raises(SystemExit, match="--devices 3: only 1 devices"):
        _script("bench_sim").main(["--quick", "--devices", "3"])


@pytest.mark.slow
def test_bench_sim_on_two_devices_integrates_the_same_scans_as_on_one(tmp_path):
    """``--quick`` in this process (one device) and with ``--devices 2`` in a child process (the host
    device count is fixed when jax starts): batch 16 is split over the two devices there, batch 1
    runs on one, and in every row each environment made the same cells known as on one device (the
    poses depend on the seed and the batch only), the fused path as many as scan-then-integrate."""
    bench_sim = _script("bench_sim")
    one, two = tmp_path / "one.json", tmp_path / "two.json"
    bench_sim.main(["--quick", "--out", str(one)])
    child = subprocess.run(
        [sys.executable, str(REPO / "eval" / "bench_sim.py"), "--quick", "--devices", "2", "--out", str(two)],
        capture_output=True, text=True, timeout=600, cwd=REPO,
    )  # fmt: skip
    assert child.returncode == 0, child.stderr[-2000:]
    runs = {n: json.loads(p.read_text()) for n, p in ((1, one), (2, two))}
    assert runs[1]["devices"] == 1 and runs[2]["devices"] == 2
    rows = {
        n: {(path, r["batch"]): r for path, rs in run["jax"].items() for r in rs} for n, run in runs.items()
    }
    assert set(rows[1]) == set(rows[2]) == {(p, b) for p in ("fused", "composed") for b in (1, 16)}
    for (path, batch), row in rows[2].items():
        assert row["devices"] == (2 if batch == 16 else 1) and row["scans_per_s"] > 0
        assert len(row["cells_known"]) == batch and min(row["cells_known"]) > 0
        assert row["cells_known"] == rows[1][(path, batch)]["cells_known"], (path, batch)
    for n in (1, 2):
        assert rows[n][("fused", 16)]["cells_known"] == rows[n][("composed", 16)]["cells_known"]
