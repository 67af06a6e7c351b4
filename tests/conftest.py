"""Shared test setup: CPU XLA at -O0 without fusion emitters, a persistent compilation cache,
order-independent keys."""

import os
import subprocess
import sys

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# The benchmark scripts' helpers (bench, control_tasks, brax_compat) live in benchmarks/.
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "benchmarks"))
# LLVM at -O0 for the XLA CPU code the tests compile: their shapes are tiny, so compiling is
# most of their time, and this halved the suite on 2 cores (882 s -> 476 s, 287 tests, a cold
# cache). Results agree with the default (level 3) to float32 rounding (two smoke PPO iterations:
# weights differ by at most 1.6e-6), and the machine code is slower. To test the default
# build, set the level yourself:
# XLA_FLAGS=--xla_backend_optimization_level=3 make test.
# XLA:CPU's older elemental emitters instead of its MLIR fusion emitters compile the same
# programs with about 40 % less CPU time (two smoke-training test files, cold cache: 234 s ->
# 143 s of CPU); set the flag yourself to test the default.


def _xla_accepts(flags: str) -> bool:
    """Whether this jaxlib starts with `flags` in XLA_FLAGS (an unknown flag aborts XLA, and
    flags come and go between releases): a tiny CPU program in a child process."""
    env = {**os.environ, "XLA_FLAGS": flags, "JAX_PLATFORMS": "cpu"}
    probe = "import jax, numpy; jax.jit(lambda x: x + 1)(numpy.ones(2)).block_until_ready()"
    try:
        return subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True,
                              timeout=120).returncode == 0  # fmt: skip
    except subprocess.TimeoutExpired:
        return False


for _flag, _value in (("--xla_backend_optimization_level", "0"),
                      ("--xla_cpu_use_fusion_emitters", "false")):
    _flags = os.environ.get("XLA_FLAGS", "")
    if _flag not in _flags and (_flag.startswith("--xla_backend") or
                                _xla_accepts(f"{_flags} {_flag}={_value}".strip())):
        os.environ["XLA_FLAGS"] = f"{_flags} {_flag}={_value}".strip()

import jax  # noqa: E402
import pytest  # noqa: E402

_CACHE = os.path.join(os.path.dirname(__file__), "..", ".cache", "jax")
jax.config.update("jax_compilation_cache_dir", os.path.abspath(_CACHE))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


@pytest.fixture(autouse=True, scope="module")
def _fresh_trace_caches():
    """Each test file traces as a new process would. JAX's trace caches otherwise carry over
    from earlier files, which changes how the lowered module shares its private functions (one
    `_where` or two): the same smoke train chunk then got a persistent-cache key that depended on
    the test order, and `test_bench.py` compiled it again instead of loading the entry that
    `test_train.py` wrote. With this, the key a file gets in the suite is the key it gets alone,
    and the two files share one. (Cold suites on 2 cores, one run each: 468 s without, 444 s
    with; this shared machine's noise is of that size.)"""
    jax.clear_caches()
