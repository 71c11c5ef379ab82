# The paper's training setting (Niroui et al., RA-L 2019, section III-D):
# random cluttered 40 x 40 m worlds, i_max = 30 decisions per episode, A3C with 10 actor-learner
# threads, one environment each, gamma 0.99, learning rate 1e-4; one update per episode
# (n_steps = i_max). 35,700 updates = the paper's ~3,570 episodes per training agent x 10 agents.
# The 171-beam decimated Hokuyo URG-04LX is used for speed (EnvConfig.paper()).
env:
  size_m: 40.0
  resolution_m: 0.1
  i_max: 30
  sensor:
    decimation: 4
train:
  mode: a3c
  n_threads: 10
  n_envs: 1
  n_steps: null          # = i_max
  updates: 35700
  gamma: 0.99
  lr: 1.0e-4
  optimizer: adam
  entropy_coef: 0.01
  value_coef: 0.5
  max_grad_norm: 0.5
  checkpoint_every: 200
  eval_every: 200
  n_eval_worlds: 8
