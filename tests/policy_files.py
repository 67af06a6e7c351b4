"""Test helper: copies of a policy file with its header or arrays changed (bad-input tests)."""

import json

import numpy as np


def rewrite_policy(src, dst, meta_change=None, drop=(), arrays_change=None) -> str:
    """Copy policy file `src` to `dst` without the arrays in `drop`, the header dict passed
    through `meta_change(meta)` and the array dict through `arrays_change(arrays)` (in place)."""
    with np.load(src) as f:
        arrays = {k: f[k] for k in f.files if k not in drop}
    if meta_change is not None:
        meta = json.loads(arrays["meta"].tobytes().decode())
        meta_change(meta)
        arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    if arrays_change is not None:
        arrays_change(arrays)
    np.savez(dst, **arrays)
    return str(dst)
