# The vision policy (vision_rough's depth CNN + GRU student, its camera, terrain and env)
# trained by DAgger instead of PPO: the student walks, a privileged teacher policy labels every
# state it visits with the teacher's action, and the student regresses onto the labels through
# its GRU (whole env sequences), with the estimator loss beside (dagger.py, docs/vision.md).
# The teacher reads a prefix of the privileged observation: the shipped blind swing policy
# (trained on table2, the same mirrored Table II grid as vision_rough) reads the clean 48-d
# proprioception; a scan policy reading the 235-d proprioception + height scan fits as well.
# Pair with vision_rough (the same student by PPO); continue a student by PPO with
# `experiment=vision_rough init_from=RUN/policy.npz ppo.critic_warmup_iterations=50`.
iterations: 300
chunk_iterations: 25
checkpoint_every: 100
distill:
  teacher: catwalk_jax/policies/blind_table2_gait_swing.npz
  beta: 1.0             # the teacher drives the first iterations ...
  beta_iterations: 50   # ... and the student alone from iteration 50 on (DAgger's beta)
terrain:
  preset: vision_rough
env:
  commands:
    heading_command: true   # the teacher's commands and vision_rough's
  reward_weights:         # logged only: the regression reads no reward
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
  num_epochs: 5
  init_std: 0.3         # untrained by the regression: the std a PPO continuation starts from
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
  learning_rate: 0.001  # fixed (Adam); the PPO-only hyperparameters are not read
  estimator_coef: 1.0
