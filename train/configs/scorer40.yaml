# The candidate scorer (jaxplore/scorer.py, issue 15) trained exactly as the shipped w-policy was
# (train/configs/shipped.yaml: the same 40 x 40 m worlds at 0.2 m, i_max 160, the paper's reward (6)
# with D_h = 1000 m, gamma 1, batched A2C with the group-relative advantage over 4 groups of 4, the
# same seed and optimiser), only the policy and the budget differ: policy.kind = scorer, whose trunk and
# LSTM are train.network (the defaults, as the shipped policy's), then a 2-layer self-attention over
# the candidate slots at the default sizes, with Hybrid 0.50/0.50's filter-layer cost as a prior on the
# logits (temperature 0.05: a fresh scorer's mode is that rule's candidate; from a uniform start 39
# updates learned nothing visible). This run is the shipped scorer's first stage (run folder
# jaxplore/policies/scorer_run/, its policy file scorer_run/policy.msgpack): 150 updates (2,400
# episodes), 83 min on the shared 2-core CPU (planned for 240, stopped at the checkpoint of update 150
# to leave time for the studies; --resume --updates N continues it from runs/scorer40). The shipped
# file, jaxplore/policies/scorer.msgpack, is its clone of the candidate oracle (stage 2, scorer_run/clone/;
# the commands: docs/training.md#the-candidate-scorer); it keeps this run's configs.
# Train: python -m train --config train/configs/scorer40.yaml --out runs/scorer40
env:
  size_m: 40.0
  resolution_m: 0.2
  i_max: 160
  horizon_factor: 25.0
  sensor:
    decimation: 4
train:
  mode: a2c
  reward: episode
  advantage: group
  group_size: 4
  group_normalise: true
  n_envs: 16
  n_steps: null
  reset_at: rollout
  updates: 150
  gamma: 1.0
  lr: 3.0e-4
  optimizer: adam
  entropy_coef: 0.01
  value_coef: 0.5
  max_grad_norm: 0.5
  log_every: 1
  checkpoint_every: 5
  eval_every: 20
  n_eval_worlds: 4
  policy:
    kind: scorer
    prior_w: 0.5
    prior_temperature: 0.05
