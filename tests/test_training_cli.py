"""``python -m train``: help, argument errors, and runs killed (SIGKILL) or interrupted (SIGINT) then resumed."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pytest

from jaxplore.training.checkpoint import load_checkpoint

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
from train.__main__ import main  # noqa: E402


def test_help_is_complete(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--help"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    for text in ("--config", "--mode", "--n-envs", "--updates", "--minutes", "--out", "--resume", "--seed", "examples:", "exit status"):
        assert text in out


@pytest.mark.parametrize(
    "argv,message",
    [
        (["--config", "no/such/file.yaml"], "not found"),
        (["--config", "train/configs/toy.yaml", "--set", "train.learning_rate=1"], "no field"),
        (["--config", "train/configs/toy.yaml", "--set", "nonsense"], "SECTION.FIELD=VALUE"),
        (["--config", "train/configs/toy.yaml", "--n-envs", "0"], "n_envs"),
        (["--out", "no/such/run", "--resume"], "no checkpoint"),
        (["--env-factory", "no_such_module:make"], "cannot import"),
    ],
)
def test_bad_arguments_exit_2_with_a_message(argv, message, capsys, monkeypatch):
    monkeypatch.chdir(REPO)
    assert main(argv) == 2
    assert message in capsys.readouterr().err


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
def test_killed_or_interrupted_then_resumed_ends_like_an_uninterrupted_run(tmp_path):
    """SIGKILL (no chance to save) and SIGINT (Ctrl-C: saves the last update, exit 130)."""
    env = dict(os.environ)
    # One persistent compilation cache for the three processes: only the first one compiles.
    env.update(
        JAX_COMPILATION_CACHE_DIR=str(tmp_path / "jax-cache"),
        JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
        JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES="0",
        JAX_PLATFORMS="cpu",
    )
    updates = 40
    base = [sys.executable, "-m", "train", "--config", "train/configs/toy.yaml", "--updates", str(updates),
            "--checkpoint-every", "2", "--eval-every", "0", "--set", "train.n_envs=8", "--no-progress", "--no-plot"]  # fmt: skip
    ref = subprocess.run(base + ["--out", str(tmp_path / "ref")], cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
    assert ref.returncode == 0, ref.stderr[-2000:]

    for sig, code in ((signal.SIGKILL, -signal.SIGKILL), (signal.SIGINT, 130)):
        run = tmp_path / sig.name
        # An ignored SIGINT survives exec (a pytest-xdist worker ignores it), and Python then installs
        # no Ctrl-C handler in the child: start it with SIGINT handled here, as in a shell.
        ignored = signal.signal(signal.SIGINT, signal.default_int_handler)
        try:
            proc = subprocess.Popen(base + ["--out", str(run)], cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        finally:
            signal.signal(signal.SIGINT, ignored)
        deadline = time.time() + 300
        try:
            while time.time() < deadline and proc.poll() is None:
                try:
                    if load_checkpoint(run).update >= 4:
                        break
                except (FileNotFoundError, ValueError):
                    pass
                time.sleep(0.01)
            assert proc.poll() is None, "the run finished before it could be stopped"
            os.kill(proc.pid, sig)
            proc.wait(timeout=120)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        assert proc.returncode == code, proc.stderr.read()[-2000:]
        at_stop = load_checkpoint(run).update
        assert 4 <= at_stop < updates

        resumed = subprocess.run(base + ["--out", str(run), "--resume"], cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
        assert resumed.returncode == 0, resumed.stderr[-2000:]
        assert f"from update {at_stop}" in resumed.stdout

        a, b = load_checkpoint(tmp_path / "ref"), load_checkpoint(run)
        assert a.update == b.update == updates
        for x, y in zip(jax.tree.leaves(a.params), jax.tree.leaves(b.params)):
            np.testing.assert_array_equal(x, y)
        ra, rb = _rows(tmp_path / "ref" / "train.csv"), _rows(run / "train.csv")
        assert [int(r["update"]) for r in rb] == list(range(1, updates + 1))
        assert [r["loss"] for r in ra] == [r["loss"] for r in rb]
