# The toy environment of the tests (tests/toy_env.py; run from the repository root): the nearest
# candidate is always best, so a learning policy's mean w must rise toward 1.
env_factory: tests.toy_env:make
env:
  i_max: 5
  k: 8
train:
  mode: a2c
  n_envs: 16
  updates: 200
  lr: 3.0e-3
  checkpoint_every: 50
  eval_every: 50
  n_eval_worlds: 4
  network:
    conv_features: [4, 4, 4, 4]
    skip_features: 4
    dense_features: 32
    lstm_features: 32
