# The shipped policy (jaxplore/policies/default.msgpack, run folder jaxplore/policies/default_run/):
# random cluttered 40 x 40 m worlds at 0.2 m cells, i_max = 30 decisions per episode, the paper's
# reward (6), gamma 0.99, batched A2C with the group-relative (RLOO) advantage: 16 environments in
# 4 groups of 4, each group playing the same world from the same start, so a decision's advantage is
# its episode's return minus the mean of the other members' (the world's difficulty cancels), divided
# by the group's std. Today's simulator defaults: the robot-body rule, the 4-neighbourhood frontier
# rule, metric frontier lengths (0.4 m blocks) and 1 m observation regions.
# How it was made: `python -m train --config train/configs/group40.yaml --minutes 60 --eval-every 50
# --out runs/group40`, stopped with Ctrl-C after update 315 (52 min on the shared 2-core CPU, 52.6
# decisions/s), then `python -m train export-policy runs/group40 --out jaxplore/policies/default.msgpack`.
# This file is that run with its update count fixed, so
#   python -m train --config train/configs/shipped.yaml --out runs/shipped
# runs the same 315 updates from the same seed (A2C here is deterministic on one machine; another
# CPU may round differently). lr 3e-4 instead of the paper's 1e-4: the paper trained for 35,700
# episodes, this run for 5,040.
env:
  size_m: 40.0
  resolution_m: 0.2
  i_max: 30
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
  updates: 315
  gamma: 0.99
  lr: 3.0e-4
  optimizer: adam
  entropy_coef: 0.01
  value_coef: 0.5
  max_grad_norm: 0.5
  log_every: 1
  checkpoint_every: 25
  eval_every: 50
  n_eval_worlds: 4
