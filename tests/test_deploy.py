"""Export and deploy: numpy inference vs the JAX actor, the file format and its errors, the
observation builder vs the MJX env, and the C MuJoCo play loop.

Recurrent vision actors (CNN + GRU): their export, numpy deploy and evaluation are in
tests/test_vision_export.py; their C MuJoCo depth camera and play runs are in
tests/test_depth_camera.py.
"""

import io
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from policy_files import ACT, CRITIC, OBS, actor_and_stats, export_random, rewrite_policy

from catwalk_jax import env as env_lib
from catwalk_jax import networks as nets
from catwalk_jax import terrain as terrain_lib
from catwalk_jax.deploy import mujoco_sim, play, policy_format, sim2sim, viewer
from catwalk_jax.deploy import policy as deploy
from catwalk_jax.deploy import policy_file as policy_writer
from catwalk_jax.evaluate import gait_events, rollout
from catwalk_jax.go1 import build as env_build
from catwalk_jax.go1 import env_types
from catwalk_jax.go1 import model as go1
from catwalk_jax.rl import actor_critic, ppo_config
from catwalk_jax.rl import normalization as norm
from catwalk_jax.rl.contract import Observation

SMALL_FLAT = ["terrain.tile_size=2.0", "terrain.platform_size=1.0", "terrain.cell_size=0.1",
              "terrain.border=2.0", "terrain.num_levels=1", "terrain.num_cols=1"]  # fmt: skip


@pytest.mark.parametrize(
    "activation,std_mode,normalize",
    [("elu", "log", True), ("tanh", "log", True), ("relu", "state_dependent", True),
     ("swish", "log", False)],
)  # fmt: skip
def test_numpy_inference_matches_jax_actor(tmp_path, activation, std_mode, normalize):
    ppo_cfg = ppo_config.PPOConfig(actor_hidden_sizes=(64, 32), activation=activation,
                            std_mode=std_mode, normalize_policy_obs=normalize)  # fmt: skip
    path, _, params, stats = export_random(tmp_path, ppo_cfg)
    policy = deploy.Policy.load(path)
    policy_fn = actor_critic.make_policy(ppo_cfg, nets.EnvSizes(OBS, CRITIC, ACT))
    normalizer = norm.ObsNormalizer(policy=stats, critic=norm.init_stats(CRITIC))
    # Observations a few sigma around the mean (as the normalizer expects them to be); the
    # zero-variance feature then stays within ~1e-3 of its mean.
    rng = np.random.default_rng(1)
    sigma = np.sqrt(np.asarray(stats.var)) + 1e-3
    obs = np.asarray(stats.mean) + 2.0 * sigma * rng.standard_normal((256, OBS))
    obs = obs.astype(np.float32)
    batch = Observation(jnp.asarray(obs), jnp.zeros((256, CRITIC)), jnp.zeros((256, 0)))
    want = np.asarray(policy_fn(params, normalizer, batch, None, deterministic=True))
    got = policy.act(obs)
    assert got.shape == want.shape == (256, ACT)
    assert 0.5 < np.abs(want).max() < 50  # not trivially small, not float32-rounding large
    err = np.abs(got - want).max()
    print(f"max |numpy - jax| ({activation}, {std_mode}, normalize={normalize}): {err:.2e}")
    assert err < 1e-5
    assert np.allclose(policy.act(obs[3]), got[3], atol=1e-12)  # unbatched call


def test_recurrent_policy_export_refuses_params_that_do_not_fit(tmp_path):
    """The CNN+GRU vision actor exports (tests/test_vision_export.py), but only params of the
    network its config describes: otherwise export must say so, not write."""
    import dataclasses

    from catwalk_jax.deploy import policy_file
    from catwalk_jax.training import config as config_lib

    resolved = config_lib.resolve(config_lib.compose(["experiment=vision_rough"]))
    assert resolved.ppo.vision is not None
    path = tmp_path / "policy.npz"
    with pytest.raises(policy_file.RecurrentExportError, match="do not fit ppo.vision"):
        policy_file.export_policy(str(path), {"params": {}}, norm.init_stats(OBS), resolved.env,
                             resolved.ppo)  # fmt: skip
    assert not path.exists()
    blind = dataclasses.replace(resolved.ppo, vision=None)
    assert blind.vision is None  # the same config without vision is the exportable MLP actor


def test_metadata_roundtrips_every_field(tmp_path):
    env_cfg = env_types.EnvConfig(action_scale=0.3, kp=25.0, kd=0.6)
    ppo_cfg = ppo_config.PPOConfig(actor_hidden_sizes=(16, 8))
    extra = {"experiment": "unit", "iterations": 7, "terrain_preset": "flat"}
    path, meta, params, stats = export_random(tmp_path, ppo_cfg, env_cfg, extra=extra)
    policy = deploy.Policy.load(path)
    assert policy.meta == json.loads(json.dumps(meta))  # every field, JSON-exact
    assert set(policy_format.REQUIRED_META) <= set(policy.meta)
    m = policy.meta
    assert (m["format"], m["version"]) == (policy_format.FORMAT, policy_format.FORMAT_VERSION)
    assert m["joint_names"] == list(go1.JOINT_NAMES)
    assert np.allclose(m["default_pose"], go1.DEFAULT_POSE)
    assert np.allclose(m["torque_limits"], go1.TORQUE_LIMITS)
    assert (m["action_scale"], m["kp"], m["kd"]) == (0.3, 25.0, 0.6)
    assert (m["action_clip"], m["control_dt"], m["obs_clip"]) == (10.0, 0.02, 100.0)
    assert m["command_ranges"]["lin_vel_x"] == list(env_cfg.commands.lin_vel_x)
    assert [e["size"] for e in m["obs_layout"]] == [3, 3, 3, 3, 12, 12, 12]
    assert (m["obs_size"], m["action_size"], m["hidden_sizes"]) == (48, 12, [16, 8])
    assert (m["num_layers"], m["activation"], m["recurrent"]) == (3, "elu", False)
    assert m["env_config"]["kp"] == 25.0 and m["env_config"]["commands"]["resample_s"] == 10.0
    assert {k: m[k] for k in extra} == extra
    # Arrays: float32 in the file, exactly the trained values.
    assert np.array_equal(policy.obs_mean, np.asarray(stats.mean, np.float32))
    assert np.array_equal(policy.obs_std, np.sqrt(np.maximum(np.asarray(stats.var), 0)))
    kernel = np.asarray(params["params"]["MLP_0"]["Dense_0"]["kernel"])
    assert np.array_equal(policy.weights[0], kernel)
    # play and rollout.py rebuild the training EnvConfig from the header.
    assert rollout.env_config_from_meta(policy.meta) == env_cfg


@pytest.mark.parametrize(
    "case,message",
    [("version", "version 2"), ("format", "format 'other.policy'"), ("no_kp", "lacks kp"),
     ("no_layer", "arrays missing: layer1_w"), ("no_meta", "no 'meta' header"),
     ("bad_shape", "12 actions for 6 joints"), ("not_zip", "cannot read"), ("npy", "not an .npz"),
     ("missing", "cannot read")],
)  # fmt: skip
def test_bad_files_raise_policy_file_error(tmp_path, case, message):
    src, *_ = export_random(tmp_path, ppo_config.PPOConfig(actor_hidden_sizes=(8,)))
    dst = str(tmp_path / "bad.npz")
    if case == "version":
        rewrite_policy(src, dst, lambda m: m.update(version=2))
    elif case == "format":
        rewrite_policy(src, dst, lambda m: m.update(format="other.policy"))
    elif case == "no_kp":
        rewrite_policy(src, dst, lambda m: m.pop("kp"))
    elif case == "no_layer":
        rewrite_policy(src, dst, drop=("layer1_w",))
    elif case == "no_meta":
        rewrite_policy(src, dst, drop=("meta",))
    elif case == "bad_shape":
        rewrite_policy(src, dst, lambda m: m.update(joint_names=m["joint_names"][:6]))
    elif case == "not_zip":
        with open(dst, "w") as f:
            f.write("not a policy\n")
    elif case == "npy":
        with open(dst, "wb") as f:
            np.save(f, np.zeros(3))
    else:
        dst = str(tmp_path / "nowhere.npz")
    with pytest.raises(policy_format.PolicyFileError) as err:
        deploy.Policy.load(dst)
    text = str(err.value)
    assert message in text and "\n" not in text and dst in text


@pytest.fixture(scope="module")
def policy_file(tmp_path_factory):
    """A freshly initialized actor: actions ~0.01, so the Go1 holds its default pose."""
    path, *_ = export_random(tmp_path_factory.mktemp("policy"),
                             ppo_config.PPOConfig(actor_hidden_sizes=(32,)), perturb=0.0)
    return path


def test_play_bad_input_exits_2(policy_file, tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    wrong = rewrite_policy(policy_file, str(tmp_path / "v9.npz"), lambda m: m.update(version=9))
    cases = [
        ([f"policy={tmp_path / 'nope.npz'}"], "no such policy file"),
        ([f"policy={wrong}"], "policy format version 9"),
        ([f"policy={policy_file}", "terrain=moon"], "terrain='moon': not one of flat,"),
        ([f"policy={policy_file}", "command=1,2"], "expected 3 numbers vx,vy,yaw_rate"),
        ([f"policy={policy_file}", "speed=3"], "unknown key 'speed'"),
        ([f"policy={policy_file}", "seconds=0"], "seconds='0': must be > 0"),
        ([f"policy={policy_file}", "video_every=0"], "must be >= 1"),
        ([f"policy={policy_file}", "terrain.tile_sise=2"], "did you mean 'tile_size'?"),
        ([f"policy={policy_file}", "--video=false"], "write video=false"),
        (["terrain=flat"], "policy= is required"),
        ([f"policy={policy_file}", "level=4"], "tile level=4 column=2 is outside the map"),
        ([f"policy={policy_file}", "viewer=true", f"out={tmp_path}"], "needs a display"),
    ]
    for argv, message in cases:
        assert play.main(argv) == play.EXIT_USAGE, argv
        err = capsys.readouterr().err.strip()
        assert err.startswith("error: ") and message in err and "\n" not in err, (argv, err)


def test_play_writes_under_the_current_folder_and_refuses_a_rerun(policy_file, tmp_path,
                                                                 capsys, monkeypatch):
    """Default out: runs/play/<name>-<terrain> under the cwd (not next to the policy file); a
    second run into the same non-empty folder is one line, exit 2, with nothing touched."""
    monkeypatch.chdir(tmp_path)
    argv = [f"policy={policy_file}", "seconds=0.2", "video=false"] + SMALL_FLAT
    assert play.main(argv) == 0
    name = os.path.basename(os.path.dirname(policy_file))  # policy.npz: its folder's name
    metrics = tmp_path / "runs" / "play" / f"{name}-flat" / "metrics.json"
    assert metrics.is_file()
    assert not os.path.exists(os.path.join(os.path.dirname(policy_file), "play_flat"))
    log = capsys.readouterr().err  # progress: loading, the scene, compiling, simulating
    for words in ("[play] loaded", "building the scene", "[play] compiling", "[play] simulating"):
        assert words in log, (words, log)
    before = metrics.stat().st_mtime_ns
    assert play.main(argv) == play.EXIT_USAGE
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: out ") and "overwrite=true" in err and "\n" not in err
    assert metrics.stat().st_mtime_ns == before
    assert play.main(argv + ["overwrite=true"]) == 0 and metrics.stat().st_mtime_ns > before
    assert play.default_out("runs/x/policy.npz", "flat_shaped") == "runs/play/x-flat_shaped"


def test_play_help_lists_every_key(capsys):
    assert play.main(["--help"]) == 0
    text = capsys.readouterr().out
    for name in ("policy", "terrain", "seconds", "out", "overwrite", "command", "compare_mjx",
                 "terrain.FIELD"):
        assert f"\n  {name} " in text, name


def test_observation_builder_matches_mjx_env():
    tcfg = terrain_lib.preset("flat", tile_size=2.0, platform_size=1.0, cell_size=0.1,
                              border=1.0, num_levels=1, num_cols=1)  # fmt: skip
    env = env_build.make_env(env_types.EnvConfig(), tcfg, jax.random.key(0))
    # Noise off; a random yaw (spawn_yaw pi) and a random initial base velocity.
    params = env_build.evaluation_params(env.params).replace(init_base_vel=jnp.float32(0.5))
    reset, step = jax.jit(env_lib.reset), jax.jit(env_lib.step)
    state = reset(params, jax.random.key(3))
    action = jax.random.uniform(jax.random.key(4), (12,), minval=-1.0, maxval=1.0)
    meta = {"default_pose": go1.DEFAULT_POSE.tolist(), "obs_clip": 100.0}
    for s in (state, step(params, state, action)):
        qpos, qvel = np.asarray(s.data.qpos), np.asarray(s.data.qvel)
        got = mujoco_sim.observation(meta, qpos, qvel, np.asarray(s.command),
                                     np.asarray(s.last_action))
        want = np.asarray(s.obs.policy)
        assert np.abs(got - want).max() < 1e-5, np.abs(got - want).max()
        assert np.abs(want[:3]).max() > 0.05 and np.abs(want[3:6]).max() > 0.05  # moving base
    assert np.abs(want[36:]).max() > 0.1  # previous action after the step


def test_play_runs_20s_in_c_mujoco(policy_file, tmp_path):
    out = tmp_path / "play"
    code = play.main([f"policy={policy_file}", "terrain=flat", "seconds=20", f"out={out}",
                      "video=false", "command=0.5,0,0"] + SMALL_FLAT)  # fmt: skip
    assert code == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["control_steps"] == 1000 and metrics["physics_steps"] == 5000
    assert metrics["sim_seconds"] == pytest.approx(20.0)
    assert metrics["simulator"].startswith("mujoco") and metrics["physics_dt"] == 0.004
    # A fresh actor's actions are ~0.01: the Go1 holds its default pose (a trained or random
    # policy may fall; falls respawn it and the loop still runs 1000 steps).
    assert metrics["falls"] == 0 and metrics["scalars"]["steps"] == 1000
    assert set(metrics["gait_shares"]) == set(gait_events.GAITS)
    assert metrics["falls"] is not None and metrics["track_err_xy"] is not None
    print(f"20 s C MuJoCo play: {metrics['wall_s']} s wall ({metrics['realtime_factor']}x), "
          f"falls {metrics['falls']}")


def test_play_video_short(policy_file, tmp_path):
    out = tmp_path / "video"
    assert play.main([f"policy={policy_file}", "seconds=0.2", f"out={out}"] + SMALL_FLAT) == 0
    assert (out / "video.mp4").stat().st_size > 1000
    assert "video" in json.loads((out / "metrics.json").read_text())


def test_play_compare_mjx_writes_both_summaries(policy_file, tmp_path):
    """C MuJoCo and MJX hold the default pose side by side: no falls, millimetre-level gap."""
    out = tmp_path / "compare"
    assert play.main([f"policy={policy_file}", "seconds=0.4", "video=false", "compare_mjx=true",
                      f"out={out}"] + SMALL_FLAT) == 0  # fmt: skip
    result = json.loads((out / "compare.json").read_text())
    assert result["mujoco_c"]["falls"] == 0 and result["mjx"]["falls"] == 0
    gap = result["trajectory_gap"]
    assert gap["common_steps"] == 20  # 0.4 s at 50 Hz, no episode end
    assert 0.0 <= gap["gap_max_m"] < 0.01  # 0.14 mm measured on CPU


def test_gait_record_splits_episodes():
    sig = {k: np.zeros(s) for k, s in [("foot_contact", 4), ("foot_force", 4),
           ("foot_pos", (4, 3)), ("foot_vel", (4, 3)), ("foot_clearance", 4), ("base_pos", 3),
           ("rpy", 3), ("base_height", ()), ("base_lin_vel_yaw", 3), ("base_ang_vel", 3),
           ("joint_torque", 12), ("joint_vel", 12)]}  # fmt: skip
    flags = [(False, False)] * 3 + [(True, False)] + [(False, False)] * 5 + [(False, True)] + [
        (False, False)] * 2  # fmt: skip
    steps = [(dict(sig, base_height=np.float64(i)), np.zeros(3), f, o)
             for i, (f, o) in enumerate(flags)]  # fmt: skip
    rec = sim2sim.gait_record(steps, 0.02, 12.0, 0.25)
    assert rec.shape == (6, 3)  # episodes of 4 (fall), 6 (out of bounds) and 2 steps
    assert rec.alive.sum(0).tolist() == [3, 5, 2] and rec.fell.sum(0).tolist() == [1, 0, 0]
    assert rec.base_height[:, 1].tolist() == [4, 5, 6, 7, 8, 9]


def test_trajectory_gap_stops_at_the_first_episode_end():
    def step(x, fell=False):
        return ({"base_pos": np.array([x, 0.0, 0.3])}, np.zeros(3), fell, False)

    c_steps = [step(0.01 * t) for t in range(80)]
    mjx_steps = [step(0.012 * t, fell=t == 60) for t in range(80)]  # MJX falls at step 60
    gap = sim2sim.trajectory_gap(c_steps, mjx_steps, dt=0.02)
    assert gap["common_steps"] == 61  # up to and including the fall, nothing after it
    np.testing.assert_allclose(gap["gap_1s_m"], 0.002 * 49)  # step 50 of the 1 s at 0.02 s
    np.testing.assert_allclose([gap["gap_end_m"], gap["gap_max_m"]], [0.002 * 60] * 2)


def test_compare_table_has_every_key_and_marks_missing_values():
    c = {"scalars": {"falls": 0, "track_err_xy": 0.0367}, "gait_shares": {"trot": 0.9}}
    m = {"scalars": {"falls": 1}, "gait_shares": {"trot": 0.8}}
    rows = sim2sim.compare_table(c, m).splitlines()
    assert len(rows) == 1 + len(sim2sim.COMPARE_KEYS) + 1
    assert rows[1].split() == ["falls", "0", "1"]
    assert next(r for r in rows if r.startswith("track_err_xy")).split() == [
        "track_err_xy", "0.0367", "n/a"]
    assert rows[-1].split() == ["gait_share_trot", "0.9", "0.8"]


def test_progress_prints_a_line_per_share_off_a_terminal():
    stream = io.StringIO()
    bar = viewer.Progress("x", "work", 10, every=0.5, stream=stream)
    for done in range(1, 11):
        bar.update(done, "ok")
    bar.close()
    assert stream.getvalue().splitlines() == ["[x] work 1/10 ok", "[x] work 5/10 ok",
                                              "[x] work 10/10 ok"]  # fmt: skip


def test_viewer_keys_change_the_command():
    command = np.array([0.5, 0.0, 0.0])
    assert viewer.apply_key(command, 265) and np.allclose(command, [0.6, 0, 0])  # Up
    assert viewer.apply_key(command, 263) and np.allclose(command, [0.6, 0, 0.1])  # Left
    assert viewer.apply_key(command, 267) and np.allclose(command, [0.6, -0.1, 0.1])  # PageDown
    for _ in range(20):
        viewer.apply_key(command, 265)
    assert command[0] == viewer.COMMAND_LIMITS[0, 1]  # clipped
    assert not viewer.apply_key(command, ord("A")) and command[0] == viewer.COMMAND_LIMITS[0, 1]
    assert viewer.apply_key(command, viewer.GLFW_HOME) and not command.any()


def test_export_from_train_state_picks_the_seed(tmp_path):
    from types import SimpleNamespace as NS


    ppo_cfg = ppo_config.PPOConfig(actor_hidden_sizes=(16,))
    (p0, s0), (p1, s1) = (actor_and_stats(ppo_cfg, seed=k) for k in (0, 1))
    stack = lambda a, b: jax.tree.map(lambda x, y: jnp.stack([x, y]), a, b)  # noqa: E731
    state = NS(params=NS(actor=stack(p0, p1)), normalizer=NS(policy=stack(s0, s1)),
               iteration=jnp.array([5, 5]))  # fmt: skip
    train = NS(num_seeds=2, experiment="unit", terrain=NS(preset="flat"))
    trainer = NS(resolved=NS(train=train, env=env_types.EnvConfig(), ppo=ppo_cfg))
    policy_writer.export_from_train_state(trainer, state, str(tmp_path / "s1.npz"), seed_index=1)
    policy = deploy.Policy.load(str(tmp_path / "s1.npz"))
    assert np.array_equal(policy.obs_mean, np.asarray(s1.mean))
    assert np.array_equal(policy.weights[0], np.asarray(p1["params"]["MLP_0"]["Dense_0"]["kernel"]))
    assert (policy.meta["experiment"], policy.meta["iterations"]) == ("unit", 5)
    with pytest.raises(ValueError, match="seed_index"):
        policy_writer.export_from_train_state(trainer, state, str(tmp_path / "s2.npz"), seed_index=2)


def test_deploy_imports_numpy_only():
    import subprocess
    import sys

    code = ("import sys, catwalk_jax.deploy; bad = [m for m in sys.modules if m.split('.')[0] in "
            "('jax', 'flax', 'mujoco', 'optax')]; print(bad); sys.exit(bool(bad))")  # fmt: skip
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
