experiment: blind_table2_gait_swing
seed: 0
num_seeds: 3
num_devices: 0
iterations: 100000
chunk_iterations: 10
checkpoint_every: 100
export_every: 0
time_limit_min: 21.0
out_dir: runs/blind_table2_gait_swing
resume: ''
init_from: catwalk_jax/policies/blind_table2_gait.npz
progress: false
tensorboard: true
evaluate: false
eval_episodes: 4
eval_seconds: 10.0
eval_shipped: true
elegance_every: 0
elegance_episodes: 1
elegance_seconds: 6.0
elegance_min_tracking: 0.9
env:
  control_dt: 0.02
  physics_dt: null
  episode_length_s: 20.0
  action_scale: 0.25
  action_clip: 10.0
  kp: 30.0
  kd: 0.5
  commands:
    lin_vel_x:
    - -1.0
    - 1.0
    lin_vel_y:
    - -1.0
    - 1.0
    yaw_rate:
    - -1.0
    - 1.0
    resample_s: 10.0
    standing_share: 0.1
    min_lin_vel: 0.2
    heading_command: true
    heading_stiffness: 0.5
  noise:
    level: 1.0
    lin_vel: 0.1
    ang_vel: 0.2
    gravity: 0.05
    joint_pos: 0.01
    joint_vel: 1.5
  reward_weights:
    tracking_lin_vel: 4.5
    tracking_ang_vel: 1.5
    lin_vel_z: -0.5
    ang_vel_xy: -0.05
    orientation: -1.0
    joint_acc: -2.5e-07
    joint_power: -2.0e-05
    collision: -10.0
    action_rate: -0.01
    smoothness: -0.01
    base_height: -1.0
    trot_contact: 1.5
    airborne: -2.0
    short_swing: -10.0
    foot_impact: -1.0
    swing_height: -5.0
  tracking_sigma: 0.25
  base_height_target: 0.31
  swing_time_target: 0.2
  impact_height: 0.03
  swing_height_target: 0.06
  randomization:
    friction: true
    friction_range:
    - 0.5
    - 1.25
    added_mass: true
    added_mass_range:
    - -1.0
    - 2.0
    com_offset: true
    com_offset_range: 0.02
    motor_strength_range:
    - 0.9
    - 1.1
    kp_scale_range:
    - 0.9
    - 1.1
    kd_scale_range:
    - 0.9
    - 1.1
    push_interval_s:
    - 10.0
    - 15.0
    push_vel_xy: 1.0
    damping: false
    damping_range:
    - 0.0
    - 1.2
    frictionloss: false
    frictionloss_range:
    - 0.0
    - 0.4
    armature: false
    armature_scale_range:
    - 0.5
    - 2.0
    contact_softness: false
    contact_timeconst_range:
    - 0.01
    - 0.04
    torque_limit: false
    torque_limit_scale_range:
    - 0.8
    - 1.1
    latency: false
    latency_probs:
    - 0.25
    - 0.5
    - 0.25
  spawn_xy: 0.6
  spawn_yaw: 3.141592653589793
  spawn_clearance: 0.02
  init_base_vel: 0.0
  curriculum: true
  max_init_level: 5
  scan_clip:
  - -1.0
  - 1.0
  obs_clip: 100.0
  privileged_extras: false
  terminate_on_thigh_contact: true
  tilt_gravity_z: -0.5
  max_qvel: 100.0
  foot_contact_tol: 0.005
  collision_tol: 0.0
  bounds_margin: 1.0
  autoreset_forward: false
  unroll_substeps: false
  depth: null
terrain:
  preset: table2
  columns: null
  mirrored: null
  num_cols: null
  num_levels: null
  difficulty_range: null
  tile_size: null
  cell_size: null
  border: null
  platform_size: null
  straight_features: null
  slope: null
  step_height: null
  step_width: null
  rail_height: null
  rail_width: null
  rail_spacing: null
  rough_noise: null
  rough_spacing: null
  rough_slope_noise: null
  spike_height: null
  spike_spacing: null
  spike_density: null
  wave_amplitude: null
  wavelength: null
  shaped_height: null
  shaped_density: null
  shaped_length: null
  shaped_bump_radius: null
  obstacle_height: null
  obstacle_size: null
  obstacle_density: null
ppo:
  num_envs: 2048
  unroll_length: 24
  num_minibatches: 4
  num_epochs: 5
  actor_hidden_sizes:
  - 512
  - 256
  - 128
  critic_hidden_sizes:
  - 512
  - 256
  - 128
  activation: elu
  init_std: 0.3
  std_mode: log
  lr_schedule: adaptive
  normalize_policy_obs: true
  normalize_critic_obs: true
  normalizer_until: null
  normalizer_eps: 0.01
  normalize_advantage: true
  advantage_per_minibatch: false
  clip_value_loss: true
  shuffle_minibatches: true
  critic_warmup_iterations: 50
  vision: null
  symmetry_augment: true
hyper:
  learning_rate: 0.001
  clip_eps: 0.2
  entropy_coef: 0.01
  value_coef: 1.0
  gamma: 0.99
  gae_lambda: 0.95
  desired_kl: 0.01
  max_grad_norm: 1.0
  min_lr: 1.0e-05
  max_lr: 0.01
  estimator_coef: 0.0
  mirror_loss_coef: 1.0
