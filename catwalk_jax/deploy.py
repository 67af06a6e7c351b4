"""Run an exported policy with numpy alone: no JAX, no flax, one call per control step.

    from catwalk_jax.deploy import Policy, build_observation
    policy = Policy.load("policy.npz")
    obs = build_observation(policy.meta, base_lin_vel, gyro, quat_wxyz, command,
                            joint_pos, joint_vel, prev_action)
    action = policy.clip_action(policy.act(obs))   # action [12], clipped as the env clips it
    targets = policy.joint_targets(action)         # joint position targets [12], rad
    torques = policy.pd_torques(targets, joint_pos, joint_vel)   # if you run the PD loop
    prev_action = action                           # the next observation's previous action

Timing, as in training: one `act` per control_dt (0.02 s); the PD law is recomputed at every
physics/motor step (0.004 s in simulation) with the same targets.

The file format (`policy.npz`, written by export.py) is a plain numpy archive: `meta` holds a
UTF-8 JSON header (format version, observation layout and units, joint order, default pose,
action scale and clip, PD gains, control rate, torque limits, command ranges, the config and
project version that made it), `obs_mean`/`obs_std`/`obs_eps` the frozen normalizer, and
`layer{i}_w`/`layer{i}_b` the actor's dense layers (x @ w + b, activation between layers, none
after the last). Inference: a = MLP((obs - obs_mean) / (obs_std + obs_eps)), the Gaussian mean.
This module imports only numpy and json.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

FORMAT = "catwalk_jax.policy"
FORMAT_VERSION = 1
REQUIRED_META = (
    "format", "version", "obs_layout", "joint_names", "default_pose", "action_scale",
    "action_clip", "kp", "kd", "control_dt", "torque_limits", "command_ranges", "activation",
    "num_layers",
)


class PolicyFileError(ValueError):
    """A policy file that is missing, of another format or version, or incomplete."""


def _elu(x):
    return np.where(x > 0, x, np.expm1(np.minimum(x, 0.0)))


def _swish(x):
    return x * 0.5 * (1.0 + np.tanh(0.5 * x))  # x * sigmoid(x), no overflow for large |x|


_ACTIVATIONS = {
    "elu": _elu,
    "relu": lambda x: np.maximum(x, 0.0),
    "tanh": np.tanh,
    "swish": _swish,
    "silu": _swish,
}


def _read_meta(archive, path: str) -> dict:
    if "meta" not in archive.files:
        raise PolicyFileError(f"{path}: no 'meta' header; not a catwalk_jax policy file")
    try:
        meta = json.loads(np.asarray(archive["meta"], np.uint8).tobytes().decode("utf-8"))
    except (ValueError, TypeError, UnicodeDecodeError) as err:
        raise PolicyFileError(f"{path}: unreadable 'meta' header ({err})") from None
    if not isinstance(meta, dict):
        raise PolicyFileError(f"{path}: 'meta' header is not a JSON object")
    if meta.get("format") != FORMAT:
        raise PolicyFileError(f"{path}: format {meta.get('format')!r}, expected {FORMAT!r}")
    if meta.get("version") != FORMAT_VERSION:
        raise PolicyFileError(
            f"{path}: policy format version {meta.get('version')!r}; this catwalk_jax reads "
            f"version {FORMAT_VERSION}"
        )
    missing = [k for k in REQUIRED_META if k not in meta]
    if missing:
        raise PolicyFileError(f"{path}: metadata lacks {', '.join(missing)}")
    if meta["activation"] not in _ACTIVATIONS:
        raise PolicyFileError(f"{path}: unknown activation {meta['activation']!r}")
    n = meta["num_layers"]
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise PolicyFileError(f"{path}: num_layers={n!r} must be a positive int")
    return meta


def _check_shapes(path: str, meta: dict, mean, std, weights, biases) -> None:
    """The arrays must chain: obs [P] -> layer 0 -> ... -> action [len(joint_names)]."""
    size = mean.shape
    if mean.ndim != 1 or std.shape != size:
        raise PolicyFileError(f"{path}: obs_mean {mean.shape} and obs_std {std.shape} differ")
    for i, (w, b) in enumerate(zip(weights, biases)):
        if w.ndim != 2 or w.shape[0] != size[0] or b.shape != (w.shape[1],):
            raise PolicyFileError(
                f"{path}: layer{i}_w {w.shape} / layer{i}_b {b.shape} do not take {size[0]} inputs"
            )
        size = (w.shape[1],)
    if size[0] != len(meta["joint_names"]):
        raise PolicyFileError(
            f"{path}: last layer gives {size[0]} actions for {len(meta['joint_names'])} joints"
        )


@dataclass
class Policy:
    """A feed-forward Gaussian actor's mean, with its frozen observation normalizer."""

    meta: dict
    obs_mean: np.ndarray
    obs_std: np.ndarray
    obs_eps: float
    weights: list[np.ndarray]
    biases: list[np.ndarray]

    @classmethod
    def load(cls, path: str) -> "Policy":
        """Reads and checks a policy file; any problem raises a one-line PolicyFileError."""
        try:
            archive = np.load(path, allow_pickle=False)
        except Exception as err:  # OSError, ValueError, zipfile.BadZipFile, EOFError, ...
            raise PolicyFileError(f"{path}: cannot read policy file ({err})") from None
        if not hasattr(archive, "files"):  # a bare .npy array, not an .npz archive
            raise PolicyFileError(f"{path}: not an .npz archive; not a catwalk_jax policy file")
        with archive:
            meta = _read_meta(archive, path)
            n = meta["num_layers"]
            names = [f"layer{i}_{p}" for i in range(n) for p in "wb"]
            missing = [k for k in names + ["obs_mean", "obs_std", "obs_eps"]
                       if k not in archive.files]  # fmt: skip
            if missing:
                raise PolicyFileError(f"{path}: arrays missing: {', '.join(missing)}")
            try:
                policy = cls(
                    meta=meta,
                    obs_mean=np.asarray(archive["obs_mean"], np.float64),
                    obs_std=np.asarray(archive["obs_std"], np.float64),
                    obs_eps=float(archive["obs_eps"]),
                    weights=[np.asarray(archive[f"layer{i}_w"], np.float64) for i in range(n)],
                    biases=[np.asarray(archive[f"layer{i}_b"], np.float64) for i in range(n)],
                )
            except (ValueError, TypeError) as err:
                raise PolicyFileError(f"{path}: bad array ({err})") from None
        _check_shapes(path, meta, policy.obs_mean, policy.obs_std, policy.weights, policy.biases)
        return policy

    @property
    def obs_size(self) -> int:
        return self.weights[0].shape[0]

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic action (the Gaussian mean) for obs [..., 48] -> [..., 12]."""
        obs = np.asarray(obs, np.float64)
        if obs.shape[-1] != self.obs_size:
            raise ValueError(
                f"observation has {obs.shape[-1]} entries, policy wants {self.obs_size}"
            )
        x = (obs - self.obs_mean) / (self.obs_std + self.obs_eps)
        act = _ACTIVATIONS[self.meta["activation"]]
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            x = x @ w + b
            if i < len(self.weights) - 1:
                x = act(x)
        return x

    def clip_action(self, action: np.ndarray) -> np.ndarray:
        """clip(nan_to_num(action), +-action_clip): what the env applies and feeds back as the
        next observation's previous action."""
        clip = self.meta["action_clip"]
        return np.clip(np.nan_to_num(np.asarray(action, np.float64)), -clip, clip)

    def joint_targets(self, action: np.ndarray) -> np.ndarray:
        """Action -> joint position targets [12] rad, as the training env maps them (clips)."""
        action = self.clip_action(action)
        return np.asarray(self.meta["default_pose"]) + self.meta["action_scale"] * action

    def pd_torques(self, targets, joint_pos, joint_vel) -> np.ndarray:
        """tau = clip(Kp (q* - q) - Kd qd) with the trained gains and Go1's torque limits."""
        limits = np.asarray(self.meta["torque_limits"])
        tau = self.meta["kp"] * (targets - joint_pos) - self.meta["kd"] * np.asarray(joint_vel)
        return np.clip(tau, -limits, limits)


def gravity_in_body(quat_wxyz: np.ndarray) -> np.ndarray:
    """Unit gravity (0, 0, -1) expressed in the body frame, from the base orientation."""
    w, x, y, z = np.asarray(quat_wxyz, np.float64) / np.linalg.norm(quat_wxyz)
    # Third row of R^T (world->body) applied to -e_z.
    return -np.array([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)])


def build_observation(meta: dict, base_lin_vel, gyro, quat_wxyz, command, joint_pos, joint_vel,
                      prev_action) -> np.ndarray:
    """The 48-d policy observation in the documented order (see meta['obs_layout']).

    Args (SI units, body frame, joints in meta['joint_names'] order):
      base_lin_vel: [3] m/s (an estimate on a real robot).
      gyro: [3] rad/s.
      quat_wxyz: [4] base orientation (IMU).
      command: [3] vx, vy m/s and yaw rate rad/s.
      joint_pos, joint_vel: [12] rad and rad/s (encoders).
      prev_action: [12] the previous step's action after `Policy.clip_action` (the env feeds
        back the clipped action; zeros at the first step).

    Like the env, non-finite entries become finite and every entry is clipped to
    +-meta['obs_clip'] when the file records it (files written before it: no clip).
    """
    default = np.asarray(meta["default_pose"])
    parts = [base_lin_vel, gyro, gravity_in_body(quat_wxyz), command,
             np.asarray(joint_pos) - default, joint_vel, prev_action]
    obs = np.nan_to_num(np.concatenate([np.asarray(p, np.float64).reshape(-1) for p in parts]))
    clip = meta.get("obs_clip")
    return obs if clip is None else np.clip(obs, -clip, clip)
