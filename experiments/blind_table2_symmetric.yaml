# blind_table2 with left/right symmetry augmentation (Mittal et al., ICRA 2024): every PPO
# minibatch is doubled with its mirror image, the normalizer sees the mirrored rollout, and a
# mirror loss pulls the actor's mean action towards its mirror image's.
# Pair with blind_table2, same budget and seeds.
iterations: 1500
chunk_iterations: 25
checkpoint_every: 250
terrain:
  preset: table2
env:
  commands:
    heading_command: true
ppo:
  num_envs: 4096
  symmetry_augment: true
hyper:
  mirror_loss_coef: 1.0
