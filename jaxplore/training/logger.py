"""Training logs: a CSV per run (and TensorBoard event files when ``tensorboardX`` is installed),
and the PNG of the training curves.

Files in the run folder:

- ``train.csv``: one row per logged update (``update`` first; losses, entropy, mean w, episode
  reward / distance / coverage of the episodes that ended in that rollout, throughput; A3C adds the
  ``thread`` that made the update).
- ``test_agent.csv``: one row per test-agent episode (``update``, ``world``, ``reward``,
  ``distance`` m, ``coverage``, ``decisions``), the data of the paper's Fig. 4.
- ``tb/``: TensorBoard event files (only with ``tensorboardX``, the ``tensorboard`` extra): every
  numeric column of ``train.csv`` as ``train/<column>`` at its update, and the test agent's mean
  ``reward``, ``distance``, ``coverage`` and ``decisions`` per evaluation as ``test_agent/<name>``;
  ``tensorboard --logdir runs`` shows them.
- ``curves.png``: ``plot_curves``.

On resume, rows past the checkpoint's update are dropped first (they are recomputed), so a resumed
run's logs equal an uninterrupted run's.
"""

from __future__ import annotations

import csv
import math
import time
from pathlib import Path

TRAIN_CSV = "train.csv"
TEST_CSV = "test_agent.csv"
CURVES_PNG = "curves.png"
TENSORBOARD_DIR = "tb"
TEST_SCALARS = ("reward", "distance", "coverage", "decisions")

TRAIN_FIELDS = [
    "update", "wall_s", "decisions", "thread", "loss", "policy_loss", "value_loss", "entropy",
    "advantage", "mean_value", "mean_w", "grad_norm", "replay_error", "valid_fraction", "episodes",
    "ep_reward", "ep_distance", "ep_coverage", "decisions_per_s", "updates_per_s",
]  # fmt: skip
SCORER_TRAIN_FIELDS = [("chosen_prob" if f == "mean_w" else f) for f in TRAIN_FIELDS]
"""The candidate scorer's train.csv columns: ``chosen_prob`` (the mean probability of the slot it
chose) in place of the w-policy's ``mean_w``; its policy entropy is ``entropy`` as for w."""
TEST_FIELDS = ["update", "wall_s", "world", "reward", "distance", "coverage", "decisions"]


def _truncate_csv(path: Path, fields: list[str], max_update: int) -> None:
    if not path.is_file():
        return
    with open(path, newline="") as f:
        rows = [
            r
            for r in csv.DictReader(f)
            if _as_int(r.get("update")) is not None and _as_int(r["update"]) <= max_update
        ]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)


def _as_int(x):
    try:
        return int(float(x))
    except (TypeError, ValueError):
        return None


def _fmt(v):
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.6g}"
    return v


class RunLogger:
    """Appends rows to the run's CSV files (flushed at once) and, if available, TensorBoard."""

    def __init__(
        self, run_dir, resume_update: int | None = None, tensorboard: bool = True, train_fields=TRAIN_FIELDS
    ):
        """``train_fields``: the train.csv columns (``TRAIN_FIELDS``, or ``SCORER_TRAIN_FIELDS``)."""
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.train_path = self.run_dir / TRAIN_CSV
        self.test_path = self.run_dir / TEST_CSV
        if resume_update is None:
            for p in (self.train_path, self.test_path):
                p.unlink(missing_ok=True)
        else:
            _truncate_csv(self.train_path, train_fields, resume_update)
            _truncate_csv(self.test_path, TEST_FIELDS, resume_update)
        self._train = self._open(self.train_path, train_fields)
        self._test = self._open(self.test_path, TEST_FIELDS)
        self.tb = None
        if tensorboard:
            try:
                from tensorboardX import SummaryWriter
            except ImportError:  # an optional extra: pip install -e ".[tensorboard]"
                pass
            else:
                # On resume, TensorBoard drops the events past the checkpoint (purge_step), as the CSVs do.
                purge = None if resume_update is None else resume_update + 1
                # A file of its own per writer: two writers started in the same second would share
                # tensorboardX's default name (time and host), and the second would truncate the first.
                self.tb = SummaryWriter(
                    str(self.run_dir / TENSORBOARD_DIR),
                    purge_step=purge,
                    filename_suffix=f".{time.time_ns()}",
                )

    @staticmethod
    def _open(path: Path, fields):
        new = not path.is_file() or path.stat().st_size == 0
        f = open(path, "a", newline="")
        w = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
        if new:
            w.writeheader()
            f.flush()
        return f, w

    def log_train(self, row: dict) -> None:
        f, w = self._train
        w.writerow({k: _fmt(v) for k, v in row.items()})
        f.flush()
        if self.tb is not None:
            for k, v in row.items():
                if k not in ("update", "thread") and isinstance(v, (int, float)) and not math.isnan(v):
                    self.tb.add_scalar(f"train/{k}", v, int(row["update"]))

    def log_test(self, rows: list[dict]) -> None:
        f, w = self._test
        for row in rows:
            w.writerow({k: _fmt(v) for k, v in row.items()})
        f.flush()
        if self.tb is not None and rows:
            u = int(rows[0]["update"])
            for k in TEST_SCALARS:
                self.tb.add_scalar(f"test_agent/{k}", sum(r[k] for r in rows) / len(rows), u)
            self.tb.flush()

    def close(self) -> None:
        for f, _ in (self._train, self._test):
            f.close()
        if self.tb is not None:
            self.tb.close()


def read_csv(path) -> dict[str, list[float]]:
    """Columns of a log CSV as float lists (empty cells are NaN)."""
    cols: dict[str, list[float]] = {}
    path = Path(path)
    if not path.is_file():
        return cols
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            for k, v in row.items():
                try:
                    x = float(v) if v not in ("", None) else math.nan
                except ValueError:
                    x = math.nan
                cols.setdefault(k, []).append(x)
    return cols


def _smooth(y, n):
    import numpy as np

    y = np.asarray(y, float)
    if n <= 1 or y.size < n:
        return y
    out = np.full_like(y, np.nan)
    ok = ~np.isnan(y)
    c = np.convolve(np.where(ok, y, 0.0), np.ones(n), "same")
    k = np.convolve(ok.astype(float), np.ones(n), "same")
    np.divide(c, k, out=out, where=k > 0)
    return out


def plot_curves(run_dir) -> Path:
    """Write ``curves.png``: episode reward, losses, mean w / entropy, and the test agent's reward
    and distance per evaluation (the paper's Fig. 4). Returns its path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    run_dir = Path(run_dir)
    tr = read_csv(run_dir / TRAIN_CSV)
    te = read_csv(run_dir / TEST_CSV)
    fig, axes = plt.subplots(2, 2, figsize=(11, 7))
    u = np.asarray(tr.get("update", []))
    n = max(1, len(u) // 50)
    ax = axes[0, 0]
    if len(u):
        ax.plot(u, tr["ep_reward"], ".", alpha=0.25, ms=3, color="C0")
        ax.plot(u, _smooth(tr["ep_reward"], n), color="C0", label="episode reward (eq. 6)")
    ax.set(xlabel="update", ylabel="reward", title="training episodes")
    ax.legend(loc="lower right") if len(u) else None
    ax = axes[0, 1]
    for i, k in enumerate(("loss", "policy_loss", "value_loss")):
        if k in tr:
            ax.plot(u, _smooth(tr[k], n), label=k, color=f"C{i}")
    ax.set(xlabel="update", title="losses")
    ax.legend() if len(u) else None
    ax = axes[1, 0]
    action, label = ("mean_w", "mean w") if "mean_w" in tr else ("chosen_prob", "chosen slot's probability")
    if len(u):
        ax.plot(u, _smooth(tr[action], n), label=label, color="C2")
        ax2 = ax.twinx()
        ax2.plot(u, _smooth(tr["entropy"], n), label="entropy", color="C3")
        ax2.set_ylabel("entropy", color="C3")
    ax.set(xlabel="update", ylabel=label, title="policy")
    ax = axes[1, 1]
    if te.get("update"):
        tu = np.asarray(te["update"])
        keys = np.unique(tu)
        r = [np.nanmean(np.asarray(te["reward"])[tu == k]) for k in keys]
        d = [np.nanmean(np.asarray(te["distance"])[tu == k]) for k in keys]
        ax.plot(keys, r, "o-", color="C0", label="reward")
        ax.set_ylabel("reward", color="C0")
        ax2 = ax.twinx()
        ax2.plot(keys, d, "s-", color="C1", label="distance")
        ax2.set_ylabel("distance (m)", color="C1")
    ax.set(xlabel="update", title="test agent (fixed worlds, deterministic)")
    fig.tight_layout()
    out = run_dir / CURVES_PNG
    tmp = run_dir / f".{CURVES_PNG}.tmp.png"
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(out)
    return out
