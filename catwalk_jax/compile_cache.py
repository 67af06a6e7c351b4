"""JAX's persistent compilation cache: a second run of the same program on the same machine
loads its XLA executables from disk instead of compiling them (tracing and lowering still run).

train's `compile_cache=DIR` key picks the folder (training/config.py checks it with `problem`,
train.py calls `apply` before the run compiles; benchmarks/bench.py takes the key too); the
evaluation commands use `default_dir`.
"""

from __future__ import annotations

import os
from collections.abc import Mapping

from catwalk_jax import cli_paths

# Programs that compile faster than this are not written: a run compiles hundreds of tiny
# helpers (random keys, casts) that would fill the folder and load no faster than they compile.
MIN_COMPILE_TIME_S = 1.0
MIN_COMPILE_TIME_ENV = "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"
ALLOWED = "a folder this user can write (made if absent), or compile_cache= to turn it off"


def per_user_dir(environ: Mapping[str, str] = os.environ) -> str:
    """$XDG_CACHE_HOME/catwalk_jax/jax; ~/.cache/catwalk_jax/jax where that is unset or empty."""
    base = environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "catwalk_jax", "jax")


def default_dir() -> str:
    """The folder JAX is set to already (JAX_COMPILATION_CACHE_DIR, or a program that calls
    train.main after setting one, as the tests do), else `per_user_dir()`: a choice made
    outside the command is kept."""
    import jax

    return jax.config.jax_compilation_cache_dir or per_user_dir()


def problem(folder: str) -> str | None:
    """Why `folder` cannot hold the cache, or None. An absent folder is fine when its nearest
    existing parent takes new files: JAX makes the folder at its first write."""
    path = os.path.abspath(os.path.expanduser(folder))
    while not os.path.exists(path) and path != os.path.dirname(path):
        path = os.path.dirname(path)
    return cli_paths.folder_problem(path)


def apply(folder: str | None) -> None:
    """Point JAX's persistent cache at `folder` ('' or None: off) for the compiles to come."""
    import jax
    from jax.experimental.compilation_cache import compilation_cache

    folder = os.path.abspath(os.path.expanduser(folder)) if folder else None
    if folder == jax.config.jax_compilation_cache_dir:
        return  # a folder set outside (JAX_COMPILATION_CACHE_DIR) keeps its threshold too
    jax.config.update("jax_compilation_cache_dir", folder)
    if folder and MIN_COMPILE_TIME_ENV not in os.environ:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_TIME_S)
    # JAX binds its cache to a folder at a process's first compile; without a reset, a process
    # that compiled already (a sweep's second run, the tests) would keep the old folder.
    compilation_cache.reset_cache()
