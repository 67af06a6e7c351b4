r"""Train a Go1 policy: `python -m catwalk_jax.train experiment=NAME key=value ...`.

    python -m catwalk_jax.train experiment=blind_rough ppo.num_envs=4096 iterations=1500
    python -m catwalk_jax.train -m seed=0,1,2 hyper.learning_rate=1e-3,3e-4   # 6 runs
    python -m catwalk_jax.train experiment=smoke num_seeds=4                  # 4 vmapped seeds
    python -m catwalk_jax.train resume=runs/blind_rough-20261214-101500 iterations=3000
    python -m catwalk_jax.train experiment=blind_rough init_from=runs/cut-short  # warm start
    python -m catwalk_jax.train experiment=blind_rough init_from=P.npz \
        ppo.critic_warmup_iterations=50        # from a policy file: its actor, a new critic

Each run writes one folder (training/trainer.py lists what is in it); with `evaluate=true` a
gait evaluation on flat ground follows (eval/ in the folder). A user mistake gets a one-line
error and exit code 2, before any folder is created or touched; non-finite training stops with
exit code 3, keeping the last good checkpoint. Ctrl-C or SIGTERM (a scheduler's preemption, a
time-limited machine's end) stops a run at the end of the chunk in flight: it saves the
checkpoint, policy.npz, learner/ and summary.json as at a normal end and exits with 128 + the
signal's number (130, 143); a second Ctrl-C during a chunk aborts at once (one line, the same
exit code), during the final save it waits for the save.
"""

from __future__ import annotations

import os
import signal
import sys
import time
from typing import Any, NamedTuple

from catwalk_jax import compile_cache
from catwalk_jax.deploy import policy_format
from catwalk_jax.training import checkpoint as ckpt
from catwalk_jax.training import config as config_lib
from catwalk_jax.training import run_folder, stopping, trainer, warm_start
from catwalk_jax.training.config import ConfigError

EXIT_USAGE = 2
EXIT_NON_FINITE = 3


def _evaluate(cfg: config_lib.TrainConfig, out_dir: str) -> None:
    """Gait evaluation of the new policy (and the shipped ones) on flat ground."""
    from catwalk_jax.evaluate import runner as evaluate

    policies = {cfg.experiment: os.path.join(out_dir, "policy.npz")}
    if cfg.eval_shipped:
        policies.update(policy_format.shipped_policies())
    print(f"evaluating {', '.join(policies)} on flat ground ...", flush=True)
    evaluate.evaluate(policies, os.path.join(out_dir, "eval"), overwrite=True, terrain="flat",
                      episodes=cfg.eval_episodes, seconds=cfg.eval_seconds)
    print(f"gait report: {os.path.join(out_dir, 'eval', 'report.md')}", flush=True)


def _split_args(argv: list[str]) -> tuple[bool, list[str]]:
    multirun = False
    overrides = []
    for arg in argv:
        if arg in ("-m", "--multirun"):
            multirun = True
        elif arg in ("-h", "--help"):
            print(f"usage: python -m catwalk_jax.train [experiment=NAME] [key=value ...] [-m] [-h]\n"
                  f"{__doc__}\n{config_lib.help_text()}")
            raise SystemExit(0)
        elif arg.startswith("-"):
            raise ConfigError(f"unknown option {arg!r}; allowed: -m/--multirun, -h/--help")
        else:
            overrides.append(arg)
    return multirun, overrides


class Plan(NamedTuple):
    """One validated run: its configs, its folder, and for a resumed run that already did
    its iterations, the iteration it finished at (nothing to do)."""

    resolved: config_lib.Resolved
    raw: Any
    out_dir: str
    resume: bool
    finished_at: int | None = None


def _plan(overrides: list[str]) -> Plan:
    """Compose and validate one run; decide its folder. Touches no file."""
    resume_dir = next((o.partition("=")[2] for o in overrides if o.startswith("resume=")), "")
    latest = None
    if resume_dir:
        base = config_lib.load_run_config(resume_dir)
        base.compile_cache = compile_cache.default_dir()  # this machine's, not the saved one
        rest = [o for o in overrides if not o.startswith(("resume=", "out_dir="))]
        raw = config_lib.compose(rest, base=base)
        raw.resume = resume_dir
        raw.out_dir = resume_dir
        latest = ckpt.latest_step(os.path.join(resume_dir, "checkpoints"))
        if latest is None:
            raise ConfigError(f"resume={resume_dir!r}: no checkpoint in {resume_dir}/checkpoints")
    else:
        raw = config_lib.compose(overrides)
    resolved = config_lib.resolve(raw)
    trainer._mesh(resolved.train.num_devices, resolved.ppo.num_envs)  # enough devices, divisible envs
    init_from = resolved.train.init_from
    if (init_from and not resume_dir and not warm_start.is_policy_file(init_from)
            and not warm_start.has_learner(init_from)):
        raise ConfigError(f"init_from={init_from!r}: neither a policy file nor a run folder "
                          f"with a learner checkpoint in "
                          f"{os.path.join(init_from, warm_start.LEARNER_DIR)} (a run saves one "
                          f"at its end and every export_every iterations)")
    out_dir = resolved.train.out_dir or run_folder.default_out_dir(resolved.train.experiment)
    raw.out_dir = out_dir
    finished = latest if latest is not None and latest >= resolved.train.iterations else None
    return Plan(resolved, raw, out_dir, bool(resume_dir), finished)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    try:
        trainer.parallel.initialize_distributed()  # before any other JAX call (multi-host runs)
        multirun, overrides = _split_args(argv)
        jobs = config_lib.expand_sweep(overrides) if multirun else [overrides]
        if multirun:
            root = next((o.partition("=")[2] for o in overrides if o.startswith("out_dir=")), "")
            root = root or os.path.join("runs", time.strftime("multirun-%Y%m%d-%H%M%S"))
            jobs = [[o for o in job if not o.startswith("out_dir=")]
                    + [f"out_dir={os.path.join(root, str(i))}"] for i, job in enumerate(jobs)]
        plans = [_plan(job) for job in jobs]  # validate every job before running any
        for (resolved, raw, out_dir, resume, finished_at), job in zip(plans, jobs):
            if multirun:
                print(f"[multirun] {' '.join(job)}", flush=True)
            if finished_at is not None:  # rewriting its outputs would only lose the old ones
                print(f"{out_dir} already finished at iteration {finished_at} "
                      f"(iterations={resolved.train.iterations}); nothing to do, nothing "
                      f"rewritten; to continue, pass iterations= above {finished_at}",
                      flush=True)
                continue
            # A second run of the same static config skips most of the XLA compile.
            compile_cache.apply(resolved.train.compile_cache)
            summary = trainer.train(resolved, out_dir, resume=resume, raw_cfg=raw)
            if resolved.train.evaluate and "stopped_by_signal" not in summary:
                _evaluate(resolved.train, out_dir)
            rate = summary.get("steady_env_steps_per_s")  # None: one chunk, nothing steady
            rate = "no steady chunk to time" if rate is None else f"{rate:,.0f} env steps/s"
            print(f"done: {out_dir} ({summary.get('wall_s')} s, {rate})", flush=True)
            if "stopped_by_signal" in summary:  # the later runs of a sweep do not start
                print(f"stopped by {summary['stopped_by_signal']} at iteration "
                      f"{summary['iterations']}; continue with resume={out_dir}"
                      + ("; the evaluation was skipped" if "evaluation_skipped" in summary
                         else ""), file=sys.stderr, flush=True)
                return 128 + signal.Signals[summary["stopped_by_signal"]].value
    except (ConfigError, ckpt.CheckpointError, warm_start.WarmStartError) as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_USAGE
    except trainer.NonFiniteError as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_NON_FINITE
    except stopping.Aborted as err:
        where = getattr(err, "last_checkpoint", "no checkpoint was saved yet")
        print(f"error: aborted by a second {err} at once, without saving; {where}",
              file=sys.stderr, flush=True)
        return 128 + err.signum
    return 0


if __name__ == "__main__":
    sys.exit(main())
