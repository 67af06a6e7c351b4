"""Recurrent vision policies as policy.npz: export, numpy deploy against flax, the JAX
evaluation rollout with its depth outputs, bad files, and export from a run folder.

Tiny shapes (one conv, GRU of 8, an 8x6 camera marching 4 steps); one MJX rollout compile is
shared by the rollout and evaluation tests (same env, policy and shapes).
"""

import dataclasses
import json

import imageio.v2 as imageio
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from policy_files import params_only_state, random_run_dir, resolved_stub, rewrite_policy

from catwalk_jax import env as env_lib
from catwalk_jax.deploy import export, play, policy_file, policy_format
from catwalk_jax.deploy import policy as deploy
from catwalk_jax.evaluate import jax_policy, report, rollout, runner_cli
from catwalk_jax.evaluate import runner as evaluate
from catwalk_jax.go1 import env_types, episode
from catwalk_jax.rl import losses, ppo_config
from catwalk_jax.rl import normalization as norm
from catwalk_jax.rl.contract import Observation
from catwalk_jax.training import run_folder
from catwalk_jax.vision import depth as dp
from catwalk_jax.vision import networks as nv

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
TINY = nv.VisionNetConfig(
    conv_channels=(4,), conv_kernels=(3,), conv_strides=(2,), encoder_hidden_sizes=(8,),
    latent_size=4, gru_size=8, head_hidden_sizes=(8,), estimator_hidden_sizes=(8,),
)  # fmt: skip
# Odd image sizes, an even kernel (asymmetric SAME padding) and a stride larger than 2.
ODD = nv.VisionNetConfig(
    conv_channels=(3, 5), conv_kernels=(4, 3), conv_strides=(3, 1), encoder_hidden_sizes=(6, 5),
    latent_size=3, gru_size=7, head_hidden_sizes=(9,), estimator_hidden_sizes=(),
    estimator_slices=(),
)  # fmt: skip
CAMERA = dp.DepthConfig(width=8, height=6, march_steps=4, refine_steps=1, update_every=2,
                        latency_steps=1)  # fmt: skip
TERRAIN_KW = {"terrain": "flat", "terrain_overrides": (
    ("tile_size", 2.0), ("platform_size", 1.0), ("cell_size", 0.1), ("num_levels", 1),
    ("border", 1.0))}  # fmt: skip
SECONDS, EPISODES = 0.5, 2
TINY_RUN = [
    "experiment=vision_rough", "ppo.num_envs=4", "ppo.num_minibatches=1", "ppo.unroll_length=4",
    "ppo.critic_hidden_sizes=[8]", "ppo.vision.conv_channels=[4]", "ppo.vision.conv_kernels=[3]",
    "ppo.vision.conv_strides=[2]", "ppo.vision.encoder_hidden_sizes=[8]",
    "ppo.vision.latent_size=4", "ppo.vision.gru_size=8", "ppo.vision.head_hidden_sizes=[8]",
    "ppo.vision.estimator_hidden_sizes=[8]", "env.depth.width=8", "env.depth.height=6",
    "env.depth.march_steps=4", "env.depth.refine_steps=1", "terrain.tile_size=2.0",
    "terrain.platform_size=1.0", "terrain.cell_size=0.1", "terrain.border=2.0",
    "terrain.num_levels=1", "terrain.num_cols=2",
]  # fmt: skip


def _perturbed(params, key, scale):
    """Params moved away from the init (whose head gain 0.01 gives near-zero actions)."""
    leaves, tree = jax.tree.flatten(params)
    keys = jax.random.split(key, len(leaves))
    return jax.tree.unflatten(tree, [x + scale * jax.random.normal(k, x.shape)
                                     for x, k in zip(leaves, keys)])  # fmt: skip


def _stats(key, size=48):
    k1, k2 = jax.random.split(key)
    return norm.RunningStats(mean=jax.random.normal(k1, (size,)),
                             var=jax.random.uniform(k2, (size,), minval=0.2, maxval=4.0),
                             count=jnp.asarray(100, jnp.int32))  # fmt: skip


def _export_vision(path, net, camera, activation="elu", perturb=0.3, seed=0):
    """A vision actor exported to `path`: (actor network, its params, stats, header)."""
    use_depth = camera is not None
    actor = nv.make_vision_actor(12, net, use_depth, activation)
    k_init, k_noise, k_stats = jax.random.split(jax.random.key(seed), 3)
    depth = jnp.zeros(camera.shape if use_depth else (0,))
    params = actor.init(k_init, Observation(jnp.zeros(48), jnp.zeros(235), depth))
    params = _perturbed(params, k_noise, perturb) if perturb else params
    stats = _stats(k_stats)
    env_cfg = env_types.EnvConfig(depth=camera)
    ppo_cfg = ppo_config.PPOConfig(activation=activation, vision=net)
    meta = policy_file.export_policy(str(path), params, stats, env_cfg, ppo_cfg,
                                {"experiment": "eyes", "terrain_preset": "flat"})  # fmt: skip
    return actor, params, stats, meta


def _random_inputs(rng, stats, camera, lead):
    obs = np.asarray(stats.mean) + np.sqrt(np.asarray(stats.var)) * rng.normal(size=lead + (48,))
    shape = lead + (camera.shape if camera is not None else (0,))
    depth = rng.uniform(0.2, 3.2, shape)  # a little outside the range: the encoder's affine map
    return obs.astype(np.float32), depth.astype(np.float32)


@pytest.mark.parametrize("net,camera,activation", [
    (TINY, CAMERA, "elu"),
    (ODD, dataclasses.replace(CAMERA, width=10, height=7), "tanh"),
    (TINY, None, "swish"),  # a recurrent policy without camera: no encoder
], ids=["tiny", "odd_padding", "no_camera"])  # fmt: skip
def test_numpy_and_jax_steps_match_the_flax_actor(tmp_path, net, camera, activation):
    path = tmp_path / "policy.npz"
    actor, params, stats, _ = _export_vision(path, net, camera, activation)
    policy = deploy.Policy.load(str(path))
    jax_pol = jax_policy.load_policy(str(path))
    assert isinstance(policy, deploy.VisionPolicy) and jax_pol.recurrent is not None
    rng = np.random.default_rng(1)
    batch = 5
    h_np, h_jax = policy.initial_state((batch,)), jax_pol.initial_carry((batch,))
    h_ref = actor.init_carry((batch,))
    for t in range(4):
        obs, depth = _random_inputs(rng, stats, camera, (batch,))
        obs_n = (obs - np.asarray(stats.mean)) / (np.sqrt(np.asarray(stats.var)) + 1e-2)
        h_ref, (mean_ref, _) = actor.apply(params, h_ref, Observation(
            jnp.asarray(obs_n), jnp.zeros((batch, 235)), jnp.asarray(depth)))  # fmt: skip
        h_np, act_np = policy.step(h_np, obs, depth if camera is not None else None)
        h_jax, act_jax = jax_pol.step(h_jax, Observation(
            jnp.asarray(obs), jnp.zeros((batch, 235)), jnp.asarray(depth)))  # fmt: skip
        assert 0.05 < np.abs(mean_ref).max() < 50, t  # not trivially small
        for name, got in (("numpy", (h_np, act_np)), ("jax", (h_jax, act_jax))):
            np.testing.assert_allclose(got[0], h_ref, atol=1e-5, err_msg=f"{name} carry, t={t}")
            np.testing.assert_allclose(got[1], mean_ref, atol=1e-5, err_msg=f"{name} mean, t={t}")
    # Unbatched numpy call, and the state matters (a fresh state gives another action).
    obs, depth = _random_inputs(rng, stats, camera, ())
    depth = depth if camera is not None else None
    _, one = policy.step(h_np[0], obs, depth)
    _, batched = policy.step(h_np[:1], obs[None], None if depth is None else depth[None])
    np.testing.assert_allclose(one, batched[0], atol=1e-12)
    assert not np.allclose(policy.step(policy.initial_state(), obs, depth)[1], one, atol=1e-4)


def test_a_vision_file_warm_starts_the_actor_and_leaves_the_estimator_fresh(tmp_path):
    from catwalk_jax.training import warm_start

    path = tmp_path / "policy.npz"
    actor, params, stats, _ = _export_vision(path, TINY, CAMERA)
    fresh_actor = actor.init(jax.random.key(9), Observation(jnp.zeros(48), jnp.zeros(235),
                                                            jnp.zeros(CAMERA.shape)))
    fresh = params_only_state(losses.ActorCriticParams(fresh_actor, {}),
                              norm.init_obs_normalizer(48, 235))
    resolved = resolved_stub(ppo_config.PPOConfig(vision=TINY), env_types.EnvConfig(depth=CAMERA))
    merged = warm_start.merge_policy_file(
        fresh, warm_start.read_policy_file(str(path), fresh, resolved))
    flat = jax.tree_util.tree_flatten_with_path
    leaves = zip(flat(merged.params.actor)[0], flat(params)[0], flat(fresh_actor)[0])
    for (name, got), (_, trained), (_, init) in leaves:
        want = init if "estimator" in jax.tree_util.keystr(name) else trained
        np.testing.assert_array_equal(got, want, err_msg=jax.tree_util.keystr(name))
    assert any("estimator" in jax.tree_util.keystr(n) for n, _ in flat(params)[0])
    np.testing.assert_allclose(merged.normalizer.policy.mean, stats.mean)
    with pytest.raises(warm_start.WarmStartError, match="a vision_gru policy; this config "
                                                        "trains the mlp actor"):
        warm_start.read_policy_file(str(path), fresh, resolved_stub(ppo_config.PPOConfig()))


def test_header_records_network_camera_and_no_estimator(tmp_path):
    path = tmp_path / "policy.npz"
    _, params, stats, meta = _export_vision(path, TINY, CAMERA)
    policy = deploy.Policy.load(str(path))
    m = policy.meta
    assert m == json.loads(json.dumps(meta))
    assert (m["network"], m["recurrent"], m["use_depth"], m["depth_shape"]) == (
        "vision_gru", True, True, [6, 8])
    assert (m["gru_size"], m["obs_size"], m["action_size"]) == (8, 48, 12)
    assert m["vision"]["conv_strides"] == [2] and m["vision"]["depth_range"] == [0.3, 3.0]
    assert m["format"] == policy_format.FORMAT and m["version"] == policy_format.FORMAT_VERSION == 1
    assert not any("estimator" in name for name in m["actor_arrays"])
    assert set(m["actor_arrays"]) == set(policy.params) == set(policy_format.vision_param_shapes(m))
    kernel = np.asarray(params["params"]["encoder"]["Conv_0"]["kernel"])
    assert np.array_equal(policy.params["actor/encoder/Conv_0/kernel"], kernel)  # HWIO as flax
    assert np.array_equal(policy.obs_mean, np.asarray(stats.mean, np.float32))
    # The camera round-trips into the EnvConfig the evaluation env is built from.
    cfg = rollout.env_config_from_meta(m)
    assert cfg.depth == CAMERA and cfg == env_types.EnvConfig(depth=CAMERA)
    # Blind files, with "network": "mlp" or from before the field existed, load as the MLP Policy.
    blind = policy_format.shipped_policies()["blind_rough"]
    old = rewrite_policy(blind, str(tmp_path / "old.npz"), meta_change=lambda m: m.pop("network"))
    for path, network in ((blind, "mlp"), (old, None)):
        shipped = deploy.Policy.load(path)
        assert type(shipped) is deploy.Policy and shipped.meta.get("network") == network


def _swap_kernel(arrays):
    arrays["actor/gru/ir/kernel"] = np.zeros((47, 8), np.float32)


@pytest.mark.parametrize("case,change,message", [
    ("no_array", {"drop": ("actor/gru/hn/bias",)}, "arrays missing: actor/gru/hn/bias"),
    ("no_head", {"drop": ("actor/head/Dense_1/kernel",)}, "arrays missing: actor/head/Dense_1"),
    ("shape", {"arrays_change": _swap_kernel}, "actor/gru/ir/kernel has shape (47, 8)"),
    ("no_vision", {"meta_change": lambda m: m.pop("vision")}, "metadata lacks vision"),
    ("no_latent", {"meta_change": lambda m: m["vision"].pop("latent_size")},
     "vision header lacks latent_size"),
    ("network", {"meta_change": lambda m: m.update(network="transformer")},
     "network 'transformer'"),
    ("depth_shape", {"meta_change": lambda m: m.update(depth_shape=[6])}, "depth_shape=[6]"),
    ("camera", {"meta_change": lambda m: m.update(depth_shape=[12, 16])},
     "actor/encoder/MLP_0/Dense_0/kernel has shape"),
])  # fmt: skip
def test_bad_vision_files_raise_one_line_errors(tmp_path, capsys, case, change, message):
    src = str(tmp_path / "good.npz")
    _export_vision(src, TINY, CAMERA, perturb=0.0)
    bad = rewrite_policy(src, str(tmp_path / f"{case}.npz"), **change)
    for load in (deploy.Policy.load, deploy.VisionPolicy.load, jax_policy.load_policy):
        with pytest.raises(policy_format.PolicyFileError) as err:
            load(bad)
        text = str(err.value)
        assert message in text and "\n" not in text and bad in text, (load, text)
    assert runner_cli.main([f"policy={bad}", "episodes=1"]) == runner_cli.EXIT_USAGE
    assert message in capsys.readouterr().err


def test_play_loads_vision_files_and_blind_files_are_not_vision(tmp_path):
    src = str(tmp_path / "eyes.npz")
    _export_vision(src, TINY, CAMERA, perturb=0.0)
    assert isinstance(play.load_policy(src), deploy.VisionPolicy)  # tests/test_depth_camera.py
    with pytest.raises(policy_format.PolicyFileError, match="not a vision_gru one"):
        deploy.VisionPolicy.load(policy_format.shipped_policies()["blind_rough"])


# ------------------------------------------------------------------------------------------
# The JAX evaluation rollout (one compile for both tests).


@pytest.fixture(scope="module")
def eyes(tmp_path_factory):
    """Two vision policy files of one shape: "stand" untrained (near-zero actions: the Go1
    stands), "move" with perturbed weights (actions of order 1, fed by GRU and camera)."""
    root = tmp_path_factory.mktemp("eyes")
    _export_vision(root / "stand.npz", TINY, CAMERA, perturb=0.0)
    _export_vision(root / "move.npz", TINY, CAMERA, perturb=0.2, seed=3)
    return {"stand": str(root / "stand.npz"), "move": str(root / "move.npz")}


def test_rollout_agrees_with_numpy_deploy_and_records_the_camera(eyes):
    """The jitted scan (GRU carry, depth from obs.depth) against a step-by-step replay of the
    same episode with deploy.VisionPolicy choosing every action."""
    policy = jax_policy.load_policy(eyes["move"])
    settings = evaluate.EvalSettings(episodes=EPISODES, seconds=SECONDS, **TERRAIN_KW)
    terrain_cfg = settings.terrain_config()
    env = rollout.make_eval_env(policy.meta, terrain_cfg, jax.random.PRNGKey(0), SECONDS)
    assert env.cfg.depth == CAMERA  # noise and dropout are 0 already
    steps, key = settings.num_steps(), jax.random.PRNGKey(1)
    commands = np.asarray([[1.0, 0, 0], [0.5, 0, 0]], np.float32)
    trace = rollout.run_episodes(env, policy, steps, key, np.zeros(2, int), np.zeros(2, int),
                                 commands)  # fmt: skip
    depth = np.asarray(trace.depth)
    assert depth.shape == (steps, EPISODES, 6, 8)
    assert depth.min() >= CAMERA.min_range and depth.max() <= CAMERA.max_range
    assert np.ptp(depth[0, 0], axis=0).max() > 0.1  # rows differ: it sees the ground recede

    params = rollout.episode_params(env.params, jnp.asarray(commands[0]))
    # env.reset without its mjx.forward (a compile of its own; the step recomputes everything
    # from qpos and qvel): the same key split, spawn and camera.
    episode_key = jax.random.split(jax.random.split(key, EPISODES)[0], 3)[2]
    state = env_lib._with_depth(params, episode.new_episode(params, episode_key, 0, 0,
                                                            forward=False))  # fmt: skip
    step = jax.jit(env_lib.step)
    numpy_policy = deploy.VisionPolicy.load(eyes["move"])
    h = numpy_policy.initial_state()
    end = int(rollout.episode_ends(trace)[2][0])
    for t in range(end):  # measured: qpos within 2e-6 over all 25 steps
        # A ray that grazes the ground turns a micrometre of body height into 1e-5 m of range
        # (seen at step 23 on one CPU), hence the tolerance of qpos below.
        np.testing.assert_allclose(state.obs.depth, depth[t, 0], atol=1e-4, err_msg=str(t))
        h, action = numpy_policy.step(h, np.asarray(state.obs.policy), np.asarray(state.obs.depth))
        assert np.abs(action).max() > 0.1, t  # the policy acts: a wrong carry would show
        state = step(params, state, jnp.asarray(action, jnp.float32))
        np.testing.assert_allclose(state.data.qpos, trace.qpos[t, 0], atol=1e-4, err_msg=str(t))
    assert end >= 10, f"the episode ended after {end} steps"
    blind_env = rollout.make_eval_env({}, terrain_cfg, jax.random.PRNGKey(0), SECONDS)
    with pytest.raises(ValueError, match="depth image"):
        rollout.run_episodes(blind_env, policy, steps, key, np.zeros(1, int), np.zeros(1, int),
                             np.zeros((1, 3)))  # fmt: skip


@pytest.mark.filterwarnings("ignore:os.fork:RuntimeWarning")  # the video writer forks ffmpeg
def test_evaluate_writes_the_depth_strip_and_the_video_inset(eyes, tmp_path):
    out = tmp_path / "eval"
    results = evaluate.evaluate({"eyes": eyes["stand"]}, out, episodes=EPISODES, seconds=SECONDS,
                                warmup_s=0.0, video=True, video_seconds=SECONDS, **TERRAIN_KW)
    strip = out / "eyes_depth.png"
    assert strip.read_bytes()[:8] == PNG_MAGIC and strip in results.files
    image = imageio.imread(strip)
    assert image.shape[1] > 3 * image.shape[0]  # a row of frames
    assert "(eyes_depth.png)" in (out / "report.md").read_text()
    entry = results.metrics["policies"]["eyes"]
    assert entry["network"] == "vision_gru" and entry["scalars"]["success_rate"] == 1.0
    if "video_error" in results.metrics:
        pytest.skip(f"no offscreen OpenGL: {results.metrics['video_error']}")
    still = imageio.imread(out / entry["video"]["still"])
    width, height = report.VIDEO_SIZE
    assert still.shape[0] == height and still.shape[1] > width + 100  # the depth inset


# ------------------------------------------------------------------------------------------
# From a run folder: config.yaml + an orbax checkpoint, as a GPU run comes back.


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A tiny vision_rough run folder whose checkpoint holds random (non-init) values."""
    root = tmp_path_factory.mktemp("run")
    trainer, state = random_run_dir(root, TINY_RUN, step=7)
    return root, trainer, state


def test_export_cli_from_a_run_folder(run_dir, tmp_path, capsys):
    root, trainer, state = run_dir
    assert export.main([f"run={root}"]) == 0, capsys.readouterr().err
    path = root / "policy.npz"
    policy = deploy.VisionPolicy.load(str(path))
    m = policy.meta
    assert (m["checkpoint_step"], m["iterations"], m["experiment"]) == (7, 7, "vision_rough")
    assert rollout.env_config_from_meta(m) == trainer.resolved.env
    actor = state.params.actor["params"]
    assert np.array_equal(policy.params["actor/gru/hn/kernel"], actor["gru"]["hn"]["kernel"])
    head_bias = actor["head"]["Dense_1"]["bias"]
    assert np.array_equal(policy.params["actor/head/Dense_1/bias"], head_bias)
    assert np.array_equal(policy.obs_mean, state.normalizer.policy.mean)
    before = path.read_bytes()
    bad = [
        ([f"run={root}"], "exists; pass overwrite=true"),
        ([f"run={tmp_path / 'nope'}"], "is not a folder"),
        ([f"run={tmp_path}"], "no config.yaml"),
        ([], "run= is required"),
        ([f"run={root}", "seed=1", f"out={tmp_path / 's.npz'}"], "seeds 0..0"),
        ([f"run={root}", "speed=3"], "unknown key 'speed'"),
        ([f"run={root}", "step=x"], "step='x': expected an integer"),
        ([f"run={root}", "overwrite=maybe"], "expected true or false"),
        # The old grammar is refused, naming its key=value spelling.
        ([str(root)], f"did you mean run={root}?"),
        ([f"run={root}", "--overwrite"], "write overwrite=true"),
        ([f"run={root}", f"--out={tmp_path / 's.npz'}"], "write out="),
    ]  # fmt: skip
    for argv, message in bad:
        assert export.main(argv) == export.EXIT_USAGE, argv
        err = capsys.readouterr().err.strip()
        assert message in err and "\n" not in err, (argv, err)
    assert path.read_bytes() == before and not (tmp_path / "s.npz").exists()
    other = tmp_path / "copy.npz"
    assert export.main([f"run={root}", f"out={other}", "overwrite=true"]) == 0
    assert deploy.VisionPolicy.load(str(other)).meta["actor_arrays"] == m["actor_arrays"]


def test_train_final_export_writes_the_vision_policy(run_dir, tmp_path):
    _, trainer, state = run_dir
    run_folder.write_policy_files(trainer, state, str(tmp_path))  # train()'s, after the last chunk
    policy = deploy.Policy.load(str(tmp_path / "policy.npz"))
    assert isinstance(policy, deploy.VisionPolicy) and policy.meta["iterations"] == 7
    # A recurrent actor whose params do not fit its config is refused, and nothing written.
    wrong = dataclasses.replace(trainer.resolved.ppo, vision=dataclasses.replace(TINY, gru_size=9))
    with pytest.raises(export.RecurrentExportError, match="do not fit"):
        policy_file.export_policy(str(tmp_path / "wrong.npz"), state.params.actor,
                             state.normalizer.policy, trainer.resolved.env, wrong)
    assert not (tmp_path / "wrong.npz").exists()


def test_vision_learner_round_trip_keeps_the_recurrent_actor(run_dir, tmp_path):
    from catwalk_jax.training import warm_start

    _, _, state = run_dir
    warm_start.save(str(tmp_path), 7, state, {"experiment": "vision_rough"})
    fresh = jax.tree.map(np.zeros_like, state)
    merged = warm_start.merge(fresh, warm_start.restore(str(tmp_path), fresh))
    for a, b in zip(jax.tree.leaves(merged.params), jax.tree.leaves(state.params)):
        np.testing.assert_array_equal(a, b)  # CNN, GRU and estimator weights all come back
    for a in jax.tree.leaves((merged.env_state, merged.policy_carry)):
        assert not np.any(a)  # the new run's envs and GRU state
