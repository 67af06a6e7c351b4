"""Every number of a training config checked in one place: its type, finiteness, size, range.

OmegaConf checks the declared types of typed fields, but not PPOHyper's leaves (typed Any, so
sweeps can vmap them) nor the terrain section's optional fields, and it lets `nan`, `inf` and
1e40 through a float. Those values would pass and break later: a NaN learning rate poisons
the first update, a 1e40 overflows float32 on the device. `check(train_config)` walks the
config's dataclasses with their declared types and raises ConfigError (one line: the dotted
key, the value, what is allowed) on the first number that is not a finite int/float within
the range RANGES gives its key, or flag that is not a bool. Relations between fields stay with
the configs' `validate`.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from typing import Any

import numpy as np

from catwalk_jax import terrain as terrain_lib
from catwalk_jax.cli import Range

# Numbers reach the device as float32/int32; beyond these they overflow or wrap there.
FLOAT_MAX = float(np.finfo(np.float32).max)
INT_MAX = int(np.iinfo(np.int32).max)

POSITIVE, NON_NEGATIVE, AT_LEAST_1 = Range(0, lo_open=True), Range(0), Range(1)
UNIT = Range(0, 1)

# Allowed ranges by dotted key; a tuple's elements are each checked against its key's range.
RANGES: dict[str, Range] = {
    "seed": NON_NEGATIVE,
    "num_seeds": AT_LEAST_1,
    "num_devices": NON_NEGATIVE,
    "iterations": AT_LEAST_1,
    "chunk_iterations": AT_LEAST_1,
    "checkpoint_every": NON_NEGATIVE,
    "export_every": NON_NEGATIVE,
    "time_limit_min": NON_NEGATIVE,
    "eval_episodes": AT_LEAST_1,
    "eval_seconds": POSITIVE,
    "elegance_every": NON_NEGATIVE,
    "elegance_episodes": AT_LEAST_1,
    "elegance_seconds": POSITIVE,
    "elegance_min_tracking": UNIT,
    "ppo.num_envs": AT_LEAST_1,
    "ppo.unroll_length": AT_LEAST_1,
    "ppo.num_minibatches": AT_LEAST_1,
    "ppo.num_epochs": AT_LEAST_1,
    "ppo.actor_hidden_sizes": AT_LEAST_1,
    "ppo.critic_hidden_sizes": AT_LEAST_1,
    "ppo.init_std": POSITIVE,
    "ppo.normalizer_until": AT_LEAST_1,
    "ppo.normalizer_eps": POSITIVE,
    "ppo.critic_warmup_iterations": NON_NEGATIVE,
    "ppo.vision.conv_channels": AT_LEAST_1,
    "ppo.vision.conv_kernels": AT_LEAST_1,
    "ppo.vision.conv_strides": AT_LEAST_1,
    "ppo.vision.encoder_hidden_sizes": AT_LEAST_1,
    "ppo.vision.latent_size": AT_LEAST_1,
    "ppo.vision.gru_size": AT_LEAST_1,
    "ppo.vision.head_hidden_sizes": AT_LEAST_1,
    "ppo.vision.estimator_hidden_sizes": AT_LEAST_1,
    "ppo.vision.estimator_slices": NON_NEGATIVE,
    "ppo.vision.depth_range": NON_NEGATIVE,
    "hyper.learning_rate": POSITIVE,
    "hyper.clip_eps": POSITIVE,
    "hyper.entropy_coef": NON_NEGATIVE,
    "hyper.value_coef": NON_NEGATIVE,
    "hyper.gamma": UNIT,
    "hyper.gae_lambda": UNIT,
    "hyper.desired_kl": POSITIVE,
    "hyper.max_grad_norm": POSITIVE,
    "hyper.min_lr": POSITIVE,
    "hyper.max_lr": POSITIVE,
    "hyper.estimator_coef": NON_NEGATIVE,
    "hyper.mirror_loss_coef": NON_NEGATIVE,
    "distill.beta": UNIT,
    "distill.beta_iterations": NON_NEGATIVE,
    "env.control_dt": POSITIVE,
    "env.physics_dt": POSITIVE,
    "env.episode_length_s": POSITIVE,
    "env.action_scale": POSITIVE,
    "env.action_clip": POSITIVE,
    "env.kp": NON_NEGATIVE,
    "env.kd": NON_NEGATIVE,
    "env.commands.resample_s": POSITIVE,
    "env.commands.standing_share": UNIT,
    "env.commands.min_lin_vel": NON_NEGATIVE,
    "env.commands.heading_stiffness": POSITIVE,
    "env.noise.level": NON_NEGATIVE,
    "env.noise.lin_vel": NON_NEGATIVE,
    "env.noise.ang_vel": NON_NEGATIVE,
    "env.noise.gravity": NON_NEGATIVE,
    "env.noise.joint_pos": NON_NEGATIVE,
    "env.noise.joint_vel": NON_NEGATIVE,
    "env.tracking_sigma": POSITIVE,
    "env.randomization.friction_range": NON_NEGATIVE,
    "env.randomization.com_offset_range": NON_NEGATIVE,
    "env.randomization.motor_strength_range": NON_NEGATIVE,
    "env.randomization.kp_scale_range": NON_NEGATIVE,
    "env.randomization.kd_scale_range": NON_NEGATIVE,
    "env.randomization.push_interval_s": POSITIVE,
    "env.randomization.push_vel_xy": NON_NEGATIVE,
    "env.randomization.damping_range": NON_NEGATIVE,
    "env.randomization.frictionloss_range": NON_NEGATIVE,
    "env.randomization.armature_scale_range": NON_NEGATIVE,
    "env.randomization.contact_timeconst_range": POSITIVE,
    "env.randomization.torque_limit_scale_range": POSITIVE,
    "env.randomization.latency_probs": UNIT,
    "env.spawn_xy": NON_NEGATIVE,
    "env.spawn_yaw": NON_NEGATIVE,
    "env.spawn_clearance": NON_NEGATIVE,
    "env.init_base_vel": NON_NEGATIVE,
    "env.max_init_level": NON_NEGATIVE,
    "env.obs_clip": POSITIVE,
    "env.tilt_gravity_z": Range(-1, 1),
    "env.max_qvel": POSITIVE,
    "env.foot_contact_tol": NON_NEGATIVE,
    "env.collision_tol": NON_NEGATIVE,
    "env.bounds_margin": NON_NEGATIVE,
    "env.depth.width": AT_LEAST_1,
    "env.depth.height": AT_LEAST_1,
    "env.depth.fov_y": Range(0, 180, lo_open=True, hi_open=True),
    "env.depth.min_range": POSITIVE,
    "env.depth.max_range": POSITIVE,
    "env.depth.march_steps": AT_LEAST_1,
    "env.depth.refine_steps": NON_NEGATIVE,
    "env.depth.update_every": AT_LEAST_1,
    "env.depth.noise_std": NON_NEGATIVE,
    "env.depth.dropout_prob": UNIT,
    "env.depth.latency_steps": NON_NEGATIVE,
    "terrain.columns": NON_NEGATIVE,  # the shares of the (type, share) pairs
    "terrain.num_cols": AT_LEAST_1,
    "terrain.num_levels": AT_LEAST_1,
    "terrain.difficulty_range": UNIT,
    "terrain.tile_size": POSITIVE,
    "terrain.cell_size": POSITIVE,
    "terrain.border": NON_NEGATIVE,
    "terrain.platform_size": NON_NEGATIVE,
    "terrain.step_width": POSITIVE,
    "terrain.rail_width": POSITIVE,
    "terrain.rail_spacing": POSITIVE,
    "terrain.rough_spacing": POSITIVE,
    "terrain.rough_slope_noise": NON_NEGATIVE,
    "terrain.spike_spacing": POSITIVE,
    "terrain.spike_density": UNIT,
    "terrain.wavelength": POSITIVE,
    "terrain.shaped_density": NON_NEGATIVE,
    "terrain.obstacle_density": NON_NEGATIVE,
}


class NumberError(ValueError):
    """A config number of the wrong type, not finite, too large or out of its range."""


def _describe(kind: type, allowed: Range | None) -> str:
    what = "an integer" if kind is int else "a number"
    return what if allowed is None else f"{what} {allowed}"


def check_number(key: str, value: Any, kind: type) -> None:
    """One scalar: a real int (or, for `float`, any real number), finite, within float32/int32
    and within RANGES[key]. Raises NumberError naming the key, the value and what is allowed."""
    allowed = RANGES.get(key)
    describe = _describe(kind, allowed)
    if isinstance(value, (list, tuple, dict)):
        raise NumberError(f"{key}={value!r} is a {type(value).__name__}; allowed: {describe}")
    is_real = isinstance(value, (int, float)) and not isinstance(value, bool)
    if not is_real or (kind is int and not isinstance(value, int)):
        raise NumberError(f"{key}={value!r} is not {_describe(kind, None)}; allowed: {describe}")
    if not math.isfinite(value):
        raise NumberError(f"{key}={value} is not finite; allowed: {describe}")
    limit = INT_MAX if kind is int else FLOAT_MAX
    if abs(value) > limit:
        dtype, most = ("int32", f"{limit}") if kind is int else ("float32", f"{limit:.3g}")
        raise NumberError(f"{key}={value!r} is too large for the device's {dtype}; allowed: "
                          f"{describe}, at most {most} in size")
    if allowed is not None and not allowed.contains(value):
        raise NumberError(f"{key}={value!r} must be {allowed}")


def _strip_optional(hint: Any) -> Any:
    args = typing.get_args(hint)
    if typing.get_origin(hint) in (typing.Union, types.UnionType) and type(None) in args:
        rest = [a for a in args if a is not type(None)]
        return rest[0] if len(rest) == 1 else Any
    return hint


def _check_value(key: str, value: Any, hint: Any, default: Any) -> None:
    """`value` against its declared type `hint`; `Any` with a number default means a number."""
    hint = _strip_optional(hint)
    if value is None:
        return  # None is allowed exactly where the type says Optional (OmegaConf checks it)
    if hint is Any:
        if isinstance(default, (int, float)) and not isinstance(default, bool):
            check_number(key, value, float)
        return
    if dataclasses.is_dataclass(hint):
        check(value, key)
        return
    if hint is bool and not isinstance(value, bool):  # the terrain section's flags are Any
        raise NumberError(f"{key}={value!r} is not a bool; allowed: true or false")
    if hint in (int, float):
        check_number(key, value, hint)
        return
    if typing.get_origin(hint) is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, (list, tuple)):
            if any(a in (int, float) for a in args):
                raise NumberError(f"{key}={value!r} is not a list; allowed: a list of "
                                  f"{_describe(args[0], RANGES.get(key))}")
            return
        for i, item in enumerate(value):
            arg = args[0] if len(args) == 2 and args[1] is Ellipsis else args[min(i, len(args) - 1)]
            _check_value(key, item, arg, None)


def _hints(cls: type) -> dict[str, Any]:
    # The terrain section's fields are Optional[Any] overrides of TerrainConfig's fields.
    if cls.__name__ == "TerrainSection":
        return typing.get_type_hints(terrain_lib.TerrainConfig)
    return typing.get_type_hints(cls)


def check(obj: Any, prefix: str = "") -> None:
    """Every number in the dataclass tree `obj` (a TrainConfig or one of its sections)."""
    hints = _hints(type(obj))
    for f in dataclasses.fields(obj):
        key = f"{prefix}.{f.name}" if prefix else f.name
        default = f.default if f.default is not dataclasses.MISSING else None
        if f.name in hints:
            _check_value(key, getattr(obj, f.name), hints[f.name], default)
