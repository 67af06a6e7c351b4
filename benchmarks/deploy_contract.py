"""Write docs/deploy.md, the robot integrator's contract, from a policy file's header.

    python benchmarks/deploy_contract.py [--policy catwalk_jax/policies/blind_rough.npz]
        [--out docs/deploy.md] [--check]

Every number in the document (observation layout, normalizer, joint order, default pose,
action scale and clip, PD gains, torque limits, rates, command ranges, termination limits,
training noise) is read from the header, so the document cannot drift from the file it
describes; tests/test_onnx.py checks that the committed docs/deploy.md is what this writes for
the shipped blind_rough policy. The prose states what the env code does (go1/sensing.py and
env.py build the observation, go1/physics.py the PD law, env.py's spawn and endings).
--check exits 1 when --out differs from what would be written.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import xml.etree.ElementTree as ET

from catwalk_jax.deploy import onnx_policy
from catwalk_jax.deploy.onnx_export import OPSET
from catwalk_jax.deploy import policy as deploy

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEFAULT_POLICY = os.path.join("catwalk_jax", "policies", "blind_rough.npz")
DEFAULT_OUT = os.path.join("docs", "deploy.md")
MODEL_XML = os.path.join(ROOT, "catwalk_jax", "assets", "go1.xml")

# Per observation group: the entries' names, how the env computes it (sensing.base_frame,
# go1/observation.observe) and the EnvConfig.noise field of its training noise (None: noise-free).
AXES = ("x", "y", "z")
GROUPS = {
    "base_lin_vel": (AXES, "R^T v: the base's world linear velocity (MuJoCo free joint "
                     "qvel[0:3]) in the body frame; on a robot, a state estimate", "lin_vel"),
    "base_ang_vel": (AXES, "body-frame angular velocity (free joint qvel[3:6]): the IMU gyro",
                     "ang_vel"),
    "gravity": (AXES, "R^T (0, 0, -1): gravity's direction in the body frame from the IMU "
                "orientation quaternion (w, x, y, z)", "gravity"),
    "command": (("vx", "vy", "yaw_rate"), "the velocity command the operator gives", None),
    "joint_pos_minus_default": (None, "encoder position minus default_pose", "joint_pos"),
    "joint_vel": (None, "encoder velocity", "joint_vel"),
    "previous_action": (None, "the previous step's `action` output (already clipped); zeros "
                        "at the first step", None),
}  # fmt: skip


def _num(x: float) -> str:
    return f"{x:.6g}"


def tilt_degrees(gravity_z: float) -> str:
    """The tilt from upright at which body-frame gravity's z (-cos tilt) reaches gravity_z."""
    return _num(round(math.degrees(math.acos(-gravity_z)), 1))


def physics_dt(meta: dict) -> float:
    """The env's physics step: env_config.physics_dt, else the Go1 model's own timestep."""
    dt = meta.get("env_config", {}).get("physics_dt")
    return float(dt) if dt else float(ET.parse(MODEL_XML).getroot().find("option").get("timestep"))


def group_rows(meta: dict) -> list[str]:
    """One table row per observation group: indices, meaning, units, training noise."""
    noise = meta.get("env_config", {}).get("noise", {})
    rows, i = [], 0
    for group in meta["obs_layout"]:
        _, meaning, noise_key = GROUPS[group["name"]]
        scale = noise.get("level", 0.0) * noise.get(noise_key, 0.0) if noise_key else 0.0
        rows.append(f"| {i}-{i + group['size'] - 1} | {group['name']} | {meaning} | "
                    f"{group['units']} | {_num(scale)} |")  # fmt: skip
        i += group["size"]
    return rows


def entry_rows(meta: dict, policy: deploy.Policy) -> list[str]:
    """One table row per observation entry: index, name, the frozen normalizer's mean, std."""
    rows, i = [], 0
    for group in meta["obs_layout"]:
        names = GROUPS[group["name"]][0] or meta["joint_names"]
        for name in names[: group["size"]]:
            rows.append(f"| {i} | {group['name']}.{name} | {_num(policy.obs_mean[i])} | "
                        f"{_num(policy.obs_std[i])} |")  # fmt: skip
            i += 1
    return rows


def joint_rows(meta: dict) -> list[str]:
    return [f"| {j} | {name} | {_num(q)} | {_num(limit)} |" for j, (name, q, limit) in
            enumerate(zip(meta["joint_names"], meta["default_pose"], meta["torque_limits"]))]


def interface_rows(meta: dict) -> list[str]:
    io = onnx_policy.interface(meta)
    def shape(dims) -> str:
        return "[" + ", ".join(str(d) for d in dims) + "]"

    rows = [f"| input | `{n}` | {shape(s)} | float32 |" for n, s in io["inputs"]]
    return rows + [f"| output | `{n}` | {shape(s)} | float32 |" for n, s in io["outputs"]]


def _ranges(meta: dict) -> str:
    r = meta["command_ranges"]
    return (f"vx in [{_num(r['lin_vel_x'][0])}, {_num(r['lin_vel_x'][1])}] m/s, vy in "
            f"[{_num(r['lin_vel_y'][0])}, {_num(r['lin_vel_y'][1])}] m/s, yaw rate in "
            f"[{_num(r['yaw_rate'][0])}, {_num(r['yaw_rate'][1])}] rad/s")


LOOP = '''```python
import json

import numpy as np
import onnxruntime as ort

options = ort.SessionOptions()
options.intra_op_num_threads = options.inter_op_num_threads = 1
session = ort.InferenceSession("policy.onnx", options, providers=["CPUExecutionProvider"])
meta = {k: json.loads(v) for k, v in session.get_modelmeta().custom_metadata_map.items()}
default_pose = np.array(meta["default_pose"])
limits = np.array(meta["torque_limits"])
kp, kd, scale, obs_clip = meta["kp"], meta["kd"], meta["action_scale"], meta["obs_clip"]


def gravity_in_body(quat_wxyz):
    w, x, y, z = np.asarray(quat_wxyz) / np.linalg.norm(quat_wxyz)
    return -np.array([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)])


robot.hold(default_pose, kp, kd)      # your start-up: stand up into the default pose first
prev_action = np.zeros(12)
while robot.ok():                     # once every control_dt
    s = robot.read()                  # your estimator and drivers, joints in joint_names order
    obs = np.concatenate([s.base_lin_vel, s.gyro, gravity_in_body(s.quat_wxyz), s.command,
                          s.joint_pos - default_pose, s.joint_vel, prev_action])
    obs = np.clip(np.nan_to_num(obs), -obs_clip, obs_clip).astype(np.float32)[None]
    (action,) = session.run(["action"], {"obs": obs})   # normalized, actor, clipped: in graph
    prev_action = action[0].astype(np.float64)
    target = default_pose + scale * prev_action
    if robot.fallen():                # see "Falls" above
        robot.damp()
        break
    for _ in range(N_SUBSTEPS):       # the PD law at the motor rate, with the same target
        q, qd = robot.joints()
        robot.set_torques(np.clip(kp * (target - q) - kd * qd, -limits, limits))
```'''


def render(meta: dict, policy: deploy.Policy, source: str) -> str:
    """The whole document for one policy header."""
    env = meta.get("env_config", {})
    control, physics = meta["control_dt"], physics_dt(meta)
    substeps = round(control / physics)
    commands = env.get("commands", {})
    rand = env.get("randomization", {})
    io = "\n".join(interface_rows(meta))
    heading = ("on (the yaw rate steered towards a sampled heading: "
               f"{_num(commands.get('heading_stiffness', 0))} * heading error, clipped to the "
               "yaw rate range)" if commands.get("heading_command") else "off")  # fmt: skip
    loop = LOOP.replace("N_SUBSTEPS", str(substeps))
    standing = _num(100 * commands.get("standing_share", 0))
    return f"""# Deploying a policy: the robot-side contract

<!-- Generated by `python benchmarks/deploy_contract.py` from the policy header;
do not edit by hand: tests/test_onnx.py checks that this file is what the script writes. -->

This is the contract of `{source}` (experiment `{meta.get('experiment', '?')}`,
network `{meta.get('network', 'mlp')}`, format `{meta['format']}` version {meta['version']}).
Every number below is read from the file's header; other policy files may differ, so read
yours (the same script writes its contract: `--policy FILE --out FILE.md`).

## Files

`policy.npz` runs with numpy alone (`catwalk_jax.deploy.Policy`); `policy.onnx` (written
beside it by training and `python -m catwalk_jax.deploy.export`, or by
`python -m catwalk_jax.deploy.onnx_export policy=IN.npz`) is one self-contained ONNX model
(opset {OPSET}): the frozen observation normalizer, the actor and the action clip are in its graph,
and the whole header is in its `metadata_props`, one JSON string per key
(`json.loads(session.get_modelmeta().custom_metadata_map["kp"])`). Both agree to 1e-5 on
every action (tests/test_onnx.py). Graph interface (N: the batch, symbolic):

| | name | shape | type |
|---|---|---|---|
{io}

`action_mean` is the Gaussian mean the actor outputs; `action` =
clip(action_mean, +-{_num(meta['action_clip'])}) is the value to act on and to
feed back as the next observation's previous action; a NaN stays NaN (hold or damp the joints,
do not act on it). A recurrent vision file adds `depth`
[N, H, W] (z-depth in m) and the GRU state `h_in`/`h_out`; zeros at every start.

## Rates

- Control: one policy call every control_dt = {_num(control)} s ({_num(1 / control)} Hz).
- Motors: the PD law below is recomputed every {_num(physics)} s ({substeps} times per control
  step in simulation, with the same targets); a motor driver may run it faster.

## Joint order, default pose, torque limits

Every 12-vector (observation joint entries, actions, targets, gains) is in this order.

| index | joint | default pose (rad) | torque limit (N m) |
|---|---|---|---|
{chr(10).join(joint_rows(meta))}

## Observation ({policy.obs_size} entries, float32)

Build it every control step in this order, replace non-finite entries by finite ones and
clip every entry to +-{_num(meta.get('obs_clip', float('inf')))}
(`deploy.observation.build_observation` does all of this). Frames: the base body's (x forward,
y left, z up). Training added uniform noise of +- the last column to each entry: sensors should
be no noisier.

| indices | group | meaning | units | training noise +- |
|---|---|---|---|---|
{chr(10).join(group_rows(meta))}

The graph normalizes the observation itself, (obs - mean) / (std + {_num(policy.obs_eps)}),
with the frozen statistics below: feed the raw values.

| index | entry | normalizer mean | normalizer std |
|---|---|---|---|
{chr(10).join(entry_rows(meta, policy))}

## Action to joint targets

joint_target = default_pose + {_num(meta['action_scale'])} * clip(action,
+-{_num(meta['action_clip'])}), in rad and the joint order above. The ONNX `action` output is
already clipped; the numpy runtime's `joint_targets` clips too.

## PD law

tau = clip(Kp * (joint_target - q) - Kd * qd, +-torque_limit) in N m, with
Kp = {_num(meta['kp'])} N m/rad, Kd = {_num(meta['kd'])} N m s/rad, q and qd the joint encoder
position and velocity; recomputed at every motor step with the control step's target.
Training randomized motor strength in {rand.get('motor_strength_range')} and Kp, Kd by factors
in {rand.get('kp_scale_range')} and {rand.get('kd_scale_range')}.

## Commands

{_ranges(meta)}, body frame. In training an xy command with norm below
{_num(commands.get('min_lin_vel', 0))} m/s was set to zero, {standing} % of commands were all
zero (standing), commands were resampled every {_num(commands.get('resample_s', 0))} s, and
heading commands were {heading}. Commands outside the ranges were never seen.

## Start-up

Training episodes start standing: joints at the default pose, the base
{_num(env.get('spawn_clearance', 0))} m above its standing height over the ground, previous
action zeros (and a recurrent policy's GRU state zeros). On the robot, bring the joints to the
default pose with the PD law first (a slow ramp of the targets from the current pose), then
start the policy with previous_action = 0.

## Falls

A training episode ended, and the policy was never trained to recover, when the trunk
{'or a thigh ' if env.get('terminate_on_thigh_contact') else ''}touched the ground, when
body-frame gravity's z exceeded {_num(env.get('tilt_gravity_z', 0))} (a tilt beyond
{tilt_degrees(env.get('tilt_gravity_z', 0))} degrees from upright), or when a velocity was
non-finite or above {_num(env.get('max_qvel', 0))} (rad/s, m/s). On the robot, stop calling the
policy in those states and switch the motors to damping (Kp 0, a small Kd).

## Minimal control loop (onnxruntime)

`robot` stands for your drivers and state estimator.

{loop}
"""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default=DEFAULT_POLICY)
    parser.add_argument("--out", default=DEFAULT_OUT)
    parser.add_argument("--check", action="store_true", help="exit 1 if --out differs")
    args = parser.parse_args(argv)
    policy = deploy.Policy.load(os.path.join(ROOT, args.policy))
    text = render(policy.meta, policy, args.policy)
    out = os.path.join(ROOT, args.out)
    if args.check:
        same = os.path.isfile(out) and open(out).read() == text
        print(f"{args.out} is {'up to date' if same else 'out of date'}")
        return 0 if same else 1
    with open(out, "w") as f:
        f.write(text)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
