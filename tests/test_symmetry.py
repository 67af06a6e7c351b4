"""The Go1's left/right mirror (symmetry.py): signed permutations, involutions, frames, the
model's own asymmetry, and one env step from a mirrored state giving the mirrored next state.

The env test compiles one vmapped step (batch 4: two states and their mirrors) on a
41 x 41 heightfield. Why its mirror is a diagonal one: the heightfield splits each cell along
its (ix, iy)-(ix+1, iy+1) diagonal, and the reflection y -> -y maps that diagonal onto the
other one, so even on flat ground a foot touches other triangles' prisms in the mirrored
state (MJX contacts, not the surface, differ: one control step from states half a cell apart
differs by up to 0.7 rad/s in joint velocity). The reflection across the world line x = y,
i.e. y -> -y followed by a 90-degree turn of the world, maps the triangulation onto itself,
so on a terrain with heights[iy, ix] == heights[ix, iy] the env is exactly symmetric.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from catwalk_jax import env as go1_env
from catwalk_jax import terrain as terrain_lib
from catwalk_jax._mjx import mjx
from catwalk_jax.go1 import build as env_build
from catwalk_jax.go1 import env_types, sensing
from catwalk_jax.go1 import model as go1
from catwalk_jax.go1 import symmetry as sy

MAPS = {"policy": sy.POLICY, "critic_235": sy.CRITIC[235], "critic_312": sy.CRITIC[312],
        "joints": sy.JOINTS, "legs": sy.LEGS, "scan": sy.SCAN, "qpos": sy.QPOS, "qvel": sy.QVEL,
        "extras": sy.EXTRAS}  # fmt: skip


@pytest.mark.parametrize("name", MAPS)
def test_every_map_is_a_signed_permutation_and_an_involution(name):
    p = MAPS[name].matrix
    assert set(np.unique(p)) <= {-1.0, 0.0, 1.0}
    np.testing.assert_array_equal(np.abs(p).sum(0), 1)  # one +-1 per row and per column
    np.testing.assert_array_equal(np.abs(p).sum(1), 1)
    np.testing.assert_array_equal(p @ p, np.eye(len(p)))
    assert MAPS[name].is_involution()


def test_mirror_functions_twice_are_the_identity():
    rng = np.random.default_rng(0)
    cases = [(sy.mirror_policy_obs, 48), (sy.mirror_critic_obs, 235), (sy.mirror_critic_obs, 312),
             (sy.mirror_actions, 12), (sy.mirror_qpos, 19), (sy.mirror_qvel, 18)]  # fmt: skip
    for fn, size in cases:
        x = jnp.asarray(rng.standard_normal((3, 5, size)), jnp.float32)
        assert not np.allclose(fn(x), x)
        np.testing.assert_array_equal(fn(fn(x)), x)
    with pytest.raises(ValueError, match="none of"):
        sy.mirror_critic_obs(jnp.zeros(236))


def test_layout_signs_and_default_pose():
    s = sy.POLICY.sign
    np.testing.assert_array_equal(s[:12], [1, -1, 1, -1, 1, -1, 1, -1, 1, 1, -1, -1])
    # FR hip <- -FL hip, FR thigh <- FL thigh, RL calf <- RR calf.
    assert (sy.JOINTS.index[0], sy.JOINTS.sign[0]) == (3, -1)
    assert (sy.JOINTS.index[1], sy.JOINTS.sign[1]) == (4, 1)
    assert (sy.JOINTS.index[11], sy.JOINTS.sign[11]) == (8, 1)
    # Opposite default abductions left and right: q - q0 mirrors exactly.
    pose = go1.DEFAULT_POSE.astype(np.float32)
    np.testing.assert_array_equal(sy.mirror_actions(pose), pose)
    # Scan point (x, y) <- (x, -y); extras: CoM y and the legs' contacts.
    pts = terrain_lib.scan_points_body()
    np.testing.assert_allclose(pts[sy.SCAN.index], pts * [1, -1], atol=1e-6)
    x = np.arange(312.0)
    m = np.asarray(sy.mirror_critic_obs(jnp.asarray(x)))
    np.testing.assert_array_equal(m[235:239], [236, 235, 238, 237])  # contacts FL FR RL RR
    np.testing.assert_array_equal(m[243:248], [243, 244, 245, -246, 247])  # friction..CoM z
    np.testing.assert_array_equal(m[248:251], [251, 252, 253])  # motor strength of FL
    np.testing.assert_array_equal(m[260:262], [260, 261])  # Kp, Kd scale
    for start in (262, 274, 286, 299):  # damping, friction loss, armature, torque limits of FL
        np.testing.assert_array_equal(m[start:start + 3], np.arange(start + 3, start + 6))
    np.testing.assert_array_equal(m[[298, 311]], [298, 311])  # contact time constant, latency


def test_physics_state_mirror_reflects_frames():
    """quat (w, x, y, z) -> (w, -x, y, -z) is R -> M R M; base_frame of the mirrored state is
    the mirrored (lin vel, ang vel, gravity) of the observation."""
    rng = np.random.default_rng(1)
    mirror = np.diag([1.0, -1.0, 1.0])
    for _ in range(5):
        q = rng.standard_normal(4)
        qpos = np.concatenate([rng.standard_normal(3), q / np.linalg.norm(q), rng.standard_normal(12)])
        qvel = rng.standard_normal(18)
        mq, mv = sy.mirror_qpos(jnp.asarray(qpos)), sy.mirror_qvel(jnp.asarray(qvel))
        rot = np.asarray(sensing.quat_to_mat(jnp.asarray(qpos[3:7])))
        np.testing.assert_allclose(sensing.quat_to_mat(mq[3:7]), mirror @ rot @ mirror, atol=1e-6)
        frames = np.concatenate(sensing.base_frame(jnp.asarray(qpos), jnp.asarray(qvel)))
        mirrored = np.concatenate(sensing.base_frame(mq, mv))
        np.testing.assert_allclose(mirrored, sy.POLICY(jnp.asarray(
            np.concatenate([frames, np.zeros(39)])))[:9], atol=1e-5)


def test_model_asymmetry_is_the_known_one():
    """Unitree's description is mirror-symmetric except the trunk's CoM (y = +2 mm, tilted
    principal axes) and the calves (CoM y +0.98 mm and inertia axes alike on both sides)."""
    mj_model, _ = go1.build(go1.HFieldSpec())
    asym = sy.model_asymmetry(mj_model)
    assert set(asym) == {"trunk", "FR_calf", "FL_calf", "RR_calf", "RL_calf"}
    assert all(set(d) <= {"com", "inertia"} for d in asym.values())  # no pos / mass difference
    assert asym["trunk"]["com"] == pytest.approx(0.004, abs=1e-6)  # CoM vs its mirror: 2 x 2 mm
    assert asym["FR_calf"]["com"] == pytest.approx(2 * 0.000976676, abs=1e-6)
    assert max(d["inertia"] for d in asym.values()) < 0.01
    sym = sy.symmetrize_model(mj_model)
    assert sy.model_asymmetry(sym) == {}
    np.testing.assert_allclose(sym.body_mass, mj_model.body_mass)


# ---------------------------------------------------------------------------------------------
# The env step.

B = 2
_Q90 = jnp.array([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)], jnp.float32)


def _rot90(v):
    """World vectors [..., 3 or more] turned by +90 degrees about z (x, y) -> (-y, x)."""
    return jnp.concatenate([-v[..., 1:2], v[..., 0:1], v[..., 2:]], -1)


def _quat_mul(a, b):
    w1, x1, y1, z1 = jnp.moveaxis(a, -1, 0)
    w2, x2, y2, z2 = jnp.moveaxis(b, -1, 0)
    return jnp.stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                      w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2],
                     -1)  # fmt: skip


def _diagonal_mirror(state):
    """The mirror across the world line x = y: symmetry.mirror_env_state (across y = 0), then
    the world turned by 90 degrees (body-frame quantities and observations unchanged)."""
    s = sy.mirror_env_state(state)
    d = s.data
    quat = _quat_mul(jnp.broadcast_to(_Q90, d.qpos[..., 3:7].shape), d.qpos[..., 3:7])
    qpos = jnp.concatenate([_rot90(d.qpos[..., :3]), quat, d.qpos[..., 7:]], -1)
    turn = lambda v: jnp.concatenate([_rot90(v[..., :3]), v[..., 3:]], -1)  # noqa: E731
    data = d.replace(qpos=qpos, qvel=turn(d.qvel), qacc_warmstart=turn(d.qacc_warmstart))
    return s.replace(data=data, origin=_rot90(s.origin))


STEP = jax.jit(jax.vmap(go1_env.step, in_axes=(None, 0, 0)))
RESET = jax.jit(jax.vmap(go1_env.reset, in_axes=(None, 0)))


@pytest.fixture(scope="module")
def mirrored_pair():
    return _mirrored_pair()


def _mirrored_pair(roughness: float = 0.03, rough_physics: bool = False):
    """(params, symmetrized params, [2B] states: B states after 10 random steps, then their
    diagonal mirrors, [2B] actions likewise). The TerrainMap (elevation scan, foot clearance,
    body contacts) is rough and symmetric about x = y; the heightfield MJX collides with is
    flat unless `rough_physics`."""
    tcfg = terrain_lib.preset("flat", tile_size=2.0, cell_size=0.1, num_levels=1, num_cols=1,
                              border=1.0, platform_size=1.0)  # fmt: skip
    cfg = env_types.EnvConfig(privileged_extras=True, bounds_margin=0.5).evaluation()
    # Trunk mass and CoM randomization on (their values are set below), noise and pushes off.
    cfg = dataclasses.replace(cfg, randomization=dataclasses.replace(
        cfg.randomization, added_mass=True, com_offset=True))
    env = env_build.make_env(cfg, tcfg, jax.random.key(0))
    tm = env.terrain
    assert tm.heights.shape[0] == tm.heights.shape[1] and tm.origin_x == tm.origin_y == -2.0
    rough = roughness * jax.random.uniform(jax.random.key(5), tm.heights.shape, minval=-1, maxval=1)
    params = env_build.with_terrain(env.params, tm.replace(heights=0.5 * (rough + rough.T)))
    params = env_build.evaluation_params(params).replace(spawn_xy=jnp.float32(0.3))
    if not rough_physics:  # the heightfield MJX collides with stays flat
        params = params.replace(model=params.model.replace(
            hfield_data=env.params.model.hfield_data))
    sym_model = mjx.put_model(sy.symmetrize_model(env.mj_model), impl="jax")
    sym_model = sym_model.replace(hfield_data=params.model.hfield_data)
    sym_params = params.replace(model=jax.tree.map(lambda x: jnp.asarray(np.asarray(x)), sym_model))

    state = RESET(sym_params, jax.random.split(jax.random.key(1), B))
    for i in range(10):
        state = STEP(sym_params, state, 0.5 * jax.random.normal(jax.random.key(10 + i), (B, 12)))
    assert not bool(jnp.any(state.terminated | state.truncated))
    rng = np.random.default_rng(0)
    f = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    state = state.replace(rand=state.rand.replace(
        motor_strength=f(rng.uniform(0.9, 1.1, (B, 12))), com_offset=f(rng.uniform(-0.02, 0.02, (B, 3))),
        added_mass=f([0.5, -0.3]), kp_scale=f([1.05, 0.95]), kd_scale=f([0.9, 1.1]),
        # per-joint values the critic sees (their physics is off: the flags are static)
        damping=f(rng.uniform(0.0, 1.0, (B, 12))), frictionloss=f(rng.uniform(0.0, 0.3, (B, 12))),
        armature_scale=f(rng.uniform(0.5, 2.0, (B, 12))),
        torque_limit_scale=f(rng.uniform(0.8, 1.1, (B, 12)))))  # fmt: skip
    both = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), state, _diagonal_mirror(state))
    action = 0.5 * jax.random.normal(jax.random.key(99), (B, 12))
    actions = jnp.concatenate([action, sy.mirror_actions(action)])
    return params, sym_params, both, actions


def _halves(tree):
    return jax.tree.map(lambda x: x[:B], tree), jax.tree.map(lambda x: x[B:], tree)


@pytest.mark.slow  # the fixture compiles the env (about 70 s cold on 2 cores)
def test_mirror_env_state_twice_is_the_identity(mirrored_pair):
    _, _, both, _ = mirrored_pair
    state, _ = _halves(both)
    twice = sy.mirror_env_state(sy.mirror_env_state(state))
    for a, b in zip(jax.tree.leaves(state.replace(key=None)), jax.tree.leaves(twice.replace(key=None))):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.slow
def test_env_step_is_mirror_equivariant(mirrored_pair):
    """step(mirror(s), mirror(a)) == mirror(step(s, a)) for the policy and critic observations
    (height scan and privileged extras included), the reward and the physics state, with the
    symmetrized MJCF. Measured: 1.1e-4 rad/s (joint velocity), 2.7e-5 rad/s (base angular
    velocity), <= 2.3e-6 elsewhere. For scale, the shipped MJCF (symmetry.py) gives 9e-2 rad/s
    in both, MJX colliding with the rough heightfield (symmetrized MJCF) 2.7e-2 rad/s (joint)
    and 1.3e-3 rad/s (base; float64: 7.6e-3 and 1.1e-3, so MJX's heightfield contacts, not
    rounding), and the y = 0 mirror on the flat heightfield 0.21 rad/s."""
    _, sym_params, both, actions = mirrored_pair
    out = STEP(sym_params, both, actions)
    assert not bool(jnp.any(out.terminated | out.truncated))
    stepped, mirrored = _halves(out)
    expected = sy.mirror_observation(stepped.obs)
    scan = mirrored.obs.critic[:, 48:235]
    assert float(jnp.ptp(scan)) > 0.03  # the scan sees the rough ground
    np.testing.assert_allclose(mirrored.obs.critic[:, 48:], expected.critic[:, 48:], atol=1e-5)
    np.testing.assert_allclose(mirrored.obs.policy[:, :24], expected.policy[:, :24], atol=1e-4)
    np.testing.assert_allclose(mirrored.obs.policy, expected.policy, atol=1e-3)  # joint vel
    np.testing.assert_allclose(mirrored.obs.critic[:, :48], expected.policy, atol=1e-3)
    np.testing.assert_allclose(mirrored.reward, stepped.reward, rtol=1e-4, atol=1e-5)
    np.testing.assert_array_equal(mirrored.last_contact, sy.LEGS(stepped.last_contact))
    np.testing.assert_allclose(mirrored.feet_air_time, sy.LEGS(stepped.feet_air_time), atol=1e-6)
    back = _diagonal_mirror(mirrored)  # the mirror's mirror is the stepped state
    np.testing.assert_allclose(back.data.qpos, stepped.data.qpos, atol=1e-5)
    np.testing.assert_allclose(back.data.qvel, stepped.data.qvel, atol=1e-3)
