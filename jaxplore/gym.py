"""A Gymnasium interface to the exploration environment (an optional extra: ``pip install -e ".[gym]"``).

A thin adapter: the simulator stays the pure-JAX ``jaxplore.sim.env.ExplorationEnv``; this module only
turns its states into Gymnasium observations, its choices into Gymnasium actions and its episode
ends into ``terminated`` / ``truncated``. One Gymnasium step is one decision of the paper (choose
a frontier, drive there, sense).

``ExplorationGymEnv`` (one robot):

- ``action_mode="weight"`` (the paper's): ``Box(0, 1, (1,), float32)``, the weight w on distance
  that the filter layer (``jaxplore.sim.env.select``, the same function the learned technique and the
  hybrids use) turns into a candidate. ``action_mode="candidate"``: ``Discrete(K)``, a candidate
  slot. A slot in range whose candidate is not valid (``obs["valid"]`` is 0) is replaced by the
  nearest valid candidate, the environment's own documented rule (``info["chosen"]`` reports the
  slot driven to); sample with ``action_space.sample(mask=obs["valid"])`` to avoid it. An action
  outside the space (w outside [0, 1] or not finite, a slot outside ``[0, K)``) is a ``ValueError``.
- Observation ``Dict``: ``"picture"`` float32[3, 64, 64], the policy's input
  (``ExplorationEnv.observe``); ``"candidates"`` float32[K, F] with the columns of
  ``CANDIDATE_FEATURES`` (zero rows for invalid slots): the filter layer's normalised distance and
  gain, the path distance (m), the information gain (unknown cells), the offset from the robot to
  the candidate cell's centre along the map's x and y axes (m), the frontier cluster's size (cells);
  ``"valid"`` int8[K] (``MultiBinary(K)``).
- ``reward="episode"``: equation (6), the environment's own reward, paid on the decision that ends
  the episode (also when it ends at ``i_max``) and 0 before; ``reward="dense"``: each decision's
  term of objective (2), ``jaxplore.sim.metrics.dense_term`` (the dense training reward,
  ``training.trajectories.dense_reward``). ``info`` carries both.
- ``terminated``: the episode ended because exploration is finished (coverage reached
  ``coverage_done``, or no reachable frontier is left). ``truncated``: it ended only because
  ``i_max`` decisions were taken. A step after the end changes nothing and repeats the flags with
  reward 0 (the environment freezes finished episodes).
- ``reset(seed=s)`` gives world ``s`` of ``jaxplore compare`` (the same world and start, the same
  reset scan; ``world_reset_key``). Without a seed the world seed is drawn from the env's
  ``np_random`` in the training range ``[0, EVAL_SEED_START)``, so an agent trained on unseeded
  resets never meets the evaluation worlds. ``options={"world": World}`` explores a given world
  (on this config's grid) instead; the seed still draws the sensor and clustering keys.
- ``render()`` (``render_mode="rgb_array"``): uint8[H * s, W * s, 3], the belief (``viz.belief_image``
  colours), the valid candidates in blue and the robot in red with a heading tick, north up.

``ExplorationVectorEnv`` (``n`` robots): every ``reset`` and ``step`` is one compiled, vmapped JAX
call for the whole batch. Autoreset follows Gymnasium 1.x's default next-step mode
(``AutoresetMode.NEXT_STEP``): the step that ends an episode returns its last observation; the
next ``step`` ignores that environment's action, starts a new episode on a world drawn from the
vector env's ``np_random`` (reported in ``infos["world_seed"]``) and returns its first
observation with reward 0 and both flags False. ``reset(seed=s)`` seeds environment ``i`` with
``s + i`` (or takes a list of ``n`` seeds), as Gymnasium's own vector envs do.

Compiling: the jitted reset, step and their vmapped forms are built once per ``ExplorationEnv``
(its config and world source) and shared by every adapter instance, action mode and reward.
"""

from __future__ import annotations

import functools
import math
from typing import Any, NamedTuple, Optional

try:
    import gymnasium
    from gymnasium import spaces
    from gymnasium.vector.utils import batch_space
except ImportError as error:  # the core package never needs gymnasium; only this module does
    raise ImportError(
        "jaxplore.gym needs the optional dependency gymnasium (>= 1.0): "
        'install it with pip install -e ".[gym]" (or pip install "gymnasium>=1.0")'
    ) from error

import jax
import jax.numpy as jnp
import numpy as np
from matplotlib.colors import to_rgb

from jaxplore.config import EnvConfig
from jaxplore.sim import grid, metrics
from jaxplore.sim.env import EnvState, ExplorationEnv, _check_start, filter_costs, select
from jaxplore.sim.worlds import World
from jaxplore.study import viz
from jaxplore.study.evaluation import EVAL_SEED_START

ACTION_MODES = ("weight", "candidate")
REWARDS = ("episode", "dense")
RENDER_MODES = ("rgb_array",)
CANDIDATE_FEATURES = ("distance_norm", "gain_norm", "distance_m", "gain_cells", "dx_m", "dy_m", "size_cells")
"""The columns of ``obs["candidates"]``; the normalised pair is exactly what the filter layer weighs."""
MAX_SEED = 2**32
"""World seeds must lie in ``[0, MAX_SEED)`` (``jax.random.PRNGKey`` folds larger ones)."""

_ROBOT_RGB = to_rgb("red")
_CANDIDATE_RGB = to_rgb("tab:blue")
# The test of "compile once" wraps the functions this builds (chex.assert_max_traces) before jitting.
_jit = jax.jit


def world_reset_key(seed) -> jax.Array:
    """The reset key of world ``seed`` as ``jaxplore compare`` uses it (``seed``: an int in ``[0, 2**32)``).

    ``evaluation.compare`` keys episode ``seed`` with ``PRNGKey(seed)``; ``run_technique`` generates
    its world from the first of four splits, and ``episodes.run_episode`` resets with that same key.
    """
    return _episode_key(_seed_key(seed))


def _episode_key(seed_key: jax.Array) -> jax.Array:
    """``PRNGKey(seed)`` -> the key of that world and its reset (``world_reset_key``), traceable."""
    return jax.random.split(seed_key, 4)[0]


# ------------------------------------------------------------------------------ pure functions
def candidate_features(core: ExplorationEnv, state: EnvState) -> jax.Array:
    """float32[K, F]: the ``CANDIDATE_FEATURES`` of ``state``'s candidates, zero rows for invalid slots.

    The normalised distance and gain come from the filter layer itself: its cost
    ``w d_norm + (1 - w)(1 - g_norm)`` at w = 1 is ``d_norm`` and at w = 0 is ``1 - g_norm``
    (``g_norm`` to float32 rounding, about 1e-7), so the agent sees what ``select`` weighs.
    """
    cand = state.candidates
    valid = cand.valid
    d_norm = filter_costs(cand, jnp.float32(1.0))
    g_norm = 1.0 - filter_costs(cand, jnp.float32(0.0))
    offset = grid.cell_to_world(cand.rc, core.cfg.resolution_m) - state.pose[:2]
    columns = [
        d_norm,
        g_norm,
        cand.distance,
        cand.gain,
        offset[:, 0],
        offset[:, 1],
        cand.size.astype(jnp.float32),
    ]
    features = jnp.stack([c.astype(jnp.float32) for c in columns], axis=-1)
    return jnp.where(valid[:, None], features, 0.0)


def observation(core: ExplorationEnv, state: EnvState) -> dict:
    """The ``Dict`` observation of ``state`` (see the module doc) as JAX arrays."""
    return {
        "picture": core.observe(state),
        "candidates": candidate_features(core, state),
        "valid": state.candidates.valid.astype(jnp.int8),
    }


def end_flags(cfg: EnvConfig, state: EnvState) -> tuple[jax.Array, jax.Array]:
    """``(terminated, truncated)`` bool[] of a state: why its episode is over, if it is.

    The environment's done rule is ``no frontier | coverage >= coverage_done | step_count >= i_max``;
    the first two end the task itself (terminated), the cap alone is a time limit (truncated).
    """
    finished = (~state.frontier_left) | (state.coverage >= cfg.coverage_done)
    return state.done & finished, state.done & ~finished


def _step_info(info, w, dense) -> dict:
    return {
        "reward_episode": info.reward,
        "reward_dense": dense,
        "w": w,
        "chosen": info.chosen,
        "gain": info.gain,
        "distance": info.distance,
        "coverage": info.coverage,
        "travelled_m": info.travelled_m,
        "step_count": info.step_count,
        "objective": info.objective,
    }


def _reset_info(state: EnvState) -> dict:
    return {"coverage": state.coverage, "travelled_m": state.travelled_m, "step_count": state.step_count}


def _reset(core: ExplorationEnv, seed_key: jax.Array, world: World):
    """A new episode in ``world`` keyed by ``seed_key = PRNGKey(seed)``: ``(state, obs, info)``."""
    state = core.reset(_episode_key(seed_key), world)
    return state, observation(core, state), _reset_info(state)


def _make_world(core: ExplorationEnv, seed_key: jax.Array) -> World:
    """World ``seed`` of the comparison study for ``seed_key = PRNGKey(seed)``."""
    return core.make_world(_episode_key(seed_key))


def _step(core: ExplorationEnv, state: EnvState, w: jax.Array, slot: jax.Array, by_weight: jax.Array):
    """One decision: the filter layer's pick for ``w`` if ``by_weight`` else candidate ``slot``.

    Returns ``(state, obs, reward_episode, reward_dense, terminated, truncated, info)``; both
    rewards are computed (one compile serves both reward modes and both action modes).
    """
    slot = jnp.where(by_weight, select(state.candidates, w), slot).astype(jnp.int32)
    next_state, info = core.step(state, slot)
    explorable = jnp.sum(state.world.explorable, dtype=jnp.int32)  # the world of this decision
    dense = metrics.dense_term(info.gain, info.distance, info.travelled_m, core.cfg.horizon_m, explorable)
    terminated, truncated = end_flags(core.cfg, next_state)
    w_used = jnp.where(by_weight, w, jnp.nan).astype(jnp.float32)
    return (
        next_state,
        observation(core, next_state),
        info.reward,
        dense,
        terminated,
        truncated,
        _step_info(info, w_used, dense),
    )


class _Compiled(NamedTuple):
    make_world: Any  # (seed_key) -> World
    reset: Any  # (seed_key, world) -> (state, obs, info)
    step: Any  # (state, w, slot, by_weight) -> (state, obs, r_episode, r_dense, terminated, truncated, info)
    make_worlds: Any  # (seed_keys[n]) -> World[n]
    reset_batch: Any  # (seed_keys[n], worlds[n]) -> batched (state, obs, info)
    step_batch: Any  # (states, w[n], slot[n], by_weight) -> batched step outputs
    step_autoreset_batch: Any  # step_batch + (reset_mask[n], seed_keys[n]): masked envs start anew instead


@functools.lru_cache(maxsize=16)
def compiled(core: ExplorationEnv) -> _Compiled:
    """The jitted functions of ``core`` (one compile each, shared by every adapter on it)."""

    def make_world(seed_key):
        return _make_world(core, seed_key)

    def reset(seed_key, world):
        return _reset(core, seed_key, world)

    def step(state, w, slot, by_weight):
        return _step(core, state, w, slot, by_weight)

    def make_worlds(seed_keys):
        # The generator's batched path, exactly as the comparison study draws its worlds.
        return core.make_worlds(jax.vmap(_episode_key)(seed_keys))

    def reset_batch(seed_keys, worlds):
        return jax.vmap(lambda k, w: _reset(core, k, w))(seed_keys, worlds)

    def step_batch(states, w, slot, by_weight):
        return jax.vmap(lambda s, a, b: _step(core, s, a, b, by_weight))(states, w, slot)

    def step_autoreset_batch(states, w, slot, by_weight, reset_mask, seed_keys):
        return _step_autoreset(core, states, w, slot, by_weight, reset_mask, seed_keys)

    return _Compiled(
        *(
            _jit(f)
            for f in (make_world, reset, step, make_worlds, reset_batch, step_batch, step_autoreset_batch)
        )
    )


def _step_autoreset(core, states, w, slot, by_weight, reset_mask, seed_keys):
    """Batched ``_step``, except that environments in ``reset_mask`` start a new episode instead.

    Under ``vmap`` both branches run for every environment; the reset ones get the new episode's
    observation and info, reward 0 and both flags False (Gymnasium's next-step autoreset).
    """
    stepped = jax.vmap(lambda s, a, b: _step(core, s, a, b, by_weight))(states, w, slot)
    worlds = core.make_worlds(jax.vmap(_episode_key)(seed_keys))
    fresh_state, fresh_obs, fresh_info = jax.vmap(lambda k, wo: _reset(core, k, wo))(seed_keys, worlds)
    state, obs, r_episode, r_dense, terminated, truncated, info = stepped

    def pick(new, old):
        return jnp.where(reset_mask.reshape(reset_mask.shape + (1,) * (old.ndim - 1)), new, old)

    state = jax.tree.map(pick, fresh_state, state)
    obs = jax.tree.map(pick, fresh_obs, obs)
    info = {**info, **jax.tree.map(pick, fresh_info, {k: info[k] for k in fresh_info})}
    zero = jnp.zeros_like(r_episode)
    off = jnp.zeros_like(terminated)
    return (
        state,
        obs,
        pick(zero, r_episode),
        pick(zero, r_dense),
        pick(off, terminated),
        pick(off, truncated),
        info,
    )


# ---------------------------------------------------------------------------------- host side
def _core(env) -> ExplorationEnv:
    if env is None:
        return ExplorationEnv(EnvConfig())
    if isinstance(env, EnvConfig):
        return ExplorationEnv(env)
    if isinstance(env, ExplorationEnv):
        return env
    raise ValueError(
        f"env must be an EnvConfig or an ExplorationEnv (or "
        f"None for the default config), got {type(env).__name__}"
    )


def _check_modes(action_mode: str, reward: str, render_mode: Optional[str], render_scale) -> None:
    if action_mode not in ACTION_MODES:
        raise ValueError(f"unknown action_mode {action_mode!r}; choose from {ACTION_MODES}")
    if reward not in REWARDS:
        raise ValueError(f"unknown reward {reward!r}; choose from {REWARDS}")
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise ValueError(f"unknown render_mode {render_mode!r}; choose from {RENDER_MODES} (or None)")
    if render_scale is not None and (not isinstance(render_scale, (int, np.integer)) or render_scale < 1):
        raise ValueError(f"render_scale must be a whole number >= 1 (pixels per cell), got {render_scale!r}")


def _spaces(core: ExplorationEnv, action_mode: str) -> tuple[spaces.Space, spaces.Dict]:
    """The single environment's ``(action_space, observation_space)``."""
    cfg = core.cfg
    k, size, n_features = core.num_candidates, cfg.observation.size, len(CANDIDATE_FEATURES)
    if action_mode == "weight":
        action = spaces.Box(0.0, 1.0, (1,), np.float32)
    else:
        action = spaces.Discrete(k)
    ob = cfg.observation
    picture_low = min(ob.value_free, ob.value_unknown, ob.value_occupied, 0.0)
    picture_high = max(ob.value_free, ob.value_unknown, ob.value_occupied, 1.0)
    # Finite bounds: no path is longer than every cell's diagonal, no offset leaves the map, and no
    # gain or cluster holds more cells than the grid.
    cells = float(cfg.shape[0] * cfg.shape[1])
    longest = cells * cfg.resolution_m * math.sqrt(2.0)
    side = max(cfg.shape) * cfg.resolution_m
    low = np.array([0.0, 0.0, 0.0, 0.0, -side, -side, 0.0], np.float32)
    high = np.array([1.0, 1.0, longest, cells, side, side, cells], np.float32)
    observation_space = spaces.Dict(
        {
            "picture": spaces.Box(picture_low, picture_high, (3, size, size), np.float32),
            "candidates": spaces.Box(
                np.broadcast_to(low, (k, n_features)),
                np.broadcast_to(high, (k, n_features)),
                (k, n_features),
                np.float32,
            ),
            "valid": spaces.MultiBinary(k),
        }
    )
    return action, observation_space


def _seed_key(seed) -> jax.Array:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= int(seed) < MAX_SEED:
        raise ValueError(f"a world seed must be an int in [0, 2**32), got {seed!r}")
    return jax.random.PRNGKey(int(seed))


def _as_world(world, core: ExplorationEnv) -> World:
    """A given world as the arrays the jitted reset takes (fixed dtypes: no retrace), checked."""
    if not isinstance(world, World):
        raise ValueError(f'options["world"] must be a jaxplore.sim.worlds.World, got {type(world).__name__}')
    world = World(
        occupied=jnp.asarray(world.occupied, bool),
        start=jnp.asarray(world.start, jnp.float32),
        explorable=jnp.asarray(world.explorable, bool),
    )
    if world.occupied.shape != core.cfg.shape or world.explorable.shape != core.cfg.shape:
        raise ValueError(
            f'options["world"] has grids of shape {world.occupied.shape} / {world.explorable.shape}, '
            f"but this environment's config needs {core.cfg.shape}"
        )
    _check_start(world, core.cfg)
    return world


def _check_options(options) -> dict:
    options = {} if options is None else dict(options)
    unknown = sorted(set(options) - {"world"})
    if unknown:
        raise ValueError(
            f"unknown reset options {unknown}; the only option is 'world' (a jaxplore.sim.worlds.World)"
        )
    return options


def _weights(action, n: Optional[int]) -> np.ndarray:
    """float32[n] (or float32[] for ``n=None``) weights from a weight action, checked."""
    shape = (1,) if n is None else (n, 1)
    try:
        w = np.asarray(action, np.float64)
    except (TypeError, ValueError) as error:
        raise ValueError(f"a weight action must be a number in [0, 1], got {action!r}") from error
    if w.size != int(np.prod(shape)) or w.ndim > len(shape):
        raise ValueError(f"a weight action must have shape {shape}, got shape {w.shape}")
    w = w.reshape(-1)
    bad = ~np.isfinite(w) | (w < 0.0) | (w > 1.0)
    if bad.any():
        raise ValueError(f"weight action w must lie in [0, 1] (Box(0, 1, (1,))), got {w[bad].tolist()}")
    return w.astype(np.float32) if n is not None else np.float32(w[0])


def _slots(action, k: int, n: Optional[int]) -> np.ndarray:
    """int32[n] (or int32[]) candidate slots from a candidate action, checked against ``[0, k)``."""
    a = np.asarray(action)
    if a.dtype.kind not in "iu":
        raise ValueError(f"a candidate action must be an integer slot in [0, {k}), got {action!r}")
    expected = () if n is None else (n,)
    if a.shape != expected:
        raise ValueError(f"a candidate action must have shape {expected}, got shape {a.shape}")
    out = (a < 0) | (a >= k)
    if np.any(out):
        raise ValueError(
            f"candidate slot(s) {np.atleast_1d(a)[np.atleast_1d(out)].tolist()} outside Discrete({k}): "
            f"slots are 0 .. {k - 1}"
        )
    return a.astype(np.int32)


def _host(tree) -> Any:
    """Fresh, writable numpy copies of a pytree of device arrays (users keep what they get)."""
    return jax.tree.map(lambda x: np.array(x), jax.device_get(tree))


def _scalars(info: dict) -> dict:
    return {k: v.item() for k, v in info.items()}


def render_rgb(
    belief, pose, candidate_rc, candidate_valid, resolution: float, robot_radius_m: float, scale: int
) -> np.ndarray:
    """uint8[H * scale, W * scale, 3]: the belief with the valid candidates and the robot, north up.

    Args:
        belief: int8[H, W] belief codes; pose: (x m, y m, yaw rad); candidate_rc: int[K, 2] cells;
        candidate_valid: bool[K]; resolution: m per cell; robot_radius_m: the robot disc's radius;
        scale: pixels per cell.
    Colours: ``viz.belief_image``'s (unknown gray, free white, occupied black); candidates a blue
    square of about 0.3 m (at least 3 pixels); the robot a red disc with a red heading tick.
    """
    belief = np.asarray(belief)
    rgb = np.repeat(np.repeat(viz.belief_image(belief), scale, axis=0), scale, axis=1)
    h, w = rgb.shape[:2]
    # Pixel centres in metres (row 0 = lowest y before the flip, as in the belief).
    ys = (np.arange(h) + 0.5) * resolution / scale
    xs = (np.arange(w) + 0.5) * resolution / scale
    px, py = np.meshgrid(xs, ys)
    pose = np.asarray(pose, np.float64)
    half = max(0.15, 1.5 * resolution / scale)
    centres = np.asarray(grid.cell_to_world(np.asarray(candidate_rc), resolution), np.float64)[
        np.asarray(candidate_valid, bool)
    ]
    if len(centres):
        near = (np.abs(px[..., None] - centres[:, 0]) <= half) & (
            np.abs(py[..., None] - centres[:, 1]) <= half
        )
        rgb[near.any(axis=-1)] = _CANDIDATE_RGB
    radius = max(robot_radius_m, 1.5 * resolution / scale)
    dx, dy = px - pose[0], py - pose[1]
    along = dx * np.cos(pose[2]) + dy * np.sin(pose[2])
    across = -dx * np.sin(pose[2]) + dy * np.cos(pose[2])
    tick = (along >= 0) & (along <= 2.0 * radius) & (np.abs(across) <= max(0.25 * radius, resolution / scale))
    rgb[(dx**2 + dy**2 <= radius**2) | tick] = _ROBOT_RGB
    return np.ascontiguousarray(np.round(rgb[::-1] * 255.0).astype(np.uint8))


def _default_scale(cfg: EnvConfig) -> int:
    """Pixels per cell for an image about 400 pixels wide."""
    return max(1, math.ceil(400 / max(cfg.shape)))


class ExplorationGymEnv(gymnasium.Env):
    """One robot exploring jaxplore worlds through the Gymnasium API (see the module doc).

    Args:
        env: an ``EnvConfig`` (worlds from the generator), an ``ExplorationEnv`` (its world source,
            e.g. loaded maps) or None (``EnvConfig()``).
        action_mode: ``"weight"`` (``Box(0, 1, (1,))``) or ``"candidate"`` (``Discrete(K)``).
        reward: ``"episode"`` (eq. 6 at the episode's end) or ``"dense"`` (each decision's term).
        render_mode: None or ``"rgb_array"``.
        render_scale: pixels per cell of ``render()`` (default: about 400 pixels across).
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 4}

    def __init__(
        self,
        env=None,
        *,
        action_mode: str = "weight",
        reward: str = "episode",
        render_mode: Optional[str] = None,
        render_scale: Optional[int] = None,
    ):
        _check_modes(action_mode, reward, render_mode, render_scale)
        self.core = _core(env)
        self.action_mode, self.reward_mode, self.render_mode = action_mode, reward, render_mode
        self.render_scale = render_scale or _default_scale(self.core.cfg)
        self.action_space, self.observation_space = _spaces(self.core, action_mode)
        self._fns = compiled(self.core)
        self._state: Optional[EnvState] = None
        self._world_seed: Optional[int] = None

    @property
    def state(self) -> EnvState:
        """The current ``EnvState`` (on the device); ``reset`` first."""
        if self._state is None:
            raise RuntimeError("call reset() before step(), render() or state")
        return self._state

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        """Start an episode on world ``seed`` (or one drawn from ``np_random``, or ``options["world"]``)."""
        options = _check_options(options)
        if seed is not None:
            _seed_key(seed)  # a clear error before Gymnasium's own seeding sees it
        super().reset(seed=seed)
        world_seed = int(self.np_random.integers(0, EVAL_SEED_START)) if seed is None else seed
        key = _seed_key(world_seed)
        world = _as_world(options["world"], self.core) if "world" in options else self._fns.make_world(key)
        self._state, obs, info = self._fns.reset(key, world)
        self._world_seed = int(world_seed)
        info = _scalars(_host(info))
        info["world_seed"] = self._world_seed
        return _host(obs), info

    def step(self, action):
        """One decision; returns ``(obs, reward, terminated, truncated, info)``."""
        state = self.state
        if self.action_mode == "weight":
            w, slot, by_weight = _weights(action, None), np.int32(0), np.bool_(True)
        else:
            w, slot, by_weight = (
                np.float32(0.0),
                _slots(action, self.core.num_candidates, None),
                np.bool_(False),
            )
        self._state, obs, r_episode, r_dense, terminated, truncated, info = self._fns.step(
            state, w, slot, by_weight
        )
        obs, (r_episode, r_dense, terminated, truncated), info = _host(
            (obs, (r_episode, r_dense, terminated, truncated), info)
        )
        info = _scalars(info)
        if self.action_mode == "candidate":
            del info["w"]  # no weight was used (and NaN would compare unequal to itself)
        info["world_seed"] = self._world_seed
        reward = float(r_episode if self.reward_mode == "episode" else r_dense)
        return obs, reward, bool(terminated), bool(truncated), info

    def render(self):
        """uint8[H * s, W * s, 3] of the current belief,
        robot and candidates (``render_mode="rgb_array"``)."""
        if self.render_mode is None:
            gymnasium.logger.warn(
                'render() called without a render_mode; create the env with render_mode="rgb_array"'
            )
            return None
        state = jax.device_get(self.state)
        return render_rgb(
            state.belief,
            state.pose,
            state.candidates.rc,
            state.candidates.valid,
            self.core.cfg.resolution_m,
            self.core.cfg.robot_radius_m,
            self.render_scale,
        )


class ExplorationVectorEnv(gymnasium.vector.VectorEnv):
    """``num_envs`` robots in one compiled, vmapped JAX call per step (next-step autoreset).

    Args: ``num_envs`` (>= 1), then as ``ExplorationGymEnv``. ``reset(options={"world": World})``
    takes one world for every environment or a batch of ``num_envs`` worlds (leading axis);
    autoresets always draw generated worlds (or the ``ExplorationEnv``'s world source).
    """

    metadata = {
        "render_modes": list(RENDER_MODES),
        "render_fps": 4,
        "autoreset_mode": getattr(gymnasium.vector, "AutoresetMode", None)
        and gymnasium.vector.AutoresetMode.NEXT_STEP,
    }

    def __init__(
        self,
        num_envs: int,
        env=None,
        *,
        action_mode: str = "weight",
        reward: str = "episode",
        render_mode: Optional[str] = None,
        render_scale: Optional[int] = None,
    ):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an int >= 1, got {num_envs!r}")
        _check_modes(action_mode, reward, render_mode, render_scale)
        self.core = _core(env)
        self.num_envs = int(num_envs)
        self.action_mode, self.reward_mode, self.render_mode = action_mode, reward, render_mode
        self.render_scale = render_scale or _default_scale(self.core.cfg)
        self.single_action_space, self.single_observation_space = _spaces(self.core, action_mode)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._fns = compiled(self.core)
        self._states: Optional[EnvState] = None
        self._world_seeds = np.zeros(self.num_envs, np.int64)
        self._autoreset = np.zeros(self.num_envs, bool)

    def _seeds(self, seed) -> list[int]:
        if seed is None:
            return [int(s) for s in self.np_random.integers(0, EVAL_SEED_START, self.num_envs)]
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            return [int(seed) + i for i in range(self.num_envs)]
        seeds = list(seed)
        if len(seeds) != self.num_envs:
            raise ValueError(f"reset got {len(seeds)} seeds for {self.num_envs} environments")
        return seeds

    def _batched_world(self, world) -> World:
        if not isinstance(world, World):
            raise ValueError(
                f'options["world"] must be a jaxplore.sim.worlds.World, got {type(world).__name__}'
            )
        if np.ndim(world.occupied) == 2:
            one = _as_world(world, self.core)
            return jax.tree.map(lambda x: jnp.repeat(x[None], self.num_envs, axis=0), one)
        if np.shape(world.occupied)[0] != self.num_envs:
            raise ValueError(
                f'options["world"] holds {np.shape(world.occupied)[0]} worlds '
                f"for {self.num_envs} environments"
            )
        checked = [_as_world(jax.tree.map(lambda x: x[i], world), self.core) for i in range(self.num_envs)]
        return jax.tree.map(lambda *xs: jnp.stack(xs), *checked)

    def reset(self, *, seed=None, options: Optional[dict] = None):
        """Start ``num_envs`` episodes: ``seed`` an int (environment i gets ``seed + i``), a list, or None."""
        options = _check_options(options)
        if seed is None:
            super().reset(seed=None)
            seeds = self._seeds(None)
            keys = jnp.stack([_seed_key(s) for s in seeds])
        else:
            seeds = self._seeds(seed)
            keys = jnp.stack([_seed_key(s) for s in seeds])  # checks every seed before seeding np_random
            super().reset(seed=int(seeds[0]))
        worlds = self._batched_world(options["world"]) if "world" in options else self._fns.make_worlds(keys)
        self._states, obs, info = self._fns.reset_batch(keys, worlds)
        self._world_seeds = np.asarray(seeds, np.int64)
        self._autoreset = np.zeros(self.num_envs, bool)
        infos = _host(info)
        infos["world_seed"] = self._world_seeds.copy()
        return _host(obs), _with_masks(infos, np.ones(self.num_envs, bool), set(infos))

    def step(self, actions):
        """One decision in every environment; those whose episode ended on the last step start anew."""
        if self._states is None:
            raise RuntimeError("call reset() before step()")
        n = self.num_envs
        if self.action_mode == "weight":
            w, slot, by_weight = _weights(actions, n), np.zeros(n, np.int32), np.bool_(True)
        else:
            w, slot, by_weight = (
                np.zeros(n, np.float32),
                _slots(actions, self.core.num_candidates, n),
                np.bool_(False),
            )
        mask = self._autoreset.copy()
        if mask.any():
            seeds = self._world_seeds.copy()
            seeds[mask] = self.np_random.integers(0, EVAL_SEED_START, int(mask.sum()))
            keys = jnp.stack([_seed_key(int(s)) for s in seeds])
            out = self._fns.step_autoreset_batch(self._states, w, slot, by_weight, mask, keys)
            self._world_seeds = seeds
        else:
            out = self._fns.step_batch(self._states, w, slot, by_weight)
        self._states = out[0]
        obs, r_episode, r_dense, terminated, truncated, info = _host(out[1:])
        self._autoreset = terminated | truncated
        if self.action_mode == "candidate":
            del info["w"]
        info["world_seed"] = self._world_seeds.copy()
        reward = (r_episode if self.reward_mode == "episode" else r_dense).astype(np.float32)
        return (
            obs,
            reward,
            terminated,
            truncated,
            _with_masks(info, ~mask, set(_reset_info_keys()) | {"world_seed"}),
        )

    def render(self):
        """A tuple of ``num_envs`` RGB images
        (``render_mode="rgb_array"``), as Gymnasium's vector envs give."""
        if self.render_mode is None:
            gymnasium.logger.warn(
                'render() called without a render_mode; create the env with render_mode="rgb_array"'
            )
            return None
        if self._states is None:
            raise RuntimeError("call reset() before render()")
        s = jax.device_get(self._states)
        cfg = self.core.cfg
        return tuple(
            render_rgb(
                s.belief[i],
                s.pose[i],
                s.candidates.rc[i],
                s.candidates.valid[i],
                cfg.resolution_m,
                cfg.robot_radius_m,
                self.render_scale,
            )
            for i in range(self.num_envs)
        )

    @property
    def states(self) -> EnvState:
        """The current batched ``EnvState`` (leading axis ``num_envs``)."""
        if self._states is None:
            raise RuntimeError("call reset() first")
        return self._states


ENV_ID = "jaxplore/Exploration-v0"
"""The registered id: ``gymnasium.make(ENV_ID, env=cfg, ...)``,
``gymnasium.make_vec(ENV_ID, n, env=cfg, ...)``."""
if ENV_ID not in gymnasium.registry:
    gymnasium.register(
        id=ENV_ID,
        entry_point="jaxplore.gym:ExplorationGymEnv",
        vector_entry_point="jaxplore.gym:ExplorationVectorEnv",
    )


def _reset_info_keys() -> tuple[str, ...]:
    return ("coverage", "travelled_m", "step_count")


def _with_masks(infos: dict, step_mask: np.ndarray, always: set) -> dict:
    """Gymnasium's vector info layout: ``infos[k]`` an array over environments and ``infos["_" + k]``
    where it holds: keys in ``always`` everywhere, the others where ``step_mask`` (they belong to a
    decision, which an autoreset environment did not take)."""
    out = dict(infos)
    for key in infos:
        out["_" + key] = np.ones_like(step_mask) if key in always else step_mask.copy()
    return out
