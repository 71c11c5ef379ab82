# GENERATED from the metadata of default.msgpack (jaxplore.training.write_policy_sidecar): do not edit.
# A hand edit changes nothing the code loads and fails the test that regenerates this file;
# change the policy file instead, then: python -m train policy-sidecar PATH/TO/default.msgpack
# policy file written by: python -m train export-policy runs/whole40 --out jaxplore/policies/default.msgpack
# from run: runs/whole40 (update 168)
format: jaxplore-checkpoint/2
kind: policy
update: 168
versions:
  jaxplore: 0.2.0
  jax: 0.10.2
  flax: 0.12.8
provenance:
  command: python -m train export-policy runs/whole40 --out jaxplore/policies/default.msgpack
  run: runs/whole40
  source: runs/whole40/policy.msgpack
  source_update: 168
  source_versions:
    jaxplore: 0.2.0
    jax: 0.10.2
    flax: 0.12.8
migrations: []
env_factory: jaxplore.env:ExplorationEnv
env:
  size_m: 40.0
  resolution_m: 0.2
  robot_radius_m: 0.18
  i_max: 160
  scan_spacing_m: 0.5
  max_scans_per_step: 64
  coverage_done: 0.99
  horizon_factor: 25.0
  visited_radius_m: 0.3
  sensor:
    fov_deg: 240.0
    n_beams: 682
    decimation: 4
    range_min_m: 0.02
    range_max_m: 5.6
    noise_std_m: 0.0
    dropout_prob: 0.0
    range_bias_m: 0.0
    range_scale: 1.0
    angle_offset_rad: 0.0
    mount_x_m: 0.0
    mount_y_m: 0.0
    step_fraction: 0.5
  world:
    room_min_m: 3.0
    wall_thickness_m: 0.2
    door_width_m: 1.2
    max_splits: 24
    clutter_density: 0.06
    box_min_m: 0.3
    box_max_m: 1.5
    rubble_radius_min_m: 0.15
    rubble_radius_max_m: 0.6
    rubble_fraction: 0.4
    start_clearance_m: 0.1
    corridor_width_m: 1.6
    corridor_prob: 0.3
    extra_door_prob: 0.3
    door_clearance_m: 0.8
    breach_prob: 0.25
    breach_min_m: 0.3
    breach_max_m: 1.0
    clutter_variation: 0.5
    split_candidates: 8
    start_tries: 4
  frontier:
    k_max: 32
    kmeans_iters: 10
    max_frontier_length_m: 204.8
    gain_radius_m: null
    min_cluster_length_m: 0.3
    link_m: 0.4
    kmeans_inits: 5
    neighbourhood: 4
  planning:
    cell_m: null
    inflation_m: null
    max_sweeps: 4096
  observation:
    size: 64
    region_m: 1.0
    w_open: 0.08
    w_occupied: 0.9
    w_unknown: 0.02
    value_free: 0.0
    value_unknown: 0.5
    value_occupied: 1.0
train:
  mode: a2c
  n_envs: 16
  n_steps: null
  reset_at: rollout
  reward: episode
  advantage: group
  group_size: 4
  gae_lambda: 0.95
  group_normalise: true
  updates: 100000
  minutes: 100
  gamma: 1.0
  lr: 0.0003
  optimizer: adam
  rmsprop_decay: 0.99
  eps: 1.0e-05
  max_grad_norm: 0.5
  value_coef: 0.5
  entropy_coef: 0.01
  n_threads: null
  seed: 0
  log_every: 1
  checkpoint_every: 5
  eval_every: 20
  n_eval_worlds: 4
  exact_resume: true
  network:
    conv_features: [16, 32, 32, 64]
    first_kernel: 5
    skip_features: 16
    dense_features: 128
    lstm_features: 128
