"""The C MuJoCo side of play: the scene (the training env's build of the policy's terrain,
model and spawn tile), sensing and the policy's observation from MjData (the 48-d
proprioception, and for a privileged-scan policy the height scan after it, read off the
model's heightfield by deploy/height_scan.py), and the control loop
(`Runner`: one policy call per control_dt, the PD law at every mj_step; `run_loop`,
`run_viewer`). play.py is its command line; evaluate/robustness.py runs its loop on model
variants.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import time
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from catwalk_jax import cli
from catwalk_jax import terrain as terrain_lib
from catwalk_jax.deploy import depth_camera, height_scan, model_variants
from catwalk_jax.deploy import viewer as viewer_lib
from catwalk_jax.deploy.observation import build_observation
from catwalk_jax.deploy.policy import Policy
from catwalk_jax.deploy.policy_format import reads_height_scan
from catwalk_jax.deploy.terrain_rays import HeightGrid
from catwalk_jax.evaluate import rollout
from catwalk_jax.go1 import build as env_build
from catwalk_jax.go1 import sensing

DEFAULT_SECONDS = 20.0


class PlayError(cli.UsageError):
    """A user mistake on the command line; its message is one line."""


@dataclasses.dataclass(frozen=True)
class PlayConfig:
    policy: str
    terrain: str = "flat"
    terrain_overrides: tuple = ()  # ((TerrainConfig field, value), ...)
    seconds: float | None = None  # None: 20 s headless, until closed in the viewer
    out: str = ""  # "": runs/play/<policy name>-<terrain>
    overwrite: bool = False
    command: tuple = (0.5, 0.0, 0.0)
    level: int = 0
    column: int | None = None
    yaw: float = 0.0
    video: bool = True
    video_every: int = 2
    viewer: bool = False
    compare_mjx: bool = False
    seed: int = 0
    physics: str | None = None  # None: "training" with compare_mjx, else "accurate"
    solver_iterations: int | None = None  # None: the physics'
    settle_s: float | None = None  # None: the physics'


# ---------------------------------------------------------------------------------------------
# The scene: the training env's own build (terrain, models, ids, spawn geometry, bounds).


@dataclasses.dataclass
class Scene:
    env: env_build.Env  # rollout.make_eval_env: the policy's EnvConfig without noise/DR/pushes
    level: int
    column: int
    origin: np.ndarray  # [3] spawn tile origin

    @property
    def mj_model(self) -> mujoco.MjModel:
        return self.env.mj_model


def spawn_tile(cfg: PlayConfig) -> tuple[terrain_lib.TerrainConfig, int]:
    """The terrain config and the spawn column (None: the middle one), checked before anything
    is built; raises PlayError on a bad terrain field or a tile outside the map."""
    try:
        terrain_cfg = terrain_lib.preset(cfg.terrain, **dict(cfg.terrain_overrides))
    except (ValueError, TypeError) as err:
        raise PlayError(str(err).splitlines()[0]) from None
    num_cols = len(terrain_lib.column_names(terrain_cfg))
    column = num_cols // 2 if cfg.column is None else cfg.column
    if not (0 <= cfg.level < terrain_cfg.num_levels and 0 <= column < num_cols):
        raise PlayError(f"tile level={cfg.level} column={column} is outside the map "
                        f"({terrain_cfg.num_levels} levels, {num_cols} columns)")
    return terrain_cfg, column


def physics_settings(cfg: PlayConfig, model_iterations: int) -> tuple[int, float]:
    """(solver iterations, settle seconds) of the C run. "accurate": at least
    ACCURATE_SOLVER_ITERATIONS and a settled start; "training": the MJCF's (MJX) iterations and
    the policy acting from the drop, as in training; explicit keys win over both."""
    physics = cfg.physics or ("training" if cfg.compare_mjx else "accurate")
    if physics == "accurate":
        iterations = max(model_variants.ACCURATE_SOLVER_ITERATIONS, int(model_iterations))
        settle_s = model_variants.SETTLE_S
    else:
        iterations, settle_s = int(model_iterations), 0.0
    return (iterations if cfg.solver_iterations is None else cfg.solver_iterations,
            settle_s if cfg.settle_s is None else cfg.settle_s)


def build_scene(cfg: PlayConfig, policy: Policy) -> Scene:
    """The env (its C MuJoCo model from model.build, its map from terrain.make_terrain) and
    the spawn tile; raises PlayError on a bad terrain, tile or control period."""
    terrain_cfg, column = spawn_tile(cfg)
    try:
        env = rollout.make_eval_env(policy.meta, terrain_cfg, jax.random.key(cfg.seed),
                                    cfg.seconds or DEFAULT_SECONDS)  # fmt: skip
    except (ValueError, TypeError) as err:
        raise PlayError(str(err).splitlines()[0]) from None
    # The C model only; MJX keeps the trained setting.
    env.mj_model.opt.iterations = physics_settings(cfg, env.mj_model.opt.iterations)[0]
    origin = np.asarray(terrain_lib.tile_origin(env.terrain, cfg.level, column), np.float64)
    return Scene(env=env, level=cfg.level, column=column, origin=origin)


class _Kinematics(NamedTuple):
    """The mjx.Data fields that sensing.sense reads, filled from C MuJoCo's MjData."""

    qpos: Any
    qvel: Any
    site_xpos: Any
    xpos: Any
    xmat: Any
    cvel: Any
    subtree_com: Any


def make_sensor(env: env_build.Env):
    """Jitted (TerrainMap, _Kinematics, tau [12], foot force [4]) -> Signals, as env.step.

    MjData's kinematic fields after mj_step, like MJX's, are those of the step's forward pass.
    """
    st = env.static

    def sense(tmap, kin: _Kinematics, tau, force):
        sig = sensing.sense(kin, tmap, st.ids, (), tau, st.foot_radius, st.cfg.foot_contact_tol,
                            st.cfg.collision_tol)  # fmt: skip
        ground = terrain_lib.elevation_scan(tmap, kin.qpos[:3], sig.rpy[2])
        contact = (force > sensing.CONTACT_FORCE) | (sig.foot_clearance < st.cfg.foot_contact_tol)
        return sig.replace(foot_force=force, foot_contact=contact,
                           base_height=jnp.nan_to_num(kin.qpos[2] - jnp.mean(ground)))

    return jax.jit(sense)


def _quat_to_mat(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def observation(meta: dict, qpos, qvel, command, last_action,
                grid: HeightGrid | None = None) -> np.ndarray:
    """The env's noise-free policy observation [48] from MuJoCo qpos [19] and qvel [18]: the
    free joint's world-frame linear velocity turned into the body frame, its body-frame angular
    velocity as the gyro, gravity from the quaternion (sensing.base_frame's conventions).
    With a heightfield `grid` (a privileged-scan policy), [48 + 187]: the height scan after
    it, clipped to the header's obs_clip as the env clips its privileged observation."""
    qpos, qvel = np.asarray(qpos, np.float64), np.asarray(qvel, np.float64)
    lin_vel = _quat_to_mat(qpos[3:7]).T @ qvel[:3]
    obs = build_observation(meta, lin_vel, qvel[3:6], qpos[3:7], command, qpos[7:19],
                            qvel[6:18], last_action)  # fmt: skip
    if grid is None:
        return obs
    scan = height_scan.height_scan(meta, grid, qpos)
    clip = meta.get("obs_clip")
    return np.concatenate([obs, scan if clip is None else np.clip(scan, -clip, clip)])


# ---------------------------------------------------------------------------------------------
# The C MuJoCo rollout.


class Runner:
    """One Go1 in C MuJoCo under the exported policy; `control_step(command)` runs 0.02 s.

    `model` (default: the scene's) may be a variant of the scene's (model_variants.apply): the
    substep count follows its timestep. Each (re)spawn stands `settle_s` under PD at the
    default pose before the policy acts; actions take effect `latency_steps` control steps
    late. `sensor`: a make_sensor function to share (one compile for many runners).

    A recurrent policy (a VisionPolicy or its ONNX twin) keeps its GRU `state` across control
    steps, zeros at each (re)spawn; with a camera it reads `camera` (depth_camera.DepthCamera,
    the scene env's evaluation camera: the header's env_config.depth), whose episode starts
    when the policy's first step does (after the settling).
    """

    def __init__(self, scene: Scene, policy: Policy, yaw: float = 0.0, *,
                 model: mujoco.MjModel | None = None, settle_s: float = 0.0,
                 latency_steps: int = 0, sensor=None):  # fmt: skip
        self.scene, self.policy, self.yaw, self.settle_s = scene, policy, yaw, settle_s
        self.static = scene.env.static  # ids, spawn geometry, bounds, EnvConfig
        self.model = scene.mj_model if model is None else model
        self.data = mujoco.MjData(self.model)
        self.n_substeps = substeps(self.static.cfg.control_dt, self.model.opt.timestep)
        self.delay = model_variants.ActionDelay(latency_steps)
        self.sensor = make_sensor(scene.env) if sensor is None else sensor
        self.foot_of_geom = {g: i for i, g in enumerate(self.static.ids.foot_geoms)}
        self.recurrent = bool(policy.meta.get("recurrent"))
        self.camera = make_camera(scene, policy, self.model)
        # A privileged-scan policy reads the ground under it off the model's heightfield.
        self.grid = (HeightGrid.from_model(self.model, self.static.ids.terrain_geom)
                     if reads_height_scan(policy.meta) else None)  # fmt: skip
        self.state = None  # the GRU state of a recurrent policy
        self.reset()

    def reset(self) -> None:
        """Spawn on the tile origin as go1/episode.py spawns (without its random offset and yaw)."""
        st, d, yaw, xy = self.static, self.data, self.yaw, self.scene.origin[:2]
        mujoco.mj_resetData(self.model, d)
        rot = np.array([[math.cos(yaw), math.sin(yaw)], [-math.sin(yaw), math.cos(yaw)]])
        feet = np.asarray(st.foot_xy_body) @ rot + xy
        ground = np.max(np.asarray(terrain_lib.height_at(self.scene.env.terrain,
                                                         np.vstack([feet, xy]))))  # fmt: skip
        d.qpos[:3] = [xy[0], xy[1], ground + st.stand_height + st.cfg.spawn_clearance]
        d.qpos[3:7] = [math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw)]
        d.qpos[7:19] = self.policy.meta["default_pose"]
        mujoco.mj_forward(self.model, d)
        self.last_action = np.zeros(12)
        self.delay.reset()
        self._settle()
        if self.recurrent:
            self.state = self.policy.initial_state()
        if self.camera is not None:
            self.camera.reset(d.qpos)

    def _settle(self) -> None:
        """settle_s of the PD law holding the default pose (action 0), the policy not called."""
        target = self.policy.joint_targets(np.zeros(12))
        n = round(self.settle_s / self.static.cfg.control_dt) * self.n_substeps
        for _ in range(n):
            self.data.ctrl[:] = self.policy.pd_torques(target, self.data.qpos[7:19],
                                                       self.data.qvel[6:18])  # fmt: skip
            mujoco.mj_step(self.model, self.data)

    def _foot_forces(self) -> np.ndarray:
        force, f6 = np.zeros(4), np.zeros(6)
        for i in range(self.data.ncon):
            con = self.data.contact[i]
            leg = self.foot_of_geom.get(int(con.geom2), self.foot_of_geom.get(int(con.geom1)))
            if leg is not None:
                mujoco.mj_contactForce(self.model, self.data, i, f6)
                force[leg] += f6[0]
        return force

    def control_step(self, command) -> tuple[dict, bool, bool]:
        """One policy call, then n_substeps mj_step calls with the PD law recomputed at each.

        Returns (signals dict of the step, fell, out of bounds); the caller respawns.
        """
        pol, d = self.policy, self.data
        obs = observation(pol.meta, d.qpos, d.qvel, command, self.last_action, self.grid)
        action = pol.clip_action(self._act(obs))
        target = pol.joint_targets(self.delay.push(action))  # the observation keeps `action`
        for _ in range(self.n_substeps):
            tau = pol.pd_torques(target, d.qpos[7:19], d.qvel[6:18])
            d.ctrl[:] = tau
            mujoco.mj_step(self.model, d)
        self.last_action = action
        if self.camera is not None:
            self.camera.step(d.qpos)
        kin = _Kinematics(d.qpos, d.qvel, d.site_xpos, d.xpos, d.xmat.reshape(-1, 3, 3), d.cvel,
                          d.subtree_com)  # fmt: skip
        sig = self.sensor(self.scene.env.terrain, kin, tau, self._foot_forces())
        sig = {k: np.asarray(v) for k, v in dataclasses.asdict(sig).items()}
        return sig, self._fell(sig), self._out_of_bounds()

    def _act(self, obs: np.ndarray) -> np.ndarray:
        """The policy's action for obs [48] ([235] with the scan); a recurrent one also reads
        the camera's frame and carries its state on."""
        if not self.recurrent:
            return self.policy.act(obs)
        frame = None if self.camera is None else self.camera.observed
        self.state, action = self.policy.step(self.state, obs, frame)
        return action

    def _fell(self, sig: dict) -> bool:
        """env._endings' termination: trunk (thigh) ground contact, tilt, exploding physics."""
        cfg, q, qd = self.static.cfg, self.data.qpos, self.data.qvel
        ok = np.all(np.isfinite(q)) and np.all(np.isfinite(qd)) and np.abs(qd).max() < cfg.max_qvel
        contact = sig["body_contact"][0] or (
            cfg.terminate_on_thigh_contact and sig["body_contact"][1:5].any())
        tilt = -_quat_to_mat(q[3:7])[2, 2] > cfg.tilt_gravity_z  # body-frame gravity z
        return bool(not ok or contact or tilt)

    def _out_of_bounds(self) -> bool:
        (x, y), (x_lo, x_hi, y_lo, y_hi) = self.data.qpos[:2], self.static.bounds
        return bool(x < x_lo or x > x_hi or y < y_lo or y > y_hi)


def make_camera(scene: Scene, policy: Policy, model: mujoco.MjModel | None = None):
    """The depth camera a policy reads in `model` (default the scene's): the scene env's
    (evaluation) camera on its terrain geom; None for a policy without camera. Raises
    PlayError when the env's camera does not give the policy's image size."""
    if not (policy.meta.get("recurrent") and policy.meta.get("use_depth")):
        return None
    cfg, shape = scene.env.cfg.depth, tuple(policy.meta["depth_shape"])
    if cfg is None or tuple(cfg.shape) != shape:
        raise PlayError(f"the policy reads {shape} depth images, its env's camera gives "
                        f"{'none' if cfg is None else tuple(cfg.shape)}")  # fmt: skip
    model = scene.mj_model if model is None else model
    return depth_camera.DepthCamera(cfg, model, scene.env.static.ids.terrain_geom)


def substeps(control_dt: float, timestep: float) -> int:
    """Physics steps per control step; ValueError when the timestep does not divide it."""
    n = round(control_dt / timestep)
    if n < 1 or abs(n * timestep - control_dt) > 1e-9:
        raise ValueError(f"control_dt {control_dt} is not a multiple of timestep {timestep}")
    return n


def run_loop(runner: Runner, command: np.ndarray, n_steps: float, viewer=None,
             progress: Callable[[int, int], None] | None = None) -> dict:
    """Control steps until n_steps (or the viewer window closes; then in real time).

    Returns {"steps": [(signals, command, fell, out)], "qpos" [T+1, 19], "wall_s" (the loop
    alone), "control_steps", "physics_steps"}; `command` may change in place (keyboard).
    `progress(steps done, falls so far)` is called after each step.
    """
    runner.control_step(command)  # compiles the sensor outside the timing
    runner.reset()
    steps, qpos, t0, falls = [], [runner.data.qpos.copy()], time.perf_counter(), 0
    while len(steps) < n_steps and (viewer is None or viewer.is_running()):
        tick = time.perf_counter()
        with viewer.lock() if viewer is not None else contextlib.nullcontext():
            sig, fell, out = runner.control_step(command)
            qpos.append(runner.data.qpos.copy())
            if fell or out:
                runner.reset()
        steps.append((sig, command.copy(), fell, out))
        falls += fell
        if progress is not None:
            progress(len(steps), falls)
        if viewer is not None:
            viewer.sync()
            time.sleep(max(0.0, runner.static.cfg.control_dt - (time.perf_counter() - tick)))
    n = len(steps)
    return {"steps": steps, "qpos": np.asarray(qpos), "wall_s": time.perf_counter() - t0,
            "control_steps": n, "physics_steps": n * runner.n_substeps}


# ---------------------------------------------------------------------------------------------
# The viewer (keys and video: viewer.py).


def run_viewer(runner: Runner, command: np.ndarray, n_steps: float = math.inf) -> dict:
    """mujoco.viewer.launch_passive in real time with keyboard velocity commands, until the
    window closes (or n_steps); returns run_loop's dict."""
    import mujoco.viewer

    def key_callback(keycode: int) -> None:  # runs on the viewer's thread
        if viewer_lib.apply_key(command, keycode):
            print(f"command vx {command[0]:+.2f} vy {command[1]:+.2f} yaw {command[2]:+.2f}",
                  flush=True)

    with mujoco.viewer.launch_passive(runner.model, runner.data,
                                      key_callback=key_callback) as viewer:  # fmt: skip
        return run_loop(runner, command, n_steps, viewer)
