"""The height scan a privileged-scan policy reads (`actor_input` "privileged_scan"), in numpy,
as the training env computes it (terrain.elevation_scan, go1/observation.observe):

    ground_k  = surface(base_xy + R(yaw) p_k)       p_k = (scan_x[i], scan_y[j]), k = i ny + j
    height_k  = clip(base_z - ground_k, scan_clip)   then clipped to +-obs_clip with the rest

R(yaw) rotates by the base yaw alone (roll and pitch ignored); `surface` is the triangulated
heightfield MuJoCo collides with: vertex (row r, column c) at (x0 + c dx, y0 + r dy), each cell
split along its (c, r)-(c+1, r+1) diagonal, points outside the map reading the nearest border.

    grid = terrain_rays.HeightGrid.from_model(mj_model, terrain_geom)   # or any such grid
    scan = height_scan(policy.meta, grid, qpos)                        # [187], m

This module imports only numpy.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np


class Grid(Protocol):
    """A heightfield's vertices in the world (terrain_rays.HeightGrid has these fields)."""

    heights: np.ndarray  # [nrow, ncol] m; row r at y0 + r dy, column c at x0 + c dx
    x0: float
    y0: float
    dx: float
    dy: float


def surface(grid: Grid, xy: np.ndarray) -> np.ndarray:
    """Ground z [...] under world points xy [..., 2] (terrain.height_at in numpy)."""
    h = np.asarray(grid.heights, np.float64)
    nrow, ncol = h.shape
    xy = np.asarray(xy, np.float64)
    # Clamping the fractional index (not the point): outside queries read the border.
    u = np.clip((xy[..., 0] - grid.x0) / grid.dx, 0.0, ncol - 1.0)
    v = np.clip((xy[..., 1] - grid.y0) / grid.dy, 0.0, nrow - 1.0)
    ix = np.clip(np.floor(u), 0, ncol - 2).astype(np.int64)
    iy = np.clip(np.floor(v), 0, nrow - 2).astype(np.int64)
    fx, fy = u - ix, v - iy
    h00, h10, h01, h11 = h[iy, ix], h[iy, ix + 1], h[iy + 1, ix], h[iy + 1, ix + 1]
    below = h00 + fx * (h10 - h00) + fy * (h11 - h10)
    above = h00 + fy * (h01 - h00) + fx * (h11 - h01)
    return np.where(fx >= fy, below, above)


def scan_points(meta: dict) -> np.ndarray:
    """[K, 2] the header's scan grid in the yaw frame (x forward, y left), x-major."""
    gx, gy = np.meshgrid(np.asarray(meta["scan_x"], np.float64),
                         np.asarray(meta["scan_y"], np.float64), indexing="ij")  # fmt: skip
    return np.stack([gx.ravel(), gy.ravel()], axis=-1)


def yaw_of(quat_wxyz: np.ndarray) -> float:
    """The base yaw (z-y-x intrinsic, go1/sensing.quat_to_rpy's) of a w, x, y, z quaternion."""
    w, x, y, z = np.asarray(quat_wxyz, np.float64)
    return float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def ground_scan(meta: dict, grid: Grid, base_pos: np.ndarray, yaw: float) -> np.ndarray:
    """[K] ground z under the scan grid around base_pos [3], rotated by `yaw`."""
    pts = scan_points(meta)
    c, s = np.cos(yaw), np.sin(yaw)
    world = np.stack([c * pts[:, 0] - s * pts[:, 1], s * pts[:, 0] + c * pts[:, 1]], -1)
    return surface(grid, world + np.asarray(base_pos, np.float64)[:2])


def height_scan(meta: dict, grid: Grid, qpos: np.ndarray) -> np.ndarray:
    """[K] the scan a policy reads: clip(base z - ground z, scan_clip), from a free-joint
    qpos (base xyz, quaternion w, x, y, z, ...), nan-free like the env's observation."""
    qpos = np.asarray(qpos, np.float64)
    ground = ground_scan(meta, grid, qpos[:3], yaw_of(qpos[3:7]))
    lo, hi = meta["scan_clip"]
    return np.clip(np.nan_to_num(qpos[2] - ground), lo, hi)
