"""What every script of ``eval/`` needs, in one place: thread set-up, timing, machine facts, output.

``eval/`` is a folder of scripts, not a package, so a script loads this file from beside itself
(``importlib``, from the script's own path; three lines under its imports). That works however the
script is started: ``python eval/bench_env.py`` or a test that loads the script from its path.
``jaxplore`` itself is imported as usual, the package being installed (``pip install -e .``): no
script puts anything on ``sys.path``.

Nothing here imports numpy or jax at module level: the thread set-up (``limit_threads``,
``pin_one_cpu``, ``add_xla_flags``) only works before they are first imported, so a script calls
it right after loading this file, and the helpers that need jax import it when called.

Pieces:

* threads: ``add_xla_flags``, ``limit_threads`` (XLA and BLAS / OpenMP on one thread),
  ``pin_one_cpu`` (this process on one core), ``argv_option`` (an option read before argparse
  runs, i.e. before jax starts);
* host devices: ``add_host_devices``, ``host_devices_from_argv`` (``--devices N``, before jax starts),
  ``add_devices_argument``, ``device_mesh``, ``on_mesh``, ``shares_evenly``;
* timing (every call that returns jax arrays ended by ``block_until_ready``): ``Clock``,
  ``call``, ``measure``, ``timed``, ``compiled``;
* the record: ``machine_info`` (``FACTS``: platform, CPUs, versions, load average, ...),
  ``args_dict``, ``write_json``;
* the command line and the table: ``parser``, ``add_out_argument``, ``add_data_argument``,
  ``run_command`` (bad input: ``error: ...`` and exit code 2), ``print_header``, ``verdict``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path
from typing import Callable, NamedTuple

REPO = Path(__file__).resolve().parents[1]
"""The repository root (``eval/`` lies in it)."""
RESULTS = REPO / "results"
"""Where the benchmarks write their JSON by default (git-ignored)."""

ONE_XLA_THREAD = ("--xla_cpu_multi_thread_eigen=false", "intra_op_parallelism_threads=1")
"""The XLA flags the single-thread benchmarks (env, planning, soft) run under."""
BLAS_THREAD_VARS = (
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "NUMEXPR_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
)
"""The thread-count variables of OpenMP and the BLAS libraries numpy / scikit-learn may use."""


# ----------------------------------------------------------------------------------- threads
def add_xla_flags(*flags: str, env=os.environ) -> None:
    """Append ``flags`` to ``XLA_FLAGS`` in ``env`` (default: this process, before jax starts; or
    the environment dict of a subprocess)."""
    env["XLA_FLAGS"] = " ".join([env.get("XLA_FLAGS", ""), *flags]).strip()


def limit_threads(xla=ONE_XLA_THREAD, blas=BLAS_THREAD_VARS) -> None:
    """XLA on one thread (the ``xla`` flags appended) and every variable of ``blas`` set to 1 unless
    already set; call before jax / numpy are imported."""
    for name in blas:
        os.environ.setdefault(name, "1")
    if xla:
        add_xla_flags(*xla)


def pin_one_cpu() -> str:
    """Bind this process to the lowest-numbered CPU it may run on; says which (or why not)."""
    try:
        cpu = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpu})
        return f"cpu {cpu}"
    except (AttributeError, OSError):
        return "not pinned (no sched_setaffinity)"


def argv_option(argv, name: str, default=None):
    """The value of ``name VALUE`` or ``name=VALUE`` in ``argv`` (a string), else ``default``: for the
    options that must act before jax starts (the host device count, the XLA threads), which argparse
    reads only later."""
    for i, a in enumerate(argv):
        if a == name and i + 1 < len(argv):
            return argv[i + 1]
        if a.startswith(name + "="):
            return a.split("=", 1)[1]
    return default


DEVICES_OPTION = "--devices"
"""The option of the scripts that share each batch over host devices (CPU cores)."""


def add_host_devices(n: int, env=os.environ) -> None:
    """Tell XLA in ``env`` (default: this process, before jax starts; or a subprocess's environment
    dict) to make ``n`` host (CPU) devices."""
    add_xla_flags(f"--xla_force_host_platform_device_count={n}", env=env)


def host_devices_from_argv(argv) -> int:
    """The ``--devices N`` of ``argv`` (default 1); for N > 1, XLA is told to make N host devices.

    Call before jax starts: the host device count is read once, at start-up.
    """
    n = int(argv_option(argv, DEVICES_OPTION, 1))
    if n > 1:
        add_host_devices(n)
    return n


def add_devices_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        DEVICES_OPTION,
        type=int,
        default=1,
        help="host devices (CPU cores) sharing each batch, as data-parallel training does (default 1)",
    )


def device_mesh(n: int):
    """A 1-D mesh (axis ``"data"``) of the first ``n`` devices (``None`` for one)."""
    if n <= 1:
        return None
    import numpy as np
    from jax.sharding import Mesh

    jax = _jax()
    if jax.device_count() < n:
        raise SystemExit(f"--devices {n}: only {jax.device_count()} devices (set before jax starts?)")
    return Mesh(np.array(jax.devices()[:n]), ("data",))


def on_mesh(tree, mesh):
    """``tree`` with its leading (batch) axis split over ``mesh`` (unchanged without one)."""
    if mesh is None:
        return tree
    from jax.sharding import NamedSharding, PartitionSpec

    return _jax().device_put(tree, NamedSharding(mesh, PartitionSpec("data")))


def shares_evenly(batch: int, mesh) -> bool:
    """Whether ``mesh``'s devices can split a batch of ``batch`` evenly (a batch they cannot runs on
    the first device, as a plain ``vmap``)."""
    return mesh is not None and batch % mesh.size == 0


# ------------------------------------------------------------------------------------ timing
class Clock:
    """Wall seconds (``time.perf_counter``) and CPU seconds of this process, all threads
    (``time.process_time``), since it was made. On a shared machine the wall time grows with other
    people's load, the CPU time much less, so the benchmarks record both."""

    def __init__(self):
        self.wall0, self.cpu0 = time.perf_counter(), time.process_time()

    @property
    def wall(self) -> float:
        return time.perf_counter() - self.wall0

    @property
    def cpu(self) -> float:
        return time.process_time() - self.cpu0


def call(fn: Callable, *args):
    """``(fn(*args), wall s, CPU s)``, the output waited for with ``jax.block_until_ready``."""
    import jax

    clock = Clock()
    out = jax.block_until_ready(fn(*args))
    return out, clock.wall, clock.cpu


def measure(fn: Callable, repeats: int, fresh: Callable | None = None, block: bool = True, keep: bool = True):
    """``(outputs, wall s per call, CPU s per call)`` of ``repeats`` calls of ``fn``.

    ``fn()`` takes no arguments, or ``fn(*fresh())`` with arguments made anew for every call (e.g.
    buffers the call donates), built and waited for outside the clock. ``block``: end each call
    with ``jax.block_until_ready`` (off for functions that return host values). ``keep``: every
    call's output (else only the last one's, for outputs too big to hold many of).
    """
    outs, walls, cpus = [], [], []
    for _ in range(repeats):
        args = ()
        if fresh is not None:
            args = call(fresh)[0] if block else fresh()
        if block:
            out, wall, cpu = call(fn, *args)
        else:
            clock = Clock()
            out = fn(*args)
            wall, cpu = clock.wall, clock.cpu
        if not keep:
            outs.clear()
        outs.append(out)
        walls.append(wall)
        cpus.append(cpu)
    return outs, walls, cpus


class Timing(NamedTuple):
    """What ``timed`` returns: the last output, the medians over the timed calls, and the first call."""

    out: object
    wall_s: float  # median wall seconds of a call
    cpu_s: float  # median CPU seconds of a call
    first_s: float  # wall seconds of the untimed first call (the compile, for a fresh jit)


def timed(fn: Callable, *args, repeats: int) -> Timing:
    """``fn(*args)`` once untimed (its time is ``first_s``), then ``repeats`` timed calls, each ended
    by ``block_until_ready``; the medians of their wall and CPU times."""
    out, first_s, _ = call(fn, *args)
    outs, walls, cpus = measure(lambda: fn(*args), repeats, keep=False)
    if outs:
        out = outs[-1]
    return Timing(out, statistics.median(walls), statistics.median(cpus), first_s)


def compiled(fn, *args):
    """``(fn`` compiled ahead of time for these argument shapes ``(lower().compile())``, seconds``)."""
    clock = Clock()
    c = fn.lower(*args).compile()
    return c, clock.wall


# ---------------------------------------------------------------------------------- the record
def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``), else ``platform.processor()``."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def load_average() -> list[float]:
    """The machine's 1, 5 and 15 minute load averages (``os.getloadavg``): how busy the shared cores were."""
    return list(os.getloadavg())


def _usable_cpus():
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return None


def _jax():
    import jax

    return jax


def _jaxlib_version() -> str:
    import jaxlib

    return jaxlib.__version__


def _numpy_version() -> str:
    import numpy

    return numpy.__version__


FACTS: dict[str, Callable[[], object]] = {
    "platform": platform.platform,
    "processor": lambda: platform.processor() or platform.machine(),
    "python": platform.python_version,
    "cpus": os.cpu_count,
    "cpu_count": os.cpu_count,
    "cpus_usable": _usable_cpus,
    "numpy": _numpy_version,
    "jax": lambda: _jax().__version__,
    "jaxlib": _jaxlib_version,
    "backend": lambda: _jax().default_backend(),
    "device": lambda: str(_jax().devices()[0]),
    "xla_flags": lambda: os.environ.get("XLA_FLAGS", ""),
    "load_average": load_average,
}
"""The facts ``machine_info`` can record, by name (``cpus`` and ``cpu_count`` are the same one,
under the two names the scripts' JSON use)."""


def machine_info(*names: str, **values) -> dict:
    """``{name: value}`` in the order of ``names``: the value given in ``values`` where there is one,
    else the fact of that name (``FACTS``); then the ``values`` not among ``names``."""
    unknown = [n for n in names if n not in values and n not in FACTS]
    if unknown:
        raise ValueError(f"unknown machine fact(s) {unknown}; known: {sorted(FACTS)}")
    out = {n: values[n] if n in values else FACTS[n]() for n in names}
    out.update((k, v) for k, v in values.items() if k not in out)
    return out


def args_dict(args: argparse.Namespace, drop=()) -> dict:
    """The parsed options as JSON values (paths as strings), without the names in ``drop``."""
    return {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items() if k not in drop}


def write_json(path, payload, indent: int = 2) -> Path:
    """``payload`` as JSON at ``path`` (its folder made if needed); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(payload, indent=indent))
    return path


# ------------------------------------------------------------------- command line and table
def parser(doc: str, *, whole: bool = False, epilog: str | None = None, **kwargs) -> argparse.ArgumentParser:
    """An argument parser described by a script's docstring ``doc``: its first paragraph (``whole``:
    all of it), printed as written."""
    return argparse.ArgumentParser(
        description=doc if whole else doc.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=epilog,
        **kwargs,
    )


def require_positive(p: argparse.ArgumentParser, **values) -> None:
    """``p.error`` naming the first option (``--name`` for ``name=value``) whose value, or one of
    whose values (a list), is not > 0: a clear usage error instead of a traceback mid-benchmark."""
    for name, value in values.items():
        bad = [v for v in (value if isinstance(value, (list, tuple)) else [value]) if not v > 0]
        if bad:
            p.error(f"--{name.replace('_', '-')} must be > 0, got {bad[0]}")


def add_out_argument(p: argparse.ArgumentParser, name: str, help: str | None = None) -> None:
    """``--out PATH``, default ``results/<name>``."""
    p.add_argument("--out", type=Path, default=RESULTS / name, help=help)


def shared_data() -> Path:
    """The shared sample data: ``$JAXPLORE_SHARED_DATA``, else ``../shared/data`` beside the repository."""
    return Path(os.environ.get("JAXPLORE_SHARED_DATA", REPO.parent / "shared" / "data"))


def add_data_argument(p: argparse.ArgumentParser) -> None:
    """``--data DIR``, default ``shared_data()``."""
    p.add_argument("--data", type=Path, default=shared_data())


def print_header(header: str, blank: bool = False) -> None:
    """A table's header line and a rule of dashes under it (after an empty line if ``blank``)."""
    if blank:
        print()
    print(header)
    print("-" * len(header))


def run_command(fn: Callable, *args) -> int:
    """``fn(*args)``, a command's exit code; bad input (a ``ValueError``) is printed as ``error: ...``
    on stderr and gives 2, as the ``jaxplore`` command does."""
    try:
        return fn(*args)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2


def verdict(ok: bool) -> str:
    """How a benchmark reports its target: ``PASS`` or ``FAIL``."""
    return "PASS" if ok else "FAIL"
