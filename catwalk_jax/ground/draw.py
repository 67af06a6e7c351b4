"""Draw a terrain map as a PNG: elevation colour map, tile grid, type and level labels.

    python -m catwalk_jax.ground.draw preset=vision_rough out=terrain.png [seed=0] [field=value ...]

Any TerrainConfig field can be overridden (`num_levels=4 cell_size=0.1 mirrored=false`); values
are YAML or Python literals. `--help` lists every field. Bad arguments print one line to stderr
and exit with code 2.
"""

from __future__ import annotations

import dataclasses
import sys

import numpy as np

from catwalk_jax import cli, cli_parse, cli_paths
from catwalk_jax import terrain as tr
from catwalk_jax.ground import tiles

MAX_PIXELS = 2400  # downsample big maps; the figure cannot show more anyway
SUFFIXES = (".png", ".pdf", ".svg")  # what matplotlib writes without extra packages


def _spec() -> cli.Spec:
    """preset, out, seed, then every TerrainConfig field (default: the preset's value)."""
    docs = cli.field_docs(tr.TerrainConfig)
    fields = tuple(
        cli.Key(f.name, dataclasses.replace(cli.LITERAL, name=cli.type_name(tr.TerrainConfig, f)),
                default_text="preset's", help=docs.get(f.name, ""))
        for f in dataclasses.fields(tr.TerrainConfig))  # fmt: skip
    return cli.Spec(
        "python -m catwalk_jax.ground.draw",
        "Draw a terrain map as a PNG: the map on top, the hardest tile of each type below.",
        keys=(cli.Key("preset", cli.STR, "vision_rough", "the terrain preset",
                      choices=tuple(tr.PRESETS)),
              cli.Key("out", cli.STR, "terrain.png",
                      f"the picture to write ({', '.join(SUFFIXES)})"),
              cli.Key("overwrite", cli.BOOL, False, "replace an existing out file"),
              cli.Key("seed", cli.INT, 0, "terrain key"), *fields),
        examples=("preset=vision_rough out=terrain.png",
                  "preset=flat_shaped num_levels=2 shaped_length=[0.3,0.8] out=t.png"),
        notes="Field values are YAML or Python literals (lists/tuples for pairs); TerrainConfig "
              "in catwalk_jax/terrain.py documents them. Bad input: one line on stderr, exit 2.",
    )  # fmt: skip


def parse_args(argv: list[str]) -> tuple[str, str, int, dict]:
    """`key=value` arguments -> (preset name, output path, seed, config overrides); raises
    cli.UsageError."""
    args = cli_parse.parse(_spec(), argv)
    cli_paths.check_output_file("out", args["out"], SUFFIXES, args["overwrite"])
    names = {f.name for f in dataclasses.fields(tr.TerrainConfig)}
    overrides = {k: args[k] for k in args.given if k in names}
    return args["preset"], args["out"], args["seed"], overrides


def _shade(heights: np.ndarray, spacing: float, vmin: float, vmax: float) -> np.ndarray:
    """RGB image: elevation colour map with hill-shading, so centimetre features show."""
    from matplotlib import colormaps, colors

    light = colors.LightSource(azdeg=315, altdeg=40)
    norm = colors.Normalize(vmin=vmin, vmax=vmax)
    return light.shade(heights, cmap=colormaps["terrain"], norm=norm, blend_mode="soft",
                       vert_exag=1.0, dx=spacing, dy=spacing, fraction=0.5)


def _limits(heights: np.ndarray) -> tuple[float, float]:
    lo, hi = float(heights.min()), float(heights.max())
    return (lo - 0.05, hi + 0.05) if hi - lo < 1e-6 else (lo, hi)


def _detail_tiles(terrain) -> list[tuple[str, int, int]]:
    """(type, level, column) of the hardest tile of each distinct column type, left to right."""
    seen, out = set(), []
    for col, t in enumerate(np.asarray(terrain.col_types)):
        name = tiles.TERRAIN_TYPES[t]
        if name not in seen:
            seen.add(name)
            out.append((name, terrain.num_levels - 1, col))
    return out


def draw(terrain: tr.TerrainMap, cfg: tr.TerrainConfig, title: str, out: str) -> None:
    """Render `terrain` to `out` (PNG): the map on top, the hardest tile of each type below."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import cm, colors

    heights = np.asarray(terrain.heights)
    stride = max(1, int(np.ceil(max(heights.shape) / MAX_PIXELS)))
    nrow, ncol = heights.shape
    c = terrain.cell_size
    x0, y0 = terrain.origin_x, terrain.origin_y
    x1, y1 = x0 + (ncol - 1) * c, y0 + (nrow - 1) * c
    details = _detail_tiles(terrain)
    n_det = max(len(details), 3)
    fig_w = 16.0
    map_h = min(14.0, fig_w * (y1 - y0) / (x1 - x0) * 0.9)
    fig = plt.figure(figsize=(fig_w, map_h + fig_w / n_det + 1.5))
    grid = fig.add_gridspec(2, n_det, height_ratios=[map_h, fig_w / n_det], hspace=0.25)
    ax = fig.add_subplot(grid[0, :])
    vmin, vmax = _limits(heights)
    ax.imshow(_shade(heights[::stride, ::stride], c * stride, vmin, vmax), origin="lower",
              extent=(x0 - c / 2, x1 + c / 2, y0 - c / 2, y1 + c / 2), interpolation="nearest")
    mappable = cm.ScalarMappable(colors.Normalize(vmin, vmax), cmap="terrain")
    fig.colorbar(mappable, ax=ax, fraction=0.025, pad=0.01, label="z [m]")

    ts, n_lv, n_col = terrain.tile_size, terrain.num_levels, terrain.num_cols
    origins = np.asarray(terrain.origins)
    gx0, gy0 = origins[0, 0, 0] - ts / 2, origins[0, 0, 1] - ts / 2  # tile-grid corner
    for k in range(n_col + 1):
        ax.plot([gx0 + k * ts] * 2, [gy0, gy0 + n_lv * ts], color="k", lw=0.6)
    for k in range(n_lv + 1):
        ax.plot([gx0, gx0 + n_col * ts], [gy0 + k * ts] * 2, color="k", lw=0.6)
    ax.scatter(origins[..., 0].ravel(), origins[..., 1].ravel(), s=6, c="red", marker="x",
               label="spawn origins")
    for k, t in enumerate(np.asarray(terrain.col_types)):
        ax.text(gx0 + (k + 0.5) * ts, gy0 + n_lv * ts + 0.3,
                tiles.TERRAIN_TYPES[t].replace("_", "\n"), ha="center", va="bottom", fontsize=7)
    for lv, d in enumerate(np.asarray(terrain.difficulty)):
        ax.text(gx0 - 0.3, gy0 + (lv + 0.5) * ts, f"L{lv}\nd={d:.2f}", ha="right",
                va="center", fontsize=7)
    ax.set_xlabel("x [m]  (columns: terrain type)")
    ax.set_ylabel("y [m]  (rows: difficulty level)")
    ax.set_title(title, pad=38)
    ax.legend(loc="lower right", fontsize=7)

    t_cells = round(ts / c)
    for k, (name, lv, col) in enumerate(details):
        # Full-resolution close-up with its own colour range: rails and noise are centimetres.
        iy = round((origins[lv, col, 1] - ts / 2 - y0) / c)
        ix = round((origins[lv, col, 0] - ts / 2 - x0) / c)
        tile = heights[iy : iy + t_cells, ix : ix + t_cells]
        lo, hi = _limits(tile)
        sub = fig.add_subplot(grid[1, k])
        sub.imshow(_shade(tile, c, lo, hi), origin="lower", interpolation="nearest",
                   extent=(-ts / 2, ts / 2, -ts / 2, ts / 2))
        param = float(tiles.defining_parameter(cfg, name, terrain.difficulty[lv]))
        label = f"{tiles.PARAMETER_OF[name]} {param:.3g}" if name in tiles.PARAMETER_OF else "-"
        z_lo, z_hi = tile.min() + 0.0, tile.max() + 0.0  # + 0.0 turns -0.0 into 0.0
        sub.set_title(f"{name} L{lv} col {col}\n{label}  z {z_lo:+.2f}..{z_hi:+.2f}", fontsize=7)
        sub.tick_params(labelsize=6)
    fig.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(fig)


def main(argv: list[str]) -> int:
    if cli_parse.print_help(_spec(), argv):
        return 0
    try:
        name, out, seed, overrides = parse_args(argv)
        cfg = tr.preset(name, **overrides)
    except (ValueError, TypeError) as err:  # cli.UsageError is a ValueError
        return cli_parse.fail(err)
    import jax

    terrain = tr.make_terrain(cfg, jax.random.key(seed))
    spec = tr.hfield_spec(cfg)
    title = (f"preset={name} seed={seed}: {spec.ncol} x {spec.nrow} vertices, "
             f"{spec.ncol * spec.cell_size:.0f} m x {spec.nrow * spec.cell_size:.0f} m, "
             f"cell {spec.cell_size} m, z {float(terrain.heights.min()):+.2f}.."
             f"{float(terrain.heights.max()):+.2f} m")
    draw(terrain, cfg, title, out)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
