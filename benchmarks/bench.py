"""Throughput benchmark on one device: raw env steps/s, end-to-end PPO steps/s, brax's PPO.

    python benchmarks/bench.py [experiment=blind_rough] [key=value ...]
        [--batch-sizes 1024 2048 4096 8192 16384] [--ppo-batch-sizes ...]
        [--env-steps 100] [--ppo-iterations 4] [--brax-batch 4096] [--out bench.json]

For each batch size (number of parallel envs) of the experiment's env:
  env      a jitted `lax.scan` of `--env-steps` batched env steps (random actions, auto-reset;
           `env.step_batch`, the step PPO runs),
           steps/s from the median of 3 timed runs after compiling;
  ppo      the experiment's jitted train chunk of `--ppo-iterations` PPO iterations (rollout of
           num_envs x unroll_length steps, GAE, epochs x minibatches of updates), the function
           `train.py` calls, steps/s from the median of 3 chunks after compiling;
and brax 0.14.2's PPO trained on the same env (`brax_compat`) at `--brax-batch` envs with the
same PPO sizes, steps/s = brax's own `training/sps` (median over epochs after the first).

Compile times are lower + compile, apart from the runs. Memory: the XLA executable's own
estimate (arguments + outputs + temporaries) and the device's peak bytes in use so far
(`memory_stats`, monotone over the run; not available on CPU).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

import jax

from catwalk_jax import env as env_lib
from catwalk_jax import ppo
from catwalk_jax.go1 import build as env_build
from catwalk_jax.rl.contract import batched_step
from catwalk_jax.training import config as config_lib
from catwalk_jax.training import trainer as trainer_lib

GIB = 2.0**30


def _peak_gib() -> float | None:
    stats = jax.devices()[0].memory_stats() or {}
    peak = stats.get("peak_bytes_in_use")
    return None if peak is None else peak / GIB


def _executable_gib(compiled) -> float | None:
    try:
        m = compiled.memory_analysis()
        total = m.argument_size_in_bytes + m.output_size_in_bytes + m.temp_size_in_bytes
        return total / GIB
    except Exception:  # noqa: BLE001 (not every backend reports it)
        return None


def _median_time(run, repeats: int = 3) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(run())
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def bench_env(env: env_build.Env, batch: int, steps: int) -> dict:
    """Raw env steps/s of `steps` batched steps over `batch` envs (random actions); the env's
    batched step as PPO runs it (`env.step_batch`: vmap, fewer depth-camera marches)."""
    reset_fn, step_fn = env_lib.bind(env)
    keys = jax.random.split(jax.random.key(0), batch)
    state = jax.jit(jax.vmap(reset_fn))(keys)
    step = batched_step(step_fn)

    def rollout(state, key):
        def body(state, key):
            action = jax.random.normal(key, state.last_action.shape)
            state = step(state, action)
            return state, state.reward.mean()

        return jax.lax.scan(body, state, jax.random.split(key, steps))

    t0 = time.perf_counter()
    compiled = jax.jit(rollout).lower(state, jax.random.key(1)).compile()
    compile_s = time.perf_counter() - t0
    run_s = _median_time(lambda: compiled(state, jax.random.key(1)))
    return {"batch": batch, "compile_s": compile_s, "steps_per_s": batch * steps / run_s,
            "exec_gib": _executable_gib(compiled), "peak_gib": _peak_gib()}


def bench_ppo(resolved: config_lib.Resolved, iterations: int) -> dict:
    """End-to-end PPO steps/s of the experiment's train chunk (the function train.py runs)."""
    trainer = trainer_lib.build(resolved)
    state = jax.jit(trainer.init)(jax.random.PRNGKey(0))
    chunk = ppo.make_train_chunk(trainer.train_step, iterations)
    t0 = time.perf_counter()
    compiled = chunk.lower(state).compile()
    compile_s = time.perf_counter() - t0
    holder = [state]

    def run():
        holder[0], metrics = compiled(holder[0])  # the state is donated: keep the new one
        return metrics

    run_s = _median_time(run)
    steps = iterations * resolved.ppo.batch_size
    return {"batch": resolved.ppo.num_envs, "compile_s": compile_s, "steps_per_s": steps / run_s,
            "exec_gib": _executable_gib(compiled), "peak_gib": _peak_gib()}


def bench_brax(resolved: config_lib.Resolved, iterations: int, epochs: int = 3) -> dict:
    import brax_compat

    reset_fn, step_fn = env_lib.bind(trainer_lib.make_env(resolved))
    out = brax_compat.train_brax_ppo(reset_fn, step_fn, 12, resolved.ppo, iterations, epochs)
    sps = out["sps"]
    return {"batch": resolved.ppo.num_envs,
            "steps_per_s": statistics.median(sps) if sps else None,
            "setup_compile_first_epoch_s": out["until_first_report_s"],
            "total_s": out["total_s"], "peak_gib": _peak_gib()}


def _resolve(overrides: list[str], num_envs: int) -> config_lib.Resolved:
    return config_lib.resolve(config_lib.compose(overrides + [f"ppo.num_envs={num_envs}"]))


def _brax_row(results: dict, overrides: list[str], args) -> None:
    row = bench_brax(_resolve(overrides, args.brax_batch), args.ppo_iterations)
    results["brax"] = row
    _save(results, args.out)
    print(f"brax {args.brax_batch:>6} envs: {_fmt(row['steps_per_s'], '>12,.0f')} env steps/s"
          f"  (setup + compile + first epoch {row['setup_compile_first_epoch_s']:.1f} s)",
          flush=True)


def _save(results: dict, path: str) -> None:
    """Rewritten after every row, so a run stopped by a time limit keeps what it measured."""
    if path:
        with open(path, "w") as f:
            json.dump(results, f, indent=1)


def _fmt(value, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python benchmarks/bench.py",
                                     description=__doc__.split("\n")[0])
    parser.add_argument("overrides", nargs="*", help="experiment=NAME and key=value overrides")
    parser.add_argument("--batch-sizes", type=int, nargs="+",
                        default=[1024, 2048, 4096, 8192, 16384])
    parser.add_argument("--ppo-batch-sizes", type=int, nargs="*", default=None,
                        help="batch sizes for end-to-end PPO (default: --batch-sizes)")
    parser.add_argument("--env-steps", type=int, default=100)
    parser.add_argument("--ppo-iterations", type=int, default=4)
    parser.add_argument("--brax-batch", type=int, default=4096, help="0: skip brax")
    parser.add_argument("--out", default="", help="also write the figures as JSON here")
    args = parser.parse_args(argv)
    overrides = args.overrides or ["experiment=blind_rough"]
    if not any(o.startswith("experiment=") for o in overrides):
        overrides = ["experiment=blind_rough", *overrides]
    checks = [("--batch-sizes", b, 1) for b in args.batch_sizes]
    checks += [("--ppo-batch-sizes", b, 1) for b in args.ppo_batch_sizes or []]
    checks += [("--brax-batch", args.brax_batch, 0), ("--env-steps", args.env_steps, 1),
               ("--ppo-iterations", args.ppo_iterations, 1)]
    for flag, value, least in checks:
        if value < least:
            print(f"error: {flag} {value}: must be >= {least}", file=sys.stderr)
            return 2
    try:
        base = _resolve(overrides, args.batch_sizes[0])
    except config_lib.ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2

    from catwalk_jax import compile_cache

    compile_cache.apply(base.train.compile_cache)  # train's key: compile_cache=DIR
    dev = jax.devices()[0]
    print(f"device: {dev.device_kind} ({dev.platform}), jax {jax.__version__}; "
          f"{' '.join(overrides)}; unroll {base.ppo.unroll_length}, "
          f"{base.ppo.num_minibatches} minibatches x {base.ppo.num_epochs} epochs", flush=True)
    results: dict = {"device": dev.device_kind, "jax": jax.__version__, "overrides": overrides,
                     "env": [], "ppo": [], "brax": None}
    env = trainer_lib.make_env(base)
    for batch in args.batch_sizes:
        row = bench_env(env, batch, args.env_steps)
        results["env"].append(row)
        _save(results, args.out)
        print(f"env  {batch:>6} envs: {row['steps_per_s']:>12,.0f} env steps/s  compile "
              f"{row['compile_s']:6.1f} s  exec {_fmt(row['exec_gib'], '.2f')} GiB  peak "
              f"{_fmt(row['peak_gib'], '.2f')} GiB", flush=True)
    ppo_sizes = args.batch_sizes if args.ppo_batch_sizes is None else args.ppo_batch_sizes
    # brax runs right after our PPO at its batch size, before larger (slower to compile) ones
    brax_after = next((i for i, b in enumerate(ppo_sizes) if b == args.brax_batch),
                      len(ppo_sizes) - 1)
    if args.brax_batch and not ppo_sizes:
        _brax_row(results, overrides, args)
    for i, batch in enumerate(ppo_sizes):
        row = bench_ppo(_resolve(overrides, batch), args.ppo_iterations)
        results["ppo"].append(row)
        _save(results, args.out)
        print(f"ppo  {batch:>6} envs: {row['steps_per_s']:>12,.0f} env steps/s  compile "
              f"{row['compile_s']:6.1f} s  exec {_fmt(row['exec_gib'], '.2f')} GiB  peak "
              f"{_fmt(row['peak_gib'], '.2f')} GiB", flush=True)
        if args.brax_batch and i == brax_after:
            _brax_row(results, overrides, args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
