"""The env's observation from the physics state; its layout is documented in env.py.

  observe        Observation(policy [48] noisy, critic [C] clean, depth [0])
  critic_extras  the privileged critic extras [77], or None when they are off
  ground_scan    [187] ground z under the yaw-aligned scan grid around the base

env.py calls these after every step and episode.py for a fresh episode; the depth image is
filled in afterwards by env.py (vision/depth.py's camera).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from catwalk_jax import terrain as terrain_lib
from catwalk_jax.go1 import randomization as dr_lib
from catwalk_jax.go1 import sensing
from catwalk_jax.go1.env_types import POLICY_DIM, EnvParams
from catwalk_jax.rl.contract import Observation


def observe(params, qpos, qvel, command, last_action, scan_ground, extras, key) -> Observation:
    """Observation(policy [48] noisy, critic [C] clean, depth [0]) from the physics state.

    Args:
      params: EnvParams. qpos: [19]. qvel: [18]. command: [3] vx, vy, yaw rate.
      last_action: [12] the previous (clipped) action. scan_ground: [187] `ground_scan`.
      extras: [77] `critic_extras`, or None. key: PRNG key of the policy noise.
    """
    lin_vel, ang_vel, gravity = sensing.base_frame(qpos, qvel)
    clean = jnp.concatenate(
        [
            lin_vel,  # 3
            ang_vel,  # 3
            gravity,  # 3
            command,  # 3
            qpos[7:19] - params.default_pose,  # 12
            qvel[6:18],  # 12
            last_action,  # 12
        ]
    )
    noise = params.noise_scale * jax.random.uniform(key, (POLICY_DIM,), minval=-1.0, maxval=1.0)
    lo, hi = params.static.cfg.scan_clip
    heights = jnp.clip(qpos[2] - scan_ground, lo, hi)  # 187
    critic = jnp.concatenate([clean, heights] + ([] if extras is None else [extras]))
    obs = Observation(policy=clean + noise, critic=critic, depth=jnp.zeros((0,)))
    clip = params.static.cfg.obs_clip
    return jax.tree.map(lambda x: jnp.clip(jnp.nan_to_num(x), -clip, clip), obs)


def critic_extras(params, contact, clearance, rand: dr_lib.DomainRand):
    """Privileged critic extras [77], or None when `privileged_extras` is off.

    contact: [4] bool foot contact. clearance: [4] foot clearance in m. rand: the episode's
    domain randomization (its [69] `as_vector`).
    """
    if not params.static.cfg.privileged_extras:
        return None
    return jnp.concatenate([contact.astype(jnp.float32), clearance, rand.as_vector()])


def ground_scan(params: EnvParams, qpos: jax.Array) -> jax.Array:
    """[187] ground z under the yaw-aligned scan grid around the base (qpos [19])."""
    yaw = sensing.quat_to_rpy(qpos[3:7])[2]
    return terrain_lib.elevation_scan(params.terrain, qpos[:3], yaw)
