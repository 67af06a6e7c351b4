"""Rays against a MuJoCo heightfield, fast: `mj_multiRay` on a local window of small chunks.

`mj_rayHfield` tests every cell under the ray's segment inside the heightfield's bounding box
(its 2D bounding rectangle), so on a large map with a tall elevation range a near-horizontal
ray tests hundreds of thousands of triangles (the vision_rough map: 6 ms for one ray, 280 ms
for a 32 x 24 frame). `TerrainRays` casts instead against a window of the same vertex grid
around the camera, cut into `chunk` x `chunk`-cell heightfields, each with its own elevation
range: a ray then tests only the few chunks along its path and, in each, the cells under its
short segment inside the chunk's tight box (mj_multiRay culls the others by bounding angles and
by `cutoff`). The chunks hold the map's own vertices, and MuJoCo splits every cell along the
same diagonal, so the surface is the same triangles. The window covers `reach` around the ray
origin (rays are cast for at most that distance) and is rebuilt, aligned to the chunk grid,
when the origin has moved more than `margin` from where it was built.

    rays = TerrainRays(mj_model, terrain_geom, reach=4.1)
    dist = rays.cast(origin, dirs)   # [N] distance along unit rays dirs [N, 3]; -1: no hit
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np

MIN_ELEVATION_RANGE = 1e-3  # m: a flat chunk's box height (MuJoCo needs a positive one)


@dataclasses.dataclass(frozen=True)
class HeightGrid:
    """A heightfield's vertices in the world: heights [nrow, ncol] (m; row r at y0 + r dy,
    column c at x0 + c dx), and its base thickness (m)."""

    heights: np.ndarray
    x0: float
    y0: float
    dx: float
    dy: float
    base: float

    @classmethod
    def from_model(cls, model: mujoco.MjModel, geom: int) -> HeightGrid:
        """The grid of heightfield geom `geom` (static, unrotated) of a compiled model."""
        if not 0 <= geom < model.ngeom or model.geom_type[geom] != mujoco.mjtGeom.mjGEOM_HFIELD:
            raise ValueError(f"geom {geom} is not a heightfield geom of the model")
        if not np.allclose(model.geom_quat[geom], [1.0, 0.0, 0.0, 0.0]):
            raise ValueError(f"heightfield geom {geom} is rotated; only an upright one is read")
        h = model.geom_dataid[geom]
        nrow, ncol = int(model.hfield_nrow[h]), int(model.hfield_ncol[h])
        rx, ry, z_range, base = (float(v) for v in model.hfield_size[h])
        data = model.hfield_data[model.hfield_adr[h]:model.hfield_adr[h] + nrow * ncol]
        pos = model.geom_pos[geom]
        heights = data.astype(np.float64).reshape(nrow, ncol) * z_range + pos[2]
        return cls(heights=heights, x0=float(pos[0]) - rx, y0=float(pos[1]) - ry,
                   dx=2.0 * rx / (ncol - 1), dy=2.0 * ry / (nrow - 1), base=base)  # fmt: skip


def window_cells(grid: HeightGrid, xy, half: float, chunk: int) -> tuple[int, int, int, int]:
    """(r0, r1, c0, c1): the vertex index range (inclusive) covering xy +- half, its start and
    end aligned to multiples of `chunk` cells, clipped to the map (r0 >= r1: nothing)."""
    nrow, ncol = grid.heights.shape

    def span(v0: float, step: float, at: float, n: int) -> tuple[int, int]:
        lo = math.floor((at - half - v0) / step / chunk) * chunk
        hi = math.ceil((at + half - v0) / step / chunk) * chunk
        return max(lo, 0), min(hi, n - 1)

    (r0, r1), (c0, c1) = span(grid.y0, grid.dy, xy[1], nrow), span(grid.x0, grid.dx, xy[0], ncol)
    return r0, r1, c0, c1


def chunk_model(grid: HeightGrid, cells: tuple[int, int, int, int], chunk: int) -> mujoco.MjModel:
    """A model of heightfield chunks (world-body geoms) over the grid's vertices `cells`
    (window_cells), `chunk` x `chunk` cells each (fewer at the window's end), each with its
    own elevation range."""
    r0, r1, c0, c1 = cells
    spec = mujoco.MjSpec()
    values = []
    for rs in range(r0, r1, chunk):
        for cs in range(c0, c1, chunk):
            h = grid.heights[rs:min(rs + chunk, r1) + 1, cs:min(cs + chunk, c1) + 1]
            lo = float(h.min())
            z_range = max(float(h.max()) - lo, MIN_ELEVATION_RANGE)
            nrow, ncol = h.shape
            rx, ry = 0.5 * (ncol - 1) * grid.dx, 0.5 * (nrow - 1) * grid.dy
            name = f"chunk{len(values)}"
            spec.add_hfield(name=name, nrow=nrow, ncol=ncol, size=[rx, ry, z_range, grid.base],
                            userdata=[0.0] * h.size)  # fmt: skip
            spec.worldbody.add_geom(
                name=name, type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname=name,
                pos=[grid.x0 + cs * grid.dx + rx, grid.y0 + rs * grid.dy + ry, lo],
                contype=0, conaffinity=0)  # fmt: skip
            values.append((h - lo) / z_range)
    model = spec.compile()
    for i, v in enumerate(values):
        adr = model.hfield_adr[i]
        model.hfield_data[adr:adr + v.size] = v.ravel()
    return model


class TerrainRays:
    """`cast(origin, dirs)` against heightfield geom `terrain_geom` of `model` alone (module
    docstring): the other geoms (the robot) are not in the window's model. `rebuilds` counts
    the windows built."""

    def __init__(self, model: mujoco.MjModel, terrain_geom: int, reach: float,
                 chunk: int = 20, margin: float = 1.0):  # fmt: skip
        if not (reach > 0.0 and margin > 0.0 and chunk >= 1):
            raise ValueError(f"need reach > 0, margin > 0 and chunk >= 1, got {reach}, {margin}, "
                             f"{chunk}")  # fmt: skip
        self.grid = HeightGrid.from_model(model, terrain_geom)
        self.reach, self.chunk, self.margin = float(reach), int(chunk), float(margin)
        self.center = np.full(2, np.inf)
        self.model: mujoco.MjModel | None = None
        self.data: mujoco.MjData | None = None
        self.rebuilds = 0

    def ensure_window(self, xy) -> None:
        """The window for rays from xy [2]: rebuilt when xy is over `margin` from its centre."""
        xy = np.asarray(xy, np.float64)[:2]
        if np.max(np.abs(xy - self.center)) <= self.margin:
            return
        cells = window_cells(self.grid, xy, self.reach + self.margin, self.chunk)
        self.center, self.rebuilds = xy.copy(), self.rebuilds + 1
        if cells[0] >= cells[1] or cells[2] >= cells[3]:  # off the map: nothing to hit
            self.model = self.data = None
            return
        self.model = chunk_model(self.grid, cells, self.chunk)
        self.data = mujoco.MjData(self.model)
        mujoco.mj_kinematics(self.model, self.data)  # static geoms: placed once

    def cast(self, origin: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        """Distances [N] along unit rays dirs [N, 3] from origin [3]; -1 where nothing is hit
        (a hit farther than `reach` may read -1)."""
        self.ensure_window(origin)
        n = len(dirs)
        dist = np.full(n, -1.0)
        if self.model is None:
            return dist
        geomid = np.empty(n, np.int32)
        mujoco.mj_multiRay(self.model, self.data, np.asarray(origin, np.float64),
                           np.ascontiguousarray(dirs, np.float64).reshape(-1), None, 1, -1,
                           geomid, dist, None, n, self.reach)  # fmt: skip
        return dist
