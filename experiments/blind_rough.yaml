# The blind policy on extremely rough ground: random spikes of 4-20 cm, in a curriculum.
iterations: 1500
chunk_iterations: 25
checkpoint_every: 250
terrain:
  preset: blind_rough
env:
  commands:
    heading_command: true   # straight paths for the distance curriculum (legged_gym)
ppo:
  num_envs: 4096
