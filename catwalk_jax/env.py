"""Pure-function MJX Go1 env on heightfield terrain: reset, step with auto-reset, bind.

API (single env; batch with `jax.vmap(step, in_axes=(None, 0, 0))`):

    env = go1.build.make_env(EnvConfig(), terrain.preset("blind_rough"), key)
    state = reset(env.params, key)                  # EnvState
    state = step(env.params, state, action)         # auto-resets done envs
    states = step_batch(env.params, states, actions)  # [B] envs: vmap(step), fewer marches
    reset_fn, step_fn = bind(env)                   # rl/contract.py's pair (+ step_fn.batch)

`EnvParams` holds the dynamic, traced parameters (reward weights, ranges, noise, the mjx model
and the TerrainMap) plus one static field `static` (shapes, ids, dt, flags); changing a
dynamic value never recompiles. `evaluation_params(params)` switches noise, randomization and
pushes off without recompiling; `EnvConfig.evaluation()` also removes them statically.

Observations (go1/observation.py; plain SI units, no obs scales: PPO's empirical normalizer
handles scale):
  policy [48]: base lin vel (body frame) 3 | base ang vel (body) 3 | gravity in body frame 3 |
               command vx, vy, yaw rate 3 | joint pos - default 12 | joint vel 12 |
               previous action 12; joints in Unitree order (FR, FL, RR, RL x hip, thigh, calf).
               Uniform noise U(-s, s) per component (`NoiseConfig`), off for evaluation.
  critic [235]: the noise-free 48 | 187-point elevation map as clip(base_z - ground_z, -1, 1),
               17 x 11 points (x-major, terrain.scan_points_body order).
               With `privileged_extras`: + foot contact 4 | foot clearance 4 | domain
               randomization 69 (friction, added mass, CoM 3, motor strength 12, Kp, Kd scale,
               damping 12, friction loss 12, armature 12, contact time constant, torque limit
               12, latency) -> 312.
  depth: a [0]-sized placeholder when blind; with `EnvConfig.depth` the front camera's
         [H, W] z-depth image in m (depth.py: updated every `update_every` steps, observed
         `latency_steps` late; `final_obs.depth` is the same image, the critic never reads it).

Rewards: see rewards.py; reward = sum_i w_i r_i dt with Table I's weights (legged_gym
convention), every weighted term logged as metrics["reward/<name>"].

Actions: target q* = default pose + action_scale * clip(action, +-action_clip); one control
step (control_dt 0.02 s) runs n_substeps mjx.step calls of the model's timestep (0.004 s -> 5),
recomputing tau = clip(strength * (Kp (q* - q) - Kd qd), +-Go1 limits) at each substep.

Terminations: trunk or (optionally) thigh contact with the ground from heightmap checks
(sensing.py), body-frame gravity z above tilt_gravity_z, non-finite or exploding physics
(|qvel| > max_qvel). Truncations (kept apart; PPO bootstraps from final_obs): the time limit
and leaving the heightfield (base within bounds_margin of its edge, at most half the border).

Auto-reset: a done env gets a fresh episode (go1/episode.py: spawn, command, randomization;
curriculum level updated by terrain.update_levels, column kept). `final_obs` keeps the
pre-reset observation and `signals` describe the step just taken (both before any reset). The
in-step reset does not run mjx.forward (`EnvConfig.autoreset_forward`): the next mjx.step
recomputes everything from qpos/qvel, and every observation is a function of qpos/qvel, so only
the kinematic fields of a just-reset `state.data` are stale (for one step; they still describe
the pre-reset state).
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

from catwalk_jax import terrain as terrain_lib
from catwalk_jax._mjx import mjx
from catwalk_jax.go1 import commands, episode, observation, physics, sensing
from catwalk_jax.go1 import randomization as dr_lib
from catwalk_jax.go1 import rewards as rw
from catwalk_jax.go1.build import Env
from catwalk_jax.go1.env_types import METRIC_FLAGS, EnvParams, EnvState
from catwalk_jax.go1.sensing import Signals
from catwalk_jax.rl.contract import BatchedStep
from catwalk_jax.vision import depth as depth_lib


def body_contacts(params: EnvParams, xpos: jax.Array, xmat: jax.Array) -> jax.Array:
    """[9] bool trunk, thighs, calves touching the ground (heightmap check; see sensing.py)."""
    st = params.static
    return sensing.body_contacts(params.terrain, st.ids, xpos, xmat, st.cfg.collision_tol)


# ---------------------------------------------------------------------------------------------
# Reset.


def reset(
    params: EnvParams,
    key: jax.Array,
    column: jax.Array | None = None,
    level: jax.Array | None = None,
) -> EnvState:
    """A new env (runs mjx.forward once).

    Args:
      params: EnvParams.
      key: PRNG key.
      column: [] int terrain column; None draws one uniformly (what `bind` does).
      level: [] int curriculum level; None draws one uniformly in [0, max_init_level].
    """
    st = params.static
    key_col, key_level, key = jax.random.split(key, 3)
    if column is None:
        column = jax.random.randint(key_col, (), 0, st.num_cols)
    if level is None:
        top = jnp.minimum(params.max_init_level, st.num_levels - 1)
        level = jax.random.randint(key_level, (), 0, top + 1)
    return _with_depth(params, episode.new_episode(params, key, level, column, forward=True))


# ---------------------------------------------------------------------------------------------
# Step.


def _physics(params: EnvParams, model: mjx.Model, data: mjx.Data, action, rand):
    """n_substeps mjx.step calls under PD control; returns (data, mean |tau qd| [12], tau)."""
    target = params.default_pose + params.action_scale * action
    kp, kd = params.kp * rand.kp_scale, params.kd * rand.kd_scale
    limits = dr_lib.torque_limits(params.torque_limits, rand, params.static.cfg.randomization)

    def substep(_, carry):
        data, power, _ = carry
        q, qd = data.qpos[7:19], data.qvel[6:18]
        tau = physics.pd_torques(q, qd, target, kp, kd, limits, rand.motor_strength)
        data = mjx.step(model, data.replace(ctrl=tau))
        return data, power + jnp.abs(tau * qd), tau

    n = params.static.n_substeps
    init = (data, jnp.zeros(12), jnp.zeros(12))
    unroll = n if params.static.cfg.unroll_substeps else 1
    data, power, tau = jax.lax.fori_loop(0, n, substep, init, unroll=unroll)
    return data, power / n, tau


def _push(params: EnvParams, state: EnvState, key: jax.Array):
    """(data with a pushed base velocity, next push step, pushed flag)."""
    key_push, key_next = jax.random.split(key)
    pushed = (state.step_count >= state.next_push) & (params.rand.push_vel_xy > 0)
    dv = jnp.where(pushed, dr_lib.push_velocity(key_push, params.rand), 0.0)
    data = state.data.replace(qvel=state.data.qvel.at[:2].add(dv))
    dt = params.static.cfg.control_dt
    later = dr_lib.next_push_step(key_next, state.step_count, params.rand, dt)
    return data, jnp.where(pushed, later, state.next_push), pushed


def _endings(params: EnvParams, data: mjx.Data, signals: Signals, gravity, step_count):
    """(terminated, truncated, {metric flag: bool})."""
    st, cfg = params.static, params.static.cfg
    qpos, qvel = data.qpos, data.qvel
    physics_ok = jnp.all(jnp.isfinite(qpos)) & jnp.all(jnp.isfinite(qvel))
    physics_ok &= jnp.max(jnp.abs(qvel)) < params.max_qvel
    contact = signals.body_contact[0]
    if cfg.terminate_on_thigh_contact:
        contact |= jnp.any(signals.body_contact[1:5])
    tilt = gravity[2] > params.tilt_gravity_z
    terminated = ~physics_ok | contact | tilt
    time_limit = step_count >= st.episode_steps
    x_lo, x_hi, y_lo, y_hi = st.bounds
    out = (qpos[0] < x_lo) | (qpos[0] > x_hi) | (qpos[1] < y_lo) | (qpos[1] > y_hi)
    truncated = (time_limit | out) & ~terminated
    # Exactly one termination cause is flagged: non-finite, else contact, else tilt.
    contact &= physics_ok
    flags = (contact, tilt & ~contact & physics_ok, ~physics_ok, time_limit & truncated,
             out & truncated & ~time_limit)  # fmt: skip
    return terminated, truncated, dict(zip(METRIC_FLAGS, flags))


def _next_level(params: EnvParams, state: EnvState, qpos, command, distance_so_far, key):
    """Curriculum level for the next episode (legged_gym's rule, terrain.update_levels).

    The commanded distance is that of a full episode: the commanded travel so far plus the
    current command for the time left (legged_gym's ||cmd|| * episode length when constant).
    """
    st = params.static
    if not st.cfg.curriculum:
        return state.level
    distance = jnp.nan_to_num(jnp.linalg.norm(qpos[:2] - state.origin[:2]))
    remaining = (st.episode_steps - state.step_count - 1) * st.cfg.control_dt
    full = distance_so_far + jnp.linalg.norm(command[:2]) * remaining
    return terrain_lib.update_levels(
        state.level, distance, full, st.num_levels, key, tile_size=params.terrain.tile_size
    )


def _select(done: jax.Array, fresh: EnvState, stepped: EnvState) -> EnvState:
    """Per-env tree select; the key is not selected (typed keys do not go through where)."""
    picked = jax.tree.map(
        lambda a, b: jnp.where(done, a, b), fresh.replace(key=None), stepped.replace(key=None)
    )
    return picked.replace(key=stepped.key)


def step(params: EnvParams, state: EnvState, action: jax.Array) -> EnvState:
    """One 50 Hz control step of one env; auto-resets it when terminated or truncated.

    Args:
      params: EnvParams (shared by all envs; vmap with in_axes None).
      state: EnvState of this env.
      action: [12] raw policy action (clipped to +-action_clip).
    """
    return _with_depth(params, _step_blind(params, state, action))


def step_batch(params: EnvParams, states: EnvState, actions: jax.Array,
               chunk: int | None = None) -> EnvState:
    """`jax.vmap(step)` over [B] envs, the depth camera marching only the envs it is due for.

    The same states as the per-env path (depth.step_camera_batch: same frames, keys and delay
    lines); with `update_every = k` it marches about B / k images a step instead of B. Blind,
    it is `jax.vmap(step)`. Under shard_map B is the local batch.

    Args:
      states: EnvState with a leading [B] axis. actions: [B, 12].
      chunk: static envs per march pass (default depth.batch_chunk).
    """
    return step_batch_counted(params, states, actions, chunk)[0]


def step_batch_counted(params, states, actions, chunk=None) -> tuple[EnvState, jax.Array]:
    """(`step_batch`'s states, the number of images it marched [] int32)."""
    states = jax.vmap(_step_blind, in_axes=(None, 0, 0))(params, states, actions)
    cfg = params.static.cfg.depth
    if cfg is None:
        return states, jnp.zeros((), jnp.int32)
    pairs = jax.vmap(jax.random.split)(states.key)  # `_with_depth`'s split, per env
    keys, keys_depth = pairs[:, 0], pairs[:, 1]
    cameras, marched = depth_lib.step_camera_batch(
        cfg, params.terrain, states.camera, states.data.qpos, states.step_count, keys_depth, chunk
    )
    return jax.vmap(_observe_camera)(states, cameras, keys), marched


def _step_blind(params: EnvParams, state: EnvState, action: jax.Array) -> EnvState:
    """`step` without the depth camera (`camera` and `obs.depth` as they were)."""
    st, cfg = params.static, params.static.cfg
    key, key_push, key_cmd, key_obs, key_reset, key_level = jax.random.split(state.key, 6)
    action = jnp.clip(jnp.nan_to_num(action), -cfg.action_clip, cfg.action_clip)

    # PHYSICS (after a push, if one is due)
    data, next_push, pushed = _push(params, state, key_push)
    prev_joint_vel = data.qvel[6:18]
    applied = action
    if cfg.randomization.latency:  # the policy's action of k steps ago; rewards see `action`
        applied = dr_lib.delayed_action(
            action, state.last_action, state.last_last_action, state.rand.latency_steps
        )
    data, power, tau = _physics(
        params, episode.episode_model(params, state.rand), data, applied, state.rand
    )
    qpos, qvel = data.qpos, data.qvel

    # SENSE: base frame, elevation scan, feet, heightmap contact of the bodies.
    lin_vel, ang_vel, gravity = sensing.base_frame(qpos, qvel)
    scan_ground = observation.ground_scan(params, qpos)
    signals = sensing.sense(
        data, params.terrain, st.ids, st.contact_rows, tau, st.foot_radius,
        cfg.foot_contact_tol, cfg.collision_tol,
    )  # fmt: skip
    signals = signals.replace(base_height=jnp.nan_to_num(qpos[2] - jnp.mean(scan_ground)))

    # FEET: contact filtered over two steps, air time since lift-off (legged_gym).
    contact_filtered = signals.foot_contact | state.last_contact
    touchdown = (state.feet_air_time > 0.0) & contact_filtered
    swing_time = state.feet_air_time + cfg.control_dt
    air_time = swing_time * ~contact_filtered

    # REWARDS
    inputs = rw.RewardInputs(
        lin_vel=lin_vel, ang_vel=ang_vel, gravity=gravity, command=state.command,
        joint_vel=qvel[6:18], prev_joint_vel=prev_joint_vel, power=power, action=action,
        last_action=state.last_action, last_last_action=state.last_last_action,
        base_height=signals.base_height, collisions=jnp.sum(signals.body_contact, dtype=float),
        foot_contact=signals.foot_contact, touchdown=touchdown,
        swing_time=swing_time, foot_vel=signals.foot_vel,
        foot_clearance=signals.foot_clearance, dt=jnp.asarray(cfg.control_dt, jnp.float32),
    )  # fmt: skip
    reward, terms = rw.compute(inputs, params.weights, params.reward_shape)
    finite = jnp.isfinite(reward)
    metrics = {f"reward/{n}": jnp.where(finite, v, 0.0) for n, v in terms.items()}
    reward = jnp.where(finite, reward, 0.0)

    # TERMINATION AND TRUNCATION
    step_count = state.step_count + 1
    terminated, truncated, flags = _endings(params, data, signals, gravity, step_count)
    flags["push"] = pushed
    metrics.update({n: f.astype(jnp.float32) for n, f in flags.items()})
    metrics.update(episode.level_metrics(state.level, st.num_levels))

    # COMMANDS: resampled after the reward, so the next observation shows the new one.
    distance_so_far = state.commanded_distance + jnp.linalg.norm(state.command[:2]) * cfg.control_dt
    resample = step_count % st.resample_steps == 0
    new_command, new_heading = commands.sample(key_cmd, params)
    command = jnp.where(resample, new_command, state.command)
    heading = state.heading if new_heading is None else jnp.where(resample, new_heading,
                                                                  state.heading)  # fmt: skip
    command = commands.steer(params, command, heading, qpos)

    # OBSERVATION
    extras = observation.critic_extras(
        params, signals.foot_contact, signals.foot_clearance, state.rand
    )
    obs = observation.observe(params, qpos, qvel, command, action, scan_ground, extras, key_obs)
    stepped = state.replace(
        data=data, obs=obs, final_obs=obs, reward=reward, terminated=terminated,
        truncated=truncated, command=command, last_action=action,
        last_last_action=state.last_action, feet_air_time=air_time,
        last_contact=signals.foot_contact, commanded_distance=distance_so_far,
        step_count=step_count, next_push=next_push, key=key, metrics=metrics, signals=signals,
        heading=heading,
    )  # fmt: skip

    # AUTO-RESET: a fresh episode on the updated level, same column.
    level = _next_level(params, state, qpos, command, distance_so_far, key_level)
    # Built on the stepped data: the select then only touches the fields the reset changed.
    fresh = episode.new_episode(params, key_reset, level, state.column, cfg.autoreset_forward,
                                base=data)
    fresh = fresh.replace(
        final_obs=obs,
        reward=reward,
        terminated=terminated,
        truncated=truncated,
        metrics=metrics,
        signals=signals,
        camera=state.camera,  # replaced by _with_depth (None when blind)
    )
    return _select(terminated | truncated, fresh, stepped)


def _with_depth(params: EnvParams, state: EnvState) -> EnvState:
    """The depth camera's next frame into `camera` and `obs.depth` (depth.py); blind: as is.

    One march per step, at the pose after any auto-reset (a new episode's frame fills the
    camera's delay line).
    """
    cfg = params.static.cfg.depth
    if cfg is None:
        return state
    key, key_depth = jax.random.split(state.key)
    camera = depth_lib.step_camera(
        cfg, params.terrain, state.camera, state.data.qpos, state.step_count, key_depth
    )
    return _observe_camera(state, camera, key)


def _observe_camera(state: EnvState, camera: depth_lib.CameraState, key) -> EnvState:
    """One env's state with its new camera, the observed frame in obs and final_obs."""
    image = camera.observed
    return state.replace(
        camera=camera, key=key, obs=state.obs.replace(depth=image),
        final_obs=state.final_obs.replace(depth=image),
    )  # fmt: skip


def bind(env: Env, params: EnvParams | None = None) -> tuple[Callable, BatchedStep]:
    """(reset_fn(key), step_fn(state, action)) for rl/contract.py; reset draws the column.

    step_fn also carries `step_fn.batch(states [B], actions [B, 12])` = `step_batch`, which
    ppo.py and the benchmarks run (contract.batched_step).
    """
    params = env.params if params is None else params
    return (lambda key: reset(params, key)), BatchedStep(
        one=lambda state, a: step(params, state, a),
        batch=lambda states, a: step_batch(params, states, a),
    )  # fmt: skip
