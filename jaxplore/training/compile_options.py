"""How the training programs are compiled: ``jax.jit`` with an optional LLVM optimisation level.

A training program (rollout, loss, gradient, optimiser step) is compiled once and then run for
hundreds of updates, so it pays back a slow, thorough compile; most other programs in a short job
(the test suite above all) run a few times and are dominated by compiling. The environment
variable ``JAXPLORE_TRAINING_OPT_LEVEL`` (0 to 3) sets XLA's ``xla_backend_optimization_level``
for the training programs alone, so a process can compile everything else at a low level
(``XLA_FLAGS=--xla_backend_optimization_level=0``) and still train at full speed. Unset, the
training programs compile like every other program (XLA's default or ``XLA_FLAGS``). The level
changes how LLVM schedules float32 arithmetic, not what is computed: results agree to rounding.
"""

from __future__ import annotations

import os

import jax

OPT_LEVEL_VARIABLE = "JAXPLORE_TRAINING_OPT_LEVEL"


def training_opt_level() -> int | None:
    """The level ``JAXPLORE_TRAINING_OPT_LEVEL`` asks for, or None when it is unset or empty."""
    raw = os.environ.get(OPT_LEVEL_VARIABLE, "").strip()
    if not raw:
        return None
    if raw not in {"0", "1", "2", "3"}:
        raise ValueError(f"{OPT_LEVEL_VARIABLE} must be one of 0, 1, 2, 3 (LLVM's levels), got {raw!r}")
    return int(raw)


def training_jit(fn, **jit_kwargs):
    """``jax.jit(fn, **jit_kwargs)``, at the level ``JAXPLORE_TRAINING_OPT_LEVEL`` names (if any)."""
    level = training_opt_level()
    if level is not None:
        jit_kwargs["compiler_options"] = {"xla_backend_optimization_level": level}
    return jax.jit(fn, **jit_kwargs)
