"""The training depth camera in C MuJoCo: vision/depth.py's pixels cast with `mj_multiRay`.

play and the robustness sweep run recurrent vision policies in C MuJoCo with this camera:

    camera = DepthCamera(cfg, mj_model, terrain_geom)  # cfg: depth.DepthConfig (evaluation)
    camera.reset(data.qpos)      # an episode's first frame fills the delay line
    depth = camera.observed      # [H, W] float32 z-depth (m): what the policy reads now
    camera.step(data.qpos)       # after each control step (the pose after its physics)

Geometry, as depth.py's: the pixel rays of `depth.pixel_rays` leave `depth.CAMERA_POS` on the
trunk (pose from qpos: the free joint's pose is the trunk frame, as `depth.camera_pose`). One
`mujoco.mj_multiRay` call per frame casts all H x W rays (as far as the longest pixel's
range); the distance along a ray becomes z-depth (times the ray's cosine to the optical axis),
clipped to [min_range, max_range], and a ray that hits nothing reads max_range. Row 0 is the
top of the view, column 0 the robot's left.

Only the terrain is seen, as in training: the rays are cast against a model of the terrain's
heightfield alone (terrain_rays.TerrainRays: a window of it around the camera, in chunks that
keep each ray's cost small), so the robot's own legs do not occlude the view. mj_ray
intersects MuJoCo's heightfield triangles, the surface depth.py marches (terrain.height_at),
so the two cameras agree to millimetres except on the rays that graze a stair nose or a
ridge within one march step (depth.py's docstring; the JAX march then reads the surface
behind, mj_ray the nose). Beyond the heightfield's edge mj_ray sees nothing (max_range),
where depth.py's map continues at the border's height.

Sensor model, as `depth.step_camera` with noise and dropout off (the evaluation camera,
`EnvConfig.evaluation`): a frame at the episode's first step (step 0) and at every
`update_every`-th control step after it, held in between, observed `latency_steps` control
steps late through a shift register [latency_steps + 1, H, W] that a new episode fills with
its first frame.
"""

from __future__ import annotations

import dataclasses
import time

import mujoco
import numpy as np

from catwalk_jax.deploy.policy_format import PolicyFileError
from catwalk_jax.deploy.terrain_rays import TerrainRays
from catwalk_jax.vision import depth


def header_camera(meta: dict, path: str = "policy") -> depth.DepthConfig | None:
    """The camera a recurrent policy reads (its header's `env_config.depth`, without noise and
    dropout); None for a policy without camera. Raises PolicyFileError (one line) when the
    header has no camera settings, bad ones, or an image size other than its depth_shape."""
    if not meta.get("use_depth"):
        return None
    settings = (meta.get("env_config") or {}).get("depth")
    if not isinstance(settings, dict):
        raise PolicyFileError(f"{path}: a depth policy whose header has no env_config.depth "
                              f"(the camera's settings)")  # fmt: skip
    names = {f.name for f in dataclasses.fields(depth.DepthConfig)}
    try:
        cfg = depth.DepthConfig(**{k: v for k, v in settings.items() if k in names}).validate()
    except (TypeError, ValueError) as err:
        raise PolicyFileError(f"{path}: env_config.{str(err).splitlines()[0]}") from None
    if list(cfg.shape) != list(meta["depth_shape"]):
        raise PolicyFileError(f"{path}: env_config.depth gives {cfg.height} x {cfg.width} images, "
                              f"the actor reads depth_shape {meta['depth_shape']}")  # fmt: skip
    return cfg.evaluation()


# ---------------------------------------------------------------------------------------------
# Geometry: pure functions of the pose.


def camera_pose(qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera position [3] (world) and trunk rotation [3, 3] (trunk -> world) from qpos [7+]."""
    qpos = np.asarray(qpos, np.float64)
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, qpos[3:7] / np.linalg.norm(qpos[3:7]))
    rot = rot.reshape(3, 3)
    return qpos[:3] + rot @ np.asarray(depth.CAMERA_POS), rot


def world_rays(dirs_trunk: np.ndarray, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(origin [3], unit directions [H * W, 3] in the world) of the pixels' rays.

    dirs_trunk: [H, W, 3] unit directions in the trunk frame (`depth.pixel_rays`).
    """
    origin, rot = camera_pose(qpos)
    dirs = np.asarray(dirs_trunk, np.float64).reshape(-1, 3) @ rot.T
    return origin, dirs / np.linalg.norm(dirs, axis=-1, keepdims=True)


def z_depth(cfg: depth.DepthConfig, dist: np.ndarray, cos: np.ndarray) -> np.ndarray:
    """Distances along the rays [H, W] (negative: no hit) -> z-depth image [H, W] float32,
    clipped to [min_range, max_range]; a ray without hit reads max_range.

    cos: [H, W] each ray's cosine to the optical axis (`depth.pixel_rays`)."""
    z = np.where(dist < 0.0, cfg.max_range, np.asarray(dist) * cos)
    return np.clip(z, cfg.min_range, cfg.max_range).astype(np.float32)


# ---------------------------------------------------------------------------------------------
# The sensor's timing: pure functions of the shift register.


def fill_frames(frame: np.ndarray, latency_steps: int) -> np.ndarray:
    """A new episode's shift register [latency_steps + 1, H, W]: its first frame everywhere."""
    return np.repeat(np.asarray(frame)[None], latency_steps + 1, axis=0)


def advance_frames(frames: np.ndarray, latest: np.ndarray) -> np.ndarray:
    """The register after a control step whose latest frame is `latest` [H, W]: shifted by one
    (frames[0], the observed one, drops out; `latest` enters at frames[-1])."""
    return np.concatenate([frames[1:], np.asarray(latest)[None]])


def is_due(cfg: depth.DepthConfig, step_count: int) -> bool:
    """A frame is captured at step_count 0, k, 2k, ... (k = update_every), as depth.is_due."""
    return step_count % cfg.update_every == 0


# ---------------------------------------------------------------------------------------------
# The camera.


class DepthCamera:
    """One robot's depth sensor in C MuJoCo (module docstring): `reset(qpos)` at an episode
    start, `step(qpos)` after each control step, `observed` the frame [H, W] read now.

    `frames_rendered` and `render_s` count the frames cast and their wall time."""

    def __init__(self, cfg: depth.DepthConfig, model: mujoco.MjModel, terrain_geom: int):
        self.cfg = cfg.validate()
        dirs, cos = depth.pixel_rays(self.cfg)
        self.dirs_trunk, self.cos = dirs.astype(np.float64), cos.astype(np.float64)
        # The longest ray that can read under max_range: the corner pixels' max_range / cos.
        self.rays = TerrainRays(model, terrain_geom, reach=cfg.max_range / float(self.cos.min()))
        self.frames = np.full((cfg.latency_steps + 1,) + cfg.shape, cfg.max_range, np.float32)
        self.step_count = 0
        self.frames_rendered, self.render_s = 0, 0.0

    @property
    def rays_per_frame(self) -> int:
        return self.cfg.width * self.cfg.height

    @property
    def observed(self) -> np.ndarray:
        """The frame the policy reads now [H, W]: latency_steps control steps old."""
        return self.frames[0]

    def render(self, qpos: np.ndarray) -> np.ndarray:
        """A frame [H, W] float32 z-depth (m) of the terrain from the pose qpos [7+]."""
        t0 = time.perf_counter()
        origin, dirs = world_rays(self.dirs_trunk, qpos)
        image = z_depth(self.cfg, self.rays.cast(origin, dirs).reshape(self.cfg.shape), self.cos)
        self.frames_rendered += 1
        self.render_s += time.perf_counter() - t0
        return image

    def reset(self, qpos: np.ndarray) -> None:
        """A new episode at pose qpos: its first frame fills the register (step 0)."""
        self.step_count = 0
        self.frames = fill_frames(self.render(qpos), self.cfg.latency_steps)

    def step(self, qpos: np.ndarray) -> None:
        """After a control step that left the robot at qpos: a frame if one is due (else the
        last one held), then the register shifts by one."""
        self.step_count += 1
        due = is_due(self.cfg, self.step_count)
        self.frames = advance_frames(self.frames, self.render(qpos) if due else self.frames[-1])

    def stats(self) -> dict:
        """{"rays_per_frame", "frames", "ms_per_frame"} of the frames cast so far."""
        n = self.frames_rendered
        return {"rays_per_frame": self.rays_per_frame, "frames": n,
                "ms_per_frame": round(1e3 * self.render_s / n, 4) if n else None}
