"""Building the Go1 env: `make_env` (terrain, models, ids, static facts, params), the `Env`
handle, and params edits that never recompile (`with_terrain`, `evaluation_params`).

env.py steps what this builds; `env.bind(env)` gives a learner its (reset_fn, step_fn) pair.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from catwalk_jax import terrain as terrain_lib
from catwalk_jax._mjx import mjx
from catwalk_jax.go1 import model as go1
from catwalk_jax.go1 import randomization as dr_lib
from catwalk_jax.go1 import rewards as rw
from catwalk_jax.go1 import sensing
from catwalk_jax.go1.env_types import POLICY_DIM, EnvConfig, EnvParams, EnvStatic


def _params(cfg: EnvConfig, static: EnvStatic, mjx_model, data0, terrain_map) -> EnvParams:
    f = lambda v: jnp.asarray(v, jnp.float32)
    n, c = cfg.noise, cfg.commands
    noise = np.concatenate(
        [
            np.full(3, n.lin_vel), np.full(3, n.ang_vel), np.full(3, n.gravity), np.zeros(3),
            np.full(12, n.joint_pos), np.full(12, n.joint_vel), np.zeros(12),
        ]
    )  # fmt: skip
    return EnvParams(
        model=mjx_model, data0=data0, terrain=terrain_map,
        weights={k: f(v) for k, v in cfg.reward_weights.as_dict().items()},
        reward_shape=rw.RewardShape(
            tracking_sigma=f(cfg.tracking_sigma), base_height_target=f(cfg.base_height_target),
            swing_time_target=f(cfg.swing_time_target), impact_height=f(cfg.impact_height),
            swing_height_target=f(cfg.swing_height_target), landing_time=f(cfg.landing_time),
        ),
        default_pose=f(go1.DEFAULT_POSE), torque_limits=f(go1.TORQUE_LIMITS),
        action_scale=f(cfg.action_scale), kp=f(cfg.kp), kd=f(cfg.kd),
        command_ranges=f([c.lin_vel_x, c.lin_vel_y, c.yaw_rate]),
        standing_share=f(c.standing_share), min_lin_vel=f(c.min_lin_vel),
        noise_scale=f(n.level * noise),
        rand=dr_lib.RandomizationParams.from_config(cfg.randomization),
        spawn_xy=f(cfg.spawn_xy), spawn_yaw=f(cfg.spawn_yaw), init_base_vel=f(cfg.init_base_vel),
        max_init_level=jnp.asarray(cfg.max_init_level, jnp.int32),
        tilt_gravity_z=f(cfg.tilt_gravity_z), max_qvel=f(cfg.max_qvel), static=static,
    )  # fmt: skip


def with_terrain(params: EnvParams, terrain_map: terrain_lib.TerrainMap) -> EnvParams:
    """Params on another map of the same shape (heights go into the mjx model too); jit-safe."""
    model = go1.set_heights_mjx(params.model, params.static.hfield, terrain_map.heights)
    return params.replace(terrain=terrain_map, model=model)


def evaluation_params(params: EnvParams) -> EnvParams:
    """The same params with noise, randomization and pushes off (no recompile)."""
    return params.replace(
        noise_scale=jnp.zeros_like(params.noise_scale), rand=params.rand.nominal()
    )


@dataclasses.dataclass(frozen=True)
class Env:
    """A built env: default params (static facts, mjx model, TerrainMap) and the host model."""

    cfg: EnvConfig
    terrain_cfg: terrain_lib.TerrainConfig
    params: EnvParams
    mj_model: mujoco.MjModel
    hfield: go1.HFieldSpec

    @property
    def static(self) -> EnvStatic:
        return self.params.static

    @property
    def terrain(self) -> terrain_lib.TerrainMap:
        return self.params.terrain

    @property
    def policy_dim(self) -> int:
        return POLICY_DIM

    @property
    def critic_dim(self) -> int:
        return self.cfg.critic_dim


def stance(mj_model: mujoco.MjModel, ids: go1.ModelIds):
    """Default-pose feet xy in the body frame [4, 2], stand height and foot radius, m."""
    data = mujoco.MjData(mj_model)
    data.qpos[:] = 0.0
    data.qpos[3] = 1.0
    data.qpos[list(ids.joint_qpos)] = go1.DEFAULT_POSE
    mujoco.mj_kinematics(mj_model, data)
    feet = data.site_xpos[list(ids.foot_sites)]
    radius = float(mj_model.geom_size[ids.foot_geoms[0], 0])
    foot_xy = tuple((float(x), float(y)) for x, y in feet[:, :2])
    return foot_xy, float(-feet[:, 2].min() + radius), radius



def make_env(
    cfg: EnvConfig,
    terrain_cfg: terrain_lib.TerrainConfig,
    key: jax.Array,
    terrain_map: terrain_lib.TerrainMap | None = None,
) -> Env:
    """Generates the terrain (or takes `terrain_map`), builds the models, ids and params."""
    hfield = terrain_lib.hfield_spec(terrain_cfg)
    if terrain_map is None:
        terrain_map = terrain_lib.make_terrain(terrain_cfg, key)
    mj_model, mjx_model = go1.build(
        hfield, heights=np.asarray(terrain_map.heights), timestep=cfg.physics_dt,
        joint_frictionloss=cfg.randomization.frictionloss_build_value,
    )  # fmt: skip
    timestep = float(mj_model.opt.timestep)
    n_sub = round(cfg.control_dt / timestep)
    if n_sub < 1 or abs(n_sub * timestep - cfg.control_dt) > 1e-9:
        raise ValueError(f"control_dt {cfg.control_dt} is not a multiple of {timestep}")
    ids = go1.model_ids(mj_model)
    foot_xy, stand, radius = stance(mj_model, ids)
    (rx, ry), (cx, cy) = hfield.extent, hfield.center
    # The margin never reaches into the tile area (small maps have a thin border).
    border = min(
        rx - 0.5 * terrain_map.num_cols * terrain_map.tile_size,
        ry - 0.5 * terrain_map.num_levels * terrain_map.tile_size,
    )
    m = min(cfg.bounds_margin, max(0.5 * border, 0.0))
    static = EnvStatic(
        cfg=cfg, ids=ids, hfield=hfield, n_substeps=n_sub,
        episode_steps=round(cfg.episode_length_s / cfg.control_dt),
        resample_steps=max(1, round(cfg.commands.resample_s / cfg.control_dt)),
        num_levels=terrain_map.num_levels, num_cols=terrain_map.num_cols, foot_radius=radius,
        stand_height=stand, foot_xy_body=foot_xy,
        bounds=(cx - rx + m, cx + rx - m, cy - ry + m, cy + ry - m),
        contact_rows=sensing.contact_rows(mjx_model, int(mj_model.opt.cone)),
    )  # fmt: skip
    data0 = mjx.make_data(mjx_model).replace(qpos=jnp.asarray(mj_model.qpos0, jnp.float32))
    params = _params(cfg, static, mjx_model, data0, terrain_map)
    # Uncommitted leaves everywhere (put_model commits its arrays): params edited later with
    # fresh jnp values (evaluation_params, with_terrain, overrides) then hit the same
    # executable instead of a second compile for a different argument placement.
    params = jax.tree.map(lambda x: jnp.asarray(np.asarray(x)), params)
    return Env(cfg=cfg, terrain_cfg=terrain_cfg, params=params, mj_model=mj_model, hfield=hfield)
