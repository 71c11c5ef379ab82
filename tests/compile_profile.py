"""Where the suite's time goes: a pytest plugin that records every XLA compile and JAX's tracing and
lowering time, test by test (in the pytest processes; CLI and notebook subprocesses are not seen).

    PYTHONPATH=tests JAXPLORE_COMPILE_PROFILE=/tmp/prof python3 -m pytest -q -p compile_profile
    python3 tests/compile_profile.py /tmp/prof        # the summary table

Each worker writes ``compiles_<worker>.json`` into ``$JAXPLORE_COMPILE_PROFILE``: ``compiles``, one
``[test, module name, fingerprint of the module's text, seconds]`` per call of XLA's compile (a
persistent-cache hit shows as a short one), and ``stages``, per test the seconds JAX reported for
tracing (``jaxpr_trace``), lowering (``to_mlir``) and compiling (``backend_compile``).
"""

from __future__ import annotations

import collections
import hashlib
import json
import os
import sys
import time
from pathlib import Path

STAGES = {
    "/jax/core/compile/jaxpr_trace_duration": "jaxpr_trace",
    "/jax/core/compile/jaxpr_to_mlir_module_duration": "to_mlir",
    "/jax/core/compile/backend_compile_duration": "backend_compile",
}

_current = {"test": None}
_compiles: list[list] = []
_stages: dict = collections.defaultdict(lambda: collections.defaultdict(float))


def _fingerprint(module) -> str:
    text = module.operation.get_asm(large_elements_limit=16, enable_debug_info=False)
    return hashlib.sha1(text.encode()).hexdigest()[:16]


def _install() -> None:
    """Wrap jax's compile entry point and listen to its stage durations (private API: profiling only)."""
    import jax
    from jax._src import compiler

    original = compiler.compile_or_get_cached

    def timed(backend, module, *args, **kwargs):
        start = time.perf_counter()
        out = original(backend, module, *args, **kwargs)
        seconds = time.perf_counter() - start
        name = str(module.operation.attributes["sym_name"]).strip('"')
        _compiles.append([_current["test"], name, _fingerprint(module), seconds])
        return out

    compiler.compile_or_get_cached = timed  # looked up on the module at every call (pxla)

    def listen(event, duration, **_):
        if event in STAGES:
            _stages[_current["test"]][STAGES[event]] += duration

    jax.monitoring.register_event_duration_secs_listener(listen)


def pytest_configure(config):
    if os.environ.get("JAXPLORE_COMPILE_PROFILE"):
        _install()


def pytest_runtest_logstart(nodeid, location):
    _current["test"] = nodeid


def pytest_sessionfinish(session):
    folder = os.environ.get("JAXPLORE_COMPILE_PROFILE")
    if not folder:
        return
    Path(folder).mkdir(parents=True, exist_ok=True)
    worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
    payload = {"compiles": _compiles, "stages": {str(k): dict(v) for k, v in _stages.items()}}
    (Path(folder) / f"compiles_{worker}.json").write_text(json.dumps(payload))


def summarise(folder: str | Path) -> dict:
    """Totals over every worker's file: compiles by duration band, the stages, and the seconds spent
    compiling a module whose text had been compiled before (``repeats_s``)."""
    compiles, stages = [], collections.Counter()
    for path in sorted(Path(folder).glob("compiles_*.json")):
        data = json.loads(path.read_text())
        compiles += data["compiles"]
        for per_test in data["stages"].values():
            stages.update(per_test)
    bands = {}
    for lo, hi in ((0.0, 0.1), (0.1, 0.5), (0.5, 2.0), (2.0, 5.0), (5.0, float("inf"))):
        seconds = [c[3] for c in compiles if lo <= c[3] < hi]
        bands[f"{lo:g}-{hi:g} s"] = {"compiles": len(seconds), "seconds": round(sum(seconds), 1)}
    by_text = collections.defaultdict(list)
    for c in compiles:
        by_text[c[2]].append(c[3])
    repeats = sum(sum(sorted(s)[1:]) for s in by_text.values())
    return {
        "compiles": len(compiles),
        "compile_s": round(sum(c[3] for c in compiles), 1),
        "bands": bands,
        "stages_s": {k: round(v, 1) for k, v in stages.items()},
        "repeats_s": round(repeats, 1),
    }


if __name__ == "__main__":
    print(json.dumps(summarise(sys.argv[1]), indent=1))
