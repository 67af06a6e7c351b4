# The main job on a machine without a GPU: a few minutes of real training on CPU that
# exercises the whole pipeline (terrain, env, PPO, checkpoints, logs) at small sizes.
iterations: 60
chunk_iterations: 10
checkpoint_every: 30
evaluate: true
terrain:
  preset: flat_shaped
  tile_size: 4.0
  num_levels: 2
  border: 2.0
ppo:
  num_envs: 64
  unroll_length: 24
  num_minibatches: 4
  num_epochs: 5
  actor_hidden_sizes: [128, 64]
  critic_hidden_sizes: [128, 64]
