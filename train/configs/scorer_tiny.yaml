# tiny.yaml for the candidate scorer (policy.kind = scorer, jaxplore/scorer.py): a seconds-long smoke
# run of the scorer's pipeline on 10 x 10 m worlds at 0.2 m, 5 decisions per episode, a narrow trunk
# and a one-block attention over the 8 candidate slots, a handful of A2C updates.
env:
  size_m: 10.0
  resolution_m: 0.2
  i_max: 5
  sensor:
    decimation: 8
  frontier:
    k_max: 8
train:
  mode: a2c
  n_envs: 4
  updates: 4
  lr: 1.0e-3
  checkpoint_every: 2
  eval_every: 2
  n_eval_worlds: 2
  network:
    conv_features: [8, 8, 8, 8]
    skip_features: 4
    dense_features: 32
    lstm_features: 32
  policy:
    kind: scorer
    embed_features: 16
    mlp_features: 32
    attention_layers: 1
    attention_heads: 2
