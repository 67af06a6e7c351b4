"""Write a trained actor as one self-contained `policy.npz` (read by deploy/policy.py, numpy only).

`export_policy` writes the file from actor parameters and the frozen normalizer;
`export_from_train_state` from a running trainer's state (the train loop calls it at its end).
deploy/export.py rebuilds a finished run from its folder and calls this.

Why `.npz` with a JSON header as the primary file: it needs nothing but numpy on the robot
side, it round-trips exactly (float32 weights as trained), and a person can read the header
with one line of Python. `write_onnx_beside` converts it into `policy.onnx` (one
self-contained ONNX model, deploy/onnx_export.py) for a robot that runs ONNX.

Feed-forward actors are plain MLPs (`layer{i}_w/b`); the recurrent vision actor (CNN + GRU,
`PPOConfig.vision`) is stored as its flax parameters by path (`actor/gru/ir/kernel`, ...),
without the estimator, which acting never reads. policy.py's docstring documents both layouts
and the inference equations.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import subprocess
import tempfile
from collections.abc import Mapping
from typing import Any

import jax
import numpy as np

from catwalk_jax import terrain as terrain_lib
from catwalk_jax.deploy import policy as deploy
from catwalk_jax.deploy import policy_format
from catwalk_jax.deploy.onnx_policy import onnx_beside
from catwalk_jax.go1 import model as go1
from catwalk_jax.rl import actor_critic

OBS_LAYOUT = (
    ("base_lin_vel", 3, "m/s, body frame"),
    ("base_ang_vel", 3, "rad/s, body frame (gyro)"),
    ("gravity", 3, "unit vector, body frame; (0, 0, -1) upright"),
    ("command", 3, "vx m/s, vy m/s (body frame), yaw rate rad/s"),
    ("joint_pos_minus_default", 12, "rad, joint order of joint_names"),
    ("joint_vel", 12, "rad/s"),
    ("previous_action", 12, "previous step's action, clipped to +-action_clip"),
)
# A privileged-scan actor's input (ppo.actor_input=privileged_scan): the layout above without
# noise, then the height scan (go1/observation.py).
SCAN_LAYOUT = (
    ("height_scan", len(terrain_lib.SCAN_X) * len(terrain_lib.SCAN_Y),
     "m, base z minus ground z under the scan_x x scan_y grid (x forward, y left, rotated by "
     "the base yaw alone, x-major: k = i * len(scan_y) + j), clipped to scan_clip"),
)
# Parameters of the vision actor that acting never reads (the estimator predicts privileged
# quantities for an auxiliary loss only).
NOT_EXPORTED = ("estimator",)


class RecurrentExportError(NotImplementedError):
    """A recurrent actor whose parameters do not fit the network its config describes, so
    deploy.py could not rebuild it (train.py then keeps the checkpoint and prints a note)."""


class ExportError(ValueError):
    """A user mistake exporting from a run folder; its message is one line."""


def _git_commit() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=5, check=False, cwd=os.path.dirname(os.path.abspath(__file__)))
        return out.stdout.strip() or None
    except OSError:
        return None


def _dense_layers(actor_params: Any, std_mode: str) -> list[tuple[np.ndarray, np.ndarray]]:
    """The mean's Dense layers in order, from a flax GaussianActor's params.

    With std_mode "state_dependent" the last layer outputs [mean | raw std]; only the mean's
    half is exported (the deterministic policy never reads the std).
    """
    tree = actor_params.get("params", actor_params)
    mlp = tree["MLP_0"]
    names = sorted((k for k in mlp if k.startswith("Dense_")),
                   key=lambda k: int(re.sub(r"\D", "", k)))
    layers = [(np.asarray(mlp[n]["kernel"]), np.asarray(mlp[n]["bias"])) for n in names]
    if std_mode == "state_dependent":
        w, b = layers[-1]
        half = w.shape[1] // 2
        layers[-1] = (w[:, :half], b[:half])
    return layers


def vision_actor_arrays(actor_params: Any) -> dict[str, np.ndarray]:
    """{"actor/<flax path>": float32 array} of a VisionActor's params, estimator left out.

    actor_params: `TrainState.params.actor` of one seed ({"params": {...}} or the inner dict).
    """
    tree = actor_params.get("params", actor_params)

    def walk(node: Mapping, path: str):
        for key, value in node.items():
            if isinstance(value, Mapping):
                yield from walk(value, f"{path}{key}/")
            else:
                yield f"{path}{key}", np.asarray(value, np.float32)

    prefix = policy_format.ACTOR_PREFIX
    return {name: x for name, x in walk(tree, prefix)
            if name[len(prefix):].split("/")[0] not in NOT_EXPORTED}  # fmt: skip


def _normalizer_arrays(input_stats: Any, ppo_cfg) -> dict[str, np.ndarray]:
    """obs_mean, obs_std [P] and obs_eps: (obs - mean) / (std + eps) is what the actor read
    (an un-normalized actor: mean 0 and std + eps = 1, the identity)."""
    mean = np.asarray(jax.device_get(input_stats.mean), np.float32)
    std = np.sqrt(np.maximum(np.asarray(jax.device_get(input_stats.var), np.float32), 0.0))
    if not ppo_cfg.actor_obs_normalized:
        mean, std = np.zeros_like(mean), np.ones_like(std) - ppo_cfg.normalizer_eps
    return {"obs_mean": mean, "obs_std": std,
            "obs_eps": np.asarray(ppo_cfg.normalizer_eps, np.float32)}  # fmt: skip


def _robot_meta(env_cfg, ppo_cfg) -> dict:
    """The header fields every policy file has: observation, action, robot, provenance."""
    c = env_cfg.commands
    scan = ppo_cfg.actor_input == "privileged_scan"
    layout = OBS_LAYOUT + (SCAN_LAYOUT if scan else ())
    return {
        "format": policy_format.FORMAT,
        "version": policy_format.FORMAT_VERSION,
        "actor_input": ppo_cfg.actor_input,
        "obs_layout": [{"name": n, "size": s, "units": u} for n, s, u in layout],
        "action": "joint_targets = default_pose + action_scale * clip(action, +-action_clip)",
        "joint_names": list(go1.JOINT_NAMES),
        "default_pose": [float(x) for x in go1.DEFAULT_POSE],
        "action_scale": float(env_cfg.action_scale),
        "action_clip": float(env_cfg.action_clip),
        "kp": float(env_cfg.kp),
        "kd": float(env_cfg.kd),
        "control_dt": float(env_cfg.control_dt),
        "torque_limits": [float(x) for x in go1.TORQUE_LIMITS],
        "command_ranges": {"lin_vel_x": list(c.lin_vel_x), "lin_vel_y": list(c.lin_vel_y),
                           "yaw_rate": list(c.yaw_rate)},
        "activation": ppo_cfg.activation,
        "obs_clip": float(env_cfg.obs_clip),
        "obs_normalized": bool(ppo_cfg.actor_obs_normalized),
        **(_scan_meta(env_cfg) if scan else {}),
    }


def _scan_meta(env_cfg) -> dict:
    """The height scan's grid and clip, for a runtime that builds a scan actor's input."""
    return {"scan_x": [float(x) for x in terrain_lib.SCAN_X],
            "scan_y": [float(y) for y in terrain_lib.SCAN_Y],
            "scan_clip": [float(v) for v in env_cfg.scan_clip]}


def _provenance(env_cfg) -> dict:
    return {"project": "catwalk_jax", "commit": _git_commit(),
            "env_config": json.loads(json.dumps(dataclasses.asdict(env_cfg), default=str))}


def _mlp_file(actor_params, ppo_cfg) -> tuple[dict, dict[str, np.ndarray]]:
    """Network header fields and layer arrays of a feed-forward GaussianActor."""
    if ppo_cfg.std_mode not in ("log", "state_dependent"):
        raise ValueError(f"export: unknown std_mode {ppo_cfg.std_mode!r}")
    layers = _dense_layers(actor_params, ppo_cfg.std_mode)
    meta = {
        "network": "mlp",
        "num_layers": len(layers),
        "obs_size": int(layers[0][0].shape[0]),
        "action_size": int(layers[-1][0].shape[1]),
        "hidden_sizes": [int(w.shape[1]) for w, _ in layers[:-1]],
        "recurrent": False,
    }
    arrays = {}
    for i, (w, b) in enumerate(layers):
        arrays[f"layer{i}_w"], arrays[f"layer{i}_b"] = w.astype(np.float32), b.astype(np.float32)
    log_std = actor_params.get("params", actor_params).get("log_std")
    if log_std is not None:  # acting never reads it; a warm start (warm_start.py) does
        arrays["action_log_std"] = np.asarray(log_std, np.float32)
    return meta, arrays


def _vision_file(actor_params, env_cfg, ppo_cfg,
                 obs_size: int) -> tuple[dict, dict[str, np.ndarray]]:
    """Network header fields and parameter arrays of a VisionActor (networks_vision.py).

    Raises RecurrentExportError when the params are not the network the config describes.
    """
    arrays = vision_actor_arrays(actor_params)
    v = ppo_cfg.vision
    use_depth = any(k.startswith(f"{policy_format.ACTOR_PREFIX}encoder/") for k in arrays)
    if use_depth and env_cfg.depth is None:
        raise RecurrentExportError("export: the actor has a depth encoder but env.depth is None")
    log_std = arrays.get(f"{policy_format.ACTOR_PREFIX}log_std")
    fields = {name: getattr(v, name) for name in policy_format.VISION_FIELDS}
    meta = {
        "network": "vision_gru",
        "recurrent": True,
        "vision": {k: list(x) if isinstance(x, tuple) else x for k, x in fields.items()},
        "conv_padding": "SAME",
        "conv_kernel_layout": "HWIO",
        "gru_size": int(v.gru_size),
        "use_depth": use_depth,
        "depth_shape": [env_cfg.depth.height, env_cfg.depth.width] if use_depth else [],
        "obs_size": int(obs_size),
        "action_size": len(go1.JOINT_NAMES) if log_std is None else int(log_std.shape[0]),
    }
    want = policy_format.vision_param_shapes(meta)
    got = {k: tuple(x.shape) for k, x in arrays.items()}
    if got != want:
        wrong = sorted(set(got) ^ set(want)) or [k for k in want if got[k] != want[k]]
        raise RecurrentExportError(f"export: the vision actor's params do not fit "
                                   f"ppo.vision ({wrong[0]}: {got.get(wrong[0])} vs "
                                   f"{want.get(wrong[0])})")  # fmt: skip
    meta["actor_arrays"] = sorted(arrays)
    return meta, arrays


def _write_npz(path: str, arrays: dict[str, np.ndarray]) -> None:
    """Write the archive next to `path`, then rename: a failed export leaves no broken file."""
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=".policy-", suffix=".npz", dir=folder)
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **arrays)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def export_policy(path: str, actor_params: Any, policy_stats: Any, env_cfg, ppo_cfg,
                  extra_meta: dict | None = None) -> dict:
    """Write `policy.npz` for the config's actor: the MLP GaussianActor or, with
    `ppo_cfg.vision`, the recurrent VisionActor (format: deploy.py).

    Args:
      path: output file.
      actor_params: the actor's flax params (`TrainState.params.actor`, one seed).
      policy_stats: the RunningStats of the actor's input (mean [P], var [P]):
        `actor_critic.actor_input_stats` of the normalizer.
      env_cfg, ppo_cfg: the EnvConfig and PPOConfig it was trained with.
      extra_meta: more JSON-able header fields (experiment, iterations, ...).
    Returns:
      the metadata dict written into the header.
    """
    actor_params = jax.device_get(actor_params)
    normalizer = _normalizer_arrays(policy_stats, ppo_cfg)
    if getattr(ppo_cfg, "vision", None) is None:
        network_meta, weights = _mlp_file(actor_params, ppo_cfg)
    else:
        network_meta, weights = _vision_file(actor_params, env_cfg, ppo_cfg,
                                             normalizer["obs_mean"].shape[0])  # fmt: skip
    meta = {**_robot_meta(env_cfg, ppo_cfg), **network_meta, **_provenance(env_cfg),
            **(extra_meta or {})}  # fmt: skip
    arrays = {"meta": np.frombuffer(json.dumps(meta).encode("utf-8"), np.uint8), **normalizer,
              **weights}  # fmt: skip
    _write_npz(path, arrays)
    return meta


def write_onnx_beside(npz_path: str) -> tuple[str | None, str]:
    """policy.onnx beside a written policy.npz (deploy/onnx_export.py), best effort: onnx is an
    optional dependency (`pip install catwalk_jax[onnx]`). Returns (the path written, "") or
    (None, why not, one line)."""
    try:
        from catwalk_jax.deploy import onnx_export
    except ImportError as err:
        return None, f"onnx is not importable ({err}); pip install 'catwalk_jax[onnx]'"
    path = onnx_beside(npz_path)
    try:
        onnx_export.convert(npz_path, path)
    except (ValueError, OSError) as err:  # an actor or activation without an ONNX form here
        return None, str(err).strip().splitlines()[0]
    return path, ""


def export_from_train_state(trainer, state, path: str, seed_index: int = 0,
                            extra_meta: dict | None = None) -> dict:
    """Export seed `seed_index` of a (possibly seed-batched) TrainState."""
    resolved = trainer.resolved
    params = state.params.actor
    stats = actor_critic.actor_input_stats(resolved.ppo, state.normalizer)
    if not 0 <= seed_index < resolved.train.num_seeds:
        raise ValueError(f"seed_index={seed_index} not in [0, {resolved.train.num_seeds})")
    if resolved.train.num_seeds > 1:
        params, stats = jax.tree.map(lambda x: x[seed_index], (params, stats))
    extra = {"experiment": resolved.train.experiment, "iterations": int(np.max(state.iteration)),
             "terrain_preset": resolved.train.terrain.preset, **(extra_meta or {})}
    return export_policy(path, params, stats, resolved.env, resolved.ppo, extra)


# ---------------------------------------------------------------------------------------------
# From a run folder (config.yaml + checkpoints/), e.g. one trained on another machine.
