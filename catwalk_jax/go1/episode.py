"""A fresh episode of the env: spawn pose, command, domain randomization, first observation.

  new_episode    the EnvState of a new episode on tile (level, column): env.reset and the
                 in-step auto-reset both build one
  episode_model  the shared mjx model with the episode's randomization applied
  level_metrics  the curriculum metrics, logged at every step
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from catwalk_jax import terrain as terrain_lib
from catwalk_jax._mjx import mjx
from catwalk_jax.go1 import commands, observation
from catwalk_jax.go1 import randomization as dr_lib
from catwalk_jax.go1 import rewards as rw
from catwalk_jax.go1.env_types import METRIC_FLAGS, EnvParams, EnvState
from catwalk_jax.go1.sensing import Signals


def _spawn(params: EnvParams, key: jax.Array, origin: jax.Array):
    """qpos [19], qvel [18] around `origin`: random xy offset and yaw, feet above the ground."""
    st = params.static
    key_xy, key_yaw, key_vel = jax.random.split(key, 3)
    xy = origin[:2] + jax.random.uniform(key_xy, (2,), minval=-1.0, maxval=1.0) * params.spawn_xy
    yaw = jax.random.uniform(key_yaw, (), minval=-1.0, maxval=1.0) * params.spawn_yaw
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    feet = jnp.asarray(st.foot_xy_body) @ jnp.array([[c, s], [-s, c]]) + xy  # [4, 2]
    ground = jnp.max(terrain_lib.height_at(params.terrain, jnp.concatenate([feet, xy[None]])))
    z = ground + st.stand_height + st.cfg.spawn_clearance
    quat = jnp.array([jnp.cos(0.5 * yaw), 0.0, 0.0, jnp.sin(0.5 * yaw)])
    qpos = jnp.concatenate([jnp.stack([xy[0], xy[1], z]), quat, params.default_pose])
    base_vel = jax.random.uniform(key_vel, (6,), minval=-1.0, maxval=1.0) * params.init_base_vel
    return qpos, jnp.concatenate([base_vel, jnp.zeros(12)])


def level_metrics(level: jax.Array, num_levels: int) -> dict[str, jax.Array]:
    """Mean level, and the share of envs on the upper levels (the top 30 % of rows: 7-9 of
    0-9), which tells a curriculum that has reached the hard tiles from one spread out.

    `level` is one env's [] int (or [B] of a batch: the metrics then have its shape).
    """
    upper = num_levels - max(1, round(0.3 * num_levels))
    return {"terrain/level": level.astype(jnp.float32),
            "terrain/upper_share": (level >= upper).astype(jnp.float32)}


def _zero_metrics(level: jax.Array, num_levels: int) -> dict[str, jax.Array]:
    metrics = {f"reward/{name}": jnp.zeros(()) for name in rw.TERMS}
    metrics.update({name: jnp.zeros(()) for name in METRIC_FLAGS})
    metrics.update(level_metrics(level, num_levels))
    return metrics


def episode_model(params: EnvParams, rand: dr_lib.DomainRand) -> mjx.Model:
    """`params.model` with the episode's domain randomization `rand` applied (the model itself
    when every model randomization is off)."""
    st = params.static
    return dr_lib.apply_to_model(params.model, rand, st.cfg.randomization, st.ids)


def new_episode(params: EnvParams, key, level, column, forward: bool, base=None) -> EnvState:
    """A fresh episode on tile (level, column): spawn, command, randomization, observation.

    `level` and `column` are [] ints. `base` is the mjx.Data to build on (default
    `params.data0`); only its inputs to the next mjx.step (qpos, qvel, ctrl, warm start, time)
    are set unless `forward` recomputes the rest.
    """
    st = params.static
    key_spawn, key_cmd, key_dr, key_push, key_obs, key = jax.random.split(key, 6)
    level, column = jnp.asarray(level, jnp.int32), jnp.asarray(column, jnp.int32)
    origin = terrain_lib.tile_origin(params.terrain, level, column)
    qpos, qvel = _spawn(params, key_spawn, origin)
    rand = dr_lib.sample(key_dr, params.rand)
    base = params.data0 if base is None else base
    data = base.replace(
        qpos=qpos,
        qvel=qvel,
        ctrl=params.data0.ctrl,
        qacc_warmstart=params.data0.qacc_warmstart,
        time=params.data0.time,
    )
    if forward:
        data = mjx.forward(episode_model(params, rand), data)
    command, heading = commands.sample(key_cmd, params)
    command = commands.steer(params, command, heading, qpos)
    zeros12, zero_i = jnp.zeros(12), jnp.zeros((), jnp.int32)
    extras = observation.critic_extras(params, jnp.zeros(4, bool), jnp.zeros(4), rand)
    scan_ground = observation.ground_scan(params, qpos)
    obs = observation.observe(params, qpos, qvel, command, zeros12, scan_ground, extras, key_obs)
    next_push = dr_lib.next_push_step(key_push, zero_i, params.rand, st.cfg.control_dt)
    return EnvState(
        data=data, obs=obs, final_obs=obs, reward=jnp.zeros(()),
        terminated=jnp.zeros((), bool), truncated=jnp.zeros((), bool), command=command,
        last_action=zeros12, last_last_action=zeros12, feet_air_time=jnp.zeros(4),
        last_contact=jnp.zeros(4, bool), level=level, column=column, origin=origin,
        commanded_distance=jnp.zeros(()), step_count=zero_i, next_push=next_push, rand=rand,
        key=key, metrics=_zero_metrics(level, st.num_levels), signals=Signals.zeros(),
        heading=heading,
    )  # fmt: skip
