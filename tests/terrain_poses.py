"""Random Go1 poses over a terrain map, for the camera tests (test_vision, test_depth_camera)."""

import jax.numpy as jnp
import mujoco
import numpy as np

from catwalk_jax import terrain as tr
from catwalk_jax.go1 import model as go1


def random_poses(tm, rng: np.random.Generator, n: int) -> np.ndarray:
    """[n, 19] qpos over random tiles of `tm`, 0.2-0.4 m above the ground, tilted, any yaw."""
    qs = []
    for _ in range(n):
        origin = np.asarray(tm.origins[rng.integers(tm.num_levels), rng.integers(tm.num_cols)])
        xy = origin[:2] + rng.uniform(-1.7, 1.7, 2)
        z = float(tr.height_at(tm, jnp.asarray(xy))) + rng.uniform(0.2, 0.4)
        quat = np.zeros(4)
        mujoco.mju_euler2Quat(quat, rng.uniform([-0.2, -0.3, -np.pi], [0.2, 0.3, np.pi]), "xyz")
        qs.append(np.concatenate([[xy[0], xy[1], z], quat, go1.DEFAULT_POSE]))
    return np.asarray(qs, np.float32)
