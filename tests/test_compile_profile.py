"""tests/compile_profile.py: the plugin records each compile under its test, and the summary adds up."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import compile_profile

TESTS = Path(__file__).resolve().parent

PROBE = """
import jax, jax.numpy as jnp

def make():
    def f(x):
        return jnp.sin(x) * 2.0
    return f

def test_two_shapes_and_a_repeat():
    x3, x5 = jnp.ones(3), jnp.ones(5)
    jax.jit(make())(x3).block_until_ready()
    jax.jit(make())(x5).block_until_ready()
    jax.jit(make())(x3).block_until_ready()  # another function object, the same module text
"""


def test_each_compile_is_recorded_under_its_test(tmp_path):
    (tmp_path / "test_probe.py").write_text(PROBE)
    (tmp_path / "pytest.ini").write_text("[pytest]\n")  # not the project's options (no xdist)
    out = tmp_path / "profile"
    # Not this run's xdist worker name or options: the probe is a plain single-process run.
    inherited = {k: v for k, v in os.environ.items() if not k.startswith(("PYTEST_XDIST", "PYTEST_ADDOPTS"))}
    env = {
        **inherited,
        "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]),
        "JAXPLORE_COMPILE_PROFILE": str(out),
        "JAX_ENABLE_COMPILATION_CACHE": "false",  # every compile is a real one
    }
    cmd = [
        sys.executable,
        "-m",
        "pytest",
        "-q",
        "-p",
        "compile_profile",
        "-p",
        "no:cacheprovider",
        "test_probe.py",
    ]
    done = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    data = json.loads((out / "compiles_main.json").read_text())
    test = "test_probe.py::test_two_shapes_and_a_repeat"
    mine = [c for c in data["compiles"] if c[0] == test and c[1] == "jit_f"]
    assert len(mine) == 3, data["compiles"]
    assert mine[0][2] != mine[1][2] and mine[0][2] == mine[2][2]  # two shapes; the repeat's text
    assert all(c[3] > 0 for c in mine)
    stages = data["stages"][test]
    assert stages["backend_compile"] > 0 and stages["jaxpr_trace"] > 0
    summary = compile_profile.summarise(out)
    assert summary["compiles"] == len(data["compiles"])
    assert sum(b["compiles"] for b in summary["bands"].values()) == summary["compiles"]
    assert summary["compile_s"] == round(sum(c[3] for c in data["compiles"]), 1)
    assert summary["repeats_s"] >= min(mine[0][3], mine[2][3]) - 0.05
