"""Closing the loop on a real building: a log -> the bridge's map_server map -> a simulator world
-> the study.

A short stretch of the real Mines URG-04LX log is replayed (mapping only), the YAML + PGM it writes
is loaded back as a ``World``, and ``jaxplore compare --maps`` runs two techniques in it.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from jaxplore.sim import grid
from jaxplore.sim.worlds import maps

# Enough of the log to map the start of the corridor (a few metres explored).
SCANS = 240


@pytest.fixture(scope="module")
def replayed(data_dir, tmp_path_factory):
    from jaxplore.bridge.replay import replay

    out = tmp_path_factory.mktemp("replay")
    # decide_every past the end: mapping only (the Explorer is tested in test_bridge_explorer.py).
    result = replay(data_dir / "lidar" / "mines-exp1.dat", out, decide_every=10**6, max_scans=SCANS)
    assert result.integrated > SCANS // 2
    return result


def bridge_grid(result):
    """The mapper's own int8 grid and origin, read from its PGM independently of ``jaxplore.sim.worlds``."""
    from PIL import Image

    image = np.asarray(Image.open(result.paths["pgm"]))
    codes = np.full(image.shape, grid.UNKNOWN, np.int8)
    codes[image == 254] = grid.FREE
    codes[image == 0] = grid.OCCUPIED
    meta = result.paths["yaml"].read_text()
    origin_line = next(line for line in meta.splitlines() if line.startswith("origin:"))
    origin = [float(v) for v in origin_line.split("[")[1].rstrip("]").split(",")]
    return codes[::-1], origin


def test_replayed_map_loads_as_the_same_world(replayed):
    codes, origin = bridge_grid(replayed)
    h, w = codes.shape
    world = maps.load_map(replayed.paths["yaml"], target_resolution_m=0.05, size_cells=max(h, w) + 7)
    occupied = np.asarray(world.occupied)
    # At the map's own resolution: free exactly where the mapper said free; unknown and occupied
    # are both walls of the ground truth, and so is the padding.
    np.testing.assert_array_equal(~occupied[:h, :w], codes == grid.FREE)
    assert occupied[h:, :].all() and occupied[:, w:].all()
    # The random start is on known free floor of the real map, inside the area to explore.
    col, row = np.floor(np.asarray(world.start[:2]) / 0.05).astype(int)
    assert codes[row, col] == grid.FREE and bool(np.asarray(world.explorable)[row, col])
    # The explorable area is the free floor reachable from the start, not the whole map.
    explorable_free = np.asarray(world.explorable) & ~occupied
    assert 0 < explorable_free.sum() <= (codes == grid.FREE).sum()


def test_compare_runs_in_the_real_building(replayed, tmp_path, capsys):
    from jaxplore.cli import main

    out = tmp_path / "study"
    code = main(
        [
            "compare",
            "--maps",
            str(replayed.paths["yaml"]),
            "--techniques",
            "cost",
            "utility",
            "--reference",
            "cost",
            "--resolution",
            "0.25",
            "--decimation",
            "8",
            "--map-size-m",
            "30",
            "--max-decisions",
            "4",
            "--victims",
            "2",
            "--batch",
            "1",
            "--bootstrap",
            "100",
            "--out",
            str(out),
        ]
    )
    assert code == 0, capsys.readouterr().err
    study = json.loads((out / "results.json").read_text())
    episodes = [ep for name in ("cost", "utility") for ep in study["episodes"][name]]
    assert len(episodes) == 2 and {ep["world"] for ep in episodes} == {
        f"{replayed.paths['yaml'].parent.name}/map"
    }
    for ep in episodes:
        # The robot drove in the real building and mapped more of it than its first scan showed.
        assert 1 <= ep["n_steps"] <= 4 and ep["travelled_m"] > 0
        assert ep["coverage"][-1] > ep["coverage"][0] and 0 < ep["final_coverage"] <= 1
    # Same world, same start: both techniques were scored against the same explorable area.
    assert len({ep["explorable_cells"] for ep in episodes}) == 1
    assert (out / "exploration.png").stat().st_size > 0
