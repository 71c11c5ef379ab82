"""eval/bench_env.py: its numpy reference decision, and a smoke run of the script's --quick mode."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from jaxplore.config import EnvConfig, FrontierConfig, SensorConfig
from jaxplore.sim import frontiers, grid, planning

REPO = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("bench_env", REPO / "eval" / "bench_env.py")
bench_env = importlib.util.module_from_spec(_spec)
sys.modules["bench_env"] = bench_env
_spec.loader.exec_module(bench_env)

CFG = EnvConfig(
    size_m=8.0,
    resolution_m=0.2,
    max_scans_per_step=12,
    sensor=SensorConfig.lidar_360(n_beams=90, range_max_m=3.0),
    frontier=FrontierConfig(k_max=6, max_frontier_length_m=51.2, kmeans_inits=2),  # 128 points of 0.4 m
)


def two_rooms() -> tuple[np.ndarray, np.ndarray]:
    """bool[40, 40] walls around two rooms joined by a door, and a start pose in the left room."""
    occ = np.zeros(CFG.shape, bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[:, 20] = True
    occ[17:23, 20] = False  # a 1.2 m door
    occ[6:9, 6:9] = True  # a box of clutter
    return occ, np.array([2.1, 4.1, 0.3], np.float32)


def test_numpy_graph_matches_jax_distance_field():
    """The numpy side's graph is the planner's graph: same distances as ``planning.distance_field``."""
    rng = np.random.default_rng(3)
    passable = rng.random((32, 32)) > 0.3
    passable[5, 5] = True
    ref = bench_env.dijkstra(bench_env.grid_graph(passable), directed=False, indices=5 * 32 + 5).reshape(
        32, 32
    )
    field = np.asarray(planning.distance_field(jnp.asarray(passable), jnp.array([5, 5])))
    assert np.array_equal(np.isfinite(field), np.isfinite(ref))
    finite = np.isfinite(ref)
    np.testing.assert_allclose(field[finite], ref[finite], rtol=1e-5)
    assert finite.sum() > 100  # the random grid left a sizeable connected region


def test_numpy_explorer_explores_two_rooms():
    occ, start = two_rooms()
    free = ~occ
    ex = bench_env.NumpyExplorer(CFG, occ, start, free, seed=0)
    # The frontier rule equals the library's on the explorer's own belief.
    unknown = ex.belief == grid.UNKNOWN
    mask = bench_env.ndimage.binary_dilation(unknown, structure=bench_env.FOUR_NEIGHBOURS) & (
        ex.belief == grid.FREE
    )
    np.testing.assert_array_equal(mask, np.asarray(frontiers.frontier_mask(jnp.asarray(ex.belief))))

    coverage, decisions = [ex.coverage], 0
    while not ex.done and decisions < 60:
        info = ex.step()
        assert info["active"] and info["scans"] >= 1 and info["distance"] > 0
        decisions += 1
        rc = ex.cell(ex.pose)
        assert not occ[rc] and ex.belief[rc] == grid.FREE  # the robot stands on a known free cell
        assert set(np.unique(ex.belief)) <= {grid.UNKNOWN, grid.FREE, grid.OCCUPIED}
        # The ray march marks only cells it sampled: free ones free, the first occupied one occupied.
        assert not np.any((ex.belief == grid.FREE) & occ)
        assert not np.any((ex.belief == grid.OCCUPIED) & ~occ)
        coverage.append(ex.coverage)
    assert ex.done and decisions < 60
    assert np.all(np.diff(coverage) >= 0)
    assert ex.coverage > 0.9  # both rooms seen, through the door
    assert ex.belief[20, 30] == grid.FREE  # the middle of the right room
    assert sum(ex.timings.values()) > 0 and ex.scans > decisions


@pytest.mark.slow
def test_quick_mode_writes_json(tmp_path):
    """The script end to end at its smoke size; the table's numbers are all there and positive."""
    out = tmp_path / "bench_env.json"
    assert bench_env.main(["--quick", "--sizes", "10", "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    main = result["main"]
    assert main["config"]["grid"] == [50, 50]
    (row,) = main["rows"]
    assert row["batch"] == 1 and row["compile_s"] > 0
    assert row["active_decisions"] >= 1 and row["decisions_per_s"] > 0 and row["decisions_per_cpu_s"] > 0
    assert row["scans_executed"] >= row["scans_needed"] >= 1
    assert 0 < row["final_coverage_mean"] <= 1 and row["ended_no_reachable_frontier"] >= 0
    numpy_row = main["numpy"]
    assert numpy_row["decisions"] >= 1 and numpy_row["decisions_per_s"] > 0
    assert result["ratios"]["best_vs_numpy_wall"] > 0
    (prof,) = main["profiles"]
    assert set(prof["parts"]) == {"path", "drive", "field", "frontier_mask", "candidates", "rest", "step"}
    assert set(prof["candidate_parts"]) == {"cand_sample", "cand_boundaries", "cand_cluster", "cand_gain"}
    assert all(v["cpu_ms"] >= 0 for v in prof["parts"].values())
    # The floor table: every stage of the issue, its time and floors positive and finite.
    assert list(prof["stages"]) == list(bench_env.FLOOR_STAGES)
    assert {"path", "drive", "field", "clustering", "gains", "observation", "policy"} <= set(prof["stages"])
    for name, stage in prof["stages"].items():
        for col in ("wall_ms", "bytes_per_decision", "memory_floor_ms", "floor_ms", "time_over_floor"):
            assert np.isfinite(stage[col]) and stage[col] > 0, (name, col, stage[col])
        assert np.isfinite(stage["dispatch_floor_ms"]) and stage["dispatch_floor_ms"] >= 0
        assert stage["floor_ms"] == max(stage["memory_floor_ms"], stage["dispatch_floor_ms"])
        assert stage["time_over_floor"] == pytest.approx(stage["wall_ms"] / stage["floor_ms"])
    # The sequential stages counted their loop steps (the field: at least one sweep cycle).
    for name in ("path", "drive", "field", "clustering"):
        stage = prof["stages"][name]
        assert stage["loop_steps_per_decision"] >= 1 and stage["dispatch_floor_ms"] > 0
    kernels = prof["floor_kernels"]
    assert kernels["stream_gb_per_s"] > 0 and np.isfinite(kernels["stream_gb_per_s"])
    assert kernels["loop_step_us"] > 0 and np.isfinite(kernels["loop_step_us"])
    assert result["sizes"][0]["size_m"] == 10 and result["sizes"][0]["batch1"]["decisions_per_s"] > 0
    assert result["machine"]["cpu_count"] >= 1 and result["machine"]["jax"]
    assert len(result["load_before"]) == 3 and len(result["load_after"]) == 3


def test_tree_bytes_counts_shapes_times_dtype_sizes():
    tree = {"a": jnp.zeros((3, 4), jnp.float32), "b": (jnp.zeros(5, jnp.int8), jnp.zeros((2, 2), bool))}
    assert bench_env.tree_bytes(tree) == 3 * 4 * 4 + 5 + 4
    key = bench_env.jax.random.key(0)  # a typed PRNG key counts as its key data (2 x uint32)
    assert bench_env.tree_bytes(key) == bench_env.jax.random.key_data(key).nbytes


def test_scans_run_counts_each_chunk_at_its_longest_drive():
    n = np.array([5, 1, 3, 2, 8, 0])
    assert bench_env.scans_run(n, None) == 8 * 6  # one batch: everyone runs the longest drive
    assert bench_env.scans_run(n, 6) == 8 * 6
    # Sorted [0 1 2 3 5 8] in chunks of 2: (1 + 3 + 8) * 2.
    assert bench_env.scans_run(n, 2) == 24
    assert bench_env.scans_run(n, 4) == 3 * 4 + 8 * 2


def test_bench_training_simulator_row_counts_the_decisions_it_made():
    spec = importlib.util.spec_from_file_location("bench_training", REPO / "eval" / "bench_training.py")
    bench_training = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench_training)
    row = bench_training.simulator_rate(REPO / "train/configs/tiny.yaml", 2, 3)
    # tiny.yaml: 10 m worlds, i_max 5: three decisions after the warm-up step are all taken.
    assert row["decisions"] == 2 * 3
    assert row["decisions_per_s"] > 0 and row["decisions_per_cpu_s"] > 0
    assert row["mode"] == "simulator alone (batch 2)"
