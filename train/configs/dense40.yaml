# TRIED, NOT SHIPPED: shipped.yaml with the dense reward. About 1,050 A2C updates in 51 min (2-core CPU,
# shared) gave no gain: the training reward (6) stayed at 0.78-0.79, the test agent at 0.80, and the
# Beta's entropy rose from -0.076 to -0.013 (towards uniform). The dense rewards are about 0.01 per
# decision, so the entropy bonus (0.01) outweighs the policy gradient; a smaller entropy_coef or a
# reward scale is the next thing to try. Kept as a record and a starting point.
# Otherwise as shipped.yaml: random cluttered 40 x 40 m worlds, i_max = 30, gamma 0.99, batched A2C.
# Trained at 0.2 m cells for speed (4x fewer cells than 0.1 m); the observation's regions are the
# default 1 m (observation.region_m: 5 cells here, exactly as 10 cells of 0.1 m), so the 3x64x64
# input has the same geometry at 0.1 m evaluation. lr 3e-4 instead of the paper's 1e-4: the paper
# trained for 35,700 episodes, this run fits in one hour on 2 CPU cores.
# frontier.link_m 0.8, min_cluster_length_m 0.6, max_frontier_length_m 409.6: the frontier blocks
# of the run as it was tried, when these were counts of cells (4-cell blocks, 3 cells, 512 blocks
# at 0.2 m); the metric defaults (0.4 m, 0.3 m, 204.8 m) would be 2-cell blocks here.
# reward: dense pays each decision its own term of objective (2) at once (the sum over an episode
# is the area-normalised objective) instead of eq. 6 only at the end: the same objective with
# immediate credit. horizon_factor 10 (D_h = 400 m) keeps a 30-decision episode (about 250-300 m)
# inside the horizon, so late gains are not paid negatively.
env:
  size_m: 40.0
  resolution_m: 0.2
  i_max: 30
  horizon_factor: 10.0
  sensor:
    decimation: 4
  frontier:
    link_m: 0.8
    min_cluster_length_m: 0.6
    max_frontier_length_m: 409.6
train:
  mode: a2c
  reward: dense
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
