"""PPO's configuration: static sizes (PPOConfig) apart from traced hyperparameters (PPOHyper).

PPOConfig fixes shapes and code paths (env count, unroll length, minibatches, networks), so a
change recompiles; PPOHyper is a pytree of scalars read inside the jitted step, so it can be
changed, swept or vmapped (`batch_hyper`) without a new compile. Both are re-exported by ppo.py.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from catwalk_jax import networks as nets
from catwalk_jax.rl import normalization as norm
from catwalk_jax.vision import networks as nets_vision

LR_SCHEDULES = ("adaptive", "fixed")
ACTOR_INPUTS = ("policy", "privileged_scan")
# The privileged observation's prefix a "privileged_scan" actor reads: for the Go1 the clean
# proprioception (48) and the 187-point height scan, the prefix a 235-input distill teacher
# reads (rl/distill.teacher_action); tests/test_scan_actor.py ties it to go1/env_types.py.
PRIVILEGED_SCAN_SIZE = 235


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """Static (shape- and graph-determining) PPO settings; hashable, closed over by jit."""

    num_envs: int = 4096
    unroll_length: int = 24
    num_minibatches: int = 4
    num_epochs: int = 5
    actor_hidden_sizes: tuple[int, ...] = (512, 256, 128)
    critic_hidden_sizes: tuple[int, ...] = (512, 256, 128)
    activation: str = "elu"
    init_std: float = 1.0
    """Initial action std of the Gaussian policy."""
    std_mode: str = "log"
    """"log": learned state-independent log-std; "state_dependent": a second head."""
    lr_schedule: str = "adaptive"
    """"adaptive" (rsl_rl's KL rule) or "fixed"."""
    normalize_policy_obs: bool = True
    normalize_critic_obs: bool = True
    normalizer_until: int | None = None
    """Freeze the observation statistics once they have seen this many samples."""
    normalizer_eps: float = norm.DEFAULT_EPS
    normalize_advantage: bool = True
    advantage_per_minibatch: bool = False
    """Normalize advantages per minibatch instead of over the whole rollout (rsl_rl default)."""
    clip_value_loss: bool = True
    shuffle_minibatches: bool = True
    """Permute the samples each epoch. False keeps time-major order, so with unroll_length
    divisible by num_minibatches minibatch m is time steps [m T/M, (m+1) T/M) of every env:
    the same minibatches on any device count (used by the data-parallel equality test)."""
    critic_warmup_iterations: int = 0
    """Train steps, counted from a run's start, that update only the critic: the actor's
    parameters and the learning rate hold still (the actor's Adam moments do accumulate). For
    a warm start from a policy file (`init_from=P.npz`), whose critic starts untrained."""
    vision: nets_vision.VisionNetConfig | None = None
    """The recurrent CNN + GRU actor with an estimator (networks_vision.py); None: the MLP
    actor. Its minibatches are whole env sequences, so num_envs % num_minibatches == 0."""
    actor_input: str = "policy"
    """What the MLP actor reads: "policy", `obs.policy` (the Go1's noisy 48-d
    proprioception); "privileged_scan", the first PRIVILEGED_SCAN_SIZE entries of the
    privileged `obs.critic` (clean proprioception + height scan: a teacher for DAgger),
    normalized with the critic's statistics (`normalize_critic_obs`)."""
    symmetry_augment: bool = False
    """Double every minibatch with its mirror images (rl/symmetry.py; needs the env's
    mirror, MLP actor only); the observation normalizer sees the mirrored rollout too."""

    @property
    def actor_critic_prefix(self) -> int:
        """How many leading entries of obs.critic the actor reads (0: it reads obs.policy)."""
        return PRIVILEGED_SCAN_SIZE if self.actor_input == "privileged_scan" else 0

    @property
    def actor_obs_normalized(self) -> bool:
        """Whether the actor's input is normalized: the statistics of the field it reads."""
        return self.normalize_critic_obs if self.actor_critic_prefix else self.normalize_policy_obs

    @property
    def batch_size(self) -> int:
        return self.num_envs * self.unroll_length

    @property
    def minibatch_size(self) -> int:
        return self.batch_size // self.num_minibatches

    def validate(self) -> PPOConfig:
        """Raises ValueError with a one-line message naming the bad value; returns self."""
        for name in ("num_envs", "unroll_length", "num_minibatches", "num_epochs"):
            value = getattr(self, name)
            if not isinstance(value, int) or value <= 0:
                raise ValueError(f"{name}={value!r} must be a positive int")
        if self.batch_size % self.num_minibatches:
            raise ValueError(
                f"num_envs*unroll_length={self.batch_size} is not divisible by "
                f"num_minibatches={self.num_minibatches}"
            )
        for name in ("actor_hidden_sizes", "critic_hidden_sizes"):
            sizes = getattr(self, name)
            if not all(isinstance(s, int) and s > 0 for s in sizes):
                raise ValueError(f"{name}={sizes!r} must be a tuple of positive ints")
        choices = {"activation": tuple(nets.ACTIVATIONS), "std_mode": nets.STD_MODES,
                   "lr_schedule": LR_SCHEDULES, "actor_input": ACTOR_INPUTS}  # fmt: skip
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name}={getattr(self, name)!r} is not one of {allowed}")
        if self.vision is not None:
            self.vision.validate()
            if self.num_envs % self.num_minibatches:
                raise ValueError(f"recurrent minibatches are env sequences: num_envs="
                                 f"{self.num_envs} is not divisible by num_minibatches="
                                 f"{self.num_minibatches}")
        if self.actor_input != "policy" and self.vision is not None:
            raise ValueError(f"actor_input={self.actor_input!r} is for the MLP actor; the "
                             f"recurrent vision policy (ppo.vision) reads obs.policy and depth: "
                             f"allowed with ppo.vision: 'policy'")
        if self.symmetry_augment and self.vision is not None:
            raise ValueError("ppo.symmetry_augment: symmetry is not supported with the "
                             "recurrent vision policy (ppo.vision)")
        warmup = self.critic_warmup_iterations
        if not isinstance(warmup, int) or isinstance(warmup, bool) or warmup < 0:
            raise ValueError(f"critic_warmup_iterations={warmup!r} must be an int >= 0")
        for name in ("init_std", "normalizer_eps", "normalizer_until"):
            value = getattr(self, name)
            if not (value is None and name == "normalizer_until") and not value > 0:
                raise ValueError(f"{name}={value!r} must be > 0")
        return self


@struct.dataclass
class PPOHyper:
    """Dynamic hyperparameters: pytree leaves, so sweeps can vmap over them (rsl_rl defaults)."""

    learning_rate: Any = 1e-3
    """Initial learning rate (the adaptive schedule then moves it)."""
    clip_eps: Any = 0.2
    entropy_coef: Any = 0.01
    value_coef: Any = 1.0
    gamma: Any = 0.99
    gae_lambda: Any = 0.95
    desired_kl: Any = 0.01
    max_grad_norm: Any = 1.0
    min_lr: Any = 1e-5
    max_lr: Any = 1e-2
    estimator_coef: Any = 0.0
    """Weight of a recurrent actor's estimator MSE (0 trains no estimator)."""
    mirror_loss_coef: Any = 0.0
    """Weight of the mirror loss (rl/symmetry.py; 0: logged only, no gradient)."""

    def validate(self) -> PPOHyper:
        """Range checks on concrete (host) values; raises ValueError naming the bad value."""
        for name in ("learning_rate", "clip_eps", "desired_kl", "max_grad_norm", "min_lr"):
            if np.any(np.asarray(getattr(self, name)) <= 0):
                raise ValueError(f"{name}={getattr(self, name)} must be > 0")
        if np.any(np.asarray(self.mirror_loss_coef) < 0):
            raise ValueError(f"mirror_loss_coef={self.mirror_loss_coef} must be >= 0")
        for name in ("gamma", "gae_lambda"):
            if np.any(np.abs(np.asarray(getattr(self, name)) - 0.5) > 0.5):
                raise ValueError(f"{name}={getattr(self, name)} must lie in [0, 1]")
        if np.any(np.asarray(self.min_lr) > np.asarray(self.max_lr)):
            raise ValueError(f"min_lr={self.min_lr} > max_lr={self.max_lr}: the adaptive "
                             f"schedule's bounds must satisfy min_lr <= max_lr")
        return self


def batch_hyper(hyper: PPOHyper, num: int) -> PPOHyper:
    """Broadcasts every leaf to [num], for `jax.vmap(init)(keys, hypers)` sweeps."""
    return jax.tree.map(lambda x: jnp.broadcast_to(jnp.asarray(x, jnp.float32), (num,)), hyper)
