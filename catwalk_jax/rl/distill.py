"""Teacher-student distillation's pure pieces (DAgger): its static config, the teacher's
action, the beta schedule, the rollout record and the supervised loss.

dagger.py composes them into one jitted train step; nothing here knows the Go1. The teacher
is a feed-forward policy (an exported MLP file's layers and frozen normalizer) that reads the
first `obs_size` entries of the privileged observation `obs.critic`; the student is a
recurrent actor (vision/networks.py) that reads `obs.policy` and `obs.depth`.

Shapes: time-major [T, B, ...] for rollouts; a minibatch is [T, N] whole env sequences.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from catwalk_jax import networks as nets
from catwalk_jax.rl import losses
from catwalk_jax.rl import normalization as norm
from catwalk_jax.rl.contract import Observation
from catwalk_jax.rl.losses import Metrics
from catwalk_jax.rl.ppo_config import PPOConfig, PPOHyper
from catwalk_jax.vision import networks as nets_vision


@dataclasses.dataclass(frozen=True)
class DistillConfig:
    """DAgger distillation of a teacher policy file into the vision student (`distill.*`).

    The student rolls out, the teacher labels every visited state, the student regresses its
    action mean onto the labels (plus `hyper.estimator_coef` times its estimator loss), with
    Adam at the fixed `hyper.learning_rate`, `ppo.num_epochs` x `ppo.num_minibatches` whole
    env sequences of `ppo.unroll_length` steps. Hashable: closed over by jit.
    """

    teacher: str = ""
    """The teacher's policy file: a feed-forward (mlp) policy reading the clean 48-d
    proprioception, or the 235-d proprioception plus the 187-point height scan."""
    beta: float = 0.0
    """Probability that the teacher's action drives an env step at iteration 0 (0: the
    student always acts, plain DAgger; 1: the teacher acts, behaviour cloning)."""
    beta_iterations: int = 0
    """Iterations over which beta falls linearly to 0 (0: beta stays constant)."""

    def validate(self) -> DistillConfig:
        """Raises ValueError with a one-line message naming the bad value; returns self."""
        if not isinstance(self.teacher, str) or not self.teacher:
            raise ValueError(f"teacher={self.teacher!r}: a policy file is required (e.g. "
                             f"catwalk_jax/policies/blind_table2_gait_swing.npz)")
        if isinstance(self.beta, bool) or not 0.0 <= self.beta <= 1.0:
            raise ValueError(f"beta={self.beta!r} must lie in [0, 1]")
        iters = self.beta_iterations
        if not isinstance(iters, int) or isinstance(iters, bool) or iters < 0:
            raise ValueError(f"beta_iterations={iters!r} must be an int >= 0")
        return self


@struct.dataclass
class Teacher:
    """A frozen feed-forward teacher: Dense layers and the normalizer it was trained with.

    Its action is the MLP's output (the Gaussian mean) on
    (obs.critic[..., :obs_size] - obs_mean) / (obs_std + obs_eps), hidden layers through
    `activation`, as deploy.Policy.act computes it.
    """

    weights: tuple[jax.Array, ...]  # [D_i, D_{i+1}]
    biases: tuple[jax.Array, ...]  # [D_{i+1}]
    obs_mean: jax.Array  # [N]
    obs_std: jax.Array  # [N]
    obs_eps: jax.Array  # []
    obs_count: jax.Array  # [] int32 samples its statistics stand for
    activation: str = struct.field(pytree_node=False, default="elu")

    @property
    def obs_size(self) -> int:
        return self.weights[0].shape[0]

    @property
    def action_size(self) -> int:
        return self.weights[-1].shape[1]


def teacher_action(teacher: Teacher, privileged: jax.Array) -> jax.Array:
    """[..., C] privileged observations (raw obs.critic) -> [..., A] the teacher's action."""
    return nets.exported_mlp_mean(teacher.activation, teacher.weights, teacher.biases,
                                  teacher.obs_mean, teacher.obs_std, teacher.obs_eps,
                                  privileged[..., : teacher.obs_size])


def teacher_policy_stats(teacher: Teacher, policy_size: int) -> norm.RunningStats:
    """The student's starting proprio statistics [P]: the teacher's first P entries (its
    proprioception, the first block of the privileged observation), at the teacher's count."""
    return norm.RunningStats(
        mean=teacher.obs_mean[:policy_size].astype(jnp.float32),
        var=jnp.square(teacher.obs_std[:policy_size]).astype(jnp.float32),
        count=jnp.asarray(teacher.obs_count, jnp.int32),
    )  # fmt: skip


def beta_at(config: DistillConfig, iteration: jax.Array) -> jax.Array:
    """[] the teacher's share of actions at `iteration` (train steps done): beta, falling
    linearly to 0 at `beta_iterations` (constant when that is 0)."""
    beta = jnp.asarray(config.beta, jnp.float32)
    if not config.beta_iterations:
        return beta
    left = 1.0 - iteration.astype(jnp.float32) / config.beta_iterations
    return beta * jnp.clip(left, 0.0, 1.0)


class DistillTransition(NamedTuple):
    """One rollout step; in the rollout every field has leading axes [T, B]."""

    obs: Observation  # raw (unnormalized) observation the step acted on
    carry: Any  # the student's carry before the step
    action: jax.Array  # [A] the action the env received (teacher's or student's)
    label: jax.Array  # [A] the teacher's action on obs
    terminated: jax.Array  # [] bool
    truncated: jax.Array  # [] bool


def distill_loss(
    actor_params: Any,
    normalizer: norm.ObsNormalizer,
    batch: DistillTransition,
    hyper: PPOHyper,
    actor: nets_vision.RecurrentActorNetwork,
    config: PPOConfig,
) -> tuple[jax.Array, Metrics]:
    """The student's supervised loss on [T, N] env sequences: the mean over steps, envs and
    joints of (action mean - teacher label)^2, plus `hyper.estimator_coef` times the
    estimator's MSE. The student is re-unrolled from the stored carry at t = 0 and reset
    after every step that ended an episode (backpropagation through the unroll)."""
    obs = losses.normalize_obs(config, normalizer, batch.obs)
    done = batch.terminated | batch.truncated
    starts = jnp.concatenate([jnp.zeros_like(done[:1]), done[:-1]])
    first = jax.tree.map(lambda c: c[0], batch.carry)
    carries, (mean, _) = nets_vision.unroll(actor, actor_params, first, obs, starts)
    action_loss = jnp.mean(jnp.square(mean - jax.lax.stop_gradient(batch.label)))
    loss, metrics = action_loss, {"action_loss": action_loss}
    if actor.aux_loss is not None:
        aux, aux_metrics = actor.aux_loss(actor_params, carries, obs)
        loss = loss + hyper.estimator_coef * aux
        metrics.update(aux_metrics)
    return loss, {**metrics, "total_loss": loss}


def sequence_minibatches(data: Any, key: jax.Array, num_minibatches: int,
                         shuffle: bool) -> Any:
    """[T, B, ...] leaves -> [M, T, B / M, ...]: minibatches of whole env sequences, env
    indices permuted with `key` when `shuffle` (time order kept)."""
    num_envs = jax.tree.leaves(data)[0].shape[1]
    if shuffle:
        perm = jax.random.permutation(key, num_envs)
        data = jax.tree.map(lambda x: jnp.take(x, perm, axis=1), data)
    return jax.tree.map(
        lambda x: jnp.moveaxis(
            x.reshape((x.shape[0], num_minibatches, num_envs // num_minibatches) + x.shape[2:]),
            1, 0),
        data,
    )  # fmt: skip
