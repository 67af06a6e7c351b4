"""Terrain helpers for the tests: random Go1 poses over a terrain map (the camera tests), and
an env's parameters on flat ground."""

import jax.numpy as jnp
import mujoco
import numpy as np

from catwalk_jax import terrain as tr
from catwalk_jax.go1 import build as env_build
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


def flat_evaluation_params(env):
    """`env`'s EnvParams on flat ground at z = 0, with no noise, randomization or pushes
    (evaluation_params), spawning near the tile centre."""
    tm = env.terrain
    flat = tm.replace(heights=jnp.zeros_like(tm.heights), origins=tm.origins.at[..., 2].set(0.0))
    params = env_build.evaluation_params(env_build.with_terrain(env.params, flat))
    return params.replace(spawn_xy=jnp.float32(0.2))
