"""The command line's learned techniques: a policy flag for each (``--policy`` for ``learned``,
``--scorer-policy`` for ``learned_scorer``), a technique left out or replayed as ``cost`` when its
shipped file is absent, and a file refused when it holds the other kind of policy. Loading only:
no episode runs here (``test_policy_files`` runs the shipped policy through the commands)."""

from __future__ import annotations

import math

import jax
import numpy as np
import pytest

from jaxplore import cli
from jaxplore.bridge import replay as replay_module
from jaxplore.sim.env import ExplorationEnv
from jaxplore.study import learned
from jaxplore.study.baselines import BASELINES, POLICY_TECHNIQUES
from tiny_configs import TINY
from tiny_policies import write_scorer_file


@pytest.fixture(scope="module")
def scorer_file(tmp_path_factory):
    return write_scorer_file(tmp_path_factory.mktemp("scorer") / "mine.msgpack")


@pytest.fixture
def nothing_shipped(monkeypatch, tmp_path):
    """An empty ``jaxplore/policies``: no learned technique has its shipped file."""
    monkeypatch.setattr(learned, "POLICY_DIR", tmp_path / "policies")


def _parse(*argv):
    return cli.build_parser().parse_args(list(argv))


def test_every_learned_technique_has_a_policy_flag_in_every_command():
    assert set(cli.POLICY_FLAGS) == set(POLICY_TECHNIQUES)
    for command in ("run", "compare", "scale", "replay"):
        positional = ["log.gz"] if command == "replay" else []
        flags = [arg for name, flag in cli.POLICY_FLAGS.items() for arg in (flag, f"{name}.msgpack")]
        args = _parse(command, *positional, *flags)
        assert cli._policy_paths(args) == {name: f"{name}.msgpack" for name in POLICY_TECHNIQUES}


def test_scorer_policy_flag_loads_that_file_for_learned_scorer(scorer_file, nothing_shipped):
    args = _parse("compare", "--scorer-policy", str(scorer_file), "--reference", "cost")
    # Given its file, learned_scorer is evaluated although nothing is shipped; learned is left out.
    assert cli._default_names(args) == ["learned_scorer", *BASELINES]
    choosers = cli._techniques(["learned_scorer", "cost"], TINY, cli._policy_paths(args))
    assert set(choosers) == {"learned_scorer", "cost"}
    env = ExplorationEnv(TINY)
    key = jax.random.PRNGKey(3)
    state, chooser = jax.jit(env.reset)(key), choosers["learned_scorer"]
    slot, _, w = jax.jit(chooser.choose)(state, chooser.init(key), key)
    # The scorer's choice: a valid candidate and no w (a w-policy's w is a number in (0, 1)).
    assert np.asarray(state.candidates.valid)[int(slot)] and math.isnan(float(w))
    # The same file as learned's policy holds the wrong kind, and is refused, naming it.
    with pytest.raises(
        ValueError, match="holds a 'scorer' policy .* technique 'learned' runs a 'weight' one"
    ):
        cli._techniques(["learned"], TINY, {"learned": str(scorer_file)})


def test_learned_techniques_without_their_files_are_left_out_or_refused(nothing_shipped):
    assert cli._default_names(_parse("compare", "--reference", "cost")) == list(BASELINES)
    for name, flag in cli.POLICY_FLAGS.items():
        with pytest.raises(SystemExit, match=f"no policy file at .* for '{name}'; .* or pass {flag} PATH"):
            cli._techniques([name, "cost"], TINY, {})


@pytest.mark.parametrize("technique", POLICY_TECHNIQUES)
def test_replay_falls_back_to_cost_without_the_shipped_file(
    technique, nothing_shipped, monkeypatch, tmp_path, capsys
):
    calls = []

    def replay(log, out, **kwargs):
        calls.append(kwargs)
        return replay_module.ReplayResult(0, 0, 0, [], [], np.zeros((0, 3)), {})

    monkeypatch.setattr(replay_module, "replay", replay)
    out = ["--out", str(tmp_path / "out")]
    assert cli.main(["replay", "x.log", "--technique", technique, *out]) == 0
    assert calls[-1]["technique"] == "cost" and calls[-1]["policy_path"] is None
    assert (
        f"no shipped policy for '{technique}' yet; replaying with the 'cost' technique"
        in capsys.readouterr().err
    )
    # Its file given: the technique replays with it.
    assert (
        cli.main(
            ["replay", "x.log", "--technique", technique, cli.POLICY_FLAGS[technique], "p.msgpack", *out]
        )
        == 0
    )
    assert calls[-1]["technique"] == technique and calls[-1]["policy_path"] == "p.msgpack"
