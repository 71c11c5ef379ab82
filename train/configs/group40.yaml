# The group-relative (RLOO) advantage on 30-decision episodes (random cluttered 40 x 40 m worlds at
# 0.2 m, i_max = 30, gamma 0.99, batched A2C). Run on jaxplore 0.2.0 for 315 updates, it made the
# shipped policy of that version: its w drifted to 0.87 and it ranked third (0.661 vs Hybrid
# 0.50/0.50 0.701 on the 50 comparison worlds), because on a 30-decision task with D_h = 200 m the
# nearest frontier is the best rule (eval/baseline_level.py). whole40.yaml trains on the
# evaluation's task instead and made the policy shipped now.
# advantage: group, group_size 4, n_envs 16: 4 worlds per update, each played by 4 environments
# from the same start; a decision's advantage is its return minus the mean return of the other
# 3 members at the same step, so the members' episodes differ only by the sampled w's and the
# world's difficulty cancels. n_steps null (= i_max) and reset_at rollout (required): each rollout
# is one whole episode per environment, the members in step. 4 members per world rather than 8
# keeps 4 distinct worlds per update at the cost of 16 episodes (about 2x shipped.yaml's 8 per
# update); the critic is still trained (value loss logged) and is the baseline of a member that
# runs on alone after the others' episodes ended.
# reward: episode (the paper's eq. 6), so only the advantage differs from shipped.yaml. Then every
# decision of an episode gets the episode's within-group comparison (an outcome reward, as GRPO);
# the dense reward would give each decision its return-to-go instead (less noise from the
# episode's other decisions), but divided by the per-step group std it would weigh the last,
# nearly worthless decisions as much as the first. The dense variant is the next thing to try.
# Measured (32 episodes on 8 worlds, 4 per world, the shipped policy sampling w, the code of
# commit 7f7fd44, before the current simulator changes): eq. 6 = 0.584, within-world std 0.046,
# std of the 8 world means 0.032 (of which the within-world noise alone explains 0.023). So the
# world's share of the variance is the smaller part there; the sampled w's of 30 decisions make
# most of it, and the group baseline removes the world's part without a critic having to learn it.
# group_normalise: true: raw within-world differences (about 0.05) are then divided by the group's
# std, so the advantages are z-scores (at most 2.3 in size with 4 members) whatever the reward's
# scale, and entropy_coef 0.01 stays a mild regulariser (a bonus of the same order as the policy
# term is what stalled dense40.yaml). Members that chose the same frontiers throughout have equal
# returns and get 0.
# env: today's defaults (the 4-neighbourhood frontier rule, the metric frontier lengths, 1 m
# observation regions), not shipped.yaml's pins to how the shipped policy was trained. To compare
# with the critic baseline on the very same environment, run this file with
# --set train.advantage=critic --set train.group_size=1 (and n_envs 16 or 8).
# lr 3e-4 and the rest as shipped.yaml. Revisit once the simulator changes land.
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
