# The baseline the paper compares against: a legged_gym/IsaacLab-style terrain grid
# (slopes, rough slopes, stairs up and down, obstacles; not mirrored), same rewards.
iterations: 1500
chunk_iterations: 25
checkpoint_every: 250
terrain:
  preset: isaaclab_like
env:
  commands:
    heading_command: true   # as legged_gym/IsaacLab's rough-terrain task; straight paths
ppo:
  num_envs: 4096
