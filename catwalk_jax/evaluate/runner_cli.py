"""`python -m catwalk_jax.evaluate policy=... out=...`: the gait evaluation's command line.

Its keys are `SPEC` (cli.py's key=value grammar; --help lists them with types and defaults);
`arguments` turns them into runner.evaluate's arguments and `main` runs it. Bad input is a
one-line error and exit code 2, before any folder is touched or anything is compiled.
"""

from __future__ import annotations

import os
import sys
import time
from typing import Sequence

from catwalk_jax import cli, cli_parse
from catwalk_jax.deploy import policy as deploy
from catwalk_jax.deploy import policy_format
from catwalk_jax.evaluate.runner import (
    DEFAULT_COMMANDS,
    EvalError,
    EvalSettings,
    enable_compile_cache,
    evaluate,
    policy_names,
)

EXIT_USAGE = cli.EXIT_USAGE


def _commands(text: str) -> tuple[tuple[float, ...], ...]:
    items = [item.split(":") for item in text.split(",") if item]
    if any(len(parts) != 3 for parts in items):
        raise ValueError(text)
    return tuple(tuple(float(v) for v in parts) for parts in items)


def _level(text: str) -> int | str:
    return text if text == "max" else int(text)


# Lengths take inf and nan here so that EvalSettings.validate names what a length must be.
_LENGTH = cli.Kind("float", float, "a number")
_COMMANDS = cli.Kind("vx:vy:wz,...", _commands, "vx:vy:wz,... e.g. commands=1:0:0,0.5:0:0.5")
_DEFAULT_COMMANDS_TEXT = ",".join(":".join(f"{v:g}" for v in c) for c in DEFAULT_COMMANDS)

SPEC = cli.Spec(
    "python -m catwalk_jax.evaluate",
    "Gait evaluation of exported policies: metrics, plots, a report and videos in one folder.",
    keys=(
        cli.Key("policy", cli.STR, required=True, repeat=True, metavar="PATH",
                help="a policy.npz as PATH or NAME=PATH (repeat to compare; unnamed files are "
                     "named after their run folder)"),
        cli.Key("out", cli.STR, default="", default_text="runs/eval-<time>", aliases=("out_dir",),
                help="the output folder; a non-empty one needs overwrite=true"),
        cli.Key("overwrite", cli.BOOL, default=False,
                help="write into a non-empty out (files of the same name are replaced)"),
        cli.Key("terrain", cli.STR, default="flat", help="terrain preset (terrain.PRESETS)"),
        cli.Key("tile", cli.STR, default=None, default_text="all columns",
                help="terrain type of the columns to use (ground/tiles.py's TERRAIN_TYPES)"),
        cli.Key("level", cli.Kind("int|max", _level, "an integer or max"), default=0,
                help="terrain level (row), or max"),
        cli.Key("episodes", cli.INT, default=4, help="episodes per policy (>= 1)"),
        cli.Key("seconds", _LENGTH, default=10.0, help="episode length, s"),
        cli.Key("video_seconds", _LENGTH, default=6.0, help="video length, s"),
        cli.Key("physics_dt", cli.FLOAT, default=None, default_text="the policy's (0.004)",
                help="physics step, s; must divide each policy's control_dt"),
        cli.Key("warmup_s", _LENGTH, default=1.0,
                help="gait metrics skip the first min(warmup_s, seconds / 2)"),
        cli.Key("commands", _COMMANDS, default=DEFAULT_COMMANDS,
                default_text=_DEFAULT_COMMANDS_TEXT,
                help="episode i runs command i mod len(commands): vx:vy:yaw_rate,..."),
        cli.Key("noise", cli.BOOL, default=False, help="observation noise"),
        cli.Key("dr", cli.BOOL, default=False, help="domain randomization"),
        cli.Key("pushes", cli.BOOL, default=False, help="random pushes"),
        cli.Key("video", cli.BOOL, default=True, help="NAME.mp4 per policy (episode 0)"),
        cli.Key("sweep", cli.BOOL, default=False,
                help="success per (column type, level) over the whole preset"),
        cli.Key("sweep_levels", cli.ints(), default=None, default_text="3 levels",
                help="the sweep's levels (default: easiest to hardest)"),
        cli.Key("seed", cli.INT, default=0, help="terrain, spawn and rollout seed"),
    ),
    groups=(cli.Group("terrain", "a TerrainConfig field over the preset, e.g. "
                                 "terrain.step_height=[0.05,0.2]"),),
    examples=(
        "policy=runs/shaped/policy.npz policy=base=runs/flat/policy.npz terrain=flat "
        "episodes=4 seconds=10 out=runs/eval_flat",
        "policy=P terrain=vision_rough tile=rails level=5 out=D",
        "policy=P terrain=blind_rough sweep=true video=false out=D",
        "protocol=elegance policy=A policy=B name=CFG out=D  (the scorecard; protocol=robustness: "
        "the robustness table)",
    ),
    notes="""Episode i runs command i mod len(commands) on the i-th selected column (nearest the
    centre first), facing +x; noise, domain randomization and pushes are off unless switched on.
    Writes metrics.json (per policy: gait scalars, falls by cause, per terrain type and per
    command; the sweep's success per type and level), report.md (comparison table, pictures),
    the PNGs (footfall and foot trajectories per policy; base height, symmetry, gait shares)
    and NAME.mp4 per policy (episode 0, 480x360, 25 fps); a policy with a depth camera also
    gets NAME_depth.png and the depth view as the video's inset. Bad input: a one-line error
    and exit code 2, before any folder is touched.""",
)  # fmt: skip


def _policy_item(text: str) -> tuple[str | None, str]:
    name, sep, path = text.partition("=")
    return (name, path) if sep else (None, text)


def arguments(argv: Sequence[str]) -> tuple[dict[str, str], str | None, bool, EvalSettings]:
    """key=value arguments -> (policies, out dir or None, overwrite, validated settings).

    Raises cli.UsageError (a bad key or value) or EvalError (a bad combination)."""
    args = cli_parse.parse(SPEC, argv)
    fields = {k.name: args[k.name] for k in SPEC.keys
              if k.name not in ("policy", "out", "overwrite")}  # fmt: skip
    settings = EvalSettings(terrain_overrides=args.groups["terrain"], **fields).validate()
    policies = policy_names([_policy_item(p) for p in args["policy"]])
    return policies, args["out"] or None, args["overwrite"], settings


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if cli_parse.print_help(SPEC, argv):
        return 0
    try:
        policies, out, overwrite, settings = arguments(argv)
        out = out or os.path.join("runs", time.strftime("eval-%Y%m%d-%H%M%S"))
        for path in policies.values():  # fail on a bad file before any import of JAX
            deploy.Policy.load(path)
        enable_compile_cache()
        t0 = time.time()
        results = evaluate(policies, out, overwrite=overwrite, settings=settings)
    except (cli.UsageError, EvalError, policy_format.PolicyFileError) as err:
        return cli_parse.fail(err)
    print(f"done: {results.out_dir} ({time.time() - t0:.1f} s): "
          + ", ".join(p.name for p in results.files if p.suffix in (".md", ".json")))
    return 0
