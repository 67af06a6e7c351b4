# blind_table2_gait_swing with the scorecard's quiet-gait figures asked for more firmly: softer
# landings (`foot_impact` x4), mechanical power (x25, for the cost of transport), a level base
# (`orientation` x5, roll) and less bounce (`lin_vel_z` x4, base height std).
# Pair with blind_table2_gait_swing, same budget and seeds.
iterations: 1500
chunk_iterations: 25
checkpoint_every: 250
terrain:
  preset: table2
env:
  commands:
    heading_command: true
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
