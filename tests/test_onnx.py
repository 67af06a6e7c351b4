"""policy.onnx: onnxruntime against the numpy runtime for every policy kind (random and
recorded observations, a carried GRU state), the header as metadata, tampered files refused,
export and conversion command lines, play in C MuJoCo, and the generated docs/deploy.md."""

import json
import os
import sys

import mujoco
import numpy as np
import onnx
import pytest
from policy_files import export_random, random_run_dir
from test_vision_export import CAMERA, ODD, TINY, _export_vision

import catwalk_jax.deploy
from catwalk_jax.deploy import (
    export,
    mujoco_sim,
    onnx_export,
    onnx_policy,
    play,
    policy_file,
    policy_format,
)
from catwalk_jax.deploy import policy as deploy
from catwalk_jax.rl import ppo_config
from catwalk_jax.training import run_folder

SHIPPED = policy_format.shipped_policies(recurrent=True)
TOLERANCE = 1e-5  # float32 graph vs the float64 numpy runtime, on actions and GRU states
SMALL_FLAT = (("tile_size", 2.0), ("platform_size", 1.0), ("cell_size", 0.1),
              ("num_levels", 1), ("num_cols", 1), ("border", 2.0))  # fmt: skip


def _convert(npz_path: str, tmp_path, name: str = "policy.onnx"):
    out = str(tmp_path / name)
    onnx_export.convert(npz_path, out)
    return deploy.Policy.load(npz_path), onnx_policy.load_onnx_policy(out), out


def _graph_actions(onnx_pol, feeds: dict) -> dict[str, np.ndarray]:
    names = [o.name for o in onnx_pol.session.get_outputs()]
    return dict(zip(names, onnx_pol.session.run(names, feeds)))


def _random_obs(policy, rng, n: int) -> np.ndarray:
    """[n, 48] around the normalizer's statistics (the training distribution)."""
    obs = policy.obs_mean + policy.obs_std * rng.normal(size=(n, policy.obs_size))
    return obs.astype(np.float32)


@pytest.fixture(scope="module")
def recorded_obs():
    """[T, 48] observations of blind_rough walking 2 s at 0.5 m/s in C MuJoCo (numpy runtime,
    play's observation and PD loop): the inputs a deployed policy really sees."""
    policy = deploy.Policy.load(SHIPPED["blind_rough"])
    cfg = mujoco_sim.PlayConfig(policy=SHIPPED["blind_rough"], terrain_overrides=SMALL_FLAT,
                                seconds=2)
    runner = mujoco_sim.Runner(mujoco_sim.build_scene(cfg, policy), policy)
    d, command, rows = runner.data, np.array([0.5, 0.0, 0.0]), []
    for _ in range(100):
        obs = mujoco_sim.observation(policy.meta, d.qpos, d.qvel, command, runner.last_action)
        action = policy.clip_action(policy.act(obs))
        target = policy.joint_targets(action)
        for _ in range(runner.static.n_substeps):
            d.ctrl[:] = policy.pd_torques(target, d.qpos[7:19], d.qvel[6:18])
            mujoco.mj_step(runner.model, d)
        runner.last_action, rows = action, rows + [obs]
    assert abs(d.qpos[0] - runner.scene.origin[0]) > 0.3  # it walked: varied inputs
    return np.asarray(rows, np.float32)


# ---------------------------------------------------------------------------------------------
# onnxruntime against the numpy runtime.


def test_mlp_matches_numpy_on_random_and_recorded_observations(tmp_path, recorded_obs):
    npz, onx, _ = _convert(SHIPPED["blind_rough"], tmp_path)
    rng = np.random.default_rng(0)
    for obs in (_random_obs(npz, rng, 256), recorded_obs):
        want = npz.act(obs.astype(np.float64))
        got = _graph_actions(onx, {"obs": obs})
        assert np.abs(onx.act(obs) - want).max() <= TOLERANCE
        assert np.abs(got["action_mean"] - want).max() <= TOLERANCE
        assert np.abs(got["action"] - npz.clip_action(want)).max() <= TOLERANCE
    # Far outside training (every entry at +-obs_clip: actions in the hundreds) the float32
    # graph keeps about 6 digits of the largest action.
    clip = np.full((2, npz.obs_size), npz.meta["obs_clip"], np.float32) * [[1], [-1]]
    want = npz.act(clip.astype(np.float64))
    assert np.abs(want).max() > 100
    assert np.abs(onx.act(clip) - want).max() <= 1e-6 * np.abs(want).max()
    assert onx.act(recorded_obs[3]).shape == (12,)  # unbatched, as Policy.act
    assert np.abs(onx.act(recorded_obs[3]) - npz.act(recorded_obs[3])).max() <= TOLERANCE


def test_action_output_clips_as_the_numpy_runtime(tmp_path):
    """A huge mean becomes the clip bound, as Policy.clip_action; a NaN stays NaN (the numpy
    runtime refuses to act on it)."""
    npz, onx, _ = _convert(SHIPPED["blind_rough"], tmp_path)
    obs = np.tile(npz.obs_mean, (3, 1)).astype(np.float32)
    obs[1] += 1e4 * npz.obs_std.astype(np.float32)  # far outside training: |mean| > 10
    obs[2, 0] = np.nan
    got = _graph_actions(onx, {"obs": obs})
    want = npz.clip_action(npz.act(obs[:2].astype(np.float64)))
    assert np.isnan(got["action_mean"][2]).all() and np.isnan(got["action"][2]).all()
    assert np.abs(got["action"][1]).max() == npz.meta["action_clip"]
    assert np.abs(got["action"][:2] - want).max() <= TOLERANCE
    with pytest.raises(deploy.NonFiniteActionError):
        onx.clip_action(got["action_mean"][2])


@pytest.mark.parametrize("activation", ["tanh", "relu", "swish"])
def test_every_activation_converts(tmp_path, activation):
    cfg = ppo_config.PPOConfig(activation=activation, actor_hidden_sizes=(32, 16))
    path, *_ = export_random(tmp_path, cfg)
    npz, onx, _ = _convert(path, tmp_path)
    obs = _random_obs(npz, np.random.default_rng(1), 64)
    assert np.abs(onx.act(obs) - npz.act(obs.astype(np.float64))).max() <= TOLERANCE


def _run_recurrent(policy, obs_seq: np.ndarray, depth_seq) -> tuple[np.ndarray, np.ndarray]:
    """Actions and states [T, B, ...] of `policy.step` with its own carried state."""
    state, actions, states = policy.initial_state(obs_seq.shape[1:2]), [], []
    for t, obs in enumerate(obs_seq):
        state, action = policy.step(state, obs, None if depth_seq is None else depth_seq[t])
        actions, states = actions + [action], states + [state]
    return np.asarray(actions), np.asarray(states)


def _depth_images(shape, steps: int, rng) -> np.ndarray:
    """[T, 2, H, W] ground-plane-like z-depth (far rows up, near rows down) with noise, clipped
    to the shipped camera's range, and a second column of uniform noise."""
    h, w = shape
    plane = np.linspace(3.0, 0.4, h)[:, None] * np.ones((1, w))
    ground = plane + 0.05 * rng.normal(size=(steps, h, w))
    noise = rng.uniform(0.2, 3.2, size=(steps, h, w))
    return np.clip(np.stack([ground, noise], axis=1), 0.3, 3.0).astype(np.float32)


def test_vision_matches_numpy_over_50_steps_of_carried_state(tmp_path, recorded_obs):
    npz, onx, _ = _convert(SHIPPED["vision_rough"], tmp_path)
    assert type(onx) is onnx_policy.OnnxVisionPolicy
    rng = np.random.default_rng(2)
    steps = 50
    obs = np.stack([recorded_obs[:steps], _random_obs(npz, rng, steps)], axis=1)
    depth = _depth_images(npz.depth_shape, steps, rng)
    want_a, want_h = _run_recurrent(npz, obs.astype(np.float64), depth.astype(np.float64))
    got_a, got_h = _run_recurrent(onx, obs, depth)
    assert np.abs(want_h[-1]).max() > 0.1  # the state moved
    assert np.abs(got_a - want_a).max() <= TOLERANCE
    assert np.abs(got_h - want_h).max() <= TOLERANCE
    out = _graph_actions(onx, {"obs": obs[0], "depth": depth[0],
                               "h_in": np.zeros((2, npz.gru_size), np.float32)})  # fmt: skip
    assert np.abs(out["action"] - npz.clip_action(want_a[0])).max() <= TOLERANCE
    assert np.abs(out["h_out"] - want_h[0]).max() <= TOLERANCE


@pytest.mark.parametrize("net,camera", [(ODD, CAMERA), (TINY, None)],
                         ids=["odd_padding", "no_camera"])  # fmt: skip
def test_vision_layouts_convert(tmp_path, net, camera):
    """Asymmetric SAME padding (even kernel, stride 3, odd image) and a camera-less GRU."""
    import dataclasses

    camera = camera and dataclasses.replace(camera, width=10, height=7)
    _export_vision(tmp_path / "v.npz", net, camera, activation="tanh")
    npz, onx, _ = _convert(str(tmp_path / "v.npz"), tmp_path)
    rng = np.random.default_rng(3)
    obs = np.stack([_random_obs(npz, rng, 8)] * 2)[:, :4]  # [T=2, B=4, 48]
    depth = None if camera is None else rng.uniform(0.2, 3.2, (2, 4, *npz.depth_shape))
    want_a, want_h = _run_recurrent(npz, obs.astype(np.float64), depth)
    got_a, got_h = _run_recurrent(onx, obs, None if depth is None else depth.astype(np.float32))
    assert np.abs(got_a - want_a).max() <= TOLERANCE
    assert np.abs(got_h - want_h).max() <= TOLERANCE


# ---------------------------------------------------------------------------------------------
# The header as metadata; tampered files.


@pytest.mark.parametrize("name", ["blind_rough", "vision_rough"])
def test_metadata_round_trips_the_header(tmp_path, name):
    npz, onx, out = _convert(SHIPPED[name], tmp_path)
    assert onx.meta == npz.meta
    model = onnx.load(out)
    props = {p.key for p in model.metadata_props}
    assert props == set(npz.meta) | {onnx_policy.ONNX_INTERFACE_KEY}
    assert [(o.domain, o.version) for o in model.opset_import] == [("", onnx_export.OPSET)]
    assert model.ir_version == onnx_export.IR_VERSION
    assert onx.meta["kp"] == 30.0 and onx.meta["joint_names"][0] == "FR_hip_joint"


def _tampered(out: str, tmp_path, change) -> str:
    model = onnx.load(out)
    change(model)
    path = str(tmp_path / "tampered.onnx")
    onnx.save(model, path)
    return path


def _drop_prop(key):
    def change(model):
        kept = [p for p in model.metadata_props if p.key != key]
        del model.metadata_props[:]
        model.metadata_props.extend(kept)
    return change


def _set_prop(key, value):
    def change(model):
        next(p for p in model.metadata_props if p.key == key).value = value
    return change


def _fixed_batch(model):
    model.graph.input[0].type.tensor_type.shape.dim[0].dim_value = 1  # [1, 48], not [N, 48]


def _narrower_obs(model):
    """Header and recorded interface agree on 47 observations; the graph takes 48."""
    header = {p.key: json.loads(p.value) for p in model.metadata_props}
    _set_prop("obs_size", "47")(model)
    io = onnx_policy.interface({**header, "obs_size": 47})
    _set_prop(onnx_policy.ONNX_INTERFACE_KEY, json.dumps(io))(model)


def _renamed_output(model):
    model.graph.output[1].name = "act"
    clip = next(n for n in model.graph.node if n.op_type == "Clip")
    clip.output[0] = "act"


@pytest.mark.parametrize("change,message", [
    (_drop_prop("kp"), "metadata lacks kp"),
    (_drop_prop(onnx_policy.ONNX_INTERFACE_KEY), "no catwalk_jax policy metadata"),
    (_set_prop("version", "2"), "policy format version 2"),
    (_set_prop("action_scale", "{oops"), "'action_scale' is not JSON"),
    (_set_prop("obs_size", "47"), "metadata interface"),
    (_narrower_obs, "graph has inputs/outputs"),
    (_fixed_batch, "graph has inputs/outputs"),
    (_renamed_output, "graph has inputs/outputs"),
], ids=["no_kp", "no_interface", "version", "bad_json", "size_vs_header", "size_vs_graph",
        "fixed_batch", "renamed_output"])  # fmt: skip
def test_tampered_files_are_refused_in_one_line(tmp_path, change, message):
    _, _, out = _convert(SHIPPED["blind_rough"], tmp_path)
    path = _tampered(out, tmp_path, change)
    with pytest.raises(policy_format.PolicyFileError, match=message) as err:
        onnx_policy.load_onnx_policy(path)
    assert "\n" not in str(err.value)


def test_files_that_are_not_onnx_policies_are_refused(tmp_path):
    garbage = tmp_path / "garbage.onnx"
    garbage.write_bytes(b"not a model")
    with pytest.raises(policy_format.PolicyFileError, match="not a loadable ONNX model") as err:
        onnx_policy.load_onnx_policy(str(garbage))
    assert "\n" not in str(err.value)
    with pytest.raises(policy_format.PolicyFileError, match="no such policy file"):
        onnx_policy.load_onnx_policy(str(tmp_path / "missing.onnx"))
    with pytest.raises(ValueError, match="observation has 47 entries"):
        _convert(SHIPPED["blind_rough"], tmp_path)[1].act(np.zeros(47))


# ---------------------------------------------------------------------------------------------
# Command lines: conversion, export from a run folder, training's export, play.


def test_onnx_export_cli_converts_and_refuses_bad_input(tmp_path, capsys):
    out = tmp_path / "b.onnx"
    assert onnx_export.main([f"policy={SHIPPED['blind_rough']}", f"out={out}"]) == 0
    assert "wrote" in capsys.readouterr().out
    npz = deploy.Policy.load(SHIPPED["blind_rough"])
    obs = _random_obs(npz, np.random.default_rng(4), 8)
    assert np.abs(onnx_policy.load_onnx_policy(str(out)).act(obs) - npz.act(obs)).max() < 1e-5
    text = tmp_path / "notes.npz"
    text.write_text("not an archive")
    before = sorted(os.listdir(tmp_path))
    bad = [
        ([f"policy={SHIPPED['blind_rough']}", f"out={out}"], "exists; pass overwrite=true"),
        ([f"policy={tmp_path / 'nope.npz'}"], "no such file"),
        ([f"policy={text}", f"out={tmp_path / 'n.onnx'}"], "cannot read policy file"),
        ([f"policy={SHIPPED['blind_rough']}", f"out={tmp_path / 'x.npz'}"], "must end in .onnx"),
        ([f"policy={SHIPPED['blind_rough']}", f"out={tmp_path / 'no' / 'x.onnx'}"],
         "folder does not exist"),
        ([f"policy={SHIPPED['blind_rough']}", "overwrite=maybe"], "expected true or false"),
        ([f"policy={SHIPPED['blind_rough']}", "speed=3"], "unknown key 'speed'"),
        ([], "policy= is required"),
    ]  # fmt: skip
    for argv, message in bad:
        assert onnx_export.main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert err.startswith("error: ") and message in err and "\n" not in err, (argv, err)
    assert sorted(os.listdir(tmp_path)) == before  # nothing written, no temporary left
    assert onnx_export.main([f"policy={SHIPPED['vision_rough']}", f"out={out}",
                             "overwrite=true"]) == 0  # fmt: skip
    assert onnx_policy.load_onnx_policy(str(out)).meta["network"] == "vision_gru"


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A smoke run folder (MLP actor) whose checkpoint holds random values."""
    root = tmp_path_factory.mktemp("run")
    trainer, state = random_run_dir(root, ["experiment=smoke"], step=3, seed=5)
    return root, trainer, state


def _same_actions(npz_path, onnx_path) -> float:
    """The largest action difference relative to the largest action: the run's random weights
    (N(0, 1)) give actions in the thousands."""
    npz = deploy.Policy.load(str(npz_path))
    obs = _random_obs(npz, np.random.default_rng(6), 16)
    want = npz.act(obs)
    got = onnx_policy.load_onnx_policy(str(onnx_path)).act(obs)
    return np.abs(got - want).max() / max(1.0, np.abs(want).max())


def test_export_cli_and_training_write_npz_and_onnx(run_dir, tmp_path, capsys):
    root, trainer, state = run_dir
    assert export.main([f"run={root}"]) == 0, capsys.readouterr().err
    assert f"wrote {root / 'policy.onnx'}" in capsys.readouterr().out
    assert _same_actions(root / "policy.npz", root / "policy.onnx") <= 1e-6
    os.remove(root / "policy.npz")  # an .onnx in the way is refused too, nothing written
    assert export.main([f"run={root}"]) == 2
    assert "policy.onnx' exists" in capsys.readouterr().err
    assert not (root / "policy.npz").exists()
    run_folder.write_policy_files(trainer, state, str(tmp_path))  # what train() calls at its end
    assert _same_actions(tmp_path / "policy.npz", tmp_path / "policy.onnx") <= 1e-6


def test_without_onnx_the_npz_is_written_with_a_note(run_dir, tmp_path, monkeypatch, capsys):
    _, trainer, state = run_dir
    monkeypatch.setitem(sys.modules, "onnx", None)  # import onnx now raises ImportError
    monkeypatch.delitem(sys.modules, "catwalk_jax.deploy.onnx_export")
    monkeypatch.delattr(catwalk_jax.deploy, "onnx_export")
    npz = tmp_path / "copy" / "blind_rough.npz"
    npz.parent.mkdir()
    npz.write_bytes(open(SHIPPED["blind_rough"], "rb").read())
    path, why_not = policy_file.write_onnx_beside(str(npz))
    assert path is None and "onnx is not importable" in why_not
    assert os.listdir(npz.parent) == ["blind_rough.npz"]
    (npz.parent / "blind_rough.npz").unlink()
    npz.parent.rmdir()
    run_folder._note_once.cache_clear()
    run_folder.write_policy_files(trainer, state, str(tmp_path))
    run_folder.write_policy_files(trainer, state, str(tmp_path))
    notes = [line for line in capsys.readouterr().out.splitlines() if "policy.onnx" in line]
    assert len(notes) == 1 and notes[0].startswith("note: no policy.onnx")
    assert os.listdir(tmp_path) == ["policy.npz"]


def test_play_runs_an_onnx_file_in_c_mujoco(tmp_path, capsys):
    onnx_file = tmp_path / "blind_rough.onnx"
    onnx_export.convert(SHIPPED["blind_rough"], str(onnx_file))
    out = tmp_path / "play"
    terrain = [f"terrain.{k}={v}" for k, v in SMALL_FLAT]
    assert play.main([f"policy={onnx_file}", "seconds=1", "video=false", f"out={out}",
                      *terrain]) == 0  # fmt: skip
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["control_steps"] == 50 and metrics["falls"] == 0
    assert play.default_out(str(onnx_file), "flat").endswith("blind_rough-onnx-flat")
    assert play.main([f"policy={onnx_file}", "compare_mjx=true", f"out={tmp_path / 'c'}"]) == 2
    assert "compare_mjx=true reads the policy's .npz" in capsys.readouterr().err


def test_committed_deploy_md_is_what_the_generator_writes(tmp_path):
    import deploy_contract

    policy = deploy.Policy.load(SHIPPED["blind_rough"])
    text = deploy_contract.render(policy.meta, policy, deploy_contract.DEFAULT_POLICY)
    committed = open(os.path.join(deploy_contract.ROOT, "docs", "deploy.md")).read()
    assert committed == text, "run: python benchmarks/deploy_contract.py"
    for fact in ("| 8 | gravity.z |", "Kp = 30 N m/rad", "every 0.004 s (5 times",
                 "| 2 | FR_calf_joint | -1.5 | 35.55 |", "`obs` | [N, 48]"):
        assert fact in text, fact
