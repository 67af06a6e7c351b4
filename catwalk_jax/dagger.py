"""Teacher-student distillation by DAgger, as ONE pure, jittable train step.

A frozen feed-forward teacher (rl/distill.Teacher, read from a policy file) that sees the
privileged observation labels the states a recurrent student visits; the student (the vision
actor of `PPOConfig.vision`: depth CNN + proprioception -> GRU -> head) learns to reproduce
the labels by regression. `train_step(train_state)` runs, inside jit:

    rollout scan [T, B] (student acts; the teacher with probability beta) + teacher labels
    -> normalizer update -> epochs x minibatches of whole env sequences (BPTT, Adam) -> metrics

The state is ppo.TrainState (its critic params None: the student has no critic), so
ppo.make_train_chunk scans it into chunks and the training host loop, checkpoints, warm
starts (`init_from=`), seeds (`jax.vmap(train_step)`) and the policy export run it as they
run PPO's. The same env contract (rl/contract.py) and networks (rl/actor_critic.py).

Conventions:
  * The student acts with its action mean (no exploration noise: the regression never trains
    its std). Per env and step, the teacher's action replaces it with probability beta
    (`distill.beta`, falling linearly to 0 over `distill.beta_iterations`).
  * Labels are the teacher's actions on every visited state, whoever acted.
  * Observation statistics are updated from the rollout BEFORE the regression: no stored
    log-probability has to stay exact here, and the estimator's targets (critic entries,
    normalized) are then in the units of this iteration's statistics from the first one on.
  * Fixed learning rate `hyper.learning_rate`; gradients clipped to `hyper.max_grad_norm`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax

from catwalk_jax import networks as nets
from catwalk_jax import ppo
from catwalk_jax.rl import distill
from catwalk_jax.rl import losses
from catwalk_jax.rl import normalization as norm
from catwalk_jax.rl.actor_critic import make_networks
from catwalk_jax.rl.contract import ResetFn, StepFn, batched_step
from catwalk_jax.rl.losses import ActorCriticParams, Metrics
from catwalk_jax.rl.ppo_config import PPOConfig, PPOHyper
from catwalk_jax.vision import networks as nets_vision


class DistillSteps(NamedTuple):
    """What `make_distill_step` builds (init and train_step have ppo.make_train_step's form)."""

    init: Callable[..., ppo.TrainState]  # (key, hyper=None) -> ppo.TrainState
    train_step: Callable[[ppo.TrainState], tuple[ppo.TrainState, Metrics]]
    collect: Callable[..., tuple[ppo.TrainState, distill.DistillTransition, Metrics]]
    """(state, beta []) -> (state after T steps, [T, B] transitions, [T] per-step stats)."""


def make_distill_step(
    reset_fn: ResetFn,
    step_fn: StepFn,
    config: PPOConfig,
    distill_cfg: distill.DistillConfig,
    teacher: distill.Teacher,
    action_size: int,
    networks: nets.ActorCritic | None = None,
) -> DistillSteps:
    """Builds the DAgger step of a recurrent student.

    Args:
      reset_fn, step_fn: single-env functions of the rl/contract.py contract (step
        auto-resets); a `contract.BatchedStep`'s own batched form steps the envs.
      config: static sizes: num_envs, unroll_length, num_epochs, num_minibatches, the
        student (`vision`), normalization. The PPO-only fields are not read.
      distill_cfg: the beta schedule (its `teacher` path is the caller's to load).
      teacher: the loaded teacher; it reads obs.critic[..., :teacher.obs_size].
      action_size: A, the length of the action vector `step_fn` expects.
      networks: an actor-critic to take the student from instead of `make_networks`.
    """
    config.validate()
    distill_cfg.validate()
    sizes = nets.env_sizes(reset_fn, action_size)
    actor = (networks or make_networks(config, sizes)).actor
    if not nets_vision.is_recurrent(actor):
        raise ValueError("distill: the student must be the recurrent vision actor (ppo.vision)")
    if teacher.obs_size > sizes.critic or teacher.action_size != action_size:
        raise ValueError(f"distill: the teacher maps {teacher.obs_size} -> {teacher.action_size}"
                         f"; the env has {sizes.critic} privileged entries and {action_size} "
                         f"actions")
    optimizer = optax.inject_hyperparams(optax.adam)(learning_rate=1e-3)
    v_reset, v_step = jax.vmap(reset_fn), batched_step(step_fn)
    num_envs, num_mb = config.num_envs, config.num_minibatches

    @jax.jit
    def init_jit(key: jax.Array, hyper: PPOHyper) -> ppo.TrainState:
        # Strong float32 copies, as ppo.py's init: no retrace, no buffer donated twice.
        hyper = jax.tree.map(lambda x: jnp.array(x, jnp.float32, copy=True), hyper)
        key, key_actor, key_env = jax.random.split(key, 3)
        env_state = v_reset(jax.random.split(key_env, num_envs))
        one_obs = jax.tree.map(lambda x: x[0], env_state.obs)
        params = ActorCriticParams(actor.init(key_actor, one_obs), None)
        # The student's proprio statistics start from the teacher's: the teacher's states are
        # where DAgger drives the student, and a falling untrained student would otherwise
        # set the scale of the inputs from states it soon leaves. They keep updating from the
        # student's rollouts (ppo.normalizer_until freezes them), but at the teacher's sample
        # count they move slowly: the regression's inputs stay put while the student learns.
        # init_from= a student's file or run replaces them with the student's own.
        normalizer = norm.init_obs_normalizer(sizes.policy, sizes.critic)
        normalizer = normalizer.replace(policy=distill.teacher_policy_stats(teacher, sizes.policy))
        lr = jnp.array(hyper.learning_rate, copy=True)
        return ppo.TrainState(
            params=params, opt_state=ppo.with_lr(optimizer.init(params), lr),
            normalizer=normalizer, env_state=env_state,
            policy_carry=actor.init_carry((num_envs,)),
            episode_return=jnp.zeros((num_envs,), jnp.float32),
            episode_length=jnp.zeros((num_envs,), jnp.int32),
            key=key, iteration=jnp.zeros((), jnp.int32), env_steps=jnp.zeros((), jnp.int32),
            hyper=hyper,
        )  # fmt: skip

    def init(key: jax.Array, hyper: PPOHyper | None = None) -> ppo.TrainState:
        hyper = PPOHyper() if hyper is None else hyper
        try:
            hyper.validate()
        except (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
            pass  # traced under vmap/jit: the caller validates the concrete batch
        return init_jit(key, hyper)

    def rollout_step(beta, state: ppo.TrainState, _):
        key, key_mix = jax.random.split(state.key)
        obs = state.env_state.obs
        obs_n = losses.normalize_obs(config, state.normalizer, obs)
        carry, (mean, _) = actor.apply(state.params.actor, state.policy_carry, obs_n)
        label = distill.teacher_action(teacher, obs.critic)
        teacher_acts = jax.random.uniform(key_mix, (num_envs,)) < beta
        action = jnp.where(teacher_acts[:, None], label, mean)
        env_state = v_step(state.env_state, action)

        carry, counters, stats = ppo.after_env_step(state, env_state, carry,
                                                actor.init_carry((num_envs,)))
        stats = {
            **stats,
            # The student's error on the states it visits, before this iteration's update.
            "rollout_action_mse": jnp.mean(jnp.square(mean - label)),
            "teacher_share": jnp.mean(teacher_acts.astype(jnp.float32)),
        }
        transition = distill.DistillTransition(
            obs, state.policy_carry, action, label, env_state.terminated, env_state.truncated)
        state = state.replace(env_state=env_state, policy_carry=carry, key=key, **counters)
        return state, (transition, stats)

    def collect(state: ppo.TrainState, beta: jax.Array):
        state, (traj, stats) = jax.lax.scan(
            lambda s, x: rollout_step(beta, s, x), state, None, length=config.unroll_length)
        return state, traj, stats

    def minibatch_step(normalizer, hyper, carry, minibatch):
        params, opt_state = carry

        def loss_fn(p: ActorCriticParams):
            return distill.distill_loss(p.actor, normalizer, minibatch, hyper, actor, config)

        (_, metrics), grads = jax.value_and_grad(loss_fn, has_aux=True)(params)
        grad_norm = jnp.sqrt(sum(jnp.sum(jnp.square(g)) for g in jax.tree.leaves(grads)))
        scale = jnp.minimum(1.0, hyper.max_grad_norm / (grad_norm + 1e-6))
        grads = jax.tree.map(lambda g: g * scale, grads)
        lr = jnp.broadcast_to(hyper.learning_rate, opt_state.hyperparams["learning_rate"].shape)
        opt_state = ppo.with_lr(opt_state, lr)
        updates, opt_state = optimizer.update(grads, opt_state, params)
        params = optax.apply_updates(params, updates)
        return (params, opt_state), {**metrics, "grad_norm": grad_norm, "learning_rate": lr}

    def train_step(state: ppo.TrainState) -> tuple[ppo.TrainState, Metrics]:
        key, key_rollout, key_sgd = jax.random.split(state.key, 3)
        hyper = state.hyper
        if state.episode_return.shape[0] != num_envs:
            raise ValueError(f"train state holds {state.episode_return.shape[0]} envs, "
                             f"expected num_envs={num_envs}")
        if num_envs % num_mb:
            raise ValueError(f"minibatches are env sequences: num_envs={num_envs} is not "
                             f"divisible by num_minibatches={num_mb}")
        beta = distill.beta_at(distill_cfg, state.iteration)

        # COLLECT ROLLOUT AND LABELS: [T, B], the student's current params and statistics.
        rolled, traj, step_stats = collect(state.replace(key=key_rollout), beta)

        # UPDATE NORMALIZER: before the regression (module docstring).
        normalizer = norm.update_obs_normalizer(
            state.normalizer, traj.obs, config.normalizer_until,
            update_policy=config.normalize_policy_obs, update_critic=config.normalize_critic_obs,
        )  # fmt: skip

        # REGRESSION EPOCHS: a fresh permutation of env sequences per epoch.
        def epoch(carry, key_perm):
            data = distill.sequence_minibatches(traj, key_perm, num_mb,
                                                config.shuffle_minibatches)
            return jax.lax.scan(lambda c, mb: minibatch_step(normalizer, hyper, c, mb),
                                carry, data)

        (params, opt_state), sgd_metrics = jax.lax.scan(
            epoch, (state.params, state.opt_state), jax.random.split(key_sgd, config.num_epochs))

        # METRICS: means over minibatch updates and over the rollout.
        sums = jax.tree.map(jnp.sum, step_stats)
        metrics = {f"train/{k}": jnp.mean(v) for k, v in sgd_metrics.items()}
        metrics.update({k: jnp.mean(v) for k, v in step_stats.items() if k.startswith("env/")})
        metrics["train/reward_mean"] = jnp.mean(step_stats["reward"])
        metrics["train/rollout_action_mse"] = jnp.mean(step_stats["rollout_action_mse"])
        metrics["train/teacher_share"] = jnp.mean(step_stats["teacher_share"])
        metrics["train/beta"] = beta
        metrics.update(ppo.episode_metrics(sums))

        new_state = rolled.replace(
            params=params, opt_state=opt_state, normalizer=normalizer, key=key,
            iteration=state.iteration + 1,
            env_steps=ppo.add_env_steps(state.env_steps, config.batch_size),
        )  # fmt: skip
        return new_state, metrics

    return DistillSteps(init, train_step, collect)
