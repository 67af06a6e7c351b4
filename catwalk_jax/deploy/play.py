"""Run an exported policy in plain MuJoCo (the C simulator), headless or in the viewer.

    python -m catwalk_jax.deploy.play policy=runs/x/policy.npz terrain=flat seconds=20
    python -m catwalk_jax.deploy.play policy=runs/x/policy.onnx terrain=flat   # onnxruntime
    python -m catwalk_jax.deploy.play policy=FILE command=0.6,0,0.3 video=false
    python -m catwalk_jax.deploy.play policy=FILE viewer=true        # keyboard velocity commands
    python -m catwalk_jax.deploy.play policy=FILE compare_mjx=true   # C MuJoCo vs MJX, side by side

`--help` lists every key (SPEC below); the scene and the control loop are mujoco_sim.py.
Outputs go to runs/play/<policy name>-<terrain>/ under the current folder unless out= says
otherwise; an existing non-empty folder needs overwrite=true (as evaluate's). Progress goes to
stderr, the one-line result to stdout.

The sim-to-sim check: the policy, trained in MJX, runs in C MuJoCo, whose constraint solver and
heightfield collision are separate implementations. All else is the training env's own
(rollout.make_eval_env: the policy's EnvConfig without noise, randomization or pushes): Go1
model, terrain map, spawn rule, sensing (sensing.sense, heightmap body contact), the 48-d
observation (observation.build_observation on qpos/qvel, as go1/observation.observe; a
privileged-scan policy also reads the 187-point height scan, deploy/height_scan.py), one
policy call per control_dt and the PD law recomputed at every mj_step (0.004 s), with the file's
gains, scale and clip. The C physics is the accurate one by default (physics=accurate: >= 10 Newton
iterations, where training's MJX takes 1, and 0.5 s standing under PD at the default pose
before the policy's first step); physics=training gives go1.xml's settings and the 2 cm drop
start, and is compare_mjx's default so that both simulators start alike. A fall (env._endings'
rule) or leaving the field ends an episode; the robot respawns and the run goes on. Outputs in
`out`: metrics.json (falls, tracking error, gait class shares, every gait.compute_metrics
scalar; foot contact: normal force > 1 N or sphere within foot_contact_tol of the ground),
video.mp4, and compare.json with compare_mjx. A recurrent vision policy keeps its GRU state
from step to step (zeros at each respawn) and reads the policy's own depth camera
(env_config.depth without noise or dropout: resolution, field of view, pitch, range, frame rate
and latency), cast in C MuJoCo with mj_multiRay against the terrain (depth_camera.py); its
metrics.json adds the camera's rays per frame and cast time. Viewer keys:
Up/Down vx, PageUp/PageDown vy, Left/Right yaw rate (+-0.1), Home: stop. Bad input: a one-line
error, exit code 2, before anything is written.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
import time

import mujoco
import numpy as np

from catwalk_jax import cli, cli_parse
from catwalk_jax import terrain as terrain_lib
from catwalk_jax.deploy import depth_camera, sim2sim
from catwalk_jax.deploy import viewer as viewer_lib
from catwalk_jax.deploy.mujoco_sim import (
    DEFAULT_SECONDS,
    PlayConfig,
    PlayError,
    Runner,
    build_scene,
    physics_settings,
    run_loop,
    run_viewer,
    spawn_tile,
)
from catwalk_jax.deploy.policy import NonFiniteActionError, Policy
from catwalk_jax.deploy.policy_format import PolicyFileError, reads_height_scan
from catwalk_jax.evaluate import rollout
from catwalk_jax.go1 import model as go1
from catwalk_jax.go1.env_types import NUM_SCAN

EXIT_USAGE = cli.EXIT_USAGE
EXIT_NON_FINITE = 3
OUT_ROOT = os.path.join("runs", "play")  # under the current folder, never the source tree


# ---------------------------------------------------------------------------------------------
# Command line.

SPEC = cli.Spec(
    "python -m catwalk_jax.deploy.play",
    "Run an exported policy (.npz or .onnx) in C MuJoCo: metrics.json, video.mp4, optionally C "
    "vs MJX.",
    keys=(
        cli.Key("policy", cli.STR, help="an exported policy.npz or policy.onnx (48-observation "
                "Go1 MLP, 235 with the height scan, or recurrent vision policy)",
                required=True, metavar="FILE"),
        cli.Key("terrain", cli.STR, "flat", "terrain preset", choices=tuple(terrain_lib.PRESETS)),
        cli.Key("seconds", cli.FLOAT, None, "simulated time", range=cli.POSITIVE,
                default_text="20 (viewer: open)"),
        cli.Key("out", cli.STR, "", "output folder", default_text="runs/play/NAME-TERRAIN"),
        cli.Key("overwrite", cli.BOOL, False, "allow a non-empty out folder"),
        cli.Key("command", cli.floats(3, "vx,vy,yaw_rate"), (0.5, 0.0, 0.0),
                "velocity command: m/s, m/s, rad/s"),
        cli.Key("level", cli.INT, 0, "spawn tile row (difficulty level)", range=cli.NON_NEGATIVE),
        cli.Key("column", cli.INT, None, "spawn tile column", range=cli.NON_NEGATIVE,
                default_text="middle"),
        cli.Key("yaw", cli.FLOAT, 0.0, "spawn heading, rad"),
        cli.Key("video", cli.BOOL, True, "write video.mp4 (headless runs)"),
        cli.Key("video_every", cli.INT, 2, "render every k-th control step (2: 25 fps)",
                range=cli.AT_LEAST_1),
        cli.Key("viewer", cli.BOOL, False, "the interactive viewer, real time, keyboard commands"),
        cli.Key("compare_mjx", cli.BOOL, False, "also run the policy in MJX: compare.json"),
        cli.Key("seed", cli.INT, 0, "terrain key"),
        cli.Key("physics", cli.STR, None, "accurate: >= 10 solver iterations and a settled "
                "start; training: go1.xml's MJX settings and the drop start",
                choices=("accurate", "training"), default_text="accurate (compare_mjx: training)"),
        cli.Key("solver_iterations", cli.INT, None, "C model's solver iterations",
                range=cli.AT_LEAST_1, default_text="the physics'"),
        cli.Key("settle_s", cli.FLOAT, None, "seconds standing under PD before the policy acts",
                range=cli.NON_NEGATIVE, default_text="the physics' (0.5 or 0)"),
    ),
    groups=(cli.Group("terrain", "any TerrainConfig field, e.g. terrain.num_levels=2",
                      tuple(f.name for f in dataclasses.fields(terrain_lib.TerrainConfig))),),
    examples=("policy=catwalk_jax/policies/blind_flat_shaped.npz",
              "policy=FILE terrain=flat_shaped command=0.6,0,0.3 seconds=10 video=false",
              "policy=FILE viewer=true", "policy=FILE compare_mjx=true out=runs/play/cmp"),
    notes="Viewer keys: Up/Down vx, PageUp/PageDown vy, Left/Right yaw rate (+-0.1), Home stops. "
          "A fall respawns the robot and the run goes on.",
)  # fmt: skip


def parse_args(argv: list[str]) -> PlayConfig:
    """key=value arguments -> PlayConfig; raises cli.UsageError (one line) on bad input."""
    args = cli_parse.parse(SPEC, argv)
    cfg = PlayConfig(**args.values, terrain_overrides=args.groups["terrain"])
    if cfg.compare_mjx and (cfg.yaw or cfg.viewer):
        raise PlayError("compare_mjx=true runs headless and spawns facing +x (yaw=0)")
    if cfg.compare_mjx and cfg.policy.endswith(".onnx"):
        # MJX runs the actor in jnp from the weights; an .onnx file holds them as a graph.
        raise PlayError("compare_mjx=true reads the policy's .npz (MJX runs its weights in jnp); "
                        "play the .onnx without it")  # fmt: skip
    return cfg


def default_out(policy: str, terrain: str) -> str:
    """runs/play/<name>-<terrain>: <name> is the run folder of a `policy.npz`, else the stem
    (+ "-onnx" for an .onnx file)."""
    path = os.path.abspath(policy)
    stem, ext = os.path.splitext(os.path.basename(path))
    name = os.path.basename(os.path.dirname(path)) if stem == "policy" else stem
    kind = "-onnx" if ext == ".onnx" else ""  # an .onnx beside its .npz plays to its own folder
    return os.path.join(OUT_ROOT, f"{name or stem}{kind}-{terrain}")


def check_out(out: str, overwrite: bool) -> None:
    """evaluate's rule: an existing folder that is not empty needs overwrite=true."""
    if os.path.exists(out) and (not os.path.isdir(out) or (os.listdir(out) and not overwrite)):
        raise PlayError(f"out {out!r} exists and is not empty; pick another or pass "
                        f"overwrite=true")  # fmt: skip


def read_policy_file(path: str):
    """A .onnx file through onnxruntime (onnx_policy.py), any other through the numpy runtime;
    the two have one interface (meta, act, clip_action, joint_targets, pd_torques)."""
    if not path.endswith(".onnx"):
        return Policy.load(path)
    try:
        from catwalk_jax.deploy.onnx_policy import load_onnx_policy

        return load_onnx_policy(path)
    except ImportError as err:
        raise PolicyFileError(f"{path}: an ONNX policy needs onnxruntime ({err}); pip install "
                              f"'catwalk_jax[onnx]'") from None  # fmt: skip


def load_policy(path: str) -> Policy:
    """The policy file (.npz or .onnx) plus the checks that it fits this Go1; raises
    PolicyFileError."""
    if not os.path.isfile(path):
        raise PolicyFileError(f"{path}: no such policy file")
    policy = read_policy_file(path)
    if policy.meta.get("recurrent"):
        depth_camera.header_camera(policy.meta, path)  # the camera it reads: in its header
    want = 48 + (NUM_SCAN if reads_height_scan(policy.meta) else 0)
    if tuple(policy.meta["joint_names"]) != go1.JOINT_NAMES or policy.obs_size != want:
        raise PolicyFileError(f"{path}: not a {want}-observation Go1 policy in Unitree joint "
                              f"order (48 proprioception, 235 with the height scan)")
    return policy


COMMAND_AXES = (("vx", "lin_vel_x"), ("vy", "lin_vel_y"), ("yaw_rate", "yaw_rate"))


def check_command(command: tuple, meta: dict) -> None:
    """The command must lie in the ranges the policy was trained on (its header's
    command_ranges): outside them its behaviour was never tried."""
    ranges = meta["command_ranges"]
    allowed = ", ".join(f"{name} in [{ranges[key][0]:g}, {ranges[key][1]:g}]"
                        for name, key in COMMAND_AXES)
    for value, (name, key) in zip(command, COMMAND_AXES):
        lo, hi = ranges[key]
        if not lo <= value <= hi:
            raise PlayError(f"command={','.join(f'{c:g}' for c in command)}: {name}={value:g} "
                            f"is outside the policy's trained range; allowed: {allowed}")


def _say(message: str) -> None:
    viewer_lib.say("play", message)


def _simulate(runner: Runner, cfg: PlayConfig, dt: float) -> dict:
    """The headless run with a progress bar, or the viewer until its window closes."""
    if cfg.viewer:
        _say("viewer open: arrow keys and PageUp/PageDown set the command, Home stops")
        return run_viewer(runner, np.asarray(cfg.command, np.float64),
                          math.inf if cfg.seconds is None else cfg.seconds / dt)  # fmt: skip
    n_steps = round((cfg.seconds or DEFAULT_SECONDS) / dt)
    _say("compiling the sensing function (once, a few seconds) ...")
    bar = viewer_lib.Progress("play", "simulating", n_steps, every=0.25)
    t0 = time.perf_counter()

    def progress(done: int, falls: int) -> None:
        bar.update(done, f"{done * dt:.1f}/{n_steps * dt:g} s simulated in "
                         f"{time.perf_counter() - t0:.1f} s, falls {falls}")

    result = run_loop(runner, np.asarray(cfg.command, np.float64), n_steps, progress=progress)
    bar.close()
    return result


def play(cfg: PlayConfig) -> dict:
    """Runs what `cfg` asks for, writes the outputs; returns the metrics.json content.
    Raises PlayError or PolicyFileError (one line) before anything is written."""
    if cfg.viewer and not viewer_lib.has_display():
        raise PlayError("viewer=true needs a display (DISPLAY/WAYLAND_DISPLAY is unset); "
                        "run headless without viewer=true")
    out = cfg.out or default_out(cfg.policy, cfg.terrain)
    check_out(out, cfg.overwrite)
    policy = load_policy(cfg.policy)
    check_command(cfg.command, policy.meta)
    spawn_tile(cfg)  # bad input fails here, before the first progress line
    _say(f"loaded {cfg.policy}; building the scene: terrain {cfg.terrain}, the Go1 in C "
         f"MuJoCo {mujoco.__version__} ...")
    scene = build_scene(cfg, policy)
    try:
        os.makedirs(out, exist_ok=True)
    except OSError as err:
        raise PlayError(f"cannot create out={out!r}: {err.strerror or err}") from None
    settle_s = physics_settings(cfg, scene.mj_model.opt.iterations)[1]
    runner = Runner(scene, policy, cfg.yaw, settle_s=settle_s)
    dt, mass = scene.env.cfg.control_dt, rollout.robot_mass(scene.env)
    result = _simulate(runner, cfg, dt)
    n = result["control_steps"]
    metrics = {
        "policy": os.path.abspath(cfg.policy), "simulator": f"mujoco {mujoco.__version__} (C)",
        "terrain": cfg.terrain, "terrain_overrides": dict(cfg.terrain_overrides),
        "tile": {"level": scene.level, "column": scene.column, "origin": scene.origin.tolist()},
        "command": list(cfg.command), "control_dt": dt,
        "physics_dt": float(scene.mj_model.opt.timestep),
        "solver_iterations": int(scene.mj_model.opt.iterations), "settle_s": settle_s,
        "control_steps": n,
        "physics_steps": result["physics_steps"], "sim_seconds": round(n * dt, 6),
        "wall_s": round(result["wall_s"], 3),
        "realtime_factor": round(n * dt / result["wall_s"], 2) if result["wall_s"] > 0 else None,
        **sim2sim.summarize(result["steps"], dt, mass, scene.env.cfg.tracking_sigma),
    }  # fmt: skip
    if runner.camera is not None:
        metrics["depth_camera"] = _camera_stats(runner.camera, n)
    if cfg.video and not cfg.viewer:
        metrics["video"] = viewer_lib.write_video(out, scene, cfg.command, cfg.video_every,
                                                  result["qpos"], dt)
    if cfg.compare_mjx:
        _say("compare_mjx: the same policy, tile and command in MJX; its first rollout "
             "compiles (about a minute on CPU) ...")
        sim2sim.compare(scene.env, scene.level, scene.column, cfg, result["steps"], out)
    with open(os.path.join(out, "metrics.json"), "w") as f:
        json.dump(metrics, f, indent=1)
    shares = ", ".join(f"{g} {v:.2f}" for g, v in metrics["gait_shares"].items() if v)
    print(f"{n} control steps ({n * dt:.2f} s) in {result['wall_s']:.2f} s; falls "
          f"{metrics['falls']}; track_err_xy {_round(metrics['track_err_xy'])} m/s; gaits: "
          f"{shares or 'none classified'}; wrote {out}", flush=True)
    return metrics


def _camera_stats(camera, control_steps: int) -> dict:
    """The camera's cost: rays and ms per frame, frames and ms per control step."""
    stats = camera.stats()
    stats["frames_per_control_step"] = round(stats["frames"] / max(control_steps, 1), 4)
    stats["ms_per_control_step"] = round(1e3 * camera.render_s / max(control_steps, 1), 4)
    _say(f"depth camera: {stats['rays_per_frame']} rays per frame, {stats['ms_per_frame']} ms "
         f"per frame, {stats['ms_per_control_step']} ms per control step")
    return stats


def _round(x):
    return None if x is None else float(f"{x:.3g}")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if cli_parse.print_help(SPEC, argv):
        return 0
    try:
        play(parse_args(argv))
    except (cli.UsageError, PolicyFileError) as err:  # PlayError is a UsageError
        return cli_parse.fail(err)
    except NonFiniteActionError as err:  # the policy's fault, not the user's: not exit 2
        print(f"error: {err}", file=sys.stderr)
        return EXIT_NON_FINITE
    return 0


if __name__ == "__main__":
    sys.exit(main())
