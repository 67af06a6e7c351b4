# Flat ground with sparse, intermittent obstacles (rails, bumps) that trip pronking.
iterations: 1500
chunk_iterations: 25
checkpoint_every: 250
terrain:
  preset: flat_shaped
ppo:
  num_envs: 4096
