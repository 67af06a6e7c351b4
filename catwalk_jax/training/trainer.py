"""Assemble a trainer from a resolved config and run it: `build` and `train`.

`build(resolved)` makes the env (its terrain drawn from the run's seed), the PPO train step
and the jitted pieces; `train(resolved, out_dir)` runs it in jitted chunks of
`chunk_iterations` train steps, the host loop logging, checkpointing and exporting between
chunks (nothing in a chunk leaves the device). train.py is the command line around these two;
deploy/export.py and the benchmarks build trainers the same way.

Each run writes one folder: config.yaml (resolved), metrics.jsonl, tensorboard/, checkpoints/
(orbax, every `checkpoint_every` iterations and at the end), policy.npz (the exported actor
with its normalizer, deploy/policy_file.py; policy.onnx beside it when onnx is installed),
learner/ (the train state without the envs, for `init_from`, warm_start.py) and summary.json
(these three at the end, and every `export_every` iterations, the summary then marked
in_progress); with `elegance_every`, also policy_elegant.npz, the best of periodic elegance
checks (training/elegance.py). config.yaml, summary.json and the policy files are written by
run_folder.py. Non-finite training raises NonFiniteError, keeping the last good checkpoint.
SIGINT or SIGTERM (Ctrl-C, a scheduler's preemption) stops a run at the end of the chunk in
flight: it saves as at a normal end and records the signal in the summary; a second one aborts
at once.
"""

from __future__ import annotations

import functools
import math
import os
import shlex
import signal
import time
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from catwalk_jax import dagger
from catwalk_jax import env as env_lib
from catwalk_jax import networks as nets
from catwalk_jax import ppo
from catwalk_jax.go1 import build as env_build
from catwalk_jax.go1 import symmetry as go1_symmetry
from catwalk_jax.rl import actor_critic, ppo_config
from catwalk_jax.rl import symmetry as rl_symmetry
from catwalk_jax.training import checkpoint as ckpt
from catwalk_jax.training import config as config_lib
from catwalk_jax.training import memory, parallel, run_folder, stopping, teacher, warm_start
from catwalk_jax.training.config import ConfigError


class NonFiniteError(RuntimeError):
    pass


@dataclass
class Trainer:
    """Everything built from a resolved config: env, jitted functions, seeds."""

    resolved: config_lib.Resolved
    env: env_build.Env
    init: Any  # key -> TrainState (batched over seeds when num_seeds > 1)
    train_step: Any
    policy_fn: Any
    chunks: dict  # (iterations per chunk, mesh) -> jitted chunk; shared, see _traced


def make_env(resolved: config_lib.Resolved) -> env_build.Env:
    """The run's env, its terrain drawn from the run's seed (the same map for every build)."""
    return _make_env(resolved.env, resolved.terrain, resolved.train.seed)


def _make_env(env_cfg, terrain_cfg, seed: int) -> env_build.Env:
    key_terrain = jax.random.fold_in(jax.random.PRNGKey(seed), 1)
    return env_build.make_env(env_cfg, terrain_cfg, key_terrain)


@dataclass
class _Traced:
    env: env_build.Env
    init_one: Any  # (key, PPOHyper) -> TrainState, jitted
    train_step: Any
    policy_fn: Any
    chunks: dict


@functools.lru_cache(maxsize=2)
def _traced(env_cfg, terrain_cfg, ppo_cfg, seed: int, num_seeds: int,
            axis_name: str | None, distill_cfg=None) -> _Traced:
    """The env and the jitted functions of one static config. PPO's hyperparameters are traced
    (they live in TrainState), so the runs of a sweep over `hyper.*` in one process share these
    and their compiled chunks: only the first run traces MJX and compiles. With `distill_cfg`
    the train step is dagger.py's (the teacher read from its file here)."""
    env = _make_env(env_cfg, terrain_cfg, seed)
    reset_fn, step_fn = env_lib.bind(env)
    if distill_cfg is not None:
        if axis_name is not None:
            raise ConfigError("distill: runs on one device; allowed: num_devices=1")
        init_one, train_step, _ = dagger.make_distill_step(
            reset_fn, step_fn, ppo_cfg, distill_cfg,
            teacher.load(distill_cfg.teacher, env_cfg, ppo_cfg.batch_size), action_size=12)
    else:
        # The Go1's left/right mirror (symmetry options, train/mirror_loss); blind actors only.
        mirror = go1_symmetry.go1_mirror() if ppo_cfg.vision is None else None
        init_one, train_step = ppo.make_train_step(reset_fn, step_fn, ppo_cfg, action_size=12,
                                                   axis_name=axis_name, mirror=mirror)
    if num_seeds > 1:
        train_step = jax.vmap(train_step)
    policy_fn = actor_critic.make_policy(ppo_cfg, nets.env_sizes(reset_fn, 12))
    return _Traced(env, init_one, train_step, policy_fn, {})


def build(resolved: config_lib.Resolved, axis_name: str | None = None) -> Trainer:
    """`axis_name`: build the train step for `parallel.make_sharded_train_chunk`."""
    num_seeds = resolved.train.num_seeds
    traced = _traced(resolved.env, resolved.terrain, resolved.ppo, resolved.train.seed,
                     num_seeds, axis_name, resolved.distill)
    init_one, hyper = traced.init_one, resolved.hyper
    if num_seeds > 1:
        batched_hyper = ppo_config.batch_hyper(hyper, num_seeds)
        # The seeds one after the other (lax.map), not vmapped: on a 2-core CPU, XLA:CPU
        # (jaxlib 0.10) deadlocks on two batched QR decompositions in one program (the
        # orthogonal initializers of two 512-wide layers); the init runs once.
        init = lambda key: jax.lax.map(  # noqa: E731
            lambda args: init_one(*args), (jax.random.split(key, num_seeds), batched_hyper))
    else:
        init = lambda key: init_one(key, hyper)  # noqa: E731
    # One compiled program: run eagerly, the reset dispatches thousands of small ops (over ten
    # minutes for several seeds on a 2-core CPU).
    init = jax.jit(init, compiler_options=cpu_compiler_options(INIT_LLVM_LEVEL))
    return Trainer(resolved, traced.env, init, traced.train_step, traced.policy_fn,
                   traced.chunks)


# XLA:CPU builds (docs/results.md, "Compile time"; the demo's chunk on 2 cores): LLVM -O2 with
# the elemental emitters compiles the chunk in about 0.7 x the time of the default build (-O3,
# MLIR fusion emitters) and runs it about 14 % slower, a win for the demo's 40 iterations; the
# init, run once, goes to -O0.
INIT_LLVM_LEVEL = 0
CHUNK_LLVM_LEVEL = 2


def cpu_compiler_options(llvm_level: int) -> dict[str, int | bool] | None:
    """XLA options of a CPU program: LLVM at `llvm_level`, elemental emitters; None on other
    backends. An option that XLA_FLAGS sets itself (the tests' build, tests/conftest.py) is
    left to it."""
    if jax.default_backend() != "cpu":
        return None
    flags = os.environ.get("XLA_FLAGS", "")
    options = {"xla_backend_optimization_level": llvm_level}
    if _xla_knows("xla_cpu_use_fusion_emitters", False):
        options["xla_cpu_use_fusion_emitters"] = False
    return {k: v for k, v in options.items() if f"--{k}" not in flags} or None


@functools.cache
def _xla_knows(option: str, value) -> bool:
    """Whether this jaxlib's XLA accepts a compile option (a tiny program built with it):
    options come and go between releases, and an unknown one fails the compile."""
    try:
        jax.jit(lambda x: x + 1).lower(np.float32(0)).compile({option: value})
    except Exception:  # noqa: BLE001 - XLA raises its own runtime error types
        return False
    return True


def _host_metrics(metrics: dict) -> dict[str, float]:
    """Stacked [K] or [K, S] device metrics -> one float each (NaN-aware mean)."""
    out = {}
    for name, value in jax.device_get(metrics).items():
        arr = np.asarray(value, np.float64)
        finite = arr[np.isfinite(arr)]
        if name == "episode/count":
            out[name] = float(arr.sum())
        else:
            out[name] = float(finite.mean()) if finite.size else float("nan")
    return out


def _crossed(every: int, iteration: int, k: int) -> bool:
    """Whether the chunk that ended at `iteration` (k train steps) passed a multiple of
    `every` (0: never)."""
    return bool(every) and iteration // every > (iteration - k) // every


def _all_finite(state: ppo.TrainState) -> jax.Array:
    leaves = jax.tree.leaves(state.params)
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in leaves]))


_all_finite_jit = jax.jit(_all_finite)


def train(resolved: config_lib.Resolved, out_dir: str, resume: bool = False,
          raw_cfg: Any = None) -> dict:
    """Run (or continue) one training run into `out_dir`. Returns the summary dict."""
    cfg = resolved.train
    parallel.initialize_distributed()
    mesh = _mesh(cfg.num_devices, resolved.ppo.num_envs)  # None: one device, the plain path
    env_axis = 1 if cfg.num_seeds > 1 else 0  # per-env leaves are [S, B, ...] with seeds
    trainer = build(resolved, axis_name=parallel.AXIS if mesh else None)
    key = jax.random.PRNGKey(cfg.seed)
    ckpt_dir = os.path.join(out_dir, "checkpoints")

    from catwalk_jax.training import runlog  # tqdm/tensorboardX only once a run starts

    abstract = jax.eval_shape(trainer.init, key)  # shapes only: nothing allocated yet
    memory.check_fits(abstract, resolved.ppo.num_envs, cfg.num_seeds,
                      mesh.size if mesh is not None else 1, resolved.ppo.unroll_length)
    start_iteration, wall_before, notes = 0, 0.0, []
    learned = None
    if cfg.init_from and not resume:  # before the new folder: a misfit leaves nothing behind
        learned = warm_start.load(cfg.init_from, abstract, resolved)
    if resume:
        start_iteration, state, skipped = ckpt.restore_intact(ckpt_dir, abstract)
        for step, why in skipped:
            notes.append(f"{why}; set aside as {ckpt.set_aside(ckpt_dir, step)}, using the "
                         f"newest intact step before it")
        state = (jax.device_put(state) if mesh is None
                 else parallel.shard_train_state(state, mesh, env_axis))
        wall_before = float(ckpt.read_meta(ckpt_dir).get("wall_s", 0.0))
        dropped = runlog.drop_rows_after(out_dir, start_iteration)
        notes.append(f"resuming from iteration {start_iteration}" + (
            f" (dropped {dropped} metrics.jsonl rows logged after that checkpoint)"
            if dropped else ""))
    else:
        run_folder.prepare_new_dir(out_dir)
        run_folder.write_atomic(os.path.join(out_dir, "config.yaml"), config_lib.to_yaml(raw_cfg))
        state = None

    log = runlog.RunLogger(out_dir, cfg.iterations, start_iteration, cfg.progress,
                           cfg.tensorboard)
    for line in notes:
        log.note(line)
    meta = {"experiment": cfg.experiment, "num_seeds": cfg.num_seeds}

    def host(tree):
        return tree if mesh is None else parallel.to_host(tree)

    summary: dict[str, Any] = {"experiment": cfg.experiment, "out_dir": out_dir}
    if learned is not None:
        summary["init_from"] = cfg.init_from
    t_start = time.time()
    compile_s = 0.0

    def wall_s() -> float:  # across resumes: the time before the restored checkpoint too
        return wall_before + time.time() - t_start

    steady_steps, steady_s = 0, 0.0

    def figures() -> dict:
        return run_folder.summary_figures(resolved, state, metrics, wall_s(), compile_s,
                                          steady_steps, steady_s, iteration)

    def write_outputs(run_summary: dict) -> None:
        """policy.npz, learner/ and summary.json of the state at `iteration`."""
        run_folder.write_policy_files(trainer, state, out_dir)
        # Strip the envs before the device-to-host copy: 97 % of it (blind_rough, 8,192 envs).
        warm_start.save(out_dir, iteration, host(warm_start.learner_part(state)), meta)
        run_folder.write_summary(out_dir, run_summary)

    selector = _elegance_selector(trainer, out_dir, resume, log.note)  # None: checks off
    if selector is not None:
        summary.update(selector.summary())  # a resumed run's best stays in its summary
    last_saved = start_iteration if resume else None
    stop = stopping.StopRequest()
    restore_signal_handlers = stop.install()
    try:
        if state is None:
            log.note("initialising envs and networks ...")
            init = trainer.init if mesh is None else parallel.make_sharded_init(
                trainer.init, mesh, env_axis)
            state = init(key)
            if learned is not None:
                for line in warm_start.describe(cfg.init_from, learned):
                    log.note(f"warm start: {line}")
                state = warm_start.apply(state, learned)
                if resolved.ppo.symmetry_augment:  # refused for vision: the Go1's mirror
                    state = state.replace(normalizer=rl_symmetry.symmetrize_normalizer(
                        state.normalizer, go1_symmetry.go1_mirror()))
                    log.note("warm start: observation statistics pooled with their mirror "
                             "images (ppo.symmetry_augment)")
                state = (jax.device_put(state) if mesh is None
                         else parallel.shard_train_state(state, mesh, env_axis))
        iteration = start_iteration
        metrics: dict[str, float] = {}
        while iteration < cfg.iterations:
            k = min(cfg.chunk_iterations, cfg.iterations - iteration)
            first = (k, mesh) not in trainer.chunks
            if first:
                trainer.chunks[k, mesh] = (
                    ppo.make_train_chunk(trainer.train_step, k,
                                         cpu_compiler_options(CHUNK_LLVM_LEVEL))
                    if mesh is None else
                    parallel.make_sharded_train_chunk(trainer.train_step, k, mesh, env_axis))
                log.note(f"compiling the train step (XLA, {k} iterations per chunk) ...")
            t0 = time.time()
            state, device_metrics = trainer.chunks[k, mesh](state)
            metrics = _host_metrics(device_metrics)
            finite = bool(_all_finite_jit(state))
            elapsed = time.time() - t0
            iteration += k
            env_steps = iteration * resolved.ppo.batch_size * cfg.num_seeds
            if first:
                compile_s += elapsed
            else:
                steady_steps += k * resolved.ppo.batch_size * cfg.num_seeds
                steady_s += elapsed
            metrics["train/sps"] = k * resolved.ppo.batch_size * cfg.num_seeds / elapsed
            bad = [n for n in ("train/total_loss", "train/policy_loss", "train/value_loss",
                               "train/action_loss")
                   if n in metrics and not math.isfinite(metrics[n])]
            if not finite or bad:
                raise NonFiniteError(
                    f"non-finite {'parameters' if not finite else bad[0]} at iteration "
                    f"{iteration}; training stopped"
                )
            if selector is not None and _crossed(cfg.elegance_every, iteration, k):
                metrics.update(selector.check(state, iteration))  # logged with the chunk's row
                summary.update(selector.summary())
            log.log(iteration, env_steps, metrics)
            due = _crossed(cfg.checkpoint_every, iteration, k)
            out_of_time = bool(cfg.time_limit_min) and (
                time.time() - t_start > 60.0 * cfg.time_limit_min)
            if out_of_time:
                log.note(f"time limit of {cfg.time_limit_min} min reached at iteration "
                         f"{iteration}; saving and stopping")
                summary["stopped_by_time_limit"] = True
            if stop.signum is not None:
                summary["stopped_by_signal"] = signal.Signals(stop.signum).name
                log.note(f"{summary['stopped_by_signal']} at iteration {iteration}; saving and "
                         f"stopping (continue with resume={out_dir})")
            ending = out_of_time or stop.signum is not None
            stop.saving = ending
            if due or iteration >= cfg.iterations or ending:
                ckpt.save(ckpt_dir, iteration, host(state), {**meta, "wall_s": round(wall_s(), 2)})
                last_saved = iteration
            if ending:
                break
            if _crossed(cfg.export_every, iteration, k) and iteration < cfg.iterations:
                # A run cut short (a preempted or time-limited machine) still leaves a policy
                # and its figures.
                write_outputs({**summary, "in_progress": True, **figures()})
        summary.update(figures())
    except NonFiniteError as err:
        log.note(f"error: {err}; {_last_checkpoint(last_saved, ckpt_dir)}")
        log.close()
        raise
    except stopping.Aborted as err:
        err.last_checkpoint = _last_checkpoint(last_saved, ckpt_dir)
        log.close()
        raise
    finally:
        restore_signal_handlers()
    log.close()
    if cfg.evaluate and "stopped_by_signal" in summary:  # a signal means stop now
        summary["evaluation_skipped"] = (f"stopped by {summary['stopped_by_signal']}; evaluate "
                                         f"later with `{_evaluate_command(cfg, out_dir)}`")
    write_outputs(summary)
    return summary


def _last_checkpoint(iteration: int | None, ckpt_dir: str) -> str:
    if iteration is None:
        return "no checkpoint was saved yet"
    return f"last good checkpoint: iteration {iteration} in {ckpt_dir}"


def _elegance_selector(trainer: Trainer, out_dir: str, resume: bool, note):
    """The run's elegance checks (training/elegance.py), or None when elegance_every is 0.
    A resumed run keeps the best check it had (summary.json, policy_elegant.npz)."""
    cfg = trainer.resolved.train
    if not cfg.elegance_every:
        return None
    from catwalk_jax.training import elegance  # the evaluation stack, only when asked for

    best = elegance.previous_best(out_dir) if resume else None
    return elegance.Selector(trainer, out_dir, elegance.protocol_of(cfg),
                             cfg.elegance_min_tracking, note, best)


def _evaluate_command(cfg: config_lib.TrainConfig, out_dir: str) -> str:
    """The shell command that evaluates the run's policy as `_evaluate` does (without the
    shipped policies beside it); quoted, so that a folder with spaces pastes as one argument."""
    return shlex.join([
        "python", "-m", "catwalk_jax.evaluate",
        f"policy={cfg.experiment}={os.path.join(out_dir, 'policy.npz')}", "terrain=flat",
        f"episodes={cfg.eval_episodes}", f"seconds={cfg.eval_seconds:g}",
        f"out={os.path.join(out_dir, 'eval')}"])


def _mesh(num_devices: int, num_envs: int):
    """The data-parallel mesh, or None when training runs on one device."""
    try:
        mesh = parallel.local_mesh(num_devices, num_envs)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    return mesh if mesh.size > 1 else None
