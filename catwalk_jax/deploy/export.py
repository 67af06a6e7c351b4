"""Export a finished (or interrupted) run to `policy.npz` from its folder.

    python -m catwalk_jax.deploy.export run=RUN_DIR [out=PATH] [seed=K] [step=N] [overwrite=true]

writes RUN_DIR/policy.npz (or PATH) from the run's orbax checkpoint (the latest, or step N)
and config.yaml, e.g. for a run trained elsewhere; the train script exports at its end anyway.
policy.onnx (the same stem) is written beside it when onnx is installed (deploy/onnx_export.py);
without onnx, a note says so and the .npz alone is written.
Bad input: a one-line error and exit code 2, before anything is written; an existing output
file is only replaced with overwrite=true. The file format: policy_file.py and policy.py.
"""

from __future__ import annotations

import os
import sys

import jax

from catwalk_jax import cli, cli_parse, cli_paths
from catwalk_jax.deploy.onnx_policy import onnx_beside
from catwalk_jax.deploy.policy_file import (
    ExportError,
    RecurrentExportError,
    export_from_train_state,
    write_onnx_beside,
)

EXIT_USAGE = cli.EXIT_USAGE
SPEC = cli.Spec(
    "python -m catwalk_jax.deploy.export",
    "Export a run folder's checkpoint to policy.npz and policy.onnx (training exports at its end "
    "anyway).",
    keys=(
        cli.Key("run", cli.STR, help="the run folder (config.yaml + checkpoints/)", required=True,
                metavar="RUN_DIR"),
        cli.Key("out", cli.STR, default="", default_text="RUN/policy.npz",
                help="the policy .npz to write (the .onnx beside it); its folder must exist"),
        cli.Key("seed", cli.INT, default=0, range=cli.NON_NEGATIVE,
                help="which of a vmapped run's seeds (num_seeds > 1) to export"),
        cli.Key("step", cli.INT, default=None, default_text="latest", range=cli.NON_NEGATIVE,
                help="the checkpoint step"),
        cli.Key("overwrite", cli.BOOL, default=False, help="replace an existing output file"),
    ),
    examples=("run=runs/blind_rough-20261214-101500",
              "run=runs/x out=x.npz step=1000 overwrite=true"),
    notes="Bad input: a one-line error and exit code 2, before anything is written.",
)  # fmt: skip


def _check_run_dir(run_dir: str, out: str, overwrite: bool) -> str:
    """One-line ExportError for a folder that is not a finished run or an output in the way;
    returns the checkpoint folder."""
    from catwalk_jax.training import checkpoint as ckpt

    if not os.path.isdir(run_dir):
        raise ExportError(f"{run_dir!r} is not a folder")
    if not os.path.isfile(os.path.join(run_dir, "config.yaml")):
        raise ExportError(f"{run_dir!r} is not a run folder (no config.yaml)")
    ckpt_dir = os.path.join(run_dir, "checkpoints")
    if ckpt.latest_step(ckpt_dir) is None:
        raise ExportError(f"{run_dir!r} has no checkpoint in {ckpt_dir}")
    try:
        cli_paths.check_output_file("out", out, (".npz",), overwrite)
    except cli.UsageError as err:
        raise ExportError(str(err)) from None
    onnx_path = onnx_beside(out)
    if os.path.exists(onnx_path) and not overwrite:
        raise ExportError(f"{onnx_path!r} exists; pass overwrite=true to replace it or "
                          f"out=PATH for another")  # fmt: skip
    return ckpt_dir


def export_from_run_dir(run_dir: str, out: str | None = None, seed_index: int = 0,
                        step: int | None = None, overwrite: bool = False) -> tuple[str, dict]:
    """Rebuild the run's TrainState from its config.yaml and checkpoint, then export it.

    The state's structure comes from `jax.eval_shape` of the run's init (as a resumed run
    restores it), so nothing is compiled. Returns (path written, header). Raises ExportError,
    config.ConfigError or checkpoint.CheckpointError (one line) before anything is written.
    """
    from catwalk_jax.training import checkpoint as ckpt
    from catwalk_jax.training import config as config_lib
    from catwalk_jax.training import trainer as train_lib

    out = out or os.path.join(run_dir, "policy.npz")
    ckpt_dir = _check_run_dir(run_dir, out, overwrite)
    try:
        resolved = config_lib.resolve(config_lib.load_run_config(run_dir))
    except config_lib.ConfigError as err:
        raise ExportError(f"{run_dir}/config.yaml: {err}") from None
    if not 0 <= seed_index < resolved.train.num_seeds:
        raise ExportError(f"seed={seed_index}: the run has seeds "
                          f"0..{resolved.train.num_seeds - 1}")
    trainer = train_lib.build(resolved)
    abstract = jax.eval_shape(trainer.init, jax.random.PRNGKey(resolved.train.seed))
    step, state = ckpt.restore(ckpt_dir, abstract, step)
    meta = export_from_train_state(trainer, state, out, seed_index,
                                   {"checkpoint_step": step, "seed_index": seed_index})
    return out, meta


def _say_onnx(npz_path: str) -> None:
    onnx_path, why_not = write_onnx_beside(npz_path)
    print(f"wrote {onnx_path}" if onnx_path else f"note: no .onnx beside {npz_path} ({why_not})")


def parse_args(argv: list[str]) -> dict:
    """key=value arguments -> export_from_run_dir's keyword arguments. Raises cli.UsageError."""
    args = cli_parse.parse(SPEC, argv)
    return {"run_dir": args["run"], "out": args["out"] or None, "seed_index": args["seed"],
            "step": args["step"], "overwrite": args["overwrite"]}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    from catwalk_jax.training import checkpoint as ckpt
    from catwalk_jax.training import config as config_lib

    argv = list(sys.argv[1:] if argv is None else argv)
    if cli_parse.print_help(SPEC, argv):
        return 0
    try:
        path, meta = export_from_run_dir(**parse_args(argv))
    except (cli.UsageError, ExportError, config_lib.ConfigError, ckpt.CheckpointError,
            RecurrentExportError) as err:  # fmt: skip
        return cli_parse.fail(err)
    print(f"wrote {path}: {meta['network']} actor, iteration {meta['iterations']} "
          f"(checkpoint step {meta['checkpoint_step']})")
    _say_onnx(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
