"""Hand-written, env-agnostic PPO with rsl_rl's defaults, as ONE pure, jittable train step.

The learner consumes any env given as single-env `reset_fn(key)` and `step_fn(state, action)`
(rl/contract.py) and vmaps them over `num_envs` itself (or runs the step's own batched form,
`contract.batched_step`). `train_step(train_state)` runs, inside jit:

    rollout scan [T, B] -> GAE -> SGD epochs x minibatches -> normalizer update -> metrics

so it can be scanned into chunks (`make_train_chunk`) and vmapped over seeds or hyperparameters
(`jax.vmap(init)(keys, hypers)`, then `make_train_chunk(jax.vmap(train_step), K)`).

Conventions:
  * Time-major arrays [T, B, ...], T = unroll_length, B = num_envs.
  * Actions are raw Gaussian samples (rsl_rl): unbounded; the env clips and scales them.
  * GAE bootstraps from V(final_obs) on truncation, from 0 on termination, and never carries
    advantages across an episode boundary.
  * Loss (rsl_rl): clipped surrogate + value_coef * clipped value loss (no 0.5 factor)
    - entropy_coef * entropy; advantages standardized over the whole rollout by default.
  * The learning rate is optimizer state (optax.inject_hyperparams): "adaptive" is rsl_rl's KL
    rule, applied per minibatch before its step; "fixed" keeps hyper.learning_rate.
  * The observation normalizer is updated after SGD, so the log-probs and values stored in the
    rollout stay exact for the ratio and for the KL the adaptive rule watches (brax does the
    same in its adaptive-KL mode). Its statistics still cover every observation seen.
  * Recurrent actors (networks_vision, e.g. `PPOConfig.vision`): minibatches are whole env
    sequences [T, B / M] (env indices permuted, time kept), the actor is re-unrolled over
    each from its stored carry at t = 0, reset where an episode started (backpropagation
    through the unroll), and the estimator's loss is added times `hyper.estimator_coef`.
  * Data parallel (`axis_name`, see parallel.py): inside `jax.shard_map` over a 1-D device
    mesh each device holds B / D envs; gradients, advantage and normalizer statistics, the KL
    and the metrics are averaged (or summed) over the axis, so every device keeps the same
    replicated parameters. Without `axis_name` none of this code runs.

The pure pieces the step composes (parameter and rollout records, GAE, the loss, the adaptive
learning rate) live in rl/losses.py; the networks a config describes, and the policy function
that evaluation and export act with (`make_policy`), in rl/actor_critic.py.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from catwalk_jax import networks as nets
from catwalk_jax.rl import losses
from catwalk_jax.rl import normalization as norm
from catwalk_jax.rl import symmetry as symmetry_ppo
from catwalk_jax.rl.actor_critic import make_networks
from catwalk_jax.rl.contract import Mirror, ResetFn, StepFn, batched_step
from catwalk_jax.rl.losses import (
    ActorCriticParams,
    Metrics,
    Transition,
)
from catwalk_jax.rl.ppo_config import PPOConfig, PPOHyper
from catwalk_jax.vision import networks as nets_vision

# ==========================================================================================
# STATE AND RECORDS
# ==========================================================================================


@struct.dataclass
class TrainState:
    """Everything one train step reads and writes. Per-env fields have a leading [B] axis."""

    params: ActorCriticParams
    opt_state: optax.OptState
    normalizer: norm.ObsNormalizer
    env_state: Any
    policy_carry: Any
    """[B, ...] recurrent actor state (a [B, 0] array for feed-forward actors)."""
    episode_return: jax.Array  # [B] return of each env's episode so far
    episode_length: jax.Array  # [B] int32 steps of each env's episode so far
    key: jax.Array
    iteration: jax.Array  # [] int32 train steps done
    env_steps: jax.Array  # [] int32 env steps done, saturating at 2^31 - 1 (train.py counts
    # exactly on the host, iteration x batch; the field stays for checkpoints that hold it)
    hyper: PPOHyper


def with_lr(opt_state: Any, lr: jax.Array) -> Any:
    """An `optax.inject_hyperparams` state with its learning rate set to `lr` (traced)."""
    return opt_state._replace(hyperparams={**opt_state.hyperparams, "learning_rate": lr})


def nan_mean(total: jax.Array, count: jax.Array) -> jax.Array:
    """total / count, NaN when no episode finished (loggers can skip it)."""
    return jnp.where(count > 0, total / jnp.maximum(count, 1), jnp.nan)


def after_env_step(state: TrainState, env_state: Any, carry: Any,
                   fresh_carry: Any) -> tuple[Any, dict[str, jax.Array], Metrics]:
    """The bookkeeping of one rollout step of B envs (PPO's and DAgger's): the recurrent
    `carry` with `fresh_carry` where an episode ended (a new episode starts with a fresh
    state), the episode counters to store ({episode_return, episode_length} [B], zero where
    one ended) and the step's stats (sums over finished episodes, mean reward, env metrics)."""
    reward = env_state.reward.astype(jnp.float32)
    done = env_state.terminated | env_state.truncated
    ep_return, ep_length = state.episode_return + reward, state.episode_length + 1
    carry = jax.tree.map(
        lambda r, c: jnp.where(done.reshape((-1,) + (1,) * (c.ndim - 1)), r, c),
        fresh_carry, carry,
    )  # fmt: skip
    stats = {
        "done_return": jnp.sum(jnp.where(done, ep_return, 0.0)),
        "done_length": jnp.sum(jnp.where(done, ep_length, 0)).astype(jnp.float32),
        "done_count": jnp.sum(done).astype(jnp.float32),
        "reward": jnp.mean(reward),
        **{f"env/{k}": jnp.mean(v.astype(jnp.float32)) for k, v in env_state.metrics.items()},
    }
    counters = {"episode_return": jnp.where(done, 0.0, ep_return),
                "episode_length": jnp.where(done, 0, ep_length)}
    return carry, counters, stats


def episode_metrics(sums: dict[str, jax.Array]) -> Metrics:
    """The episode figures of one iteration from its summed step stats (`after_env_step`)."""
    return {"episode/return": nan_mean(sums["done_return"], sums["done_count"]),
            "episode/length": nan_mean(sums["done_length"], sums["done_count"]),
            "episode/count": sums["done_count"]}


def add_env_steps(env_steps: jax.Array, batch_size: int) -> jax.Array:
    """[] int32 env steps after one more iteration, saturating at 2^31 - 1."""
    return env_steps + jnp.minimum(batch_size, norm.MAX_COUNT - env_steps)


# ==========================================================================================
# TRAIN STEP
# ==========================================================================================


def make_train_step(
    reset_fn: ResetFn,
    step_fn: StepFn,
    config: PPOConfig,
    action_size: int,
    networks: nets.ActorCritic | None = None,
    axis_name: str | None = None,
    mirror: Mirror | None = None,
) -> tuple[Callable[..., TrainState], Callable[[TrainState], tuple[TrainState, Metrics]]]:
    """Builds `init(key, hyper=None) -> TrainState` and `train_step(state) -> (state, metrics)`.

    Args:
      reset_fn, step_fn: single-env functions of the rl/contract.py contract (step
        auto-resets); a `contract.BatchedStep` step_fn's own batched form steps the envs.
      config: static settings; validated here. `num_envs` is the global B.
      action_size: A, the length of the action vector `step_fn` expects.
      networks: an actor-critic to use instead of `actor_critic.make_networks(config, ...)`.
      axis_name: a mesh axis: `train_step` then runs per device inside `jax.shard_map` (see
        parallel.py) on a state whose per-env fields hold B / D envs, and reduces over the
        axis. `init` always builds the global state.
      mirror: the env's left/right symmetry (contract.Mirror, e.g. go1/symmetry.go1_mirror()) for
        `config.symmetry_augment` and `hyper.mirror_loss_coef`; with it `train/mirror_loss`
        is logged (rl/symmetry.py). Feed-forward actors only.
    """
    config.validate()
    sizes = nets.env_sizes(reset_fn, action_size)
    networks = networks or make_networks(config, sizes)
    actor, critic = networks.actor, networks.critic
    optimizer = optax.inject_hyperparams(optax.adam)(learning_rate=1e-3)
    # The env's own batched step when it has one (the depth camera's march then runs only for
    # the envs whose frame is due); plain vmap otherwise. Per device under shard_map.
    v_reset, v_step = jax.vmap(reset_fn), batched_step(step_fn)
    num_envs, num_mb = config.num_envs, config.num_minibatches
    recurrent = nets_vision.is_recurrent(actor)
    symmetry_ppo.check(config, PPOHyper(), mirror, recurrent, need_mirror=True)
    if mirror is not None and recurrent:
        raise ValueError("a mirror (symmetry) is not supported with a recurrent actor")

    @jax.jit
    def init_jit(key: jax.Array, hyper: PPOHyper) -> TrainState:
        # Strong float32 copies: weak types would retrace the chunk on its second call, and a
        # forwarded input buffer would be donated twice (hyper and the optimizer's lr).
        hyper = jax.tree.map(lambda x: jnp.array(x, jnp.float32, copy=True), hyper)
        key, key_actor, key_critic, key_env = jax.random.split(key, 4)
        env_state = v_reset(jax.random.split(key_env, num_envs))
        one_obs = jax.tree.map(lambda x: x[0], env_state.obs)
        params = ActorCriticParams(actor.init(key_actor, one_obs), critic.init(key_critic, one_obs))
        return TrainState(
            params=params,
            opt_state=with_lr(optimizer.init(params), jnp.array(hyper.learning_rate, copy=True)),
            normalizer=norm.init_obs_normalizer(sizes.policy, sizes.critic),
            env_state=env_state,
            policy_carry=actor.init_carry((num_envs,)),
            episode_return=jnp.zeros((num_envs,), jnp.float32),
            episode_length=jnp.zeros((num_envs,), jnp.int32),
            key=key,
            iteration=jnp.zeros((), jnp.int32),
            env_steps=jnp.zeros((), jnp.int32),
            hyper=hyper,
        )

    def init(key: jax.Array, hyper: PPOHyper | None = None) -> TrainState:
        hyper = PPOHyper() if hyper is None else hyper
        symmetry_ppo.check(config, hyper, mirror, recurrent, need_mirror=True)
        try:
            hyper.validate()
        except (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
            pass  # traced under vmap/jit: the caller validates the concrete batch
        return init_jit(key, hyper)

    def num_devices() -> int:
        return 1 if axis_name is None else jax.lax.axis_size(axis_name)

    def sample_action(key: jax.Array, mean: jax.Array, std: jax.Array) -> jax.Array:
        if axis_name is None:
            return nets.gaussian_sample(key, mean, std)
        # The key is replicated: draw the global [B, A] noise and keep this device's rows, so
        # envs get the noise they would get on one device (and never the same as a neighbour).
        num_local = mean.shape[0]
        noise = jax.random.normal(key, (num_local * num_devices(),) + mean.shape[1:], mean.dtype)
        start = jax.lax.axis_index(axis_name) * num_local
        return mean + std * jax.lax.dynamic_slice_in_dim(noise, start, num_local)

    def rollout_step(state: TrainState, _) -> tuple[TrainState, tuple[Transition, Metrics]]:
        """One env step of all (local) envs; the carry is the train state (params held fixed)."""
        num_local = state.episode_return.shape[0]
        key, key_act = jax.random.split(state.key)
        obs = state.env_state.obs
        obs_n = losses.normalize_obs(config, state.normalizer, obs)
        carry, (mean, std) = actor.apply(state.params.actor, state.policy_carry, obs_n)
        action = sample_action(key_act, mean, std)
        env_state = v_step(state.env_state, action)
        # One critic call for V(obs) and V(final_obs): twice the batch, same weights.
        final_n = losses.normalize_obs(config, state.normalizer, env_state.final_obs)
        both = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), obs_n, final_n)
        value, next_value = jnp.split(critic.apply(state.params.critic, both), 2)

        carry, counters, stats = after_env_step(state, env_state, carry,
                                                actor.init_carry((num_local,)))
        log_prob = nets.gaussian_log_prob(mean, std, action)
        transition = Transition(
            obs, state.policy_carry, action, log_prob, mean, std, value, next_value,
            env_state.reward.astype(jnp.float32), env_state.terminated, env_state.truncated,
        )  # fmt: skip
        state = state.replace(env_state=env_state, policy_carry=carry, key=key, **counters)
        return state, (transition, stats)

    def minibatch_step(normalizer, hyper, actor_frozen, carry, minibatch):
        params, opt_state = carry
        batch, advantages, returns = minibatch
        grad_fn = jax.value_and_grad(losses.ppo_loss, has_aux=True)
        (_, metrics), grads = grad_fn(
            params, normalizer, batch, advantages, returns, hyper, networks, config, axis_name,
            mirror,
        )
        # Equal-sized local minibatches: the global mean loss's gradient is the mean gradient.
        grads, metrics = losses.pmean((grads, metrics), axis_name)
        # Clip the global gradient norm (actor and critic together).
        grad_norm = jnp.sqrt(sum(jnp.sum(jnp.square(g)) for g in jax.tree.leaves(grads)))
        scale = jnp.minimum(1.0, hyper.max_grad_norm / (grad_norm + 1e-6))
        grads = jax.tree.map(lambda g: g * scale, grads)
        lr = opt_state.hyperparams["learning_rate"]
        if config.lr_schedule == "adaptive":
            # rsl_rl adapts before this minibatch's step, so the new lr already applies to it.
            lr = losses.adaptive_lr(lr, metrics["kl"], hyper)
        else:
            lr = jnp.broadcast_to(hyper.learning_rate, lr.shape)
        if actor_frozen is not None:  # critic warm-up: no actor step, no KL to adapt to
            lr = jnp.where(actor_frozen, opt_state.hyperparams["learning_rate"], lr)
        opt_state = with_lr(opt_state, lr)
        updates, opt_state = optimizer.update(grads, opt_state, params)
        if actor_frozen is not None:
            updates = updates.replace(actor=jax.tree.map(
                lambda u: jnp.where(actor_frozen, jnp.zeros_like(u), u), updates.actor))
        params = optax.apply_updates(params, updates)
        return (params, opt_state), {**metrics, "grad_norm": grad_norm, "learning_rate": lr}

    def train_step(state: TrainState) -> tuple[TrainState, Metrics]:
        key, key_rollout, key_sgd = jax.random.split(state.key, 3)
        hyper = state.hyper
        # Local sizes (global ones without axis_name), from the state's static shapes.
        num_local = state.episode_return.shape[0]
        if num_local * num_devices() != num_envs:
            raise ValueError(f"train state holds {num_local} envs per device, expected "
                             f"num_envs={num_envs} / {num_devices()} devices")
        batch_size = config.unroll_length * num_local
        mb_size = batch_size // num_mb
        if batch_size % num_mb:
            raise ValueError(f"per-device batch {batch_size} is not divisible by "
                             f"num_minibatches={num_mb}")
        if recurrent and num_local % num_mb:
            raise ValueError(f"recurrent minibatches are env sequences: {num_local} envs per "
                             f"device are not divisible by num_minibatches={num_mb}")

        # COLLECT ROLLOUT: [T, B] transitions with the current params and statistics.
        rolled, (traj, step_stats) = jax.lax.scan(
            rollout_step, state.replace(key=key_rollout), None, length=config.unroll_length
        )

        # GAE: time-major, then flattened to [T * B] samples.
        advantages, returns = losses.compute_gae(
            traj.reward, traj.value, traj.next_value, traj.terminated, traj.truncated,
            hyper.gamma, hyper.gae_lambda,
        )  # fmt: skip
        if config.normalize_advantage and not config.advantage_per_minibatch:
            advantages = losses.standardize(advantages, axis_name)
        flat = jax.tree.map(
            lambda x: x.reshape((batch_size,) + x.shape[2:]), (traj, advantages, returns)
        )

        actor_frozen = (state.iteration < config.critic_warmup_iterations
                        if config.critic_warmup_iterations else None)  # fmt: skip

        def sgd_step(carry, minibatch):
            return minibatch_step(state.normalizer, hyper, actor_frozen, carry, minibatch)

        # SGD EPOCHS: a fresh permutation per epoch, scanned minibatches inside. Data parallel:
        # each device permutes its own samples (its own key), so a global minibatch is 1/M of
        # every device's samples, not a slice of one global permutation as on one device.
        def epoch(carry, key_perm):
            if num_devices() > 1:
                key_perm = jax.random.fold_in(key_perm, jax.lax.axis_index(axis_name))
            shuffled = flat
            if config.shuffle_minibatches:
                perm = jax.random.permutation(key_perm, batch_size)
                shuffled = jax.tree.map(lambda x: jnp.take(x, perm, axis=0), flat)
            shuffled = jax.tree.map(lambda x: x.reshape((num_mb, mb_size) + x.shape[1:]), shuffled)
            return jax.lax.scan(sgd_step, carry, shuffled)

        def sequence_epoch(carry, key_perm):
            # Recurrent: minibatches of whole env sequences [T, B / M], env indices permuted.
            if num_devices() > 1:
                key_perm = jax.random.fold_in(key_perm, jax.lax.axis_index(axis_name))
            data = (traj, advantages, returns)
            if config.shuffle_minibatches:
                perm = jax.random.permutation(key_perm, num_local)
                data = jax.tree.map(lambda x: jnp.take(x, perm, axis=1), data)
            data = jax.tree.map(
                lambda x: jnp.moveaxis(
                    x.reshape((x.shape[0], num_mb, num_local // num_mb) + x.shape[2:]), 1, 0),
                data,
            )  # [M, T, B / M, ...]
            return jax.lax.scan(sgd_step, carry, data)

        (params, opt_state), sgd_metrics = jax.lax.scan(
            sequence_epoch if recurrent else epoch, (state.params, state.opt_state),
            jax.random.split(key_sgd, config.num_epochs),
        )  # fmt: skip

        # UPDATE NORMALIZER: after SGD, so the stored log-probs and values stayed exact.
        # With symmetry augmentation it sees the mirrored rollout too (symmetric statistics).
        seen = traj.obs
        if config.symmetry_augment:
            seen = symmetry_ppo.with_mirrored(traj.obs, mirror)
        normalizer = norm.update_obs_normalizer(
            state.normalizer, seen, config.normalizer_until,
            update_policy=config.normalize_policy_obs, update_critic=config.normalize_critic_obs,
            axis_name=axis_name,
        )  # fmt: skip

        # METRICS: means over minibatch updates and over the rollout (and the devices).
        sums = jax.tree.map(jnp.sum, step_stats)
        if axis_name is not None:
            sums = jax.lax.psum(sums, axis_name)
        metrics = {f"train/{k}": jnp.mean(v) for k, v in sgd_metrics.items()}
        rollout = {k: jnp.mean(v) for k, v in step_stats.items() if k.startswith("env/")}
        rollout["train/reward_mean"] = jnp.mean(step_stats["reward"])
        rollout["train/value_mean"] = jnp.mean(traj.value)
        metrics.update(losses.pmean(rollout, axis_name))
        metrics.update(episode_metrics(sums))

        new_state = rolled.replace(
            params=params, opt_state=opt_state, normalizer=normalizer, key=key,
            iteration=state.iteration + 1,
            env_steps=add_env_steps(state.env_steps, config.batch_size),
        )  # fmt: skip
        return new_state, metrics

    return init, train_step


def make_train_chunk(
    train_step: Callable[[TrainState], tuple[TrainState, Metrics]], num_steps: int,
    compiler_options: dict | None = None,
) -> Callable[[TrainState], tuple[TrainState, Metrics]]:
    """Jits `num_steps` train steps as one `lax.scan`; metrics come back stacked [num_steps].

    The input state is donated: do not reuse it after the call. Pass `jax.vmap(train_step)`
    to advance a batch of seeds (metrics then [num_steps, S]). `compiler_options`: XLA
    options of the build (training/trainer.py's on CPU).
    """

    def chunk(state: TrainState) -> tuple[TrainState, Metrics]:
        return jax.lax.scan(lambda s, _: train_step(s), state, None, length=num_steps)

    return jax.jit(chunk, donate_argnums=0, compiler_options=compiler_options)
