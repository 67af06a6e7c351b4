"""Export a trained actor to one self-contained `policy.npz` (read by deploy.py, numpy only).

Why `.npz` with a JSON header rather than ONNX: it needs nothing but numpy on the robot
side, it round-trips exactly (float32 weights as trained), and a person can read the header
with one line of Python. The network is a plain MLP, so any runtime can rebuild it from the
`layer{i}_w/b` arrays; see deploy.py for the format.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import subprocess
from typing import Any

import jax
import numpy as np

from catwalk_jax import deploy
from catwalk_jax import model as go1

OBS_LAYOUT = (
    ("base_lin_vel", 3, "m/s, body frame"),
    ("base_ang_vel", 3, "rad/s, body frame (gyro)"),
    ("gravity", 3, "unit vector, body frame; (0, 0, -1) upright"),
    ("command", 3, "vx m/s, vy m/s (body frame), yaw rate rad/s"),
    ("joint_pos_minus_default", 12, "rad, joint order of joint_names"),
    ("joint_vel", 12, "rad/s"),
    ("previous_action", 12, "previous step's action, clipped to +-action_clip"),
)


class RecurrentExportError(NotImplementedError):
    """The policy is recurrent (CNN + GRU, `PPOConfig.vision`): policy.npz holds MLPs only."""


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
    tree = actor_params["params"] if "params" in actor_params else actor_params
    mlp = tree["MLP_0"]
    names = sorted((k for k in mlp if k.startswith("Dense_")),
                   key=lambda k: int(re.sub(r"\D", "", k)))
    layers = [(np.asarray(mlp[n]["kernel"]), np.asarray(mlp[n]["bias"])) for n in names]
    if std_mode == "state_dependent":
        w, b = layers[-1]
        half = w.shape[1] // 2
        layers[-1] = (w[:, :half], b[:half])
    return layers


def export_policy(path: str, actor_params: Any, policy_stats: Any, env_cfg, ppo_cfg,
                  extra_meta: dict | None = None) -> dict:
    """Write `policy.npz` for a feed-forward GaussianActor (networks.make_mlp_actor).

    Args:
      path: output file.
      actor_params: the actor's flax params (`TrainState.params.actor`, one seed).
      policy_stats: the actor's normalizer RunningStats (mean [P], var [P]).
      env_cfg, ppo_cfg: the EnvConfig and PPOConfig it was trained with.
      extra_meta: more JSON-able header fields (experiment, iterations, ...).
    Returns:
      the metadata dict written into the header.
    """
    if getattr(ppo_cfg, "vision", None) is not None:
        raise RecurrentExportError("export: recurrent vision policies (ppo.vision) cannot be "
                                   "written as policy.npz yet; keep the checkpoint instead")
    actor_params = jax.device_get(actor_params)
    if ppo_cfg.std_mode not in ("log", "state_dependent"):
        raise ValueError(f"export: unknown std_mode {ppo_cfg.std_mode!r}")
    layers = _dense_layers(actor_params, ppo_cfg.std_mode)
    mean = np.asarray(jax.device_get(policy_stats.mean), np.float32)
    std = np.sqrt(np.maximum(np.asarray(jax.device_get(policy_stats.var), np.float32), 0.0))
    if not ppo_cfg.normalize_policy_obs:
        mean, std = np.zeros_like(mean), np.ones_like(std) - ppo_cfg.normalizer_eps
    c = env_cfg.commands
    meta = {
        "format": deploy.FORMAT,
        "version": deploy.FORMAT_VERSION,
        "obs_layout": [{"name": n, "size": s, "units": u} for n, s, u in OBS_LAYOUT],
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
        "num_layers": len(layers),
        "obs_size": int(layers[0][0].shape[0]),
        "action_size": int(layers[-1][0].shape[1]),
        "hidden_sizes": [int(w.shape[1]) for w, _ in layers[:-1]],
        "obs_clip": float(env_cfg.obs_clip),
        "obs_normalized": bool(ppo_cfg.normalize_policy_obs),
        "recurrent": False,
        "project": "catwalk_jax",
        "commit": _git_commit(),
        "env_config": json.loads(json.dumps(dataclasses.asdict(env_cfg), default=str)),
        **(extra_meta or {}),
    }
    arrays = {"meta": np.frombuffer(json.dumps(meta).encode("utf-8"), np.uint8),
              "obs_mean": mean, "obs_std": std,
              "obs_eps": np.asarray(ppo_cfg.normalizer_eps, np.float32)}
    for i, (w, b) in enumerate(layers):
        arrays[f"layer{i}_w"], arrays[f"layer{i}_b"] = w.astype(np.float32), b.astype(np.float32)
    with open(path, "wb") as f:
        np.savez(f, **arrays)
    return meta


def export_from_train_state(trainer, state, path: str, seed_index: int = 0) -> dict:
    """Export seed `seed_index` of a (possibly seed-batched) TrainState."""
    resolved = trainer.resolved
    params, stats = state.params.actor, state.normalizer.policy
    if not 0 <= seed_index < resolved.train.num_seeds:
        raise ValueError(f"seed_index={seed_index} not in [0, {resolved.train.num_seeds})")
    if resolved.train.num_seeds > 1:
        params, stats = jax.tree.map(lambda x: x[seed_index], (params, stats))
    extra = {"experiment": resolved.train.experiment, "iterations": int(np.max(state.iteration)),
             "terrain_preset": resolved.train.terrain.preset}
    return export_policy(path, params, stats, resolved.env, resolved.ppo, extra)
