"""Metric lengths in the configs: validation naming the field, and ``upgrade_env_dict`` for files
written when those lengths were counts of cells (the shipped policy's ``default.yaml`` among them)."""

import copy
import dataclasses
from pathlib import Path

import pytest
import yaml

from jaxplore.config import EnvConfig, FrontierConfig, ObservationConfig, upgrade_env_dict
from jaxplore.training.config import config_from_dict, config_to_dict

# Its env: section as it was written, with counts of cells (before the policy file was migrated).
OLD_DEFAULT_ENV = Path(__file__).resolve().parent / "data" / "default_env_cells.yaml"


# ------------------------------------------------------------------------------ validation
@pytest.mark.parametrize("name", ["link_m", "min_cluster_length_m", "max_frontier_length_m"])
@pytest.mark.parametrize("value", [0.0, -0.4, float("nan"), float("inf")])
def test_frontier_lengths_must_be_positive(name, value):
    with pytest.raises(ValueError, match=f"FrontierConfig.{name} must be a finite length > 0"):
        FrontierConfig(**{name: value})


def test_frontier_point_budget_must_cover_k_max():
    # 12 m of 0.4 m blocks = 30 points < k_max = 32.
    with pytest.raises(ValueError, match="max_frontier_length_m = 12.0 m gives 30 .* k_max = 32"):
        FrontierConfig(max_frontier_length_m=12.0)
    assert FrontierConfig(max_frontier_length_m=12.8).max_points == 32


@pytest.mark.parametrize("value", [0.0, -1.0, float("nan")])
def test_region_must_be_positive(value):
    with pytest.raises(ValueError, match="ObservationConfig.region_m must be a finite length > 0"):
        ObservationConfig(region_m=value)


def test_region_must_be_a_whole_number_of_cells():
    cfg = ObservationConfig(region_m=1.0)
    for res in (0.3, 0.15, 0.4, 3.0):
        with pytest.raises(ValueError, match=r"ObservationConfig.region_m = 1.0 m must be a whole multiple"):
            cfg.cells_per_region(res)
    assert cfg.cells_per_region(1.0 / 3.0) == 3  # within the 1e-6 relative tolerance
    with pytest.raises(ValueError, match="resolution"):
        FrontierConfig().block_cells(-0.1)
    with pytest.raises(ValueError, match="resolution"):
        FrontierConfig().min_boundary_cells(0.0)


def test_old_field_names_are_gone():
    with pytest.raises(TypeError):
        FrontierConfig(link_cells=4)
    with pytest.raises(TypeError):
        ObservationConfig(region_cells=10)
    # A YAML file with an old name is an error under the strict loading of training configs.
    with pytest.raises(ValueError, match="link_cells"):
        config_from_dict(EnvConfig, {"frontier": {"link_cells": 4}}, strict=True)


# ----------------------------------------------------------------------------- the upgrade
def test_upgrade_the_shipped_policy_config():
    env = yaml.safe_load(OLD_DEFAULT_ENV.read_text())["env"]
    before = copy.deepcopy(env)
    assert env["resolution_m"] == 0.2  # the file as it was written: counts of 0.2 m cells
    new, notes = upgrade_env_dict(env)
    assert env == before  # pure
    # Cells x 0.2 m; the point budget keeps its 2048 blocks of (now) 0.8 m.
    assert new["frontier"]["link_m"] == 0.8
    assert new["frontier"]["min_cluster_length_m"] == 0.6
    assert new["frontier"]["max_frontier_length_m"] == 1638.4
    assert new["observation"]["region_m"] == 1.0
    for old in ("link_cells", "min_cluster_cells", "max_frontier_points"):
        assert old not in new["frontier"]
    assert "region_cells" not in new["observation"]
    # Everything else is untouched, in the same order.
    assert list(new["frontier"]) == [
        "k_max",
        "kmeans_iters",
        "max_frontier_length_m",
        "gain_radius_m",
        "min_cluster_length_m",
        "link_m",
        "kmeans_inits",
        "neighbourhood",
    ]
    assert {k: v for k, v in new.items() if k not in ("frontier", "observation")} == {
        k: v for k, v in env.items() if k not in ("frontier", "observation")
    }
    assert len(notes) == 4
    assert any("frontier.link_cells = 4 cells" in n and "0.2" in n and "link_m = 0.8 m" in n for n in notes)
    assert any("observation.region_cells = 5" in n and "region_m = 1 m" in n for n in notes)
    assert any("max_frontier_points = 2048" in n and "still 2048 points" in n for n in notes)
    # It loads strictly, and at its own resolution gives the cell counts the policy was trained with.
    cfg = config_from_dict(EnvConfig, new, strict=True)
    res = cfg.resolution_m
    assert cfg.frontier.block_cells(res) == 4
    assert cfg.frontier.min_boundary_cells(res) == pytest.approx(3.0, rel=1e-5)
    assert cfg.frontier.max_points == 2048
    assert cfg.observation.cells_per_region(res) == 5
    assert cfg.frontier.neighbourhood == 8 and cfg.frontier.k_max == 32
    # An upgraded (or a current) dict needs nothing more.
    again, none = upgrade_env_dict(new)
    assert again == new and none == []


def test_upgrade_a_hand_written_dict():
    old = {
        "resolution_m": 0.05,
        "size_m": 20.0,
        "frontier": {"link_cells": 8, "max_frontier_points": 100, "k_max": 16},
        "observation": {"region_cells": 20, "size": 32},
    }
    new, notes = upgrade_env_dict(old)
    assert new == {
        "resolution_m": 0.05,
        "size_m": 20.0,
        "frontier": {"link_m": 0.4, "max_frontier_length_m": 40.0, "k_max": 16},
        "observation": {"region_m": 1.0, "size": 32},
    }
    assert len(notes) == 3
    cfg = config_from_dict(EnvConfig, new, strict=True)
    assert (
        cfg.frontier.block_cells(0.05),
        cfg.frontier.max_points,
        cfg.observation.cells_per_region(0.05),
    ) == (8, 100, 20)
    # No link_cells: the points keep their number with the current default block (0.4 m).
    new, notes = upgrade_env_dict({"resolution_m": 0.2, "frontier": {"max_frontier_points": 64}})
    assert new["frontier"] == {"max_frontier_length_m": 25.6} and len(notes) == 1
    assert FrontierConfig(**new["frontier"]).max_points == 64
    # No resolution_m: the EnvConfig default (0.1 m), and the note says so.
    new, notes = upgrade_env_dict({"observation": {"region_cells": 10}})
    assert new == {"observation": {"region_m": 1.0}} and "default" in notes[0]


def test_upgrade_leaves_a_current_dict_alone():
    for cfg in (EnvConfig(), EnvConfig(resolution_m=0.2, frontier=FrontierConfig(link_m=0.8))):
        current = config_to_dict(cfg)
        new, notes = upgrade_env_dict(current)
        assert new == current and notes == []
        assert config_from_dict(EnvConfig, new, strict=True) == cfg
    assert upgrade_env_dict({}) == ({}, [])


def test_upgrade_refuses_what_it_cannot_convert():
    with pytest.raises(ValueError, match="both the old link_cells and the new link_m"):
        upgrade_env_dict({"frontier": {"link_cells": 4, "link_m": 0.4}})
    with pytest.raises(ValueError, match="max_frontier_points and the new max_frontier_length_m"):
        upgrade_env_dict({"frontier": {"max_frontier_points": 4, "max_frontier_length_m": 10.0}})
    with pytest.raises(ValueError, match="frontier.link_cells must be a count of cells >= 1"):
        upgrade_env_dict({"frontier": {"link_cells": 0}})
    with pytest.raises(ValueError, match="observation.region_cells must be a count"):
        upgrade_env_dict({"observation": {"region_cells": "ten"}})
    with pytest.raises(ValueError, match="resolution"):
        upgrade_env_dict({"resolution_m": 0.0, "observation": {"region_cells": 10}})
    with pytest.raises(ValueError, match="dict"):
        upgrade_env_dict(dataclasses.asdict(EnvConfig()).items())
