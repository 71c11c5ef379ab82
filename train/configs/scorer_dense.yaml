# A lever for the candidate scorer (issue 15): per-decision credit. train/configs/scorer40.yaml (the
# shipped scorer) pays reward (6) at the episode's end and compares whole episodes of a group; here
# each decision is paid its own term of objective (2) (reward: dense) and its advantage is the GAE
# over a learned critic (lambda 0.95), so a choice is credited with what it revealed soon after it.
# Worlds are not shared (group_size 1: 16 distinct worlds per update). All else as scorer40.yaml:
# the same worlds, prior (Hybrid 0.50/0.50 at temperature 0.05), optimiser and seed.
# Train: python -m train --config train/configs/scorer_dense.yaml --out runs/scorer_dense
env:
  size_m: 40.0
  resolution_m: 0.2
  i_max: 160
  horizon_factor: 25.0
  sensor:
    decimation: 4
train:
  mode: a2c
  reward: dense
  advantage: gae
  gae_lambda: 0.95
  group_size: 1
  n_envs: 16
  n_steps: null
  reset_at: rollout
  updates: 100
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
