"""Pictures and tables of gait metrics: footfall diagrams, foot trajectories, base height,
symmetry and gait-share charts (PNG, matplotlib's Agg canvas), and a markdown comparison table.

Single-policy plots read a `gait_record.GaitRecord` (and its `GaitReport` where stride windows
are shown); multi-policy charts read `{policy name: GaitReport.scalars}`. Figures are built
with `matplotlib.figure.Figure`, never pyplot, so nothing touches a display or global state.

`python -m catwalk_jax.evaluate.plots out=DIR` writes every plot and the table for the synthetic
gaits of gait_synthetic.py.
"""

from __future__ import annotations

import math
import pathlib
import sys
from typing import Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from catwalk_jax import cli, cli_parse
from catwalk_jax.evaluate import gait, gait_events, gait_record, gait_synthetic
from catwalk_jax.evaluate.gait import GaitReport
from catwalk_jax.evaluate.gait_events import GAITS
from catwalk_jax.evaluate.gait_record import LEGS, GaitRecord

# The paper's Fig. 2 draws the front-left foot blue and the front-right foot red.
LEG_COLORS = {"FR": "#d62728", "FL": "#1f77b4", "RR": "#ff9f4a", "RL": "#6baed6"}
GAIT_COLORS = {
    "walk": "#2ca02c", "trot": "#1f77b4", "pace": "#9467bd", "bound": "#ff7f0e",
    "pronk": "#d62728", "canter": "#e377c2", "gallop": "#8c564b",
    "three_legged": "#bcbd22", "other": "#b0b0b0",
}  # fmt: skip
DPI = 120

PathLike = str | pathlib.Path


def _save(fig: Figure, path: PathLike) -> pathlib.Path:
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    return path


def _episode(record: GaitRecord, n: int) -> GaitRecord:
    """Episode n of a record as a one-episode record [T, 1, ...]."""
    return gait_record.select_episodes(record, [n])


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, length) of each run of True in a [T] mask."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return list(zip(starts.tolist(), (ends - starts).tolist()))


def _window(record: GaitRecord, start_s: float, duration_s: float | None) -> slice:
    t_len = record.shape[0]
    a = min(int(round(start_s / record.dt)), t_len - 1)
    b = t_len if duration_s is None else min(t_len, a + int(round(duration_s / record.dt)))
    return slice(a, b)


def plot_footfall(
    record: GaitRecord,
    path: PathLike,
    *,
    report: GaitReport | None = None,
    episode: int = 0,
    start_s: float = 0.0,
    duration_s: float | None = 2.0,
    title: str | None = None,
    min_air_steps: int = 2,
) -> pathlib.Path:
    """Footfall (Hildebrand) diagram: stance bars per leg over time, flight phases shaded,
    and a strip with the gait class of every stride window (from `report`, computed when None).
    Contacts are debounced as in `gait.compute_metrics` (pass the same `min_air_steps`).
    """
    rec = _episode(record, episode)
    own_id = episode if report is not None else 0  # the report's index of this episode
    if report is None:
        report = gait.compute_metrics(rec, min_air_steps=min_air_steps)
    win = _window(rec, start_s, duration_s)
    dt, t0 = rec.dt, win.start * rec.dt
    contact = gait_events.debounce_contacts(np.asarray(rec.contact, bool), min_air_steps)[win, 0]
    contact &= np.asarray(rec.alive, bool)[win, 0, None]
    fig = Figure(layout="constrained", figsize=(10, 3.2))
    ax = fig.add_subplot()
    for row, leg in enumerate(LEGS):
        y = len(LEGS) - row
        spans = [(t0 + a * dt, n * dt) for a, n in _runs(contact[:, row])]
        ax.broken_barh(spans, (y - 0.35, 0.7), facecolors=LEG_COLORS[leg], edgecolor="k", lw=0.4)
    flight = ~contact.any(axis=1) & np.asarray(rec.alive, bool)[win, 0]
    for a, n in _runs(flight):
        ax.axvspan(t0 + a * dt, t0 + (a + n) * dt, color="#d62728", alpha=0.12, lw=0)
    dead = ~np.asarray(rec.alive, bool)[win, 0]
    for a, n in _runs(dead):
        ax.axvspan(t0 + a * dt, t0 + (a + n) * dt, color="k", alpha=0.25, lw=0)
    own = report.window_episode == own_id
    shown = set()
    for a, b, g in zip(report.window_start[own], report.window_end[own],
                       np.asarray(report.window_gait, object)[own]):  # fmt: skip
        if b * dt > t0 and a * dt < t0 + contact.shape[0] * dt:
            ax.broken_barh([(a * dt, (b - a) * dt)], (4.6, 0.5), facecolors=GAIT_COLORS[g],
                           edgecolor="w", lw=1.0)  # fmt: skip
            shown.add(g)
    ax.set_yticks([len(LEGS) - i for i in range(len(LEGS))] + [4.85], [*LEGS, "gait"])
    ax.set_ylim(0.4, 5.3)
    ax.set_xlim(t0, t0 + contact.shape[0] * dt)
    ax.set_xlabel("time (s)")
    handles = [Patch(color=GAIT_COLORS[g], label=g) for g in GAITS if g in shown]
    handles.append(Patch(color="#d62728", alpha=0.12, label="flight (no foot down)"))
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8)
    up = np.asarray(rec.alive, bool)[win, 0]
    duty, flight_share = (contact[up].mean(), flight[up].mean()) if up.any() else (np.nan,) * 2
    ax.set_title(title or f"Footfall diagram, episode {episode}: bars = stance; in view: duty "
                 f"factor {duty:.2f}, flight {flight_share:.0%}")  # fmt: skip
    return _save(fig, path)


def plot_foot_trajectories(
    record: GaitRecord,
    path: PathLike,
    *,
    episode: int = 0,
    start_s: float = 0.0,
    duration_s: float | None = 1.5,
    title: str | None = None,
) -> pathlib.Path:
    """Side view of the foot paths (like the paper's Fig. 2): forward distance along the
    heading at `start_s` vs clearance above the ground, one row per leg, touchdowns marked."""
    rec = _episode(record, episode)
    win = _window(rec, start_s, duration_s)
    alive = np.asarray(rec.alive, bool)[win, 0]
    pos = np.asarray(rec.foot_pos)[win, 0]  # [W, 4, 3]
    yaw = float(np.asarray(rec.base_rpy)[win.start, 0, 2])
    origin = np.asarray(rec.base_pos)[win.start, 0, :2]
    fwd = (pos[..., :2] - origin) @ np.array([math.cos(yaw), math.sin(yaw)])  # [W, 4]
    clear = np.asarray(rec.foot_clearance)[win, 0]
    contact = np.asarray(rec.contact, bool)[win, 0]
    report = gait.compute_metrics(rec)
    top = max(0.08, 1.15 * float(np.nanmax(np.where(alive[:, None], clear, np.nan))))
    fig = Figure(layout="constrained", figsize=(10, 6.5))
    axes = fig.subplots(len(LEGS), 1, sharex=True, sharey=True)
    for row, (ax, leg) in enumerate(zip(axes, LEGS)):
        x, z, c = fwd[alive, row], clear[alive, row], contact[alive, row]
        ax.plot(x, z, color=LEG_COLORS[leg], lw=1.8, label="foot path")
        ax.plot(x[c], z[c], "o", ms=2.5, color="k", label="in contact")
        touch = np.flatnonzero(c[1:] & ~c[:-1]) + 1
        ax.plot(x[touch], z[touch], "v", ms=7, color=LEG_COLORS[leg], mec="k", label="touchdown")
        ax.axhline(0.0, color="0.5", lw=0.8)
        ax.set_ylabel(f"{leg}\nclearance (m)")
        per = report.per_leg
        ax.text(0.995, 0.93, f"stride {per['stride_length'][row]:.3f} m, apex "
                f"{per['clearance'][row]:.3f} m", transform=ax.transAxes, ha="right", va="top",
                fontsize=8)  # fmt: skip
        ax.set_ylim(-0.01, top)
    axes[0].legend(loc="upper left", fontsize=8, ncol=3)
    axes[-1].set_xlabel("forward distance along the initial heading (m)")
    fig.suptitle(title or f"Foot trajectories, side view, episode {episode} "
                 f"({win.start * rec.dt:.1f}-{win.stop * rec.dt:.1f} s)")  # fmt: skip
    return _save(fig, path)


def plot_base_height(
    records: GaitRecord | Mapping[str, GaitRecord],
    path: PathLike,
    *,
    episode: int = 0,
    target: float | None = 0.31,
    duration_s: float | None = None,
    title: str | None = None,
) -> pathlib.Path:
    """Base height above the ground over time for one episode of each policy."""
    records = records if isinstance(records, Mapping) else {"policy": records}
    fig = Figure(layout="constrained", figsize=(10, 3.2))
    ax = fig.add_subplot()
    for i, (name, rec) in enumerate(records.items()):
        win = _window(rec, 0.0, duration_s)
        h = np.asarray(rec.base_height, float)[win, episode]
        h = np.where(np.asarray(rec.alive, bool)[win, episode], h, np.nan)
        t = np.arange(win.start, win.stop) * rec.dt
        ax.plot(t, h, lw=1.4, color=f"C{i}",
                label=f"{name}: {np.nanmean(h):.3f} ± {np.nanstd(h):.3f} m")  # fmt: skip
    if target is not None:
        ax.axhline(target, color="k", ls="--", lw=1.0, label=f"target {target:.2f} m")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("base height above ground (m)")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    ax.set_title(title or f"Base height, episode {episode} (legend: mean ± std)")
    return _save(fig, path)


SYMMETRY_QUANTITIES = ("stride_length", "swing_time", "clearance", "duty_factor")


def plot_symmetry(
    results: Mapping[str, Mapping[str, float]], path: PathLike, *, title: str | None = None
) -> pathlib.Path:
    """Robinson symmetry indices per quantity (left/right and fore/hind) and the L/R phase
    error, bars side by side per policy; lower is more symmetric."""
    names = list(results)
    fig = Figure(layout="constrained", figsize=(12, 3.8))
    axes = fig.subplots(1, 3, gridspec_kw={"width_ratios": [4, 4, 1.4]})
    width = 0.8 / max(len(names), 1)
    x = np.arange(len(SYMMETRY_QUANTITIES))
    for ax, kind, label in ((axes[0], "lr", "left / right"), (axes[1], "fh", "fore / hind")):
        for i, name in enumerate(names):
            vals = [results[name].get(f"si_{kind}_{q}", np.nan) for q in SYMMETRY_QUANTITIES]
            bars = ax.bar(x + (i - (len(names) - 1) / 2) * width, np.nan_to_num(vals), width,
                          color=f"C{i}", label=name)  # fmt: skip
            labels = ["n/a" if np.isnan(v) else f"{v:.2f}" for v in vals]
            ax.bar_label(bars, labels, fontsize=6.5, padding=1)
        ax.axhline(0.1, color="k", ls=":", lw=1.0, label="SI = 0.1 (10 %)")
        ax.set_xticks(x, [q.replace("_", "\n") for q in SYMMETRY_QUANTITIES])
        ax.set_ylabel("symmetry index 2|a-b|/(a+b)")
        ax.set_title(f"{label} symmetry index")
        ax.set_ylim(0, max(0.25, 1.12 * ax.get_ylim()[1]))
    axes[0].legend(fontsize=8, loc="upper left")
    for i, name in enumerate(names):
        v = results[name].get("phase_error_lr", np.nan)
        bars = axes[2].bar(i, np.nan_to_num(v), color=f"C{i}")
        axes[2].bar_label(bars, ["n/a" if np.isnan(v) else f"{v:.2f}"], fontsize=7, padding=1)
    axes[2].set_xticks(range(len(names)), names, rotation=30, ha="right")
    axes[2].set_ylim(0, 0.56)
    axes[2].set_ylabel("|phase(L) - phase(R) - 0.5| (cycles)")
    axes[2].set_title("L/R phase error")
    fig.suptitle(title or "Gait symmetry (0 = perfectly symmetric; n/a = no strides)")
    return _save(fig, path)


def plot_gait_shares(
    results: Mapping[str, Mapping[str, float]], path: PathLike, *, title: str | None = None
) -> pathlib.Path:
    """Stacked bars: share of stride windows classified as each gait, one bar per policy."""
    names = list(results)
    fig = Figure(layout="constrained", figsize=(1.6 * len(names) + 3.5, 4.2))
    ax = fig.add_subplot()
    bottom = np.zeros(len(names))
    for g in GAITS:
        share = np.array([results[n].get(f"gait_share_{g}", 0.0) for n in names])
        ax.bar(names, share, 0.6, bottom=bottom, color=GAIT_COLORS[g], label=g, edgecolor="w")
        for i, v in enumerate(share):
            if v >= 0.06:
                ax.text(i, bottom[i] + v / 2, f"{v:.0%}", ha="center", va="center", fontsize=8)
        bottom += share
    ax.set_ylim(0, 1)
    ax.set_ylabel("share of strides")
    ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8, title="gait")
    strides = ", ".join(f"{n}: {int(results[n].get('num_strides', 0))}" for n in names)
    ax.set_title(title or f"Gait classes per stride (strides {strides})", fontsize=10)
    return _save(fig, path)


def plot_policy(
    record: GaitRecord, report: GaitReport, out_dir: PathLike, name: str
) -> list[pathlib.Path]:
    """Footfall, foot-trajectory and base-height plots of one policy; returns the paths."""
    out = pathlib.Path(out_dir)
    return [
        plot_footfall(record, out / f"{name}_footfall.png", report=report),
        plot_foot_trajectories(record, out / f"{name}_foot_trajectories.png"),
        plot_base_height(record, out / f"{name}_base_height.png"),
    ]


# (key, label, format, direction: +1 higher is better, -1 lower is better, 0 neither)
TABLE_ROWS = (
    ("success_rate", "success rate", "{:.0%}", 1),
    ("track_err_xy", "tracking error xy (m/s)", "{:.3f}", -1),
    ("track_err_yaw", "tracking error yaw (rad/s)", "{:.3f}", -1),
    ("track_term_xy", "lin tracking term (share of max)", "{:.3f}", 1),
    ("track_term_yaw", "yaw tracking term (share of max)", "{:.3f}", 1),
    *((f"gait_share_{g}", f"{g.replace('_', '-')} strides", "{:.0%}",
       -1 if g in ("pronk", "three_legged") else 0) for g in GAITS),  # fmt: skip
    ("flight_share", "flight (no foot down)", "{:.1%}", -1),
    ("duty_factor", "duty factor", "{:.2f}", 0),
    ("stride_length", "stride length (m)", "{:.3f}", 0),
    ("stride_freq", "stride frequency (Hz)", "{:.2f}", 0),
    ("clearance", "swing apex clearance (m)", "{:.3f}", 0),
    ("si_lr_stride_length", "SI L/R stride length", "{:.3f}", -1),
    ("si_lr_swing_time", "SI L/R swing time", "{:.3f}", -1),
    ("si_lr_clearance", "SI L/R clearance", "{:.3f}", -1),
    ("si_lr_duty_factor", "SI L/R duty factor", "{:.3f}", -1),
    ("phase_error_lr", "L/R phase error (cycles)", "{:.3f}", -1),
    ("base_height_mean", "base height mean (m)", "{:.3f}", 0),
    ("base_height_std", "base height std (m)", "{:.4f}", -1),
    ("roll_rms", "roll RMS (rad)", "{:.3f}", -1),
    ("pitch_rms", "pitch RMS (rad)", "{:.3f}", -1),
    ("slip", "foot slip (m/s)", "{:.3f}", -1),
    ("penetration", "foot penetration, mean in stance (m)", "{:.4f}", -1),
    ("penetration_max", "foot penetration, max (m)", "{:.4f}", -1),
    ("touchdown_vz", "touchdown speed (m/s)", "{:.3f}", -1),
    ("peak_force_bw", "peak contact force (body weights)", "{:.2f}", -1),
    ("cot", "cost of transport", "{:.2f}", -1),
)


def comparison_table(
    results: Mapping[str, Mapping[str, float]], rows: Sequence[tuple] = TABLE_ROWS
) -> str:
    """Markdown table, one column per policy, one row per metric; the best value is bold.

    Args:
      results: {policy name: GaitReport.scalars}; missing or NaN values print as "-".
      rows: (key, label, format, direction) tuples; direction +1 / -1 bolds the max / min.
    """
    names = list(results)
    lines = ["| metric | " + " | ".join(names) + " |", "|---|" + "---:|" * len(names)]
    for key, label, fmt, direction in rows:
        values = [results[n].get(key) for n in names]
        texts = ["-" if v is None or not math.isfinite(v) else fmt.format(v) for v in values]
        finite = [v for v, t in zip(values, texts) if t != "-"]
        best = None
        if direction and len({t for t in texts if t != "-"}) > 1:
            best = fmt.format(max(finite) if direction > 0 else min(finite))
        cells = [f"**{t}**" if t == best else t for t in texts]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def demo(out_dir: PathLike) -> list[pathlib.Path]:
    """Write every plot and the comparison table for the synthetic demo policies."""
    out = pathlib.Path(out_dir)
    records = gait_synthetic.demo_records()
    results = {name: gait.compute_metrics(rec).scalars for name, rec in records.items()}
    paths = []
    for name, episode in (("shaped", 0), ("flat_baseline", 0), ("rough_unmirrored", 0)):
        paths.append(plot_footfall(records[name], out / f"footfall_{name}.png", episode=episode))
    for name in ("shaped", "flat_baseline"):
        paths.append(plot_foot_trajectories(records[name], out / f"foot_traj_{name}.png"))
    paths.append(plot_base_height(records, out / "base_height.png", duration_s=3.0))
    paths.append(plot_symmetry(results, out / "symmetry.png"))
    paths.append(plot_gait_shares(results, out / "gait_shares.png"))
    (out / "comparison.md").write_text(comparison_table(results))
    paths.append(out / "comparison.md")
    return paths


DEMO_SPEC = cli.Spec(
    "python -m catwalk_jax.evaluate.plots",
    "Every plot and the comparison table for the synthetic gaits of gait_synthetic.py.",
    keys=(cli.Key("out", cli.STR, "runs/plots_demo", "output folder"),),
)


def main(argv: Sequence[str]) -> int:
    if cli_parse.print_help(DEMO_SPEC, argv):
        return 0
    try:
        args = cli_parse.parse(DEMO_SPEC, argv)
    except cli.UsageError as err:
        return cli_parse.fail(err)
    for p in demo(args["out"]):
        print(p)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
