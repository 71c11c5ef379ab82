# Batched synchronous A2C on the paper's 40 x 40 m worlds: the same losses, reward and gamma as the
# paper, many environments per update instead of asynchronous threads. Cap the run with --minutes.
env:
  size_m: 40.0
  resolution_m: 0.1
  i_max: 30
  sensor:
    decimation: 4
train:
  mode: a2c
  n_envs: 32
  n_steps: null          # = i_max: one update per 32 episodes
  updates: 2000
  gamma: 0.99
  lr: 1.0e-4
  entropy_coef: 0.01
  max_grad_norm: 0.5
  checkpoint_every: 20
  eval_every: 20
  n_eval_worlds: 8
