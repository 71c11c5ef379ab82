# The shipped policy (jaxplore/policies/default.msgpack, run folder jaxplore/policies/default_run/):
# whole explorations of random cluttered 40 x 40 m worlds at 0.2 m cells (i_max = 160 decisions, the
# episode ends at 99 % coverage or when no reachable frontier is left), the paper's reward (6) at the
# end with D_h = 25 x 40 m = 1000 m, gamma 1, batched A2C with the group-relative (RLOO) advantage:
# 16 environments in 4 groups of 4, each group playing one world from one start, a decision's
# advantage its episode's return minus the other members' mean, divided by the group's std. Why
# these choices: train/configs/whole40.yaml. Today's simulator (the robot-body rule, metric lengths).
# How it was made: `python -m train --config train/configs/whole40.yaml --out runs/whole40
# --no-progress` in the background, stopped by its 100-minute budget after update 168 (2,688
# episodes, 72.7 decisions/s on the 2-core CPU shared with other engineers' tests, load 4 to 9),
# then `python -m train export-policy runs/whole40 --out jaxplore/policies/default.msgpack`.
# This file is that run with its update count fixed, so
#   python -m train --config train/configs/shipped.yaml --out runs/shipped
# runs the same 168 updates from the same seed (A2C here is deterministic on one machine; another
# CPU may round differently).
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
  updates: 168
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
