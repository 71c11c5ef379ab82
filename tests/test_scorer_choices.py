"""eval/scorer_choices.py: the scorer's choices beside the filter-layer rules', on a tiny scorer file.

One untrained scorer (``test_train_scorer``'s network and policy sizes) in one ``TINY`` world for a
few decisions: the figure and the JSON are written, the logged probabilities are a distribution
over the valid slots whose mode is the chosen slot, every rule's slot is the filter layer's
choice recomputed here in numpy from the logged distances and gains, and the agreement fractions
are fractions. A w-policy file and a missing file are refused before anything is compiled.
"""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

from jaxplore import policy, scorer
from jaxplore.training.checkpoint import save_policy
from jaxplore.training.config import TrainConfig, config_to_dict
from test_train_scorer import NET, POLICY
from tiny_configs import TINY

REPO = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("scorer_choices", REPO / "eval" / "scorer_choices.py")
scorer_choices = importlib.util.module_from_spec(_spec)
sys.modules["scorer_choices"] = scorer_choices  # its dataclass looks its module up there
_spec.loader.exec_module(scorer_choices)

DECISIONS = 5
AT = (0.15, 0.45, 0.75)


def filter_layer_slot(slots, distance, gain, w: float) -> int:
    """The paper's filter layer over the valid candidates alone (plain numpy, float32): the slot of the
    lowest ``w d / max d + (1 - w)(1 - g / max g)`` (a largest value of 0 leaves its term at 0), the
    lowest slot on a tie."""
    d, g, w = np.asarray(distance, np.float32), np.asarray(gain, np.float32), np.float32(w)
    d_norm = d / d.max() if d.max() > 0 else np.zeros_like(d)
    g_norm = g / g.max() if g.max() > 0 else np.zeros_like(g)
    cost = w * d_norm + (np.float32(1) - w) * (np.float32(1) - g_norm)
    return int(slots[int(np.argmin(cost))])


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """The script run on a fresh scorer file in world 1,000,000 for at most ``DECISIONS`` decisions."""
    tmp = tmp_path_factory.mktemp("scorer_choices")
    cfg = TrainConfig(network=NET, policy=POLICY)
    params = scorer.init_params(jax.random.PRNGKey(1), cfg.scorer)
    path = save_policy(tmp / "scorer.msgpack", params, cfg, config_to_dict(TINY), update=3)
    out = tmp / "out"
    argv = [
        "--policy",
        str(path),
        "--max-decisions",
        str(DECISIONS),
        "--out",
        str(out),
        "--at",
        *map(str, AT),
    ]
    assert scorer_choices.main(argv) == 0
    return out, json.loads((out / "scorer_choices.json").read_text())


def test_writes_the_figure_and_the_json(written):
    out, summary = written
    assert (out / "scorer_choices.png").stat().st_size > 10_000
    assert summary["policy_update"] == 3 and summary["seed"] == 1_000_000
    n = summary["agreement"]["decisions"]
    assert 1 <= n <= DECISIONS
    assert [m["decision"] for m in summary["moments"]] == scorer_choices.moment_indices(n, AT)


def test_probabilities_are_a_distribution_whose_mode_is_chosen(written):
    for m in written[1]["moments"]:
        p = np.asarray(m["probabilities"])
        assert len(m["valid_slots"]) == len(p) >= 1 and np.all(p >= 0)
        assert p.sum() == pytest.approx(1.0, abs=1e-5)
        assert m["chosen_slot"] == m["valid_slots"][int(np.argmax(p))]
        assert m["chosen_probability"] == pytest.approx(p.max())
        assert 0.0 <= m["entropy_nats"] == pytest.approx(-np.sum(p * np.log(p)), abs=1e-4)


def test_rule_slots_are_the_filter_layer_recomputed(written):
    summary = written[1]
    weights = summary["rule_weights"]
    assert weights == {
        "cost": 1.0,
        "utility": 0.0,
        "hybrid_75_25": 0.75,
        "hybrid_50_50": 0.5,
        "hybrid_25_75": 0.25,
    }
    for m in summary["moments"]:
        assert set(m["rule_slots"]) == set(weights)
        for name, w in weights.items():
            expected = filter_layer_slot(m["valid_slots"], m["distance_m"], m["gain_cells"], w)
            assert m["rule_slots"][name] == expected, (m["decision"], name)


def test_agreement_fractions_are_fractions(written):
    agree = written[1]["agreement"]
    assert 0 <= agree["contested_decisions"] <= agree["decisions"]
    for label in ("all", "contested"):
        for name, fraction in agree[label].items():
            if agree["contested_decisions"] or label == "all":
                assert 0.0 <= fraction <= 1.0, (label, name)
        # Agreeing with some rule is at least as common as agreeing with any one of them.
        assert agree[label]["any"] >= max(v for k, v in agree[label].items() if k != "any") - 1e-12
    # Each fraction counts whole decisions.
    for fraction in agree["all"].values():
        assert fraction * agree["decisions"] == pytest.approx(round(fraction * agree["decisions"]))


def test_refuses_a_w_policy_file_and_a_missing_one(tmp_path):
    params = policy.init_params(jax.random.PRNGKey(3), NET)
    path = save_policy(tmp_path / "w.msgpack", params, TrainConfig(network=NET), config_to_dict(TINY))
    with pytest.raises(ValueError, match="w-policy file"):
        scorer_choices.main(["--policy", str(path), "--out", str(tmp_path / "out")])
    with pytest.raises(ValueError, match="no policy file at .*nothere.msgpack"):
        scorer_choices.main(["--policy", str(tmp_path / "nothere.msgpack")])
    assert not (tmp_path / "out").exists()


def test_moment_indices():
    assert scorer_choices.moment_indices(100, AT) == [15, 45, 75]
    assert scorer_choices.moment_indices(2, AT) == [0, 1]
    assert scorer_choices.moment_indices(10, (1.0, 0.0)) == [0, 9]
    with pytest.raises(ValueError, match="fractions of the episode"):
        scorer_choices.moment_indices(10, (0.5, 1.5))
