"""The notebooks: committed without outputs, and each runs top to bottom at its small settings.

Every notebook reads ``JAXPLORE_NOTEBOOK_SMALL`` in its parameter cell (1 = small worlds, short
runs) and writes its files under ``JAXPLORE_NOTEBOOK_OUT``; the execution tests point that at a
temporary folder, run the kernel in the notebooks folder (so relative paths work as for a user),
and check that every code cell ran, that figures were displayed (a matplotlib backend switched to
Agg by a library import would silently drop them) and that the files the notebook promises exist.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
ALL = sorted(p.name for p in NOTEBOOKS.glob("*.ipynb"))

# Files (relative to JAXPLORE_NOTEBOOK_OUT) each notebook must leave behind, and the least number
# of figures it must display.
EXPECTED = {
    "01_quickstart.ipynb": ([], 4),
    "02_training.ipynb": (
        ["02_training/train.csv", "02_training/policy.msgpack", "02_training/summary.json"],
        1,
    ),
    "03_comparison.ipynb": (
        [
            "03_comparison/results.json",
            "03_comparison/table.md",
            "03_comparison/objective_bars.png",
            "03_comparison/coverage_vs_distance.png",
            "03_comparison/exploration.png",
        ],
        3,
    ),
    "04_real_data.ipynb": (["04_real_data/intel_map.yaml", "04_real_data/intel_map.pgm"], 2),
}
NEEDS_DATA = {"04_real_data.ipynb"}
CELL_TIMEOUT_S = 900


def _read(name: str):
    return nbformat.read(NOTEBOOKS / name, as_version=4)


def test_the_four_notebooks_exist():
    assert set(EXPECTED) <= set(ALL), f"missing notebooks: {sorted(set(EXPECTED) - set(ALL))}"
    assert set(ALL) <= set(EXPECTED), (
        f"notebooks without an execution test: {sorted(set(ALL) - set(EXPECTED))}"
    )


@pytest.mark.parametrize("name", ALL)
def test_committed_without_outputs_and_with_a_small_switch(name):
    nb = _read(name)
    nbformat.validate(nb)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code, f"{name} has no code cells"
    for i, cell in enumerate(code):
        assert cell.get("outputs", []) == [], f"{name}: code cell {i} was committed with outputs"
        assert cell.get("execution_count") is None, f"{name}: code cell {i} has an execution count"
    params = [c for c in code if "parameters" in c.metadata.get("tags", [])]
    assert len(params) == 1, f"{name}: expected one cell tagged 'parameters', found {len(params)}"
    assert "JAXPLORE_NOTEBOOK_SMALL" in params[0].source and "SMALL" in params[0].source
    assert nb.metadata.get("kernelspec", {}).get("name") == "python3"
    assert any(c.cell_type == "markdown" for c in nb.cells[:1]), f"{name} should open with a markdown cell"


def _execute(name: str, out_dir: Path, extra_env: dict[str, str]) -> tuple[object, float]:
    nbclient = pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    nb = _read(name)
    env = {"JAXPLORE_NOTEBOOK_SMALL": "1", "JAXPLORE_NOTEBOOK_OUT": str(out_dir), **extra_env}
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)  # the kernel inherits this process's environment
    try:
        client = nbclient.NotebookClient(
            nb,
            timeout=CELL_TIMEOUT_S,
            kernel_name="python3",
            resources={"metadata": {"path": str(NOTEBOOKS)}},
        )
        t0 = time.perf_counter()
        client.execute()
        wall = time.perf_counter() - t0
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return nb, wall


def _check_ran(name: str, nb, out_dir: Path) -> None:
    files, min_figures = EXPECTED[name]
    figures = 0
    for i, cell in enumerate(c for c in nb.cells if c.cell_type == "code"):
        assert cell.execution_count is not None, f"{name}: code cell {i} did not run"
        for out in cell.outputs:
            assert out.output_type != "error", (
                f"{name}: code cell {i} raised {out.get('ename')}: {out.get('evalue')}"
            )
            figures += "image/png" in out.get("data", {})
    assert figures >= min_figures, f"{name}: displayed {figures} figures, expected at least {min_figures}"
    for rel in files:
        path = out_dir / rel
        assert path.is_file() and path.stat().st_size > 0, f"{name}: did not write {path}"


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(set(EXPECTED) - NEEDS_DATA))
def test_notebook_runs_top_to_bottom(name, tmp_path):
    nb, wall = _execute(name, tmp_path, {})
    _check_ran(name, nb, tmp_path)
    print(f"{name}: {wall:.0f} s")


@pytest.mark.slow
@pytest.mark.data
@pytest.mark.parametrize("name", sorted(NEEDS_DATA))
def test_real_data_notebook_runs_top_to_bottom(name, tmp_path, data_dir):
    nb, wall = _execute(name, tmp_path, {"JAXPLORE_SHARED_DATA": str(data_dir)})
    _check_ran(name, nb, tmp_path)
    print(f"{name}: {wall:.0f} s")
