# GENERATED from the metadata of scorer.msgpack (jaxplore.training.write_policy_sidecar): do not edit.
# A hand edit changes nothing the code loads and fails the test that regenerates this file;
# change the policy file instead, then: python -m train policy-sidecar PATH/TO/scorer.msgpack
# policy file written by: python -m train export-policy docs/results/imitation_scorer/policy_gap.msgpack --out jaxplore/policies/scorer.msgpack --run runs/imitate_cand/bc_gap
# from run: runs/imitate_cand/bc_gap (update 150)
format: jaxplore-checkpoint/2
kind: policy
update: 150
versions:
  jaxplore: 0.4.0
  jax: 0.10.2
  flax: 0.12.8
provenance:
  command: python -m train export-policy docs/results/imitation_scorer/policy_gap.msgpack --out jaxplore/policies/scorer.msgpack --run runs/imitate_cand/bc_gap
  run: runs/imitate_cand/bc_gap
  source: docs/results/imitation_scorer/policy_gap.msgpack
  source_update: 150
  source_versions:
    jaxplore: 0.3.0
    jax: 0.10.2
    flax: 0.12.8
  source_provenance:
    command: python train/imitate_scorer.py clone --labels runs/imitate_cand/labels --out runs/imitate_cand/bc_gap --target oracle --weighting gap --lr 3e-4 --select value --minutes 11
    cloned_from: /work/main/jaxplore/policies/scorer.msgpack
    labels: runs/imitate_cand/labels
    worlds: [20, 21, 22, 23, 24, 25, 26, 27, 28, 29, 30, 31, 32, 33, 34, 35, 36, 37, 38, 39, 40, 41, 42, 43, 44, 45, 46, 47, 48, 49, 50, 51, 52, 53, 54, 55, 56, 57, 58, 59, 60, 61, 62, 63, 64, 65, 66, 67, 68, 69, 70, 71, 72, 73, 74, 75, 76, 77, 78, 79, 80, 81, 82, 83, 84, 85, 86, 87, 88, 89, 90, 91, 92, 93, 94, 95, 96, 97, 98, 99, 100, 101, 102, 103, 104, 105, 106, 107, 108, 109, 110, 111, 112, 113, 114, 115, 116, 117, 118, 119, 120, 121, 122, 123, 124, 125, 126, 127, 128, 129, 130, 131, 132, 133, 134, 135, 136, 137, 138, 139, 140, 141, 142, 143, 144, 145, 146, 147, 148, 149, 150, 151, 152, 153, 154, 155, 156, 157, 158, 159, 160, 161]
migrations: []
env_factory: jaxplore.sim.env:ExplorationEnv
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
  updates: 150
  minutes: 115.0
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
  policy:
    embed_features: 64
    mlp_features: 128
    attention_layers: 2
    attention_heads: 4
    prior_w: 0.5
    prior_temperature: 0.05
    kind: scorer
