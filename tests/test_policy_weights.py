"""eval/policy_weights.py: the spread of a policy's w, on hand-worked episodes."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("policy_weights", REPO / "eval" / "policy_weights.py")
policy_weights = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(policy_weights)


def test_weight_summary_reads_only_the_decisions_taken():
    # Episode 0: w 0.2, 0.4 (then padding); episode 1: w 0.6, 0.6, 0.9.
    w = np.array([[0.2, 0.4, 9.0, 9.0], [0.6, 0.6, 0.9, 9.0]])
    s = policy_weights.weight_summary(w, np.array([2, 3]))
    assert s["decisions"] == 5
    assert s["mean"] == pytest.approx(2.7 / 5)
    assert s["std_all"] == pytest.approx(np.std([0.2, 0.4, 0.6, 0.6, 0.9]))
    assert s["mean_std_within_episode"] == pytest.approx((0.1 + np.std([0.6, 0.6, 0.9])) / 2)
    assert s["std_of_episode_means"] == pytest.approx(np.std([0.3, 0.7]))
    assert s["share_above_0_75"] == pytest.approx(0.2) and s["share_below_0_5"] == pytest.approx(0.4)
    assert s["quantiles_5_25_50_75_95"][2] == pytest.approx(0.6)
