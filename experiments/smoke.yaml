# Seconds on CPU: the whole pipeline at toy sizes (used by the tests).
iterations: 2
chunk_iterations: 1
checkpoint_every: 1
progress: false
terrain:
  preset: flat
  tile_size: 2.0
  platform_size: 1.0
  cell_size: 0.1
  border: 1.0
  num_levels: 1
ppo:
  num_envs: 4
  unroll_length: 4
  num_minibatches: 2
  num_epochs: 1
  actor_hidden_sizes: [32, 32]
  critic_hidden_sizes: [32, 32]
