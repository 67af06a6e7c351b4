"""The robustness sweep: shipped policies in C MuJoCo on model variants they were not trained on.

Each cell is one policy x one `deploy.model_variants.ModelVariant` x one of the elegance
scorecard's commands (`scorecard.Protocol().commands`), run on its flat tile with
play's C MuJoCo loop (`mujoco_sim.Runner` on the variant's model, `mujoco_sim.run_loop`; a
recurrent vision policy keeps its GRU state and reads its depth camera, deploy/depth_camera.py).
The first `Protocol.settle_s` of an episode is not scored (the start from standing); falls
count over the whole episode. Figures of a cell (`cell_figures`) come from `sim2sim.gait_record` and
`gait.compute_metrics`, plus the stance feet's penetration depth from MuJoCo's contact dist;
`TARGETS` are issue #38's. Command line and tables: robustness_cli.py.

    result = sweep({"blind_rough": "catwalk_jax/policies/blind_rough.npz"}, ROBUSTNESS_GRID)
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from catwalk_jax.deploy import model_variants as mv
from catwalk_jax.deploy import mujoco_sim, play, sim2sim
from catwalk_jax.evaluate import gait, gait_record
from catwalk_jax.evaluate import scorecard as sc

PROTOCOL = sc.Protocol()
COMMANDS: tuple[tuple[float, float, float], ...] = PROTOCOL.commands
WARMUP_S = PROTOCOL.settle_s
DEFAULT_SECONDS = PROTOCOL.scored_s


@dataclasses.dataclass(frozen=True)
class Target:
    """A cell passes a figure when `value op bound` holds (no value: no pass)."""

    figure: str
    op: str  # "<=" or ">="
    bound: float

    def met(self, value: float | None) -> bool:
        if value is None or not math.isfinite(value):
            return False
        return value <= self.bound if self.op == "<=" else value >= self.bound


# Issue #38's targets for every cell.
TARGETS = (Target("falls", "<=", 0), Target("track_err_xy", "<=", 0.06),
           Target("track_err_yaw", "<=", 0.06), Target("apex_min", ">=", 0.04))  # fmt: skip


def command_label(command: Sequence[float]) -> str:
    return ",".join(f"{c:g}" for c in command)


def _finite(x) -> float | None:
    return float(x) if x is not None and math.isfinite(x) else None


def stance_sink(sinks: np.ndarray, contact: np.ndarray) -> float | None:
    """Mean penetration depth (m) over the steps and feet in stance; None without stance.

    sinks, contact: [T, 4] per step and foot."""
    stance = np.asarray(contact, bool)
    return float(np.asarray(sinks)[stance].mean()) if stance.any() else None


def cell_figures(steps: list, sinks: np.ndarray, dt: float, mass: float, sigma: float,
                 warmup_steps: int) -> dict:
    """The figures of one cell from mujoco_sim.run_loop's step records and per-step foot sinks
    [T, 4]
    (the first `warmup_steps` not scored, their falls counted), with a verdict per target."""
    falls = int(sum(bool(step[2]) for step in steps))
    scored = steps[warmup_steps:]
    s = sim2sim.summarize(scored, dt, mass, sigma)["scalars"] if scored else {}
    apex = [_finite(s.get(f"clearance_{leg}")) for leg in gait_record.LEGS]
    apex_min = None if any(a is None for a in apex) else min(apex)
    apex_leg = None if apex_min is None else gait_record.LEGS[int(np.argmin(apex))]
    contact = np.stack([step[0]["foot_contact"] for step in scored]) if scored else np.zeros((0, 4))
    figures = {
        "falls": falls, "track_err_xy": _finite(s.get("track_err_xy")),
        "track_err_yaw": _finite(s.get("track_err_yaw")),
        "base_height_mean": _finite(s.get("base_height_mean")),
        "apex_min": apex_min, "apex_min_leg": apex_leg,
        "foot_sink": stance_sink(sinks[warmup_steps:], contact),
        "duty_factor": [_finite(s.get(f"duty_factor_{leg}")) for leg in gait_record.LEGS],
    }  # fmt: skip
    figures["pass"] = {t.figure: t.met(figures[t.figure]) for t in TARGETS}
    figures["passed"] = all(figures["pass"].values())
    return figures


def run_cell(scene: mujoco_sim.Scene, policy, sensor, variant: mv.ModelVariant,
             command: Sequence[float], seconds: float, episodes: int = 1) -> dict:
    """`episodes` episodes of WARMUP_S + seconds on the variant, their figures pooled.

    C MuJoCo is deterministic: repeated episodes spawn at headings spread over the circle (the
    command is in the body frame, so only the numerics differ)."""
    model = mv.apply(scene.mj_model, variant)
    dt = scene.env.cfg.control_dt
    n_warm, n_steps = round(WARMUP_S / dt), round((WARMUP_S + seconds) / dt)
    feet = np.array(scene.env.static.ids.foot_geoms)
    figures, t0 = [], time.perf_counter()
    for episode in range(episodes):
        runner = mujoco_sim.Runner(scene, policy, 2 * math.pi * episode / episodes, model=model,
                                   settle_s=variant.settle_s,
                                   latency_steps=variant.latency_steps, sensor=sensor)  # fmt: skip
        sinks: list[np.ndarray] = []
        # run_loop's progress hook runs after each step; after a fall it sees the respawned
        # robot (one stale step per fall, an acceptable error in a mean over the episode).
        result = mujoco_sim.run_loop(runner, np.asarray(command, np.float64), n_steps,
                                     progress=lambda *_: sinks.append(mv.foot_sink(
                                         runner.model, runner.data, feet)))  # fmt: skip
        figures.append(cell_figures(result["steps"], np.asarray(sinks), dt,
                                    float(np.sum(model.body_mass[1:])),
                                    scene.env.cfg.tracking_sigma, n_warm))  # fmt: skip
    pooled = pool(figures)
    pooled["wall_s"] = round(time.perf_counter() - t0, 2)
    return pooled


def pool(episodes: list[dict]) -> dict:
    """One cell's figures over its episodes: falls summed, the worst of each target figure,
    means of the rest."""
    if len(episodes) == 1:
        return dict(episodes[0])

    def values(key):
        return [e[key] for e in episodes if e[key] is not None]

    def mean(key):
        v = values(key)
        return float(np.mean(v)) if v else None

    apex = values("apex_min")
    out = {"falls": sum(e["falls"] for e in episodes),
           "track_err_xy": max(values("track_err_xy"), default=None),
           "track_err_yaw": max(values("track_err_yaw"), default=None),
           "base_height_mean": mean("base_height_mean"),
           "apex_min": min(apex) if len(apex) == len(episodes) else None,
           "apex_min_leg": min(episodes, key=lambda e: e["apex_min"] or -1.0)["apex_min_leg"],
           "foot_sink": mean("foot_sink"),
           "duty_factor": [_finite(np.nanmean([np.nan if e["duty_factor"][i] is None
                                               else e["duty_factor"][i] for e in episodes]))
                           for i in range(4)]}  # fmt: skip
    out["pass"] = {t.figure: t.met(out[t.figure]) for t in TARGETS}
    out["passed"] = all(out["pass"].values())
    return out


# ---------------------------------------------------------------------------------------------
# Per variant and worst cells.

# Figure -> (how the variant row aggregates the commands, which direction is worse).
ROW_FIGURES = {"falls": ("sum", "max"), "track_err_xy": ("max", "max"),
               "track_err_yaw": ("max", "max"), "base_height_mean": ("mean", "min"),
               "apex_min": ("min", "min"), "foot_sink": ("max", "max")}  # fmt: skip


def variant_row(cells: Mapping[str, dict]) -> dict:
    """A variant's figures over its commands (`cells`: {command label: figures})."""
    row = {}
    for figure, (how, _) in ROW_FIGURES.items():
        v = [c[figure] for c in cells.values() if c[figure] is not None]
        missing = len(v) < len(cells) and figure == "apex_min"  # a leg without strides
        agg = {"sum": sum, "max": max, "min": min, "mean": lambda x: float(np.mean(x))}[how]
        row[figure] = None if not v or missing else agg(v)
    duty = np.array([[np.nan if d is None else d for d in c["duty_factor"]]
                     for c in cells.values()])  # fmt: skip
    row["duty_factor"] = [_finite(x) for x in np.nanmean(duty, axis=0)] if duty.size else None
    row["passed_cells"] = sum(c["passed"] for c in cells.values())
    row["cells"] = len(cells)
    return row


def worst_cells(table: Mapping[str, Mapping[str, dict]]) -> dict:
    """Per figure, the worst cell of one policy: {figure: {variant, command, value}}
    (`table`: {variant: {command label: figures}}); a missing apex is the worst, and without
    falls there is no worst falls cell."""
    worst = {}
    for figure, (_, direction) in ROW_FIGURES.items():
        cands = [(variant, label, c[figure]) for variant, cells in table.items()
                 for label, c in cells.items()]  # fmt: skip
        sign = 1.0 if direction == "max" else -1.0
        missing = [c for c in cands if c[2] is None]
        pick = missing[0] if missing and figure == "apex_min" else max(
            (c for c in cands if c[2] is not None), key=lambda c: sign * c[2], default=None)
        if pick is not None and not (figure == "falls" and pick[2] == 0):  # none is no worst
            worst[figure] = {"variant": pick[0], "command": pick[1], "value": pick[2]}
    return worst


def sweep(policies: Mapping[str, str], variants: Sequence[mv.ModelVariant],
          commands: Sequence[Sequence[float]] = COMMANDS, seconds: float = DEFAULT_SECONDS,
          episodes: int = 1, say: Callable[[str], None] = lambda _: None) -> dict:
    """Every policy x variant x command; {"policies": {name: {"cells", "rows", "worst"}}}."""
    result = {"policies": {}}
    for name, path in policies.items():
        policy = play.load_policy(path)
        cfg = mujoco_sim.PlayConfig(policy=path, terrain="flat", seconds=WARMUP_S + seconds,
                                    terrain_overrides=PROTOCOL.terrain_overrides())  # fmt: skip
        scene = mujoco_sim.build_scene(cfg, policy)
        sensor = mujoco_sim.make_sensor(scene.env)  # one compile for the policy's cells
        table: dict[str, dict[str, dict]] = {}
        for variant in variants:
            table[variant.name] = {}
            for command in commands:
                cell = run_cell(scene, policy, sensor, variant, command, seconds, episodes)
                table[variant.name][command_label(command)] = cell
                say(f"{name} {variant.name} {command_label(command)}: falls {cell['falls']}, "
                    f"xy {_fmt(cell['track_err_xy'])}, yaw {_fmt(cell['track_err_yaw'])}, "
                    f"apex {_fmt(cell['apex_min'])} ({cell['wall_s']} s)")
        result["policies"][name] = {
            "file": path, "cells": table,
            "rows": {v: variant_row(cells) for v, cells in table.items()},
            "worst": worst_cells(table),
        }  # fmt: skip
    return result


def _fmt(x) -> str:
    return "n/a" if x is None else f"{x:.3f}"
