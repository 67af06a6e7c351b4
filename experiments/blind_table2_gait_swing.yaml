# blind_table2_gait with the fifth gait term on: swinging feet pulled towards a 6 cm apex
# (`swing_height`, MuJoCo Playground's feet_clearance), for the high, fast swing the four terms
# leave (docs/elegance.md). Pair with blind_table2_gait, same budget and seeds.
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
    foot_impact: -1.0
    swing_height: -5.0
  swing_time_target: 0.2
  impact_height: 0.03
  swing_height_target: 0.06
ppo:
  num_envs: 4096
  symmetry_augment: true
hyper:
  mirror_loss_coef: 1.0
