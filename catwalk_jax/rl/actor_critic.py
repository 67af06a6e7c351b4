"""The actor-critic a PPOConfig describes, and the policy function of a trained one.

  make_networks  PPOConfig + EnvSizes -> networks.ActorCritic (the vision one with `vision`)
  make_policy    policy_fn(params, normalizer, obs, key, deterministic) -> raw action
  actor_input_stats  the normalizer statistics of what the actor reads (what an export stores)

ppo.py's train step builds its networks with `make_networks`; evaluation, export and the
benchmarks act with `make_policy`.
"""

from __future__ import annotations

from collections.abc import Callable

import jax

from catwalk_jax import networks as nets
from catwalk_jax.rl import losses
from catwalk_jax.rl import normalization as norm
from catwalk_jax.rl.contract import Observation
from catwalk_jax.rl.losses import ActorCriticParams
from catwalk_jax.rl.ppo_config import PPOConfig
from catwalk_jax.vision import networks as nets_vision


def make_networks(config: PPOConfig, sizes: nets.EnvSizes) -> nets.ActorCritic:
    """The actor-critic that the config describes (the vision one when `config.vision`)."""
    if config.vision is not None:
        return nets_vision.make_vision_actor_critic(
            sizes, config.vision, config.critic_hidden_sizes, config.activation, config.init_std
        )
    return nets.make_actor_critic(
        sizes, config.actor_hidden_sizes, config.critic_hidden_sizes, config.activation,
        config.init_std, config.std_mode, config.actor_critic_prefix,
    )  # fmt: skip


def actor_input_stats(config: PPOConfig, normalizer: norm.ObsNormalizer) -> norm.RunningStats:
    """The statistics of the actor's input: the policy field's [..., P], or for a
    privileged-scan actor the critic's first `actor_critic_prefix` entries [..., N] (any
    leading seed axis kept; the sample count is shared)."""
    prefix = config.actor_critic_prefix
    if not prefix:
        return normalizer.policy
    stats = normalizer.critic
    return stats.replace(mean=stats.mean[..., :prefix], var=stats.var[..., :prefix])


def make_policy(
    config: PPOConfig, sizes: nets.EnvSizes, networks: nets.ActorCritic | None = None
) -> Callable[..., jax.Array]:
    """Builds `policy_fn(params, normalizer, obs, key, deterministic) -> action`.

    `params` is `TrainState.params` or its `.actor`; the normalizer (`TrainState.normalizer`)
    is applied inside, so (actor params, normalizer) is a complete exported policy. `obs` is an
    Observation with any batch axes ([..., P] policy, [..., C] critic); the action is
    [..., A]. See `networks.act` for the conventions (raw action, static `deterministic`).
    """
    actor = (networks or make_networks(config, sizes)).actor

    def policy_fn(params, normalizer, obs: Observation, key, deterministic: bool = False):
        if nets_vision.is_recurrent(actor):
            raise NotImplementedError("a recurrent policy needs its carry across steps: drive "
                                      "actor.init_carry/apply (networks_vision.py) instead")
        params = params.actor if isinstance(params, ActorCriticParams) else params
        obs = losses.normalize_obs(config, normalizer, obs)
        return nets.act(actor, params, obs, key, deterministic)

    return policy_fn
