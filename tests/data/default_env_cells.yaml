# The env: section of jaxplore/policies/default.yaml as it was written before the metric lengths
# (commit 472f1da^): frontier and observation sizes as counts of its 0.2 m cells. tests/test_config.py
# upgrades it with jaxplore.config.upgrade_env_dict and checks it against today's default.yaml.
env:
  size_m: 40.0
  resolution_m: 0.2
  robot_radius_m: 0.18
  i_max: 30
  scan_spacing_m: 0.5
  max_scans_per_step: 64
  coverage_done: 0.99
  horizon_factor: 5.0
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
    max_frontier_points: 2048
    gain_radius_m: null
    min_cluster_cells: 3
    link_cells: 4
    kmeans_inits: 5
    neighbourhood: 8  # trained before the 4-neighbourhood default (see train/configs/shipped.yaml)
  planning:
    cell_m: null
    inflation_m: null
    max_sweeps: 4096
  observation:
    size: 64
    region_cells: 5
    w_open: 0.08
    w_occupied: 0.9
    w_unknown: 0.02
    value_free: 0.0
    value_unknown: 0.5
    value_occupied: 1.0
