r"""The elegance scorecard's runner and command line (definitions: docs/elegance.md).

    python -m catwalk_jax.evaluate protocol=elegance policy=A.npz policy=B.npz policy=C.npz \
        name=CONFIG out=DIR [episodes=4] [baseline=PATH] [overwrite=true]
    python -m catwalk_jax.evaluate protocol=compare a=DIR1/scorecard.json b=DIR2/scorecard.json

`protocol=elegance`: the policies are the training seeds of ONE configuration. Each seed and the
unshaped baseline (default: the shipped blind_flat_baseline.npz) run the fixed protocol
(`scorecard.Protocol`) in one `evaluate.evaluate` call; out/ gets scorecard.json, .md and .png
and the md is printed. `protocol=compare`: prints which differences between two scorecards are
claims. `-h` with a protocol prints its keys. Bad input: one line `error: ...` on stderr, exit 2, nothing created or overwritten.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import time
from typing import Sequence

from catwalk_jax import cli, cli_parse
from catwalk_jax.deploy import policy as deploy
from catwalk_jax.deploy import policy_format
from catwalk_jax.evaluate import scorecard as sc
from catwalk_jax.evaluate.runner import EvalError, EvalSettings

PROTOCOLS = ("elegance", "compare")
DEFAULT_BASELINE = str(pathlib.Path(__file__).parents[1] / "policies" / "blind_flat_baseline.npz")


def eval_settings(protocol: sc.Protocol) -> EvalSettings:
    """The evaluation settings that run `protocol`: episode i runs command i mod K."""
    return EvalSettings(
        terrain="flat", terrain_overrides=protocol.terrain_overrides(),
        episodes=protocol.episodes * len(protocol.commands), seconds=protocol.seconds,
        commands=protocol.commands, warmup_s=protocol.settle_s, noise=False, dr=False,
        pushes=False, video=False, seed=protocol.seed,
    ).validate()  # fmt: skip


def run_scorecard(
    policies: Sequence[str], *, name: str, protocol: sc.Protocol | None = None,
    baseline: str | None = DEFAULT_BASELINE, out_dir: str | os.PathLike | None = None,
    overwrite: bool = False,
) -> dict:
    """Run the protocol on every seed (and the baseline) and build the scorecard.

    Args:
      policies: policy files, one per training seed of the configuration.
      name: the configuration's name.
      protocol: the protocol (None: the fixed `scorecard.Protocol()`; tests pass a smaller one).
      baseline: the unshaped baseline's file, for the relative targets (None: they fail).
      out_dir: where scorecard.json/.md/.png go (None: compute only).
      overwrite: allow a non-empty out_dir.
    Returns:
      the scorecard dict (scorecard.json), with "files" when out_dir was given.
    Raises:
      EvalError, policy_format.PolicyFileError: bad input, before any folder is touched.
    """
    from catwalk_jax.evaluate import runner as evaluate
    from catwalk_jax.evaluate import scorecard_report

    protocol = protocol or sc.Protocol()
    if not policies:
        raise EvalError("no policy given; pass policy=PATH once per training seed")
    if type(protocol.episodes) is not int or protocol.episodes < 1:
        raise EvalError(f"episodes={protocol.episodes!r}: expected an integer >= 1 (episodes "
                        "per command and policy)")  # fmt: skip
    settings = eval_settings(protocol)
    seeds = {f"seed{i}": str(p) for i, p in enumerate(policies)}
    for path in [*seeds.values(), *([baseline] if baseline else [])]:
        deploy.Policy.load(path)  # a bad file fails here, before any folder or compile
    runs = dict(seeds)
    base_key = next((k for k, p in seeds.items()
                     if baseline and os.path.realpath(p) == os.path.realpath(baseline)), None)
    if baseline and base_key is None:
        runs["baseline"] = baseline
        base_key = "baseline"
    out = evaluate._prepare_out(out_dir, overwrite) if out_dir is not None else None
    t0 = time.time()
    results = evaluate.evaluate(runs, None, settings=settings)
    records = {k: results.records[k] for k in seeds}
    card = sc.scorecard(records, results.records.get(base_key) if base_key else None,
                        name=name, commands=protocol.commands)  # fmt: skip
    card.update({
        "policies": seeds, "baseline": baseline, "baseline_run": base_key,
        "protocol": {**dataclasses.asdict(protocol), "seconds": protocol.seconds,
                     "terrain": "flat", "terrain_overrides": dict(protocol.terrain_overrides())},
        "ends": {k: results.metrics["policies"][k]["ends"] for k in runs},
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        "timing": {"rollouts_s": round(time.time() - t0, 1)},
    })  # fmt: skip
    if out is not None:
        card["files"] = [p.name for p in scorecard_report.write_outputs(out, card, records,
                                                                        protocol)]  # fmt: skip
    return card


# ---------------------------------------------------------------------------------------------
# Command line.


ELEGANCE_SPEC = cli.Spec(
    "python -m catwalk_jax.evaluate",
    "The elegance scorecard of one configuration, its training seeds side by side: "
    "scorecard.json, .md and .png.",
    keys=(
        cli.Key("protocol", cli.STR, help="elegance", required=True, choices=PROTOCOLS),
        cli.Key("policy", cli.STR, help="an exported policy.npz, one per training seed (repeat)",
                required=True, repeat=True, metavar="FILE"),
        cli.Key("name", cli.STR, "", "the configuration's name", default_text="first file's"),
        cli.Key("out", cli.STR, "", "output folder", default_text="runs/scorecard-NAME"),
        cli.Key("episodes", cli.INT, sc.Protocol.episodes, "episodes per command and policy",
                range=cli.AT_LEAST_1),
        cli.Key("baseline", cli.STR, DEFAULT_BASELINE, "the unshaped baseline's policy.npz "
                "(relative targets)", default_text="blind_flat_baseline.npz"),
        cli.Key("overwrite", cli.BOOL, False, "allow a non-empty out folder"),
    ),
    examples=("protocol=elegance policy=runs/a/seed0.npz policy=runs/a/seed1.npz name=a "
              "out=runs/card-a",),
    notes="Definitions and targets: docs/elegance.md.",
)  # fmt: skip

COMPARE_SPEC = cli.Spec(
    "python -m catwalk_jax.evaluate",
    "Which differences between two scorecards exceed the larger seed spread (claims).",
    keys=(
        cli.Key("protocol", cli.STR, help="compare", required=True, choices=PROTOCOLS),
        cli.Key("a", cli.STR, help="the first scorecard.json", required=True, metavar="FILE"),
        cli.Key("b", cli.STR, help="the second scorecard.json", required=True, metavar="FILE"),
    ),
    examples=("protocol=compare a=runs/card-a/scorecard.json b=runs/card-b/scorecard.json",),
)  # fmt: skip

SPECS = {"elegance": ELEGANCE_SPEC, "compare": COMPARE_SPEC}


def protocol_of(argv: Sequence[str]) -> str:
    """The protocol=NAME argument's name; UsageError when unknown or given twice."""
    values = [a.partition("=")[2] for a in argv if a.startswith("protocol=")]
    if len(values) != 1 or values[0] not in PROTOCOLS:
        shown = values[0] if len(values) == 1 else ",".join(values)
        raise cli.UsageError(f"protocol={shown!r}: not one of {', '.join(PROTOCOLS)} (once)")
    return values[0]


def parse_elegance(argv: Sequence[str]) -> dict:
    """protocol=elegance arguments -> run_scorecard keyword arguments. Raises UsageError."""
    args = cli_parse.parse(ELEGANCE_SPEC, argv)
    for key in ("name", "out", "baseline"):
        if key in args.given and not args[key]:
            raise cli.UsageError(f"{key}= is empty; give a value")
    name = args["name"] or pathlib.Path(args["policy"][0]).stem
    return {"policies": list(args["policy"]), "name": name, "baseline": args["baseline"],
            "out_dir": args["out"] or os.path.join("runs", f"scorecard-{name}"),
            "overwrite": args["overwrite"], "protocol": sc.Protocol(episodes=args["episodes"])}


def _load_card(path: str) -> dict:
    try:
        card = json.loads(pathlib.Path(path).read_text())
    except (OSError, ValueError) as err:
        raise EvalError(f"cannot read scorecard {path!r}: {getattr(err, 'strerror', None) or err}"
                        ) from None  # fmt: skip
    if not isinstance(card, dict) or "figures" not in card:
        raise EvalError(f"{path!r} is not a scorecard.json (no 'figures')")
    return card


def compare(argv: Sequence[str]) -> str:
    """protocol=compare a=PATH b=PATH -> the claims markdown. Raises UsageError, EvalError."""
    from catwalk_jax.evaluate import scorecard_report

    args = cli_parse.parse(COMPARE_SPEC, argv)
    card_a, card_b = _load_card(args["a"]), _load_card(args["b"])
    return scorecard_report.claims_markdown(sc.claims(card_a, card_b), card_a, card_b)


def main(argv: Sequence[str]) -> int:
    from catwalk_jax.evaluate import runner as evaluate
    from catwalk_jax.evaluate import scorecard_report

    try:
        protocol = protocol_of(argv)
        if cli_parse.print_help(SPECS[protocol], argv):
            return 0
        if protocol == "compare":
            print(compare(argv))
            return 0
        kw = parse_elegance(argv)
        evaluate.enable_compile_cache()
        t0 = time.time()
        card = run_scorecard(**kw)
    except (cli.UsageError, EvalError, policy_format.PolicyFileError) as err:
        return cli_parse.fail(err)
    print(scorecard_report.markdown(card))
    print(f"done: {kw['out_dir']} ({time.time() - t0:.1f} s): " + ", ".join(card["files"]))
    return 0
