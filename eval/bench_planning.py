"""Benchmark of the distance field (and the candidate step) on the paper's 400 x 400 grids.

Workload: generated 40 x 40 m worlds at 0.1 m (``EnvConfig.paper()``), fully known, obstacles
inflated by the robot radius: the worst case for a field (the whole building is passable and every
shortest path has all its turns). Start = the world's start cell.

Variants, all checked against scipy in the same run (max relative error over finite cells, and the
reachable sets must agree exactly):

* ``scipy``: ``scipy.sparse.csgraph.dijkstra`` on the same 8-connected graph, one field at a
  time, graph construction included (what a numpy implementation has to do per decision).
* ``sweeps``: ``jaxplore.sim.planning.distance_field`` (directional Gauss-Seidel sweeps; under ``vmap``
  a ``sequential_vmap``: the batch runs field by field).
* ``sweeps-batched``: the same solver under a plain ``jax.vmap`` (all fields sweep together and the
  while loop runs until the slowest has converged), to show why ``sequential_vmap`` was chosen.
* ``coarse-2`` / ``coarse-4``: ``planning.distance_field_coarse`` with 0.2 m / 0.4 m planning cells
  (not exact: the error column is the mean relative excess over the exact distance, and
  ``reach`` the fraction of the exactly reachable cells it reaches).
* ``scan-jacobi``: the first idea of the design notes: rows and columns relaxed with
  ``lax.associative_scan`` in the min-plus semiring, plus one diagonal step per iteration,
  repeated until nothing changes (exact too, but diagonal runs advance one cell per iteration).

Also: ``candidates`` (frontier mask + ``find_candidates``) on a half-explored belief, and how the
exact field's cost grows with the world size (20, 40, 80 m at 0.1 m, batch 1, against scipy).

Timings: compile separately, then over ``--repeats`` calls with ``block_until_ready`` the median
wall time and the median CPU time of this process (``time.process_time``); ms per field = time /
batch. By default XLA runs on one pinned thread, so the CPU time is the cost on one core and does
not grow when other work shares the machine (wall time does); ``--all-threads`` lets XLA use every
core. Prints a table and writes JSON (default ``results/bench_planning.json``).

    python eval/bench_planning.py [--batches 1 64] [--repeats 3] [--out results/bench_planning.json] [--quick]
"""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

# eval/harness.py, the set-up every eval script shares, loaded from beside this file (its docstring: why).
_spec = importlib.util.spec_from_file_location("harness", Path(__file__).with_name("harness.py"))
harness = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(harness)

if "--all-threads" not in sys.argv:  # before jax starts its thread pools
    harness.limit_threads(blas=())
    harness.pin_one_cpu()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from jaxplore.config import EnvConfig  # noqa: E402
from jaxplore.sim import frontiers, grid, planning, worlds  # noqa: E402
from jaxplore.sim.planning_reference import dijkstra_field  # noqa: E402

SQRT2 = math.sqrt(2.0)


# ---------------------------------------------------------------------------------- reference
scipy_field = dijkstra_field  # the scipy reference (jaxplore.sim.planning_reference)


# ------------------------------------------------------------------------------ scan-jacobi
def _minplus_scan(values, steps, axis, reverse):
    def combine(left, right):
        a1, b1 = left
        a2, b2 = right
        return a1 + a2, jnp.minimum(b1 + a2, b2)

    return jax.lax.associative_scan(combine, (steps, values), axis=axis, reverse=reverse)[1]


def scan_jacobi_field(passable, start, max_iters=100_000):
    """Rows/columns by min-plus associative scans, one diagonal step per iteration (exact, slow)."""
    p = passable.astype(bool)
    field = planning._initial_field(p, jnp.asarray(start, jnp.int32))
    step = jnp.where(p, 1.0, jnp.inf).astype(jnp.float32)

    def iterate(f):
        for axis in (0, 1):
            for reverse in (False, True):
                f = _minplus_scan(f, step, axis, reverse)
        best = f
        for dr in (-1, 1):
            for dc in (-1, 1):
                ok = p & grid.shift(p, dr, 0) & grid.shift(p, 0, dc)
                best = jnp.minimum(
                    best, jnp.where(ok, grid.shift(f, dr, dc, fill=jnp.inf) + np.float32(SQRT2), jnp.inf)
                )
        return jnp.where(p, best, jnp.inf)

    def body(carry):
        i, f, _ = carry
        g = iterate(f)
        return i + 1, g, jnp.any(g != f)

    _, f, _ = jax.lax.while_loop(lambda c: c[2] & (c[0] < max_iters), body, (0, field, True))
    return f


# ----------------------------------------------------------------------------------- helpers
def max_rel_error(field, ref) -> float:
    field = np.asarray(field)
    if not np.array_equal(np.isfinite(field), np.isfinite(ref)):
        return float("inf")
    finite = np.isfinite(ref)
    return float(np.max(np.abs(field[finite] - ref[finite]) / np.maximum(ref[finite], 1.0)))


def mean_excess(field, ref) -> tuple[float, float]:
    """(mean relative excess over the exact distance, fraction of exactly reachable cells reached)."""
    field = np.asarray(field)
    both = np.isfinite(field) & np.isfinite(ref)
    if (np.isfinite(field) & ~np.isfinite(ref)).any() or (field[both] < ref[both] - 1e-3).any():
        return float("inf"), 0.0  # would be a bug: never below the exact distance, never beyond reach
    excess = (field[both] - ref[both]) / np.maximum(ref[both], 1.0)
    return float(excess.mean()), float(both.sum() / max(np.isfinite(ref).sum(), 1))


def make_worlds(n: int, seed: int, cfg: EnvConfig):
    keys = jax.random.split(jax.random.key(seed), n)
    w = worlds.generate_batch(keys, cfg)
    inflated = jax.vmap(lambda o: grid.dilate(o, cfg.robot_radius_m / cfg.resolution_m))(w.occupied)
    passable = np.asarray(~inflated)
    starts = np.asarray(grid.world_to_cell(w.start[:, :2], cfg.resolution_m)).astype(np.int32)
    return passable, starts, np.asarray(w.occupied)


def half_explored(occupied: np.ndarray, start, radius_cells: int) -> np.ndarray:
    """Belief with the free cells within a box of ``radius_cells`` of the start known."""
    belief = np.full(occupied.shape, grid.UNKNOWN, np.int8)
    r0, c0 = max(start[0] - radius_cells, 0), max(start[1] - radius_cells, 0)
    window = (slice(r0, start[0] + radius_cells), slice(c0, start[1] + radius_cells))
    belief[window] = np.where(occupied[window], grid.OCCUPIED, grid.FREE)
    return belief


def row(variant: str, batch: int, wall: float, cpu: float, compile_s: float, **extra) -> dict:
    """A table row: per-field (or per-belief) wall and CPU ms of a call on ``batch`` inputs."""
    return {
        "variant": variant,
        "batch": batch,
        "ms_per_field": wall / batch * 1e3,
        "cpu_ms_per_field": cpu / batch * 1e3,
        "compile_s": compile_s,
        **extra,
    }


def scipy_refs(passable, starts, n: int):
    """The scipy fields of the first ``n`` worlds, and the wall and CPU seconds one of them took."""
    clock = harness.Clock()
    refs = [scipy_field(passable[i], starts[i]) for i in range(n)]
    return refs, clock.wall / n, clock.cpu / n


def field_rows(passable, starts, refs, batches, args) -> list[dict]:
    """A row per field variant (module docstring) and batch size, checked against ``refs``."""
    variants = {
        "sweeps": jax.jit(jax.vmap(planning.distance_field_with_cycles)),
        "sweeps-batched": jax.jit(jax.vmap(lambda p, s: planning._single_field(p, s, 1024))),
        "coarse-2": jax.jit(jax.vmap(lambda p, s: planning.distance_field_coarse(p, s, 2))),
        "coarse-4": jax.jit(jax.vmap(lambda p, s: planning.distance_field_coarse(p, s, 4))),
        "scan-jacobi": jax.jit(jax.vmap(scan_jacobi_field)),
    }
    rows = []
    for name, fn in variants.items():
        for b in batches:
            if name == "scan-jacobi" and b > (4 if args.quick else 1):
                continue  # far too slow to be worth the machine time
            p, s = jnp.asarray(passable[:b]), jnp.asarray(starts[:b])
            out, wall, cpu, compile_s = harness.timed(
                fn, p, s, repeats=args.repeats if name != "scan-jacobi" else 1
            )
            field, cycles = out if isinstance(out, tuple) else (out, None)
            checked = range(min(b, len(refs)))
            r = row(name, b, wall, cpu, compile_s)
            r["cycles"] = None if cycles is None else [int(c) for c in np.asarray(cycles)]
            if name.startswith("coarse"):
                excess = [mean_excess(field[i], refs[i]) for i in checked]
                err = float(np.mean([e for e, _ in excess]))
                r.update(mean_rel_excess=err, reach=float(np.mean([x for _, x in excess])), max_rel_err=None)
            else:
                err = max(max_rel_error(field[i], refs[i]) for i in checked)
                r["max_rel_err"] = err
            rows.append(r)
            print(
                f"  {name:15s} B={b:3d}  {wall / b * 1e3:8.2f} ms/field wall, {cpu / b * 1e3:8.2f} CPU "
                f"(compile {compile_s:.1f} s, err {err:.1e})",
                flush=True,
            )
    return rows


def candidate_rows(cfg: EnvConfig, occupied, starts, batches, repeats: int) -> list[dict]:
    """The candidate step (frontier mask + ``find_candidates``), alone and after the field, on
    half-explored beliefs."""
    n_max = max(batches)
    beliefs = np.stack([half_explored(occupied[i], starts[i], cfg.grid_cells // 4) for i in range(n_max)])
    inflation = cfg.robot_radius_m / cfg.resolution_m
    field_of = lambda belief, start: planning.distance_field(planning.passable(belief, inflation), start)

    def candidates_only(belief, field, key):
        mask = frontiers.frontier_mask(belief)
        return frontiers.find_candidates(
            belief, mask, field, key, cfg.frontier, cfg.resolution_m, cfg.sensor.range_max_m
        )

    decide = lambda belief, start, key: candidates_only(belief, field_of(belief, start), key)
    rows = []
    for b in batches:
        bl, st = jnp.asarray(beliefs[:b]), jnp.asarray(starts[:b])
        keys = jax.random.split(jax.random.key(1), b)
        fields = jax.jit(jax.vmap(field_of))(bl, st)
        for name, fn, fargs in [
            ("candidates", jax.jit(jax.vmap(candidates_only)), (bl, fields, keys)),
            ("field+candidates", jax.jit(jax.vmap(decide)), (bl, st, keys)),
        ]:
            out, wall, cpu, compile_s = harness.timed(fn, *fargs, repeats=repeats)
            n_valid = float(np.mean(np.asarray(out.valid).sum(axis=-1)))
            rows.append(row(name, b, wall, cpu, compile_s, mean_valid_candidates=n_valid))
            print(
                f"  {name:17s} B={b:3d}  {wall / b * 1e3:8.2f} ms/belief wall, {cpu / b * 1e3:8.2f} CPU "
                f"(compile {compile_s:.1f} s, {n_valid:.1f} candidates)",
                flush=True,
            )
    return rows


def size_rows(sizes, seed: int, repeats: int) -> list[dict]:
    """How the exact field's cost grows with the world size (batch 1, two worlds each, against scipy)."""
    rows = []
    for size in sizes:
        scfg = EnvConfig.paper(size_m=size)
        sp, ss, _ = make_worlds(2, seed, scfg)
        sref, _, s_cpu = scipy_refs(sp, ss, 2)
        s_cpu *= 1e3
        fn = jax.jit(planning.distance_field_with_cycles)
        cpus, cyc = [], []
        for i in range(2):
            (field, cycles), _, cpu, _ = harness.timed(
                fn, jnp.asarray(sp[i]), jnp.asarray(ss[i]), repeats=repeats
            )
            assert max_rel_error(field, sref[i]) < 1e-4
            cpus.append(cpu * 1e3)
            cyc.append(int(cycles))
        rows.append(
            {
                "size_m": size,
                "cells": scfg.grid_cells,
                "cpu_ms_per_field": float(np.mean(cpus)),
                "scipy_cpu_ms": s_cpu,
                "cycles": cyc,
            }
        )
        print(
            f"  size {size:4.0f} m  {np.mean(cpus):8.2f} ms/field CPU, scipy {s_cpu:8.2f} ms, cycles {cyc}",
            flush=True,
        )
    return rows


def print_tables(rows, cand_rows, sizes, scipy_cpu_ms: float) -> None:
    print()
    print(
        f"{'variant':17s} {'batch':>5s} {'wall ms':>9s} {'CPU ms':>8s} {'compile s':>9s} "
        f"{'max rel err':>11s} {'CPU vs scipy':>12s}"
    )
    for r in rows:
        err = (
            f"{r['max_rel_err']:11.1e}"
            if r.get("max_rel_err") is not None
            else f"+{100 * r['mean_rel_excess']:4.1f}% r{r['reach']:.2f}"
        )
        print(
            f"{r['variant']:17s} {r['batch']:5d} {r['ms_per_field']:9.2f} {r['cpu_ms_per_field']:8.2f} "
            f"{r['compile_s']:9.1f} {err:>11s} {scipy_cpu_ms / r['cpu_ms_per_field']:11.1f}x"
        )
    for r in cand_rows:
        print(
            f"{r['variant']:17s} {r['batch']:5d} {r['ms_per_field']:9.2f} "
            f"{r['cpu_ms_per_field']:8.2f} {r['compile_s']:9.1f}"
        )
    print(
        "(ms per field or per belief; CPU = this process's "
        "CPU time; coarse: mean excess over exact, r = reach)"
    )
    print(f"\n{'world':>6s} {'cells':>6s} {'sweeps CPU ms':>13s} {'scipy CPU ms':>12s} {'cycles':>8s}")
    for r in sizes:
        print(
            f"{r['size_m']:5.0f}m {r['cells']:5d}^2 {r['cpu_ms_per_field']:13.2f} "
            f"{r['scipy_cpu_ms']:12.2f} {str(r['cycles']):>8s}"
        )


# -------------------------------------------------------------------------------------- main
def main(argv=None) -> int:
    ap = harness.parser(__doc__)
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 64])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--check", type=int, default=4, help="fields per batch checked against scipy")
    ap.add_argument(
        "--quick", action="store_true", help="smaller grids (20 m) and batches (1, 4): a smoke run"
    )
    harness.add_out_argument(ap, "bench_planning.json")
    ap.add_argument(
        "--all-threads", action="store_true", help="let XLA use every core (default: one pinned thread)"
    )
    args = ap.parse_args(argv)

    cfg = EnvConfig.paper(size_m=20.0) if args.quick else EnvConfig.paper()
    batches = [1, 4] if args.quick else args.batches
    n_max = max(batches)
    print(
        f"building {n_max} worlds of {cfg.size_m:g} m at {cfg.resolution_m} m ({cfg.grid_cells}^2 cells) ...",
        flush=True,
    )
    passable, starts, occupied = make_worlds(n_max, args.seed, cfg)
    refs, scipy_wall, scipy_cpu = scipy_refs(passable, starts, min(args.check, n_max))
    rows = [row("scipy", 1, scipy_wall, scipy_cpu, 0.0, max_rel_err=0.0, cycles=None)]
    rows += field_rows(passable, starts, refs, batches, args)
    cand_rows = candidate_rows(cfg, occupied, starts, batches, args.repeats)
    sizes = size_rows([10.0, 20.0] if args.quick else [20.0, 40.0, 80.0], args.seed + 1, args.repeats)
    print_tables(rows, cand_rows, sizes, rows[0]["cpu_ms_per_field"])

    result = {
        "grid": list(cfg.shape),
        "resolution_m": cfg.resolution_m,
        "size_m": cfg.size_m,
        "repeats": args.repeats,
        "xla_threads": "all" if args.all_threads else 1,
        "machine": harness.machine_info("platform", "processor", "cpus", "jax", "device"),
        "fields": rows,
        "candidates": cand_rows,
        "sizes": sizes,
    }
    harness.write_json(args.out, result)
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
