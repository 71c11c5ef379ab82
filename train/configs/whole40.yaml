# Whole explorations: the training task is the evaluation's task. The comparison study scores a
# technique by objective (2) over its whole exploration (to 99 % coverage or no frontier left), which
# ranks techniques by the area above their coverage-vs-distance curve; group40.yaml's 30-decision
# episodes instead score how quickly a robot reaches whatever it has found after 30 decisions, a task
# on which the nearest frontier wins (eval/baseline_level.py: cost 0.705 is the best rule there), and
# its policy's w drifted to 0.87.
# i_max 160: the 50-world study's explorations take 67 to 175 decisions (learned at most 149, the
# hybrids at most 143); an episode cut at 160 still ends with eq. 6 on what it found.
# horizon_factor 25 (D_h = 1000 m, longer than nearly every exploration): eq. (6) over a whole
# exploration is 1 - A / D_h with A the area above the robot's own coverage curve (metres), so D_h
# only rescales it; with the group-normalised advantage the scale cancels, and 1000 m keeps the
# logged eq. 6 in (0, 1) like the Fig. 6 value.
# gamma 1: an outcome reward (eq. 6 at the episode's end) discounted over 100+ decisions would pay
# a short episode's first decision more than a long one's (0.99^125 = 0.28), a bias towards fewer
# decisions rather than a better curve; the group baseline, not discounting, controls the variance.
# advantage group (RLOO, 4 members per world from the same start, normalised), 16 environments:
# 4 worlds per update, each member's every decision gets its episode's within-world z-score.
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
  updates: 100000
  minutes: 100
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
