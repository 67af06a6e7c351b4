# The paper's vision policy: front depth camera (0.3-3 m) -> CNN -> 32-d latent, with the 48-d
# proprioception through a GRU (recurrent PPO on whole env sequences) and an estimator of the
# base velocity and the 187-point elevation map, on the mirrored Table II grid (rails, rough,
# slopes on both sides of the stairs) with the two tracking weights tripled.
# Exported like the blind policies (policy.npz: CNN + GRU + head, numpy deploy.VisionPolicy).
iterations: 1500
chunk_iterations: 25
checkpoint_every: 250
terrain:
  preset: vision_rough
env:
  commands:
    heading_command: true   # straight paths for the distance curriculum (legged_gym)
  reward_weights:
    tracking_lin_vel: 13.5
    tracking_ang_vel: 4.5
  depth:
    width: 32
    height: 24
    fov_y: 58.0
    pitch: 30.0
    min_range: 0.3
    max_range: 3.0
    march_steps: 48
    refine_steps: 4
    update_every: 5     # 10 Hz frames at 50 Hz control
    noise_std: 0.01     # m
    dropout_prob: 0.01
    latency_steps: 1    # 20 ms
ppo:
  num_envs: 4096
  num_minibatches: 4    # minibatches of 1024 whole env sequences
  vision:
    conv_channels: [16, 32, 32]
    conv_kernels: [5, 3, 3]
    conv_strides: [2, 2, 1]
    encoder_hidden_sizes: [128]
    latent_size: 32
    gru_size: 256
    head_hidden_sizes: [256, 128]
    estimator_hidden_sizes: [128]
hyper:
  estimator_coef: 1.0
