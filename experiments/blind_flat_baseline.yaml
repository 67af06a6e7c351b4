# Flat ground, Table I rewards, no terrain shaping: the paper's pronking baseline.
iterations: 1500
chunk_iterations: 25
checkpoint_every: 250
terrain:
  preset: flat
ppo:
  num_envs: 4096
