"""Carry a policy's training from one run into a new one: `train ... init_from=RUN_DIR`
(or `init_from=POLICY.npz`, see the end of this module).

A full checkpoint (checkpoint.py) holds the env state too, which at thousands of envs is too
big to move between machines. The learner, the part of a TrainState that is about the policy
(parameters, optimiser state, observation normalizer), is a few MB. Every run saves it in
`learner/` wherever it exports `policy.npz` (at the end and every `export_every`), so a run
cut short on one machine can go on on another: a new run starts with these parameters,
optimiser moments and normalizer, and with fresh envs (curriculum levels from the start),
keys, counters and the new config's hyperparameters (its learning rate included).
"""

from __future__ import annotations

import dataclasses
import os
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from catwalk_jax import ppo
from catwalk_jax.deploy import policy as deploy
from catwalk_jax.deploy import policy_format
from catwalk_jax.rl import normalization as norm
from catwalk_jax.training import checkpoint as ckpt

LEARNER_DIR = "learner"


def learner_part(state: ppo.TrainState) -> ppo.TrainState:
    """`state` without its per-env fields (they become None, so no leaves)."""
    return state.replace(env_state=None, policy_carry=None, episode_return=None,
                         episode_length=None)


def save(run_dir: str, iteration: int, host_state: ppo.TrainState, meta: dict) -> None:
    """Save `learner_part(host_state)`; a state already stripped is saved as it is."""
    ckpt.save(os.path.join(run_dir, LEARNER_DIR), iteration, learner_part(host_state), meta)


def has_learner(run_dir: str) -> bool:
    return ckpt.latest_step(os.path.join(run_dir, LEARNER_DIR)) is not None


def restore(run_dir: str, abstract_state: ppo.TrainState) -> ppo.TrainState:
    """The learner of `run_dir`'s last export, shaped like `learner_part(abstract_state)`.
    Raises CheckpointError (one line) when it is missing or from other network sizes."""
    abstract = jax.eval_shape(learner_part, abstract_state)
    _, learned = ckpt.restore(os.path.join(run_dir, LEARNER_DIR), abstract)
    return learned


def merge(fresh: ppo.TrainState, learned: ppo.TrainState) -> ppo.TrainState:
    """`fresh` (a new run's initial state) with `learned`'s parameters, optimiser moments and
    normalizer. The learning rate stays the new run's: its config may retune it."""
    opt_state = learned.opt_state._replace(hyperparams=fresh.opt_state.hyperparams)
    return fresh.replace(params=learned.params, opt_state=opt_state,
                         normalizer=learned.normalizer)


# ---------------------------------------------------------------------------------------------
# From a policy file, e.g. one shipped in catwalk_jax/policies, whose learner/ is gone.

# Header fields of the robot's side; a file trained with other values still starts a run
# (a deliberate retune), with a note.
ACTUATION = ("action_scale", "action_clip", "kp", "kd", "control_dt")
# Actor leaves a policy file may lack: the std (files before `action_log_std`, state-dependent
# heads) and the vision actor's estimator (acting never reads it). They start fresh.
FRESH_IN_FILE = ("log_std", "estimator/")


class WarmStartError(ValueError):
    """A policy file that cannot start this config's actor; its message is one line."""


@dataclasses.dataclass(frozen=True)
class PolicyStart:
    """What a policy file gives a new run: the actor and its observation statistics.

    The file holds no critic and no optimiser moments, so those start fresh; with
    `ppo.critic_warmup_iterations` the actor stays fixed while the new critic learns.
    """

    path: str
    actor: dict[str, np.ndarray]  # by flax path inside params["params"]: "MLP_0/Dense_0/kernel"
    obs_mean: np.ndarray  # [P]
    obs_var: np.ndarray  # [P]
    obs_count: int  # samples the statistics stand for: new batches move them as slowly
    notes: tuple[str, ...]  # the file's actuation settings that differ from this run's
    stats_field: str = "policy"  # the normalizer field of the actor's input: "policy", or
    # "critic" for a privileged-scan actor (ppo.actor_input=privileged_scan)


def is_policy_file(path: str) -> bool:
    """A file (a run folder is a directory)."""
    return os.path.isfile(path)


def _file_actor(policy: deploy.Policy | deploy.VisionPolicy) -> dict[str, np.ndarray]:
    if isinstance(policy, deploy.VisionPolicy):
        return {k[len(policy_format.ACTOR_PREFIX):]: v for k, v in policy.params.items()}
    arrays = {}
    for i, (w, b) in enumerate(zip(policy.weights, policy.biases)):
        arrays[f"MLP_0/Dense_{i}/kernel"], arrays[f"MLP_0/Dense_{i}/bias"] = w, b
    if policy.action_log_std is not None:
        arrays["log_std"] = policy.action_log_std
    return arrays


def _leaf_shapes(actor_params: Any) -> dict[str, tuple[int, ...]]:
    """{flax path inside params["params"]: shape} of (abstract) actor params."""
    tree = actor_params.get("params", actor_params)
    flat = jax.tree_util.tree_flatten_with_path(tree)[0]
    return {"/".join(str(k.key) for k in path): tuple(leaf.shape) for path, leaf in flat}


def _fits(have: tuple[int, ...], want: tuple[int, ...], half_ok: bool) -> bool:
    """Does a file array of shape `have` fill a leaf of shape `want`? `half_ok`: the
    state-dependent last layer [H, 2A], of which a file keeps the mean half [H, A]."""
    return have == want or (half_ok and have[:-1] == want[:-1] and 2 * have[-1] == want[-1])


def read_policy_file(path: str, abstract_state: ppo.TrainState, resolved: Any) -> PolicyStart:
    """The checked contents of a policy file for `resolved`'s actor (a config.Resolved).
    Raises WarmStartError (one line) for a file that is unreadable, of another network or
    of other sizes."""
    try:
        policy = deploy.Policy.load(path)
    except policy_format.PolicyFileError as err:
        raise WarmStartError(f"init_from: {err}") from None
    ppo_cfg, env_cfg = resolved.ppo, resolved.env
    where = f"init_from={path!r}"
    network = policy.meta.get("network", "mlp")
    if (network == "vision_gru") != (ppo_cfg.vision is not None):
        raise WarmStartError(f"{where}: a {network} policy; this config trains the "
                             f"{'vision_gru' if ppo_cfg.vision else 'mlp'} actor")
    file_input = policy.meta.get("actor_input", "policy")
    # A blind file starts a scan actor that ignores the scan at first (_widen_to_scan).
    widen = (file_input, ppo_cfg.actor_input) == ("policy", "privileged_scan")
    if file_input != ppo_cfg.actor_input and not widen:
        raise WarmStartError(f"{where}: the file's actor reads {policy.obs_mean.shape[0]} "
                             f"inputs (actor_input={file_input}), this config's actor reads "
                             f"ppo.actor_input={ppo_cfg.actor_input}; allowed: a file of "
                             f"actor_input={ppo_cfg.actor_input}")
    prefix = ppo_cfg.actor_critic_prefix
    normalize_key = "normalize_critic_obs" if prefix else "normalize_policy_obs"
    if policy.meta["obs_normalized"] and not ppo_cfg.actor_obs_normalized:
        raise WarmStartError(f"{where}: the file normalizes the observation, "
                             f"ppo.{normalize_key}=false would feed the actor raw inputs")
    if abs(policy.obs_eps - ppo_cfg.normalizer_eps) > 1e-9:
        raise WarmStartError(f"{where}: obs_eps={policy.obs_eps:g}, this config's "
                             f"ppo.normalizer_eps={ppo_cfg.normalizer_eps:g}")
    critic_size = abstract_state.normalizer.critic.mean.shape[-1]
    if prefix and critic_size != prefix:
        raise WarmStartError(f"{where}: a privileged-scan actor starts from a file only with "
                             f"a {prefix}-entry critic observation, this env's has "
                             f"{critic_size} (env.privileged_extras=true): the file holds no "
                             f"statistics for the extras")
    policy_size = abstract_state.normalizer.policy.mean.shape[-1]
    obs_size = policy_size if widen else prefix or policy_size
    if policy.obs_mean.shape != (obs_size,):
        raise WarmStartError(f"{where}: the file's actor reads {policy.obs_mean.shape[0]} "
                             f"observations, this env gives {obs_size}")
    seeds = resolved.train.num_seeds > 1
    want = {k: s[1:] if seeds else s for k, s in _leaf_shapes(abstract_state.params.actor).items()}
    actor = _file_actor(policy)
    obs_mean, obs_var = policy.obs_mean, np.square(policy.obs_std)
    if widen:
        actor, obs_mean, obs_var = _widen_to_scan(actor, obs_mean, obs_var, prefix)
    last = f"MLP_0/Dense_{len(getattr(policy, 'weights', [])) - 1}/"
    missing = [k for k in want if k not in actor and not k.startswith(FRESH_IN_FILE)]
    if missing:
        raise WarmStartError(f"{where}: the file lacks the actor's {missing[0]} (another "
                             f"layer count or network)")
    extra = [k for k in actor if k not in want]
    if extra:
        raise WarmStartError(f"{where}: the file's {extra[0]} is not in this config's actor "
                             f"(another layer count or network)")
    for name, array in actor.items():
        half_ok = ppo_cfg.std_mode == "state_dependent" and name.startswith(last)
        if not _fits(array.shape, want[name], half_ok):
            raise WarmStartError(f"{where}: {name} has shape {array.shape}, this config's "
                                 f"{want[name]}")
    notes = tuple(f"{name} is {policy.meta[name]:g} in the file, {getattr(env_cfg, name):g} here"
                  for name in ACTUATION if abs(policy.meta[name] - getattr(env_cfg, name)) > 1e-9)
    if widen:
        notes += (f"a blind file: the actor's {prefix - obs_size} scan inputs start at zero "
                  f"weight, so it acts as the file's until training moves them",)
    return PolicyStart(
        path=path, actor=actor, obs_mean=obs_mean.astype(np.float32),
        obs_var=obs_var.astype(np.float32),
        obs_count=file_sample_count(policy.meta, ppo_cfg.batch_size), notes=notes,
        stats_field="critic" if prefix else "policy",
    )  # fmt: skip


def file_sample_count(meta: dict, batch_size: int) -> int:
    """The samples a policy file's statistics stand for: its iterations x `batch_size`
    (saturating), so that new batches move them as slowly as in the file's own run."""
    iterations = max(int(meta.get("iterations") or 1), 1)
    return min(iterations * batch_size, norm.MAX_COUNT)


def _widen_to_scan(actor: dict[str, np.ndarray], mean: np.ndarray, var: np.ndarray,
                   size: int) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
    """A blind file's actor and statistics [P] for a privileged-scan actor reading [size]: the
    clean proprioception (the same P entries, so the file's weights and statistics fit them)
    then the scan. The scan's first-layer rows are zero, so the actor's actions are the file's
    on any scan, and PPO's gradient still reaches those rows (the scan inputs are not zero);
    their statistics start as the identity (mean 0, variance 1): the file has none."""
    first = "MLP_0/Dense_0/kernel"
    kernel = actor[first]
    pad = size - kernel.shape[0]
    actor = {**actor, first: np.concatenate([kernel, np.zeros((pad, kernel.shape[1]),
                                                              kernel.dtype)])}
    return (actor, np.concatenate([mean, np.zeros(pad, mean.dtype)]),
            np.concatenate([var, np.ones(pad, var.dtype)]))


def _place(leaf: jax.Array, value: np.ndarray) -> jax.Array:
    """`value` into `leaf`: broadcast over a leading seeds axis, and into the first half of
    a state-dependent head's last axis."""
    value = jnp.asarray(value, leaf.dtype)
    n = value.shape[-1] if value.ndim else 0
    if value.ndim and leaf.shape[-1] == 2 * n:
        return leaf.at[..., :n].set(jnp.broadcast_to(value, leaf.shape[:-1] + (n,)))
    return jnp.broadcast_to(value, leaf.shape)


def load(path: str, abstract_state: ppo.TrainState, resolved: Any) -> ppo.TrainState | PolicyStart:
    """What `init_from=path` starts a run with: a policy file's checked contents, or a run
    folder's learner. Raises WarmStartError or CheckpointError (one line) on a misfit."""
    if is_policy_file(path):
        return read_policy_file(path, abstract_state, resolved)
    return restore(path, abstract_state)


def apply(fresh: ppo.TrainState, learned: ppo.TrainState | PolicyStart) -> ppo.TrainState:
    """`fresh` (a new run's initial state) started from what `load` returned."""
    if isinstance(learned, PolicyStart):
        return merge_policy_file(fresh, learned)
    return merge(fresh, learned)


def describe(path: str, learned: ppo.TrainState | PolicyStart) -> list[str]:
    """Log lines saying what a run starts from."""
    if isinstance(learned, PolicyStart):
        return [f"the actor and observation statistics of {path}; a fresh critic",
                *learned.notes]
    return [f"the learner of {path}"]


def merge_policy_file(fresh: ppo.TrainState, start: PolicyStart) -> ppo.TrainState:
    """`fresh` with the file's actor leaves and the statistics of the actor's input (the
    policy observation's; a privileged-scan actor's: the critic's, which it reads); its
    critic, optimiser state, the other statistics, std (where the file has none) and envs
    unchanged."""
    actor = fresh.params.actor
    tree = actor.get("params", actor)

    def take(path, leaf):
        name = "/".join(str(k.key) for k in path)
        return _place(leaf, start.actor[name]) if name in start.actor else leaf

    tree = jax.tree_util.tree_map_with_path(take, tree)
    actor = {**actor, "params": tree} if "params" in actor else tree
    stats = getattr(fresh.normalizer, start.stats_field)
    stats = stats.replace(mean=_place(stats.mean, start.obs_mean),
                          var=_place(stats.var, start.obs_var),
                          count=jnp.full_like(stats.count, start.obs_count))
    return fresh.replace(params=fresh.params.replace(actor=actor),
                         normalizer=fresh.normalizer.replace(**{start.stats_field: stats}))
