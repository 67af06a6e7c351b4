"""The files of a run folder that trainer.train writes itself, apart from the checkpoints
(checkpoint.py), the logs (runlog.py) and learner/ (warm_start.py).

  prepare_new_dir     a new run's out_dir: empty and writable, else ConfigError
  default_out_dir     runs/EXPERIMENT-STAMP when the config names none
  write_atomic        a text file replaced whole (config.yaml, summary.json)
  write_summary       summary.json
  summary_figures     the summary's iterations, env steps, times, throughput and metrics
  write_policy_files  policy.npz and, when onnx is installed, policy.onnx
"""

from __future__ import annotations

import functools
import json
import math
import os
import shlex
import time

import jax

from catwalk_jax.deploy import policy_file
from catwalk_jax.training.config import ConfigError


def prepare_new_dir(path: str) -> None:
    """Create a new run's out_dir, or raise ConfigError (one line) when it holds files or
    cannot be written: before anything is trained."""
    if os.path.exists(path) and (not os.path.isdir(path) or os.listdir(path)):
        raise ConfigError(f"out_dir {path!r} already exists and is not empty; "
                          f"pick another out_dir or continue it with resume={path}")
    try:
        os.makedirs(path, exist_ok=True)
        probe = os.path.join(path, ".write_test")
        with open(probe, "w") as f:
            f.write("ok")
        os.remove(probe)
    except OSError as err:
        raise ConfigError(f"cannot write out_dir {path!r}: {err.strerror or err}") from None


def default_out_dir(experiment: str) -> str:
    """runs/EXPERIMENT-YYYYmmdd-HHMMSS, the out_dir of a run that names none."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return os.path.join("runs", f"{experiment}-{stamp}")


def write_atomic(path: str, text: str) -> None:
    """A kill mid-write leaves the old file or the new one, never half of one."""
    tmp = os.path.join(os.path.dirname(path), f".{os.path.basename(path)}.tmp")
    with open(tmp, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def write_summary(out_dir: str, summary: dict) -> None:
    """summary.json, written atomically."""
    write_atomic(os.path.join(out_dir, "summary.json"), json.dumps(summary, indent=1))


def summary_figures(resolved, state, metrics, wall_s, compile_s, steady_steps, steady_s,
                    iteration):
    """summary.json's figures at `iteration`: env steps, times, throughput after the first
    chunk, the device, and the last chunk's finite host metrics ({name: float})."""
    return {
        "iterations": iteration,
        "env_steps": iteration * resolved.ppo.batch_size * resolved.train.num_seeds,
        "wall_s": round(wall_s, 2),
        "first_chunk_s": round(compile_s, 2),  # compile + the first chunk's run
        "steady_env_steps_per_s": round(steady_steps / steady_s, 1) if steady_s else None,
        "device": jax.devices()[0].device_kind,
        "final_metrics": {k: v for k, v in metrics.items() if math.isfinite(v)},
    }


def write_policy_files(trainer, state, out_dir: str) -> None:
    """Write the exported policy next to the run: policy.npz and, when onnx is installed,
    policy.onnx. An actor policy_file.py cannot write keeps the run (its last checkpoint is
    saved) with a note on how to export it later.

    `trainer` is the run's trainer.Trainer, `state` its (possibly seed-batched) TrainState:
    seed 0 is exported."""
    npz_path = os.path.join(out_dir, "policy.npz")
    try:
        policy_file.export_from_train_state(trainer, state, npz_path)
    except policy_file.RecurrentExportError as err:
        command = shlex.join(["python", "-m", "catwalk_jax.deploy.export", f"run={out_dir}"])
        print(f"note: no policy.npz ({str(err).splitlines()[0]}); the checkpoint holds the "
              f"policy: {command}", flush=True)
        return
    _, why_not = policy_file.write_onnx_beside(npz_path)
    if why_not:
        _note_once(f"note: no policy.onnx beside policy.npz ({why_not})")


@functools.cache
def _note_once(message: str) -> None:
    """A note printed once per process (the export runs every export_every iterations)."""
    print(message, flush=True)
