"""Vision (issue 9): the ray-marched depth camera against mujoco.mj_ray, its sensor model and env
wiring, the CNN + GRU actor, its resets and estimator, and recurrent PPO. Tiny shapes."""

import dataclasses
import functools

import control_tasks as ct
from terrain_helpers import random_poses
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import optax
import pytest

from catwalk_jax import env as go1_env
from catwalk_jax import networks as nets
from catwalk_jax import ppo
from catwalk_jax import terrain as tr
from catwalk_jax.go1 import build as env_build
from catwalk_jax.go1 import env_types
from catwalk_jax.go1 import model as go1
from catwalk_jax.rl import actor_critic, ppo_config
from catwalk_jax.rl.contract import Observation
from catwalk_jax.vision import depth as dp
from catwalk_jax.vision import networks as nv

# Stairs (both ways) and rough tiles at 0.05 m cells, upper half of the difficulty range.
TERRAIN = tr.TerrainConfig(
    columns=(("stairs_up", 1.0), ("random_rough", 1.0), ("stairs_down", 1.0)), mirrored=False,
    num_cols=None, num_levels=2, tile_size=4.0, cell_size=0.05, border=1.0, platform_size=1.0,
    difficulty_range=(0.5, 1.0),
)  # fmt: skip
CAMERA = dp.DepthConfig(width=16, height=12)
STATS: dict = {}  # the ray-march comparison's numbers, for a report
TINY_NET = nv.VisionNetConfig(
    conv_channels=(4, 8), conv_kernels=(3, 3), conv_strides=(2, 2), encoder_hidden_sizes=(16,),
    gru_size=16, head_hidden_sizes=(16,), estimator_hidden_sizes=(16,),
)  # fmt: skip


@pytest.fixture(scope="module")
def stairs():
    """(TerrainMap, MjModel with only the terrain in geom group 0, MjData, ids)."""
    tm = tr.make_terrain(TERRAIN, jax.random.key(0))
    mj_model, _ = go1.build(tr.hfield_spec(TERRAIN), heights=np.asarray(tm.heights))
    ids = go1.model_ids(mj_model)
    robot = [g for g in range(mj_model.ngeom) if g != ids.terrain_geom]
    mj_model.geom_group[robot] = 3  # mj_ray below sees group 0 only: the robot is excluded
    return tm, mj_model, mujoco.MjData(mj_model), ids


def _camera(mj_model, data, qpos):
    data.qpos[:] = qpos
    mujoco.mj_kinematics(mj_model, data)
    mujoco.mj_camlight(mj_model, data)
    cam = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_CAMERA, "front")
    return data.cam_xpos[cam].copy(), data.cam_xmat[cam].reshape(3, 3).copy()


def test_camera_is_mounted_at_the_go1_front_camera(stairs):
    tm, mj_model, data, _ = stairs
    level = dataclasses.replace(CAMERA, pitch=0.0)
    for q in random_poses(tm, np.random.default_rng(1), 5):
        pos, xmat = _camera(mj_model, data, q)
        origin, rot = dp.camera_pose(jnp.asarray(q))
        np.testing.assert_allclose(origin, pos, atol=1e-5)
        forward, right, up = (np.asarray(rot) @ dp.camera_axes(level).T).T  # rows
        # MuJoCo cameras look along -z with x right and y up.
        np.testing.assert_allclose(forward, -xmat[:, 2], atol=1e-5)
        np.testing.assert_allclose(right, xmat[:, 0], atol=1e-5)
        np.testing.assert_allclose(up, xmat[:, 1], atol=1e-5)


def test_depth_agrees_with_mj_ray_on_stairs_and_rough_tiles(stairs):
    """Every hit the march can resolve (the ray stays below the surface for one march step
    after it) is within 1 cm of mj_ray's; rays mj_ray misses read max_range; at most 3% of
    all rays (sub-step grazes of stair noses and ridges) are off by more than 1 cm."""
    tm, mj_model, data, ids = stairs
    qs = random_poses(tm, np.random.default_rng(0), 40)
    ours = np.asarray(jax.jit(jax.vmap(functools.partial(dp.render, CAMERA, tm)))(qs))
    dirs_trunk, cos = dp.pixel_rays(CAMERA)
    t_min, t_max = CAMERA.min_range / cos, CAMERA.max_range / cos
    group = np.array([1, 0, 0, 0, 0, 0], np.uint8)
    dist, inside = np.zeros(ours.shape), np.zeros(ours.shape, bool)
    origins, dirs = np.zeros(ours.shape + (3,)), np.zeros(ours.shape + (3,))
    spec = tr.hfield_spec(TERRAIN)
    lo = np.array([spec.origin_x, spec.origin_y])
    hi = lo + (np.array([spec.ncol, spec.nrow]) - 1) * spec.cell_size
    for k, q in enumerate(qs):
        pos, _ = _camera(mj_model, data, q)
        rot = data.xmat[ids.trunk_body].reshape(3, 3)
        for i, j in np.ndindex(*CAMERA.shape):
            vec = rot @ dirs_trunk[i, j]
            dist[k, i, j] = mujoco.mj_ray(mj_model, data, pos, vec, group, 1, -1, None)
            end = pos[:2] + vec[:2] * t_max[i, j]
            inside[k, i, j] = np.all((end > lo) & (end < hi))  # mj_ray sees no border beyond
            origins[k, i, j], dirs[k, i, j] = pos, vec
    hit = (dist >= t_min) & (dist <= t_max)
    reference = np.where(dist < 0, CAMERA.max_range, np.clip(dist * cos, 0.3, 3.0))
    error = np.abs(ours - reference)
    # Resolvable hits: below our surface all along one march spacing after mj_ray's hit.
    spacing = (t_max - t_min) / CAMERA.march_steps
    s = np.linspace(1e-3, 1.0, 25)
    pts = origins[..., None, :] + (dist[..., None] + s * spacing[..., None])[..., None] * dirs[
        ..., None, :]  # fmt: skip
    ground = np.asarray(tr.height_at(tm, jnp.asarray(pts[..., :2], jnp.float32)))
    resolvable = inside & hit & np.all(pts[..., 2] <= ground, axis=-1)
    assert resolvable.sum() > 0.9 * (inside & hit).sum() > 0.4 * inside.sum()
    assert error[resolvable].max() < 0.01, error[resolvable].max()
    missed = inside & (dist < 0)
    assert missed.sum() > 50 and np.all(ours[missed] == CAMERA.max_range)
    assert np.mean(error[inside] > 0.01) < 0.03
    STATS.update(rays=int(inside.sum()), resolvable=int(resolvable.sum()),
                 max_error_resolvable=float(error[resolvable].max()),
                 share_over_1cm=float(np.mean(error[inside] > 0.01)),
                 median_error=float(np.median(error[inside])))


def test_depth_on_flat_ground_is_analytic():
    """Level robot on flat ground: z-depth = h cos(a) / sin(pitch of the ray), sky = 3 m."""
    tm = tr.make_terrain(tr.preset("flat", num_cols=1, num_levels=1), jax.random.key(0))
    cfg = dataclasses.replace(CAMERA, pitch=20.0)
    qpos = jnp.asarray([0.3, -0.2, 0.28, 1, 0, 0, 0], jnp.float32)
    image = np.asarray(dp.render(cfg, tm, qpos))
    dirs, cos = dp.pixel_rays(cfg)
    cam_z = 0.28 + dp.CAMERA_POS[2]
    down = -dirs[..., 2]
    expected = np.where(down > 0, cam_z / np.maximum(down, 1e-9) * cos, np.inf)
    expected = np.clip(expected, cfg.min_range, cfg.max_range)
    np.testing.assert_allclose(image, expected, atol=2e-4)
    assert image[0].max() == cfg.max_range and image[-1].max() < 1.0  # sky on top, ground below


def test_noise_and_dropout_are_keyed_and_clipped():
    cfg = dataclasses.replace(CAMERA, noise_std=0.05, dropout_prob=0.2)
    clean = jnp.full(cfg.shape, 1.0).at[0].set(2.99)
    a, b = dp.augment(cfg, jax.random.key(0), clean), dp.augment(cfg, jax.random.key(0), clean)
    np.testing.assert_array_equal(a, b)
    assert float(a.min()) >= cfg.min_range and float(a.max()) <= cfg.max_range
    assert 0.05 < float(jnp.mean(a == cfg.max_range)) < 0.45  # dropped pixels read max_range
    assert not np.array_equal(a, dp.augment(cfg, jax.random.key(1), clean))
    np.testing.assert_array_equal(dp.augment(cfg.evaluation(), jax.random.key(0), clean), clean)


def test_camera_rate_latency_and_episode_start():
    """Frame f(s) captured at steps s = 0, k, 2k, ..., observed L steps late; a new episode
    (step_count 0) fills the delay line with its first frame."""
    tm = tr.make_terrain(tr.preset("flat", num_cols=1, num_levels=1), jax.random.key(0))
    k, lat = 3, 2
    cfg = dataclasses.replace(CAMERA, width=4, height=3, pitch=60.0, update_every=k,
                              latency_steps=lat)  # fmt: skip
    qpos = lambda s: jnp.asarray([0.0, 0.0, 0.2 + 0.01 * s, 1, 0, 0, 0], jnp.float32)
    step = jax.jit(functools.partial(dp.step_camera, cfg, tm))
    frame = lambda s: np.asarray(dp.render(cfg, tm, qpos(s)))
    camera = dp.init_camera(cfg, tm, qpos(0), jax.random.key(0))
    for n in range(1, 11):
        camera = step(camera, qpos(n), jnp.int32(n), jax.random.key(n))
        seen = k * ((n - lat) // k) if n >= lat else 0
        np.testing.assert_allclose(camera.observed, frame(seen), atol=1e-6, err_msg=str(n))
    camera = step(camera, qpos(50), jnp.int32(0), jax.random.key(0))  # a new episode
    assert np.allclose(camera.frames, frame(50)[None], atol=1e-6)


def test_env_with_depth_observes_the_camera_and_blind_is_unchanged():
    tcfg = tr.preset("blind_rough", tile_size=2.0, cell_size=0.1, num_levels=2, num_cols=2,
                     border=1.0, platform_size=1.0)  # fmt: skip
    cam = dp.DepthConfig(width=8, height=6, update_every=2, latency_steps=1, noise_std=0.01)
    cfg = env_types.EnvConfig(bounds_margin=0.5, depth=cam)
    env = env_build.make_env(cfg, tcfg, jax.random.key(0))
    keys = jax.random.split(jax.random.key(1), 2)
    state = jax.jit(jax.vmap(go1_env.reset, in_axes=(None, 0)))(env.params, keys)
    step = jax.jit(jax.vmap(go1_env.step, in_axes=(None, 0, 0)))
    for _ in range(3):
        state = step(env.params, state, jnp.zeros((2, 12)))
    assert state.obs.depth.shape == (2, 6, 8) and state.camera.frames.shape == (2, 2, 6, 8)
    np.testing.assert_array_equal(state.obs.depth, state.camera.frames[:, 0])
    np.testing.assert_array_equal(state.final_obs.depth, state.obs.depth)
    assert float(state.obs.depth.min()) >= 0.3 and float(state.obs.depth.max()) <= 3.0
    assert nets.env_sizes(go1_env.bind(env)[0], 12).depth == (6, 8)
    assert cfg.evaluation().depth.noise_std == 0.0
    blind = env_build.make_env(dataclasses.replace(cfg, depth=None), tcfg, jax.random.key(0),
                             terrain_map=env.terrain)  # fmt: skip
    out = jax.eval_shape(go1_env.step, blind.params, jax.eval_shape(
        go1_env.reset, blind.params, jax.random.key(0)), jnp.zeros(12))  # fmt: skip
    assert out.obs.depth.shape == (0,) and out.camera is None


# ------------------------------------------------------------------------------------------
# Networks
# ------------------------------------------------------------------------------------------

SIZES = nets.EnvSizes(policy=48, critic=235, action=12, depth=(12, 16))


def _obs(key, lead):
    k1, k2, k3 = jax.random.split(key, 3)
    return Observation(policy=jax.random.normal(k1, lead + (48,)),
                       critic=jax.random.normal(k2, lead + (235,)),
                       depth=jax.random.uniform(k3, lead + (12, 16), minval=0.3, maxval=3.0))


def test_encoder_and_actor_shapes():
    latent = nv.DepthEncoder(TINY_NET)
    x = jnp.ones((5, 7, 12, 16))
    z, _ = latent.init_with_output(jax.random.key(0), x)
    assert z.shape == (5, 7, 32)
    ac = actor_critic.make_networks(
        ppo_config.PPOConfig(critic_hidden_sizes=(16,), vision=TINY_NET), SIZES)
    actor = ac.actor
    assert nv.is_recurrent(actor) and not nv.is_recurrent(nets.make_mlp_actor(12))
    params = actor.init(jax.random.key(0), _obs(jax.random.key(1), ()))
    gru_in = params["params"]["gru"]["ir"]["kernel"]
    assert gru_in.shape == (48 + 32, 16)  # the GRU reads o_t and the depth latent: 80
    carry, (mean, std) = actor.apply(params, actor.init_carry((3,)), _obs(jax.random.key(2), (3,)))
    assert carry.shape == (3, 16) and mean.shape == std.shape == (3, 12)
    assert actor.estimate(params, carry).shape == (3, 190)
    assert ac.critic.apply(ac.critic.init(jax.random.key(0), _obs(jax.random.key(1), ())),
                           _obs(jax.random.key(2), (3,))).shape == (3,)  # fmt: skip
    # Blind recurrent variant: no CNN.
    blind = nv.make_vision_actor_critic(dataclasses.replace(SIZES, depth=(0,)), TINY_NET).actor
    obs = _obs(jax.random.key(1), ()).replace(depth=jnp.zeros((0,)))
    assert "encoder" not in blind.init(jax.random.key(0), obs)["params"]


def test_gru_state_resets_exactly_where_episodes_start():
    actor = nv.make_vision_actor(12, TINY_NET)
    params = actor.init(jax.random.key(0), _obs(jax.random.key(1), ()))
    T, B = 7, 3
    obs = _obs(jax.random.key(2), (T, B))
    starts = np.zeros((T, B), bool)
    starts[3, 0] = starts[5, 0] = starts[1, 2] = True
    carry0 = jax.random.normal(jax.random.key(3), (B, 16))  # a mid-episode state at t = 0
    carries, (mean, _) = jax.jit(functools.partial(nv.unroll, actor))(params, carry0, obs,
                                                                        jnp.asarray(starts))
    for b in range(B):
        c = carry0[b : b + 1]
        for t in range(T):
            if starts[t, b]:
                c = actor.init_carry((1,))
            ob = jax.tree.map(lambda x: x[t, b : b + 1], obs)
            c, (m, _) = actor.apply(params, c, ob)
            np.testing.assert_allclose(carries[t, b], c[0], atol=1e-5)
            np.testing.assert_allclose(mean[t, b], m[0], atol=1e-5)
    # Without the resets the outputs after them differ: the check above has teeth.
    no_reset, _ = nv.unroll(actor, params, carry0, obs, jnp.zeros((T, B), bool))
    assert not np.allclose(no_reset[3, 0], carries[3, 0], atol=1e-3)


def test_estimator_loss_falls_on_a_fixed_batch():
    actor = nv.make_vision_actor(12, TINY_NET)
    obs = _obs(jax.random.key(1), (4, 8))
    # Targets the inputs determine: velocity = 0.5 * policy[:3], elevation from the depth.
    critic = jnp.concatenate([0.5 * obs.policy[..., :3], jnp.zeros((4, 8, 45)),
                              jnp.tile(obs.depth.mean((-1, -2))[..., None], 187)], -1)
    obs = obs.replace(critic=critic)
    params = actor.init(jax.random.key(0), jax.tree.map(lambda x: x[0, 0], obs))
    starts = jnp.zeros((4, 8), bool).at[0].set(True)

    def loss_fn(p):
        carries, _ = nv.unroll(actor, p, actor.init_carry((8,)), obs, starts)
        return actor.aux_loss(p, carries, obs)[0]

    opt = optax.adam(3e-3)
    opt_state = opt.init(params)

    @jax.jit
    def sgd(p, s):
        loss, g = jax.value_and_grad(loss_fn)(p)
        updates, s = opt.update(g, s, p)
        return optax.apply_updates(p, updates), s, loss

    losses = []
    for _ in range(40):
        params, opt_state, loss = sgd(params, opt_state)
        losses.append(float(loss))
    assert losses[-1] < 0.3 * losses[0], losses[::10]


# ------------------------------------------------------------------------------------------
# Recurrent PPO on a probe task that shows its answer in the depth image only
# ------------------------------------------------------------------------------------------


def _depth_task(episode_length=3):
    """Reward -(a - x)^2 with x ~ U(-1, 1) visible only as the depth image's value; the
    episode ends after `episode_length` steps, so resets fall inside every rollout."""

    def sample(key):
        return jax.random.uniform(key, (1,), minval=-1.0, maxval=1.0)

    def dynamics(physics, action):
        reward = -jnp.sum(jnp.square(action[:1] - physics))
        return physics, reward, jnp.zeros((), bool), {"x": physics[0]}

    def observe(physics, time):
        image = jnp.full((6, 8), 1.65 + 1.35 * physics[0])
        return Observation(policy=jnp.zeros(4).at[0].set(time / 3.0),
                           critic=jnp.concatenate([physics, jnp.zeros(3)]), depth=image)

    return ct.make_task("depth_probe", sample, dynamics, observe, 2, episode_length)


def test_recurrent_ppo_step_compiles_once_and_replays_the_rollout():
    task = _depth_task()
    net = dataclasses.replace(TINY_NET, estimator_slices=(0, 1))
    config = ppo_config.PPOConfig(num_envs=4, unroll_length=8, num_minibatches=2, num_epochs=2,
                           critic_hidden_sizes=(16,), lr_schedule="fixed", vision=net)
    traces = {"n": 0}
    init, train_step = ppo.make_train_step(task.reset, task.step, config, task.action_size)

    def counted(state):
        traces["n"] += 1
        return train_step(state)

    # A vanishing learning rate: every minibatch sees the rollout's own params, so the
    # re-unrolled policy (from the stored carries, with resets) must reproduce it exactly.
    hyper = ppo_config.PPOHyper(learning_rate=1e-12, estimator_coef=1.0)
    state = init(jax.random.key(0), hyper)
    assert state.policy_carry.shape == (4, 16)
    chunk = ppo.make_train_chunk(counted, 2)
    state, metrics = chunk(state)
    state, metrics = chunk(state)
    assert traces["n"] == 1
    metrics = jax.device_get(metrics)
    assert all(np.all(np.isfinite(v)) for k, v in metrics.items() if not k.startswith("episode"))
    assert np.max(np.abs(metrics["train/kl"])) < 1e-6
    assert np.max(metrics["train/clip_fraction"]) == 0.0
    assert metrics["train/estimator_loss"].shape == (2,) and metrics["episode/count"].min() > 0

    # And it learns with a real learning rate (one short chunk, the reward must improve).
    state = init(jax.random.key(1), ppo_config.PPOHyper(learning_rate=3e-3, estimator_coef=1.0))
    first = ppo.make_train_chunk(train_step, 30)
    state, m0 = first(state)
    state, m1 = first(state)
    assert m1["train/reward_mean"][-5:].mean() > m0["train/reward_mean"][:5].mean()


def test_recurrent_policies_refuse_feed_forward_use():
    # Their export to policy.npz and its numpy/JAX inference: tests/test_vision_export.py.
    config = dataclasses.replace(ppo_config.PPOConfig(), vision=TINY_NET)
    policy_fn = actor_critic.make_policy(config, SIZES)
    with pytest.raises(NotImplementedError):
        policy_fn({}, None, _obs(jax.random.key(0), (1,)), None, True)
    with pytest.raises(ValueError, match="divisible"):
        dataclasses.replace(config, num_envs=6, num_minibatches=4).validate()
