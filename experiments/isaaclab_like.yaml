# The baseline the paper compares against: a legged_gym/IsaacLab-style terrain grid
# (slopes, rough slopes, stairs up and down, obstacles; not mirrored), same rewards.
iterations: 1500
chunk_iterations: 25
checkpoint_every: 250
terrain:
  preset: isaaclab_like
ppo:
  num_envs: 4096
