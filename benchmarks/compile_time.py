"""The train chunk's first compile, split into trace/lower, XLA compile and first run.

    python benchmarks/compile_time.py                        # demo (experiments/demo.yaml)
    python benchmarks/compile_time.py experiment=smoke
    python benchmarks/compile_time.py experiment=blind_rough ppo.num_envs=32
    python benchmarks/compile_time.py experiment=smoke --repeat 2 --constants 5
    python benchmarks/compile_time.py --xla xla_backend_optimization_level=3 \
        --xla xla_cpu_use_fusion_emitters=True        # XLA:CPU's default build

Builds the trainer as train.py does (trainer.build), makes the chunk of `chunk_iterations`
train steps (ppo.make_train_chunk) and times `jit(chunk).lower(state)`, `.compile()` and the
first call (wall seconds, and the CPU seconds of all threads for lower and compile), with the
persistent compilation cache off (every repeat compiles for real; JAX's in-memory trace caches
are cleared between repeats), then a second call (the steady time of a chunk). Also prints the
lowered module's size: StableHLO ops, and the constants folded into it (their count and bytes,
the largest ones), the signs of arrays captured by closure instead of passed as arguments.
Extra `key=value` arguments are config overrides (training/config.py), as for train.py.
"""

from __future__ import annotations

import argparse
import re
import time

import jax
import numpy as np

from catwalk_jax import ppo
from catwalk_jax.training import config as config_lib
from catwalk_jax.training import trainer as trainer_lib

_DTYPE_BYTES = {"f32": 4, "i32": 4, "ui32": 4, "i1": 1, "f64": 8, "i64": 8, "ui8": 1, "i8": 1,
                "f16": 2, "bf16": 2, "ui64": 8, "i16": 2, "ui16": 2}
_CONSTANT = re.compile(r"stablehlo\.constant dense.*?: tensor<([0-9x]*)x?([a-z]+[0-9]+)>")
_OP = re.compile(r"^\s*(?:%\S+ = )?\"?(stablehlo|chlo|mhlo)\.", re.M)


def module_size(text: str, largest: int) -> dict:
    """StableHLO op count and folded constants (count, bytes, the `largest` shapes)."""
    sizes = []
    for dims, dtype in _CONSTANT.findall(text):
        shape = [int(d) for d in dims.split("x") if d]
        sizes.append((int(np.prod(shape)) * _DTYPE_BYTES.get(dtype, 4), f"{dtype}{shape}"))
    sizes.sort(reverse=True)
    return {"ops": len(_OP.findall(text)), "chars": len(text), "constants": len(sizes),
            "constant_bytes": sum(s for s, _ in sizes), "largest": sizes[:largest]}


def measure(resolved: config_lib.Resolved, options: dict | None = None, run: bool = True) -> dict:
    """Seconds of build, init, lower, compile and first run of one chunk, and the sizes.
    Without `run`, the chunk is lowered for the state's shapes only (no init compile)."""
    t0 = time.perf_counter()
    trainer = trainer_lib.build(resolved)
    t_build = time.perf_counter()
    key = jax.random.PRNGKey(resolved.train.seed)
    state = (jax.block_until_ready(trainer.init(key)) if run
             else jax.eval_shape(trainer.init, key))
    t_init = time.perf_counter()
    chunk = ppo.make_train_chunk(trainer.train_step, resolved.train.chunk_iterations)
    cpu0 = time.process_time()
    lowered = chunk.lower(state)
    t_lower, cpu_lower = time.perf_counter(), time.process_time()
    # train.py's build (trainer.cpu_compiler_options on CPU), then the --xla options on top.
    build = {**(trainer_lib.cpu_compiler_options(trainer_lib.CHUNK_LLVM_LEVEL) or {}), **options}
    compiled = lowered.compile(build or None)
    t_compile, cpu_compile = time.perf_counter(), time.process_time()
    steady_s = float("nan")
    if run:
        state, _ = jax.block_until_ready(compiled(state))  # donated: the output goes on
    t_run = time.perf_counter()
    if run:
        jax.block_until_ready(compiled(state))
        steady_s = time.perf_counter() - t_run
    return {"build_s": t_build - t0, "init_s": t_init - t_build, "lower_s": t_lower - t_init,
            "compile_s": t_compile - t_lower, "first_run_s": t_run - t_compile,
            "second_run_s": steady_s,
            "lower_cpu_s": cpu_lower - cpu0, "compile_cpu_s": cpu_compile - cpu_lower,
            "text": lowered.as_text()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("overrides", nargs="*", help="config overrides, key=value")
    parser.add_argument("--repeat", type=int, default=1, help="measurements (fresh traces)")
    parser.add_argument("--constants", type=int, default=3, help="largest constants to list")
    parser.add_argument("--xla", action="append", default=[], metavar="OPTION=VALUE",
                        help="an XLA compiler option for the chunk, e.g. "
                             "xla_backend_optimization_level=0 (repeatable)")
    parser.add_argument("--no-run", action="store_true",
                        help="lower and compile for the state's shapes: no init, no first run")
    args = parser.parse_args()
    overrides = args.overrides
    if not any(o.startswith("experiment=") for o in overrides):
        overrides = ["experiment=demo"] + overrides
    jax.config.update("jax_enable_compilation_cache", False)
    resolved = config_lib.resolve(config_lib.compose(overrides))
    print(f"{' '.join(overrides)}: chunk of {resolved.train.chunk_iterations} iterations, "
          f"{resolved.ppo.num_envs} envs, {jax.devices()[0].device_kind}"
          + (f", XLA options {' '.join(args.xla)}" if args.xla else ""))
    # CPU seconds (all threads) beside the wall ones: steadier on a machine shared with others.
    print(f"{'run':>3} {'build':>7} {'init':>7} {'lower':>7} {'compile':>8} {'1st run':>8} "
          f"{'lower cpu':>10} {'compile cpu':>12} {'2nd run':>8}")
    for i in range(args.repeat):
        jax.clear_caches()
        trainer_lib._traced.cache_clear()
        m = measure(resolved, dict(o.split("=", 1) for o in args.xla), run=not args.no_run)
        print(f"{i:>3} {m['build_s']:7.2f} {m['init_s']:7.2f} {m['lower_s']:7.2f} "
              f"{m['compile_s']:8.2f} {m['first_run_s']:8.2f} {m['lower_cpu_s']:10.2f} "
              f"{m['compile_cpu_s']:12.2f} {m['second_run_s']:8.2f}", flush=True)
    size = module_size(m["text"], args.constants)
    print(f"lowered module: {size['ops']} StableHLO ops, {size['chars'] / 1e6:.2f} M chars, "
          f"{size['constants']} constants of {size['constant_bytes'] / 1e3:.1f} kB; largest: "
          + ", ".join(f"{shape} ({b / 1e3:.1f} kB)" for b, shape in size["largest"]))


if __name__ == "__main__":
    main()
