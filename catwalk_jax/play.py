"""Run an exported policy in plain MuJoCo (the C simulator), headless or in the viewer.

    python -m catwalk_jax.play policy=runs/x/policy.npz terrain=flat seconds=20 out=play/x
    python -m catwalk_jax.play policy=FILE command=0.6,0,0.3 video=false
    python -m catwalk_jax.play policy=FILE viewer=true        # keyboard velocity commands
    python -m catwalk_jax.play policy=FILE compare_mjx=true   # C MuJoCo vs MJX, side by side

Options (key=value): policy (required), terrain (a terrain preset, default flat), seconds (20),
out (default: <policy dir>/play_<terrain>), command (vx,vy,yaw_rate; default 0.5,0,0), level
(0) and column (default the middle one) of the spawn tile, yaw (spawn yaw, rad, 0), video (true),
video_every (2: 25 fps), viewer (false), compare_mjx (false), seed (0: terrain key),
solver_iterations (default: the model's), terrain.FIELD=VALUE (any TerrainConfig field).

This is the sim-to-sim check: the policy, trained in MJX, runs in C MuJoCo, whose constraint
solver and heightfield collision are separate implementations. Everything else is the training
env's: the same Go1 model and terrain map (terrain.make_terrain + model.build_mj_model), the
spawn rule (feet spawn_clearance above the highest ground under them, default pose, zero
velocity), the 48-d observation (deploy.build_observation on qpos/qvel, as env._observe), one
policy call per control_dt (0.02 s) and the PD law tau = clip(Kp (q* - q) - Kd qd) recomputed
at every 0.004 s physics step, with the gains, scale and clip of the policy file. A fall
(trunk/thigh ground contact from the heightmap, tilt, exploding physics: env._endings) or
leaving the field ends an episode; the robot respawns and the run goes on until `seconds`.

Outputs in `out`: metrics.json (falls, tracking error, gait class shares and every scalar of
gait.compute_metrics on the rollout's GaitRecord; foot contact as in the env: C MuJoCo normal
force > 1 N or the sphere within foot_contact_tol of the ground), video.mp4 (video.render_video),
and with compare_mjx also compare.json. Viewer keys: Up/Down vx +-0.1, PageUp/PageDown vy +-0.1,
Left/Right yaw rate +-0.1, Home zero. Bad input: a one-line error and exit code 2.
"""

from __future__ import annotations

import ast
import dataclasses
import json
import math
import os
import sys
import time
from typing import Any, NamedTuple

import numpy as np

from catwalk_jax.deploy import Policy, PolicyFileError, build_observation

EXIT_USAGE = 2
COMPARE_KEYS = ("falls", "fall_rate", "episodes", "survival_time_s", "track_err_xy",
                "track_err_yaw", "speed_mean", "base_height_mean", "base_height_std",
                "flight_share", "duty_factor", "stride_length", "clearance", "num_strides")
GLFW_KEYS = {265: (0, 0.1), 264: (0, -0.1), 266: (1, 0.1), 267: (1, -0.1), 263: (2, 0.1),
             262: (2, -0.1)}  # Up, Down, PageUp, PageDown, Left, Right
GLFW_HOME = 268


class PlayError(ValueError):
    """A user mistake on the command line; its message is one line."""


@dataclasses.dataclass(frozen=True)
class PlayConfig:
    policy: str
    terrain: str = "flat"
    terrain_overrides: tuple = ()
    seconds: float = 20.0
    out: str = ""
    command: tuple[float, float, float] = (0.5, 0.0, 0.0)
    level: int = 0
    column: int | None = None
    yaw: float = 0.0
    video: bool = True
    video_every: int = 2
    viewer: bool = False
    compare_mjx: bool = False
    seed: int = 0
    solver_iterations: int | None = None


# ---------------------------------------------------------------------------------------------
# The scene: terrain, model, spawn rule, sensing (shared by the C MuJoCo and MJX rollouts).


def env_config_of(policy: Policy):
    """The EnvConfig the policy was trained with (from its header), with its PD/action fields."""
    from catwalk_jax import env as env_lib

    def rebuild(default, values):
        if not isinstance(values, dict):
            return default
        changes = {}
        for f in dataclasses.fields(default):
            if f.name not in values:
                continue
            old, new = getattr(default, f.name), values[f.name]
            if dataclasses.is_dataclass(old):
                changes[f.name] = rebuild(old, new)
            elif isinstance(old, tuple):
                changes[f.name] = tuple(new)
            elif isinstance(old, (bool, int, float, str)) and isinstance(new, (bool, int, float)):
                changes[f.name] = type(old)(new)
        return dataclasses.replace(default, **changes)

    m = policy.meta
    cfg = rebuild(env_lib.EnvConfig(), m.get("env_config", {}))
    return dataclasses.replace(cfg, action_scale=m["action_scale"], action_clip=m["action_clip"],
                               kp=m["kp"], kd=m["kd"], control_dt=m["control_dt"])


@dataclasses.dataclass
class Scene:
    terrain_cfg: Any
    terrain_map: Any  # terrain.TerrainMap
    mj_model: Any
    ids: Any
    env_cfg: Any
    origin: np.ndarray  # [3] spawn tile origin
    level: int
    column: int
    stand_height: float
    foot_xy: np.ndarray  # [4, 2] default-pose feet, body frame
    foot_radius: float
    bounds: tuple[float, float, float, float]
    n_substeps: int
    mass: float


def build_scene(cfg: PlayConfig, policy: Policy) -> Scene:
    """Terrain map and C MuJoCo model; raises PlayError on a bad terrain or tile."""
    import jax

    from catwalk_jax import env as env_lib
    from catwalk_jax import model as go1
    from catwalk_jax import terrain as terrain_lib

    try:
        terrain_cfg = terrain_lib.preset(cfg.terrain, **dict(cfg.terrain_overrides))
    except (ValueError, TypeError) as err:
        raise PlayError(str(err).splitlines()[0]) from None
    tmap = terrain_lib.make_terrain(terrain_cfg, jax.random.key(cfg.seed))
    hfield = terrain_lib.hfield_spec(terrain_cfg)
    mj_model = go1.build_mj_model(hfield)
    go1.set_heights_mj(mj_model, hfield, np.asarray(tmap.heights))
    if cfg.solver_iterations is not None:
        mj_model.opt.iterations = cfg.solver_iterations
    ids = go1.model_ids(mj_model)
    if ids.joint_qpos != tuple(range(7, 19)) or list(mj_model.actuator_trnid[:, 0]) != list(
            mujoco_joint_ids(mj_model)):
        raise RuntimeError("Go1 model: joints/actuators are not in Unitree order")
    column = tmap.num_cols // 2 if cfg.column is None else cfg.column
    if not (0 <= cfg.level < tmap.num_levels and 0 <= column < tmap.num_cols):
        raise PlayError(f"tile level={cfg.level} column={column} outside the map "
                        f"({tmap.num_levels} levels, {tmap.num_cols} columns)")
    env_cfg = env_config_of(policy)
    timestep = float(mj_model.opt.timestep)
    n_sub = round(env_cfg.control_dt / timestep)
    if n_sub < 1 or abs(n_sub * timestep - env_cfg.control_dt) > 1e-9:
        raise PlayError(f"policy control_dt {env_cfg.control_dt} is not a multiple of {timestep}")
    foot_xy, stand, radius = env_lib._stance(mj_model, ids)  # the env's own spawn geometry
    (rx, ry), (cx, cy), margin = hfield.extent, hfield.center, env_cfg.bounds_margin
    return Scene(
        terrain_cfg=terrain_cfg, terrain_map=tmap, mj_model=mj_model, ids=ids, env_cfg=env_cfg,
        origin=np.asarray(terrain_lib.tile_origin(tmap, cfg.level, column)), level=cfg.level,
        column=column, stand_height=stand, foot_xy=np.asarray(foot_xy), foot_radius=radius,
        bounds=(cx - rx + margin, cx + rx - margin, cy - ry + margin, cy + ry - margin),
        n_substeps=n_sub, mass=float(mj_model.body_mass.sum()),
    )  # fmt: skip


def mujoco_joint_ids(mj_model) -> list[int]:
    from catwalk_jax import model as go1
    import mujoco

    return [mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in go1.JOINT_NAMES]


class _Kinematics(NamedTuple):
    """The mjx.Data fields sensing.sense reads, filled from C MuJoCo's MjData."""

    qpos: Any
    qvel: Any
    site_xpos: Any
    xpos: Any
    xmat: Any
    cvel: Any
    subtree_com: Any


def make_sensor(scene: Scene):
    """Jitted (TerrainMap, _Kinematics, tau [12], foot force [4]) -> sensing.Signals, as the env."""
    import jax
    import jax.numpy as jnp

    from catwalk_jax import sensing
    from catwalk_jax import terrain as terrain_lib

    ids, cfg, radius = scene.ids, scene.env_cfg, scene.foot_radius

    def sense(tmap, kin: _Kinematics, tau, force):
        sig = sensing.sense(kin, tmap, ids, (), tau, radius, cfg.foot_contact_tol,
                            cfg.collision_tol)  # fmt: skip
        yaw = sensing.quat_to_rpy(kin.qpos[3:7])[2]
        ground = terrain_lib.elevation_scan(tmap, kin.qpos[:3], yaw)
        contact = (force > sensing.CONTACT_FORCE) | (sig.foot_clearance < cfg.foot_contact_tol)
        return sig.replace(foot_force=force, foot_contact=contact,
                           base_height=jnp.nan_to_num(kin.qpos[2] - jnp.mean(ground)))

    return jax.jit(sense)


def _quat_to_mat(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


# ---------------------------------------------------------------------------------------------
# The C MuJoCo rollout.


class Runner:
    """One Go1 in C MuJoCo under the exported policy: `control_step(command)` = 0.02 s."""

    def __init__(self, scene: Scene, policy: Policy, yaw: float = 0.0):
        import mujoco

        self.mujoco, self.scene, self.policy, self.yaw = mujoco, scene, policy, yaw
        self.model = scene.mj_model
        self.data = mujoco.MjData(self.model)
        self.sensor = make_sensor(scene)
        self.foot_geoms = {g: i for i, g in enumerate(scene.ids.foot_geoms)}
        self.reset()

    def reset(self) -> None:
        """Spawn on the tile origin as env._spawn does (no offset, yaw `self.yaw`)."""
        from catwalk_jax import terrain as terrain_lib

        sc, d = self.scene, self.data
        self.mujoco.mj_resetData(self.model, d)
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        xy = sc.origin[:2]
        feet = sc.foot_xy @ np.array([[c, s], [-s, c]]) + xy
        pts = np.concatenate([feet, xy[None]]).astype(np.float32)
        ground = float(np.max(np.asarray(terrain_lib.height_at(sc.terrain_map, pts))))
        d.qpos[:3] = [xy[0], xy[1], ground + sc.stand_height + sc.env_cfg.spawn_clearance]
        d.qpos[3:7] = [math.cos(0.5 * self.yaw), 0.0, 0.0, math.sin(0.5 * self.yaw)]
        d.qpos[7:19] = self.policy.meta["default_pose"]
        self.mujoco.mj_forward(self.model, d)
        self.last_action = np.zeros(12)

    def observation(self, command) -> np.ndarray:
        """The env's policy observation [48] (noise-free) from qpos/qvel."""
        q, qd = self.data.qpos, self.data.qvel
        lin_vel = _quat_to_mat(q[3:7]).T @ qd[:3]
        return build_observation(self.policy.meta, lin_vel, qd[3:6], q[3:7], command, q[7:19],
                                 qd[6:18], self.last_action)  # fmt: skip

    def _foot_forces(self) -> np.ndarray:
        force, f6 = np.zeros(4), np.zeros(6)
        for i in range(self.data.ncon):
            con = self.data.contact[i]
            leg = self.foot_geoms.get(int(con.geom2), self.foot_geoms.get(int(con.geom1)))
            if leg is not None:
                self.mujoco.mj_contactForce(self.model, self.data, i, f6)
                force[leg] += f6[0]
        return force

    def control_step(self, command) -> tuple[dict, bool, bool]:
        """One policy call and n_substeps PD-controlled mj_step calls.

        Returns (signals as numpy dict, fell, out_of_bounds) of the step (before any respawn).
        """
        pol, d, sc = self.policy, self.data, self.scene
        action = pol.clip_action(pol.act(self.observation(command)))
        target = pol.joint_targets(action)
        tau = np.zeros(12)
        for _ in range(sc.n_substeps):
            tau = pol.pd_torques(target, d.qpos[7:19], d.qvel[6:18])
            d.ctrl[:] = tau
            self.mujoco.mj_step(self.model, d)
        self.last_action = action
        kin = _Kinematics(d.qpos, d.qvel, d.site_xpos, d.xpos, d.xmat.reshape(-1, 3, 3), d.cvel,
                          d.subtree_com)  # fmt: skip
        sig = self.sensor(sc.terrain_map, kin, tau, self._foot_forces())
        sig = {k: np.asarray(v) for k, v in dataclasses.asdict(sig).items()}
        return sig, self._fell(sig), self._out_of_bounds()

    def _fell(self, sig: dict) -> bool:
        """env._endings' termination: trunk (thigh) ground contact, tilt, exploding physics."""
        cfg, q, qd = self.scene.env_cfg, self.data.qpos, self.data.qvel
        ok = np.all(np.isfinite(q)) and np.all(np.isfinite(qd)) and np.abs(qd).max() < cfg.max_qvel
        contact = sig["body_contact"][0] or (
            cfg.terminate_on_thigh_contact and sig["body_contact"][1:5].any())
        tilt = -_quat_to_mat(q[3:7] / np.linalg.norm(q[3:7]))[2, 2] > cfg.tilt_gravity_z
        return bool(not ok or contact or tilt)

    def _out_of_bounds(self) -> bool:
        x, y = self.data.qpos[:2]
        x_lo, x_hi, y_lo, y_hi = self.scene.bounds
        return bool(x < x_lo or x > x_hi or y < y_lo or y > y_hi)


def rollout_mujoco(scene: Scene, policy: Policy, cfg: PlayConfig) -> dict:
    """Headless C MuJoCo run of `cfg.seconds`; returns steps (signals, flags), qpos, timing."""
    runner = Runner(scene, policy, cfg.yaw)
    n_steps = round(cfg.seconds / scene.env_cfg.control_dt)
    command = np.asarray(cfg.command, np.float64)
    steps, qpos = [], [runner.data.qpos.copy()]
    runner.control_step(command)  # compile the sensor before timing
    runner.reset()
    t0 = time.perf_counter()
    for _ in range(n_steps):
        sig, fell, out = runner.control_step(command)
        steps.append((sig, command.copy(), fell, out))
        qpos.append(runner.data.qpos.copy())
        if fell or out:
            runner.reset()
    wall = time.perf_counter() - t0
    return {"steps": steps, "qpos": np.asarray(qpos), "wall_s": wall, "control_steps": n_steps,
            "physics_steps": n_steps * scene.n_substeps}


# ---------------------------------------------------------------------------------------------
# Per-step signals -> GaitRecord -> metrics.


def gait_record(steps: list, dt: float, mass: float):
    """GaitRecord [T, N] from per-step (signals dict, command, fell, out): one column per episode.

    An episode ends at a fall or an exit from the field; the fall step is flagged `fell` and
    not `alive` (its posture is no longer walking data); padding is not alive.
    """
    from catwalk_jax.gait import GaitRecord

    episodes, current = [], []
    for step in steps:
        current.append(step)
        if step[2] or step[3]:
            episodes.append(current)
            current = []
    if current or not episodes:
        episodes.append(current)
    t_max, n = max(max(len(e) for e in episodes), 1), len(episodes)

    def field(fn, shape, dtype=np.float64):
        out = np.zeros((t_max, n, *shape), dtype)
        for j, ep in enumerate(episodes):
            for t, step in enumerate(ep):
                out[t, j] = fn(step)
        return out

    sig = lambda name: (lambda s: s[0][name])  # noqa: E731

    def yaw_rate(s):  # world z of the body angular velocity, from roll and pitch
        r, p = s[0]["rpy"][:2]
        return np.array([-math.sin(p), math.sin(r) * math.cos(p),
                         math.cos(r) * math.cos(p)]) @ s[0]["base_ang_vel"]

    return GaitRecord(
        contact=field(sig("foot_contact"), (4,), bool),
        contact_force=field(sig("foot_force"), (4,)),
        foot_pos=field(sig("foot_pos"), (4, 3)), foot_vel=field(sig("foot_vel"), (4, 3)),
        foot_clearance=field(sig("foot_clearance"), (4,)), base_pos=field(sig("base_pos"), (3,)),
        base_rpy=field(sig("rpy"), (3,)), base_height=field(sig("base_height"), ()),
        base_lin_vel=field(sig("base_lin_vel_yaw"), (3,)), yaw_rate=field(yaw_rate, ()),
        command=field(lambda s: s[1], (3,)), joint_torque=field(sig("joint_torque"), (12,)),
        joint_vel=field(sig("joint_vel"), (12,)),
        alive=field(lambda s: not s[2], (), bool), fell=field(lambda s: s[2], (), bool),
        mass=np.asarray(mass), dt=dt,
    )  # fmt: skip


def summarize(steps: list, dt: float, mass: float) -> dict:
    """gait.compute_metrics scalars (JSON-safe) plus the gait class shares as a dict."""
    from catwalk_jax import gait

    scalars = gait.json_safe(gait.compute_metrics(gait_record(steps, dt, mass)).scalars)
    shares = {g: scalars[f"gait_share_{g}"] for g in gait.GAITS}
    return {"falls": scalars["falls"], "track_err_xy": scalars["track_err_xy"],
            "track_err_yaw": scalars["track_err_yaw"], "gait_shares": shares, "scalars": scalars}


# ---------------------------------------------------------------------------------------------
# The same policy in MJX (env.py with evaluation params).


def rollout_mjx(scene: Scene, policy: Policy, cfg: PlayConfig) -> dict:
    """The env's own step (evaluation params, fixed command, same tile and spawn) under the
    policy's weights in JAX; returns steps in rollout_mujoco's format."""
    import jax
    import jax.numpy as jnp

    from catwalk_jax import env as env_lib
    from catwalk_jax import networks

    n_steps = round(cfg.seconds / scene.env_cfg.control_dt)
    env_cfg = dataclasses.replace(scene.env_cfg.evaluation(), curriculum=False,
                                  episode_length_s=cfg.seconds + 1.0)  # no time limit inside
    env = env_lib.make_env(env_cfg, scene.terrain_cfg, jax.random.key(cfg.seed),
                           terrain_map=scene.terrain_map)
    cmd = jnp.asarray(cfg.command, jnp.float32)
    params = env_lib.evaluation_params(env.params).replace(
        spawn_xy=jnp.float32(0.0), spawn_yaw=jnp.float32(0.0), init_base_vel=jnp.float32(0.0),
        command_ranges=jnp.stack([cmd, cmd], -1), standing_share=jnp.float32(0.0),
        min_lin_vel=jnp.float32(0.0),
    )  # fmt: skip
    w = [jnp.asarray(x, jnp.float32) for x in policy.weights]
    b = [jnp.asarray(x, jnp.float32) for x in policy.biases]
    mean, scale = jnp.asarray(policy.obs_mean, jnp.float32), jnp.asarray(
        policy.obs_std + policy.obs_eps, jnp.float32)
    act_fn = networks.ACTIVATIONS[policy.meta["activation"]]

    def act(obs):
        x = (obs - mean) / scale
        for i in range(len(w)):
            x = x @ w[i] + b[i]
            x = act_fn(x) if i < len(w) - 1 else x
        return x

    def body(state, _):
        nxt = env_lib.step(params, state, act(state.obs.policy))
        # signals and flags describe the step just taken, before the env's auto-reset
        return nxt, (nxt.signals, state.command, nxt.terminated, nxt.truncated)

    @jax.jit
    def run(key):
        state = env_lib.reset(params, key, jnp.int32(scene.column), jnp.int32(scene.level))
        return jax.lax.scan(body, state, None, length=n_steps)[1]

    t0 = time.perf_counter()
    sig, command, fell, out = jax.device_get(run(jax.random.key(cfg.seed)))
    wall = time.perf_counter() - t0
    sig = dataclasses.asdict(sig)
    steps = [({k: np.asarray(v[t]) for k, v in sig.items()}, np.asarray(command[t]),
              bool(fell[t]), bool(out[t])) for t in range(n_steps)]
    return {"steps": steps, "wall_s_with_compile": wall, "control_steps": n_steps}


def compare_table(c_metrics: dict, mjx_metrics: dict) -> str:
    """Side-by-side text table of the headline metrics and the gait class shares."""
    rows = [f"{'metric':<24}{'C MuJoCo':>12}{'MJX':>12}"]
    fmt = lambda v: f"{v:12.4g}" if isinstance(v, (int, float)) else f"{'n/a':>12}"  # noqa: E731
    for k in COMPARE_KEYS:
        rows.append(f"{k:<24}{fmt(c_metrics['scalars'].get(k))}{fmt(mjx_metrics['scalars'].get(k))}")
    for g, share in c_metrics["gait_shares"].items():
        rows.append(f"{'gait_share_' + g:<24}{fmt(share)}{fmt(mjx_metrics['gait_shares'][g])}")
    return "\n".join(rows)


# ---------------------------------------------------------------------------------------------
# Viewer.


def has_display() -> bool:
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def run_viewer(scene: Scene, policy: Policy, cfg: PlayConfig, seconds: float | None) -> dict:
    """mujoco.viewer.launch_passive in real time, keyboard velocity commands; until the window
    closes (or `seconds`). Returns rollout_mujoco's format."""
    import mujoco.viewer

    runner = Runner(scene, policy, cfg.yaw)
    command = np.asarray(cfg.command, np.float64)
    lo_hi = np.array([[-1.5, 1.5], [-1.0, 1.0], [-2.0, 2.0]])

    def key_callback(keycode: int) -> None:
        if keycode == GLFW_HOME:
            command[:] = 0.0
        elif keycode in GLFW_KEYS:
            i, delta = GLFW_KEYS[keycode]
            command[i] = np.clip(round(command[i] + delta, 3), *lo_hi[i])
        else:
            return
        print(f"command vx {command[0]:+.2f} vy {command[1]:+.2f} yaw {command[2]:+.2f}",
              flush=True)

    dt, steps = scene.env_cfg.control_dt, []
    limit = math.inf if seconds is None else round(seconds / dt)
    t0 = time.perf_counter()
    with mujoco.viewer.launch_passive(scene.mj_model, runner.data,
                                      key_callback=key_callback) as viewer:
        while viewer.is_running() and len(steps) < limit:
            tick = time.perf_counter()
            with viewer.lock():
                sig, fell, out = runner.control_step(command)
                if fell or out:
                    runner.reset()
            steps.append((sig, command.copy(), fell, out))
            viewer.sync()
            time.sleep(max(0.0, dt - (time.perf_counter() - tick)))
    return {"steps": steps, "qpos": None, "wall_s": time.perf_counter() - t0,
            "control_steps": len(steps), "physics_steps": len(steps) * scene.n_substeps}


# ---------------------------------------------------------------------------------------------
# Command line.


def _value(text: str) -> Any:
    if text.lower() in ("true", "false"):
        return text.lower() == "true"
    try:
        value = ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text
    return tuple(value) if isinstance(value, list) else value


def parse_args(argv: list[str]) -> PlayConfig:
    """key=value arguments -> PlayConfig; raises PlayError (one line) on bad input."""
    fields = {f.name: f for f in dataclasses.fields(PlayConfig)}
    values: dict[str, Any] = {}
    terrain: dict[str, Any] = {}
    for arg in argv:
        key, sep, text = arg.partition("=")
        if not sep:
            raise PlayError(f"argument {arg!r} is not of the form key=value")
        if key.startswith("terrain."):
            terrain[key[len("terrain."):]] = _value(text)
            continue
        if key not in fields or key == "terrain_overrides":
            allowed = [k for k in fields if k != "terrain_overrides"] + ["terrain.FIELD"]
            raise PlayError(f"unknown option {key!r}; allowed: {', '.join(allowed)}")
        values[key] = text
    if "policy" not in values:
        raise PlayError("policy=FILE is required (an exported policy.npz)")
    out: dict[str, Any] = {"policy": values.pop("policy"), "terrain_overrides": tuple(terrain.items())}
    try:
        for key, text in values.items():
            if key == "command":
                parts = [float(v) for v in text.split(",")]
                if len(parts) != 3 or not all(map(math.isfinite, parts)):
                    raise ValueError
                out[key] = tuple(parts)
            elif key in ("video", "viewer", "compare_mjx"):
                if text.lower() not in ("true", "false", "1", "0"):
                    raise ValueError
                out[key] = text.lower() in ("true", "1")
            elif key in ("level", "column", "seed", "video_every", "solver_iterations"):
                out[key] = int(text)
            elif key in ("seconds", "yaw"):
                out[key] = float(text)
            else:
                out[key] = text
    except ValueError:
        hint = " (vx,vy,yaw_rate)" if key == "command" else ""
        raise PlayError(f"bad value {key}={text!r}{hint}") from None
    cfg = PlayConfig(**out)
    if not (cfg.seconds > 0 and math.isfinite(cfg.seconds)):
        raise PlayError(f"seconds={cfg.seconds} must be > 0")
    if cfg.video_every < 1 or (cfg.solver_iterations is not None and cfg.solver_iterations < 1):
        raise PlayError("video_every and solver_iterations must be >= 1")
    return cfg


def load_policy(path: str) -> Policy:
    """Policy.load plus the checks that it fits this Go1 (raises PolicyFileError)."""
    from catwalk_jax import model as go1

    if not os.path.isfile(path):
        raise PolicyFileError(f"{path}: no such policy file")
    policy = Policy.load(path)
    if policy.meta.get("recurrent"):
        raise PolicyFileError(f"{path}: recurrent policies are not supported by play yet")
    if tuple(policy.meta["joint_names"]) != go1.JOINT_NAMES or policy.obs_size != 48:
        raise PolicyFileError(f"{path}: not a 48-observation Go1 policy in Unitree joint order")
    return policy


def play(cfg: PlayConfig) -> dict:
    """Runs what `cfg` asks for, writes the outputs, returns the metrics dict."""
    import mujoco

    policy = load_policy(cfg.policy)
    out = cfg.out or os.path.join(os.path.dirname(os.path.abspath(cfg.policy)), f"play_{cfg.terrain}")
    if cfg.viewer and not has_display():
        raise PlayError("viewer=true needs a display (DISPLAY/WAYLAND_DISPLAY is unset); "
                        "run headless without viewer=true")
    try:
        os.makedirs(out, exist_ok=True)
    except OSError as err:
        raise PlayError(f"cannot create out={out!r}: {err.strerror or err}") from None
    scene = build_scene(cfg, policy)
    dt = scene.env_cfg.control_dt
    if cfg.viewer:
        result = run_viewer(scene, policy, cfg, None)
    else:
        result = rollout_mujoco(scene, policy, cfg)
    metrics = summarize(result["steps"], dt, scene.mass)
    sim_s = result["control_steps"] * dt
    metrics = {
        "policy": os.path.abspath(cfg.policy), "simulator": f"mujoco {mujoco.__version__} (C)",
        "terrain": cfg.terrain, "terrain_overrides": dict(cfg.terrain_overrides),
        "tile": {"level": scene.level, "column": scene.column,
                 "origin": [float(x) for x in scene.origin]},
        "command": [float(c) for c in cfg.command], "control_dt": dt,
        "physics_dt": float(scene.mj_model.opt.timestep),
        "solver_iterations": int(scene.mj_model.opt.iterations),
        "control_steps": result["control_steps"], "physics_steps": result["physics_steps"],
        "sim_seconds": sim_s, "wall_s": round(result["wall_s"], 3),
        "realtime_factor": round(sim_s / result["wall_s"], 2) if result["wall_s"] > 0 else None,
        **metrics,
    }  # fmt: skip
    if cfg.video and result["qpos"] is not None:
        from catwalk_jax import video

        every = cfg.video_every
        labels = [f"{t * dt:5.2f} s  cmd {cfg.command[0]:+.2f} {cfg.command[1]:+.2f} "
                  f"{cfg.command[2]:+.2f}" for t in range(len(result["qpos"]))]
        path = video.render_video(os.path.join(out, "video.mp4"), scene.mj_model, result["qpos"],
                                  fps=1.0 / (dt * every), every=every, labels=labels)
        metrics["video"] = str(path)
    if cfg.compare_mjx:
        mjx_result = rollout_mjx(scene, policy, cfg)
        mjx_metrics = summarize(mjx_result["steps"], dt, scene.mass)
        print(compare_table(metrics, mjx_metrics), flush=True)
        with open(os.path.join(out, "compare.json"), "w") as f:
            json.dump({"mujoco_c": metrics, "mjx": mjx_metrics}, f, indent=1)
    with open(os.path.join(out, "metrics.json"), "w") as f:
        json.dump(metrics, f, indent=1)
    shares = ", ".join(f"{g} {v:.2f}" for g, v in metrics["gait_shares"].items() if v)
    print(f"{result['control_steps']} control steps ({sim_s:.2f} s sim) in {result['wall_s']:.2f} s"
          f"; falls {metrics['falls']:.0f}; track_err_xy {metrics['track_err_xy']}; gaits: "
          f"{shares or 'none classified'}; wrote {out}", flush=True)
    return metrics


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if any(a in ("-h", "--help") for a in argv):
        print(__doc__)
        return 0
    try:
        play(parse_args(argv))
    except (PlayError, PolicyFileError) as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_USAGE
    return 0


if __name__ == "__main__":
    sys.exit(main())
