"""The teacher of `distill.teacher=FILE` (experiment=vision_distill): read and checked.

A teacher is an exported feed-forward policy (network "mlp", deploy.Policy) whose input is a
prefix of the Go1's privileged observation `obs.critic`:

  48   the clean proprioception (a blind policy, e.g. the shipped blind_table2_gait_swing)
  235  the proprioception and the 187-point height scan (a scan policy)

and whose actions mean what this env's actions mean (same action scale, clip, PD gains and
control rate). `check` raises ValueError (one line, naming the file and what is allowed);
config.py turns it into a ConfigError before anything is built or written.
"""

from __future__ import annotations

import jax.numpy as jnp

from catwalk_jax.deploy import policy as deploy
from catwalk_jax.deploy import policy_format
from catwalk_jax.go1 import env_types
from catwalk_jax.go1 import model as go1
from catwalk_jax.rl import distill
from catwalk_jax.training import warm_start

ALLOWED_OBS = {
    env_types.POLICY_DIM: "proprioception",
    env_types.POLICY_DIM + env_types.NUM_SCAN: "proprioception + height scan",
}


def read(path: str, env_cfg: env_types.EnvConfig) -> deploy.Policy:
    """The checked policy file (ValueError, one line, for a file that cannot teach here)."""
    where = f"distill.teacher={path!r}"
    try:
        policy = deploy.Policy.load(path)
    except policy_format.PolicyFileError as err:
        raise ValueError(f"{where}: {str(err).splitlines()[0]}") from None
    allowed = ", ".join(f"{n} ({what})" for n, what in ALLOWED_OBS.items())
    network = policy.meta.get("network", "mlp")
    if network != "mlp" or isinstance(policy, deploy.VisionPolicy):
        raise ValueError(f"{where}: a {network} policy; a teacher is a feed-forward (mlp) "
                         f"policy reading {allowed} observations")
    if policy.obs_size not in ALLOWED_OBS:
        raise ValueError(f"{where}: the teacher reads {policy.obs_size} observations; "
                         f"allowed: {allowed}")
    if policy.obs_size > env_cfg.critic_dim:
        raise ValueError(f"{where}: the teacher reads {policy.obs_size} observations, this "
                         f"env's privileged observation has {env_cfg.critic_dim}")
    if policy.weights[-1].shape[1] != len(go1.JOINT_NAMES):
        raise ValueError(f"{where}: the teacher gives {policy.weights[-1].shape[1]} actions, "
                         f"this env takes {len(go1.JOINT_NAMES)}")
    # The header fields that give an action its meaning on the robot must be this env's.
    for name in warm_start.ACTUATION:
        have, want = float(policy.meta[name]), float(getattr(env_cfg, name))
        if abs(have - want) > 1e-9:
            raise ValueError(f"{where}: trained with {name}={have:g}, this env has "
                             f"env.{name}={want:g}; its actions would move the joints "
                             f"differently")
    return policy


def load(path: str, env_cfg: env_types.EnvConfig, batch_size: int) -> distill.Teacher:
    """The teacher as float32 arrays for the jitted step. Its statistics' sample count is
    taken as its iterations x `batch_size` (as a warm start from a file counts them)."""
    policy = read(path, env_cfg)

    def f32(x):
        return jnp.asarray(x, jnp.float32)

    return distill.Teacher(
        weights=tuple(f32(w) for w in policy.weights),
        biases=tuple(f32(b) for b in policy.biases),
        obs_mean=f32(policy.obs_mean), obs_std=f32(policy.obs_std),
        obs_eps=f32(policy.obs_eps),
        obs_count=jnp.asarray(warm_start.file_sample_count(policy.meta, batch_size), jnp.int32),
        activation=policy.meta["activation"],
    )  # fmt: skip
