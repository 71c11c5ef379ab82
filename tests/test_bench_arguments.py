"""The benchmark scripts' bad input: a usage error naming the option (exit code 2), not a traceback
partway through a run. ``bench_sim`` is loaded in-process (its imports set nothing up);
``bench_explorer`` pins its process to one core when loaded, so it runs as a child process."""

from __future__ import annotations

import argparse
import importlib.util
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
    "argv,message",
    [
        (["--batches", "1,-1"], "--batches must be > 0, got -1"),
        (["--batches", "1,x"], "--batches must be comma-separated whole numbers"),
        (["--scans", "0"], "--scans must be > 0, got 0"),
    ],
)
def test_bench_sim_refuses_bad_sizes(argv, message, capsys):
    bench_sim = _script("bench_sim")
    with pytest.raises(SystemExit) as exit_info:
        bench_sim.main(argv)
    assert exit_info.value.code == 2 and message in capsys.readouterr().err


def test_bench_explorer_refuses_a_zero_resolution():
    child = subprocess.run(
        [sys.executable, str(REPO / "eval" / "bench_explorer.py"), "--resolutions", "0.2", "0"],
        capture_output=True, text=True, timeout=120, cwd=REPO,
    )  # fmt: skip
    assert child.returncode == 2 and "--resolutions must be > 0, got 0.0" in child.stderr, child.stderr[-500:]
