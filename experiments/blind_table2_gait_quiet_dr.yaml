# blind_table2_gait_quiet with blind_rough_dr's randomization of what differs between Go1 units
# and models (joint damping and friction loss, armature, contact softness, torque limits,
# actuation latency) and the privileged critic. Pair with blind_table2_gait_quiet: does the gait
# survive the randomization, and does the policy gain robustness (docs/robustness.md)?
iterations: 1500
chunk_iterations: 25
checkpoint_every: 250
terrain:
  preset: table2
env:
  commands:
    heading_command: true
  privileged_extras: true
  randomization:
    damping: true
    frictionloss: true
    armature: true
    contact_softness: true
    torque_limit: true
    latency: true
  reward_weights:
    trot_contact: 1.5
    airborne: -2.0
    short_swing: -10.0
    foot_impact: -4.0
    swing_height: -5.0
    joint_power: -5.0e-4
    orientation: -5.0
    lin_vel_z: -2.0
  swing_time_target: 0.2
  impact_height: 0.03
  swing_height_target: 0.06
ppo:
  num_envs: 4096
  symmetry_augment: true
hyper:
  mirror_loss_coef: 1.0
