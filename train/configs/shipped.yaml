# The shipped policy (jaxplore/policies/default.msgpack): random cluttered 40 x 40 m worlds,
# i_max = 30 decisions per episode, the paper's reward (6), gamma 0.99, batched A2C.
# Trained at 0.2 m cells for speed (4x fewer cells than 0.1 m); the observation's regions are the
# default 1 m (observation.region_m: 5 cells here, exactly as 10 cells of 0.1 m), so the 3x64x64
# input has the same geometry at 0.1 m evaluation. lr 3e-4 instead of the paper's 1e-4: the paper
# trained for 35,700 episodes, this run fits in one hour on 2 CPU cores.
# frontier.link_m 0.8, min_cluster_length_m 0.6, max_frontier_length_m 409.6: the policy was
# trained when these were counts of cells (4-cell blocks, 3-cell noise threshold, 512 blocks at
# 0.2 m); the metric defaults (0.4 m, 0.3 m, 204.8 m) would be 2-cell blocks here.
# frontier.neighbourhood 8: the policy was trained with the paper's 3 x 3 frontier rule, before the
# 4-neighbourhood became the default; this keeps the run reproducible. (At 0.2 m cells the later
# obstacle stop changes nothing: the inflation disc is the robot's own cell.) It is evaluated with
# the default 4 rule.
env:
  size_m: 40.0
  resolution_m: 0.2
  i_max: 30
  sensor:
    decimation: 4
  frontier:
    neighbourhood: 8
    link_m: 0.8
    min_cluster_length_m: 0.6
    max_frontier_length_m: 409.6
train:
  mode: a2c
  n_envs: 8
  n_steps: null
  updates: 100000
  minutes: 55
  gamma: 0.99
  lr: 3.0e-4
  optimizer: adam
  entropy_coef: 0.01
  value_coef: 0.5
  max_grad_norm: 0.5
  log_every: 1
  checkpoint_every: 25
  eval_every: 100
  n_eval_worlds: 4
