"""Actor-critic networks as (init, apply) pairs of pure functions over flax linen modules.

Action convention (rsl_rl's): the actor outputs a raw, unsquashed diagonal Gaussian; sampled
actions are unbounded and the *environment* clips and scales them (for the Go1: joint targets =
default pose + action_scale * clip(action)). No tanh, so log-probabilities need no Jacobian term
and the deterministic action is the mean.

Recurrence: every actor is called as `apply(params, carry, obs) -> (carry, (mean, std))`, with
a per-env carry that the learner threads through the rollout scan, resets where an episode
ended and stores with each transition. The feed-forward actor's carry is a [..., 0] array and is
ignored; a GRU actor (vision issue) returns its new hidden state in the same slot, and a depth
encoder reads `obs.depth` from the same `Observation` argument.

Initialization: orthogonal weights with gain sqrt(2) in hidden layers, 0.01 for the action mean
(so the first policy is a near-zero mean with std `init_std`) and 1.0 for the value, zero biases
(the CleanRL/purejaxrl choice).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

from catwalk_jax.rl.contract import Observation, ResetFn

Params = Any
Carry = Any

ACTIVATIONS: dict[str, Callable[[jax.Array], jax.Array]] = {
    "elu": nn.elu,
    "relu": nn.relu,
    "tanh": nn.tanh,
    "swish": nn.swish,
    "silu": nn.silu,
}
STD_MODES = ("log", "state_dependent")


def exported_mlp_mean(activation: str, weights, biases, obs_mean: jax.Array,
                      obs_std: jax.Array, obs_eps: jax.Array, x: jax.Array) -> jax.Array:
    """An exported MLP policy's action mean (deploy.Policy.act in JAX): x [..., N] normalized
    as in training, (x - obs_mean) / (obs_std + obs_eps), the Dense layers `weights` [D_i,
    D_i+1] and `biases` with `activation` between them, linear out -> [..., A]."""
    x = (x - obs_mean) / (obs_std + obs_eps)
    act = ACTIVATIONS[activation]
    for i, (w, b) in enumerate(zip(weights, biases)):
        x = x @ w + b
        if i < len(weights) - 1:
            x = act(x)
    return x


def _dense(size: int, gain: float) -> nn.Dense:
    return nn.Dense(
        size, kernel_init=nn.initializers.orthogonal(gain), bias_init=nn.initializers.zeros
    )


class MLP(nn.Module):
    """Hidden layers with an activation, then a linear output layer."""

    hidden_sizes: Sequence[int]
    out_size: int
    activation: str = "elu"
    out_gain: float = 1.0

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        act = ACTIVATIONS[self.activation]
        for size in self.hidden_sizes:
            x = act(_dense(size, math.sqrt(2.0))(x))
        return _dense(self.out_size, self.out_gain)(x)


class GaussianActor(nn.Module):
    """[..., P] -> mean [..., A], std [..., A] of a diagonal Gaussian."""

    hidden_sizes: Sequence[int]
    action_size: int
    activation: str = "elu"
    init_std: float = 1.0
    std_mode: str = "log"

    @nn.compact
    def __call__(self, x: jax.Array) -> tuple[jax.Array, jax.Array]:
        if self.std_mode == "log":
            mean = MLP(self.hidden_sizes, self.action_size, self.activation, 0.01)(x)
            # State-independent, learned log-std: exploration shrinks only as the loss asks.
            log_std = self.param(
                "log_std", nn.initializers.constant(math.log(self.init_std)), (self.action_size,)
            )
            return mean, jnp.broadcast_to(jnp.exp(log_std), mean.shape)
        out = MLP(self.hidden_sizes, 2 * self.action_size, self.activation, 0.01)(x)
        mean, raw = jnp.split(out, 2, axis=-1)
        # softplus(raw + softplus^-1(init_std)) starts at init_std and stays positive.
        offset = math.log(math.expm1(self.init_std))
        return mean, jax.nn.softplus(raw + offset) + 1e-4


class Critic(nn.Module):
    """[..., C] -> value [...]."""

    hidden_sizes: Sequence[int]
    activation: str = "elu"

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        return MLP(self.hidden_sizes, 1, self.activation, 1.0)(x)[..., 0]


@dataclasses.dataclass(frozen=True)
class ActorNetwork:
    """A policy as pure functions.

    init(key, obs) -> params          obs: one env's (unbatched) Observation
    init_carry(batch_shape) -> carry  per-env recurrent state, leading axes `batch_shape`
    apply(params, carry, obs) -> (carry, (mean, std))   obs [..., P], mean/std [..., A]
    """

    init: Callable[[jax.Array, Observation], Params]
    init_carry: Callable[[tuple[int, ...]], Carry]
    apply: Callable[[Params, Carry, Observation], tuple[Carry, tuple[jax.Array, jax.Array]]]


@dataclasses.dataclass(frozen=True)
class CriticNetwork:
    """A value function as pure functions: init(key, obs), apply(params, obs) -> value [...]."""

    init: Callable[[jax.Array, Observation], Params]
    apply: Callable[[Params, Observation], jax.Array]


@dataclasses.dataclass(frozen=True)
class ActorCritic:
    actor: ActorNetwork
    critic: CriticNetwork


@dataclasses.dataclass(frozen=True)
class EnvSizes:
    """Feature sizes of one env's observation and action, what the networks are built for."""

    policy: int
    critic: int
    action: int
    depth: tuple[int, ...] = (0,)


def env_sizes(reset_fn: ResetFn, action_size: int) -> EnvSizes:
    """Reads the observation sizes off `reset_fn` without running it."""
    obs = jax.eval_shape(reset_fn, jax.random.PRNGKey(0)).obs
    return EnvSizes(obs.policy.shape[-1], obs.critic.shape[-1], action_size, tuple(obs.depth.shape))


def make_mlp_actor(
    action_size: int,
    hidden_sizes: Sequence[int] = (512, 256, 128),
    activation: str = "elu",
    init_std: float = 1.0,
    std_mode: str = "log",
    critic_prefix: int = 0,
) -> ActorNetwork:
    """Feed-forward Gaussian actor reading `obs.policy`, or with `critic_prefix` N > 0 the
    first N entries of the privileged `obs.critic` (a privileged teacher's input)."""
    if activation not in ACTIVATIONS:
        raise ValueError(f"activation={activation!r} is not one of {sorted(ACTIVATIONS)}")
    if std_mode not in STD_MODES:
        raise ValueError(f"std_mode={std_mode!r} is not one of {STD_MODES}")
    module = GaussianActor(tuple(hidden_sizes), action_size, activation, init_std, std_mode)

    def actor_input(obs: Observation) -> jax.Array:
        if not critic_prefix:
            return obs.policy
        if obs.critic.shape[-1] < critic_prefix:
            raise ValueError(f"the actor reads obs.critic[..., :{critic_prefix}], the env's "
                             f"critic observation has {obs.critic.shape[-1]} entries")
        return obs.critic[..., :critic_prefix]

    def init(key: jax.Array, obs: Observation) -> Params:
        return module.init(key, actor_input(obs))

    def init_carry(batch_shape: tuple[int, ...]) -> jax.Array:
        return jnp.zeros(tuple(batch_shape) + (0,), jnp.float32)

    def apply(params: Params, carry: jax.Array, obs: Observation):
        return carry, module.apply(params, actor_input(obs))

    return ActorNetwork(init=init, init_carry=init_carry, apply=apply)


def make_mlp_critic(
    hidden_sizes: Sequence[int] = (512, 256, 128), activation: str = "elu"
) -> CriticNetwork:
    """Feed-forward critic reading the privileged `obs.critic` (asymmetric actor-critic)."""
    if activation not in ACTIVATIONS:
        raise ValueError(f"activation={activation!r} is not one of {sorted(ACTIVATIONS)}")
    module = Critic(tuple(hidden_sizes), activation)

    def init(key: jax.Array, obs: Observation) -> Params:
        return module.init(key, obs.critic)

    def apply(params: Params, obs: Observation) -> jax.Array:
        return module.apply(params, obs.critic)

    return CriticNetwork(init=init, apply=apply)


def make_actor_critic(
    sizes: EnvSizes,
    actor_hidden_sizes: Sequence[int] = (512, 256, 128),
    critic_hidden_sizes: Sequence[int] = (512, 256, 128),
    activation: str = "elu",
    init_std: float = 1.0,
    std_mode: str = "log",
    actor_critic_prefix: int = 0,
) -> ActorCritic:
    """The feed-forward asymmetric actor-critic (the actor reading obs.policy, or the first
    `actor_critic_prefix` entries of obs.critic)."""
    return ActorCritic(
        actor=make_mlp_actor(sizes.action, actor_hidden_sizes, activation, init_std, std_mode,
                             actor_critic_prefix),
        critic=make_mlp_critic(critic_hidden_sizes, activation),
    )


def act(
    actor: ActorNetwork,
    params: Params,
    obs: Observation,
    key: jax.Array | None,
    deterministic: bool = False,
) -> jax.Array:
    """A feed-forward policy's action for an (already normalized) obs with any batch axes.

    `deterministic` must be a Python bool: True returns the Gaussian mean and ignores `key`
    (which may be None). The action is raw, as in training: the env clips and scales it. A
    recurrent actor must instead be driven with its own `init_carry`/`apply` across steps.
    """
    carry = actor.init_carry(obs.policy.shape[:-1])
    _, (mean, std) = actor.apply(params, carry, obs)
    return mean if deterministic else gaussian_sample(key, mean, std)


# ------------------------------------------------------------------------------------------
# Diagonal Gaussian: every function reduces over the last (action) axis.
# ------------------------------------------------------------------------------------------


def gaussian_sample(key: jax.Array, mean: jax.Array, std: jax.Array) -> jax.Array:
    return mean + std * jax.random.normal(key, mean.shape, mean.dtype)


def gaussian_log_prob(mean: jax.Array, std: jax.Array, x: jax.Array) -> jax.Array:
    z = (x - mean) / std
    return jnp.sum(-0.5 * jnp.square(z) - jnp.log(std) - 0.5 * math.log(2 * math.pi), axis=-1)


def gaussian_entropy(std: jax.Array) -> jax.Array:
    return jnp.sum(jnp.log(std) + 0.5 * math.log(2 * math.pi * math.e), axis=-1)


def gaussian_kl(
    mean_old: jax.Array, std_old: jax.Array, mean: jax.Array, std: jax.Array
) -> jax.Array:
    """KL(old || new), the quantity rsl_rl's adaptive schedule watches."""
    return jnp.sum(
        jnp.log(std / std_old)
        + (jnp.square(std_old) + jnp.square(mean_old - mean)) / (2.0 * jnp.square(std))
        - 0.5,
        axis=-1,
    )
