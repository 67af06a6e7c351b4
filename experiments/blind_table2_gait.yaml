# blind_table2_symmetric with the four gait terms beyond Table I on (go1/rewards.py): the trot's
# contact pattern rewarded, flight, swings under 0.2 s and hard landings penalised. The
# scorecard's figures asked for by name, where the paper's minimal shaping leaves a shuffle.
# Pair with blind_table2_symmetric, same budget and seeds.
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
  swing_time_target: 0.2
  impact_height: 0.03
ppo:
  num_envs: 4096
  symmetry_augment: true
hyper:
  mirror_loss_coef: 1.0
