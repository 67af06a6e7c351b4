"""catwalk_jax: elegant, symmetric Go1 walking with terrain shaping, in JAX on MuJoCo MJX."""

import contextlib as _contextlib
import io as _io

# mujoco.mjx prints "Failed to import warp" to stdout when the optional Warp backend is
# absent; we use impl="jax" only, so keep that line out of every command's output.
with _contextlib.redirect_stdout(_io.StringIO()):
    import mujoco.mjx  # noqa: F401

__version__ = "0.1.0"
