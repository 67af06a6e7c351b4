"""Has a training run converged? Reads run folders' metrics.jsonl and prints, per run, where
the return, the tracking terms and the curriculum level stood at fractions of its wall time and
how much each still moved over the last quarter.

    python benchmarks/convergence.py RUN_DIR [RUN_DIR ...] [--tail 0.25] [--tol 0.02]
        [--level-tol 0.1] [--json FILE]

A run counts as converged when, between the start and the end of the last `tail` of its wall
time, the return and the linear tracking term moved by less than `tol` (relative) and the mean
curriculum level by less than `level_tol` levels (a level still climbing means the policy has
not met its hardest terrain yet). Each figure is the mean of the rows within 5 % of the wall
time of its point, so one noisy log row does not decide. A converged level need not be the top:
a policy promoted in every episode settles at the stationary distribution (see the README).
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

KEYS = {"return": "episode/return", "lin": "env/reward/tracking_lin_vel",
        "yaw": "env/reward/tracking_ang_vel", "level": "env/terrain/level"}  # fmt: skip
FRACTIONS = (0.25, 0.5, 0.75, 1.0)
WINDOW = 0.05  # of the wall time, either side of a sample point


def read_rows(run_dir: str) -> list[dict]:
    path = os.path.join(run_dir, "metrics.jsonl")
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{run_dir}: no metrics.jsonl (not a run folder)")
    with open(path) as f:
        rows = [json.loads(line) for line in f if line.strip()]
    if len(rows) < 4:
        raise ValueError(f"{path}: {len(rows)} rows, at least 4 are needed")
    return rows


def value_at(rows: list[dict], key: str, fraction: float) -> float:
    """Mean of `key` over the rows within WINDOW of `fraction` of the run's wall time
    (the nearest row when the window holds none); NaN rows are skipped."""
    wall = np.array([r["wall_s"] for r in rows], float)
    values = np.array([r.get(key, np.nan) for r in rows], float)
    t = fraction * wall[-1]
    near = (np.abs(wall - t) <= WINDOW * wall[-1]) & np.isfinite(values)
    if not near.any():
        finite = np.flatnonzero(np.isfinite(values))
        if not len(finite):
            return float("nan")
        return float(values[finite[np.argmin(np.abs(wall[finite] - t))]])
    return float(values[near].mean())


def report(rows: list[dict], tail: float = 0.25, tol: float = 0.02, level_tol: float = 0.1) -> dict:
    """{"at": {fraction: {name: value}}, "tail_change": {name: relative change over the
    last `tail`}, "level_change" (levels), "converged": bool, "wall_s", "env_steps"}."""
    at = {f: {name: value_at(rows, key, f) for name, key in KEYS.items()} for f in FRACTIONS}
    start = {name: value_at(rows, key, 1.0 - tail) for name, key in KEYS.items()}
    end = at[1.0]
    change = {name: (end[name] - start[name]) / max(abs(start[name]), 1e-9) for name in KEYS}
    level_change = end["level"] - start["level"]
    level_settled = not np.isfinite(level_change) or abs(level_change) < level_tol  # NaN: no level
    converged = all(abs(change[name]) < tol for name in ("return", "lin")) and level_settled
    return {"at": at, "tail_change": change, "level_change": float(level_change),
            "converged": bool(converged),
            "wall_s": float(rows[-1]["wall_s"]), "env_steps": int(rows[-1]["env_steps"])}


def format_report(name: str, rep: dict, tail: float) -> str:
    lines = [f"{name}: {rep['wall_s']:.0f} s, {rep['env_steps'] / 1e6:.1f} M env steps"]
    lines.append(f"  {'at wall time':<14}" + "".join(f"{k:>10}" for k in KEYS))
    for f, values in rep["at"].items():
        label = f"{f:.0%} ({f * rep['wall_s']:.0f} s)"
        lines.append(f"  {label:<14}" + "".join(f"{values[k]:>10.4g}" for k in KEYS))
    label = f"last {tail:.0%}"
    lines.append(f"  {label:<14}" + "".join(f"{rep['tail_change'][k]:>+10.1%}" for k in KEYS))
    lines.append(f"  level {rep['level_change']:+.2f} over the last {tail:.0%}; "
                 + ("converged" if rep["converged"] else "NOT converged (still moving)"))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="run folders (each with metrics.jsonl)")
    parser.add_argument("--tail", type=float, default=0.25, help="share of the wall time judged")
    parser.add_argument("--tol", type=float, default=0.02, help="relative change allowed")
    parser.add_argument("--level-tol", type=float, default=0.1, help="levels allowed")
    parser.add_argument("--json", default="", help="also write the reports to this file")
    args = parser.parse_args(argv)
    if not 0.0 < args.tail < 1.0:
        parser.error(f"--tail {args.tail}: must be in (0, 1)")
    if args.tol <= 0.0 or args.level_tol <= 0.0:
        parser.error(f"--tol {args.tol} / --level-tol {args.level_tol}: must be > 0")
    reports = {}
    for run in args.runs:
        name = os.path.basename(os.path.normpath(run))
        try:
            reports[name] = report(read_rows(run), args.tail, args.tol, args.level_tol)
        except (OSError, ValueError) as err:
            print(f"error: {str(err).splitlines()[0]}", file=sys.stderr)
            return 2
        print(format_report(name, reports[name], args.tail), flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(reports, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
