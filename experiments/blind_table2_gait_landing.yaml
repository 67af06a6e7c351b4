# blind_table2_gait_swing with the sixth gait term on: a foot's descent held to a time to contact
# of at least 40 ms (`landing_speed`), so that it slows down as it nears the ground instead of
# striking it (the scorecard's touchdown speed). Weight: a third of what broke the trot in a
# small CPU continuation (docs/elegance.md). Pair with blind_table2_gait_swing, same budget.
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
    landing_speed: -3.0
  swing_time_target: 0.2
  impact_height: 0.03
  swing_height_target: 0.06
  landing_time: 0.04
ppo:
  num_envs: 4096
  symmetry_augment: true
hyper:
  mirror_loss_coef: 1.0
