"""The suite's fast-compile XLA flags (``tests/conftest.py``) compute what XLA's default emitters compute.

The suite compiles with XLA's older CPU fusion emitters capped at SSE4.2, each program's machine code as
one module, because they compile in less time; that is only sound while they compute what every user's
programs compute. A child process without those flags (XLA's defaults, the same optimisation level)
runs the same programs
(``compile_flags_probe.py``: a vmapped batch of Hybrid 0.50/0.50 episodes, and the shipped w-policy's
network over a few decisions). Every array of the simulator must be equal bit for bit; the network's
outputs may differ by a few ulp (the two emitters' tanh, sigmoid and exp are not the same polynomials:
measured, 1 ulp on the Beta's parameters and mean, 3 on the value).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from compile_flags_probe import episode_arrays
from conftest import FAST_COMPILE_FLAGS, SINGLE_MODULE_FLAGS

TESTS = Path(__file__).resolve().parent


@pytest.mark.skipif(
    all(flags not in os.environ.get("XLA_FLAGS", "") for flags in (FAST_COMPILE_FLAGS, SINGLE_MODULE_FLAGS)),
    reason="the fast-compile flags are not in use here (this XLA does not know them)",
)
def test_fast_compile_flags_compute_what_the_default_emitters_compute(tmp_path):
    flags = os.environ["XLA_FLAGS"].replace(FAST_COMPILE_FLAGS, "").replace(SINGLE_MODULE_FLAGS, "").strip()
    for suite_only in ("--xla_cpu_use_fusion_emitters", "--xla_cpu_max_isa", "--xla_cpu_parallel_codegen"):
        assert suite_only not in flags, flags
    env = dict(os.environ, XLA_FLAGS=flags, JAX_ENABLE_COMPILATION_CACHE="false")  # compiled, not a hit
    out = tmp_path / "default_emitters.npz"
    child = subprocess.run(
        [sys.executable, str(TESTS / "compile_flags_probe.py"), str(out)],
        env=env, capture_output=True, text=True, timeout=600, cwd=TESTS,
    )  # fmt: skip
    assert child.returncode == 0, child.stderr[-2000:]
    default, fast = dict(np.load(out)), episode_arrays()
    assert sorted(default) == sorted(fast) and "policy.w" in fast and "hybrid.gain" in fast
    for name, want in default.items():
        if name.startswith("policy."):
            assert np.all(np.isfinite(want)), name
            np.testing.assert_array_max_ulp(fast[name], want, maxulp=2 if name != "policy.value" else 4)
        else:
            np.testing.assert_array_equal(fast[name], want, err_msg=name)
    assert default["hybrid.n_steps"].min() > 1  # real episodes
    assert np.all((default["policy.w"] > 0) & (default["policy.w"] < 1))
