"""The CNN-LSTM actor-critic of the paper (section III-B2), its action distribution, and the filter glue.

Framework: ``flax.linen``. Its parameters are a plain pytree and ``apply`` is a pure function, so a
whole training step (rollout, loss, gradient, optimiser) closes over ``apply`` and jit-compiles in
one piece, is shared between A3C threads without copying modules, and serialises as a dict of
arrays (``flax.serialization``). ``flax.nnx`` keeps state inside mutable objects, which would have
to be split and merged around every jitted function to get the same result.

Architecture (the paper gives the ingredients, not the sizes; sizes are ``NetworkConfig`` fields):

- Input float32[..., 3, 64, 64] (channels first, as ``jaxplore.sim.observation`` writes it).
- Encoder: ``len(conv_features)`` convolutions (the first ``first_kernel`` x ``first_kernel``, the
  rest 3 x 3), each with stride 2 and ELU: 64 -> 32 -> 16 -> 8 -> 4.
- Skip connections in the FCN manner (Long et al. 2015, the paper's [28]): every earlier feature map
  is carried to the bottleneck by a strided convolution whose kernel equals its stride (a lossless
  patch projection of the whole map, not a pooling), with ELU, and concatenated with the last map.
  The detailed maps (where exactly the robot and each frontier are) so reach the heads directly.
- Dense ``dense_features`` with ELU, then an LSTM (``lstm_features``) over the decision steps. Its
  carry is zeroed inside the scan where ``reset`` is True (the first step of a new episode), so a
  batch of environments that end at different times is handled in one scan.
- Actor: a Beta distribution over w in (0, 1) with ``alpha = 1 + softplus(a)``, ``beta = 1 +
  softplus(b)``. Both concentrations above 1 make the density unimodal and zero at the ends, so w
  never sits on the boundary and the log-density stays finite; a Beta needs no squashing
  correction, unlike a squashed Gaussian. The head starts near zero (alpha = beta = 1 + log 2), a
  broad hump around w = 0.5. Deterministic action (evaluation): the mean ``alpha / (alpha + beta)``,
  defined for every parameter and always strictly inside (0, 1); stochastic (training): a sample.
- Critic: a linear head V(s).

With the defaults the network has about 0.4 M parameters (1.6 MB as float32).

The filter layer (eq. 1) lives in the environment (``env.select(state, w)``); ``act`` glues the
two: observation -> w -> frontier index.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import flax.linen as nn
import jax
import jax.numpy as jnp
from flax import struct
from jax.scipy.special import betaln, digamma

from jaxplore.validation import require, require_fields

OBS_SHAPE = (3, 64, 64)
"""The network input of one decision: channels (occupancy, frontiers, robot), rows, columns."""

_W_EPS = 1e-6  # w is kept in [eps, 1 - eps] so that log pi(w) stays finite in float32


@dataclass(frozen=True)
class NetworkConfig:
    """Sizes of the actor-critic (the paper does not give them).

    Attributes:
        conv_features: output channels of the stride-2 convolutions, in order.
        first_kernel: kernel side of the first convolution (the others are 3 x 3).
        skip_features: channels of each skip projection to the bottleneck (0 = no skips).
        dense_features: width of the dense layer before the LSTM.
        lstm_features: LSTM hidden size.
    """

    conv_features: tuple[int, ...] = (16, 32, 32, 64)
    first_kernel: int = 5
    skip_features: int = 16
    dense_features: int = 128
    lstm_features: int = 128

    def __post_init__(self):
        object.__setattr__(self, "conv_features", tuple(int(c) for c in self.conv_features))
        require(
            len(self.conv_features) > 0 and min(self.conv_features) >= 1,
            f"NetworkConfig.conv_features must be positive ints, got {self.conv_features}",
        )
        require_fields(self, ("first_kernel", "dense_features", "lstm_features"), ">= 1", lambda v: v >= 1)
        require_fields(self, ("skip_features",), ">= 0", lambda v: v >= 0)


@struct.dataclass
class Beta:
    """A batch of Beta distributions over w in (0, 1)."""

    alpha: jax.Array  # float32[...]: first concentration, > 1
    beta: jax.Array  # float32[...]: second concentration, > 1

    def mean(self) -> jax.Array:
        return self.alpha / (self.alpha + self.beta)

    def mode(self) -> jax.Array:
        return (self.alpha - 1.0) / (self.alpha + self.beta - 2.0)

    def sample(self, key: jax.Array) -> jax.Array:
        w = jax.random.beta(key, self.alpha, self.beta)
        return jnp.clip(w, _W_EPS, 1.0 - _W_EPS)

    def log_prob(self, w: jax.Array) -> jax.Array:
        w = jnp.clip(w, _W_EPS, 1.0 - _W_EPS)
        return (
            (self.alpha - 1.0) * jnp.log(w)
            + (self.beta - 1.0) * jnp.log1p(-w)
            - betaln(self.alpha, self.beta)
        )

    def entropy(self) -> jax.Array:
        a, b = self.alpha, self.beta
        return betaln(a, b) - (a - 1.0) * digamma(a) - (b - 1.0) * digamma(b) + (a + b - 2.0) * digamma(a + b)


LSTMCarry = tuple  # (c, h), each float32[B, lstm_features]


def initial_carry(cfg: NetworkConfig, batch: int) -> LSTMCarry:
    """The zero LSTM state ``(c, h)`` of a batch, each float32[batch, lstm_features]."""
    z = jnp.zeros((batch, cfg.lstm_features), jnp.float32)
    return (z, z)


class _ResetLSTM(nn.Module):
    """An LSTM scanned over time whose carry is zeroed where ``reset`` is True."""

    features: int

    @functools.partial(
        nn.scan, variable_broadcast="params", split_rngs={"params": False}, in_axes=0, out_axes=0
    )
    @nn.compact
    def __call__(self, carry, xs):
        x, reset = xs  # float32[B, F], bool[B]
        carry = jax.tree.map(lambda c: jnp.where(reset[:, None], 0.0, c), carry)
        carry, y = nn.OptimizedLSTMCell(self.features, name="cell")(carry, x)
        return carry, y


def map_trunk(cfg: NetworkConfig, carry: LSTMCarry, obs: jax.Array, reset: jax.Array):
    """The shared context of the map picture: encoder, skips, dense layer and reset-LSTM.

    Called from inside the ``nn.compact`` method of a module (``ActorCritic``,
    ``jaxplore.scorer.CandidateScorer``): the layers it creates belong to that module, under the
    names ``conv{i}``, ``skip{i}``, ``dense`` and ``lstm`` at its top level, so both networks have
    the same trunk parameters (names and shapes) for the same ``NetworkConfig``.

    Args:
        cfg: the trunk's sizes (``NetworkConfig``; its actor and critic are not built here).
        carry: LSTM state ``(c, h)`` before the first step, each float32[B, lstm_features].
        obs: float32[T, B, 3, 64, 64] observations.
        reset: bool[T, B]; True where the step is the first of a new episode (carry zeroed).

    Returns:
        ``(carry, y)``: the LSTM state after the last step and its outputs float32[T, B, lstm_features].
    """
    t, b = obs.shape[:2]
    x = jnp.moveaxis(obs.reshape((t * b,) + obs.shape[2:]), 1, -1)  # NCHW -> NHWC
    maps = []
    for i, features in enumerate(cfg.conv_features):
        k = cfg.first_kernel if i == 0 else 3
        x = nn.elu(nn.Conv(features, (k, k), strides=(2, 2), padding="SAME", name=f"conv{i}")(x))
        maps.append(x)
    out_h, out_w = x.shape[1:3]
    parts = [x]
    if cfg.skip_features:
        for i, m in enumerate(maps[:-1]):
            sh, sw = m.shape[1] // out_h, m.shape[2] // out_w
            skip = nn.Conv(cfg.skip_features, (sh, sw), strides=(sh, sw), padding="VALID", name=f"skip{i}")
            parts.append(nn.elu(skip(m)))
    x = jnp.concatenate(parts, axis=-1).reshape((t, b, -1))
    x = nn.elu(nn.Dense(cfg.dense_features, name="dense")(x))
    return _ResetLSTM(cfg.lstm_features, name="lstm")(carry, (x, reset))


class ActorCritic(nn.Module):
    """The CNN-LSTM actor-critic over a sequence of decisions (see the module docstring)."""

    cfg: NetworkConfig

    @nn.compact
    def __call__(self, carry: LSTMCarry, obs: jax.Array, reset: jax.Array):
        """Run ``T`` decision steps for ``B`` environments.

        Args:
            carry: LSTM state ``(c, h)`` before the first step, each float32[B, lstm_features].
            obs: float32[T, B, 3, 64, 64] observations.
            reset: bool[T, B]; True where the step is the first of a new episode (carry zeroed).

        Returns:
            ``(carry, dist, value)``: the LSTM state after the last step, a ``Beta`` with
            float32[T, B] concentrations, and V(s) float32[T, B].
        """
        cfg = self.cfg
        carry, y = map_trunk(cfg, carry, obs, reset)
        logits = nn.Dense(2, kernel_init=nn.initializers.orthogonal(0.01), name="actor")(y)
        conc = 1.0 + nn.softplus(logits)
        value = nn.Dense(1, kernel_init=nn.initializers.orthogonal(1.0), name="critic")(y)[..., 0]
        return carry, Beta(alpha=conc[..., 0], beta=conc[..., 1]), value


def init_params(key: jax.Array, cfg: NetworkConfig, obs_shape: tuple[int, ...] = OBS_SHAPE):
    """Fresh parameters of ``ActorCritic(cfg)`` for observations of ``obs_shape``."""
    obs = jnp.zeros((1, 1) + tuple(obs_shape), jnp.float32)
    return _init(cfg)(key, initial_carry(cfg, 1), obs, jnp.zeros((1, 1), bool))


def init_from_example(key: jax.Array, cfg: NetworkConfig, obs: jax.Array, reset: jax.Array):
    """Parameters initialised on an example input (obs float32[T, B, 3, 64, 64], reset bool[T, B]);
    usable inside a traced function."""
    b = obs.shape[1]
    return ActorCritic(cfg).init(_init_key(key), initial_carry(cfg, b), obs, reset)["params"]


def _init_key(key: jax.Array) -> jax.Array:
    # Parameter initialisers draw from an RBG key derived from ``key``: XLA compiles threefry bit
    # generation slowly for the ~25 parameter arrays (over 10 s), RngBitGenerator in a fraction.
    # Same key -> same parameters on a given JAX/XLA version; checkpoints store the parameters.
    return jax.random.wrap_key_data(jax.random.bits(key, (4,), jnp.uint32), impl="rbg")


@functools.lru_cache(maxsize=16)
def _init(cfg: NetworkConfig):
    # One compiled init (flax's eager init compiles every op one by one). The dummy inputs are
    # arguments, not constants: XLA would constant-fold the whole forward pass, very slowly.
    net = ActorCritic(cfg)
    return jax.jit(lambda key, carry, obs, reset: net.init(_init_key(key), carry, obs, reset)["params"])


def param_count(params) -> int:
    return sum(int(x.size) for x in jax.tree.leaves(params))


def step(net: ActorCritic, params, carry: LSTMCarry, obs: jax.Array, reset: jax.Array):
    """One decision for a batch: obs float32[B, 3, 64, 64], reset bool[B] -> (carry, Beta[B], value[B])."""
    carry, dist, value = net.apply({"params": params}, carry, obs[None], reset[None])
    return carry, jax.tree.map(lambda a: a[0], dist), value[0]


def act(net: ActorCritic, env, params, carry, env_state, reset, key=None):
    """Observation -> w -> frontier, for a batch of environment states (vmapped over the env).

    Args:
        net: the ``ActorCritic``.
        env: an environment with ``observe(state)`` and ``select(state, w)`` (the filter layer).
        params: network parameters.
        carry: LSTM state of the batch.
        env_state: batched environment state (leading axis B).
        reset: bool[B]; True where ``env_state`` starts a new episode.
        key: a PRNG key for a stochastic action (training), or None for the deterministic mean.

    Returns:
        ``(carry, w float32[B], index int32[B], log_prob float32[B], value float32[B], obs)``.
    """
    obs = jax.vmap(env.observe)(env_state)
    carry, dist, value = step(net, params, carry, obs, reset)
    w = dist.mean() if key is None else dist.sample(key)
    index = jax.vmap(env.select)(env_state, w)
    return carry, w, index, dist.log_prob(w), value, obs
