"""A tiny decision-level environment with the interface of ``jaxplore.sim.env.ExplorationEnv``.

The trainer is tested against it, so that the learning core is tested on its own (and quickly). It
satisfies the training ``Environment`` protocol (``jaxplore.training.environment``) but for the
dense reward's extras (``info.travelled_m``, ``state.world``); ``tests/test_env_contract.py``
checks it with the simulator.

Every decision offers ``k`` candidate frontiers with a path distance ``d`` (metres, uniform in
``[d_min, d_max]``) and a shown gain ``g`` (uniform in ``[0, 1]``). Whatever the robot chooses, it
gains ``gain_per_step`` cells, so the displayed ``g`` is a distractor and the nearest candidate is
always the best choice: the best weight is ``w = 1`` (cost = d_norm only). The episode lasts
``i_max`` decisions; the reward is 0 except at the last step, where it is the paper's eq. 6,
computed here from the recorded ``d_i`` and ``g_i`` (written out again, independently of
``jaxplore.sim.metrics``).

The observation (float32[3, 64, 64]) encodes the candidates: channel 0 a border "wall", channel 1
each candidate ``j`` as a pixel at angle ``2 pi j / k`` around the centre and at a radius growing
with ``d`` (intensity ``0.5 + 0.5 g``), channel 2 the robot at the centre.

``candidate_features`` gives the candidate scorer (``jaxplore.scorer``) the same candidates as
float32[k, F] in its columns: valid, d_norm and g_norm (as ``select`` normalises them), the
distance in its metres scale, the shown gain as it is, each candidate's bearing (the angle the
observation draws it at), and the decision index; the columns the toy has no notion of
(position, cluster size, visited-nearby) are 0. Every slot is valid.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
from dataclasses import dataclass
from unittest import mock

import jax
import jax.numpy as jnp
from flax import struct

from jaxplore import scorer
from jaxplore.training.compile_options import OPT_LEVEL_VARIABLE


@dataclass(frozen=True)
class ToyConfig:
    """Attributes: see the module docstring. ``horizon_m`` is D_h of eq. 6 in metres."""

    i_max: int = 5
    k: int = 8
    d_min: float = 1.0
    d_max: float = 10.0
    gain_per_step: float = 1.0
    horizon_m: float = 25.0
    size: int = 64


@struct.dataclass
class ToyState:
    key: jax.Array  # uint32[2]: the key the next candidates are drawn from
    d: jax.Array  # float32[k]: path distance of each candidate, metres
    g: jax.Array  # float32[k]: shown gain of each candidate (a distractor)
    step: jax.Array  # int32[]: decisions taken in this episode
    dists: jax.Array  # float32[i_max]: d_i of each decision so far (0 after the last)
    gains: jax.Array  # float32[i_max]: g_i of each decision so far


@struct.dataclass
class ToyInfo:
    reward: jax.Array  # float32[]: eq. 6 at the episode's last step, else 0
    done: jax.Array  # bool[]: this step ended the episode
    gain: jax.Array  # float32[]: g_i, cells
    distance: jax.Array  # float32[]: d_i, metres
    coverage: jax.Array  # float32[]: fraction of the episode done (a stand-in)


def reward_eq6(gains: jax.Array, dists: jax.Array, horizon: float) -> jax.Array:
    """Eq. 6 for one finished episode: float32[N] gains and distances -> float32[]."""
    cum = jnp.cumsum(gains)
    total_g = cum[-1]
    total_d = jnp.sum(dists)
    return (jnp.sum(cum * dists) + (horizon - total_d) * total_g) / (horizon * total_g)


class ToyEnv:
    """See the module docstring; the methods mirror ``ExplorationEnv`` (hashable by identity)."""

    def __init__(self, cfg: ToyConfig = ToyConfig()):
        self.cfg = cfg

    def _draw(self, key):
        kd, kg = jax.random.split(key)
        d = jax.random.uniform(kd, (self.cfg.k,), minval=self.cfg.d_min, maxval=self.cfg.d_max)
        g = jax.random.uniform(kg, (self.cfg.k,))
        return d, g

    def reset(self, key: jax.Array) -> ToyState:
        key, sub = jax.random.split(key)
        d, g = self._draw(sub)
        z = jnp.zeros((self.cfg.i_max,), jnp.float32)
        return ToyState(key=key, d=d, g=g, step=jnp.int32(0), dists=z, gains=z)

    def observe(self, state: ToyState) -> jax.Array:
        c = self.cfg
        s = c.size
        img = jnp.zeros((3, s, s), jnp.float32)
        img = img.at[0, 0, :].set(1.0).at[0, -1, :].set(1.0).at[0, :, 0].set(1.0).at[0, :, -1].set(1.0)
        centre = s // 2
        angle = 2.0 * math.pi * jnp.arange(c.k) / c.k
        radius = 2.0 + (s / 2 - 4.0) * (state.d - c.d_min) / (c.d_max - c.d_min)
        rows = jnp.clip(jnp.round(centre + radius * jnp.sin(angle)).astype(jnp.int32), 1, s - 2)
        cols = jnp.clip(jnp.round(centre + radius * jnp.cos(angle)).astype(jnp.int32), 1, s - 2)
        img = img.at[1, rows, cols].set(0.5 + 0.5 * state.g)
        return img.at[2, centre, centre].set(1.0)

    def select(self, state: ToyState, w: jax.Array) -> jax.Array:
        d_norm = state.d / jnp.max(state.d)
        g_norm = state.g / jnp.max(state.g)
        cost = w * d_norm + (1.0 - w) * (1.0 - g_norm)
        return jnp.argmin(cost).astype(jnp.int32)

    def candidate_features(self, state: ToyState) -> jax.Array:
        """float32[k, F]: the scorer's input (module docstring; F = ``scorer.NUM_FEATURES``)."""
        c = self.cfg
        angle = 2.0 * math.pi * jnp.arange(c.k) / c.k
        columns = {
            "valid": jnp.ones((c.k,)),
            "d_norm": state.d / jnp.max(state.d),
            "g_norm": state.g / jnp.max(state.g),
            "distance": state.d / scorer.DISTANCE_SCALE_M,
            "gain": state.g,
            "bearing_cos": jnp.cos(angle),
            "bearing_sin": jnp.sin(angle),
            "decision": jnp.broadcast_to(state.step / scorer.STEP_SCALE, (c.k,)),
        }
        zero = jnp.zeros((c.k,))
        return jnp.stack([columns.get(n, zero) for n in scorer.FEATURE_NAMES], axis=-1).astype(jnp.float32)

    def step(self, state: ToyState, idx: jax.Array) -> tuple[ToyState, ToyInfo]:
        c = self.cfg
        d_i = state.d[idx]
        g_i = jnp.float32(c.gain_per_step)
        dists = state.dists.at[state.step].set(d_i)
        gains = state.gains.at[state.step].set(g_i)
        step = state.step + 1
        done = step >= c.i_max
        reward = jnp.where(done, reward_eq6(gains, dists, c.horizon_m), 0.0)
        key, sub = jax.random.split(state.key)
        d, g = self._draw(sub)
        new = ToyState(key=key, d=d, g=g, step=step, dists=dists, gains=gains)
        # As in ExplorationEnv, a finished episode stays as it is: reward 0, done stays True.
        over = state.step >= c.i_max
        new = jax.tree.map(lambda old, nw: jnp.where(over, old, nw), state, new)
        info = ToyInfo(
            reward=jnp.where(over, 0.0, reward).astype(jnp.float32),
            done=done | over,
            gain=jnp.where(over, 0.0, g_i),
            distance=jnp.where(over, 0.0, d_i),
            coverage=(jnp.minimum(step, c.i_max) / c.i_max).astype(jnp.float32),
        )
        return new, info

    def step_autoreset(self, state: ToyState, idx: jax.Array, key: jax.Array):
        new, info = self.step(state, idx)
        fresh = self.reset(key)
        new = jax.tree.map(lambda a, b: jnp.where(info.done, a, b), fresh, new)
        return new, info


def make(config: dict | None = None) -> ToyEnv:
    """Factory for ``python -m train --env-factory tests.toy_env:make``: a dict of ToyConfig fields."""
    fields = {f.name for f in dataclasses.fields(ToyConfig)}
    config = dict(config or {})
    unknown = set(config) - fields
    if unknown:
        raise ValueError(f"unknown ToyConfig fields: {sorted(unknown)}")
    return ToyEnv(ToyConfig(**config))


FACTORY = "tests.toy_env:make"
"""The factory string a training run on the toy env records (and ``--env-factory`` takes)."""


@contextlib.contextmanager
def optimised_training():
    """Compile the training programs built inside at LLVM level 2 (``JAXPLORE_TRAINING_OPT_LEVEL``).

    The suite compiles at level 0 (``conftest.py``), where compiling dominates. A toy-env training
    program is the exception: cheap to compile at any level, it then runs for 60 to 120 updates,
    which take several times longer at level 0 (120 updates and their test agent: 39 s at level 0,
    17 s with the training programs at level 2). Programs with the real simulator inside stay at
    level 0: they run a few updates, and compiling them at level 2 costs more than it saves.
    """
    with mock.patch.dict(os.environ, {OPT_LEVEL_VARIABLE: "2"}):
        yield


def train_on_toy(cfg, path, resume: bool = False, env: ToyEnv | None = None, overwrite: bool = False):
    """``run_training`` on the toy env (default ``ToyConfig``) into ``path``, quietly, no plots,
    its training programs compiled as ``optimised_training`` says."""
    from jaxplore.training.run import run_training

    env = env if env is not None else ToyEnv(ToyConfig())
    with optimised_training():
        return run_training(
            env, cfg, path, env_config={}, env_factory=FACTORY, resume=resume, overwrite=overwrite,
            progress=False, plot=False,
        )  # fmt: skip


def csv_rows(path) -> list[dict]:
    """The rows of a training log (``train.csv``, ``test_agent.csv``) as dicts of strings."""
    import csv

    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def csv_column(rows, key):
    """float64[N] column ``key`` of ``csv_rows`` (empty cells NaN)."""
    import numpy as np

    return np.array([float(r[key]) if r[key] != "" else np.nan for r in rows])
