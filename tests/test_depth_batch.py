"""The batched depth camera (depth.capture_due, env.step_batch): the frames of the per-env path
while marching only the envs whose frame is due, and PPO running the env's batched step.

Tiny shapes: an 8 x 6 camera with few march steps on a 2 x 2 map of 2 m tiles, 8 envs, a new
frame every 3 steps seen 1 step late, 5-step episodes (so resets fall among the steps)."""

import math

import control_tasks as ct
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from catwalk_jax import env as go1_env
from catwalk_jax import ppo
from catwalk_jax import terrain as tr
from catwalk_jax.go1 import build as env_build
from catwalk_jax.go1 import env_types, episode
from catwalk_jax.rl import contract as types
from catwalk_jax.rl import ppo_config
from catwalk_jax.vision import depth as dp

B, K, CHUNK, STEPS = 8, 3, 3, 12
CAMERA = dp.DepthConfig(width=8, height=6, march_steps=8, refine_steps=2, update_every=K,
                        latency_steps=1, noise_std=0.01, dropout_prob=0.05)  # fmt: skip
TERRAIN = tr.preset("blind_rough", tile_size=2.0, cell_size=0.1, num_levels=2, num_cols=2,
                    border=1.0, platform_size=1.0)  # fmt: skip


def test_batch_chunk_is_about_b_over_k_plus_two_sigma():
    assert dp.batch_chunk(4096, 5) == math.ceil(4096 / 5 + 2 * math.sqrt(4096 * 0.2 * 0.8))
    assert 819 < dp.batch_chunk(4096, 5) < 1.07 * 819
    assert dp.batch_chunk(64, 5) == 20
    assert dp.batch_chunk(64, 1) == 64 and dp.batch_chunk(1, 5) == 1  # never above B


def _poses(tm, n):
    """[n, 19] qpos 0.3 m above random points of the map, random yaw."""
    rng = np.random.default_rng(0)
    xy = rng.uniform(-1.5, 1.5, (n, 2)) + np.asarray(tm.origins[0, 0, :2])
    z = np.asarray(tr.height_at(tm, jnp.asarray(xy, jnp.float32))) + 0.3
    yaw = rng.uniform(-np.pi, np.pi, n)
    quat = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], -1)
    return jnp.asarray(np.concatenate([xy, z[:, None], quat, np.zeros((n, 12))], -1), jnp.float32)


def test_capture_due_equals_the_per_env_select_for_any_due_pattern():
    """None, one, some, all (three passes of 3) due, and under a vmap over two seeds; equal
    to float rounding (XLA fuses the march of 3 envs and of 8 a little differently)."""
    tm = tr.make_terrain(TERRAIN, jax.random.key(0))
    qpos, keys = _poses(tm, B), jax.random.split(jax.random.key(1), B)
    held = jnp.full((B,) + CAMERA.shape, 1.234)
    fresh = jax.jit(jax.vmap(lambda q, k: dp.capture(CAMERA, tm, q, k)))(qpos, keys)
    run = jax.jit(lambda due: dp.capture_due(CAMERA, tm, qpos, keys, due, held, CHUNK))
    rng = np.random.default_rng(2)
    patterns = [np.zeros(B, bool), np.ones(B, bool), np.eye(B, dtype=bool)[5],
                rng.random(B) < 0.5, rng.random(B) < 0.5]  # fmt: skip
    for due in patterns:
        frames, marched = run(jnp.asarray(due))
        want = np.where(due[:, None, None], fresh, held)
        np.testing.assert_allclose(frames, want, rtol=1e-6, atol=1e-6, err_msg=str(due))
        assert int(marched) == CHUNK * math.ceil(due.sum() / CHUNK), (due, marched)
    # The default chunk (batch_chunk(8, 3) = 6): all due takes two passes.
    frames, marched = jax.jit(lambda d: dp.capture_due(CAMERA, tm, qpos, keys, d, held))(
        jnp.ones(B, bool))  # fmt: skip
    np.testing.assert_allclose(frames, fresh, rtol=1e-6, atol=1e-6)
    assert int(marched) == 2 * dp.batch_chunk(B, K) == 12
    # Seeds vmapped: the loop runs the larger pass count with selects, each seed its frames.
    both = jnp.asarray(np.stack([patterns[1], patterns[2]]))
    frames, marched = jax.jit(jax.vmap(lambda d: dp.capture_due(
        CAMERA, tm, qpos, keys, d, held, CHUNK)))(both)  # fmt: skip
    for s in range(2):
        want = np.where(both[s, :, None, None], fresh, held)
        np.testing.assert_allclose(frames[s], want, rtol=1e-6, atol=1e-6)


def _start(params, key):
    """[B] new episodes as env.reset makes them but without its mjx.forward (the next step
    recomputes everything from qpos and qvel): compiles in seconds instead of ~20."""
    new = lambda k, level, col: go1_env._with_depth(  # noqa: E731
        params, episode.new_episode(params, k, level, col, forward=False))
    cols = jnp.arange(B) % params.static.num_cols
    return jax.vmap(new)(jax.random.split(key, B), jnp.zeros(B, jnp.int32), cols)


@pytest.fixture(scope="module")
def rollout():
    """The per-env path (vmap of env.step) and the batched one over STEPS steps from the same
    8 envs, five in phase and three staggered, with random actions; both paths are compiled
    as one program (one MJX compile instead of two)."""
    cfg = env_types.EnvConfig(bounds_margin=0.5, depth=CAMERA, episode_length_s=0.1)  # 5 steps
    env = env_build.make_env(cfg, TERRAIN, jax.random.key(0))
    state = jax.jit(_start)(env.params, jax.random.key(1))
    state = state.replace(step_count=jnp.asarray([0, 0, 0, 0, 0, 1, 2, 3], jnp.int32))
    per_env = jax.vmap(go1_env.step, in_axes=(None, 0, 0))

    @jax.jit
    def both(params, a, b, action):
        return per_env(params, a, action), go1_env.step_batch_counted(params, b, action, CHUNK)

    actions = 0.5 * jax.random.normal(jax.random.key(2), (STEPS, B, 12))
    a = b = state
    out = {"per_env": [], "batched": [], "marched": [], "due": []}
    for t in range(STEPS):
        a, (b, marched) = both(env.params, a, b, actions[t])
        out["per_env"].append(a)
        out["batched"].append(b)
        out["marched"].append(int(marched))
        out["due"].append(np.asarray(a.step_count % K == 0))
    out["env"], out["state"] = env, state
    return out


def _leaves(state):
    return jax.tree.leaves(state.replace(key=jax.random.key_data(state.key)))


def test_batched_step_equals_the_per_env_step_through_resets(rollout):
    counts = np.stack(rollout["due"]).sum(1)
    resets = sum(int(np.sum(np.asarray(s.terminated | s.truncated))) for s in rollout["per_env"])
    print("due envs per step", counts, "resets", resets)
    # Exercised: resets, steps of several passes (more due than CHUNK), of one, of none.
    assert resets >= B and counts.max() > CHUNK and np.any((counts > 0) & (counts <= CHUNK))
    for t, (a, b) in enumerate(zip(rollout["per_env"], rollout["batched"])):
        # The same rays in a [B]-batched and a chunked march: XLA may vectorize the two
        # shapes differently (1 float32 ulp seen with XLA:CPU's elemental emitters); a wrong,
        # stale or shifted frame is off by millimetres or more.
        for x, y in ((a.obs.depth, b.obs.depth), (a.camera.frames, b.camera.frames)):
            np.testing.assert_allclose(x, y, rtol=0, atol=1e-6, err_msg=f"step {t}")
        for x, y in zip(_leaves(a), _leaves(b)):  # everything else, keys included
            np.testing.assert_allclose(x, y, rtol=1e-6, atol=1e-6, err_msg=f"step {t}")
    # The frames do change over the steps: a held-forever camera would not pass this.
    last = rollout["batched"][-1]
    assert not np.array_equal(last.obs.depth, rollout["state"].obs.depth)


def test_batched_step_marches_about_b_over_k_images(rollout):
    marched, dues = np.asarray(rollout["marched"]), np.stack(rollout["due"])
    np.testing.assert_array_equal(marched, CHUNK * np.ceil(dues.sum(1) / CHUNK))
    per_env = B * STEPS  # the vmapped path marches every env every step
    assert marched.sum() <= 0.6 * per_env, (marched, dues.sum(1))


def _shapes(jaxpr):
    """Every variable's shape in a jaxpr and its sub-jaxprs (loop bodies, branches)."""
    for eqn in jaxpr.eqns:
        for v in eqn.outvars:
            yield tuple(getattr(v.aval, "shape", ()))
        for value in eqn.params.values():
            for sub in value if isinstance(value, (tuple, list)) else (value,):
                sub = getattr(sub, "jaxpr", sub)  # ClosedJaxpr -> Jaxpr
                if hasattr(sub, "eqns"):
                    yield from _shapes(sub)


def _ray_batches(fn, *args) -> set[int]:
    """Leading sizes n of the march's ray directions [n, H, W, 3] in fn's jaxpr."""
    jaxpr = jax.make_jaxpr(fn)(*args).jaxpr
    return {s[0] for s in _shapes(jaxpr) if s[1:] == CAMERA.shape + (3,)}


def test_the_march_sees_chunk_envs_not_the_batch(rollout):
    """The rays are marched for CHUNK envs at a time in step_batch, for all B per env."""
    env, state = rollout["env"], rollout["state"]
    batched = lambda p, s, a: go1_env.step_batch(p, s, a, CHUNK)  # noqa: E731
    assert _ray_batches(batched, env.params, state, jnp.zeros((B, 12))) == {CHUNK}
    # The per-env camera on the same batch (what vmap(env.step) runs) marches all B.
    per_env = jax.vmap(lambda c, q, n, k: dp.step_camera(CAMERA, env.terrain, c, q, n, k))
    keys = jax.random.split(jax.random.key(0), B)
    args = (state.camera, state.data.qpos, state.step_count, keys)
    assert _ray_batches(per_env, *args) == {B}


def test_bind_hands_ppo_the_batched_step_and_blind_is_vmap(rollout):
    _, step_fn = go1_env.bind(rollout["env"])
    assert isinstance(step_fn, types.BatchedStep) and types.batched_step(step_fn) is step_fn.batch
    plain = lambda s, a: s  # noqa: E731
    assert types.batched_step(plain) is not plain  # a plain step is vmapped


def test_ppo_rollout_runs_the_envs_batched_step():
    """make_train_step steps the envs with `step_fn.batch` (traced with [B] states)."""
    task = ct.point_mass_task(episode_length=5)
    traced = []

    def batch(states, actions):
        traced.append(states.physics.shape)
        return jax.vmap(task.step)(states, actions)

    def one(state, action):
        raise AssertionError("the single-env step must not be vmapped by PPO")

    config = ppo_config.PPOConfig(num_envs=4, unroll_length=2, num_minibatches=1, num_epochs=1,
                           actor_hidden_sizes=(8,), critic_hidden_sizes=(8,))  # fmt: skip
    step_fn = types.BatchedStep(one=one, batch=batch)
    init, train_step = ppo.make_train_step(task.reset, step_fn, config, task.action_size)
    state = init(jax.random.key(0))
    jax.eval_shape(train_step, state)
    assert traced and all(shape[0] == 4 for shape in traced)
