"""Shared test fixtures: the real-data folder, small configs, and one JAX set-up for all tests."""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from pathlib import Path

import jax
import pytest

REPO = Path(__file__).resolve().parents[1]

jax.config.update("jax_platform_name", "cpu")

# Compile with LLVM's lowest optimisation level: compiling, not running, dominates the suite (the
# programs run on tiny shapes), and level 0 takes about a third less CPU time for the same programs
# (tests/test_gym.py's vector-env check: 66 -> 41 CPU-s; the real-env training test: 104 -> 76).
# It is still IEEE float32 without fast-math, but LLVM fuses multiply-adds differently at level 0, so a
# float can differ from a default-level run in its last bit or two (a start yaw of the generator, by
# 1-2 ulp). Tests compare within one process, or against references with tolerances; the one pin of
# the generator's output (tests/test_worlds.py) allows 1e-6 rad on the yaw. Benchmarks and studies
# run outside pytest at the default level. Set before the first computation (the backend reads
# XLA_FLAGS once); CLI subprocesses the tests start inherit it.
if "--xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    _flags = os.environ.get("XLA_FLAGS", "")
    os.environ["XLA_FLAGS"] = f"{_flags} --xla_backend_optimization_level=0".strip()


def _xla_accepts(flags: str) -> bool:
    """Whether this jaxlib's XLA takes ``flags`` (an unknown flag in ``XLA_FLAGS`` aborts the process,
    so a short child process compiles one small program with them first)."""
    env = dict(os.environ, XLA_FLAGS=f"{os.environ.get('XLA_FLAGS', '')} {flags}".strip())
    probe = "import jax; jax.jit(lambda x: x * 2)(jax.numpy.ones(8)).block_until_ready()"
    try:
        child = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, timeout=120)
    except subprocess.TimeoutExpired:
        return False
    return child.returncode == 0


# XLA's newer CPU fusion emitters (MLIR) take about a third of a program's compile time at level 0;
# its older LLVM emitters compile the same fusions in less (a tiny vmapped episode: 6.4 -> 4.5 s of
# XLA compiling; the whole suite 19 -> 11 minutes). Left to use AVX2, the older emitters' vector code
# rounds apart from their scalar code, so a batched program and the same program unbatched differ by
# an ulp and the simulator's batch-equals-loop checks fail; capped at SSE4.2 they give the simulator's
# arrays bit for bit as the newer emitters do at level 0 (a policy network's outputs may come out a
# few ulp apart). tests/test_compile_flags.py checks both on every run against a child process
# without these flags. x86-64 only (the cap names an x86 instruction set); left out where this XLA
# does not know the flags, and where XLA_FLAGS already chooses the emitters.
FAST_COMPILE_FLAGS = "--xla_cpu_use_fusion_emitters=false --xla_cpu_max_isa=SSE4_2"

# XLA splits a program's LLVM module into parts that it compiles on a thread pool, which pays for a
# large program on an idle many-core machine. Here the two xdist workers already keep both cores busy,
# and one part compiles in less CPU time (the probe programs of tests/test_compile_flags.py, pinned to
# one core, 6 interleaved pairs: XLA compiling 5.9 -> 5.2 s median, lower in 5 pairs). It changes how
# the machine code is partitioned, not what it computes (the same check covers it).
SINGLE_MODULE_FLAGS = "--xla_cpu_parallel_codegen_split_count=1"
_flags, _wanted = os.environ["XLA_FLAGS"], []
if platform.machine().lower() in {"x86_64", "amd64"} and "--xla_cpu_use_fusion_emitters" not in _flags:
    _wanted.append(FAST_COMPILE_FLAGS)
if "--xla_cpu_parallel_codegen_split_count" not in _flags:
    _wanted.append(SINGLE_MODULE_FLAGS)
# One probe for the usual case (every flag known); one per flag set only when that fails.
if _wanted and not _xla_accepts(" ".join(_wanted)):
    _wanted = [flags for flags in _wanted if _xla_accepts(flags)]
os.environ["XLA_FLAGS"] = " ".join([_flags, *_wanted])

# One compilation cache for the whole run, shared by both xdist workers and by the CLI subprocesses
# the tests start (they read the environment variables): many test files compile the same
# tiny-config programs, and compiling dominates the suite's time. Keys include the program, jax's
# version and the flags, so a stale entry is never used.
_CACHE_DIR = REPO / ".pytest_cache" / "jax_compilation_cache"
_CACHE_DIR = os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(_CACHE_DIR))
_MIN_COMPILE_S = os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")
Path(_CACHE_DIR).mkdir(parents=True, exist_ok=True)
jax.config.update("jax_compilation_cache_dir", _CACHE_DIR)
jax.config.update("jax_persistent_cache_min_compile_time_secs", float(_MIN_COMPILE_S))


def shared_data_dir() -> Path:
    """``$JAXPLORE_SHARED_DATA`` or ``../shared/data`` beside the repository."""
    env = os.environ.get("JAXPLORE_SHARED_DATA")
    return Path(env) if env else REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def data_dir() -> Path:
    """The real laser logs and maps. Skipped when absent, but a failure under ``CI=true``."""
    path = shared_data_dir()
    if not path.is_dir():
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"CI=true but the shared data folder {path} is missing")
        pytest.skip(f"shared data folder {path} not found (set JAXPLORE_SHARED_DATA)")
    return path


# The slowest files first (measured on the 2-core machine with the fast-compile flags above: 15 s
# to 2 minutes of compiling and training each), the rest in their usual order. The two xdist workers
# take whole files in collection order (--dist loadfile), and alphabetically the training files come
# last, so one worker used to finish minutes after the other. Longest first keeps the workers level.
# Only the schedule changes, never what a test does.
SLOWEST_FILES_FIRST = (
    "test_notebooks.py",
    "test_training.py",
    "test_train_scorer.py",
    "test_headroom.py",
    "test_imitate.py",
    "test_evaluation.py",
    "test_training_cli.py",
    "test_gym.py",
    "test_compile_flags.py",
    "test_distributed.py",
    "test_policy_files.py",
    "test_advantages.py",
    "test_env.py",
    "test_training_real_env.py",
    "test_bench_env.py",
    "test_readme_commands.py",
    "test_false_done.py",
    "test_imitate_scorer.py",
    "test_soft_lidar.py",
    "test_animation.py",
    "test_bridge_explorer.py",
    "test_batching.py",
)


def pytest_collection_modifyitems(items):
    rank = {name: i for i, name in enumerate(SLOWEST_FILES_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: file order kept within
