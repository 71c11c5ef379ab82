"""Deciding on a real robot: occupancy map + pose in, an exploration goal out.

``Explorer.decide(grid, resolution, origin, pose)`` runs the simulator's own JAX core on the CPU -
``frontiers.frontier_mask``, ``planning.passable`` / ``distance_field``, ``frontiers.find_candidates``
and the observation - then a technique (the shipped policy by default, the candidate scorer, or any
baseline by name) and returns the goal in the map frame with its diagnostics. There is no second
implementation of any of it.

Choices (all ``ExplorerConfig`` fields):

- Planning grid: the map (0.05 m cells by default from ``LogOddsMap``) is reduced to
  ``planning_resolution_m`` (default 0.2 m: the resolution the shipped policy was trained at, and
  ``jaxplore run``'s) conservatively: a coarse cell is occupied if any cell it covers is occupied,
  free only if all of them are free, else unknown, so no wall opens up and a 0.8 m door keeps at
  least 3 free cells. 0.2 m is also what keeps a decision well inside the robot's time budget: on a
  40 x 40 m map one decision costs 3-5x less than at 0.1 m (``eval/bench_explorer.py``; the
  distance field and the clustering scale with the cell count). Set 0.1 m for the simulator's
  default resolution. The grid is then padded with unknown cells to a square whose side is a
  multiple of ``bucket_cells``, so a growing map recompiles the core only when it crosses a bucket
  (7-13 s of compile on one loaded core), not at every scan. The ``CORE_CACHE_SIZE`` (8) most
  recently used compiled cores are kept, shared by all explorers of the process.
- The LSTM state of a learned technique is kept across decisions (``reset()`` starts over).
- Goals the caller reports as unreachable (``report_failure``) are blacklisted: candidates within
  ``blacklist_radius_m`` of one are not chosen. If that leaves none while frontiers remain, the
  blacklist is cleared (the map has changed since) with a warning.
- If the chosen goal repeats (within ``repeat_radius_m`` of the previous goal) while the map
  gained less than ``min_progress_m2`` of known area since that goal was sent, the explorer falls
  back to the nearest candidate not near that goal.
- The policy's observation has 1 m regions (``ObservationConfig.region_m``) at any planning
  resolution that divides 1 m, as the policy was trained with; other resolutions are refused for
  the learned techniques (``learned``, ``learned_scorer``).
- What a decision reports of the choice: the w-policy its w (and every candidate's filter-layer
  cost at it); the candidate scorer, which has no w, the probability it gave the goal sent and the
  entropy of its distribution over the candidates (``Decision.chosen_prob``, ``entropy``).
- ``done`` is True only when no frontier cell is reachable from the robot.
"""

from __future__ import annotations

import math
import time
import warnings
from collections import OrderedDict
from dataclasses import dataclass, field
from functools import partial
from typing import Optional

import jax
import jax.numpy as jnp
import numpy as np

from jaxplore.bridge.messages import BridgeWarning, Pose2D
from jaxplore.config import EnvConfig, FrontierConfig, ObservationConfig, SensorConfig
from jaxplore.sim import grid
from jaxplore.validation import require_fields


@dataclass(frozen=True)
class ExplorerConfig:
    """How the explorer decides (see the module docstring).

    Attributes:
        technique: a name of the technique registry (``jaxplore.study.baselines.TECHNIQUES``): ``"learned"``
            (the w-policy), ``"learned_scorer"`` (the candidate scorer) or a built-in baseline.
        policy_path: policy file (or run folder) for a learned technique (None = its shipped file,
            ``jaxplore.study.learned.default_policy_path``); must hold that technique's kind of policy.
        planning_resolution_m: cell of the grid the JAX core runs on, metres.
        bucket_cells: the planning grid's side is padded to a multiple of this.
        robot_radius_m: obstacles are inflated by this for planning.
        sensor_range_m: gain radius default (what one scan could reveal), metres.
        k_max: candidate slots.
        blacklist_radius_m: candidates this close to a failed goal are skipped.
        repeat_radius_m: a goal this close to the previous one counts as a repeat.
        min_progress_m2: known area, square metres, the map must gain between repeats (0.8 m^2 =
            20 planning cells of 0.2 m; counted on the planning grid).
        seed: PRNG seed of the random parts (k-means seeding, random baselines).
    """

    technique: str = "learned"
    policy_path: Optional[str] = None
    planning_resolution_m: float = 0.2
    bucket_cells: int = 128
    robot_radius_m: float = 0.18
    sensor_range_m: float = 5.6
    k_max: int = 32
    blacklist_radius_m: float = 0.5
    repeat_radius_m: float = 0.3
    min_progress_m2: float = 0.8
    seed: int = 0

    def __post_init__(self):
        require_fields(self, ("planning_resolution_m",), "> 0", lambda v: v > 0)
        require_fields(self, ("bucket_cells",), ">= 16", lambda v: v >= 16)
        require_fields(
            self, ("min_progress_m2",), "a finite area >= 0 m^2", lambda v: math.isfinite(v) and v >= 0
        )
        from jaxplore.study.baselines import TECHNIQUES

        spec = TECHNIQUES.get(self.technique)  # an unknown name is refused by Explorer, naming the choices
        if spec is not None and spec.needs_policy:
            # The policy's 1 m observation regions need a whole number of planning cells.
            ObservationConfig().cells_per_region(self.planning_resolution_m)

    def env_config(self, side_cells: int) -> EnvConfig:
        """The simulator config whose core functions the explorer runs on a ``side_cells`` grid."""
        return EnvConfig(
            size_m=side_cells * self.planning_resolution_m,
            resolution_m=self.planning_resolution_m,
            robot_radius_m=self.robot_radius_m,
            sensor=SensorConfig(range_max_m=self.sensor_range_m),
            frontier=FrontierConfig(k_max=self.k_max),
        )


@dataclass
class Decision:
    """One decision: the goal (map frame) or ``done``, and why, with every candidate's numbers."""

    goal: Optional[Pose2D]
    done: bool
    reason: str
    chosen: int
    candidates_xy: np.ndarray  # float[K, 2] map-frame positions of the valid candidates
    distance_m: np.ndarray  # float[K] path distances
    gain: np.ndarray  # float[K] unknown cells around each candidate
    cost: np.ndarray  # float[K] filter-layer cost at w (NaN for rule-based techniques)
    w: float  # the filter layer's weight on distance (NaN for the rules and the candidate scorer)
    decision_time_s: float
    planning_shape: tuple = field(default_factory=tuple)
    # Seconds per stage: "map" (checks, reduction, padding: numpy), "core" (the jitted frontier,
    # distance field and candidates, until their results are on the host), "choose" (the
    # technique; for the policy also its observation), "other" (Python bookkeeping, diagnostics).
    stage_s: dict = field(default_factory=dict)
    # The candidate scorer's probability of the goal sent (after a repeat fallback: of the
    # candidate sent instead) and the entropy of its distribution over the candidates, nats; NaN
    # for every other technique (none has a distribution over candidates) and without a goal.
    chosen_prob: float = math.nan
    entropy: float = math.nan


def reduce_to_planning_grid(occupancy: np.ndarray, factor: int) -> np.ndarray:
    """int8[ceil(h / factor), ceil(w / factor)]: an OccupancyGrid-coded map reduced conservatively.

    Each ``factor`` x ``factor`` block becomes occupied if any of its cells is occupied (>= 50), free
    if all are free (0 <= v < 50), else unknown. The far edges are padded with unknown to a multiple
    of ``factor``. Block maximum and minimum are running ``np.maximum`` / ``np.minimum`` over the
    ``factor**2`` strided views (an 800 x 800 map: about 0.6 ms, 15x less than reshaping into
    blocks and reducing over the two small block axes).
    """
    occupancy = np.asarray(occupancy)
    if factor == 1:
        known_free = (occupancy >= 0) & (occupancy < 50)
        return np.where(occupancy >= 50, grid.OCCUPIED, np.where(known_free, grid.FREE, grid.UNKNOWN)).astype(
            np.int8
        )
    if occupancy.dtype != np.int8:
        # Same classes in int8: below 0 (or NaN) unknown, above 100 occupied.
        wide = np.floor(np.nan_to_num(occupancy.astype(np.float64), nan=-1.0))
        occupancy = np.clip(wide, -1, 100).astype(np.int8)
    h, w = occupancy.shape
    ph, pw = -h % factor, -w % factor
    padded = np.pad(occupancy, ((0, ph), (0, pw)), constant_values=grid.UNKNOWN)
    high = padded[::factor, ::factor].copy()
    low = high.copy()
    for i in range(factor):
        for j in range(factor):
            if i or j:
                view = padded[i::factor, j::factor]
                np.maximum(high, view, out=high)
                np.minimum(low, view, out=low)
    # Any unknown (-1) cell pulls the minimum below 0; any occupied one lifts the maximum to >= 50.
    out = np.where(low >= 0, np.int8(grid.FREE), np.int8(grid.UNKNOWN))
    out[high >= 50] = grid.OCCUPIED
    return out


class Explorer:
    """Chooses exploration goals for a real robot from its occupancy map and pose."""

    def __init__(self, config: ExplorerConfig | None = None, **overrides):
        self.config = config if config is not None else ExplorerConfig(**overrides)
        from jaxplore.study.baselines import technique_spec

        # The registry entry: its name check, its builder and the weight the decision reports.
        self._spec = technique_spec(self.config.technique)
        self._key = jax.random.PRNGKey(self.config.seed)
        self._blacklist: list[tuple[float, float]] = []
        self._last_goal: Optional[tuple[float, float]] = None
        self._known_at_last_goal = 0
        self._choosers: dict[int, object] = {}
        self._carry = None
        self._stages: dict = {}
        self.decisions = 0
        self._technique = None
        self._policy_path = None
        if self._spec.needs_policy:
            from jaxplore.study.learned import require_policy_file

            # Checked now rather than at the first decision: a robot learns at start-up that it lacks one.
            self._policy_path = require_policy_file(self.config.technique, self.config.policy_path)
        else:
            # Built once: a jitted technique compiles per function object.
            self._technique = self._spec.build(self.config.planning_resolution_m)

    # ------------------------------------------------------------------ caller's feedback
    def report_failure(self, goal: Pose2D) -> None:
        """The robot could not reach ``goal``: never choose near it again (until the map changes)."""
        goal = Pose2D.coerce(goal)
        self._blacklist.append((goal.x, goal.y))

    def reset(self) -> None:
        """Forget the blacklist, the last goal and the policy's memory (a new exploration)."""
        self._blacklist.clear()
        self._last_goal = None
        self._carry = None
        self.decisions = 0

    # --------------------------------------------------------------------------- decide
    def decide(self, occupancy: np.ndarray, resolution: float, origin, pose) -> Decision:
        """A goal for the robot at ``pose`` in the map ``occupancy`` (OccupancyGrid codes).

        Args:
            occupancy: int8[H, W] with -1 unknown, 0..100 occupancy (>= 50 counts as occupied),
                row 0 at the lowest y (``LogOddsMap.to_occupancy_grid`` gives this).
            resolution: map cell size in metres.
            origin: ``(x, y, yaw)`` of cell (0, 0)'s corner in the map frame; yaw must be 0.
            pose: the robot's ``Pose2D`` (or ``(x, y, theta)``) in the map frame.
        """
        t0 = time.perf_counter()
        cfg = self.config
        square, offset, pose = self._planning_grid(occupancy, resolution, origin, pose)
        side, res = square.shape[0], cfg.planning_resolution_m

        t_map = time.perf_counter()
        core = _core(cfg.env_config(side))
        self._key, key = jax.random.split(self._key)
        local_pose = jnp.array([pose.x - offset[0], pose.y - offset[1], pose.theta], jnp.float32)
        # The decision index reaches the policy: at 0 it starts its LSTM afresh, after that it keeps
        # the memory of this exploration's earlier decisions (``learned.chooser_from_apply``).
        state = core(jnp.asarray(square), local_pose, key, jnp.int32(self.decisions))
        known = int(np.sum(square != grid.UNKNOWN))

        valid = np.asarray(state.candidates.valid).copy()
        self._stages = {"map": t_map - t0, "core": time.perf_counter() - t_map}
        xy = (np.asarray(state.candidates.rc)[:, ::-1] + 0.5) * res + offset
        report = partial(self._decision, xy=xy, t0=t0, side=side)
        if not bool(state.frontier_left):
            return report(state, None, True, "done: no reachable frontier left", -1, valid, np.nan)
        allowed = self._not_blacklisted(xy, valid)
        if not allowed.any():
            # Frontier cells are reachable but too few to form a candidate: go to the nearest one.
            field = np.asarray(state.field)
            frontier = np.asarray(state.frontier) & np.isfinite(field)
            r, c = np.unravel_index(np.argmin(np.where(frontier, field, np.inf)), field.shape)
            goal = Pose2D((c + 0.5) * res + offset[0], (r + 0.5) * res + offset[1], pose.theta)
            reason = "nearest frontier cell (no candidate cluster)"
            return report(state, goal, False, reason, -1, valid, np.nan)

        state = state.replace(candidates=state.candidates.replace(valid=jnp.asarray(allowed)))
        t_choose = time.perf_counter()
        slot, w, reason, probs, entropy = self._choose(state, key, side)
        self._stages["choose"] = time.perf_counter() - t_choose
        slot, reason = self._unless_repeated(slot, reason, xy, allowed, state, known)
        self.decisions += 1
        heading = xy[slot] - np.array([pose.x, pose.y])
        goal = Pose2D(float(xy[slot, 0]), float(xy[slot, 1]), math.atan2(heading[1], heading[0]))
        return report(state, goal, False, reason, slot, allowed, w, probs=probs, entropy=entropy)

    def _planning_grid(self, occupancy, resolution: float, origin, pose):
        """The checked inputs of ``decide`` on the planning grid.

        Returns:
            square: int8[S, S], the map reduced to ``planning_resolution_m`` cells
                (``reduce_to_planning_grid``) and padded with unknown to a side ``S`` that is a
                multiple of ``bucket_cells``, the robot's cell free;
            offset: float64[2], the map origin ``(x, y)`` (the corner of cell (0, 0)), metres;
            pose: the robot's ``Pose2D`` in the map frame.
        """
        cfg = self.config
        occupancy = np.asarray(occupancy)
        grid.require_positive_resolution(resolution)
        if occupancy.ndim != 2 or occupancy.size == 0:
            raise ValueError(f"occupancy must be a non-empty 2-D grid, got shape {occupancy.shape}")
        offset = np.array([float(origin[0]), float(origin[1])])
        if len(origin) > 2 and abs(float(origin[2])) > 1e-9:
            raise ValueError(f"map origin yaw must be 0 (an axis-aligned map), got {origin[2]}")
        pose = Pose2D.coerce(pose)
        if not pose.is_finite():
            raise ValueError(f"robot pose is not finite: {pose}")
        ratio = cfg.planning_resolution_m / float(resolution)
        factor = int(round(ratio))
        if factor < 1 or abs(ratio - factor) > 1e-6:
            raise ValueError(
                f"planning_resolution_m {cfg.planning_resolution_m} must "
                f"be a whole multiple of the map resolution {resolution}"
            )
        belief = reduce_to_planning_grid(occupancy, factor)
        res = cfg.planning_resolution_m
        robot_rc = (int(math.floor((pose.y - offset[1]) / res)), int(math.floor((pose.x - offset[0]) / res)))
        if not (0 <= robot_rc[0] < belief.shape[0] and 0 <= robot_rc[1] < belief.shape[1]):
            raise ValueError(f"robot pose ({pose.x:.2f}, {pose.y:.2f}) lies outside the map")
        side = int(math.ceil(max(belief.shape) / cfg.bucket_cells) * cfg.bucket_cells)
        square = np.full((side, side), grid.UNKNOWN, np.int8)
        square[: belief.shape[0], : belief.shape[1]] = belief
        # The robot stands on free floor, whatever the map says about its cell.
        square[robot_rc] = grid.FREE
        return square, offset, pose

    def _not_blacklisted(self, xy: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """bool[K]: the valid candidates not near a failed goal; all valid ones (and the blacklist
        cleared, with a warning) when that would leave none."""
        allowed = valid & ~self._near(xy, self._blacklist, self.config.blacklist_radius_m)
        if valid.any() and not allowed.any():
            warnings.warn(
                "every candidate is near a blacklisted goal; clearing the blacklist",
                BridgeWarning,
                stacklevel=3,
            )
            self._blacklist.clear()
            allowed = valid
        return allowed

    def _unless_repeated(self, slot: int, reason: str, xy, allowed, state, known: int):
        """``(slot, reason)``: the chosen slot, or the nearest candidate away from the previous
        goal when the choice repeats it without progress; records the goal sent."""
        cfg = self.config
        if self._is_repeat(xy[slot], known):
            near_last = self._near(xy, [self._last_goal], cfg.repeat_radius_m)
            others = allowed & ~near_last
            if others.any():
                dist = np.where(others, np.asarray(state.candidates.distance), np.inf)
                slot, reason = int(np.argmin(dist)), "fallback: nearest (goal repeated without progress)"
        if self._last_goal is None or math.dist(self._last_goal, xy[slot]) > cfg.repeat_radius_m:
            self._known_at_last_goal = known
        self._last_goal = (float(xy[slot, 0]), float(xy[slot, 1]))
        return slot, reason

    # ---------------------------------------------------------------------------- helpers
    def _is_repeat(self, goal_xy, known: int) -> bool:
        if self._last_goal is None:
            return False
        close = math.dist(self._last_goal, goal_xy) <= self.config.repeat_radius_m
        gained_m2 = (known - self._known_at_last_goal) * self.config.planning_resolution_m**2
        # The slack keeps an area of exactly min_progress_m2 (20 cells of 0.2 m) counting as progress.
        return close and gained_m2 < self.config.min_progress_m2 * (1.0 - 1e-9)

    @staticmethod
    def _near(xy: np.ndarray, points, radius: float) -> np.ndarray:
        if not points:
            return np.zeros(len(xy), bool)
        pts = np.asarray(points, np.float64)
        return (np.linalg.norm(xy[:, None, :] - pts[None, :, :], axis=-1) <= radius).any(axis=1)

    def _choose(self, state, key, side: int):
        """``(slot, w, reason, probs, entropy)``: the technique's slot, the w it reports, why, and
        for the candidate scorer its float32[K] probabilities and entropy (else None and NaN)."""
        if self._spec.needs_policy:
            loaded = self._learned(side)
            if self._carry is None:
                self._carry = loaded.chooser.init(key)
            if loaded.decide is not None:
                # The scorer's own decision (``learned.PolicyTechnique.decide``: the slot its chooser
                # takes), with the distribution that chose it.
                slot, self._carry, probs, entropy = _run_decide(loaded.decide, state, self._carry)
                return int(slot), math.nan, "learned scorer", np.asarray(probs), float(entropy)
            slot, self._carry, w = _run_chooser(loaded.chooser, state, self._carry, key)
            return int(slot), float(w), "learned policy", None, math.nan
        slot = _run_technique(self._technique, state, key)
        weight = self._spec.weight  # the filter layer's w the technique amounts to, if any
        w = math.nan if weight is None else float(weight)
        return int(slot), w, self.config.technique, None, math.nan

    def _learned(self, side: int):
        """The learned technique (``learned.PolicyTechnique``) observing a ``side``-cell planning grid."""
        if side not in self._choosers:
            from jaxplore.sim.env import ExplorationEnv
            from jaxplore.study.learned import load_technique

            env = ExplorationEnv(self.config.env_config(side))
            self._choosers[side] = load_technique(self.config.technique, self._policy_path, env=env)
        return self._choosers[side]

    def _decision(
        self, state, goal, done, reason, slot, valid, w, *, xy, t0, side, probs=None, entropy=math.nan
    ) -> Decision:
        from jaxplore.sim.env import filter_costs

        distance = np.asarray(state.candidates.distance)
        cost = (
            np.asarray(filter_costs(state.candidates, jnp.float32(w)))
            if np.isfinite(w)
            else np.full(len(xy), np.nan)
        )
        keep = np.asarray(valid)
        total = time.perf_counter() - t0
        stages = dict(self._stages)
        stages.setdefault("choose", 0.0)
        stages["other"] = max(0.0, total - sum(stages.values()))
        return Decision(
            goal=goal,
            done=done,
            reason=reason,
            chosen=int(np.flatnonzero(keep).tolist().index(slot)) if slot >= 0 and keep[slot] else -1,
            candidates_xy=xy[keep],
            distance_m=distance[keep],
            gain=np.asarray(state.candidates.gain)[keep],
            cost=cost[keep],
            w=float(w),
            decision_time_s=total,
            planning_shape=(side, side),
            stage_s=stages,
            chosen_prob=float(probs[slot]) if probs is not None and slot >= 0 else math.nan,
            entropy=float(entropy),
        )


@partial(jax.jit, static_argnums=0)
def _run_technique(technique, state, key):
    return technique(state, key)


@partial(jax.jit, static_argnums=0)
def _run_chooser(chooser, state, carry, key):
    return chooser.choose(state, carry, key)


@partial(jax.jit, static_argnums=0)
def _run_decide(decide, state, carry):
    return decide(state, carry)


# Compiled cores kept (``_CORES``): one per planning-grid side and explorer settings
# (``ExplorerConfig.env_config``). A growing map needs a new side every ``bucket_cells`` cells
# (25.6 m at the defaults) and never returns to a smaller one, so 8 cover a 200 m map for one
# explorer, or a few explorers side by side; beyond that the least recently used core is dropped
# with its compiled program, rather than every size a long-running robot ever saw being kept.
CORE_CACHE_SIZE = 8


class CoreCache:
    """The ``maxsize`` most recently used cores, by ``EnvConfig``: a hit returns the very jitted
    function built before, so its compiled program is reused; a miss builds one (compiled on its
    first call) and drops the least recently used core beyond ``maxsize``."""

    def __init__(self, maxsize: int):
        if maxsize < 1:
            raise ValueError(f"CoreCache maxsize must be >= 1, got {maxsize}")
        self.maxsize = maxsize
        self._cores: OrderedDict = OrderedDict()

    def get(self, env_cfg: EnvConfig):
        core = self._cores.pop(env_cfg, None)
        if core is None:
            core = _build_core(env_cfg)
        self._cores[env_cfg] = core  # now the most recently used
        while len(self._cores) > self.maxsize:
            self._cores.popitem(last=False)
        return core

    def __contains__(self, env_cfg) -> bool:
        return env_cfg in self._cores

    def __len__(self) -> int:
        return len(self._cores)

    def clear(self) -> None:
        self._cores.clear()


_CORES = CoreCache(CORE_CACHE_SIZE)


def _core(env_cfg: EnvConfig):
    """The jitted map -> decision state function for one planning-grid shape (cached, ``_CORES``)."""
    return _CORES.get(env_cfg)


def _build_core(env_cfg: EnvConfig):
    """``core(belief int8[S, S], pose float32[3], key, step_count int32[]) -> DecisionState``, jitted:
    the simulator's ``ExplorationEnv.decision_state`` on the planning grid."""
    from jaxplore.sim.env import ExplorationEnv

    env = ExplorationEnv(env_cfg)

    @jax.jit
    def core(belief, pose, key, step_count):
        # The clustering draws from the first half of the decision key, as the simulator's
        # ``state_from_belief`` does from its own; no stop history on a real robot (visited=None):
        # repeats are handled by the explorer's fallback.
        key_cluster, _ = jax.random.split(key)
        return env.decision_state(belief, pose, key_cluster, visited=None, step_count=step_count)

    return core
