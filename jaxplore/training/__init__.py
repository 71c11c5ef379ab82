"""Training the actor-critic: synchronous batched A2C and asynchronous A3C (paper section III-D).

Two policies, one training code: the paper's w-policy (default) and the candidate scorer
(``TrainConfig.policy.kind = "scorer"``, ``jaxplore.scorer``); data-parallel A2C is w-policy only.

- ``config``: ``TrainConfig`` (``PolicyConfig``) and the split of world seeds (training ``[0, 10**6)``).
- ``agents``: the two policies behind one interface (act, bootstrap value, loss replay, init).
- ``losses``: n-step returns, advantage (eq. 5), policy / value / entropy losses (eqs. 3-4).
- ``trajectories``: auto-resetting batched environments driven by the network (``lax.scan``).
- ``learner``: optimiser, rollout-and-gradient step, test agent (shared by both modes).
- ``a2c``: ``make_train(env, cfg) -> train(key)`` (jitted whole) and ``make_update``.
- ``a3c``: actor-learner threads on shared parameters, plus the test agent thread.
- ``checkpoint``: atomic, self-describing checkpoints and policy files; strict ``load_policy``.
- ``policy_files``: ``export_policy``, ``migrate_policy`` and the generated YAML sidecar
  (``write_policy_sidecar``).
- ``logger``: CSV / TensorBoard logs and the curves PNG.
- ``run``: ``run_training``, the loop the CLI (``python -m train``) drives.
- ``distributed``: data-parallel A2C over devices and hosts (``DataParallel``, ``initialize``).
"""

from jaxplore.training.checkpoint import load_checkpoint, load_policy, save_checkpoint
from jaxplore.training.config import EVAL_SEED_START, TRAIN_SEEDS, PolicyConfig, TrainConfig, world_key
from jaxplore.training.distributed import DataParallel
from jaxplore.training.learner import NonFiniteError
from jaxplore.training.policy_files import export_policy, migrate_policy, write_policy_sidecar
from jaxplore.training.run import load_run_config, make_env, run_training

__all__ = [
    "DataParallel",
    "EVAL_SEED_START",
    "NonFiniteError",
    "PolicyConfig",
    "TRAIN_SEEDS",
    "TrainConfig",
    "export_policy",
    "load_checkpoint",
    "load_policy",
    "load_run_config",
    "make_env",
    "migrate_policy",
    "run_training",
    "save_checkpoint",
    "world_key",
    "write_policy_sidecar",
]
