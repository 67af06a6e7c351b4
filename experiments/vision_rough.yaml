# The mirrored Table II grid with the tracking weights tripled, as the paper's vision policy.
# The depth camera, CNN encoder and GRU are the vision issue's (#9) and not built yet: until
# then this trains a blind actor (with the privileged critic) on that grid.
iterations: 1500
chunk_iterations: 25
checkpoint_every: 250
terrain:
  preset: vision_rough
env:
  reward_weights:
    tracking_lin_vel: 13.5
    tracking_ang_vel: 4.5
ppo:
  num_envs: 4096
