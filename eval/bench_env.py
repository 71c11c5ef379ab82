"""Benchmark of full decisions per second: choose, drive, scan, update the belief, re-plan.

One decision is what ``ExplorationEnv.step`` does after the nearest-frontier baseline chose a
candidate: extract the path to it, drive along it scanning every ``scan_spacing_m`` of travel and
on arrival (exact ray cast + belief update per scan), then the passable grid, the distance field,
the frontier mask, the clustered candidates with their gains and distances, coverage and
termination for the next decision. The default setting is the paper's (``EnvConfig.paper()``: a
40 x 40 m world at 0.1 m, 400 x 400 cells, 171-beam decimated URG-04LX, a scan every 0.5 m).

What is timed, per batch size ``B`` (``--batches``, default 1 4 16 64 256):

* ``jax.jit(jax.vmap(lambda s: env.step(s, baselines.nearest(s))))``, compiled ahead of time
  (``lower().compile()``, its time reported apart), every call ended by ``block_until_ready``.
* States come from real resets: ``B`` worlds from ``jaxplore.sim.worlds.generate_batch`` (generated
  once for the largest batch and sliced; a vmapped ``generate`` is much slower) passed to
  ``env.reset(key, world)`` under ``vmap``.
* A repeat is a trajectory of ``--steps`` consecutive decisions from those reset states (default
  30, a whole training episode: timing only the first decisions would misrepresent both sides,
  as the numpy graph search grows with the explored area while the JAX distance field sweeps the
  whole grid from the first decision on); every
  repeat replays the same trajectory (same worlds, same keys, so the same work), and the figure is
  the median over ``--repeats`` of ``active decisions / wall time``. Only decisions of environments
  whose episode had not ended count (an ended environment still costs compute inside the batch but
  is not a decision); a trajectory stops early once every episode of the batch has ended. CPU
  time of this process is recorded too: on a shared machine the wall time
  grows with other people's load, the CPU time much less.

Next to it, a plain numpy/scipy/scikit-learn implementation of the same decision for a single
environment, written here (``NumpyExplorer``): a numpy ray march for every scan along the path,
a numpy belief update, a ``scipy.ndimage`` frontier mask and inflation, ``scipy.sparse.csgraph
.dijkstra`` on the 8-connected no-corner-cutting graph (rebuilt each decision, as the belief
changed) with its predecessors for the path, scikit-learn ``KMeans`` seeded the same way as
``jaxplore.sim.frontiers`` (one seed per boundary, plus k-means++ restarts), and numpy disc counts for
the information gain. It runs in the same process on the same worlds (the first ``--numpy-worlds``
of the batch), timed per decision with each stage timed separately, and the ratio JAX / numpy is
reported at batch 1 and at the best batch.

``--profile`` (default on) times the parts of a JAX decision on its own, jitted and vmapped the
same way, on states halfway along the trajectory: path extraction (passable grid + descent), the
drive (every scan and belief update along the path), the passable grid + distance field, the
frontier mask, ``find_candidates``, and the rest (the whole step minus the parts).

Beside it, the floor table (``stages`` in the JSON, one row per stage: path extraction, drive,
passable grid, distance field alone, frontier mask, clustering, gains, observation, and the
policy forward, ``policy.step`` of the default CNN-LSTM on that observation, which the step
itself does not include) puts each stage's wall time per decision next to an estimate of its
floor on this machine, measured in the same run:

* memory floor: the bytes the stage must read and write, the sizes of its input and output
  arrays (shapes x dtypes; for a stage handed the whole state, only the fields it reads), over
  the batch, streamed by the trivial kernel ``x + 1`` (jitted, float32, reading and writing that
  many bytes, ``block_until_ready``, best of 20), per decision. It includes one call's fixed cost.
* dispatch floor: the loop iterations the stage ran (``loop_trips``: the field's cycles x the
  rows and columns its sweeps visit, per world, as ``sequential_vmap`` solves them one by one;
  the drive's scans and the path descent's steps, to the batch's longest; for the clustering a
  lower bound: k-means++ seeding steps plus one step per Lloyd run and labelling) x the measured
  cost of one iteration of a trivial ``fori_loop`` with a dynamic trip count whose body updates one
  row of a grid of the same shape ((t(20000) - t(0)) / 20000, best of 10), per decision.

``floor_ms`` is the larger of the two and ``time_over_floor`` the stage's wall time over it. The
floor ignores arithmetic (FLOPs: the policy's convolutions, the ray casts), the traffic of
intermediate arrays and of a loop's repeated passes over its data (a sweep rereads its row), and
the loops inside a loop's body (the ray traversal inside each scan). The memory floor bounds any
implementation of the stage's inputs and outputs; the dispatch floor only one with the present
loop structure (fewer iterations lower it).

``--sizes 20 40 60 80`` adds the growth of a decision's cost with the world size, at batch 1 and
at the best batch of the main table (capped by ``--sizes-max-batch``, default 16, and timed over
``--sizes-repeats`` trajectories, default 1, to keep the run short; the main size reuses the main
table), with the numpy version on one world of each size.

The 2 cores of the development machine are shared by a whole team: the load average
(``os.getloadavg()``) before and after is recorded in the JSON next to the figures. Prints a table
and writes JSON (default ``results/bench_env.json``).

    python eval/bench_env.py [--batches 1 4 16 64 256] [--resolution 0.1] [--size 40]
                             [--sizes 20 40 60 80] [--steps 30] [--repeats 3] [--quick]
                             [--out results/bench_env.json] [--one-thread]
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import sys
import time
from pathlib import Path

# eval/harness.py, the set-up every eval script shares, loaded from beside this file (its docstring: why).
_spec = importlib.util.spec_from_file_location("harness", Path(__file__).with_name("harness.py"))
harness = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(harness)

# Before jax starts: the thread pinning and the host device count are fixed at start-up.
if "--one-thread" in sys.argv:
    harness.limit_threads(blas=("OMP_NUM_THREADS",))  # OpenMP: scikit-learn's KMeans
    harness.pin_one_cpu()
harness.host_devices_from_argv(sys.argv)

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from scipy import ndimage  # noqa: E402
from scipy.sparse.csgraph import dijkstra  # noqa: E402
from sklearn.cluster import KMeans  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

from jaxplore.config import EnvConfig, FrontierConfig, SensorConfig  # noqa: E402
from jaxplore.sim import candidates as cand  # noqa: E402
from jaxplore.sim import frontiers, grid, planning, worlds  # noqa: E402
from jaxplore.sim.env import ExplorationEnv  # noqa: E402
from jaxplore.sim.planning_reference import grid_graph  # noqa: E402
from jaxplore.study import baselines  # noqa: E402

# The default frontier rule (FrontierConfig.neighbourhood): a cell's four edge neighbours.
FOUR_NEIGHBOURS = ndimage.generate_binary_structure(2, 1)
SQRT2 = math.sqrt(2.0)
UNKNOWN, FREE, OCCUPIED = grid.UNKNOWN, grid.FREE, grid.OCCUPIED


# ================================================================================ numpy version
def disc_structure(radius_cells: float) -> np.ndarray:
    """bool[2r+1, 2r+1]: cells whose centres lie within ``radius_cells`` of the middle one."""
    r = int(np.floor(radius_cells))
    d = np.arange(-r, r + 1)
    return d[:, None] ** 2 + d[None, :] ** 2 <= radius_cells**2 + 1e-9


def footprint_structure(radius_cells: float) -> np.ndarray:
    """bool[2r+1, 2r+1]: cells, as whole squares, that a disc of ``radius_cells`` around the middle
    cell's centre touches (the robot's body, as ``jaxplore.sim.grid.footprint_offsets``)."""
    r = int(np.ceil(radius_cells)) + 1
    gap = np.maximum(np.abs(np.arange(-r, r + 1)) - 0.5, 0.0)
    return gap[:, None] ** 2 + gap[None, :] ** 2 <= radius_cells**2 + 1e-9


class NumpyExplorer:
    """One environment, the same decision as ``ExplorationEnv.step`` in plain numpy/scipy/sklearn.

    Not bit-identical to the JAX environment (a ray march instead of the exact traversal, scikit-
    learn's k-means instead of the JAX one), but the same algorithm doing the same work: the same
    scans along the same kind of path, the same belief rule, frontier rule, graph, candidate
    method (boundary-seeded k-means with k-means++ restarts on a 256-point prefix, refined on all
    points) and gain disc. ``timings`` accumulates seconds per stage.
    """

    STAGES = ("choose+path", "drive (scans)", "passable+field", "frontier mask", "candidates", "rest")

    def __init__(
        self, cfg: EnvConfig, occupied: np.ndarray, start: np.ndarray, explorable: np.ndarray, seed: int = 0
    ):
        self.cfg = cfg
        self.res = cfg.resolution_m
        self.occupied = np.asarray(occupied, bool)
        self.explorable = np.asarray(explorable, bool)
        self.n_explorable = max(int(self.explorable.sum()), 1)
        self.rng = np.random.default_rng(seed)
        sensor = cfg.sensor
        self.beam_angles = sensor.beam_angles().astype(np.float64)
        self.range_max = sensor.range_max_m
        step = sensor.step_fraction * self.res
        self.march = np.arange(1, int(np.ceil(self.range_max / step)) + 1) * step  # metres along a beam
        self.window = int(np.ceil(self.range_max / self.res)) + 1
        inflation = cfg.planning.inflation_m
        self.inflation_cells = (cfg.robot_radius_m if inflation is None else inflation) / self.res
        self.inflate = footprint_structure(self.inflation_cells)
        self.body = footprint_structure(cfg.robot_radius_m / self.res)
        self.visit_disc = disc_structure(cfg.visited_radius_m / self.res)
        fc = cfg.frontier
        radius_m = fc.gain_radius_m if fc.gain_radius_m is not None else sensor.range_max_m
        self.gain_disc = disc_structure(radius_m / self.res).astype(np.int32)
        self.max_path = int(math.ceil(cfg.max_scans_per_step * cfg.scan_spacing_m / self.res)) + 2
        self.timings = dict.fromkeys(self.STAGES, 0.0)
        self.scans = 0

        h, w = self.occupied.shape
        self.pose = np.asarray(start, np.float64).copy()
        self.belief = np.full((h, w), UNKNOWN, np.int8)
        rc = self.cell(self.pose[:2])
        body = self.stamp(rc, self.body)
        self.belief[body & ~self.occupied] = FREE
        self.scan_and_integrate(self.pose)
        self.visited = self.stamp(rc, self.visit_disc)
        self.step_count, self.travelled, self.total_gain = 0, 0.0, 0.0
        self.observe()

    # ------------------------------------------------------------------------------- helpers
    def cell(self, xy) -> tuple[int, int]:
        return int(np.floor(xy[1] / self.res)), int(np.floor(xy[0] / self.res))

    def stamp(self, rc, structure: np.ndarray) -> np.ndarray:
        """bool[H, W]: ``structure`` centred on cell ``rc``, clipped to the grid."""
        h, w = self.occupied.shape
        out = np.zeros((h, w), bool)
        r = structure.shape[0] // 2
        r0, r1, c0, c1 = rc[0] - r, rc[0] + r + 1, rc[1] - r, rc[1] + r + 1
        out[max(r0, 0) : min(r1, h), max(c0, 0) : min(c1, w)] = structure[
            max(0, -r0) : structure.shape[0] - max(0, r1 - h),
            max(0, -c0) : structure.shape[1] - max(0, c1 - w),
        ]
        return out

    # ------------------------------------------------------------------------ scan + update
    def scan_and_integrate(self, pose) -> int:
        """Ray-march every beam from ``pose`` and write free / occupied cells; returns the gain."""
        self.scans += 1
        h, w = self.occupied.shape
        angles = pose[2] + self.beam_angles
        dx, dy = np.cos(angles)[:, None], np.sin(angles)[:, None]
        col = np.floor((pose[0] + dx * self.march) / self.res).astype(np.int64)  # [beams, samples]
        row = np.floor((pose[1] + dy * self.march) / self.res).astype(np.int64)
        inside = (row >= 0) & (row < h) & (col >= 0) & (col < w)
        hit = np.zeros(row.shape, bool)
        hit[inside] = self.occupied[row[inside], col[inside]]
        any_hit = hit.any(axis=1)
        first = np.where(any_hit, hit.argmax(axis=1), row.shape[1])
        before = (np.arange(row.shape[1])[None, :] < first[:, None]) & inside

        rc = self.cell(pose)
        r0, c0 = max(rc[0] - self.window, 0), max(rc[1] - self.window, 0)
        r1, c1 = min(rc[0] + self.window + 1, h), min(rc[1] + self.window + 1, w)
        old = self.belief[r0:r1, c0:c1].copy()
        free_r, free_c = row[before], col[before]
        self.belief[free_r, free_c] = np.maximum(self.belief[free_r, free_c], FREE)
        if 0 <= rc[0] < h and 0 <= rc[1] < w:
            self.belief[rc] = max(self.belief[rc], FREE)
        beams = np.flatnonzero(any_hit)
        self.belief[row[beams, first[beams]], col[beams, first[beams]]] = OCCUPIED
        return int(np.count_nonzero((old == UNKNOWN) & (self.belief[r0:r1, c0:c1] != UNKNOWN)))

    # ----------------------------------------------------------------------------- planning
    def passable(self) -> np.ndarray:
        blocked = ndimage.binary_dilation(self.belief == OCCUPIED, structure=self.inflate)
        p = (self.belief == FREE) & ~blocked
        rc = self.cell(self.pose)
        p[rc] |= self.belief[rc] == FREE
        return p

    def observe(self) -> None:
        """Field, frontiers, candidates, coverage and done for the current belief and pose."""
        t0 = time.perf_counter()
        h, w = self.belief.shape
        rc = self.cell(self.pose)
        p = self.passable()
        if p[rc]:
            dist, pred = dijkstra(
                grid_graph(p), directed=False, indices=rc[0] * w + rc[1], return_predecessors=True
            )
        else:
            dist, pred = np.full(h * w, np.inf), np.full(h * w, -9999)
        self.field, self.pred = dist.reshape(h, w), pred
        t1 = time.perf_counter()
        unknown = self.belief == UNKNOWN
        frontier = ndimage.binary_dilation(unknown, structure=FOUR_NEIGHBOURS) & (self.belief == FREE)
        frontier &= ~self.visited
        reach = frontier & np.isfinite(self.field)
        self.frontier_left = bool(reach.any())
        t2 = time.perf_counter()
        self.candidates = self.find_candidates(reach, unknown)
        t3 = time.perf_counter()
        known = self.belief != UNKNOWN
        self.coverage = float(np.count_nonzero(known & self.explorable)) / self.n_explorable
        self.done = (
            (not self.frontier_left)
            or self.coverage >= self.cfg.coverage_done
            or self.step_count >= self.cfg.i_max
        )
        t4 = time.perf_counter()
        self.timings["passable+field"] += t1 - t0
        self.timings["frontier mask"] += t2 - t1
        self.timings["candidates"] += t3 - t2
        self.timings["rest"] += t4 - t3

    def find_candidates(self, reach: np.ndarray, unknown: np.ndarray) -> dict:
        """Boundary-seeded k-means over reachable frontier cells (as ``jaxplore.sim.frontiers``)."""
        fc: FrontierConfig = self.cfg.frontier
        empty = {"rc": np.zeros((0, 2), int), "gain": np.zeros(0), "distance": np.zeros(0)}
        points = np.argwhere(reach)
        n_frontier = len(points)
        if n_frontier == 0:
            return empty
        points = points[self.rng.permutation(n_frontier)[: fc.max_points]]
        scale = n_frontier / len(points)
        block = fc.block_cells(self.cfg.resolution_m)
        labels, n_labels = ndimage.label(_coarse(reach, block), structure=np.ones((3, 3), bool))
        point_label = labels[points[:, 0] // block, points[:, 1] // block]
        counts = np.bincount(point_label, minlength=n_labels + 1)
        keep_label = counts * scale >= fc.min_boundary_cells(self.cfg.resolution_m)
        keep_label[0] = False
        points = points[keep_label[point_label]]
        point_label = point_label[keep_label[point_label]]
        kept = np.flatnonzero(keep_label)
        if len(kept) == 0:
            return empty
        top = kept[np.argsort(-counts[kept], kind="stable")][: fc.k_max]
        k = len(top)
        seeds = np.stack([points[point_label == lab].mean(axis=0) for lab in top])
        fpoints = points.astype(np.float64)
        sub = fpoints[:256]
        start = seeds
        if fc.kmeans_inits > 1 and len(sub) >= k:
            seeded = KMeans(k, init=seeds, n_init=1, max_iter=fc.kmeans_iters).fit(sub)
            restart = KMeans(
                k,
                init="k-means++",
                n_init=fc.kmeans_inits - 1,
                max_iter=fc.kmeans_iters,
                random_state=int(self.rng.integers(2**31)),
            ).fit(sub)
            start = (restart if restart.inertia_ < seeded.inertia_ else seeded).cluster_centers_
        km = KMeans(k, init=start, n_init=1, max_iter=fc.kmeans_iters).fit(fpoints)
        assign, centres = km.labels_, km.cluster_centers_
        rc, sizes = [], []
        for j in range(k):
            members = points[assign == j]
            if len(members):
                rc.append(members[np.argmin(np.sum((members - centres[j]) ** 2, axis=1))])
                sizes.append(len(members))
        rc = np.asarray(rc)[np.argsort(-np.asarray(sizes), kind="stable")]
        r = self.gain_disc.shape[0] // 2
        padded = np.pad(unknown.astype(np.int32), r)
        gain = np.array(
            [np.sum(padded[a : a + 2 * r + 1, b : b + 2 * r + 1] * self.gain_disc) for a, b in rc], float
        )
        distance = self.field[rc[:, 0], rc[:, 1]] * self.res
        return {"rc": rc, "gain": gain, "distance": distance}

    # -------------------------------------------------------------------------------- step
    def path_to(self, goal) -> np.ndarray:
        """int[L, 2] cells from the robot to ``goal`` (its first ``max_path`` cells), by predecessors."""
        h, w = self.belief.shape
        node, nodes = goal[0] * w + goal[1], []
        while node >= 0:
            nodes.append(node)
            node = self.pred[node]
        nodes = np.asarray(nodes[::-1][: self.max_path])
        return np.stack([nodes // w, nodes % w], axis=-1)

    def step(self) -> dict:
        """One decision with the nearest-frontier rule; returns its distance (m), gain and scans."""
        cfg = self.cfg
        t0 = time.perf_counter()
        cand = self.candidates
        if self.done or len(cand["rc"]) == 0:
            return {"active": False, "distance": 0.0, "gain": 0.0, "scans": 0}
        goal = cand["rc"][int(np.argmin(cand["distance"]))]
        path = self.path_to(goal)
        centres = np.stack([(path[:, 1] + 0.5) * self.res, (path[:, 0] + 0.5) * self.res], axis=-1)
        centres[0] = self.pose[:2]
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(centres, axis=0), axis=-1))])
        drive = min(arc[-1], cfg.max_scans_per_step * cfg.scan_spacing_m)
        n_scans = int(np.ceil(drive / cfg.scan_spacing_m - 1e-6))
        t1 = time.perf_counter()
        gain, yaw = 0, self.pose[2]
        for k in range(n_scans):
            s = min((k + 1) * cfg.scan_spacing_m, drive)
            i = int(np.clip(np.searchsorted(arc, s, side="left") - 1, 0, len(arc) - 2))
            seg = max(arc[i + 1] - arc[i], 1e-9)
            t = np.clip((s - arc[i]) / seg, 0.0, 1.0)
            delta = centres[i + 1] - centres[i]
            if np.linalg.norm(delta) > 1e-9:
                yaw = math.atan2(delta[1], delta[0])
            self.pose = np.array([*(centres[i] + t * delta), yaw])
            gain += self.scan_and_integrate(self.pose)
        t2 = time.perf_counter()
        self.visited |= self.stamp(self.cell(self.pose), self.visit_disc)
        self.step_count += 1
        self.travelled += drive
        self.total_gain += gain
        self.timings["choose+path"] += t1 - t0
        self.timings["drive (scans)"] += t2 - t1
        self.timings["rest"] += time.perf_counter() - t2
        self.observe()
        return {"active": True, "distance": float(drive), "gain": float(gain), "scans": n_scans}


def _coarse(mask: np.ndarray, block: int) -> np.ndarray:
    """bool[ceil(H / block), ceil(W / block)]: whether any cell of each block is set."""
    h, w = mask.shape
    padded = np.pad(mask, ((0, -h % block), (0, -w % block)))
    return padded.reshape(padded.shape[0] // block, block, padded.shape[1] // block, block).any(axis=(1, 3))


# ==================================================================================== JAX side
TARGET_DECISIONS_PER_S = {0.2: 1000, 0.1: 250}
"""Issue 14's targets on the 2-core CPU, by resolution (m): full decisions per second, best batch."""


def step_fn(env: ExplorationEnv, mesh=None):
    """The benchmarked decision: nearest frontier, then ``env.step``, vmapped and jitted; with a
    device ``mesh``, each device steps its own block of the batch (``shard_map``, as data-parallel
    training does)."""
    one = lambda s: env.step(s, baselines.nearest(s))
    if mesh is not None and mesh.size > 1:
        from jaxplore.training.distributed import per_device

        one = per_device(one, mesh)
    return jax.jit(jax.vmap(one))


def take(tree, n: int):
    return jax.tree.map(lambda x: x[:n], tree)


def scans_of(distance: np.ndarray, cfg: EnvConfig) -> np.ndarray:
    """int[...]: scans a drive of ``distance`` metres takes (as ``ExplorationEnv._drive``)."""
    return np.ceil(np.asarray(distance) / cfg.scan_spacing_m - 1e-6).astype(int).clip(0)


def scans_run(n: np.ndarray, chunk) -> int:
    """Scans a vmapped drive loop runs for drives of ``n`` scans: the longest drive's count for
    every member of a batch, or of each chunk (``jaxplore.sim.batching``; drives ordered by their
    length, as the chunks order them by path distance, so this is an estimate)."""
    n = np.sort(np.asarray(n).ravel())
    if chunk is None or n.size <= chunk:
        return int(n.max(initial=0)) * n.size
    return int(sum(int(c.max()) * c.size for c in np.split(n, range(chunk, n.size, chunk))))


def run_trajectories(step, states, cfg: EnvConfig, steps: int, repeats: int, chunk=None) -> dict:
    """Replay ``steps`` decisions from ``states`` ``repeats`` times; rates from active decisions.

    Returns the per-repeat rates, their median, the states halfway along (for the profile), and
    what the decisions did (mean distance, gain, scans; the scans the batch executed: under
    ``vmap`` the drive loop runs as many scans as the longest drive of the batch, for everyone).
    """
    rates, cpu_rates, walls, cpus = [], [], [], []
    middle, work = states, None
    for rep in range(repeats):
        s, active_total, wall, cpu = states, 0, 0.0, 0.0
        dist, gain, scans, executed = [], [], [], 0
        for t in range(steps):
            if rep == 0 and t == steps // 2:
                middle = s
            if bool(np.all(np.asarray(s.done))):
                break  # every episode of the batch has ended: further steps would be no-ops
            (s_next, info), w, c = harness.call(step, s)
            wall += w
            cpu += c
            active = np.asarray(s_next.step_count - s.step_count) > 0
            active_total += int(active.sum())
            if rep == 0:
                d = np.asarray(info.distance)
                n = scans_of(d, cfg)
                dist += d[active].tolist()
                gain += np.asarray(info.gain)[active].tolist()
                scans += n[active].tolist()
                executed += scans_run(n, chunk)
            s = s_next
        rates.append(active_total / wall if wall > 0 else 0.0)
        cpu_rates.append(active_total / cpu if cpu > 0 else 0.0)
        walls.append(wall)
        cpus.append(cpu)
        if rep == 0:
            # Episodes that ended with frontier cells left unreached before i_max and below the
            # coverage threshold: the env found no reachable frontier (worth a look when > 0).
            ended = np.asarray(
                s.done & ~s.frontier_left & (s.step_count < cfg.i_max) & (s.coverage < cfg.coverage_done)
            )
            work = {
                "ended_no_reachable_frontier": int(ended.sum()),
                "final_coverage_mean": float(np.mean(np.asarray(s.coverage))),
                "active_decisions": active_total,
                "decisions_slots": steps * int(np.shape(states.done)[0]),
                "mean_distance_m": float(np.mean(dist)) if dist else 0.0,
                "mean_gain_cells": float(np.mean(gain)) if gain else 0.0,
                "mean_scans": float(np.mean(scans)) if scans else 0.0,
                "scans_needed": int(np.sum(scans)),
                "scans_executed": executed,
            }
    return {
        "decisions_per_s": float(np.median(rates)),
        "decisions_per_cpu_s": float(np.median(cpu_rates)),
        "rates": rates,
        "wall_s": walls,
        "cpu_s": cpus,
        **work,
        "middle": middle,
    }


def component_fns(env: ExplorationEnv):
    """The parts of a decision, each ``jit(vmap(...))`` over a batch of states (module docstring),
    and the pieces of ``find_candidates`` (the ``cand_*`` entries)."""
    cfg = env.cfg
    res, fc = cfg.resolution_m, cfg.frontier

    def path(s):
        chosen = baselines.nearest(s)
        return planning.extract_path(
            s.field, env.passable(s.belief, s.pose), s.candidates.rc[chosen], env.max_path_cells
        )

    def drive(s, path_rc, n_path):
        active = ~s.done
        return env._drive(s, path_rc, n_path, active, s.key)  # belief, pose, gain, distance

    def field(belief, pose):
        rc = grid.world_to_cell(pose[:2], res)
        return planning.distance_field_with_cycles(
            env.passable(belief, pose), rc, max_sweeps=cfg.planning.max_sweeps
        )

    def mask(belief, visited, fld):
        f = frontiers.frontier_mask(belief, fc.neighbourhood) & ~visited
        return f, jnp.any(f & jnp.isfinite(fld))

    def candidates(belief, f, fld, key):
        return frontiers.find_candidates(belief, f, fld, key, fc, res, cfg.sensor.range_max_m)

    def cand_sample(reach, key):
        # Step 2 of find_candidates: the random subset of frontier cells by a top-k over the grid.
        flat = reach.reshape(-1)
        score = jnp.where(flat, 1.0 + jax.random.uniform(key, flat.shape), 0.0)
        return jax.lax.top_k(score, min(fc.max_points, flat.size))

    def cand_boundaries(reach):
        return cand.label_components(cand.coarse_mask(reach, fc.block_cells(res)))

    def cand_cluster(reach, key):
        return frontiers.cluster_frontier(reach, key, fc, res)

    def cand_gain(belief, rc):
        return frontiers.information_gain(
            belief, rc, frontiers.gain_radius_cells(fc, res, cfg.sensor.range_max_m)
        )

    def passable(belief, pose):
        return env.passable(belief, pose)

    def field_alone(p, pose):
        rc = grid.world_to_cell(pose[:2], res)
        return planning.distance_field_with_cycles(p, rc, max_sweeps=cfg.planning.max_sweeps)

    fns = {
        "passable": passable,
        "field_alone": field_alone,
        "observation": env.observe,
        "path": path,
        "drive": drive,
        "field": field,
        "frontier_mask": mask,
        "candidates": candidates,
        "cand_sample": cand_sample,
        "cand_boundaries": cand_boundaries,
        "cand_cluster": cand_cluster,
        "cand_gain": cand_gain,
    }
    return {name: jax.jit(jax.vmap(fn)) for name, fn in fns.items()}


def profile(env: ExplorationEnv, step, states, repeats: int) -> dict:
    """Median wall and CPU ms per decision of each part, on ``states`` (compile times apart).

    ``parts`` add up to the step (``rest`` is the step minus the others: the state bookkeeping);
    ``candidate_parts`` split ``candidates``: the frontier subsample (a top-k over every cell),
    the boundary labelling, ``cluster_frontier`` as a whole (subsample + labelling + k-means), and
    the gain discs; what ``cluster`` leaves over after the first two is the k-means.
    """
    fns = component_fns(env)
    b = int(np.shape(states.done)[0])
    out, sub, extra, comp, moved = {}, {}, {}, {}, {}

    def run(name, *args, into=out, reads=None):
        # ``reads``: the arrays a stage handed the whole state reads of it (its memory floor's input).
        c, comp[name] = harness.compiled(fns[name], *args)
        res, wall, cpu, _ = harness.timed(c, *args, repeats=repeats)
        into[name] = {"wall_ms": wall / b * 1e3, "cpu_ms": cpu / b * 1e3}
        moved[name] = tree_bytes(args if reads is None else reads) + tree_bytes(res)
        return res

    s = states
    path_rc, n_path = run("path", s, reads=(s.field, s.belief, s.pose, s.candidates))
    drive_reads = (s.world.occupied, s.belief, s.pose, s.key, s.done, path_rc, n_path)
    belief, pose, _, distance = run("drive", s, path_rc, n_path, reads=drive_reads)
    fld, cycles = run("field", belief, pose)
    f, _ = run("frontier_mask", belief, states.visited, fld)
    key = jax.vmap(lambda k: jax.random.split(k)[0])(states.key)
    found = run("candidates", belief, f, fld, key)
    reach = f & jnp.isfinite(fld)
    run("cand_sample", reach, key, into=sub)
    run("cand_boundaries", reach, into=sub)
    run("cand_cluster", reach, key, into=sub)
    run("cand_gain", belief, found.rc, into=sub)
    passable = run("passable", belief, pose, into=extra)
    run("field_alone", passable, pose, into=extra)
    obs = run("observation", s, into=extra, reads=(s.belief, s.pose, s.candidates.rc, s.candidates.valid))
    extra["policy"], moved["policy"] = policy_forward(obs, repeats)
    trips = loop_trips(env.cfg, n_path, distance, cycles, passable, found)
    _, wall, cpu, _ = harness.timed(step, states, repeats=repeats)
    total = {"wall_ms": wall / b * 1e3, "cpu_ms": cpu / b * 1e3}
    out["rest"] = {
        key: max(total[key] - sum(v[key] for v in out.values()), 0.0) for key in ("wall_ms", "cpu_ms")
    }
    out["step"] = total
    return {
        "batch": b,
        "parts": out,
        "candidate_parts": sub,
        "compile_s": comp,
        "field_cycles_mean": float(np.mean(np.asarray(cycles))),
        "frontier_cells_mean": float(np.mean(np.asarray(jnp.sum(reach, axis=(-2, -1))))),
        "valid_candidates_mean": float(np.mean(np.asarray(jnp.sum(found.valid, axis=-1)))),
        **stage_floors(env.cfg.shape, {**out, **sub, **extra}, moved, trips, b),
    }


# ------------------------------------------------------------------------------ stage floors
FLOOR_STAGES = {
    "path": "path",
    "drive": "drive",
    "passable": "passable",
    "field": "field_alone",
    "frontier_mask": "frontier_mask",
    "clustering": "cand_cluster",
    "gains": "cand_gain",
    "observation": "observation",
    "policy": "policy",
}
"""The stages of the floor table and the profile timing each one is (module docstring)."""


def tree_bytes(tree) -> int:
    """Bytes of every array leaf of ``tree`` (shapes x dtype sizes; PRNG keys as their key data)."""
    total = 0
    for leaf in jax.tree.leaves(tree):
        if jnp.issubdtype(leaf.dtype, jax.dtypes.prng_key):
            leaf = jax.random.key_data(leaf)
        total += int(np.prod(np.shape(leaf), dtype=np.int64)) * np.dtype(leaf.dtype).itemsize
    return total


def policy_forward(obs: jax.Array, repeats: int) -> tuple[dict, int]:
    """(ms per decision, bytes in + out) of one forward step of the default CNN-LSTM policy
    (``policy.step``: ``NetworkConfig()``, fresh parameters) on ``obs`` float32[B, 3, S, S]."""
    from jaxplore import policy

    b = int(obs.shape[0])
    net_cfg = policy.NetworkConfig()
    params = policy.init_params(jax.random.key(0), net_cfg, tuple(obs.shape[1:]))
    net = policy.ActorCritic(net_cfg)
    args = (params, policy.initial_carry(net_cfg, b), obs, jnp.zeros((b,), bool))
    c, _ = harness.compiled(jax.jit(lambda p, carry, o, r: policy.step(net, p, carry, o, r)), *args)
    res, wall, cpu, _ = harness.timed(c, *args, repeats=repeats)
    return {"wall_ms": wall / b * 1e3, "cpu_ms": cpu / b * 1e3}, tree_bytes(args) + tree_bytes(res)


def loop_trips(cfg: EnvConfig, n_path, distance, cycles, passable, found) -> dict:
    """Loop iterations each sequential stage ran for the whole batch, counted from its outputs.

    path: the descent's ``while_loop`` runs to the batch's longest path (``n_path``, capped at
    ``max_path_cells``: a lower bound). drive: one ``while_loop`` step per scan, to the batch's
    longest drive. field: ``sequential_vmap`` solves each world alone: per world, its cycles x
    (one fixed-point step + two row sweeps over its passable rows' span + two column sweeps over
    its columns' span). clustering: a lower bound: the k-means++ seeding steps (k - 1, the restarts
    vmapped) plus one step for each Lloyd run and for the labelling (they stop at a fixed point
    whose count the stage does not return).
    """
    p = np.asarray(passable)
    span = lambda any_set: np.where(
        any_set.any(-1), any_set.shape[-1] - 1 - np.argmax(any_set[..., ::-1], -1) - np.argmax(any_set, -1), 0
    )
    sweeps = 2 * (span(p.any(-1)) + span(p.any(-2)))
    field = int(np.sum(np.asarray(cycles) * (1 + sweeps)))
    k = int(np.max(np.sum(np.asarray(found.valid), axis=-1), initial=1))
    lloyd_runs = 3 if cfg.frontier.kmeans_inits > 1 else 1
    return {
        "path": int(np.max(np.asarray(n_path), initial=0)),
        "drive": int(np.max(scans_of(distance, cfg), initial=0)),
        "field": field,
        "clustering": max(k - 1, 0) * (cfg.frontier.kmeans_inits > 1) + lloyd_runs + 1,
    }


def best_wall(fn, *args, repeats: int = 20) -> float:
    """Least wall seconds of ``repeats`` calls of ``fn(*args)`` (after one untimed call)."""
    jax.block_until_ready(fn(*args))
    return min(harness.call(fn, *args)[1] for _ in range(repeats))


_STREAM = jax.jit(lambda x: x + 1.0)


def stream_s(n_bytes: int) -> float:
    """Seconds of the trivial kernel ``x + 1`` on float32 ``x`` reading and writing ``n_bytes`` in
    all (best of 20): the memory floor of a stage that moves ``n_bytes``, one call's cost included."""
    return best_wall(_STREAM, jnp.zeros((max(int(n_bytes) // 8, 1),), jnp.float32))


def loop_step_s(shape: tuple[int, int], n: int = 20000) -> float:
    """Seconds per iteration of a trivial ``fori_loop`` (a dynamic trip count, as the stages' loops
    have) whose body updates one row of a float32 ``shape`` grid: (t(n) - t(0)) / n, best of 10."""
    h = shape[0]

    def body(i, f):
        return jax.lax.dynamic_update_index_in_dim(f, f[i % h] + 1.0, i % h, 0)

    loop = jax.jit(lambda f, m: jax.lax.fori_loop(0, m, body, f))
    x = jnp.zeros(shape, jnp.float32)
    t_n, t_0 = (best_wall(loop, x, jnp.int32(m), repeats=10) for m in (n, 0))
    return max(t_n - t_0, 1e-12) / n


def stage_floors(shape, timings: dict, moved: dict, trips: dict, b: int) -> dict:
    """``stages``: per stage of ``FLOOR_STAGES``, its time and floor per decision (ms), from the
    bytes it moves (``moved``, whole batch) and its loop trips (``trips``, whole batch); and
    ``floor_kernels``: what the trivial kernels measured on this machine."""
    step_s = loop_step_s(tuple(shape))
    stages = {}
    for stage, part in FLOOR_STAGES.items():
        memory_ms = stream_s(moved[part]) / b * 1e3
        dispatch_ms = trips.get(stage, 0) * step_s / b * 1e3
        floor_ms = max(memory_ms, dispatch_ms)
        stages[stage] = {
            **timings[part],
            "bytes_per_decision": moved[part] / b,
            "loop_steps_per_decision": trips.get(stage, 0) / b,
            "memory_floor_ms": memory_ms,
            "dispatch_floor_ms": dispatch_ms,
            "floor_ms": floor_ms,
            "time_over_floor": timings[part]["wall_ms"] / floor_ms,
        }
    big = 64 << 20  # a 64 MiB stream: the bandwidth itself, call overhead negligible
    return {
        "stages": stages,
        "floor_kernels": {"stream_gb_per_s": big / stream_s(big) / 1e9, "loop_step_us": step_s * 1e6},
    }


def run_numpy(cfg: EnvConfig, world, n_worlds: int, steps: int, seed: int) -> dict:
    """The numpy explorer on the first ``n_worlds`` worlds, ``steps`` decisions each."""
    occupied, start, explorable = (np.asarray(x) for x in (world.occupied, world.start, world.explorable))
    times, cpu_total, wall_total = [], 0.0, 0.0
    timings = dict.fromkeys(NumpyExplorer.STAGES, 0.0)
    dist, gain, scans, reset_s = [], [], [], []
    for i in range(min(n_worlds, occupied.shape[0])):
        t0 = time.perf_counter()
        ex = NumpyExplorer(cfg, occupied[i], start[i], explorable[i], seed=seed + i)
        reset_s.append(time.perf_counter() - t0)
        ex.timings = dict.fromkeys(NumpyExplorer.STAGES, 0.0)
        for _ in range(steps):
            clock = harness.Clock()
            info = ex.step()
            wall, cpu = clock.wall, clock.cpu
            if not info["active"]:
                continue
            times.append(wall)
            wall_total += wall
            cpu_total += cpu
            dist.append(info["distance"])
            gain.append(info["gain"])
            scans.append(info["scans"])
        for k, v in ex.timings.items():
            timings[k] += v
    n = len(times)
    return {
        "decisions": n,
        "decisions_per_s": n / wall_total if wall_total else 0.0,
        "decisions_per_cpu_s": n / cpu_total if cpu_total else 0.0,
        "median_ms": float(np.median(times) * 1e3) if n else 0.0,
        "mean_distance_m": float(np.mean(dist)) if n else 0.0,
        "mean_gain_cells": float(np.mean(gain)) if n else 0.0,
        "mean_scans": float(np.mean(scans)) if n else 0.0,
        "reset_s": float(np.mean(reset_s)) if reset_s else 0.0,
        "parts_ms": {k: v / max(n, 1) * 1e3 for k, v in timings.items()},
    }


# ======================================================================================= driver
def quick_config(size_m: float, resolution_m: float) -> EnvConfig:
    """A tiny setting for smoke runs: small grid, few candidates, short drives."""
    return EnvConfig.paper(
        size_m=size_m,
        resolution_m=resolution_m,
        max_scans_per_step=8,
        sensor=SensorConfig.hokuyo_urg04lx(decimation=16),
        frontier=FrontierConfig(k_max=8, max_frontier_length_m=51.2, kmeans_inits=2),  # 128 points of 0.4 m
    )


def reset_batch(env: ExplorationEnv, n: int, seed: int) -> dict:
    """``n`` generated worlds and their reset states (``jit(vmap(env.reset))``, compiled apart)."""
    cfg = env.cfg
    keys = jax.random.split(jax.random.key(seed), n)
    print(
        f"[{cfg.size_m:g} m at {cfg.resolution_m:g} m, {cfg.grid_cells}^2 cells] generating {n} worlds ...",
        flush=True,
    )
    world, gen_s, _ = harness.call(worlds.generate_batch, keys, cfg)
    reset_c, reset_compile = harness.compiled(jax.jit(jax.vmap(env.reset)), keys, world)
    states, reset_s, _ = harness.call(reset_c, keys, world)
    print(
        f"  worlds {gen_s:.1f} s (compile included), reset compile {reset_compile:.1f} s, reset "
        f"{reset_s / n * 1e3:.1f} ms/env",
        flush=True,
    )
    return {
        "world": world,
        "states": states,
        "worlds_s": gen_s,
        "reset_compile_s": reset_compile,
        "reset_ms_per_env": reset_s / n * 1e3,
    }


def batch_rows(env: ExplorationEnv, states_all, batches, args, mesh) -> tuple[list[dict], dict]:
    """The main table: a row per batch size (trajectories from the first ``b`` reset states), and per
    batch size the compiled step with the states halfway along (for the profile)."""
    step = step_fn(env, mesh)
    rows, steppers = [], {}
    for b in batches:
        # A batch the devices cannot share evenly runs on the first device (plain vmap).
        shared = harness.shares_evenly(b, mesh)
        states = harness.on_mesh(take(states_all, b), mesh if shared else None)
        c, compile_s = harness.compiled(step, states)
        per_device = b // mesh.size if shared else b
        # Each device's block, and within it each chunk, runs its own drive loop.
        group = per_device if env.chunk is None else min(env.chunk, per_device)
        traj = run_trajectories(c, states, env.cfg, args.steps, args.repeats, group if group < b else None)
        steppers[b] = (c, traj.pop("middle"))
        row = {"batch": b, "compile_s": compile_s, **traj}
        rows.append(row)
        print(
            f"  B={b:4d}  {row['decisions_per_s']:8.2f} decisions/s wall, {row['decisions_per_cpu_s']:8.2f} "
            f"per CPU s ({row['active_decisions']}/{row['decisions_slots']} active, {row['mean_scans']:.1f} "
            f"scans/decision, {row['scans_executed']} scans run for {row['scans_needed']} needed; compile "
            f"{compile_s:.1f} s)",
            flush=True,
        )
    return rows, steppers


def batch_profiles(env: ExplorationEnv, steppers: dict, batches, mesh, repeats: int) -> list[dict]:
    """``profile`` at each of ``batches`` that the main table ran (on one device: its share)."""
    profiles = []
    for b in dict.fromkeys(batches):
        if b not in steppers:
            continue
        c, middle = steppers[b]
        if mesh is not None:  # the parts run on one device: its share of the batch
            b_dev = b // mesh.size if harness.shares_evenly(b, mesh) else b
            middle = jax.device_put(take(middle, b_dev), jax.devices()[0])
            c = harness.compiled(step_fn(env), middle)[0]
        print(f"  profiling the parts of a decision at B={int(np.shape(middle.done)[0])} ...", flush=True)
        profiles.append(profile(env, c, middle, repeats))
    return profiles


def numpy_row(cfg: EnvConfig, world, numpy_worlds: int, steps: int, seed: int) -> dict:
    """``run_numpy`` on one thread, printed."""
    print(f"  numpy/scipy/sklearn version on {numpy_worlds} world(s), {steps} decisions each ...", flush=True)
    # One thread, as a plain single-environment implementation runs. On a loaded machine
    # scikit-learn's OpenMP threads spin against each other: KMeans then costs 20 to 80 times
    # more CPU than on one thread, which would flatter the JAX side absurdly.
    with threadpool_limits(limits=1):
        result = run_numpy(cfg, world, numpy_worlds, steps, seed)
    print(
        f"  numpy: {result['decisions_per_s']:.2f} decisions/s wall, "
        f"{result['decisions_per_cpu_s']:.2f} per CPU s (median {result['median_ms']:.0f} ms, "
        f"{result['mean_scans']:.1f} scans/decision)",
        flush=True,
    )
    return result


def config_summary(cfg: EnvConfig) -> dict:
    """The settings of ``cfg`` that a decision's cost depends on."""
    return {
        "size_m": cfg.size_m,
        "resolution_m": cfg.resolution_m,
        "grid": list(cfg.shape),
        "beams": cfg.sensor.num_beams,
        "scan_spacing_m": cfg.scan_spacing_m,
        "max_scans_per_step": cfg.max_scans_per_step,
        "k_max": cfg.frontier.k_max,
        "max_frontier_length_m": cfg.frontier.max_frontier_length_m,
        "kmeans_inits": cfg.frontier.kmeans_inits,
        "kmeans_iters": cfg.frontier.kmeans_iters,
        "planning_cell_m": cfg.planning.cell_m,
    }


def bench_setting(cfg: EnvConfig, batches, args, *, numpy_worlds: int, profile_batches=()) -> dict:
    """Every measurement of one config: worlds, resets, the batch table, profile, numpy."""
    env = ExplorationEnv(cfg)
    reset = reset_batch(env, max(batches), args.seed)
    mesh = harness.device_mesh(getattr(args, "devices", 1))
    rows, steppers = batch_rows(env, reset.pop("states"), batches, args, mesh)
    best = max(rows, key=lambda r: r["decisions_per_s"])
    profiled = [best["batch"] if p == "best" else p for p in profile_batches]
    profiles = batch_profiles(env, steppers, profiled, mesh, max(args.repeats, 3))
    world = reset.pop("world")
    np_result = numpy_row(cfg, world, numpy_worlds, args.steps, args.seed) if numpy_worlds > 0 else None
    return {
        "config": config_summary(cfg),
        "devices": 1 if mesh is None else mesh.size,
        "chunk": env.chunk,
        **reset,
        "rows": rows,
        "best_batch": best["batch"],
        "profiles": profiles,
        "numpy": np_result,
    }


def ratios(setting: dict) -> dict:
    npr = setting["numpy"]
    if not npr or not npr["decisions_per_s"]:
        return {}
    by_batch = {r["batch"]: r for r in setting["rows"]}
    best = by_batch[setting["best_batch"]]
    out = {
        "best_vs_numpy_wall": best["decisions_per_s"] / npr["decisions_per_s"],
        "best_vs_numpy_cpu": best["decisions_per_cpu_s"] / npr["decisions_per_cpu_s"],
    }
    if 1 in by_batch:
        out["batch1_vs_numpy_wall"] = by_batch[1]["decisions_per_s"] / npr["decisions_per_s"]
        out["batch1_vs_numpy_cpu"] = by_batch[1]["decisions_per_cpu_s"] / npr["decisions_per_cpu_s"]
    return out


def print_main_table(main: dict, ratios: dict) -> None:
    """The batch table of the main setting, the numpy row and the ratios."""
    cfg = main["config"]
    print()
    print(
        f"Decisions per second, {cfg['size_m']:g} x {cfg['size_m']:g} m at "
        f"{cfg['resolution_m']:g} m ({cfg['grid'][0]} x {cfg['grid'][1]}), "
        f"{cfg['beams']} beams, a scan every {cfg['scan_spacing_m']:g} m; "
        f"{main.get('devices', 1)} device(s), chunks of {main.get('chunk')} per device"
    )
    print(
        f"{'version':10s} {'batch':>5s} {'dec/s':>9s} {'dec/CPU s':>10s} {'ms/dec':>8s} {'compile s':>9s} "
        f"{'active':>9s} {'scans/dec':>9s} {'scan pad':>8s} {'ended':>5s} {'coverage':>8s}"
    )
    for r in main["rows"]:
        pad = r["scans_executed"] / max(r["scans_needed"], 1)
        print(
            f"{'jax':10s} {r['batch']:5d} {r['decisions_per_s']:9.2f} {r['decisions_per_cpu_s']:10.2f} "
            f"{1e3 / max(r['decisions_per_s'], 1e-9):8.1f} {r['compile_s']:9.1f} "
            f"{r['active_decisions']:4d}/{r['decisions_slots']:<4d} {r['mean_scans']:9.1f} {pad:7.2f}x "
            f"{r['ended_no_reachable_frontier']:5d} {r['final_coverage_mean'] * 100:6.1f} %"
        )
    npr = main["numpy"]
    if npr:
        print(
            f"{'numpy':10s} {1:5d} {npr['decisions_per_s']:9.2f} "
            f"{npr['decisions_per_cpu_s']:10.2f} {1e3 / max(npr['decisions_per_s'], 1e-9):8.1f} "
            f"{0.0:9.1f} {npr['decisions']:>9d} {npr['mean_scans']:9.1f}"
        )
    for k, v in ratios.items():
        print(f"  {k}: {v:.2f}x")
    target = TARGET_DECISIONS_PER_S.get(round(cfg["resolution_m"], 3))
    wanted = f"{target:,} decisions/s at the best batch" if target else "no decisions/s target here"
    print(f"  best batch {main['best_batch']}; targets (issue 14, 40 m worlds): {wanted}, 20x numpy")
    print(
        "  (active: decisions of episodes not yet ended / batch slots stepped; scan pad: scans the vmapped "
        "drive loop ran / scans needed; ended: episodes that stopped with no reachable frontier before i_max "
        "and below coverage_done; coverage: mean at the end of the trajectory)"
    )


def print_profiles(main: dict) -> None:
    """The parts of a JAX decision at each profiled batch, and of a numpy decision."""
    for prof in main["profiles"]:
        print(f"\nParts of a decision at batch {prof['batch']} (ms per decision; wall / CPU)")
        step_cpu = prof["parts"]["step"]["cpu_ms"]
        for name, v in list(prof["parts"].items()) + [
            ("  " + k, v) for k, v in prof["candidate_parts"].items()
        ]:
            share = v["cpu_ms"] / step_cpu * 100 if step_cpu else 0.0
            print(f"  {name:17s} {v['wall_ms']:9.2f} {v['cpu_ms']:9.2f}  {share:5.1f} %")
        print(
            f"  (field: {prof['field_cycles_mean']:.1f} sweep cycles; {prof['frontier_cells_mean']:.0f} "
            f"reachable frontier cells, {prof['valid_candidates_mean']:.1f} candidates; cand_cluster "
            f"includes cand_sample and cand_boundaries)"
        )
    for prof in main["profiles"]:
        if "stages" in prof:
            print_floors(prof)
    npr = main["numpy"]
    if npr:
        total = sum(npr["parts_ms"].values())
        print("\nParts of a numpy decision (ms per decision, wall)")
        for name, v in npr["parts_ms"].items():
            print(f"  {name:14s} {v:9.2f}  {v / total * 100 if total else 0:5.1f} %")


def print_floors(prof: dict) -> None:
    """A profile's stages next to their floors (ms per decision, wall)."""
    kern = prof["floor_kernels"]
    print(
        f"\nStages and their floors at batch {prof['batch']} (ms per decision, wall; stream "
        f"{kern['stream_gb_per_s']:.1f} GB/s, loop step {kern['loop_step_us']:.2f} us)"
    )
    print(
        f"  {'stage':14s} {'time':>8s} {'KiB':>8s} {'mem floor':>9s} {'steps':>8s} {'loop floor':>10s} "
        f"{'floor':>8s} {'time/floor':>10s}"
    )
    for name, v in prof["stages"].items():
        print(
            f"  {name:14s} {v['wall_ms']:8.3f} {v['bytes_per_decision'] / 1024:8.1f} "
            f"{v['memory_floor_ms']:9.4f} {v['loop_steps_per_decision']:8.0f} "
            f"{v['dispatch_floor_ms']:10.4f} {v['floor_ms']:8.4f} {v['time_over_floor']:9.1f}x"
        )


def print_sizes(sizes: list[dict]) -> None:
    """The cost of a decision against the world size (``--sizes``)."""

    def ms(rate):
        return 1e3 / rate if rate else float("nan")

    print("\nCost of a decision vs world size (ms per decision, wall / CPU)")
    print(
        f"{'size m':>6s} {'cells':>8s} {'B=1 wall':>9s} {'B=1 CPU':>8s} {'best B':>6s} {'wall':>8s} "
        f"{'CPU':>8s} {'numpy wall':>10s} {'numpy CPU':>9s} {'CPU ratio':>9s}"
    )
    for s in sizes:
        size_np = s["numpy"]
        cpu_ratio = (
            s["best"]["decisions_per_cpu_s"] / size_np["decisions_per_cpu_s"] if size_np else float("nan")
        )
        print(
            f"{s['size_m']:6g} {s['cells']:8d} {ms(s['batch1']['decisions_per_s']):9.1f} "
            f"{ms(s['batch1']['decisions_per_cpu_s']):8.1f} {s['best']['batch']:6d} "
            f"{ms(s['best']['decisions_per_s']):8.1f} {ms(s['best']['decisions_per_cpu_s']):8.1f} "
            f"{ms(size_np['decisions_per_s']) if size_np else float('nan'):10.1f} "
            f"{ms(size_np['decisions_per_cpu_s']) if size_np else float('nan'):9.1f} {cpu_ratio:8.1f}x"
        )


def print_report(result: dict) -> None:
    print_main_table(result["main"], result["ratios"])
    print_profiles(result["main"])
    if result.get("sizes"):
        print_sizes(result["sizes"])
    print(
        f"\nload average before {result['load_before']}, after {result['load_after']} "
        f"({result['machine']['cpu_count']} CPUs); CPU = this process's CPU time, all threads"
    )


def size_summary(setting: dict, best_batch: int) -> dict:
    by_batch = {r["batch"]: r for r in setting["rows"]}
    best = by_batch.get(best_batch) or max(setting["rows"], key=lambda r: r["decisions_per_s"])

    def brief(r):
        return {
            k: r[k]
            for k in (
                "batch",
                "decisions_per_s",
                "decisions_per_cpu_s",
                "compile_s",
                "active_decisions",
                "mean_scans",
            )
        }

    npr = setting["numpy"]
    return {
        "size_m": setting["config"]["size_m"],
        "cells": setting["config"]["grid"][0] * setting["config"]["grid"][1],
        "batch1": brief(by_batch[1]),
        "best": brief(best),
        "numpy": None
        if not npr
        else {k: npr[k] for k in ("decisions", "decisions_per_s", "decisions_per_cpu_s", "median_ms")},
    }


MACHINE_FACTS = (
    "platform",
    "processor",
    "python",
    "cpu_count",
    "cpus_usable",
    "jax",
    "jaxlib",
    "backend",
    "device",
    "xla_flags",
)
"""What the JSON records of the machine."""


def parse_args(argv=None) -> argparse.Namespace:
    ap = harness.parser(__doc__, epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument(
        "--batches",
        type=int,
        nargs="+",
        default=[1, 4, 16, 64, 256],
        help="batch sizes (default 1 4 16 64 256)",
    )
    ap.add_argument(
        "--size",
        type=float,
        default=40.0,
        help="world side in metres (default 40, the paper's training size)",
    )
    ap.add_argument(
        "--resolution",
        type=float,
        default=0.1,
        help="cell size in metres (default 0.1; e.g. 0.2 for a coarser grid)",
    )
    ap.add_argument(
        "--sizes", type=float, nargs="*", default=[], help="also measure these world sizes, e.g. 20 40 60 80"
    )
    ap.add_argument(
        "--sizes-max-batch", type=int, default=16, help="cap on the best batch used in --sizes (default 16)"
    )
    ap.add_argument(
        "--sizes-repeats", type=int, default=1, help="trajectories per batch in --sizes (default 1)"
    )
    ap.add_argument(
        "--steps",
        type=int,
        default=30,
        help="decisions per timed trajectory (default 30: a whole training episode, i_max)",
    )
    ap.add_argument(
        "--repeats", type=int, default=3, help="trajectories replayed; the median is reported (default 3)"
    )
    ap.add_argument(
        "--numpy-worlds", type=int, default=2, help="worlds the numpy version runs on (default 2)"
    )
    ap.add_argument("--no-profile", action="store_true", help="skip the per-part profile")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--quick",
        action="store_true",
        help="tiny 10 m worlds at 0.2 m, batch 1, two decisions, one repeat: a smoke run",
    )
    ap.add_argument("--one-thread", action="store_true", help="pin XLA and this process to one core")
    harness.add_devices_argument(ap)
    harness.add_out_argument(ap, "bench_env.json", help="JSON output (default results/bench_env.json)")
    args = ap.parse_args(argv)
    if min(args.batches) < 1 or args.steps < 1 or args.repeats < 1:
        ap.error("--batches, --steps and --repeats must be >= 1")
    if args.resolution <= 0 or args.size <= 0:
        ap.error("--size and --resolution must be > 0")
    if args.quick:
        args.size = 10.0 if args.size == 40.0 else args.size
        if args.batches == ap.get_default("batches"):
            args.batches = [1]
        args.steps, args.repeats, args.numpy_worlds = min(args.steps, 2), 1, min(args.numpy_worlds, 1)
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    load_before = harness.load_average()
    if args.quick:
        make_cfg = lambda size: quick_config(size, 0.2 if args.resolution == 0.1 else args.resolution)
    else:
        make_cfg = lambda size: EnvConfig.paper(size_m=size, resolution_m=args.resolution)
    batches = sorted(set(args.batches))
    if 1 not in batches:
        batches = [1] + batches  # the ratio at batch 1 and the --sizes table need it

    clock = harness.Clock()
    main_setting = bench_setting(
        make_cfg(args.size),
        batches,
        args,
        numpy_worlds=args.numpy_worlds,
        profile_batches=() if args.no_profile else (1, "best"),
    )
    result = {
        "machine": harness.machine_info(*MACHINE_FACTS),
        "load_before": load_before,
        "args": harness.args_dict(args),
        "main": main_setting,
        "ratios": ratios(main_setting),
    }

    if args.sizes:
        best = min(main_setting["best_batch"], args.sizes_max_batch)
        sizes = []
        for size in args.sizes:
            if size == args.size:
                setting = main_setting
            else:
                size_args = argparse.Namespace(**{**vars(args), "repeats": args.sizes_repeats})
                setting = bench_setting(
                    make_cfg(size), sorted({1, best}), size_args, numpy_worlds=min(args.numpy_worlds, 1)
                )
            sizes.append(size_summary(setting, best))
        result["sizes"] = sizes
    result["load_after"] = harness.load_average()
    result["total_s"] = clock.wall
    print_report(result)
    harness.write_json(args.out, result)
    print(f"\nwrote {args.out} ({result['total_s']:.0f} s in all)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
