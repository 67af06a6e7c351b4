"""`mjx`, imported without the "Failed to import warp" lines MJX prints when the optional
Warp backend is absent (this project uses impl="jax" only). Import mjx from here."""

import contextlib
import io

with contextlib.redirect_stdout(io.StringIO()):
    from mujoco import mjx  # noqa: F401
