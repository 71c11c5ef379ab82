"""The decision-level exploration environment: one step = choose a frontier, drive there, sense.

A step takes the index of a candidate frontier location. The robot follows the planner's path to
it (``jaxplore.sim.planning``), scanning every ``EnvConfig.scan_spacing_m`` metres of travel and on
arrival (``jaxplore.sim.lidar`` + ``jaxplore.sim.mapping``), then the frontiers, the distance field and the
candidates are recomputed for the next decision. Everything is a pure function of typed pytrees
with static shapes: ``reset`` and ``step`` jit once per config and vmap over a batch of robots.
What a decision is made from (passable cells, distance field, frontiers, candidates) depends on the
belief and the pose alone: ``ExplorationEnv.decision_state`` derives it, for the simulator's states
and for a real robot's map (``jaxplore.bridge.explorer``) alike.

Choices the paper leaves open (all config fields):

- The robot drives at most ``max_scans_per_step * scan_spacing_m`` metres in one decision (a static
  bound); a longer path is cut there and the decision's distance is what was driven. The robot
  also stops before its body (the planning inflation radius, each cell counted as its whole
  square as in ``planning.passable``) would touch a true obstacle that was unknown when the path
  was planned (``_safe_arc``), so the body never overlaps an obstacle at any resolution.
- Heading while driving = the direction of the path segment being driven; on arrival the robot
  keeps the heading of its last segment.
- The gain ``g_i`` of a step is every cell that became known during its drive (all its scans);
  the reset scan belongs to no step (it is the same for every technique).
- An invalid candidate index (out of range, or a slot whose ``valid`` is False) is replaced inside
  jit by the nearest valid candidate (documented safe behaviour); ``check_action`` raises
  ``ValueError`` for it outside jit. A step on a finished episode changes nothing.
- The episode is done when no reachable frontier cell is left, when coverage reaches
  ``coverage_done``, or after ``i_max`` decisions. "No reachable frontier" is decided on the frontier
  cells themselves, not on the clustered candidates, so an episode never ends while the robot
  could still reach a frontier. A frontier cell beside an obstacle, where the robot's body does not
  fit, counts through the reachable cells whose body covers it: they become targets (candidate
  cells) in its place, until the robot has stopped there.
- Unobservable frontiers: frontier cells within ``visited_radius_m`` of a place where the robot
  stopped and scanned (the start and every arrival) no longer count. If such a cell is still a
  frontier after that scan, the unknown cell beside it cannot be seen by any beam (typically one
  seen only diagonally between two occupied corners), and a robot sent there again would loop.
"""

from __future__ import annotations

import math
from functools import partial
from typing import Optional

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxplore.config import EnvConfig
from jaxplore.sim import batching, frontiers, grid, mapping, metrics, observation, planning, worlds
from jaxplore.sim.frontiers import Candidates
from jaxplore.sim.worlds import World
from jaxplore.validation import is_traced


@struct.dataclass
class EnvState:
    """The state of one robot in one world (batched states carry a leading batch axis)."""

    world: World  # ground truth: occupied bool[H, W], start float32[3], explorable bool[H, W]
    belief: jax.Array  # int8[H, W]: -1 unknown, 0 free, 100 occupied
    pose: jax.Array  # float32[3]: (x m, y m, yaw rad)
    field: jax.Array  # float32[H, W]: distance field from the robot, cells (inf = unreachable)
    candidates: Candidates  # K candidate frontier locations with rc, valid, size, gain, distance (m)
    visited: (
        jax.Array
    )  # bool[H, W]: cells near where the robot has stopped (their frontiers are unobservable)
    frontier_left: (
        jax.Array
    )  # bool[]: some observable frontier cell is reachable (or in the body of a reachable robot)
    coverage: jax.Array  # float32[]: known explorable / explorable, in [0, 1]
    step_count: jax.Array  # int32[]: decisions taken in this episode
    travelled_m: jax.Array  # float32[]: distance driven in this episode, metres
    total_gain: jax.Array  # float32[]: sum of the step gains g_i, cells
    weighted_gain: jax.Array  # float32[]: sum_i G_i d_i of equation (2), cell-metres
    done: jax.Array  # bool[]: the episode has ended
    key: jax.Array  # PRNG key for sensor noise and clustering


@struct.dataclass
class StepInfo:
    """What one decision did (batched along with the state)."""

    reward: jax.Array  # float32[]: equation (6) on the step that ends the episode, else 0
    done: jax.Array  # bool[]: this step ended the episode
    gain: jax.Array  # float32[]: g_i, cells that became known during the drive
    distance: jax.Array  # float32[]: d_i, metres driven
    coverage: jax.Array  # float32[]: coverage after the step
    travelled_m: jax.Array  # float32[]: episode distance after the step, metres
    step_count: jax.Array  # int32[]: decisions in the episode after the step
    chosen: jax.Array  # int32[]: the candidate slot actually driven to
    pose: jax.Array  # float32[3]: pose after the step
    objective: jax.Array  # float32[]: equation (2) of the episode so far with D_h = cfg.horizon_m
    # The route the robot drove in this step (``driven_path``): the exact start pose, the centres of
    # the planned path cells it passed, then where it stopped (``pose``); padded with the stop.
    driven_path: jax.Array  # float32[L, 2]: (x, y) metres, L = ExplorationEnv.max_path_cells
    n_driven: jax.Array  # int32[]: points of driven_path in use, in [1, L] (1: the robot did not move)


@struct.dataclass
class DecisionState:
    """What a decision is made from, derived from a belief and a pose alone (no ground truth).

    ``ExplorationEnv.decision_state`` computes it; the simulator builds every ``EnvState`` on it,
    and the robot side (``jaxplore.bridge.explorer``) decides on it directly. It has the fields a
    technique reads (``pose``, ``candidates``, ``step_count``) and ``observe`` reads (``belief``,
    ``pose``, ``candidates``), so baselines, the learned chooser, ``select`` and ``observe`` take it
    as they take an ``EnvState``.
    """

    belief: jax.Array  # int8[H, W]: -1 unknown, 0 free, 100 occupied
    pose: jax.Array  # float32[3]: (x m, y m, yaw rad)
    passable: jax.Array  # bool[H, W]: cells the robot's centre may plan through (``ExplorationEnv.passable``)
    field: jax.Array  # float32[H, W]: distance field from the robot, cells (inf = unreachable)
    frontier: jax.Array  # bool[H, W]: observable frontier cells (not near a stop, ``visited``)
    targets: jax.Array  # bool[H, W]: reachable frontier cells, and reachable cells standing in for
    # frontier cells beside an obstacle (the module docstring); the candidates cluster these
    frontier_left: jax.Array  # bool[]: some target is left (``targets.any()``)
    candidates: Candidates  # K candidate frontier locations with rc, valid, size, gain, distance (m)
    step_count: jax.Array  # int32[]: decisions taken before this one (0: a new exploration)


DecisionInputs = EnvState | DecisionState
"""What a technique chooses from: a simulator state, or a robot's decision state (the same fields)."""


def select(candidates: Candidates, w: jax.Array) -> jax.Array:
    """The paper's filter layer: the valid candidate with the lowest ``w d_norm + (1-w)(1-g_norm)``.

    Normalisation: ``d_norm = d / max valid d`` and ``g_norm = g / max valid g``, both in [0, 1]
    over the valid candidates of this decision (a maximum of 0 leaves the term at 0). Ties go to
    the lowest slot. Returns 0 when no candidate is valid.

    Args:
        candidates: ``Candidates`` with ``valid bool[K]``, ``distance float32[K]`` (m), ``gain float32[K]``.
        w: float32[] in [0, 1], the actor's weight on distance.
    Returns:
        int32[] candidate slot.
    """
    return jnp.argmin(filter_costs(candidates, w)).astype(jnp.int32)


def filter_costs(candidates: Candidates, w: jax.Array) -> jax.Array:
    """float32[K]: the filter layer's cost of every candidate (``inf`` for invalid slots)."""
    d_norm, g_norm = normalised_terms(candidates)
    cost = w * d_norm + (1.0 - w) * (1.0 - g_norm)
    return jnp.where(candidates.valid, cost, jnp.inf)


def normalised_terms(candidates: Candidates) -> tuple[jax.Array, jax.Array]:
    """The filter layer's normalisation: ``(d_norm, g_norm)``, float32[K] each, in [0, 1].

    ``d_norm = d / max valid d`` and ``g_norm = g / max valid g`` over this decision's valid
    candidates; a largest value of 0 leaves the term at 0, and invalid slots are 0. The one place
    of this normalisation: ``filter_costs`` and the soft filter (``jaxplore.soft.soft_filter``) both
    build on it. Differentiable in ``distance`` and ``gain`` (the divisions never see a 0).

    Args:
        candidates: ``Candidates`` with ``valid bool[K]``, ``distance float32[K]`` (m), ``gain float32[K]``.
    """
    valid = candidates.valid
    d = jnp.where(valid, candidates.distance, 0.0)
    g = jnp.where(valid, candidates.gain, 0.0)
    d_max, g_max = jnp.max(d), jnp.max(g)
    d_norm = jnp.where(d_max > 0, d / jnp.where(d_max > 0, d_max, 1.0), 0.0)
    g_norm = jnp.where(g_max > 0, g / jnp.where(g_max > 0, g_max, 1.0), 0.0)
    return d_norm, g_norm


class ExplorationEnv:
    """The decision-level environment for one ``EnvConfig`` (static: one compile per config).

    ``world_fn(key) -> World`` supplies worlds (default: ``jaxplore.sim.worlds.generate`` with this
    config), so tests and the evaluation suite inject fixed or loaded maps. Methods are pure; wrap
    them in ``jax.jit`` / ``jax.vmap`` (``batched_reset`` / ``batched_step`` do it for you).

    ``chunk``: how ``vmap`` of ``step`` runs a batch (``jaxplore.sim.batching``): in chunks of this many
    environments, ordered by the length of the drive each is about to make; ``"auto"`` (default)
    chooses by backend (chunks on a CPU, one batch on an accelerator), ``None`` plain ``vmap``.
    Results are the same bit for bit whatever the choice; only the speed differs.
    """

    def __init__(self, cfg: EnvConfig, world_fn=None, chunk="auto"):
        self.cfg = cfg
        self._world_fn = world_fn
        self.chunk = batching.default_chunk() if chunk == "auto" else chunk
        self._step_batched = batching.chunked(self._step, self.chunk, order_by=self._drive_order)

    def __hash__(self):
        return hash((self.cfg, id(self._world_fn), self.chunk))

    def __eq__(self, other):
        return (
            isinstance(other, ExplorationEnv)
            and self.cfg == other.cfg
            and self._world_fn is other._world_fn
            and self.chunk == other.chunk
        )

    # ----------------------------------------------------------------------------------- sizes
    @property
    def num_candidates(self) -> int:
        return self.cfg.frontier.k_max

    @property
    def planning_inflation_cells(self) -> float:
        inflation = self.cfg.planning.inflation_m
        return (self.cfg.robot_radius_m if inflation is None else inflation) / self.cfg.resolution_m

    @property
    def max_path_cells(self) -> int:
        """Static length of an extracted path: enough for the longest drive of one decision."""
        drive_cells = self.cfg.max_scans_per_step * self.cfg.scan_spacing_m / self.cfg.resolution_m
        return int(math.ceil(drive_cells)) + 2

    # ------------------------------------------------------------------------------ reset/step
    def make_world(self, key: jax.Array) -> World:
        """A world for ``key`` from this environment's world source (the generator by default)."""
        if self._world_fn is not None:
            return self._world_fn(key)
        return worlds.generate(key, self.cfg)

    def make_worlds(self, keys: jax.Array) -> World:
        """A batch of worlds for ``keys[B]`` (the generator's batched path when it is the source)."""
        if self._world_fn is not None:
            return jax.vmap(self._world_fn)(keys)
        return worlds.generate_batch(keys, self.cfg)

    def reset(self, key: jax.Array, world: Optional[World] = None) -> EnvState:
        """A new episode: a world (``world`` or a generated one), the robot at its start, one scan."""
        key_world, key_scan, key_state = jax.random.split(key, 3)
        if world is None:
            world = self.make_world(key_world)
        self._check_shape(world.occupied.shape, "world")
        _check_start(world, self.cfg)
        cfg = self.cfg
        pose = world.start.astype(jnp.float32)
        # The robot knows the floor under its own body is free.
        body = grid.footprint_around(
            grid.world_to_cell(pose[:2], cfg.resolution_m), cfg.robot_radius_m / cfg.resolution_m, cfg.shape
        )
        belief = jnp.where(body & ~world.occupied, jnp.int8(grid.FREE), grid.unknown_belief(cfg.shape))
        belief, _ = self._sense(world.occupied, belief, pose, key_scan)
        return self.state_from_belief(world, belief, pose, self._stop_mask(pose), key_state)

    def step(self, state: EnvState, candidate_index: jax.Array) -> tuple[EnvState, StepInfo]:
        """Drive to candidate ``candidate_index``, sensing on the way, and re-plan."""
        return self._step_batched(state, jnp.asarray(candidate_index, jnp.int32))

    def _drive_order(self, state: EnvState, candidate_index: jax.Array) -> jax.Array:
        """float32[]: the path distance of the drive ``step`` is about to make (0 for an ended
        episode), the key by which a chunked batch groups drives of similar length."""
        chosen = _valid_or_nearest(state.candidates, candidate_index)
        return jnp.where(state.done, 0.0, jnp.minimum(state.candidates.distance[chosen], 1e9))

    def _step(self, state: EnvState, candidate_index: jax.Array) -> tuple[EnvState, StepInfo]:
        self._check_shape(state.belief.shape, "state")
        cfg = self.cfg
        chosen = _valid_or_nearest(state.candidates, jnp.asarray(candidate_index, jnp.int32))
        active = ~state.done & state.candidates.valid[chosen]
        key_drive, key_next = jax.random.split(state.key)

        path, n_path = planning.extract_path(
            state.field,
            self.passable(state.belief, state.pose),
            state.candidates.rc[chosen],
            self.max_path_cells,
        )
        belief, pose, gain, distance = self._drive(state, path, n_path, active, key_drive)
        centres, arc = _path_arc(state.pose, path, n_path, cfg.resolution_m)
        driven, n_driven = driven_path(centres, arc, distance, pose[:2])

        travelled = state.travelled_m + distance
        total_gain = state.total_gain + gain
        weighted = state.weighted_gain + total_gain * distance
        next_state = self.state_from_belief(
            state.world,
            belief,
            pose,
            state.visited | self._stop_mask(pose),
            key_next,
            step_count=state.step_count + active.astype(jnp.int32),
            travelled=travelled,
            total_gain=total_gain,
            weighted_gain=weighted,
        )
        # A finished episode stays exactly as it was.
        next_state = jax.tree.map(lambda new, old: jnp.where(active, new, old), next_state, state)
        next_state = next_state.replace(done=state.done | next_state.done)

        horizon = jnp.float32(cfg.horizon_m)
        # Equations (2) and (6) from the running sums (``jaxplore.sim.metrics``, their one source); the
        # reward is paid on the step that ends the episode, 0 for an episode without gain.
        objective = metrics.objective_from_sums(
            next_state.weighted_gain, next_state.travelled_m, next_state.total_gain, horizon
        )
        ended = next_state.done & ~state.done
        reward = metrics.reward_from_objective(objective, next_state.total_gain, horizon)
        reward = jnp.where(ended, reward, 0.0)
        info = StepInfo(
            reward=reward.astype(jnp.float32),
            done=next_state.done,
            gain=jnp.where(active, gain, 0.0),
            distance=jnp.where(active, distance, 0.0),
            coverage=next_state.coverage,
            travelled_m=next_state.travelled_m,
            step_count=next_state.step_count,
            chosen=chosen,
            pose=next_state.pose,
            objective=objective.astype(jnp.float32),
            driven_path=driven.astype(jnp.float32),
            n_driven=n_driven,
        )
        return next_state, info

    def step_autoreset(
        self, state: EnvState, candidate_index: jax.Array, key: jax.Array
    ) -> tuple[EnvState, StepInfo]:
        """``step``, then, where the episode has ended, a fresh episode from ``key`` (for training)."""
        next_state, info = self.step(state, candidate_index)
        fresh = self.reset(key)
        next_state = jax.tree.map(lambda f, s: jnp.where(info.done, f, s), fresh, next_state)
        return next_state, info

    def select(self, state: EnvState | DecisionState, w: jax.Array) -> jax.Array:
        """The filter layer on this state's candidates (see ``select``)."""
        return select(state.candidates, w)

    def observe(self, state: DecisionInputs) -> jax.Array:
        """float32[3, S, S]: the network input (``jaxplore.sim.observation.observe``) of a state's
        belief, pose and candidates."""
        robot_rc = grid.world_to_cell(state.pose[:2], self.cfg.resolution_m)
        return observation.observe(
            state.belief,
            robot_rc,
            state.candidates.rc,
            state.candidates.valid,
            self.cfg.observation,
            self.cfg.resolution_m,
        )

    # ------------------------------------------------------------------------------ internals
    def _check_shape(self, shape, what: str) -> None:
        if tuple(shape[-2:]) != self.cfg.shape:
            raise ValueError(
                f"{what} grid has shape {tuple(shape[-2:])} but this environment's "
                f"config needs {self.cfg.shape} ({self.cfg.size_m} m at "
                f"{self.cfg.resolution_m} m): a state or world from another config?"
            )

    def _sense(self, occupied, belief, pose, key):
        cfg = self.cfg
        # The fused path traces every beam once for both the ranges and the belief update.
        belief, gain, _ = mapping.scan_and_integrate(
            occupied, belief, pose, cfg.sensor, cfg.resolution_m, key=key
        )
        return belief, gain

    def passable(self, belief: jax.Array, pose: jax.Array) -> jax.Array:
        """bool[H, W] cells the robot's centre may plan through from ``pose`` in ``belief``.

        ``planning.passable`` (the body rule) plus the escape rule below; what ``decision_state``
        plans on (``DecisionState.passable``) and the drive's path descent uses.
        """
        passable = planning.passable(belief, self.planning_inflation_cells)
        # The robot must be able to plan from where it stands. In the simulator that is always a
        # passable cell (the drive stops before its body meets an obstacle, ``_safe_arc``), but a
        # real robot (``jaxplore.bridge``) can stand closer to a wall than the planner allows: then
        # the free cells under its body become passable too, so it can plan its way out.
        cfg = self.cfg
        rc = grid.world_to_cell(pose[:2], cfg.resolution_m)
        robot = _one_hot(rc, cfg.shape)
        free = belief == grid.FREE
        stuck = ~jnp.any(passable & robot)
        body = grid.footprint_around(rc, self.planning_inflation_cells, cfg.shape)
        return passable | (robot & free) | (body & free & stuck)

    def _stop_mask(self, pose):
        """bool[H, W]: the cells within ``visited_radius_m`` of where the robot stopped and scanned."""
        cfg = self.cfg
        return grid.disc_around(
            grid.world_to_cell(pose[:2], cfg.resolution_m), cfg.visited_radius_m / cfg.resolution_m, cfg.shape
        )

    def decision_state(self, belief, pose, key, visited=None, step_count=0) -> DecisionState:
        """Everything a decision needs from a belief and a pose: passable cells, field, frontiers, candidates.

        The one derivation of a decision's inputs: ``reset`` and ``step`` build their states on it
        (``state_from_belief``) and the robot side decides on it (``jaxplore.bridge.explorer``).

        Args:
            belief: int8[H, W] in this config's shape, -1 unknown, 0 free, 100 occupied.
            pose: float32[3] (x m, y m, yaw rad), in the belief's frame (cell (0, 0)'s corner at 0).
            key: PRNG key of the clustering (k-means seeding, ``frontiers.find_candidates``).
            visited: bool[H, W], the cells near where the robot stopped and scanned, whose
                frontier cells no longer count (None: no stop history, as on a real robot).
            step_count: int32[], decisions taken before this one (the learned policy starts its
                memory afresh at 0).
        """
        self._check_shape(belief.shape, "belief")
        cfg = self.cfg
        robot_rc = grid.world_to_cell(pose[:2], cfg.resolution_m)
        passable = self.passable(belief, pose)
        field = planning.distance_field(passable, robot_rc, max_sweeps=cfg.planning.max_sweeps)
        frontier = frontiers.frontier_mask(belief, cfg.frontier.neighbourhood)
        if visited is None:
            visited = jnp.zeros(cfg.shape, bool)
        # A frontier cell the robot has stood next to and scanned from, and that is still a
        # frontier, borders unknown cells no beam can reach (e.g. seen only diagonally between two
        # occupied corners): it is unobservable, and chasing it again would loop forever.
        frontier = frontier & ~visited
        reach = jnp.isfinite(field)
        # A frontier cell beside an obstacle is no valid robot centre (the body would touch the
        # obstacle), yet a robot on a reachable cell whose body covers it sees it from there: those
        # cells, while not yet visited, stand in for it. Without them an episode ended "no
        # frontier" with such frontiers in sight (issue 13).
        beside = grid.dilate_footprint(frontier & ~reach, self.planning_inflation_cells)
        targets = (frontier | (beside & ~visited)) & reach
        candidates = frontiers.find_candidates(
            belief, targets, field, key, cfg.frontier, cfg.resolution_m, cfg.sensor.range_max_m
        )
        return DecisionState(
            belief=belief,
            pose=pose.astype(jnp.float32),
            passable=passable,
            field=field,
            frontier=frontier,
            targets=targets,
            frontier_left=jnp.any(targets),
            candidates=candidates,
            step_count=jnp.asarray(step_count, jnp.int32),
        )

    def state_from_belief(
        self,
        world: World,
        belief,
        pose,
        visited,
        key,
        *,
        step_count=0,
        travelled=0.0,
        total_gain=0.0,
        weighted_gain=0.0,
    ) -> EnvState:
        """The ``EnvState`` of a belief and pose in ``world``: ``decision_state``, then coverage and done.

        Args:
            world: the ground truth (its ``explorable`` mask gives the coverage).
            belief, pose, visited: as for ``decision_state`` (``visited`` bool[H, W], required here).
            key: PRNG key; split into the clustering's key and the state's next ``key``.
            step_count: int32[], decisions taken in this episode; travelled: float32[] metres;
            total_gain: float32[] cells; weighted_gain: float32[] cell-metres (the running sums).
        """
        cfg = self.cfg
        step_count = jnp.asarray(step_count, jnp.int32)
        key_cand, key_next = jax.random.split(key)
        decision = self.decision_state(belief, pose, key_cand, visited, step_count)
        coverage = worlds.coverage(belief, world.explorable)
        done = (~decision.frontier_left) | (coverage >= cfg.coverage_done) | (step_count >= cfg.i_max)
        return EnvState(
            world=world,
            belief=belief,
            pose=decision.pose,
            field=decision.field,
            candidates=decision.candidates,
            visited=visited,
            frontier_left=decision.frontier_left,
            coverage=coverage,
            step_count=step_count,
            travelled_m=jnp.asarray(travelled, jnp.float32),
            total_gain=jnp.asarray(total_gain, jnp.float32),
            weighted_gain=jnp.asarray(weighted_gain, jnp.float32),
            done=done,
            key=key_next,
        )

    def _drive(self, state: EnvState, path, n_path, active, key):
        """Follow ``path`` (int32[L, 2], start to goal, ``n_path`` cells) scanning along the way.

        Returns the new belief, pose, the gain of all scans (cells) and the distance driven (m).
        """
        cfg = self.cfg
        centres, arc = _path_arc(state.pose, path, n_path, cfg.resolution_m)
        max_drive = cfg.max_scans_per_step * cfg.scan_spacing_m
        safe, bump_rc, bump = self._safe_arc(state.world.occupied, state.belief, path, n_path, arc)
        drive = jnp.where(active, jnp.minimum(jnp.minimum(arc[-1], max_drive), safe), 0.0)
        n_scans = jnp.where(active, jnp.ceil(drive / cfg.scan_spacing_m - 1e-6).astype(jnp.int32), 0)

        def pose_at(s, yaw_before):
            # The segment that ends at or after s (side="left"), so the arrival keeps the heading
            # of the last segment driven rather than the zero-length padding after the goal.
            i = jnp.clip(jnp.searchsorted(arc, s, side="left") - 1, 0, arc.shape[0] - 2)
            seg = jnp.maximum(arc[i + 1] - arc[i], 1e-9)
            t = jnp.clip((s - arc[i]) / seg, 0.0, 1.0)
            xy = centres[i] + t * (centres[i + 1] - centres[i])
            delta = centres[i + 1] - centres[i]
            moving = jnp.linalg.norm(delta) > 1e-9
            yaw = jnp.where(moving, jnp.arctan2(delta[1], delta[0]), yaw_before)
            return jnp.concatenate([xy, yaw[None]])

        def cond(carry):
            k, *_ = carry
            return k < n_scans

        def body(carry):
            k, belief, pose, gain = carry
            s = jnp.minimum((k + 1) * cfg.scan_spacing_m, drive)
            pose = pose_at(s, pose[2])
            belief, g = self._sense(state.world.occupied, belief, pose, jax.random.fold_in(key, k))
            return k + 1, belief, pose, gain + g.astype(jnp.float32)

        init = (jnp.int32(0), state.belief, state.pose, jnp.float32(0.0))
        _, belief, pose, gain = jax.lax.while_loop(cond, body, init)
        # Stopped by an obstacle it could not see: it is now known (the bumper's contact, or the
        # local costmap's), so the next plan goes around it instead of stopping here again.
        bump = bump & active & (safe <= max_drive) & (belief[bump_rc[:, 0], bump_rc[:, 1]] == grid.UNKNOWN)
        belief = belief.at[bump_rc[:, 0], bump_rc[:, 1]].max(
            jnp.where(bump, grid.OCCUPIED, grid.UNKNOWN).astype(belief.dtype)
        )
        return belief, pose, gain + jnp.sum(bump, dtype=jnp.float32), drive

    def _safe_arc(self, occupied, belief, path, n_path, arc):
        """How far along ``path`` the robot may drive before its body meets an obstacle it had not seen.

        The path was planned on the belief, where unknown cells are not inflated, so it may hug an
        obstacle that was unknown then. The robot stops on the last path cell before the first step
        whose body would touch a truly occupied, still unknown cell (a bumper, or a local planner
        that sees it coming). The body of a step is the footprint (``grid.footprint_offsets``) of
        the cell it ends on and, for a diagonal step, of the two cells beside it: the body sweeps
        between four cell centres then, and its clearance to any obstacle cell is smallest at one
        of them (a cell's distance to an axis-aligned square splits into a row and a column part,
        each smallest at an end). Driving on would be a collision, and would leave the robot's
        centre where the inflated belief connects it to nothing: the episode ended "done" with
        frontiers in sight. (Known obstacles are the planner's business.)

        Returns:
            safe: float32[], metres along the path (``arc[-1]`` when nothing is in the way);
            bump_rc: int32[3 n, 2], the cells the first blocked step's body touches;
            bump: bool[3 n], which of them are the unseen obstacle (all False when nothing is).
        """
        offsets = jnp.asarray(grid.footprint_offsets(self.planning_inflation_cells))  # int[n, 2]
        h, w = occupied.shape
        before = jnp.concatenate([path[:1], path[:-1]], axis=0)  # the cell each step starts from
        beside = jnp.stack(
            [path, jnp.stack([before[:, 0], path[:, 1]], -1), jnp.stack([path[:, 0], before[:, 1]], -1)], 1
        )
        cells = (beside[:, :, None, :] + offsets[None, None]).reshape(
            path.shape[0], -1, 2
        )  # int32[L, 3 n, 2]
        cells = jnp.stack([jnp.clip(cells[..., 0], 0, h - 1), jnp.clip(cells[..., 1], 0, w - 1)], axis=-1)
        unseen = occupied[cells[..., 0], cells[..., 1]] & (
            belief[cells[..., 0], cells[..., 1]] == grid.UNKNOWN
        )
        index = jnp.arange(path.shape[0])
        # The start cell is where the robot already is; it may only move away.
        touching = jnp.any(unseen, axis=-1) & (index >= 1) & (index < n_path)
        blocked = jnp.any(touching)
        first = jnp.argmax(touching)
        safe = jnp.where(blocked, arc[jnp.maximum(first - 1, 0)], arc[-1])
        return safe, cells[first], unseen[first] & blocked

    # ----------------------------------------------------------------------------- batching
    @partial(jax.jit, static_argnums=0)
    def batched_reset(self, keys: jax.Array) -> EnvState:
        """Reset a batch: ``keys`` is ``key[B]``; returns a batched ``EnvState``."""
        return jax.vmap(self.reset)(keys)

    @partial(jax.jit, static_argnums=0)
    def batched_step(self, states: EnvState, candidate_indices: jax.Array) -> tuple[EnvState, StepInfo]:
        """Step a batch of states with ``int32[B]`` candidate slots."""
        return jax.vmap(self.step)(states, candidate_indices)

    def check_action(self, state: EnvState, candidate_index) -> None:
        """Raise ``ValueError`` (outside jit) if ``candidate_index``
        is not a valid candidate slot of ``state``."""
        index = int(candidate_index)
        valid = np.asarray(state.candidates.valid)
        if valid.ndim != 1:
            raise ValueError("check_action takes one (unbatched) state")
        if not 0 <= index < valid.shape[0]:
            raise ValueError(
                f"candidate index {index} is out of range: this config has {valid.shape[0]} candidate slots"
            )
        if not valid[index]:
            raise ValueError(
                f"candidate index {index} is not a valid candidate (valid slots: "
                f"{np.flatnonzero(valid).tolist()})"
            )


def _check_start(world: World, cfg: EnvConfig) -> None:
    """``ValueError`` for a given (concrete) world whose start is off the map or in an obstacle.

    Inside jit (a traced world) nothing can be checked; generated and loaded worlds always start
    on a free cell with clearance.
    """
    if is_traced(world.start, world.occupied):
        return
    start = np.asarray(world.start, np.float64)
    if start.shape != (3,) or not np.all(np.isfinite(start)):
        raise ValueError(f"world start must be a finite (x, y, yaw), got {start.tolist()}")
    occupied = np.asarray(world.occupied)
    if not (~occupied).any():
        raise ValueError("the world has no free space")
    row, col = int(np.floor(start[1] / cfg.resolution_m)), int(np.floor(start[0] / cfg.resolution_m))
    if not (0 <= row < occupied.shape[0] and 0 <= col < occupied.shape[1]):
        raise ValueError(
            f"world start ({start[0]:.2f}, {start[1]:.2f}) m lies outside the {cfg.size_m} m map"
        )
    if occupied[row, col]:
        raise ValueError(f"world start ({start[0]:.2f}, {start[1]:.2f}) m lies inside an obstacle")


def _path_arc(
    pose: jax.Array, path: jax.Array, n_path: jax.Array, resolution: float
) -> tuple[jax.Array, jax.Array]:
    """The metric polyline of a planned path and its arc length.

    Args:
        pose: float32[3], the robot's pose (x m, y m, yaw rad); the polyline starts there exactly.
        path: int32[L, 2] (row, col) cells from the robot's cell to the goal, ``n_path`` in use.
    Returns:
        centres: float32[L, 2], (x, y) metres: the pose, then the centres of path cells 1..L-1;
        arc: float32[L], metres along the polyline at each point (constant past ``n_path - 1``).
    """
    centres = grid.cell_to_world(path, resolution)
    # The path begins at the robot's cell centre; start from the exact pose instead.
    centres = centres.at[0].set(pose[:2])
    steps = jnp.linalg.norm(jnp.diff(centres, axis=0), axis=-1)
    steps = jnp.where(jnp.arange(steps.shape[0]) < n_path - 1, steps, 0.0)
    return centres, jnp.concatenate([jnp.zeros(1), jnp.cumsum(steps)])


def driven_path(
    centres: jax.Array, arc: jax.Array, drive: jax.Array, stop_xy: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """The part of a planned polyline the robot drove: the points before ``drive`` metres, then the stop.

    The drive follows the polyline and stops ``drive`` metres along it (``_drive``: the arrival, the
    scan cap or a safe stop), so its route is every point strictly before that arc length and the
    stop itself, which lies on the segment after the last of them.

    Args:
        centres: float32[L, 2] (x, y) metres; arc: float32[L] metres along them (non-decreasing).
        drive: float32[], metres driven (0 when the robot did not move).
        stop_xy: float32[2], where the robot stopped (x, y) metres.
    Returns:
        points: float32[L, 2], the route, padded with ``stop_xy`` after ``n`` points;
        n: int32[], points in use, in [1, L] (``drive <= arc[-1]``, so at most L - 1 lie before the stop).
    """
    before = arc < drive  # a prefix, as the arc is non-decreasing
    n = jnp.sum(before, dtype=jnp.int32) + 1
    keep = jnp.arange(centres.shape[0]) < n - 1
    return jnp.where(keep[:, None], centres, stop_xy[None, :]), n


def _one_hot(rc: jax.Array, shape: tuple[int, int]) -> jax.Array:
    rows = jnp.arange(shape[0])[:, None]
    cols = jnp.arange(shape[1])[None, :]
    return (rows == rc[0]) & (cols == rc[1])


def _valid_or_nearest(candidates: Candidates, index: jax.Array) -> jax.Array:
    """``index`` when it names a valid slot, else the valid candidate with the smallest distance."""
    k = candidates.valid.shape[0]
    in_range = (index >= 0) & (index < k)
    safe = jnp.clip(index, 0, k - 1)
    nearest = jnp.argmin(jnp.where(candidates.valid, candidates.distance, jnp.inf)).astype(jnp.int32)
    return jnp.where(in_range & candidates.valid[safe], safe, nearest)


def reset(key: jax.Array, cfg: EnvConfig, world: Optional[World] = None) -> EnvState:
    """Functional form of ``ExplorationEnv(cfg).reset``."""
    return ExplorationEnv(cfg).reset(key, world)


def step(state: EnvState, candidate_index: jax.Array, cfg: EnvConfig) -> tuple[EnvState, StepInfo]:
    """Functional form of ``ExplorationEnv(cfg).step``."""
    return ExplorationEnv(cfg).step(state, candidate_index)
