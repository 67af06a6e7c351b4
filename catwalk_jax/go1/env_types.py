"""The Go1 env's types: its config, static facts, parameters and state (functions: env.py).

`EnvConfig` is what experiments and the command line set (config.py wraps it in OmegaConf);
all of it is frozen and hashable. When the env is built, every value that can change without a
recompile is copied into an `EnvParams` leaf; shapes, ids and flags stay in `EnvStatic`.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
from flax import struct

from catwalk_jax import terrain as terrain_lib
from catwalk_jax._mjx import mjx
from catwalk_jax.go1 import model as go1
from catwalk_jax.go1 import randomization as dr_lib
from catwalk_jax.go1 import rewards as rw
from catwalk_jax.go1.sensing import Signals
from catwalk_jax.rl.contract import Observation
from catwalk_jax.vision.depth import DepthConfig

POLICY_DIM = 48
NUM_SCAN = 187
EXTRA_DIM = 4 + 4 + dr_lib.DOMAIN_RAND_DIM  # privileged extras: contact, clearance, DR

METRIC_FLAGS = (
    "terminate/contact",
    "terminate/tilt",
    "terminate/non_finite",
    "truncate/time_limit",
    "truncate/out_of_bounds",
    "push",
)


@dataclasses.dataclass(frozen=True)
class CommandConfig:
    """Velocity commands: ranges (low, high), resampling and standing share."""

    lin_vel_x: tuple[float, float] = (-1.0, 1.0)  # m/s, body frame
    lin_vel_y: tuple[float, float] = (-1.0, 1.0)  # m/s
    yaw_rate: tuple[float, float] = (-1.0, 1.0)  # rad/s
    resample_s: float = 10.0
    standing_share: float = 0.1  # share of zero commands
    min_lin_vel: float = 0.2  # xy commands with a smaller norm are set to zero (legged_gym)
    # Heading commands (legged_gym's rough-terrain default): a target heading U(-pi, pi) is
    # sampled with each command and the yaw-rate command becomes, at every step,
    # clip(heading_stiffness * wrap(target - yaw), yaw_rate). Robots then walk straight lines,
    # which the distance-based terrain curriculum needs: a sampled yaw rate of 0.5 rad/s at
    # 0.7 m/s traces a circle of 1.4 m radius that never leaves its tile.
    heading_command: bool = False
    heading_stiffness: float = 0.5


@dataclasses.dataclass(frozen=True)
class NoiseConfig:
    """Uniform policy-observation noise U(-level*scale, level*scale), SI units."""

    level: float = 1.0
    lin_vel: float = 0.1
    ang_vel: float = 0.2
    gravity: float = 0.05
    joint_pos: float = 0.01
    joint_vel: float = 1.5


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """Go1 env settings. Shapes, flags and timing are static; values become `EnvParams`."""

    control_dt: float = 0.02
    # physics step, s (None: the MJCF's 0.004); evaluation checks a gait at a 4x smaller one
    physics_dt: float | None = None
    episode_length_s: float = 20.0
    action_scale: float = 0.25
    action_clip: float = 10.0
    kp: float = 30.0
    kd: float = 0.5
    commands: CommandConfig = dataclasses.field(default_factory=CommandConfig)
    noise: NoiseConfig = dataclasses.field(default_factory=NoiseConfig)
    reward_weights: rw.RewardWeights = dataclasses.field(default_factory=rw.RewardWeights)
    tracking_sigma: float = 0.25
    base_height_target: float = 0.31
    swing_time_target: float = 0.2  # s (the `short_swing` gait term)
    impact_height: float = 0.03  # m (the `foot_impact` gait term)
    swing_height_target: float = 0.06  # m (the `swing_height` gait term)
    landing_time: float = 0.04  # s, shortest time to contact (the `landing_speed` gait term)
    randomization: dr_lib.RandomizationConfig = dataclasses.field(
        default_factory=dr_lib.RandomizationConfig
    )
    spawn_xy: float = 0.6  # half-width of the uniform xy offset; keeps the feet on the 2 m platform
    spawn_yaw: float = math.pi
    spawn_clearance: float = 0.02  # feet start this far above the highest ground below them
    init_base_vel: float = 0.0  # half-width of the uniform initial base velocity (6-dof)
    curriculum: bool = True
    max_init_level: int = 5
    scan_clip: tuple[float, float] = (-1.0, 1.0)
    obs_clip: float = 100.0
    privileged_extras: bool = False
    terminate_on_thigh_contact: bool = True
    tilt_gravity_z: float = -0.5  # terminate when body-frame gravity z rises above this
    max_qvel: float = 100.0  # |qvel| beyond this counts as exploding physics
    foot_contact_tol: float = 0.005  # foot in contact: sphere bottom < ground + tol, m
    collision_tol: float = 0.0  # body point in contact: point - radius < ground + tol, m
    bounds_margin: float = 1.0  # truncate this close to the field's edge (<= border / 2), m
    autoreset_forward: bool = False
    unroll_substeps: bool = False  # unroll the substep loop (a GPU tuning knob)
    depth: DepthConfig | None = None  # the front depth camera (depth.py); None: blind

    def evaluation(self) -> EnvConfig:
        """No noise, no randomization, no pushes (statically removed): the nominal robot."""
        one = (1.0, 1.0)
        no_dr = dataclasses.replace(
            self.randomization, friction=False, added_mass=False, com_offset=False,
            friction_range=one, added_mass_range=(0.0, 0.0), com_offset_range=0.0,
            motor_strength_range=one, kp_scale_range=one, kd_scale_range=one, push_vel_xy=0.0,
            damping=False, frictionloss=False, armature=False, contact_softness=False,
            torque_limit=False, latency=False,
        )  # fmt: skip
        return dataclasses.replace(
            self, noise=dataclasses.replace(self.noise, level=0.0), randomization=no_dr,
            depth=None if self.depth is None else self.depth.evaluation(),
            # evaluation holds the commanded yaw rate fixed
            commands=dataclasses.replace(self.commands, heading_command=False),
        )  # fmt: skip

    def validate(self) -> EnvConfig:
        """Raises ValueError (one line) on values no env can be built from; returns self."""
        r = self.randomization
        checks = [
            (
                self.control_dt > 0 and self.episode_length_s >= self.control_dt,
                "control_dt must be > 0 and episode_length_s >= control_dt",
            ),
            (
                self.physics_dt is None or (
                    0 < self.physics_dt <= self.control_dt
                    and abs(round(self.control_dt / self.physics_dt) * self.physics_dt
                            - self.control_dt) < 1e-9),
                f"physics_dt={self.physics_dt} must divide control_dt={self.control_dt}",
            ),
            (self.action_scale > 0 and self.action_clip > 0, "action_scale, action_clip > 0"),
            (self.kp >= 0 and self.kd >= 0, "kp and kd must be >= 0"),
            (self.commands.resample_s > 0, "commands.resample_s must be > 0"),
            (0.0 <= self.commands.standing_share <= 1.0, "commands.standing_share in [0, 1]"),
            (self.commands.heading_stiffness > 0, "commands.heading_stiffness must be > 0"),
            (self.max_init_level >= 0, "max_init_level must be >= 0"),
            (self.scan_clip[0] < self.scan_clip[1], "scan_clip must be (low, high)"),
            (-1.0 <= self.tilt_gravity_z <= 1.0, "tilt_gravity_z in [-1, 1]"),
            (self.swing_time_target >= 0,
             f"swing_time_target={self.swing_time_target} must be >= 0"),
            (self.impact_height >= 0, f"impact_height={self.impact_height} must be >= 0"),
            (self.landing_time > 0, f"landing_time={self.landing_time} must be > 0"),
            (
                len(r.latency_probs) == dr_lib.MAX_LATENCY_STEPS + 1
                and min(r.latency_probs) >= 0 and sum(r.latency_probs) > 0,
                "randomization.latency_probs: 3 probabilities >= 0 of 0, 1, 2 steps",
            ),
        ]
        for lo_hi, name in [
            (r.damping_range, "damping_range"),
            (r.frictionloss_range, "frictionloss_range"),
            (r.armature_scale_range, "armature_scale_range"),
            (r.contact_timeconst_range, "contact_timeconst_range"),
            (r.torque_limit_scale_range, "torque_limit_scale_range"),
        ]:
            checks.append((len(lo_hi) == 2 and 0 <= lo_hi[0] <= lo_hi[1],
                           f"randomization.{name}: (lo, hi), 0 <= lo <= hi"))  # fmt: skip
        for lo_hi, name in [
            (self.commands.lin_vel_x, "lin_vel_x"),
            (self.commands.lin_vel_y, "lin_vel_y"),
            (self.commands.yaw_rate, "yaw_rate"),
        ]:
            checks.append((len(lo_hi) == 2 and lo_hi[0] <= lo_hi[1], f"commands.{name}: (lo, hi)"))
        for ok, message in checks:
            if not ok:
                raise ValueError(f"env config: {message}")
        if self.depth is not None:
            self.depth.validate()
        return self

    @property
    def critic_dim(self) -> int:
        return POLICY_DIM + NUM_SCAN + (EXTRA_DIM if self.privileged_extras else 0)


@dataclasses.dataclass(frozen=True)
class EnvStatic:
    """Hashable static facts: the config, ids, timing, geometry constants (host values)."""

    cfg: EnvConfig
    ids: go1.ModelIds
    hfield: go1.HFieldSpec
    n_substeps: int
    episode_steps: int
    resample_steps: int
    num_levels: int
    num_cols: int
    foot_radius: float
    stand_height: float  # trunk origin above flat ground in the default pose, m
    foot_xy_body: tuple[tuple[float, float], ...]  # [4, 2] default-pose feet, body frame
    bounds: tuple[float, float, float, float]  # x_lo, x_hi, y_lo, y_hi of the base, m
    contact_rows: tuple[tuple[int, ...], ...]  # [ncon, rows] efc rows of each contact


@struct.dataclass
class EnvParams:
    """Dynamic parameters (pytree leaves) plus the static facts."""

    model: mjx.Model
    data0: mjx.Data
    terrain: terrain_lib.TerrainMap
    weights: dict[str, jax.Array]
    reward_shape: rw.RewardShape
    default_pose: jax.Array  # [12]
    torque_limits: jax.Array  # [12]
    action_scale: jax.Array
    kp: jax.Array
    kd: jax.Array
    command_ranges: jax.Array  # [3, 2]
    standing_share: jax.Array
    min_lin_vel: jax.Array
    noise_scale: jax.Array  # [48]
    rand: dr_lib.RandomizationParams
    spawn_xy: jax.Array
    spawn_yaw: jax.Array
    init_base_vel: jax.Array
    max_init_level: jax.Array
    tilt_gravity_z: jax.Array
    max_qvel: jax.Array
    static: EnvStatic = struct.field(pytree_node=False)


@struct.dataclass
class EnvState:
    """One env's state (add a leading batch axis under vmap).

    Attributes:
      data: MJX physics data.
      obs, final_obs: Observation (final_obs: before any auto-reset, for bootstrapping).
      reward: []. terminated, truncated: [] bool (kept apart; truncated excludes terminated).
      command: [3] vx, vy, yaw rate. last_action, last_last_action: [12] clipped actions.
      feet_air_time: [4] s since lift-off. last_contact: [4] bool.
      level, column: [] int32 curriculum row and terrain column. origin: [3] tile origin.
      commanded_distance: [] m of commanded xy travel so far this episode.
      step_count: [] int32 control steps this episode. next_push: [] int32 step of next push.
      rand: this episode's DomainRand. key: PRNG key.
      metrics: per-step scalars: reward/<term>, terrain/level, terminate/*, truncate/*, push.
      signals: Signals of the last step.
      camera: depth.CameraState of the depth camera (frames [latency + 1, H, W]); None when
        blind, so the blind state has no extra leaves.
      heading: [] target heading (rad, world yaw) of a heading command, NaN for a standing
        command; None unless `commands.heading_command`.
    """

    data: mjx.Data
    obs: Observation
    final_obs: Observation
    reward: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    command: jax.Array
    last_action: jax.Array
    last_last_action: jax.Array
    feet_air_time: jax.Array
    last_contact: jax.Array
    level: jax.Array
    column: jax.Array
    origin: jax.Array
    commanded_distance: jax.Array
    step_count: jax.Array
    next_push: jax.Array
    rand: dr_lib.DomainRand
    key: jax.Array
    metrics: dict[str, jax.Array]
    signals: Signals
    camera: Any = None
    heading: Any = None
