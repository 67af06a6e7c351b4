"""The learner's parts that ppo.py (and dagger.py) compose into one jitted train step; nothing here
knows the Go1.

  contract       the env <-> learner contract: Observation, reset_fn / step_fn, batched_step
  ppo_config     PPOConfig (static sizes, code paths) apart from PPOHyper (traced values)
  actor_critic   the networks a PPOConfig describes, and a trained policy's policy_fn
  losses         parameter and rollout records, GAE, the clipped PPO loss
  normalization  empirical observation normalization, x_norm = (x - mu) / (sigma + 1e-2)
  distill        DAgger distillation's config, teacher, beta schedule and supervised loss
"""
