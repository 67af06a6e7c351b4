"""The C MuJoCo depth camera's cost (deploy/depth_camera.py): ms per frame and per control step.

    python benchmarks/depth_camera_bench.py [--policy catwalk_jax/policies/vision_rough.npz]
        [--frames 200] [--full-terrain] [--json out.json]

Casts `--frames` frames of the policy's camera (its header's env_config.depth) from random
poses over the vision_rough map (2 levels x 4 columns unless --full-terrain), one
`mujoco.mj_multiRay` call per frame on the chunked window (deploy/terrain_rays.py), and
prints rays per frame, the median and best ms per frame, the cost per control step at the
camera's rate (a frame every update_every steps) and the median time to build a window (each
random pose needs its own; a walking robot, one every metre or so: play's metrics.json has the
cost with them).
The same rays against the scene's whole heightfield in one geom (one mj_multiRay per frame, a
tenth of the frames) are timed beside it: what terrain_rays.py's chunked window saves.
"""

from __future__ import annotations

import argparse
import copy
import json
import time

import jax
import mujoco
import numpy as np

from catwalk_jax import terrain as terrain_lib
from catwalk_jax.deploy import depth_camera
from catwalk_jax.deploy import policy_format
from catwalk_jax.go1 import model as go1


def _poses(terrain, n: int, rng) -> np.ndarray:
    """[n, 19] qpos 0.3 m over random points of random tiles, random yaw."""
    qs = []
    for _ in range(n):
        origin = np.asarray(terrain.origins[rng.integers(terrain.num_levels),
                                            rng.integers(terrain.num_cols)])  # fmt: skip
        xy = origin[:2] + rng.uniform(-2.0, 2.0, 2)
        z = float(terrain_lib.height_at(terrain, xy)) + 0.3
        yaw = rng.uniform(-np.pi, np.pi)
        qs.append(np.concatenate([[*xy, z, np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)],
                                  go1.DEFAULT_POSE]))  # fmt: skip
    return np.asarray(qs)


def _whole_heightfield_ms(mj_model, camera, poses) -> float:
    """Median ms per frame of mj_multiRay on the scene's one heightfield geom (the robot's
    geoms out of the cast group): what the chunked window saves."""
    terrain = go1.model_ids(mj_model).terrain_geom
    whole = copy.copy(mj_model)
    whole.geom_group[:] = mujoco.mjNGROUP - 1
    whole.geom_group[terrain] = 0
    data = mujoco.MjData(whole)
    mujoco.mj_kinematics(whole, data)
    group = np.eye(mujoco.mjNGROUP, dtype=np.uint8)[0]
    times = []
    for q in poses:
        origin, dirs = depth_camera.world_rays(camera.dirs_trunk, q)
        n = len(dirs)
        t0 = time.perf_counter()
        mujoco.mj_multiRay(whole, data, origin, dirs.reshape(-1), group, 1, -1,
                           np.empty(n, np.int32), np.empty(n), None, n, mujoco.mjMAXVAL)
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="catwalk_jax/policies/vision_rough.npz")
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--full-terrain", action="store_true")
    parser.add_argument("--json", default="")
    args = parser.parse_args()
    cfg = depth_camera.header_camera(policy_format.read_meta(args.policy), args.policy)
    if cfg is None:
        parser.error(f"{args.policy} reads no depth camera")
    small = {} if args.full_terrain else dict(num_levels=2, num_cols=4)
    terrain_cfg = terrain_lib.preset("vision_rough", **small)
    terrain = terrain_lib.make_terrain(terrain_cfg, jax.random.key(0))
    mj_model, _ = go1.build(terrain_lib.hfield_spec(terrain_cfg),
                            heights=np.asarray(terrain.heights))
    camera = depth_camera.DepthCamera(cfg, mj_model, go1.model_ids(mj_model).terrain_geom)
    poses = _poses(terrain, args.frames, np.random.default_rng(0))
    times, builds = [], []
    for q in poses:  # each pose far from the last: a window per pose, timed apart
        t0 = time.perf_counter()
        camera.rays.ensure_window(depth_camera.camera_pose(q)[0])
        t1 = time.perf_counter()
        camera.render(q)
        builds.append(t1 - t0)
        times.append(time.perf_counter() - t1)
    whole_ms = _whole_heightfield_ms(mj_model, camera, poses[: max(1, args.frames // 10)])
    ms = 1e3 * np.asarray(times)
    row = {"camera": f"{cfg.width} x {cfg.height}", "rays_per_frame": camera.rays_per_frame,
           "update_every": cfg.update_every, "frames": args.frames,
           "ms_per_frame_median": round(float(np.median(ms)), 4),
           "ms_per_frame_best": round(float(ms.min()), 4),
           "ms_per_control_step": round(float(np.median(ms)) / cfg.update_every, 4),
           "window_build_ms": round(1e3 * float(np.median(builds)), 4),
           "whole_heightfield_ms_per_frame": round(whole_ms, 4),
           "hfield": f"{terrain_cfg.num_levels} x {len(terrain_lib.column_names(terrain_cfg))} "
                     f"tiles, {mj_model.hfield_nrow[0]} x {mj_model.hfield_ncol[0]} vertices",
           "mujoco": mujoco.__version__}  # fmt: skip
    print(f"C MuJoCo depth camera {row['camera']} ({row['rays_per_frame']} rays, one "
          f"mj_multiRay per frame): {row['ms_per_frame_median']} ms per frame (best "
          f"{row['ms_per_frame_best']}), {row['ms_per_control_step']} ms per control step at a "
          f"frame every {cfg.update_every} steps; a window build {row['window_build_ms']} ms; "
          f"the whole heightfield in one geom: "
          f"{row['whole_heightfield_ms_per_frame']} ms per frame; map {row['hfield']}")  # fmt: skip
    if args.json:
        with open(args.json, "w") as f:
            json.dump(row, f, indent=1)


if __name__ == "__main__":
    main()
