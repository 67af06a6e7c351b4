"""Convert a policy.npz into one self-contained policy.onnx (run by onnx_policy.py or any ONNX
runtime on the robot).

    python -m catwalk_jax.deploy.onnx_export policy=IN.npz [out=OUT.onnx] [overwrite=true]

The graph (interface: onnx_policy.py's docstring) is built with the `onnx` package's graph
helpers (onnx.helper, onnx.numpy_helper) from the arrays the numpy runtime loads
(deploy.policy.Policy / VisionPolicy), node for node after its equations: the frozen normalizer
(obs - obs_mean) / (obs_std + obs_eps), the dense layers and activation, the CNN ("SAME"
padding as XLA pads, HWIO kernels turned OIHW, the (H, W, C) flatten), flax's GRUCell as ONNX's
GRU operator with linear_before_reset (the same gate equations), and the action clip. Why this
rather than jax2onnx: the .npz is already the frozen, numpy-only contract of a policy, so the
graph is built from exactly the arrays the numpy runtime uses, deploy needs no JAX, and a
converted file can be checked against the numpy runtime input for input. The header travels as
metadata_props (one JSON string per key), so one file suffices. Opset OPSET and IR version
IR_VERSION are fixed (onnxruntime >= 1.17 reads them).
"""

from __future__ import annotations

import json
import os
import sys
import tempfile

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from catwalk_jax import cli, cli_parse
from catwalk_jax.deploy.onnx_policy import ONNX_INTERFACE_KEY, interface, onnx_beside
from catwalk_jax.deploy.numpy_layers import same_padding
from catwalk_jax.deploy.policy import Policy, VisionPolicy
from catwalk_jax.deploy.policy_format import ACTOR_PREFIX, PolicyFileError

OPSET = 17
IR_VERSION = 8  # the IR of opset 17; newer onnx writes a newer IR by default, older runtimes balk


class _Graph:
    """Nodes and float32 initializers, each value named once (prefix + a counter)."""

    def __init__(self):
        self.nodes: list[onnx.NodeProto] = []
        self.initializers: list[onnx.TensorProto] = []
        self._count = 0

    def _name(self, hint: str) -> str:
        self._count += 1
        return f"{hint}_{self._count}"

    def const(self, hint: str, array, dtype=np.float32) -> str:
        name = self._name(hint)
        self.initializers.append(numpy_helper.from_array(np.asarray(array, dtype), name))
        return name

    def op(self, op_type: str, inputs: list[str], hint: str = "", outputs: int = 1,
           out: str | None = None, **attrs) -> str | list[str]:
        """Adds one node; returns its output name (or names, with outputs > 1). `out` names
        the (single) output, e.g. a graph output."""
        names = [out or self._name(hint or op_type.lower()) for _ in range(outputs)]
        self.nodes.append(helper.make_node(op_type, inputs, names, **attrs))
        return names[0] if outputs == 1 else names


def _activation(g: _Graph, x: str, name: str) -> str:
    """numpy_layers.py's activations: elu (alpha 1), relu, tanh, swish = silu = x * sigmoid(x)."""
    if name == "elu":
        return g.op("Elu", [x], alpha=1.0)
    if name == "relu":
        return g.op("Relu", [x])
    if name == "tanh":
        return g.op("Tanh", [x])
    if name in ("swish", "silu"):
        return g.op("Mul", [x, g.op("Sigmoid", [x])], "swish")
    raise PolicyFileError(f"activation {name!r} has no ONNX form here")


def _mlp(g: _Graph, x: str, layers: list[tuple[np.ndarray, np.ndarray]], activation: str,
         hint: str) -> str:
    """x @ w + b per layer (Gemm on [N, in]), the activation between layers, none after."""
    for i, (w, b) in enumerate(layers):
        x = g.op("Gemm", [x, g.const(f"{hint}{i}_w", w), g.const(f"{hint}{i}_b", b)],
                 f"{hint}{i}")  # fmt: skip
        if i < len(layers) - 1:
            x = _activation(g, x, activation)
    return x


def _normalize(g: _Graph, obs: str, mean, std, eps: float) -> str:
    """(obs - obs_mean) / (obs_std + obs_eps), the npz's own three arrays."""
    denominator = g.op("Add", [g.const("obs_std", std), g.const("obs_eps", eps)], "obs_scale")
    return g.op("Div", [g.op("Sub", [obs, g.const("obs_mean", mean)]), denominator], "obs_norm")


def _action_outputs(g: _Graph, mean: str, clip: float) -> None:
    """action_mean, and action = clip(mean, +-clip). A NaN stays NaN: mapping it to 0 would
    send the robot to its default pose without a word (Policy.clip_action raises instead)."""
    g.op("Identity", [mean], out="action_mean")
    g.op("Clip", [mean, g.const("clip_lo", -clip), g.const("clip_hi", clip)], out="action")


def _mlp_layers(prefix: str, params: dict) -> list[tuple[np.ndarray, np.ndarray]]:
    n = sum(1 for k in params if k.startswith(f"{prefix}/Dense_") and k.endswith("/kernel"))
    return [(params[f"{prefix}/Dense_{j}/kernel"], params[f"{prefix}/Dense_{j}/bias"])
            for j in range(n)]  # fmt: skip


def _same_pads(size: tuple[int, int], kernel: int, stride: int) -> list[int]:
    """ONNX Conv pads [h_lo, w_lo, h_hi, w_hi] of XLA's "SAME" (numpy_layers.same_padding)."""
    (h_lo, h_hi), (w_lo, w_hi) = (same_padding(n, kernel, stride) for n in size)
    return [h_lo, w_lo, h_hi, w_hi]


def _depth_encoder(g: _Graph, depth: str, policy: VisionPolicy) -> str:
    """depth [N, H, W] m -> latent [N, L]: scaled to [-1, 1] over depth_range, the convolutions
    (NCHW here, the numpy runtime's NHWC), flattened in (H, W, C) order, the encoder MLP."""
    v, act = policy.meta["vision"], policy.meta["activation"]
    lo, hi = v["depth_range"]
    x = g.op("Unsqueeze", [depth, g.const("channel_axis", [1], np.int64)], "depth_nchw")
    x = g.op("Sub", [g.op("Mul", [g.op("Sub", [x, g.const("depth_lo", lo)]),
                                  g.const("depth_gain", 2.0 / (hi - lo))]),
                     g.const("one", 1.0)], "depth_scaled")  # fmt: skip
    size = tuple(policy.depth_shape)
    for i, stride in enumerate(v["conv_strides"]):
        p = f"{ACTOR_PREFIX}encoder/Conv_{i}"
        kernel = policy.params[f"{p}/kernel"]  # [k, k, Cin, Cout] HWIO
        weight = g.const(f"conv{i}_w", np.transpose(kernel, (3, 2, 0, 1)))  # OIHW
        x = g.op("Conv", [x, weight, g.const(f"conv{i}_b", policy.params[f"{p}/bias"])],
                 f"conv{i}", kernel_shape=list(kernel.shape[:2]), strides=[stride, stride],
                 pads=_same_pads(size, kernel.shape[0], stride))  # fmt: skip
        x = _activation(g, x, act)
        size = tuple(-(-n // stride) for n in size)
    x = g.op("Flatten", [g.op("Transpose", [x], "nhwc", perm=[0, 2, 3, 1])], "flat", axis=1)
    return _mlp(g, x, _mlp_layers(f"{ACTOR_PREFIX}encoder/MLP_0", policy.params), act, "enc")


def _gru(g: _Graph, x: str, h: str, params: dict, size: int) -> str:
    """flax's GRUCell as ONNX's GRU (one time step, linear_before_reset=1): gate order z, r, h;
    W = [W_iz; W_ir; W_in]^T, R likewise, bias [Wb | Rb] with Rb zero but for the candidate's
    b_hn. That operator computes n = tanh(x W_in + b_in + r * (h W_hn + b_hn)), as flax."""

    def p(name: str) -> np.ndarray:
        return params[f"{ACTOR_PREFIX}gru/{name}"]

    w = np.concatenate([p("iz/kernel"), p("ir/kernel"), p("in/kernel")], axis=1).T[None]
    r = np.concatenate([p("hz/kernel"), p("hr/kernel"), p("hn/kernel")], axis=1).T[None]
    zeros = np.zeros(size)
    bias = np.concatenate([p("iz/bias"), p("ir/bias"), p("in/bias"), zeros, zeros,
                           p("hn/bias")])[None]  # fmt: skip
    axis0 = g.const("axis0", [0], np.int64)
    seq = g.op("Unsqueeze", [x, axis0], "gru_x")  # [1, N, X]: one time step
    h0 = g.op("Unsqueeze", [h, axis0], "gru_h0")  # [1, N, G]: one direction
    _, h_last = g.op("GRU", [seq, g.const("gru_w", w), g.const("gru_r", r),
                             g.const("gru_b", bias), "", h0], "gru", outputs=2,
                     hidden_size=size, linear_before_reset=1)  # fmt: skip
    return g.op("Squeeze", [h_last, axis0], out="h_out")


def _tensor(name: str, shape: list) -> onnx.ValueInfoProto:
    return helper.make_tensor_value_info(name, TensorProto.FLOAT, shape)


def _mlp_graph(g: _Graph, policy: Policy) -> None:
    x = _normalize(g, "obs", policy.obs_mean, policy.obs_std, policy.obs_eps)
    mean = _mlp(g, x, list(zip(policy.weights, policy.biases)), policy.meta["activation"], "fc")
    _action_outputs(g, mean, policy.meta["action_clip"])


def _vision_graph(g: _Graph, policy: VisionPolicy) -> None:
    x = _normalize(g, "obs", policy.obs_mean, policy.obs_std, policy.obs_eps)
    if policy.meta["use_depth"]:
        x = g.op("Concat", [x, _depth_encoder(g, "depth", policy)], "gru_in", axis=1)
    h = _gru(g, x, "h_in", policy.params, policy.gru_size)
    head = _mlp_layers(f"{ACTOR_PREFIX}head", policy.params)
    _action_outputs(g, _mlp(g, h, head, policy.meta["activation"], "head"),
                    policy.meta["action_clip"])  # fmt: skip


def metadata_props(meta: dict) -> dict[str, str]:
    """The header as ONNX metadata: every key a JSON string, plus the graph interface."""
    return {**{k: json.dumps(v) for k, v in meta.items()},
            ONNX_INTERFACE_KEY: json.dumps(interface(meta))}  # fmt: skip


def to_onnx(policy: Policy | VisionPolicy) -> onnx.ModelProto:
    """The ONNX model of a loaded policy (numpy runtime object), checked by onnx.checker."""
    g = _Graph()
    network = policy.meta.get("network", "mlp")
    (_vision_graph if network == "vision_gru" else _mlp_graph)(g, policy)
    io = interface(policy.meta)
    graph = helper.make_graph(g.nodes, f"catwalk_jax_{network}",
                              [_tensor(n, s) for n, s in io["inputs"]],
                              [_tensor(n, s) for n, s in io["outputs"]], g.initializers)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)],
                              producer_name="catwalk_jax", ir_version=IR_VERSION,
                              doc_string="Go1 locomotion policy; metadata_props: its header")
    helper.set_model_props(model, metadata_props(policy.meta))
    onnx.checker.check_model(model, full_check=True)
    return model


def _write_atomic(path: str, data: bytes) -> None:
    """Write beside `path`, then rename: a failed write leaves no broken file."""
    fd, tmp = tempfile.mkstemp(prefix=".policy-", suffix=".onnx",
                               dir=os.path.dirname(os.path.abspath(path)))  # fmt: skip
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def convert(npz_path: str, onnx_path: str) -> onnx.ModelProto:
    """Policy.load(npz_path) -> to_onnx -> onnx_path. Raises PolicyFileError on a bad file."""
    model = to_onnx(Policy.load(npz_path))
    _write_atomic(onnx_path, model.SerializeToString())
    return model


# ---------------------------------------------------------------------------------------------
# Command line.

SPEC = cli.Spec(
    "python -m catwalk_jax.deploy.onnx_export",
    "Convert a policy .npz into one self-contained .onnx (header in its metadata_props).",
    keys=(
        cli.Key("policy", cli.STR, help="the policy .npz to convert", required=True,
                metavar="IN.npz"),
        cli.Key("out", cli.STR, "", "the .onnx to write; its folder must exist",
                default_text="IN.onnx"),
        cli.Key("overwrite", cli.BOOL, False, "replace an existing output file"),
    ),
    examples=("policy=catwalk_jax/policies/blind_rough.npz out=runs/blind_rough.onnx",),
    notes="Bad input: a one-line error and exit code 2, before anything is written.",
)  # fmt: skip


def _check_paths(npz_path: str, out: str, overwrite: bool) -> None:
    if not os.path.isfile(npz_path):
        raise cli.UsageError(f"policy={npz_path!r}: no such file")
    if not out.endswith(".onnx"):
        raise cli.UsageError(f"out={out!r}: must end in .onnx")
    if os.path.exists(out) and not overwrite:
        raise cli.UsageError(f"out={out!r} exists; pass overwrite=true to replace it")
    if not os.path.isdir(os.path.dirname(os.path.abspath(out))):
        raise cli.UsageError(f"out={out!r}: its folder does not exist")


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if cli_parse.print_help(SPEC, argv):
        return 0
    try:
        args = cli_parse.parse(SPEC, argv)
        out = args["out"] or onnx_beside(args["policy"])
        _check_paths(args["policy"], out, args["overwrite"])
        model = convert(args["policy"], out)
    except (cli.UsageError, PolicyFileError) as err:
        return cli_parse.fail(err)
    print(f"wrote {out}: {os.path.getsize(out)} bytes, {len(model.graph.node)} nodes, "
          f"opset {OPSET}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
