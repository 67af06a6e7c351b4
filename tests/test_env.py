"""Go1 env: shapes, determinism, NaN-free rollouts, reward terms, collisions, resets, standing.

One compiled vmapped reset and one compiled vmapped step (batch 4) are shared by every test;
flat ground, evaluation settings and changed weights are all dynamic params, so no test
compiles the step again (the last test checks that).
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from terrain_helpers import flat_evaluation_params

from catwalk_jax import env as go1_env
from catwalk_jax import terrain as terrain_lib
from catwalk_jax.go1 import build as env_build
from catwalk_jax.go1 import commands, env_types, episode
from catwalk_jax.go1 import rewards as rw

B = 4
TRACES = {"step": 0}


def _counted_step(params, state, action):
    TRACES["step"] += 1
    return go1_env.step(params, state, action)


STEP = jax.jit(jax.vmap(_counted_step, in_axes=(None, 0, 0)))
RESET = jax.jit(jax.vmap(go1_env.reset, in_axes=(None, 0)))


@pytest.fixture(scope="module")
def env():
    tcfg = terrain_lib.preset(
        "blind_rough", tile_size=2.0, cell_size=0.1, num_levels=2, num_cols=2, border=1.0,
        platform_size=1.0,
    )  # fmt: skip
    return env_build.make_env(env_types.EnvConfig(bounds_margin=0.5), tcfg, jax.random.key(0))


@pytest.fixture(scope="module")
def state0(env):
    return RESET(env.params, jax.random.split(jax.random.key(1), B))


@pytest.fixture(scope="module")
def flat_params(env):
    """Flat ground at z = 0, no noise, randomization or pushes, spawn near the tile centre."""
    return flat_evaluation_params(env)


def _finite(tree) -> bool:
    return all(
        bool(jnp.all(jnp.isfinite(x)))
        for x in jax.tree.leaves(tree)
        if jnp.issubdtype(x.dtype, jnp.floating)
    )


def _batch_set(x, i, value):
    return x.at[i].set(value)


def test_observation_shapes(env, state0):
    assert state0.obs.policy.shape == (B, env_types.POLICY_DIM) == (B, 48)
    assert state0.obs.critic.shape == (B, env.critic_dim) == (B, 235)
    assert state0.obs.depth.shape == (B, 0)
    assert state0.final_obs.critic.shape == (B, 235)
    assert dataclasses.replace(env.cfg, privileged_extras=True).critic_dim == 312
    assert state0.signals.foot_pos.shape == (B, 4, 3)
    assert state0.signals.body_contact.shape == (B, 9)
    assert set(state0.metrics) >= {f"reward/{n}" for n in rw.TERMS}
    # The stepped state has exactly the reset state's structure, shapes and dtypes (scan carry).
    out = STEP(env.params, state0, jnp.zeros((B, 12)))
    spec = lambda t: jax.tree.map(lambda x: (x.shape, x.dtype), t)
    assert jax.tree.structure(out) == jax.tree.structure(state0)
    assert spec(out.replace(key=None)) == spec(state0.replace(key=None))
    # Policy obs layout: gravity at 6:9, command at 9:12, joints relative to the default pose.
    np.testing.assert_allclose(state0.obs.critic[:, 6:9], [[0, 0, -1]] * B, atol=1e-5)
    np.testing.assert_allclose(state0.obs.critic[:, 9:12], state0.command, atol=1e-6)
    np.testing.assert_allclose(state0.obs.critic[:, 12:24], 0.0, atol=1e-6)


def test_reset_is_deterministic(env):
    keys = jax.random.split(jax.random.key(7), B)
    a, b = RESET(env.params, keys), RESET(env.params, keys)
    for x, y in zip(jax.tree.leaves(a.replace(key=None)), jax.tree.leaves(b.replace(key=None))):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    c = RESET(env.params, jax.random.split(jax.random.key(8), B))
    assert not np.allclose(a.data.qpos[:, :2], c.data.qpos[:, :2])


def test_random_actions_stay_finite_on_rough_terrain(env, state0):
    state, resets = state0, 0
    for i in range(200):
        action = 1.5 * jax.random.normal(jax.random.key(100 + i), (B, 12))
        action = action.at[0].multiply(20.0)  # far outside the clip range
        state = STEP(env.params, state, action)
        assert _finite((state.obs, state.final_obs, state.reward, state.signals, state.metrics))
        resets += int(jnp.sum(state.terminated | state.truncated))
    assert resets > 0  # the wild actions of env 0 end episodes, and they restart cleanly


def test_zero_action_stands_on_flat_ground(env, flat_params):
    """PD hold of the default pose for 2 s: no termination, steady height, weight on feet."""
    state = RESET(flat_params, jax.random.split(jax.random.key(3), B))
    heights, forces = [], []
    for _ in range(100):
        state = STEP(flat_params, state, jnp.zeros((B, 12)))
        assert not bool(jnp.any(state.terminated | state.truncated))
        heights.append(np.asarray(state.signals.base_height))
        forces.append(np.asarray(state.signals.foot_force.sum(-1)))
    heights = np.stack(heights)[50:]
    assert np.all((heights > 0.28) & (heights < 0.36)), heights.mean()
    assert np.ptp(heights, axis=0).max() < 0.01
    assert bool(jnp.all(state.obs.critic[:, 8] < -0.99))  # upright
    assert bool(jnp.all(state.signals.foot_contact))
    assert float(jnp.abs(state.signals.foot_vel).max()) < 0.05
    weight = 12.7 * 9.81
    np.testing.assert_allclose(np.stack(forces)[50:].mean(), weight, rtol=0.15)
    assert float(jnp.abs(state.metrics["reward/collision"]).max()) == 0.0


def _inputs(**overrides) -> rw.RewardInputs:
    z12 = jnp.zeros(12)
    base = dict(
        lin_vel=jnp.array([0.5, -0.2, 0.0]), ang_vel=jnp.array([0.0, 0.0, 0.3]),
        gravity=jnp.array([0.0, 0.0, -1.0]), command=jnp.array([0.5, -0.2, 0.3]),
        joint_vel=z12, prev_joint_vel=z12, power=z12, action=z12, last_action=z12,
        last_last_action=z12, base_height=jnp.float32(0.31), collisions=jnp.float32(0.0),
        foot_contact=jnp.ones(4, bool), touchdown=jnp.zeros(4, bool), swing_time=jnp.zeros(4),
        foot_vel=jnp.zeros((4, 3)), foot_clearance=jnp.zeros(4), dt=jnp.float32(0.02),
    )  # fmt: skip
    return rw.RewardInputs(**{**base, **overrides})


# Contact patterns, leg order FR, FL, RR, RL.
_TROT = jnp.array([True, False, False, True])  # FR + RL down
_PACE = jnp.array([True, False, True, False])  # the right pair down
_BOUND = jnp.array([True, True, False, False])  # the front pair down
_THREE = jnp.array([True, True, True, False])


def test_gait_terms_on_constructed_contact_patterns():
    shape = rw.RewardShape()
    t = lambda name, **kw: float(rw.TERMS[name](_inputs(**kw), shape))
    assert t("trot_contact", foot_contact=_TROT) == pytest.approx(1.0)
    assert t("trot_contact", foot_contact=~_TROT) == pytest.approx(1.0)
    assert t("trot_contact", foot_contact=jnp.ones(4, bool)) == pytest.approx(0.0)
    assert t("trot_contact", foot_contact=jnp.zeros(4, bool)) == pytest.approx(0.0)
    assert t("trot_contact", foot_contact=_PACE) == pytest.approx(-0.5)
    assert t("trot_contact", foot_contact=_BOUND) == pytest.approx(-0.5)
    assert t("trot_contact", foot_contact=_THREE) == pytest.approx(0.0)
    # Standing still is no gait: the command gates the trot and swing terms.
    still = jnp.array([0.05, 0.0, 0.05])
    assert t("trot_contact", foot_contact=_TROT, command=still) == 0.0
    assert t("airborne") == 0.0
    assert t("airborne", foot_contact=jnp.zeros(4, bool)) == 1.0
    assert t("airborne", foot_contact=_THREE) == 0.0
    # Swing deficit below the 0.2 s target, summed over the feet touching down.
    down = jnp.array([True, False, True, False])
    swing = jnp.array([0.05, 0.05, 0.3, 0.1])
    assert t("short_swing", touchdown=down, swing_time=swing) == pytest.approx(0.15)
    assert t("short_swing", touchdown=down, swing_time=swing, command=still) == 0.0
    # Landing: airborne, below 3 cm, moving down; only the downward speed counts.
    vel = jnp.array([[3.0, 4.0, -1.0], [0.0, 1.0, -2.0], [1.0, 0.0, 0.5], [1.0, 0.0, -1.0]])
    clearance = jnp.array([0.01, 0.10, 0.01, 0.02])
    kw = dict(foot_contact=jnp.array([False, False, False, True]), foot_vel=vel,
              foot_clearance=clearance)  # fmt: skip
    assert t("foot_impact", **kw) == pytest.approx(1.0)
    # Apex miss |clearance - 0.06| times horizontal speed, airborne feet only.
    assert t("swing_height", **kw) == pytest.approx(0.05 * 5.0 + 0.04 * 1.0 + 0.05 * 1.0)
    # Descent beyond clearance / 0.04 s: foot 0 may fall at 0.25 m/s (1 m/s over), foot 1 at
    # 2.5 m/s (within), foot 2 rises, foot 3 is down.
    assert t("landing_speed", **kw) == pytest.approx(0.75**2)
    slow = rw.RewardShape(landing_time=0.1)  # a longer time to contact allows less speed
    assert float(rw.TERMS["landing_speed"](_inputs(**kw), slow)) == pytest.approx(0.9**2 + 1.0)


def test_gait_term_shapes_outside_their_range_are_one_line_errors():
    with pytest.raises(ValueError, match="landing_time=0.0 must be > 0"):
        env_types.EnvConfig(landing_time=0.0).validate()
    with pytest.raises(ValueError, match="impact_height=-0.01 must be >= 0"):
        env_types.EnvConfig(impact_height=-0.01).validate()
    with pytest.raises(ValueError, match="swing_time_target=-0.1 must be >= 0"):
        env_types.EnvConfig(swing_time_target=-0.1).validate()
    env_types.EnvConfig(landing_time=0.02, impact_height=0.0).validate()


def test_gait_terms_are_mirror_invariant():
    """Left/right (FR<->FL, RR<->RL) and fore/hind (FR<->RR, FL<->RL) swaps leave every gait
    term unchanged, as symmetry augmentation assumes."""
    shape = rw.RewardShape()
    rng = np.random.default_rng(0)
    for _ in range(20):
        feet = dict(
            foot_contact=jnp.asarray(rng.random(4) < 0.5),
            touchdown=jnp.asarray(rng.random(4) < 0.5),
            swing_time=jnp.asarray(rng.random(4) * 0.3),
            foot_vel=jnp.asarray(rng.normal(size=(4, 3))),
            foot_clearance=jnp.asarray(rng.random(4) * 0.05),
        )  # fmt: skip
        for perm in ([1, 0, 3, 2], [2, 3, 0, 1]):
            swapped = {k: v[jnp.array(perm)] for k, v in feet.items()}
            for name in ("trot_contact", "airborne", "short_swing", "foot_impact", "swing_height",
                         "landing_speed"):
                a = float(rw.TERMS[name](_inputs(**feet), shape))
                b = float(rw.TERMS[name](_inputs(**swapped), shape))
                assert a == pytest.approx(b, abs=1e-6), (name, perm)


def test_reward_terms_on_constructed_inputs():
    shape = rw.RewardShape()
    t = lambda name, **kw: float(rw.TERMS[name](_inputs(**kw), shape))
    # Tracking: 1 at zero error, exp(-4 err^2) otherwise.
    assert t("tracking_lin_vel") == pytest.approx(1.0)
    assert t("tracking_ang_vel") == pytest.approx(1.0)
    assert t("tracking_lin_vel", lin_vel=jnp.array([0.0, -0.2, 0.0])) == pytest.approx(np.exp(-1))
    assert t("tracking_ang_vel", ang_vel=jnp.array([0.0, 0.0, 0.8])) == pytest.approx(np.exp(-1))
    # Base height: 0 at the 0.31 m target, squared error otherwise.
    assert t("base_height") == pytest.approx(0.0, abs=1e-12)
    assert t("base_height", base_height=jnp.float32(0.21)) == pytest.approx(0.01, rel=1e-4)
    assert t("lin_vel_z", lin_vel=jnp.array([1.0, 1.0, 0.5])) == pytest.approx(0.25)
    assert t("ang_vel_xy", ang_vel=jnp.array([1.0, 2.0, 3.0])) == pytest.approx(5.0)
    assert t("orientation") == pytest.approx(0.0)
    assert t("orientation", gravity=jnp.array([0.6, 0.0, -0.8])) == pytest.approx(0.36)
    # Joint acceleration by finite difference over dt: (0.02 / 0.02)^2 per joint.
    assert t("joint_acc", joint_vel=jnp.full(12, 0.02)) == pytest.approx(12.0, rel=1e-4)
    assert t("joint_power", power=jnp.arange(12.0)) == pytest.approx(66.0)
    assert t("collision", collisions=jnp.float32(3.0)) == 3.0
    ones = jnp.ones(12)
    assert t("action_rate", action=ones) == pytest.approx(12.0)
    assert t("smoothness", action=ones) == pytest.approx(12.0)
    # A linear ramp of actions has a first difference but no second difference.
    ramp = dict(action=2 * ones, last_action=ones, last_last_action=0 * ones)
    assert t("action_rate", **ramp) == pytest.approx(12.0)
    assert t("smoothness", **ramp) == pytest.approx(0.0)
    # The total is sum_i w_i r_i dt and every term is reported.
    weights = {k: jnp.float32(v) for k, v in rw.RewardWeights().as_dict().items()}
    x = _inputs(collisions=jnp.float32(2.0), base_height=jnp.float32(0.21))
    total, terms = rw.compute(x, weights, shape)
    assert set(terms) == set(rw.TERMS)
    assert float(total) == pytest.approx(sum(float(v) for v in terms.values()), rel=1e-6)
    assert float(terms["collision"]) == pytest.approx(-10.0 * 2.0 * 0.02)
    assert float(terms["tracking_lin_vel"]) == pytest.approx(4.5 * 0.02)
    assert float(terms["base_height"]) == pytest.approx(-1.0 * 0.01 * 0.02, rel=1e-3)


def test_collision_count_rises_when_a_calf_point_is_below_ground(env, state0):
    params = env.params
    xpos, xmat = state0.data.xpos[0], state0.data.xmat[0]  # reset ran mjx.forward
    contacts = go1_env.body_contacts(params, xpos, xmat)
    assert not bool(jnp.any(contacts))  # standing on its spawn, feet only
    calf = env.static.ids.calf_bodies[0]  # FR calf
    ground = terrain_lib.height_at(params.terrain, xpos[calf, :2])
    low = xpos.at[calf, 2].set(ground + 0.005)  # the knee point now sits in the ground
    contacts = go1_env.body_contacts(params, low, xmat)
    assert contacts.tolist() == [False] * 5 + [True] + [False] * 3
    trunk = env.static.ids.trunk_body
    lower = low.at[trunk, 2].add(-1.0)
    assert int(go1_env.body_contacts(params, lower, xmat).sum()) == 2


def test_termination_truncation_and_selective_reset(env, state0):
    state = state0
    for _ in range(3):
        state = STEP(env.params, state, jnp.zeros((B, 12)))
    qpos, qvel = state.data.qpos, state.data.qvel
    # env 0 reaches the time limit, standing still at its tile origin: level unchanged.
    # env 1 is upside down, far short of its commanded distance: terminated and demoted.
    # env 2 has exploded (NaN velocity): terminated, counted, reset, nothing NaN leaks out.
    # env 3 carries on, and gets pushed this step.
    qpos = qpos.at[1, 3:7].set(jnp.array([0.0, 1.0, 0.0, 0.0])).at[1, 2].add(0.2)
    qvel = qvel.at[2, 0].set(jnp.nan)
    state = state.replace(
        data=state.data.replace(qpos=qpos, qvel=qvel),
        step_count=_batch_set(state.step_count, 0, env.static.episode_steps - 1),
        origin=_batch_set(state.origin, 0, jnp.append(qpos[0, :2], 0.0)),
        command=_batch_set(state.command, 0, jnp.zeros(3)),
        commanded_distance=state.commanded_distance.at[0].set(0.0).at[1].set(100.0),
        level=_batch_set(state.level, 1, 1),
        next_push=jnp.full(B, 10**6, jnp.int32).at[3].set(state.step_count[3]),
    )
    out = STEP(env.params, state, jnp.zeros((B, 12)))
    assert out.truncated.tolist() == [True, False, False, False]
    assert out.terminated.tolist() == [False, True, True, False]
    m = {k: np.asarray(v) for k, v in out.metrics.items()}
    assert m["truncate/time_limit"].tolist() == [1, 0, 0, 0]
    assert m["terminate/non_finite"].tolist() == [0, 0, 1, 0]
    assert m["terminate/contact"][1] + m["terminate/tilt"][1] == 1
    assert m["push"].tolist() == [0, 0, 0, 1]
    assert out.step_count.tolist() == [0, 0, 0, int(state.step_count[3]) + 1]
    assert out.column.tolist() == state.column.tolist()
    assert int(out.level[0]) == int(state.level[0]) and int(out.level[1]) == 0
    assert _finite((out.obs, out.final_obs, out.reward, out.signals, out.data.qpos, out.data.qvel))
    # final_obs keeps the pre-reset observation; for the running env it is the observation.
    np.testing.assert_array_equal(out.final_obs.critic[3], out.obs.critic[3])
    assert not np.allclose(out.final_obs.critic[0], out.obs.critic[0])
    assert float(jnp.abs(out.data.qpos[3, :2] - state.data.qpos[3, :2]).max()) < 0.1
    np.testing.assert_allclose(out.data.qpos[1, 4:6], 0.0, atol=1e-6)  # reset upright, yaw only
    np.testing.assert_array_equal(out.last_action[:3], 0.0)


def test_command_sampling_respects_ranges(env):
    keys = jax.random.split(jax.random.key(5), 2000)
    cmds = np.asarray(jax.vmap(commands.sample_command, in_axes=(0, None))(keys, env.params))
    lo, hi = np.asarray(env.params.command_ranges).T
    assert np.all(cmds >= lo) and np.all(cmds <= hi)
    standing = np.all(cmds == 0.0, axis=1).mean()
    assert 0.05 < standing < 0.2  # standing_share 0.1
    xy = np.linalg.norm(cmds[:, :2], axis=1)
    assert np.all((xy == 0.0) | (xy >= 0.2))


def test_evaluation_config_turns_everything_off():
    cfg = env_types.EnvConfig().evaluation()
    assert cfg.noise.level == 0.0
    r = cfg.randomization
    assert not (r.friction or r.added_mass or r.com_offset)


def test_other_configs_trace_with_the_right_shapes(env, state0):
    """Privileged extras (critic 312) and the statically randomization-free eval config trace;
    eval_shape traces without compiling."""
    for cfg, critic in [
        (dataclasses.replace(env.cfg, privileged_extras=True), 312),
        (env.cfg.evaluation(), 235),
    ]:
        other = env_build.make_env(cfg, env.terrain_cfg, jax.random.key(0), terrain_map=env.terrain)
        state = jax.eval_shape(go1_env.reset, other.params, jax.random.key(0))
        assert state.obs.critic.shape == (critic,)
        out = jax.eval_shape(go1_env.step, other.params, state, jnp.zeros(12))
        assert out.obs.critic.shape == (critic,) and out.obs.policy.shape == (48,)


def test_randomization_sets_the_episode_model(env):
    rand = go1_env.dr_lib.sample(jax.random.key(4), env.params.rand)
    ids = env.static.ids
    model = episode.episode_model(env.params, rand)
    assert float(model.geom_friction[ids.terrain_geom, 0]) == pytest.approx(float(rand.friction))
    lo, hi = env.cfg.randomization.friction_range
    assert lo <= float(rand.friction) <= hi
    nominal_mass = float(env.params.model.body_mass[ids.trunk_body])
    assert float(model.body_mass[ids.trunk_body]) == pytest.approx(
        nominal_mass + float(rand.added_mass), rel=1e-5
    )
    np.testing.assert_allclose(
        model.body_ipos[ids.trunk_body],
        env.params.model.body_ipos[ids.trunk_body] + rand.com_offset,
        atol=1e-6,
    )
    # Evaluation ranges collapse to the nominal robot.
    nominal = go1_env.dr_lib.sample(jax.random.key(4), env.params.rand.nominal())
    assert float(nominal.added_mass) == 0.0 and float(nominal.friction) == 1.0
    np.testing.assert_allclose(nominal.motor_strength, 1.0)


def test_step_compiles_once(env, state0, flat_params):
    """Other params values (weights, flat ground, eval settings) and states reuse one trace."""
    STEP(env.params, state0, jnp.zeros((B, 12)))
    weights = {k: v * 2.0 for k, v in env.params.weights.items()}
    out = STEP(env.params.replace(weights=weights), state0, jnp.ones((B, 12)))
    STEP(flat_params, out, jnp.zeros((B, 12)))
    assert TRACES["step"] == 1
    # One executable too (argument placement could force a recompile without a retrace).
    if hasattr(STEP, "_cache_size"):
        assert STEP._cache_size() == 1
        assert RESET._cache_size() == 1


def test_physics_dt_sets_the_model_step_and_the_substep_count(env):
    fine = env_build.make_env(env_types.EnvConfig(bounds_margin=0.5, physics_dt=0.001),
                            env.terrain_cfg, jax.random.key(0), terrain_map=env.terrain)
    assert fine.mj_model.opt.timestep == pytest.approx(0.001)
    assert fine.params.static.n_substeps == 20 and env.params.static.n_substeps == 5
    with pytest.raises(ValueError, match="physics_dt=0.003"):
        env_types.EnvConfig(physics_dt=0.003).validate()


def test_upper_level_share_counts_the_top_30_percent_of_rows(state0):
    levels = jnp.arange(10)
    share = episode.level_metrics(levels, 10)["terrain/upper_share"]
    assert share.tolist() == [0.0] * 7 + [1.0] * 3
    # 2 levels: only the top row is "upper"; the reset state logs it per env
    np.testing.assert_array_equal(state0.metrics["terrain/upper_share"],
                                  (state0.level >= 1).astype(np.float32))


def _yaw_qpos(yaw: float) -> jax.Array:
    return jnp.zeros(19).at[3].set(np.cos(yaw / 2)).at[6].set(np.sin(yaw / 2))


def test_heading_commands_steer_the_yaw_rate_towards_the_target(env):
    command = jnp.array([0.5, 0.0, 0.9])
    steer = lambda heading, yaw: commands.steer(env.params, command, heading, _yaw_qpos(yaw))  # noqa: E731
    # 0.5 * (heading - yaw), wrapped to (-pi, pi]: 3.0 - (-3.0) is -0.283 rad, not 6 rad.
    np.testing.assert_allclose(steer(jnp.float32(1.0), 0.6), [0.5, 0.0, 0.2], atol=1e-5)
    np.testing.assert_allclose(steer(jnp.float32(3.0), -3.0)[2], 0.5 * (6.0 - 2 * np.pi),
                               atol=1e-5)  # fmt: skip
    assert float(steer(jnp.float32(-3.0), 0.0)[2]) == -1.0  # clipped to the yaw-rate range
    np.testing.assert_array_equal(steer(jnp.float32(jnp.nan), 0.3), command)  # standing: as is
    assert commands.steer(env.params, command, None, _yaw_qpos(0.3)) is command
    keys = jax.random.split(jax.random.key(2), 500)
    cmds = jax.vmap(commands.sample_command, in_axes=(0, None))(keys, env.params)
    headings = np.asarray(jax.vmap(commands.sample_heading)(keys, cmds))
    standing = np.all(np.asarray(cmds) == 0.0, axis=1)
    assert np.all(np.isnan(headings) == standing) and standing.any()
    assert np.all(np.abs(headings[~standing]) <= np.pi)


def test_heading_mode_carries_a_heading_and_is_off_in_evaluation(env):
    heading_cfg = dataclasses.replace(env.cfg.commands, heading_command=True)
    cfg = dataclasses.replace(env.cfg, commands=heading_cfg)
    assert not cfg.evaluation().commands.heading_command
    other = env_build.make_env(cfg, env.terrain_cfg, jax.random.key(0), terrain_map=env.terrain)
    # The reset's episode start without mjx.forward (which only a compile would make cheap).
    state = episode.new_episode(other.params, jax.random.key(3), 0, 0, forward=False)
    expected = commands.steer(other.params, state.command, state.heading, state.data.qpos)
    np.testing.assert_allclose(state.command, expected, atol=1e-6)
    out = jax.eval_shape(go1_env.step, other.params, state, jnp.zeros(12))
    assert out.heading.shape == () and env.cfg.commands.heading_command is False
    with pytest.raises(ValueError, match="heading_stiffness"):
        dataclasses.replace(cfg, commands=dataclasses.replace(heading_cfg, heading_stiffness=0.0)
                            ).validate()  # fmt: skip
