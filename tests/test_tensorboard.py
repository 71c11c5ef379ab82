"""TensorBoard event files beside the CSVs: the same scalars, read back with an independent reader
of the TFRecord format (length, masked CRC, Event protobuf), and purged on resume as the CSVs are."""

from __future__ import annotations

import csv
import struct

import pytest

pytest.importorskip("tensorboardX")
from tensorboardX.proto import event_pb2  # noqa: E402

from jaxplore.training.logger import RunLogger  # noqa: E402


def read_scalars(run_dir) -> dict[str, dict[int, float]]:
    """``{tag: {step: value}}`` of every event file under ``run_dir/tb``, in file order (a later
    value of a step wins, as TensorBoard shows it); a purge event drops the steps at and after it."""
    out: dict[str, dict[int, float]] = {}
    for path in sorted((run_dir / "tb").glob("events.out.tfevents.*")):
        data = path.read_bytes()
        i = 0
        while i < len(data):
            (length,) = struct.unpack("<Q", data[i : i + 8])
            event = event_pb2.Event.FromString(data[i + 12 : i + 12 + length])
            i += 12 + length + 4
            if event.HasField("session_log") and event.session_log.status == event_pb2.SessionLog.START:
                for steps in out.values():  # purge_step writes a START at the purge step
                    for s in [s for s in steps if s >= event.step]:
                        del steps[s]
            for value in event.summary.value:
                out.setdefault(value.tag, {})[int(event.step)] = value.simple_value
    return out


def _train_row(update: int) -> dict:
    return {
        "update": update,
        "wall_s": 1.5 * update,
        "loss": 0.25 / update,
        "mean_w": 0.5 + 0.01 * update,
        "ep_reward": float("nan") if update == 2 else 0.7 + 0.001 * update,
    }


def test_event_files_hold_the_csv_scalars_and_the_test_agent_means(tmp_path):
    log = RunLogger(tmp_path)
    for u in (1, 2, 3):
        log.log_train(_train_row(u))
    log.log_test(
        [
            {
                "update": 3,
                "wall_s": 4.0,
                "world": w,
                "reward": r,
                "distance": d,
                "coverage": 0.9,
                "decisions": n,
            }
            for w, r, d, n in ((0, 0.6, 100.0, 20), (1, 0.8, 300.0, 40))
        ]
    )
    log.close()
    tb = read_scalars(tmp_path)
    with open(tmp_path / "train.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    for row in rows:
        u = int(row["update"])
        for key in ("wall_s", "loss", "mean_w"):
            assert tb[f"train/{key}"][u] == pytest.approx(float(row[key]), rel=1e-6)
    assert sorted(tb["train/ep_reward"]) == [1, 3]  # a NaN (no episode ended) is not plotted
    assert tb["test_agent/reward"] == {3: pytest.approx(0.7)}
    assert tb["test_agent/distance"] == {3: pytest.approx(200.0)}
    assert tb["test_agent/decisions"] == {3: pytest.approx(30.0)}


def test_resume_drops_the_events_past_the_checkpoint(tmp_path):
    log = RunLogger(tmp_path)
    for u in (1, 2, 3, 4):
        log.log_train(_train_row(u))
    log.close()
    # The run crashed after update 4 with its checkpoint at 2: updates 3 and 4 are recomputed.
    log = RunLogger(tmp_path, resume_update=2)
    log.log_train({**_train_row(3), "loss": 9.0})
    log.close()
    tb = read_scalars(tmp_path)
    assert tb["train/loss"] == {1: pytest.approx(0.25), 2: pytest.approx(0.125), 3: pytest.approx(9.0)}
    with open(tmp_path / "train.csv", newline="") as f:
        assert [r["update"] for r in csv.DictReader(f)] == ["1", "2", "3"]


def test_no_event_files_when_asked_for_none(tmp_path):
    log = RunLogger(tmp_path, tensorboard=False)
    log.log_train(_train_row(1))
    log.close()
    assert not (tmp_path / "tb").exists()
