"""``python -m train``: help, argument errors, runs killed (SIGKILL) or interrupted (SIGINT) then
resumed, and a run of the candidate scorer (``train.policy.kind=scorer``)."""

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
    for text in (
        "--config",
        "--mode",
        "--n-envs",
        "--updates",
        "--minutes",
        "--out",
        "--resume",
        "--overwrite",
        "--seed",
        "examples:",
        "exit status",
    ):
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


def _wait_for_row(proc: subprocess.Popen, train_csv: Path, update: int, timeout_s: float = 300.0) -> None:
    """Return once ``train_csv`` has the row of ``update`` (the run then holds there, see
    ``jaxplore.training.run.hold_at_update``); fail if the process ends or ``timeout_s`` passes."""
    deadline = time.time() + timeout_s
    while time.time() < deadline and proc.poll() is None:
        lines = train_csv.read_text().splitlines()[1:] if train_csv.is_file() else []
        if str(update) in [line.split(",", 1)[0] for line in lines]:
            return
        time.sleep(0.05)  # a poll of the file only: the run waits at the hold, however late this looks
    pytest.fail(f"no row for update {update} in {train_csv} (exit code {proc.poll()}, {timeout_s:.0f} s)")


@pytest.mark.slow
def test_killed_or_interrupted_then_resumed_ends_like_an_uninterrupted_run(tmp_path):
    """SIGKILL (no chance to save) and SIGINT (Ctrl-C: saves the last update, exit 130), both sent
    while the run holds after update 5 (the test seam ``JAXPLORE_TEST_HOLD_AT_UPDATE``), so the
    stop does not depend on how fast the machine is: the kill loses update 5 and resumes from the
    checkpoint of update 4 (dropping row 5 and redoing it), the interrupt saves update 5."""
    from jaxplore.training.compile_options import OPT_LEVEL_VARIABLE
    from jaxplore.training.run import HOLD_ENV

    env = dict(os.environ)
    env.pop(HOLD_ENV, None)
    # The suite's persistent compilation cache (inherited), every program in it: only the first process
    # compiles, and it finds the training programs of tests/test_training.py's toy runs there when that
    # file ran first (toy.yaml is their config; the same level-2 training compile as optimised_training).
    env.update(
        JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
        JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES="0",
        JAX_PLATFORMS="cpu",
        **{OPT_LEVEL_VARIABLE: "2"},
    )
    updates, hold_at = 10, 5
    base = [
        sys.executable,
        "-m",
        "train",
        "--config",
        "train/configs/toy.yaml",
        "--updates",
        str(updates),
        "--checkpoint-every",
        "2",
        "--eval-every",
        "0",
        "--no-progress",
        "--no-plot",
    ]
    quiet = dict(cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
    ref = subprocess.run(base + ["--out", str(tmp_path / "ref")], **quiet)
    assert ref.returncode == 0, ref.stderr[-2000:]

    for sig, code, expected_stop in ((signal.SIGKILL, -signal.SIGKILL, 4), (signal.SIGINT, 130, hold_at)):
        run = tmp_path / sig.name
        # An ignored SIGINT survives exec (a pytest-xdist worker ignores it), and Python then installs
        # no Ctrl-C handler in the child: start it with SIGINT handled here, as in a shell.
        ignored = signal.signal(signal.SIGINT, signal.default_int_handler)
        try:
            proc = subprocess.Popen(base + ["--out", str(run)], cwd=REPO, env={**env, HOLD_ENV: str(hold_at)},
                                    stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)  # fmt: skip
        finally:
            signal.signal(signal.SIGINT, ignored)
        try:
            _wait_for_row(proc, run / "train.csv", hold_at)
            os.kill(proc.pid, sig)
            _, err = proc.communicate(timeout=120)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        assert proc.returncode == code, err[-2000:]
        assert load_checkpoint(run).update == expected_stop
        rows = [int(r["update"]) for r in _rows(run / "train.csv")]
        assert rows == list(range(1, hold_at + 1))  # the run went no further than the hold

        # Resumed without the hold: from the last checkpoint to the end.
        resumed = subprocess.run(base + ["--out", str(run), "--resume"], **quiet)
        assert resumed.returncode == 0, resumed.stderr[-2000:]
        assert f"from update {expected_stop}" in resumed.stdout

        a, b = load_checkpoint(tmp_path / "ref"), load_checkpoint(run)
        assert a.update == b.update == updates
        for x, y in zip(jax.tree.leaves(a.params), jax.tree.leaves(b.params)):
            np.testing.assert_array_equal(x, y)
        ra, rb = _rows(tmp_path / "ref" / "train.csv"), _rows(run / "train.csv")
        assert [int(r["update"]) for r in rb] == list(range(1, updates + 1))
        assert [r["loss"] for r in ra] == [r["loss"] for r in rb]


def test_the_hold_seam_reads_a_positive_update_number():
    from jaxplore.training.run import HOLD_ENV, hold_at_update

    assert hold_at_update({}) is None and hold_at_update({HOLD_ENV: " "}) is None
    assert hold_at_update({HOLD_ENV: "7"}) == 7
    for bad in ("0", "-2", "five", "2.5"):
        with pytest.raises(ValueError, match=HOLD_ENV):
            hold_at_update({HOLD_ENV: bad})


def test_the_cli_trains_the_candidate_scorer(tmp_path, capsys, monkeypatch):
    """``--set train.policy.kind=scorer`` trains the scorer through the same command: its log has
    the chosen slot's probability in place of mean w, and the progress bar shows it."""
    monkeypatch.chdir(REPO)
    out = tmp_path / "scorer"
    sets = ["--set", "train.policy.kind=scorer", "--set", "train.n_envs=4"]
    argv = ["--config", "train/configs/toy.yaml", *sets, "--updates", "2", "--eval-every", "0"]
    argv += ["--out", str(out), "--no-plot"]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "p=" in err and "entropy=" in err and "w=" not in err
    rows = _rows(out / "train.csv")
    assert [int(r["update"]) for r in rows] == [1, 2]
    assert "mean_w" not in rows[0] and 0.0 < float(rows[0]["chosen_prob"]) <= 1.0
    assert load_checkpoint(out).train_cfg.policy.kind == "scorer"
    # The same command again would start afresh over this run: refused, naming the two ways on.
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "already holds a run" in err and "--resume" in err and "--overwrite" in err
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before
    (tmp_path / "a_file").write_text("mine")
    assert main([*argv[:-3], "--out", str(tmp_path / "a_file"), "--no-plot"]) == 2
    assert "is a file" in capsys.readouterr().err and (tmp_path / "a_file").read_text() == "mine"
    with pytest.raises(SystemExit) as exit_info:
        main([*argv, "--resume", "--overwrite"])
    assert exit_info.value.code == 2 and "exclude each other" in capsys.readouterr().err
