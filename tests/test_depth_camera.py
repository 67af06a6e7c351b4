"""The C MuJoCo depth camera (deploy/depth_camera.py) against depth.py's JAX camera, its
sensor timing, and vision policies in play and the robustness sweep."""

import dataclasses
import functools
import json

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from policy_files import rewrite_policy
from terrain_helpers import random_poses

from catwalk_jax import terrain as tr
from catwalk_jax.deploy import depth_camera as dc
from catwalk_jax.deploy import mujoco_sim, play, policy_file, policy_format, terrain_rays
from catwalk_jax.deploy import policy as deploy
from catwalk_jax.go1 import env_types
from catwalk_jax.go1 import model as go1
from catwalk_jax.rl import ppo_config
from catwalk_jax.rl import normalization as norm
from catwalk_jax.rl.contract import Observation
from catwalk_jax.vision import depth as dp
from catwalk_jax.vision import networks as nv

CAMERA = dp.DepthConfig()  # the shipped policy's 32 x 24 camera
# Stairs both ways and rough tiles at 0.05 m; a 4 m border keeps every ray over the map.
STAIRS = tr.TerrainConfig(
    columns=(("stairs_up", 1.0), ("random_rough", 1.0), ("stairs_down", 1.0)), mirrored=False,
    num_cols=None, num_levels=2, tile_size=4.0, cell_size=0.05, border=4.0, platform_size=1.0,
    difficulty_range=(0.5, 1.0),
)  # fmt: skip
SMALL_TERRAIN = (("tile_size", 2.0), ("platform_size", 1.0), ("cell_size", 0.1),
                 ("border", 2.0), ("num_levels", 1), ("num_cols", 1))  # fmt: skip
SMALL_FLAT = [f"terrain.{k}={v}" for k, v in SMALL_TERRAIN]
VISION_ROUGH = "catwalk_jax/policies/vision_rough.npz"
TINY_NET = nv.VisionNetConfig(
    conv_channels=(4,), conv_kernels=(3,), conv_strides=(2,), encoder_hidden_sizes=(8,),
    latent_size=4, gru_size=8, head_hidden_sizes=(8,), estimator_hidden_sizes=(8,),
)  # fmt: skip
TINY_CAMERA = dp.DepthConfig(width=8, height=6, update_every=2, latency_steps=1)


def _scene(cfg: tr.TerrainConfig):
    """(TerrainMap, MjModel with its heights, terrain geom id)."""
    tm = tr.make_terrain(cfg, jax.random.key(0))
    mj_model, _ = go1.build(tr.hfield_spec(cfg), heights=np.asarray(tm.heights))
    return tm, mj_model, go1.model_ids(mj_model).terrain_geom


def test_c_camera_on_flat_ground_is_analytic_and_matches_jax():
    tm, mj_model, terrain_geom = _scene(tr.preset("flat", num_cols=1, num_levels=1))
    camera = dc.DepthCamera(CAMERA, mj_model, terrain_geom)
    qpos = np.asarray([0.3, -0.2, 0.28, 1, 0, 0, 0], np.float32)
    image = camera.render(qpos)
    dirs, cos = dp.pixel_rays(CAMERA)
    down = -dirs[..., 2]
    expected = np.where(down > 0, (0.28 + dp.CAMERA_POS[2]) / np.maximum(down, 1e-9) * cos, 9.0)
    expected = np.clip(expected, CAMERA.min_range, CAMERA.max_range)
    assert image.shape == CAMERA.shape and image.dtype == np.float32
    np.testing.assert_allclose(image, expected, atol=1e-4)
    np.testing.assert_allclose(image, np.asarray(dp.render(CAMERA, tm, jnp.asarray(qpos))),
                               atol=5e-4)  # fmt: skip
    assert image[0].min() == CAMERA.max_range and image[-1].max() < 1.0  # sky on top


def test_c_camera_agrees_with_jax_on_stairs_and_rough_tiles():
    """The z-depth of both cameras on 12 tilted poses: median error under 1 mm, at most 3 % of
    the rays (sub-step grazes of stair noses and ridges in the JAX march) off by over 1 cm."""
    tm, mj_model, terrain_geom = _scene(STAIRS)
    camera = dc.DepthCamera(CAMERA, mj_model, terrain_geom)
    qs = random_poses(tm, np.random.default_rng(0), 12)
    ours = np.stack([camera.render(q) for q in qs])
    theirs = np.asarray(jax.jit(jax.vmap(functools.partial(dp.render, CAMERA, tm)))(qs))
    error = np.abs(ours - theirs)
    hits = ours < CAMERA.max_range
    assert 0.4 < hits.mean() < 0.99 and ours.std() > 0.2  # ground and sky, not a blank view
    assert np.median(error) < 1e-3, np.median(error)
    assert np.mean(error > 0.01) < 0.03, np.mean(error > 0.01)
    assert np.all((ours >= CAMERA.min_range) & (ours <= CAMERA.max_range))


def test_rays_see_the_terrain_through_the_robot():
    """A ray straight down through the standing Go1's trunk: MuJoCo's own mj_ray stops on the
    trunk, the camera's rays reach the ground (the robot is not rendered, as in training)."""
    _, mj_model, terrain_geom = _scene(tr.preset("flat", num_cols=1, num_levels=1))
    data = mujoco.MjData(mj_model)
    mujoco.mj_kinematics(mj_model, data)  # qpos0: the trunk 0.34 m over the origin
    origin, down = np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, -1.0])
    geomid = np.zeros(1, np.int32)
    robot = mujoco.mj_ray(mj_model, data, origin, down, None, 1, -1, geomid, None)
    assert geomid[0] != terrain_geom and 0.5 < robot < 0.7
    ground = float(tr.height_at(tr.make_terrain(tr.preset("flat", num_cols=1, num_levels=1),
                                                jax.random.key(0)), jnp.zeros(2)))  # fmt: skip
    rays = terrain_rays.TerrainRays(mj_model, terrain_geom, reach=3.0)
    np.testing.assert_allclose(rays.cast(origin, down[None]), [1.0 - ground], atol=1e-6)


def test_chunked_window_casts_as_the_whole_heightfield():
    """The window of 1 m chunks gives mj_ray's distances on the scene's one heightfield (the
    robot moved out of the cast geom group), over stairs and rough tiles; moving more than
    `margin` rebuilds the window, moving less keeps it."""
    tm, mj_model, terrain_geom = _scene(STAIRS)
    grid = terrain_rays.HeightGrid.from_model(mj_model, terrain_geom)
    np.testing.assert_allclose(grid.heights, np.asarray(tm.heights), atol=1e-5)
    mj_model.geom_group[:] = 3
    mj_model.geom_group[terrain_geom] = 0
    data = mujoco.MjData(mj_model)
    mujoco.mj_kinematics(mj_model, data)
    group = np.array([1, 0, 0, 0, 0, 0], np.uint8)
    camera = dc.DepthCamera(CAMERA, mj_model, terrain_geom)
    rays = camera.rays
    for q in random_poses(tm, np.random.default_rng(1), 4):
        origin, dirs = dc.world_rays(camera.dirs_trunk, q)
        got = rays.cast(origin, dirs)
        want = np.array([mujoco.mj_ray(mj_model, data, origin, d, group, 1, -1, None, None)
                         for d in dirs])  # fmt: skip
        near = (want >= 0) & (want <= rays.reach)
        assert near.mean() > 0.5
        np.testing.assert_allclose(got[near], want[near], atol=1e-9)
        assert np.all(got[want < 0] < 0)
        assert rays.model.ngeom < 200  # chunks of the window only, no robot
    built = rays.rebuilds
    rays.cast(rays.center.tolist() + [1.0], dirs[:1])
    rays.cast((rays.center + 0.5 * rays.margin).tolist() + [1.0], dirs[:1])
    assert rays.rebuilds == built
    rays.cast((rays.center + 1.5 * rays.margin).tolist() + [1.0], dirs[:1])
    assert rays.rebuilds == built + 1


def test_z_depth_clips_and_misses_read_max_range():
    cfg = dataclasses.replace(CAMERA, min_range=0.3, max_range=3.0)
    dist = np.array([[-1.0, 0.1, 1.0, 5.0]])
    cos = np.array([[1.0, 1.0, 0.5, 1.0]])
    np.testing.assert_allclose(dc.z_depth(cfg, dist, cos), [[3.0, 0.3, 0.5, 3.0]])


def test_shift_register_delays_by_latency_and_holds_between_updates():
    """Frames stamped with their capture step: step n observes the frame captured at the last
    update step <= n - latency_steps (the first frame before), as depth.py's camera does."""
    _, mj_model, terrain_geom = _scene(tr.preset("flat", num_cols=1, num_levels=1))
    cfg = dataclasses.replace(TINY_CAMERA, update_every=3, latency_steps=2)
    camera = dc.DepthCamera(cfg, mj_model, terrain_geom)
    captured = []

    def stamped(_qpos):
        captured.append(camera.step_count)
        return np.full(cfg.shape, float(camera.step_count), np.float32)

    camera.render = stamped
    qpos = np.zeros(19)
    camera.reset(qpos)
    seen, jax_seen = [camera.observed[0, 0]], [0.0]
    jax_camera = dp.CameraState(frames=jnp.zeros((cfg.latency_steps + 1,) + cfg.shape))
    for n in range(1, 14):
        camera.step(qpos)
        seen.append(float(camera.observed[0, 0]))
        latest = jnp.full(cfg.shape, float(n)) if dp.is_due(cfg, n) else jax_camera.frames[-1]
        jax_camera = dp.advance_camera(jax_camera, latest, jnp.asarray(n))
        jax_seen.append(float(jax_camera.observed[0, 0]))
    assert seen == [3.0 * (max(n - 2, 0) // 3) for n in range(14)] == jax_seen
    assert captured == [0, 3, 6, 9, 12]
    assert camera.frames.shape == (3,) + cfg.shape
    camera.reset(qpos)  # a new episode: its first frame everywhere, the count from 0
    assert camera.step_count == 0 and np.all(camera.frames == 0.0) and captured[-1] == 0


# ---------------------------------------------------------------------------------------------
# Vision policies in play and the sweep.


def _export_tiny_vision(path, perturb=0.0):
    """A vision actor with a TINY_CAMERA exported to `path` (unperturbed: actions ~0.01, so
    the Go1 stands)."""
    actor = nv.make_vision_actor(12, TINY_NET, True)
    k_init, k_noise = jax.random.split(jax.random.key(0))
    params = actor.init(k_init, Observation(jnp.zeros(48), jnp.zeros(235),
                                            jnp.zeros(TINY_CAMERA.shape)))  # fmt: skip
    leaves, tree = jax.tree.flatten(params)
    keys = jax.random.split(k_noise, len(leaves))
    params = jax.tree.unflatten(tree, [x + perturb * jax.random.normal(k, x.shape)
                                       for x, k in zip(leaves, keys)])  # fmt: skip
    stats = norm.RunningStats(mean=jnp.zeros(48), var=jnp.ones(48), count=jnp.asarray(100))
    policy_file.export_policy(str(path), params, stats, env_types.EnvConfig(depth=TINY_CAMERA),
                              ppo_config.PPOConfig(vision=TINY_NET), {"experiment": "eyes"})
    return str(path)


def test_play_runs_a_vision_policy_and_writes_its_metrics(tmp_path, capsys):
    src = _export_tiny_vision(tmp_path / "eyes.npz")
    out = tmp_path / "play"
    argv = [f"policy={src}", "seconds=1", "video=false", f"out={out}"] + SMALL_FLAT
    assert play.main(argv) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["control_steps"] == 50 and metrics["falls"] == 0
    cam = metrics["depth_camera"]
    # Frames: the first spawn, the warm-up step's respawn, then every 2nd of the 50 steps.
    assert cam["rays_per_frame"] == 48 and cam["frames"] == 27 and cam["ms_per_frame"] > 0
    assert "depth camera: 48 rays per frame" in capsys.readouterr().err


def test_runner_carries_the_gru_state_and_feeds_the_camera(tmp_path):
    src = _export_tiny_vision(tmp_path / "eyes.npz")
    policy = play.load_policy(src)
    cfg = mujoco_sim.PlayConfig(policy=src, seconds=1.0, terrain_overrides=SMALL_TERRAIN)
    runner = mujoco_sim.Runner(mujoco_sim.build_scene(cfg, policy), policy)
    assert np.all(runner.state == 0.0) and runner.camera.observed.shape == TINY_CAMERA.shape
    reads, observed = [], []
    step = policy.step
    policy.step = lambda state, obs, depth: (reads.append((state.copy(), depth.copy()))
                                             or step(state, obs, depth))  # fmt: skip
    for _ in range(4):
        observed.append(runner.camera.observed.copy())
        runner.control_step(np.array([0.5, 0.0, 0.0]))
    assert np.all(reads[0][0] == 0.0) and np.abs(reads[3][0]).max() > 1e-3  # carried on
    for (_, depth), frame in zip(reads, observed):
        np.testing.assert_array_equal(depth, frame)
    assert reads[0][1][-1].max() < 1.0  # the bottom row sees the floor close ahead
    assert runner.camera.step_count == 4 and runner.camera.frames_rendered == 3  # 0, 2, 4
    runner.reset()
    assert np.all(runner.state == 0.0) and runner.camera.step_count == 0


def test_a_vision_header_without_its_camera_is_a_one_line_error(tmp_path):
    src = _export_tiny_vision(tmp_path / "eyes.npz")
    assert isinstance(play.load_policy(src), deploy.VisionPolicy)
    assert dc.header_camera(deploy.Policy.load(src).meta) == TINY_CAMERA.evaluation()
    cases = [(lambda m: m["env_config"].pop("depth"), "no env_config.depth"),
             (lambda m: m["env_config"]["depth"].update(width=9), "the actor reads depth_shape"),
             (lambda m: m["env_config"]["depth"].update(fov_y=200.0), "depth: fov_y must lie")]
    for i, (change, message) in enumerate(cases):
        bad = rewrite_policy(src, tmp_path / f"bad{i}.npz", meta_change=change)
        with pytest.raises(policy_format.PolicyFileError, match=message) as err:
            play.load_policy(bad)
        assert "\n" not in str(err.value) and bad in str(err.value)


def test_play_walks_the_shipped_vision_policy(tmp_path):
    out = tmp_path / "vision"
    argv = [f"policy={VISION_ROUGH}", "seconds=2", "video=false", f"out={out}"] + SMALL_FLAT
    assert play.main(argv) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["falls"] == 0 and metrics["depth_camera"]["rays_per_frame"] == 768
    assert 0.25 < metrics["scalars"]["speed_mean"] < 0.75, metrics["scalars"]["speed_mean"]
