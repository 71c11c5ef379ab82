"""Tiny policy files for the tests of the learned techniques (command line, robot-side Explorer).

``write_scorer_file`` saves a freshly initialised candidate scorer (``policy.kind = "scorer"``) with
small sizes as a strict policy file, as ``python -m train`` would ship one: nothing is trained, so
a test of it checks plumbing and the scorer's own arithmetic, never exploration quality.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax

from jaxplore import scorer
from jaxplore.policy import NetworkConfig
from jaxplore.training.checkpoint import save_policy
from jaxplore.training.config import PolicyConfig, TrainConfig, config_to_dict
from tiny_configs import TINY

SCORER_TRAIN = TrainConfig(
    network=NetworkConfig(conv_features=(4, 4, 4, 4), skip_features=4, dense_features=16, lstm_features=16),
    policy=PolicyConfig(
        kind="scorer", embed_features=16, mlp_features=32, attention_layers=1, attention_heads=2
    ),
)


def write_scorer_file(
    path, env_cfg=TINY, seed: int = 1, actor_scale: float = 1.0, prior_w: float | None = None
) -> Path:
    """A scorer policy file at ``path`` for ``env_cfg``, with ``scorer.init_params(PRNGKey(seed))``.

    ``actor_scale`` multiplies the actor's kernel: a fresh actor starts near 0 (a near-uniform
    choice), so a scaled one lets a test see the logits move with the inputs and the LSTM memory.
    ``prior_w``: the file's scorer adds Hybrid ``prior_w``'s preference to those logits (the actor
    is still the no-prior initialisation, so the learned part is not zero).
    """
    params = scorer.init_params(jax.random.PRNGKey(seed), SCORER_TRAIN.scorer)
    actor = {**params["actor"], "kernel": params["actor"]["kernel"] * actor_scale}
    train = SCORER_TRAIN.replace(policy=dataclasses.replace(SCORER_TRAIN.policy, prior_w=prior_w))
    return save_policy(Path(path), {**params, "actor": actor}, train, config_to_dict(env_cfg))
