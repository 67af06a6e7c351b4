"""The policy file format: its constants, `PolicyFileError`, and the checks that a
`policy.npz` (or an ONNX file's header) describes an actor this package can run.

The file format (`policy.npz`, written by export.py) is a plain numpy archive: `meta` holds a
UTF-8 JSON header (format version, observation layout and units, joint order, default pose,
action scale and clip, PD gains, control rate, torque limits, command ranges, the config and
project version that made it), `obs_mean`/`obs_std`/`obs_eps` the frozen normalizer of the
48-d policy observation (or, `actor_input` "privileged_scan", of the 235-d proprioception +
height scan), and the actor's weights, float32. `meta["network"]` says which actor (a missing
field means "mlp"):

* "mlp": `layer{i}_w`/`layer{i}_b` the dense layers (x @ w + b, activation between layers,
  none after the last). Inference: a = MLP((obs - obs_mean) / (obs_std + obs_eps)), the
  Gaussian mean. `action_log_std` [A], where present, is training's exploration noise (read
  only by a warm start, `train init_from=policy.npz`). With `actor_input` "privileged_scan"
  obs is the 48-d proprioception followed by the height scan (obs_layout's `height_scan`:
  clip(base z - ground z, scan_clip) under the `scan_x` x `scan_y` grid rotated by the base
  yaw, x-major; deploy/height_scan.py builds it from a heightfield).
* "vision_gru" (`"recurrent": true`; networks_vision.VisionActor without its estimator): the
  header adds `vision` (conv_channels, conv_kernels, conv_strides, encoder_hidden_sizes,
  latent_size, gru_size, head_hidden_sizes, depth_range), `gru_size`, `use_depth`,
  `depth_shape` [H, W] ([] without a camera), `obs_size`, `action_size`, `actor_arrays`
  (the names below) and, informative, `conv_padding` "SAME" and `conv_kernel_layout` "HWIO";
  the camera itself (resolution, fov, pitch, range, rate, latency) is `env_config.depth`.
  Arrays are named `actor/` + the flax parameter path:
      actor/encoder/Conv_{i}/kernel [k, k, Cin, Cout] (HWIO), actor/encoder/Conv_{i}/bias
      actor/encoder/MLP_0/Dense_{j}/kernel [in, out], .../bias       (depth -> latent)
      actor/gru/{ir,iz,in}/kernel [X, G], actor/gru/{ir,iz,in}/bias [G]
      actor/gru/{hr,hz,hn}/kernel [G, G], actor/gru/hn/bias [G]
      actor/head/Dense_{j}/kernel, .../bias                          (h -> action mean)
      actor/log_std [A]                                              (not used to act)
  Inference: o = (obs - obs_mean) / (obs_std + obs_eps); the depth image (not normalized by
  statistics) becomes d' = 2 (d - lo) / (hi - lo) - 1 over vision.depth_range, then
  convolutions (stride conv_strides, "SAME" padding as XLA: pad_total = max((ceil(n / s) - 1)
  s + k - n, 0), pad_lo = pad_total // 2, activation after each), flattened row-major
  (H, W, C), the encoder MLP -> latent [L]; x = [o, latent] (just o without a camera);
  flax's GRUCell:
      r = sigmoid(x W_ir + b_ir + h W_hr),  z = sigmoid(x W_iz + b_iz + h W_hz),
      n = tanh(x W_in + b_in + r * (h W_hn + b_hn)),  h' = (1 - z) * n + z * h;
  action mean = head(h'). h starts at zeros in every episode.

This module imports only numpy and json; policy.py builds the actors from what it accepts.
"""

from __future__ import annotations

import json
import os
import zipfile

import numpy as np

from catwalk_jax.deploy.numpy_layers import ACTIVATIONS

FORMAT = "catwalk_jax.policy"
FORMAT_VERSION = 1
COMMON_META = (
    "format", "version", "obs_layout", "joint_names", "default_pose", "action_scale",
    "action_clip", "kp", "kd", "control_dt", "torque_limits", "command_ranges", "activation",
)
REQUIRED_META = COMMON_META + ("num_layers",)  # an "mlp" file
VISION_META = COMMON_META + ("recurrent", "vision", "gru_size", "use_depth", "depth_shape",
                             "obs_size", "action_size")  # a "vision_gru" file
VISION_FIELDS = ("conv_channels", "conv_kernels", "conv_strides", "encoder_hidden_sizes",
                 "latent_size", "gru_size", "head_hidden_sizes", "depth_range")
NETWORKS = ("mlp", "vision_gru")
# What the actor reads (`actor_input`; a missing field means "policy"): "policy" the 48-d
# proprioception of `obs_layout`; "privileged_scan" that proprioception (noise-free in
# training) followed by the height scan, whose grid and clip the header gives in SCAN_META.
ACTOR_INPUTS = ("policy", "privileged_scan")
SCAN_META = ("scan_x", "scan_y", "scan_clip")
ACTOR_PREFIX = "actor/"


class PolicyFileError(ValueError):
    """A policy file that is missing, of another format or version, or incomplete."""


def _is_size(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool) and x > 0


def _is_sizes(x) -> bool:
    return isinstance(x, list) and all(_is_size(v) for v in x)


def _check_vision_meta(path: str, meta: dict) -> None:
    """The header of a "vision_gru" file must describe a network we can rebuild."""
    v = meta["vision"]
    if not isinstance(v, dict) or any(k not in v for k in VISION_FIELDS):
        lacks = VISION_FIELDS if not isinstance(v, dict) else [k for k in VISION_FIELDS
                                                               if k not in v]  # fmt: skip
        raise PolicyFileError(f"{path}: vision header lacks {', '.join(lacks)}")
    convs = [v["conv_channels"], v["conv_kernels"], v["conv_strides"]]
    lists = convs + [v["encoder_hidden_sizes"], v["head_hidden_sizes"]]
    if not all(_is_sizes(x) for x in lists) or len({len(c) for c in convs}) != 1:
        raise PolicyFileError(f"{path}: vision layer sizes must be lists of positive ints, "
                              "the three conv lists of one length")  # fmt: skip
    sizes = [v["latent_size"], v["gru_size"], meta["gru_size"], meta["obs_size"],
             meta["action_size"]]  # fmt: skip
    if not all(_is_size(x) for x in sizes) or v["gru_size"] != meta["gru_size"]:
        raise PolicyFileError(f"{path}: latent, gru, obs and action sizes must be positive ints")
    lo_hi = v["depth_range"]
    if not (isinstance(lo_hi, list) and len(lo_hi) == 2 and lo_hi[0] < lo_hi[1]):
        raise PolicyFileError(f"{path}: vision.depth_range={lo_hi!r} must be [low, high]")
    shape, use_depth = meta["depth_shape"], meta["use_depth"]
    if not (isinstance(use_depth, bool) and _is_sizes(shape)
            and len(shape) == (2 if use_depth else 0)):  # fmt: skip
        raise PolicyFileError(f"{path}: depth_shape={shape!r} must be [H, W] with use_depth, "
                              "[] without")  # fmt: skip


def reads_height_scan(meta: dict) -> bool:
    """Whether a (checked) header's actor reads the height scan after the proprioception."""
    return meta.get("actor_input", "policy") == "privileged_scan"


def _check_actor_input(path: str, meta: dict, network: str) -> None:
    actor_input = meta.get("actor_input", "policy")
    if actor_input not in ACTOR_INPUTS:
        raise PolicyFileError(f"{path}: actor_input {actor_input!r}; this catwalk_jax reads "
                              f"{', '.join(ACTOR_INPUTS)}")  # fmt: skip
    if actor_input == "policy":
        return
    if network != "mlp":
        raise PolicyFileError(f"{path}: a {network} actor with actor_input {actor_input!r}; "
                              f"only an mlp actor reads the height scan")  # fmt: skip
    missing = [k for k in SCAN_META if k not in meta]
    if missing:
        raise PolicyFileError(f"{path}: metadata lacks {', '.join(missing)}")
    x, y, clip = meta["scan_x"], meta["scan_y"], meta["scan_clip"]
    if not (isinstance(x, list) and isinstance(y, list) and x and y
            and isinstance(clip, list) and len(clip) == 2 and clip[0] < clip[1]):
        raise PolicyFileError(f"{path}: scan_x, scan_y must be lists of offsets (m) and "
                              f"scan_clip [low, high]")  # fmt: skip


def read_header(archive, path: str) -> dict:
    if "meta" not in archive.files:
        raise PolicyFileError(f"not a policy file: {path} (no 'meta' header; not a catwalk_jax "
                              f"policy file)")
    try:
        meta = json.loads(np.asarray(archive["meta"], np.uint8).tobytes().decode("utf-8"))
    except (ValueError, TypeError, UnicodeDecodeError) as err:
        raise PolicyFileError(f"{path}: unreadable 'meta' header ({err})") from None
    return check_meta(meta, path)


def check_meta(meta, path: str) -> dict:
    """A header (the JSON object, from an .npz or an .onnx file) that this runtime can act on:
    format, version, network and the fields it needs; else a one-line PolicyFileError."""
    if not isinstance(meta, dict):
        raise PolicyFileError(f"{path}: 'meta' header is not a JSON object")
    if meta.get("format") != FORMAT:
        raise PolicyFileError(f"{path}: format {meta.get('format')!r}, expected {FORMAT!r}")
    if meta.get("version") != FORMAT_VERSION:
        raise PolicyFileError(
            f"{path}: policy format version {meta.get('version')!r}; this catwalk_jax reads "
            f"version {FORMAT_VERSION}"
        )
    network = meta.get("network", "mlp")  # files written before the field are MLPs
    if network not in NETWORKS:
        raise PolicyFileError(f"{path}: network {network!r}; this catwalk_jax reads "
                              f"{', '.join(NETWORKS)}")  # fmt: skip
    missing = [k for k in (REQUIRED_META if network == "mlp" else VISION_META) if k not in meta]
    if missing:
        raise PolicyFileError(f"{path}: metadata lacks {', '.join(missing)}")
    if meta["activation"] not in ACTIVATIONS:
        raise PolicyFileError(f"{path}: unknown activation {meta['activation']!r}")
    _check_actor_input(path, meta, network)
    if network == "vision_gru":
        _check_vision_meta(path, meta)
        return meta
    n = meta["num_layers"]
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise PolicyFileError(f"{path}: num_layers={n!r} must be a positive int")
    return meta


def check_mlp_shapes(path: str, meta: dict, mean, std, weights, biases) -> None:
    """The arrays must chain: obs [P] -> layer 0 -> ... -> action [len(joint_names)]."""
    size = mean.shape
    if mean.ndim != 1 or std.shape != size:
        raise PolicyFileError(f"{path}: obs_mean {mean.shape} and obs_std {std.shape} differ")
    for i, (w, b) in enumerate(zip(weights, biases)):
        if w.ndim != 2 or w.shape[0] != size[0] or b.shape != (w.shape[1],):
            raise PolicyFileError(
                f"{path}: layer{i}_w {w.shape} / layer{i}_b {b.shape} do not take {size[0]} inputs"
            )
        size = (w.shape[1],)
    if size[0] != len(meta["joint_names"]):
        raise PolicyFileError(
            f"{path}: last layer gives {size[0]} actions for {len(meta['joint_names'])} joints"
        )
    if reads_height_scan(meta):
        want = sum(int(e["size"]) for e in meta["obs_layout"])
        scan = len(meta["scan_x"]) * len(meta["scan_y"])
        if mean.shape[0] != want or meta["obs_layout"][-1].get("size") != scan:
            raise PolicyFileError(f"{path}: a height-scan actor reads {mean.shape[0]} inputs, "
                                  f"its obs_layout gives {want} ending in a {scan}-point scan")


def open_archive(path: str):
    if os.path.isfile(path) and not zipfile.is_zipfile(path):
        # numpy would try text or a pickle and blame those; the file is simply not an archive
        raise PolicyFileError(f"not a policy file: {path} (cannot read policy file: not an "
                              f".npz archive, {os.path.getsize(path)} bytes of something else)")
    try:
        archive = np.load(path, allow_pickle=False)
    except Exception as err:  # noqa: BLE001  (OSError, ValueError, BadZipFile, EOFError, ...)
        raise PolicyFileError(f"{path}: cannot read policy file ({err})") from None
    if not hasattr(archive, "files"):  # a bare .npy array, not an .npz archive
        raise PolicyFileError(f"not a policy file: {path} (not an .npz archive)")
    return archive


def check_finite(path: str, arrays: dict[str, np.ndarray]) -> None:
    """NaN or inf weights make every action NaN: refuse them at load, not at the first step."""
    bad = next((name for name, a in arrays.items() if not np.all(np.isfinite(a))), None)
    if bad is not None:
        raise PolicyFileError(f"{path}: {bad} holds NaN or infinite values; a policy file "
                              f"needs finite weights and normalizer")


def read_meta(path: str) -> dict:
    """A policy file's checked header alone (no weights); a bad file raises PolicyFileError."""
    with open_archive(path) as archive:
        return read_header(archive, path)


def _dense_shapes(prefix: str, in_size: int, hidden: list[int], out_size: int) -> dict:
    """{prefix/Dense_j/kernel: (in, out), prefix/Dense_j/bias: (out,)} of an MLP's layers."""
    shapes, sizes = {}, [in_size, *hidden, out_size]
    for j in range(len(sizes) - 1):
        a, b = sizes[j], sizes[j + 1]
        shapes[f"{prefix}/Dense_{j}/kernel"], shapes[f"{prefix}/Dense_{j}/bias"] = (a, b), (b,)
    return shapes


def vision_param_shapes(meta: dict) -> dict[str, tuple[int, ...]]:
    """Every array a "vision_gru" file must hold (name -> shape), from its header alone."""
    v, p = meta["vision"], ACTOR_PREFIX
    shapes: dict[str, tuple[int, ...]] = {}
    x_size = meta["obs_size"]
    if meta["use_depth"]:
        (h, w), c_in = meta["depth_shape"], 1
        for i, (c, k, s) in enumerate(zip(v["conv_channels"], v["conv_kernels"],
                                          v["conv_strides"])):  # fmt: skip
            shapes[f"{p}encoder/Conv_{i}/kernel"] = (k, k, c_in, c)
            shapes[f"{p}encoder/Conv_{i}/bias"] = (c,)
            h, w, c_in = -(-h // s), -(-w // s), c  # SAME: ceil(n / s)
        shapes.update(_dense_shapes(f"{p}encoder/MLP_0", h * w * c_in,
                                    v["encoder_hidden_sizes"], v["latent_size"]))  # fmt: skip
        x_size += v["latent_size"]
    g = v["gru_size"]
    for gate in ("ir", "iz", "in"):
        shapes[f"{p}gru/{gate}/kernel"], shapes[f"{p}gru/{gate}/bias"] = (x_size, g), (g,)
    for gate in ("hr", "hz", "hn"):
        shapes[f"{p}gru/{gate}/kernel"] = (g, g)
    shapes[f"{p}gru/hn/bias"] = (g,)
    shapes.update(_dense_shapes(f"{p}head", g, v["head_hidden_sizes"], meta["action_size"]))
    shapes[f"{p}log_std"] = (meta["action_size"],)
    return shapes


def shipped_policies(recurrent: bool = False) -> dict[str, str]:
    """{name: path} of the trained policies that ship with the package: the blind MLP ones, and
    with `recurrent` also the vision ones (they need the depth camera, and their CPU
    evaluation is slow, so the flat-ground comparisons leave them out)."""
    folder = os.path.join(os.path.dirname(os.path.dirname(__file__)), "policies")
    if not os.path.isdir(folder):
        return {}
    paths = {name[:-4]: os.path.join(folder, name) for name in sorted(os.listdir(folder))
             if name.endswith(".npz")}
    return {name: path for name, path in paths.items()
            if recurrent or not read_meta(path).get("recurrent", False)}
