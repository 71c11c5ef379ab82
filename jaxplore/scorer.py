"""A candidate scorer: a network that chooses the frontier itself, beside the paper's w-policy (issue 15).

The paper's actor outputs one weight w and the filter layer (``env.select``) can only pick a
candidate on the trade-off line between distance and gain. The scorer gives every candidate slot a
logit instead and samples (training) or takes the most probable (evaluation) slot, in the manner
of attention-based viewpoint pointers (ARiADNE). Framework and conventions as ``jaxplore.policy``:
``flax.linen``, parameters a plain pytree, ``apply`` pure.

Architecture (sizes are ``ScorerConfig`` fields):

- Context: the map picture float32[..., 3, 64, 64] through the paper network's trunk and its
  LSTM across decisions (``policy.map_trunk`` with ``ScorerConfig.network``: the same layers,
  the same names ``conv{i}``, ``skip{i}``, ``dense``, ``lstm``, the carry zeroed where ``reset``).
- Candidates: ``candidate_features`` (the table there), float32[..., K, F], through a two-layer
  ELU MLP to ``embed_features``, plus a linear projection of the LSTM output added to every slot.
- Set encoder: ``attention_layers`` pre-LayerNorm transformer blocks (multi-head self-attention
  over the K slots, then a feed-forward ELU MLP, each residual). Keys of invalid slots are masked
  out, so the valid slots' outputs do not depend on what the invalid ones hold. No positional
  encoding: the slots are a set, and permuting the candidates permutes the logits.
- Actor: one linear logit per slot, started near 0 (orthogonal init with gain 0.01: a near-uniform
  choice among the valid candidates); invalid slots get ``MASKED_LOGIT``.
- Prior (optional, ``ScorerConfig.prior_w``): the filter layer's own preference added to every
  logit, ``-(w d_norm + (1 - w)(1 - g_norm)) / prior_temperature``, with the actor started at
  exactly 0. A fresh scorer then takes the hybrid rule's candidate as its mode and samples its
  near neighbours in cost, and learning has only to find where to leave the rule: a residual on a
  rule that is already good, not a search from a uniform choice over ~27 slots (the run from a
  uniform start learned nothing visible in 39 A2C updates).
- Critic: a linear V(s) of the LSTM output and the mean encoding of the valid slots.

No parameter shape depends on K, so a scorer trained with one ``FrontierConfig.k_max`` runs with
any other. With the defaults the network has 506,866 parameters (2.03 MB as float32), of which
the trunk (the same names and shapes as ``ActorCritic``'s) is 421,360.

Tier 4 of docs/design.md's layering (it builds on ``env``'s filter-layer normalisation and on
``policy``); ``training`` is not imported.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, fields

import flax.linen as nn
import jax
import jax.numpy as jnp
from flax import struct

from jaxplore import policy
from jaxplore.sim import candidates as cand
from jaxplore.sim import grid
from jaxplore.sim.env import normalised_terms
from jaxplore.sim.frontiers import Candidates
from jaxplore.validation import is_finite_real, require, require_fields

MASKED_LOGIT = -1e9
"""The logit of an invalid slot. A large finite negative rather than ``-inf``: softmax underflows
``exp(-1e9 - max)`` to exactly 0 in float32, so an invalid slot has probability exactly 0, while
log-softmax, the entropy's ``p log p`` and their gradients stay finite everywhere, including the
steps of a finished episode where no slot is valid (training masks them out; with ``-inf`` they
would give ``-inf - -inf = nan`` and ``0 * -inf = nan``, and a nan gradient survives the mask)."""

DISTANCE_SCALE_M = 20.0
"""Metres per unit of the raw path distance feature (half the 40 m training world)."""
POSITION_SCALE_M = 20.0
"""Metres per unit of the forward / left position features."""
GAIN_SCALE_M2 = 100.0
"""Square metres per unit of the raw gain feature: about the disc of the default 5.6 m laser."""
SIZE_SCALE_M = 10.0
"""Metres of boundary per unit of the cluster size feature."""
STEP_SCALE = 100.0
"""Decisions per unit of the decision index feature."""
NEAR_VISITED_M = 1.0
"""Default radius of the visited-nearby test, metres."""

FEATURE_NAMES = (
    "valid",
    "d_norm",
    "g_norm",
    "distance",
    "gain",
    "forward",
    "left",
    "bearing_cos",
    "bearing_sin",
    "size",
    "near_visited",
    "decision",
)
NUM_FEATURES = len(FEATURE_NAMES)


def candidate_features(
    candidates: Candidates,
    pose: jax.Array,
    step_count: jax.Array,
    resolution: float,
    visited: jax.Array | None = None,
    near_visited_m: float = NEAR_VISITED_M,
) -> jax.Array:
    """float32[K, F]: the scorer's input for each candidate slot of one decision (F = ``NUM_FEATURES``).

    ======  ==============  ======================================================================
    column  name            value (every column is 0 in an invalid slot)
    ======  ==============  ======================================================================
    0       valid           1
    1       d_norm          the filter layer's ``d / max valid d`` (``env.normalised_terms``)
    2       g_norm          the filter layer's ``g / max valid g`` (``env.normalised_terms``)
    3       distance        path distance d, metres / ``DISTANCE_SCALE_M`` (20 m)
    4       gain            gain g, cells * ``resolution``^2 / ``GAIN_SCALE_M2`` (100 m^2)
    5       forward         candidate cell centre minus robot, along the heading, m / 20 m
    6       left            the same, 90 degrees anticlockwise of the heading, m / 20 m
    7       bearing_cos     cosine of the candidate's bearing from the heading (0 at the robot)
    8       bearing_sin     sine of that bearing, positive to the left (0 at the robot)
    9       size            cluster size, cells * ``resolution`` (boundary metres) / 10 m
    10      near_visited    1 if a ``visited`` cell lies within ``near_visited_m`` of the candidate
    11      decision        ``step_count / STEP_SCALE`` (100 decisions)
    ======  ==============  ======================================================================

    Gain and size are cell counts turned into square metres and metres, so the same place gives
    the same features at 0.05 m and at 0.1 m cells (as the 64 x 64 picture does).

    Args:
        candidates: one decision's ``Candidates`` (K slots, unbatched; vmap for a batch).
        pose: float32[3], the robot's (x m, y m, yaw rad).
        step_count: int32[], decisions taken before this one.
        resolution: cell size in metres (a Python number: it sets the static disc of the test).
        visited: bool[H, W], cells near where the robot stopped (``EnvState.visited``), or None
            (no stop history, as on a real robot: ``near_visited`` is then 0).
        near_visited_m: radius of the visited-nearby test, metres (a Python number, >= 0).
    """
    _check_feature_inputs(candidates, pose, resolution, visited, near_visited_m)
    valid = candidates.valid
    d_norm, g_norm = normalised_terms(candidates)
    distance = jnp.where(valid, candidates.distance, 0.0) / DISTANCE_SCALE_M
    gain = jnp.where(valid, candidates.gain, 0.0) * (resolution**2 / GAIN_SCALE_M2)
    pose = jnp.asarray(pose, jnp.float32)
    delta = grid.cell_to_world(candidates.rc, resolution) - pose[None, :2]
    cos, sin = jnp.cos(pose[2]), jnp.sin(pose[2])
    forward = cos * delta[:, 0] + sin * delta[:, 1]
    left = -sin * delta[:, 0] + cos * delta[:, 1]
    radius = jnp.hypot(forward, left)
    away = radius > 1e-6
    safe = jnp.where(away, radius, 1.0)
    size = candidates.size.astype(jnp.float32) * (resolution / SIZE_SCALE_M)
    if visited is None:
        near = jnp.zeros(valid.shape, jnp.float32)
    else:
        near = (cand.disc_counts(visited, candidates.rc, near_visited_m / resolution) > 0).astype(jnp.float32)
    decision = jnp.broadcast_to(jnp.asarray(step_count, jnp.float32) / STEP_SCALE, valid.shape)
    columns = (
        jnp.ones(valid.shape, jnp.float32),
        d_norm,
        g_norm,
        distance,
        gain,
        forward / POSITION_SCALE_M,
        left / POSITION_SCALE_M,
        jnp.where(away, forward / safe, 0.0),
        jnp.where(away, left / safe, 0.0),
        size,
        near,
        decision,
    )
    return jnp.where(valid[:, None], jnp.stack(columns, axis=-1), 0.0).astype(jnp.float32)


def _check_feature_inputs(candidates, pose, resolution, visited, near_visited_m) -> None:
    k_shape = candidates.valid.shape
    require(len(k_shape) == 1, f"candidate_features takes one decision's bool[K] valid, got shape {k_shape}")
    for name in ("rc", "size", "gain", "distance"):
        shape = getattr(candidates, name).shape
        expected = k_shape + ((2,) if name == "rc" else ())
        require(
            shape == expected, f"candidate_features: candidates.{name} has shape {shape}, expected {expected}"
        )
    require(
        jnp.shape(pose) == (3,), f"candidate_features: pose must be float32[3], got shape {jnp.shape(pose)}"
    )
    grid.require_positive_resolution(resolution)
    require(
        is_finite_real(near_visited_m) and near_visited_m >= 0,
        f"candidate_features: near_visited_m must be a number >= 0, got {near_visited_m}",
    )
    if visited is not None:
        require(
            jnp.ndim(visited) == 2,
            f"candidate_features: visited must be bool[H, W], got {jnp.shape(visited)}",
        )


def state_features(state, resolution: float, near_visited_m: float = NEAR_VISITED_M) -> jax.Array:
    """``candidate_features`` of a decision: an ``EnvState`` (with ``visited``) or a ``DecisionState``
    (without: no stop history), unbatched. Returns float32[K, F]."""
    visited = getattr(state, "visited", None)
    return candidate_features(
        state.candidates, state.pose, state.step_count, resolution, visited, near_visited_m
    )


@dataclass(frozen=True)
class ScorerSizes:
    """The candidate scorer's own sizes and prior, without its trunk: ``ScorerConfig`` adds the
    trunk, and a training config carries these in ``training.config.PolicyConfig``.

    Attributes:
        embed_features: width of a candidate's encoding (divisible by ``attention_heads``).
        mlp_features: hidden width of the candidate MLP and of each block's feed-forward.
        attention_layers: self-attention blocks over the candidates (0 = candidates scored alone).
        attention_heads: heads of each attention.
        prior_w: the hybrid rule's w whose filter-layer cost is added as a prior to the logits
            (see the module docstring), or None for none. In [0, 1].
        prior_temperature: cost units per unit of logit of that prior (> 0): 0.05 puts 58 % of the
            mass on the rule's own candidate on average over the training worlds' decisions (~27
            valid slots), 0.02 80 %, 0.1 36 %.
    """

    embed_features: int = 64
    mlp_features: int = 128
    attention_layers: int = 2
    attention_heads: int = 4
    prior_w: float | None = None
    prior_temperature: float = 0.05

    def __post_init__(self):
        name = type(self).__name__
        positive = ("embed_features", "mlp_features", "attention_heads")
        require_fields(self, positive + ("attention_layers",), "an int", lambda v: isinstance(v, int))
        require_fields(self, positive, ">= 1", lambda v: v >= 1)
        require_fields(self, ("attention_layers",), ">= 0", lambda v: v >= 0)
        require(
            self.embed_features % self.attention_heads == 0,
            f"{name}.embed_features must be divisible by attention_heads ({self.attention_heads}), "
            f"got {self.embed_features}",
        )
        require(
            self.prior_w is None or (is_finite_real(self.prior_w) and 0.0 <= self.prior_w <= 1.0),
            f"{name}.prior_w must be None or a number in [0, 1], got {self.prior_w!r}",
        )
        require(
            is_finite_real(self.prior_temperature) and self.prior_temperature > 0,
            f"{name}.prior_temperature must be a number > 0, got {self.prior_temperature!r}",
        )

    def sizes(self) -> dict:
        """These fields by name (what ``ScorerConfig(network=..., **sizes)`` takes)."""
        return {f.name: getattr(self, f.name) for f in fields(ScorerSizes)}


@dataclass(frozen=True)
class ScorerConfig(ScorerSizes):
    """Sizes of the candidate scorer: ``ScorerSizes`` on a trunk.

    Attributes:
        network: the map trunk and LSTM (``NetworkConfig``; only its trunk fields and
            ``lstm_features`` are used, the w-policy's actor and critic are not built).
        (the rest): ``ScorerSizes``.
    """

    network: policy.NetworkConfig = field(default_factory=policy.NetworkConfig)

    def __post_init__(self):
        require(
            isinstance(self.network, policy.NetworkConfig),
            f"ScorerConfig.network must be a NetworkConfig, got {type(self.network).__name__}",
        )
        super().__post_init__()


@struct.dataclass
class Categorical:
    """A batch of distributions over K candidate slots that never puts mass on an invalid slot.

    ``logits`` already hold ``MASKED_LOGIT`` in invalid slots (``CandidateScorer`` writes them so).
    Where no slot is valid (a finished episode), ``log_prob`` is that of a uniform choice, the
    entropy 0, and ``sample`` and ``mode`` give slot 0, as ``env.select`` does.
    """

    logits: jax.Array  # float32[..., K]
    valid: jax.Array  # bool[..., K]

    def log_probs(self) -> jax.Array:
        """float32[..., K]: log pi(k); about ``MASKED_LOGIT`` (finite) for invalid slots."""
        return jax.nn.log_softmax(self.logits, axis=-1)

    def probs(self) -> jax.Array:
        """float32[..., K]: pi(k), exactly 0 for invalid slots."""
        return jnp.where(self.valid, jax.nn.softmax(self.logits, axis=-1), 0.0)

    def log_prob(self, index: jax.Array) -> jax.Array:
        """float32[...]: log pi(index) of int[...] slots (finite; one valid slot gives 0)."""
        index = jnp.asarray(index, jnp.int32)[..., None]
        return jnp.take_along_axis(self.log_probs(), index, axis=-1)[..., 0]

    def entropy(self) -> jax.Array:
        """float32[...]: -sum_k pi(k) log pi(k) over the valid slots, nats (0 for one valid slot)."""
        p, logp = self.probs(), self.log_probs()
        return -jnp.sum(jnp.where(self.valid, p * logp, 0.0), axis=-1)

    def sample(self, key: jax.Array) -> jax.Array:
        """int32[...]: a slot drawn from pi (Gumbel-max over the valid slots only)."""
        gumbel = jax.random.gumbel(key, self.logits.shape, self.logits.dtype)
        return _valid_argmax(self.logits + gumbel, self.valid)

    def mode(self) -> jax.Array:
        """int32[...]: the most probable valid slot (ties to the lowest)."""
        return _valid_argmax(self.logits, self.valid)


def _valid_argmax(score: jax.Array, valid: jax.Array) -> jax.Array:
    # -inf only inside the argmax, where no gradient flows: an invalid slot can never win, and with
    # no valid slot every score is -inf and argmax returns slot 0.
    return jnp.argmax(jnp.where(valid, score, -jnp.inf), axis=-1).astype(jnp.int32)


class _Block(nn.Module):
    """A pre-LayerNorm transformer block over the slot axis, keys masked by ``valid``."""

    cfg: ScorerConfig

    @nn.compact
    def __call__(self, x: jax.Array, valid: jax.Array) -> jax.Array:
        cfg = self.cfg
        mask = valid[..., None, None, :]  # [..., heads, queries, keys]: every query sees the valid keys
        attend = nn.MultiHeadDotProductAttention(
            cfg.attention_heads, qkv_features=cfg.embed_features, name="attention"
        )
        x = x + attend(nn.LayerNorm(name="norm_attention")(x), mask=mask)
        h = nn.elu(nn.Dense(cfg.mlp_features, name="ff_hidden")(nn.LayerNorm(name="norm_ff")(x)))
        return x + nn.Dense(cfg.embed_features, name="ff_out")(h)


class CandidateScorer(nn.Module):
    """The candidate scorer over a sequence of decisions (see the module docstring)."""

    cfg: ScorerConfig

    @nn.compact
    def __call__(self, carry, obs: jax.Array, reset: jax.Array, features: jax.Array, valid: jax.Array):
        """Run ``T`` decision steps for ``B`` environments with ``K`` candidate slots each.

        Args:
            carry: LSTM state ``(c, h)`` before the first step, each float32[B, lstm_features].
            obs: float32[T, B, 3, 64, 64] observations.
            reset: bool[T, B]; True where the step is the first of a new episode (carry zeroed).
            features: float32[T, B, K, F], ``candidate_features`` of each decision.
            valid: bool[T, B, K], the slots that hold a candidate.

        Returns:
            ``(carry, dist, value)``: the LSTM state after the last step, a ``Categorical`` with
            float32[T, B, K] logits, and V(s) float32[T, B].
        """
        _check_call_inputs(obs, reset, features, valid)
        cfg = self.cfg
        carry, y = policy.map_trunk(cfg.network, carry, obs, reset)
        x = nn.elu(nn.Dense(cfg.mlp_features, name="embed_hidden")(features))
        x = nn.Dense(cfg.embed_features, name="embed")(x)
        x = x + nn.Dense(cfg.embed_features, name="context")(y)[..., None, :]
        for i in range(cfg.attention_layers):
            x = _Block(cfg, name=f"block{i}")(x, valid)
        x = nn.LayerNorm(name="norm_out")(x)
        actor_init = nn.initializers.orthogonal(0.01) if cfg.prior_w is None else nn.initializers.zeros
        logits = nn.Dense(1, kernel_init=actor_init, name="actor")(x)[..., 0]
        if cfg.prior_w is not None:
            logits = logits + prior_logits(features, cfg.prior_w, cfg.prior_temperature)
        weights = valid.astype(x.dtype)[..., None]
        pooled = jnp.sum(x * weights, axis=-2) / jnp.maximum(jnp.sum(weights, axis=-2), 1.0)
        value = nn.Dense(1, kernel_init=nn.initializers.orthogonal(1.0), name="critic")(
            jnp.concatenate([y, pooled], axis=-1)
        )[..., 0]
        return carry, Categorical(logits=jnp.where(valid, logits, MASKED_LOGIT), valid=valid), value


def prior_logits(features: jax.Array, w: float, temperature: float) -> jax.Array:
    """float32[..., K]: ``-(w d_norm + (1 - w)(1 - g_norm)) / temperature`` from the ``d_norm`` and
    ``g_norm`` columns of float32[..., K, F] features: the filter layer's cost (``env.filter_costs``)
    as a logit, so its argmax over the valid slots is ``env.select``'s candidate (ties aside)."""
    d_norm = features[..., FEATURE_NAMES.index("d_norm")]
    g_norm = features[..., FEATURE_NAMES.index("g_norm")]
    return -(w * d_norm + (1.0 - w) * (1.0 - g_norm)) / temperature


def _check_call_inputs(obs, reset, features, valid) -> None:
    require(obs.ndim == 5, f"CandidateScorer: obs must be float32[T, B, 3, 64, 64], got shape {obs.shape}")
    tb = obs.shape[:2]
    require(reset.shape == tb, f"CandidateScorer: reset has shape {reset.shape}, expected {tb}")
    require(
        features.ndim == 4 and features.shape[:2] == tb,
        f"CandidateScorer: features must be float32[T, B, K, F] with T, B = {tb}, got {features.shape}",
    )
    require(
        valid.shape == features.shape[:3],
        f"CandidateScorer: valid has shape {valid.shape}, expected {features.shape[:3]}",
    )


def env_features(env, state) -> jax.Array:
    """float32[K, F]: the scorer's input for one unbatched state of ``env``.

    An environment may say how its candidates look to the scorer with a method
    ``candidate_features(state) -> float32[K, F]`` (the optional member of the training
    ``Environment`` protocol; the tests' toy environment has one); otherwise ``state`` must be a
    simulator state and ``state_features(state, env.cfg.resolution_m)`` is used.
    """
    own = getattr(env, "candidate_features", None)
    if callable(own):
        return own(state)
    return state_features(state, env.cfg.resolution_m)


def features_valid(features: jax.Array) -> jax.Array:
    """bool[..., K]: the slots that hold a candidate, read from the ``valid`` column of
    float32[..., K, F] features (1 in a candidate's slot, 0 elsewhere)."""
    return features[..., FEATURE_NAMES.index("valid")] > 0.5


def initial_carry(cfg: ScorerConfig, batch: int) -> policy.LSTMCarry:
    """The zero LSTM state ``(c, h)`` of a batch, each float32[batch, network.lstm_features]."""
    return policy.initial_carry(cfg.network, batch)


def init_params(key: jax.Array, cfg: ScorerConfig, num_features: int = NUM_FEATURES):
    """Fresh parameters of ``CandidateScorer(cfg)`` (none of their shapes depends on K)."""
    obs = jnp.zeros((1, 1) + policy.OBS_SHAPE, jnp.float32)
    features = jnp.zeros((1, 1, 2, num_features), jnp.float32)
    return _init(cfg)(
        key, initial_carry(cfg, 1), obs, jnp.zeros((1, 1), bool), features, jnp.ones((1, 1, 2), bool)
    )


@functools.lru_cache(maxsize=16)
def _init(cfg: ScorerConfig):
    # As ``policy._init``: one compiled init, dummy inputs as arguments (not folded constants), and
    # the same fast RBG initialiser key.
    net = CandidateScorer(cfg)
    return jax.jit(lambda key, *inputs: net.init(policy._init_key(key), *inputs)["params"])


def init_from_example(key: jax.Array, cfg: ScorerConfig, obs, reset, features, valid):
    """Parameters initialised on an example input (obs float32[T, B, 3, 64, 64], reset bool[T, B],
    features float32[T, B, K, F], valid bool[T, B, K]); usable inside a traced function."""
    carry = initial_carry(cfg, obs.shape[1])
    return CandidateScorer(cfg).init(policy._init_key(key), carry, obs, reset, features, valid)["params"]


def step(net: CandidateScorer, params, carry, obs, reset, features, valid):
    """One decision for a batch: obs float32[B, 3, 64, 64], reset bool[B], features float32[B, K, F],
    valid bool[B, K] -> ``(carry, Categorical[B, K], value float32[B])``."""
    carry, dist, value = net.apply(
        {"params": params}, carry, obs[None], reset[None], features[None], valid[None]
    )
    return carry, jax.tree.map(lambda a: a[0], dist), value[0]
