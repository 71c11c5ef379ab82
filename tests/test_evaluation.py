"""The comparison study: seeds, alignment by world, objectives against the reference, outputs."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxplore.sim import metrics
from jaxplore.sim.env import ExplorationEnv
from jaxplore.study import evaluation, report
from tiny_configs import TINY


@pytest.fixture(scope="module")
def study():
    choosers = evaluation.resolve_techniques(["cost", "hybrid_75_25"], TINY.resolution_m)
    seeds = evaluation.default_eval_seeds(3)
    return evaluation.compare(
        TINY,
        choosers,
        "hybrid_75_25",
        seeds=seeds,
        max_decisions=20,
        n_victims=4,
        batch_size=3,
        n_resamples=100,
        keep_examples=3,
    )


def test_seed_ranges_are_checked():
    with pytest.raises(ValueError, match="overlap the training seeds"):
        evaluation.check_eval_seeds([5, 1_000_001])
    with pytest.raises(ValueError, match="repeat"):
        evaluation.check_eval_seeds([1_000_001, 1_000_001])
    assert evaluation.check_eval_seeds([1_000_000]) == [1_000_000]


def test_unknown_technique_is_named():
    with pytest.raises(ValueError, match="unknown technique 'a3c'"):
        evaluation.resolve_techniques(["cost", "a3c"], 0.1)
    # The learned policy is registered, but its chooser comes from a policy file (through extra).
    with pytest.raises(ValueError, match="'learned' needs a policy file"):
        evaluation.resolve_techniques(["cost", "learned"], 0.1)
    mine = evaluation.resolve_techniques(["cost"], 0.1)["cost"]
    assert evaluation.resolve_techniques(["learned"], 0.1, {"learned": mine})["learned"] is mine


def test_same_world_and_start_for_every_technique(study):
    for i in range(len(study.worlds)):
        a, b = (study.results[t][i] for t in ("cost", "hybrid_75_25"))
        assert a.world == b.world
        np.testing.assert_array_equal(a.example["poses"][0], b.example["poses"][0])
        assert a.explorable_cells == b.explorable_cells
        np.testing.assert_array_equal(a.example["victims_rc"], b.example["victims_rc"])


def test_objectives_use_the_reference_distance(study):
    for i, ref in enumerate(study.results["hybrid_75_25"]):
        for name in study.techniques:
            ep = study.results[name][i]
            assert ep.horizon_m == pytest.approx(ref.travelled_m)
            expected = float(metrics.objective(ep.gains, ep.distances, ref.travelled_m))
            assert ep.objective == pytest.approx(expected, rel=1e-5)
            total = sum(ep.gains)
            assert ep.normalised_objective == pytest.approx(expected / (ref.travelled_m * total), rel=1e-5)
            assert ep.area_normalised_objective == pytest.approx(
                expected / (ref.travelled_m * ep.explorable_cells), rel=1e-5
            )
        # The reference's own Fig. 6 value is its episode reward at its own distance.
        assert ref.normalised_objective == pytest.approx(
            float(metrics.episode_reward(ref.gains, ref.distances, ref.travelled_m)), rel=1e-5
        )


def test_episode_records_are_consistent(study):
    for eps in study.results.values():
        for ep in eps:
            assert ep.n_steps == len(ep.gains) == len(ep.distances)
            assert ep.travelled_m == pytest.approx(sum(ep.distances), rel=1e-5)
            assert np.all(np.diff(ep.coverage) >= -1e-7)
            assert np.all(np.diff(ep.victims_found) >= 0) and ep.victims_found[-1] <= ep.n_victims
            assert ep.final_coverage == pytest.approx(ep.coverage[-1])
            d95 = ep.distance_to["95"]
            assert (d95 == float("inf")) == (max(ep.coverage) < 0.95)


def test_study_outputs(study, tmp_path):
    paths = report.write_study(study, tmp_path)
    for path in paths.values():
        assert path.exists() and path.stat().st_size > 0
    data = json.loads(paths["json"].read_text())
    assert set(data["episodes"]) == {"cost", "hybrid_75_25"}
    assert len(data["episodes"]["cost"]) == 3
    table = paths["table"].read_text()
    assert "hybrid_75_25** (reference)" in table and "Friedman" not in table  # 2 techniques: no Friedman
    # The per-world CSV holds the very numbers of the JSON, one row per technique and world.
    import csv

    rows = list(csv.DictReader(paths["per_world"].open()))
    assert len(rows) == 6 and {r["technique"] for r in rows} == {"cost", "hybrid_75_25"}
    for r in rows:
        ep = next(e for e in data["episodes"][r["technique"]] if e["world"] == r["world"])
        assert float(r["normalised_objective"]) == pytest.approx(ep["normalised_objective"], rel=1e-5)
        assert float(r["travelled_m"]) == pytest.approx(ep["travelled_m"], rel=1e-5)
    report.plot_exploration(study, tmp_path / "explore.png", TINY)
    assert (tmp_path / "explore.png").stat().st_size > 0


def test_cli_rejects_bad_technique(capsys):
    from jaxplore.cli import main

    assert main(["compare", "--techniques", "cost", "nope", "--reference", "cost", "--worlds", "2"]) == 2
    assert "unknown technique 'nope'" in capsys.readouterr().err


def test_cli_rejects_training_seeds(capsys):
    from jaxplore.cli import main

    assert (
        main(
            ["compare", "--techniques", "cost", "--reference", "cost", "--seed-start", "10", "--worlds", "2"]
        )
        == 2
    )
    assert "overlap the training seeds" in capsys.readouterr().err


@pytest.mark.parametrize(
    "flags,message",
    [
        (["--worlds", "0"], "worlds >= 1, got 0"),
        (["--batch", "0"], "batch_size >= 1, got 0"),
        (["--max-decisions", "0"], "max_decisions >= 1, got 0"),  # 0 no longer means the default cap
        (["--victims", "-1"], "n_victims >= 0, got -1"),
    ],
)
def test_cli_rejects_study_sizes_it_cannot_run(flags, message, capsys):
    from jaxplore.cli import main

    assert main(["compare", "--techniques", "cost", "--reference", "cost", "--size", "8", *flags]) == 2
    assert message in capsys.readouterr().err


def test_scale_and_run_name_a_bad_setting_before_any_episode(capsys, monkeypatch):
    """A bad world size after a good one, or a resolution the policy cannot observe at (its 1 m
    regions are not a whole number of 0.3 m cells), is refused before the first episode runs."""
    from jaxplore.cli import main
    from jaxplore.study import evaluation as ev

    ran = []
    monkeypatch.setattr(ev, "run_techniques", lambda *a, **k: ran.append(1))
    assert main(["scale", "--sizes", "8", "-16", "--worlds", "1", "--technique", "cost"]) == 2
    assert "EnvConfig.size_m must be > 0, got -16.0" in capsys.readouterr().err
    assert main(["run", "--resolution", "0.3", "--size", "9"]) == 2
    assert "must be a whole multiple of the belief resolution 0.3 m" in capsys.readouterr().err
    assert ran == []


def test_study_sizes_are_checked_before_anything_runs():
    choosers = evaluation.resolve_techniques(["cost"], TINY.resolution_m)
    seeds = evaluation.default_eval_seeds(2)
    for kwargs, message in (
        (dict(seeds=[]), "worlds >= 1"),
        (dict(seeds=seeds, batch_size=0), "batch_size >= 1"),
        (dict(seeds=seeds, max_decisions=0), "max_decisions >= 1"),
        (dict(seeds=seeds, n_victims=-2), "n_victims >= 0"),
    ):
        with pytest.raises(ValueError, match=message):
            evaluation.compare(TINY, choosers, "cost", **kwargs)
    env = ExplorationEnv(TINY)
    keys = jnp.stack([jax.random.PRNGKey(s) for s in seeds])
    with pytest.raises(ValueError, match="max_decisions >= 1"):
        evaluation.run_techniques(
            env, choosers, keys, ["a", "b"], None, workers=1, max_decisions=0, n_victims=1
        )


def test_cli_rejects_empty_map_folder(tmp_path, capsys):
    from jaxplore.cli import main

    (tmp_path / "notes.txt").write_text("not a map")
    code = main(["compare", "--techniques", "cost", "--reference", "cost", "--maps", str(tmp_path)])
    assert code == 2
    assert str(tmp_path) in capsys.readouterr().err


def test_cli_run_main_job_small(tmp_path, capsys):
    from jaxplore.cli import main

    # The sensor preset and a --set override reach the simulated laser and are recorded.
    code = main(
        [
            "run",
            "--size",
            "8",
            "--resolution",
            "0.25",
            "--decimation",
            "8",
            "--techniques",
            "cost",
            "random",
            "--max-decisions",
            "4",
            "--seed",
            "1000001",
            "--sensor",
            "lidar360",
            "--set",
            "env.sensor.range_max_m=3.5",
            "--out",
            str(tmp_path),
        ]
    )
    assert code == 0
    for name in ("exploration.png", "coverage_vs_distance.png", "results.json"):
        assert (tmp_path / name).stat().st_size > 0
    config = json.loads((tmp_path / "results.json").read_text())["config"]
    assert config["sensor_preset"] == "lidar360" and config["overrides"] == ["env.sensor.range_max_m=3.5"]
    assert config["env"]["sensor"]["fov_deg"] == 360.0 and config["env"]["sensor"]["n_beams"] == 720
    assert config["env"]["sensor"]["range_max_m"] == 3.5 and config["env"]["size_m"] == 8.0
    out = capsys.readouterr().out
    assert "cost" in out and "random" in out and str(tmp_path) in out


def test_cli_scale_small(tmp_path, capsys):
    # Two tiny sizes, two worlds each: the table next to the paper's numbers, the JSON and Fig. 5.
    from jaxplore.cli import main

    code = main(
        [
            "scale",
            "--sizes",
            "8",
            "10",
            "--worlds",
            "2",
            "--resolution",
            "0.25",
            "--decimation",
            "8",
            "--technique",
            "cost",
            "--max-decisions",
            "4",
            "--batch",
            "2",
            "--set",
            "env.robot_radius_m=0.2",
            "--out",
            str(tmp_path),
        ]
    )
    assert code == 0
    scale = json.loads((tmp_path / "scale.json").read_text())
    assert scale["sensor_preset"] == "hokuyo" and scale["overrides"] == ["env.robot_radius_m=0.2"]
    rows = scale["rows"]
    assert [r["size_m"] for r in rows] == [8.0, 10.0] and all(r["worlds"] == 2 for r in rows)
    assert all(0.0 < r["final_coverage"] <= 1.0 and 1 <= r["decisions"] <= 4 for r in rows)
    assert (tmp_path / "examples.png").stat().st_size > 0
    out = capsys.readouterr().out
    assert "| 8 x 8 m | 2 |" in out and str(tmp_path / "examples.png") in out


def test_parallel_techniques_give_the_same_study(study):
    """Techniques one at a time (workers=1) give exactly the episodes of the module's study, which
    ran them in two parallel threads (compare's default, workers=2); the same program, compiled once."""
    choosers = evaluation.resolve_techniques(study.techniques, TINY.resolution_m)
    caps = dict(max_decisions=study.config["max_decisions"], n_victims=study.config["n_victims"])
    serial = evaluation.compare(
        TINY, choosers, study.reference, seeds=study.config["seeds"], **caps, batch_size=3, n_resamples=100,
        keep_examples=0, workers=1,
    )  # fmt: skip
    for name in choosers:
        assert len(serial.results[name]) == len(study.results[name]) == 3
        for a, b in zip(serial.results[name], study.results[name]):
            assert (a.world, a.n_steps, a.gains, a.distances) == (b.world, b.n_steps, b.gains, b.distances)
            assert a.n_steps > 0
    with pytest.raises(ValueError, match="workers"):
        evaluation.compare(TINY, choosers, "cost", seeds=study.config["seeds"], workers=0)


def test_decision_cap_grows_with_the_area_beyond_40_m():
    # Hand-worked: 300 up to 40 m, then 300 (s / 40)^2 rounded up.
    assert [evaluation.decision_cap(s) for s in (10, 20, 40, 60, 80)] == [300, 300, 300, 675, 1200]
    assert evaluation.decision_cap(41) == 316  # 300 * 1.050625 = 315.19 -> 316
    with pytest.raises(ValueError, match="size_m"):
        evaluation.decision_cap(0)


def test_study_env_config_applies_the_preset_then_the_overrides():
    from jaxplore.cli import env_config
    from jaxplore.config import SensorConfig

    cfg = env_config(16.0, 0.2, 4, "lidar360", ["env.sensor.range_max_m=6", "env.frontier.link_m=0.6"])
    assert (cfg.sensor.fov_deg, cfg.sensor.n_beams, cfg.sensor.num_beams) == (360.0, 720, 180)
    assert cfg.sensor.range_max_m == 6.0 and cfg.frontier.link_m == 0.6 and cfg.size_m == 16.0
    assert env_config(16.0, 0.2, 4).sensor == SensorConfig.hokuyo_urg04lx(decimation=4)
    with pytest.raises(ValueError, match="range_max"):
        env_config(16.0, 0.2, 4, overrides=["env.sensor.range_max=6"])  # a typo is named
    with pytest.raises(ValueError, match="section"):
        env_config(16.0, 0.2, 4, overrides=["train.lr=0.1"])
    with pytest.raises(ValueError, match="SECTION.FIELD=VALUE"):
        env_config(16.0, 0.2, 4, overrides=["env.size_m"])
    with pytest.raises(ValueError, match="sensor preset"):
        SensorConfig.preset("velodyne")


def test_cli_rejects_a_bad_override(capsys):
    from jaxplore.cli import main

    assert (
        main(
            [
                "compare",
                "--techniques",
                "cost",
                "--reference",
                "cost",
                "--worlds",
                "1",
                "--set",
                "env.no_such_field=1",
            ]
        )
        == 2
    )
    assert "no_such_field" in capsys.readouterr().err
