r"""`python -m catwalk_jax.evaluate protocol=robustness ...`: the robustness sweep's command line.

    python -m catwalk_jax.evaluate protocol=robustness policy=A.npz [policy=B.npz ...] out=DIR \
        [seconds=20] [episodes=1] [variants=nominal,damping,...] [commands=0,4] [overwrite=true]

Runs every policy x variant (deploy/model_variants.py's ROBUSTNESS_GRID, or `variants=`) x the
elegance scorecard's commands in C MuJoCo (evaluate/robustness.py; a vision policy with its
depth camera, deploy/depth_camera.py), writes out/robustness.json and out/robustness.md (one
table per policy: a row per variant, the worst cell of each figure in bold, then each cell's
verdict against issue #38's targets) and prints the md. Bad input: one line `error: ...` on
stderr, exit 2, nothing created.
"""

from __future__ import annotations

import json
import os
import sys
import time
from typing import Sequence

from catwalk_jax import cli, cli_parse
from catwalk_jax.deploy import model_variants as mv
from catwalk_jax.deploy import play
from catwalk_jax.deploy.policy_format import PolicyFileError
from catwalk_jax.evaluate import robustness as rb

PROTOCOL = "robustness"
_COMMANDS_TEXT = "; ".join(f"{i}: {rb.command_label(c)}" for i, c in enumerate(rb.COMMANDS))

SPEC = cli.Spec(
    "python -m catwalk_jax.evaluate",
    "Exported policies in C MuJoCo on Go1 model variants: robustness.json and .md.",
    keys=(
        cli.Key("protocol", cli.STR, help="robustness", required=True, choices=(PROTOCOL,)),
        cli.Key("policy", cli.STR, help="an exported policy.npz, blind or vision (repeat for "
                "several)",
                required=True, repeat=True, metavar="FILE"),
        cli.Key("out", cli.STR, os.path.join("runs", "robustness"), "output folder"),
        cli.Key("seconds", cli.FLOAT, rb.DEFAULT_SECONDS, "scored seconds per episode (after "
                f"{rb.WARMUP_S:g} s not scored)", range=cli.POSITIVE),
        cli.Key("episodes", cli.INT, 1, "episodes per cell", range=cli.AT_LEAST_1),
        cli.Key("variants", cli.STR, "", "comma-separated variant names",
                default_text="all"),
        cli.Key("commands", cli.ints("i,j"), None, f"command indices ({_COMMANDS_TEXT})",
                range=cli.Range(0, len(rb.COMMANDS) - 1), default_text="all"),
        cli.Key("overwrite", cli.BOOL, False, "allow a non-empty out folder"),
    ),
    examples=("protocol=robustness policy=catwalk_jax/policies/blind_rough.npz out=runs/robustness",
              "protocol=robustness policy=A.npz policy=B.npz variants=nominal,second_model "
              "seconds=10 out=DIR"),
    notes="Targets per cell: no fall, xy tracking error <= 0.06 m/s, yaw-rate error <= 0.06 "
          "rad/s, swing apex >= 4 cm on every leg. A vision (recurrent) policy reads its depth "
          "camera, cast in C MuJoCo (deploy/depth_camera.py). "
          "Variants: " + ", ".join(v.name for v in mv.ROBUSTNESS_GRID) + ".",
)  # fmt: skip


def parse(argv: Sequence[str]) -> dict:
    """Arguments -> sweep settings; raises cli.UsageError or PolicyFileError before any file
    is touched."""
    args = cli_parse.parse(SPEC, argv)
    names = [n for n in args["variants"].split(",") if n] or [v.name for v in mv.ROBUSTNESS_GRID]
    try:
        variants = [mv.variant_by_name(n) for n in names]
    except KeyError as err:
        raise cli.UsageError(f"variants={args['variants']!r}: {err.args[0]}") from None
    commands = args["commands"] or tuple(range(len(rb.COMMANDS)))
    policies: dict[str, str] = {}
    for path in args["policy"]:
        play.load_policy(path)  # a bad file fails here
        name = os.path.splitext(os.path.basename(path))[0]
        if name in policies:
            raise cli.UsageError(f"policy={path!r}: a second policy named {name!r}")
        policies[name] = path
    play.check_out(args["out"], args["overwrite"])
    return {"policies": policies, "variants": variants, "out": args["out"],
            "commands": [rb.COMMANDS[i] for i in commands], "seconds": args["seconds"],
            "episodes": args["episodes"]}  # fmt: skip


# ---------------------------------------------------------------------------------------------
# Markdown.


def _cell(value, fmt: str, bold: bool) -> str:
    text = "n/a" if value is None else fmt.format(value)
    return f"**{text}**" if bold else text


def policy_markdown(name: str, entry: dict) -> list[str]:
    """The policy's table (a row per variant, worst variant of each figure in bold), its worst
    cells and the per-cell verdicts."""
    rows, worst = entry["rows"], entry["worst"]
    lines = [f"### {name}", "",
             "| variant | falls | xy err max (m/s) | yaw err max (rad/s) | base height (m) | "
             "apex min (cm) | foot sink (cm) | duty FR/FL/RR/RL | cells passed |",
             "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for variant, row in rows.items():
        def col(figure: str, fmt: str, scale: float = 1.0) -> str:
            value = None if row[figure] is None else row[figure] * scale
            return _cell(value, fmt, worst.get(figure, {}).get("variant") == variant)

        duty = "/".join("n/a" if d is None else f"{d:.2f}" for d in row["duty_factor"] or [])
        lines.append(f"| {variant} | {col('falls', '{:.0f}')} | {col('track_err_xy', '{:.3f}')} | "
                     f"{col('track_err_yaw', '{:.3f}')} | {col('base_height_mean', '{:.3f}')} | "
                     f"{col('apex_min', '{:.1f}', 100)} | {col('foot_sink', '{:.2f}', 100)} | "
                     f"{duty} | {row['passed_cells']}/{row['cells']} |")  # fmt: skip
    lines += ["", "Worst cells: " + "; ".join(
        f"{fig} {_cell(w['value'], '{:.4g}', False)} ({w['variant']}, {w['command']})"
        for fig, w in worst.items()) + ".", ""]  # fmt: skip
    labels = list(next(iter(entry["cells"].values())))
    lines += ["| variant | " + " | ".join(labels) + " |", "|---" * (len(labels) + 1) + "|"]
    for variant, cells in entry["cells"].items():
        verdicts = ["PASS" if c["passed"] else "FAIL: " + ", ".join(
            f for f, ok in c["pass"].items() if not ok) for c in cells.values()]  # fmt: skip
        lines.append(f"| {variant} | " + " | ".join(verdicts) + " |")
    return lines + [""]


def markdown(result: dict) -> str:
    s = result["settings"]
    lines = ["# Robustness sweep", "",
             f"C MuJoCo {s['mujoco']}, flat ground; {s['seconds']:g} s scored per episode after "
             f"{rb.WARMUP_S:g} s not scored, {s['episodes']} episode(s) per cell; commands "
             f"(vx,vy,yaw rate): {'; '.join(s['commands'])}. Rows: the worst over the commands "
             "(falls summed, base height and duty factors averaged); bold: the policy's worst "
             "variant per figure; apex n/a: a leg made no complete stride. Targets per cell: "
             + ", ".join(f"{t.figure} {t.op} {t.bound:g}" for t in rb.TARGETS) + ".", ""]
    for name, entry in result["policies"].items():
        lines += policy_markdown(name, entry)
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------
# Entry point.


def run(settings: dict) -> dict:
    import mujoco

    t0 = time.time()
    result = rb.sweep(settings["policies"], settings["variants"], settings["commands"],
                      settings["seconds"], settings["episodes"],
                      say=lambda m: print(f"[robustness] {m}", file=sys.stderr, flush=True))
    result["settings"] = {
        "policies": settings["policies"], "variants": [v.name for v in settings["variants"]],
        "variant_changes": {v.name: v.changes() for v in settings["variants"]},
        "commands": [rb.command_label(c) for c in settings["commands"]],
        "seconds": settings["seconds"], "warmup_s": rb.WARMUP_S,
        "episodes": settings["episodes"], "mujoco": mujoco.__version__,
        "targets": [vars(t) for t in rb.TARGETS],
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"), "wall_s": round(time.time() - t0, 1),
    }  # fmt: skip
    return result


def write(out: str, result: dict) -> str:
    os.makedirs(out, exist_ok=True)
    text = markdown(result)
    with open(os.path.join(out, "robustness.json"), "w") as f:
        json.dump(result, f, indent=1)
    with open(os.path.join(out, "robustness.md"), "w") as f:
        f.write(text + "\n")
    return text


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if cli_parse.print_help(SPEC, argv):
        return 0
    try:
        settings = parse(argv)
    except (cli.UsageError, PolicyFileError) as err:
        return cli_parse.fail(err)
    result = run(settings)
    print(write(settings["out"], result))
    print(f"done: {settings['out']} ({result['settings']['wall_s']} s): robustness.json, "
          "robustness.md")
    return 0
