"""The two policies training serves, behind one interface: the paper's w-policy and the scorer.

``TrainConfig.policy.kind`` picks the network (``network(cfg)``): ``policy.ActorCritic`` (a Beta
over w, the filter layer ``env.select`` then picks the candidate) or ``scorer.CandidateScorer`` (a
Categorical over the candidate slots, the sampled slot is the action). ``agent_for(net)`` wraps a
network in what the rollout, the loss and the test agent call, so each algorithm (A2C, A3C,
data-parallel A2C) has one code path for both:

- ``initial_carry(n)``: the zero LSTM state of ``n`` environments.
- ``init_from_example(key, env, env_state, reset)``: parameters, built on the first environment of
  a batched state and its bool[B] ``reset`` (a real input: XLA would constant-fold a dummy one).
- ``act(env, params, carry, env_state, reset, key)``: one decision of a batch, an ``Action``.
- ``value(env, params, carry, env_state, reset)``: V(s) float32[B] (the n-step bootstrap).
- ``replay(params, carry0, traj)``: ``(dist, values)`` of the network re-run over a rollout, what
  the loss differentiates; ``dist.log_prob(traj.action)`` is the policy term's log pi.

The w-policy's methods are exactly the computations training ran before the scorer existed
(``policy.act``, ``policy.step``, ``net.apply``), so its training is unchanged bit for bit. The
scorer also needs the candidates' features (``scorer.env_features``: the environment's
``candidate_features`` method, or the simulator state's ``scorer.state_features``); the rollout
stores them in the ``Trajectory`` so that the loss re-runs the network on the same input.
"""

from __future__ import annotations

from typing import Any

import jax
from flax import struct

from jaxplore import policy, scorer
from jaxplore.training.config import TrainConfig


def network(cfg: TrainConfig):
    """The flax module ``cfg`` trains: ``ActorCritic(cfg.network)`` or ``CandidateScorer(cfg.scorer)``."""
    if cfg.policy.kind == "scorer":
        return scorer.CandidateScorer(cfg.scorer)
    return policy.ActorCritic(cfg.network)


@struct.dataclass
class Action:
    """One decision of a batch of B environments (what the rollout records)."""

    carry: Any  # the LSTM state after the decision, (c, h) float32[B, lstm_features] each
    action: jax.Array  # float32[B] w (weight), or int32[B] the chosen slot (scorer)
    index: jax.Array  # int32[B]: the candidate slot the environment is sent to
    log_prob: jax.Array  # float32[B]: log pi(action)
    value: jax.Array  # float32[B]: V(s)
    obs: jax.Array  # float32[B, 3, 64, 64]: the observation acted on
    features: Any = None  # float32[B, K, F] the scorer's candidate features; None for the w-policy


class WeightAgent:
    """The paper's w-policy: ``net`` is an ``ActorCritic`` (or ``distributed.PerEnvNet``)."""

    kind = "weight"

    def __init__(self, net):
        self.net = net

    def initial_carry(self, n: int):
        return policy.initial_carry(self.net.cfg, n)

    def init_from_example(self, key, env, env_state, reset):
        obs = jax.vmap(env.observe)(_first(env_state))[None]
        return policy.init_from_example(key, self.net.cfg, obs, reset[None, :1])

    def act(self, env, params, carry, env_state, reset, key) -> Action:
        carry, w, index, log_prob, value, obs = policy.act(
            self.net, env, params, carry, env_state, reset, key
        )
        return Action(carry=carry, action=w, index=index, log_prob=log_prob, value=value, obs=obs)

    def value(self, env, params, carry, env_state, reset) -> jax.Array:
        obs = jax.vmap(env.observe)(env_state)
        return policy.step(self.net, params, carry, obs, reset)[2]

    def replay(self, params, carry0, traj):
        _, dist, values = self.net.apply({"params": params}, carry0, traj.obs, traj.reset)
        return dist, values


class ScorerAgent:
    """The candidate scorer: ``net`` is a ``scorer.CandidateScorer``; the action is the slot."""

    kind = "scorer"

    def __init__(self, net: scorer.CandidateScorer):
        self.net = net

    def initial_carry(self, n: int):
        return scorer.initial_carry(self.net.cfg, n)

    def init_from_example(self, key, env, env_state, reset):
        obs, features = (x[None] for x in self._inputs(env, _first(env_state)))
        valid = scorer.features_valid(features)
        return scorer.init_from_example(key, self.net.cfg, obs, reset[None, :1], features, valid)

    def _inputs(self, env, env_state):
        obs = jax.vmap(env.observe)(env_state)
        features = jax.vmap(lambda s: scorer.env_features(env, s))(env_state)
        return obs, features

    def act(self, env, params, carry, env_state, reset, key) -> Action:
        obs, features = self._inputs(env, env_state)
        valid = scorer.features_valid(features)
        carry, dist, value = scorer.step(self.net, params, carry, obs, reset, features, valid)
        index = dist.mode() if key is None else dist.sample(key)
        return Action(
            carry=carry, action=index, index=index, log_prob=dist.log_prob(index), value=value, obs=obs,
            features=features,
        )  # fmt: skip

    def value(self, env, params, carry, env_state, reset) -> jax.Array:
        obs, features = self._inputs(env, env_state)
        valid = scorer.features_valid(features)
        return scorer.step(self.net, params, carry, obs, reset, features, valid)[2]

    def replay(self, params, carry0, traj):
        valid = scorer.features_valid(traj.features)
        _, dist, values = self.net.apply(
            {"params": params}, carry0, traj.obs, traj.reset, traj.features, valid
        )
        return dist, values


def agent_for(net) -> WeightAgent | ScorerAgent:
    """The agent of a network: ``ScorerAgent`` for a ``CandidateScorer``, else ``WeightAgent``."""
    return ScorerAgent(net) if isinstance(net, scorer.CandidateScorer) else WeightAgent(net)


def _first(env_state):
    """The first environment of a batched state, still batched (leading axis 1)."""
    return jax.tree.map(lambda x: x[:1], env_state)
