"""Brax's PPO on a catwalk_jax env, for side-by-side benchmarks (brax 0.14.2).

Any env of the types.py contract (single-env `reset_fn(key)`, `step_fn(state, action)` with
our own auto-reset) is given to brax through `ContractAsBraxEnv`, a batched `brax.envs.Env`
that vmaps the two functions itself; it is trained with `ppo.train(..., wrap_env=False)` so
that brax's AutoResetWrapper (which replays a cached first state) never replaces our resets.
Truncation is reported in `state.info["truncation"]`, which brax uses to mask the bootstrap.

`train_brax_ppo` runs brax with the hyperparameters of a `ppo_config.PPOConfig` matched as closely
as the two libraries allow (rsl_rl defaults, adaptive-KL learning rate, the same batch and
minibatch sizes, clipped value loss, log-std Gaussian, observation normalization, asymmetric
critic) and returns brax's own steps/s per training epoch.
"""

from __future__ import annotations

import functools
import time
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np


def install_device_put_replicated_shim() -> None:
    """brax 0.14.2 calls jax.device_put_replicated, which current JAX removed."""
    if hasattr(jax, "device_put_replicated"):
        return

    def device_put_replicated(x, devices):
        mesh = jax.sharding.Mesh(np.array(devices), ("i",))
        sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("i"))
        stack = lambda a: jnp.stack([jnp.asarray(a)] * len(devices))  # noqa: E731
        return jax.tree.map(lambda a: jax.device_put(stack(a), sharding), x)

    jax.device_put_replicated = device_put_replicated


install_device_put_replicated_shim()

import flax.linen as nn  # noqa: E402
from brax.envs.base import Env as BraxEnv  # noqa: E402
from brax.envs.base import State as BraxState  # noqa: E402
from brax.training.agents.ppo import networks as brax_networks  # noqa: E402
from brax.training.agents.ppo import train as brax_ppo  # noqa: E402

from catwalk_jax import networks as nets
from catwalk_jax.rl import ppo_config


def to_brax_obs(obs) -> dict[str, jax.Array]:
    """Our Observation -> brax's observation dict (actor key "state", critic key below)."""
    return {"state": obs.policy, "privileged_state": obs.critic}


def _episode_steps(inner) -> jax.Array:
    return getattr(inner, "step_count", getattr(inner, "time", jnp.zeros(())))


class ContractAsBraxEnv(BraxEnv):
    """A batched brax view of a types.py env (use with brax ppo.train(..., wrap_env=False))."""

    def __init__(self, reset_fn: Callable, step_fn: Callable, action_size: int):
        self._reset_fn, self._step_fn = reset_fn, step_fn
        self._action_size = action_size
        self._sizes = nets.env_sizes(reset_fn, action_size)

    def reset(self, rng: jax.Array) -> BraxState:
        inner = jax.vmap(self._reset_fn)(rng)
        zeros = jnp.zeros(rng.shape[:-1])
        info = {
            "truncation": zeros,
            "episode_done": zeros,
            "steps": zeros,
            "episode_metrics": {"sum_reward": zeros, "length": zeros},
        }
        return BraxState(inner, to_brax_obs(inner.obs), zeros, zeros, dict(inner.metrics), info)

    def step(self, state: BraxState, action: jax.Array) -> BraxState:
        inner = jax.vmap(self._step_fn)(state.pipeline_state, action)
        done = (inner.terminated | inner.truncated).astype(jnp.float32)
        prev = state.info["episode_metrics"]
        keep = 1.0 - state.info["episode_done"]
        info = {
            "truncation": inner.truncated.astype(jnp.float32),
            "episode_done": done,
            "steps": _episode_steps(inner).astype(jnp.float32),
            "episode_metrics": {
                "sum_reward": prev["sum_reward"] * keep + inner.reward,
                "length": prev["length"] * keep + 1.0,
            },
        }
        return BraxState(inner, to_brax_obs(inner.obs), inner.reward, done, dict(inner.metrics),
                         info)

    @property
    def observation_size(self):
        return {"state": (self._sizes.policy,), "privileged_state": (self._sizes.critic,)}

    @property
    def action_size(self) -> int:
        return self._action_size

    @property
    def backend(self) -> str:
        return "jax"


def train_brax_ppo(
    reset_fn: Callable,
    step_fn: Callable,
    action_size: int,
    config: ppo_config.PPOConfig,
    iterations_per_epoch: int,
    epochs: int,
    episode_length: int = 1000,
    seed: int = 0,
    policy_params_fn: Callable | None = None,
) -> dict:
    """Trains brax's PPO for `epochs` x `iterations_per_epoch` PPO iterations.

    Returns {"sps": [brax's training/sps per epoch after the first (which compiles)],
    "total_s": wall time incl. compile, "until_first_report_s": wall time to brax's first
    progress report (its setup, compile and first epoch)}.
    """
    env = ContractAsBraxEnv(reset_fn, step_fn, action_size)
    network_factory = functools.partial(
        brax_networks.make_ppo_networks,
        policy_hidden_layer_sizes=tuple(config.actor_hidden_sizes),
        value_hidden_layer_sizes=tuple(config.critic_hidden_sizes),
        activation=nn.elu,
        distribution_type="normal",
        noise_std_type="log",
        init_noise_std=1.0,
        policy_obs_key="state",
        value_obs_key="privileged_state",
    )
    sps: list[float] = []
    marks: list[float] = []

    def progress_fn(step, metrics):
        marks.append(time.perf_counter())
        if "training/sps" in metrics:
            sps.append(float(metrics["training/sps"]))

    batch = config.num_envs * config.unroll_length
    t0 = time.perf_counter()
    brax_ppo.train(
        environment=env,
        wrap_env=False,
        episode_length=episode_length,
        num_timesteps=epochs * iterations_per_epoch * batch,
        num_evals=epochs + 1,
        run_evals=False,
        num_envs=config.num_envs,
        unroll_length=config.unroll_length,
        batch_size=config.num_envs // config.num_minibatches,
        num_minibatches=config.num_minibatches,
        num_updates_per_batch=config.num_epochs,
        learning_rate=1e-3,
        learning_rate_schedule="ADAPTIVE_KL",
        desired_kl=0.01,
        entropy_cost=0.01,
        discounting=0.99,
        gae_lambda=0.95,
        clipping_epsilon=0.2,
        clipping_epsilon_value=0.2,
        vf_loss_coefficient=2.0,  # brax halves it: 1.0 as ours
        max_grad_norm=1.0,
        normalize_observations=True,
        normalize_advantage=True,
        network_factory=network_factory,
        seed=seed,
        progress_fn=progress_fn,
        **({"policy_params_fn": policy_params_fn} if policy_params_fn else {}),
    )
    total_s = time.perf_counter() - t0
    first = (marks[0] - t0) if marks else total_s
    return {"sps": sps[1:] if len(sps) > 1 else sps, "total_s": total_s,
            "until_first_report_s": first}
