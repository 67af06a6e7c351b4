# blind_table2_gait_swing with an actor that sees the ground: the same Table II grid, gait
# terms, swing term and symmetry augmentation, but the MLP actor reads the privileged prefix
# of the critic's observation, the clean proprioception and the 187-point height scan (235,
# ppo.actor_input=privileged_scan) instead of the noisy 48-d proprioception. It trains at blind
# throughput (no camera) and is the teacher for vision_distill:
# `experiment=vision_distill distill.teacher=RUN/policy.npz`. Pair with
# blind_table2_gait_swing (its scan-less twin), same budget and seeds. `init_from=` a blind
# policy file starts it walking as that policy, its scan weights at zero (docs/vision.md).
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
  actor_input: privileged_scan
  symmetry_augment: true
hyper:
  mirror_loss_coef: 1.0
