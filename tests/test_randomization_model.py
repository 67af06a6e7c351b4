"""Randomization of the Go1's joints, contact, torque limits and latency (go1/randomization.py).

One env with every new randomization on (and the friction-loss rows that needs) shares one
compiled vmapped reset and step across the tests; the last step test checks it traced once.
"""

import dataclasses
import json
import os

import jax
import jax.extend.core as jax_core
import jax.numpy as jnp
import numpy as np
import pytest
from terrain_helpers import flat_evaluation_params

from catwalk_jax import env as go1_env
from catwalk_jax import terrain as terrain_lib
from catwalk_jax import train
from catwalk_jax._mjx import mjx
from catwalk_jax.go1 import build as env_build
from catwalk_jax.go1 import env_types
from catwalk_jax.go1 import randomization as dr_lib
from catwalk_jax.training import config as config_lib

B = 4
TRACES = {"step": 0}
NEW_FLAGS = ("damping", "frictionloss", "armature", "contact_softness", "torque_limit", "latency")
# The model field each flag makes per env (latency changes no model field).
FIELD_OF_FLAG = {
    "damping": "dof_damping",
    "frictionloss": "dof_frictionloss",
    "armature": "dof_armature",
    "contact_softness": "geom_solref",
    "torque_limit": "actuator_ctrlrange",
    "latency": None,
}
ALL_OFF = dr_lib.RandomizationConfig(friction=False, added_mass=False, com_offset=False)


def _counted_step(params, state, action):
    TRACES["step"] += 1
    return go1_env.step(params, state, action)


STEP = jax.jit(jax.vmap(_counted_step, in_axes=(None, 0, 0)))
RESET = jax.jit(jax.vmap(go1_env.reset, in_axes=(None, 0)))


def _only(**flags) -> dr_lib.RandomizationConfig:
    return dataclasses.replace(ALL_OFF, **flags)


@pytest.fixture(scope="module")
def tcfg():
    return terrain_lib.preset(
        "blind_rough", tile_size=2.0, cell_size=0.1, num_levels=2, num_cols=2, border=1.0,
        platform_size=1.0,
    )  # fmt: skip


@pytest.fixture(scope="module")
def env(tcfg):
    rand = dataclasses.replace(dr_lib.RandomizationConfig(), **{f: True for f in NEW_FLAGS})
    cfg = env_types.EnvConfig(bounds_margin=0.5, randomization=rand)
    return env_build.make_env(cfg, tcfg, jax.random.key(0))


@pytest.fixture(scope="module")
def flat_eval(env):
    """Flat ground, the nominal robot (evaluation_params), spawn near the tile centre."""
    return flat_evaluation_params(env)


def _changed_fields(model: mjx.Model, other: mjx.Model) -> set[str]:
    """Names of the model fields whose values differ."""
    paths, _ = jax.tree_util.tree_flatten_with_path(model)
    others = jax.tree.leaves(other)
    return {jax.tree_util.keystr(p).strip(".") for (p, a), b in zip(paths, others)
            if not np.array_equal(np.asarray(a), np.asarray(b))}  # fmt: skip


def _per_env_fields(params, cfg: dr_lib.RandomizationConfig) -> set[str]:
    """Model fields that `apply_to_model` computes from an env's draw (per-env leaves under the
    step's vmap); the others are the shared model's arrays passed through."""
    rand = dr_lib.sample(jax.random.key(2), params.rand)
    ids = params.static.ids
    closed = jax.make_jaxpr(lambda r: dr_lib.apply_to_model(params.model, r, cfg, ids))(rand)
    shared = set(closed.jaxpr.constvars)
    outs = jax.eval_shape(lambda r: dr_lib.apply_to_model(params.model, r, cfg, ids), rand)
    paths, _ = jax.tree_util.tree_flatten_with_path(outs)
    return {jax.tree_util.keystr(p).strip(".") for (p, _), v in zip(paths, closed.jaxpr.outvars)
            if not isinstance(v, jax_core.Literal) and v not in shared}  # fmt: skip


@pytest.mark.parametrize("flag", NEW_FLAGS)
def test_each_randomization_changes_exactly_its_model_field(env, flag):
    model, ids = env.params.model, env.static.ids
    rand = dr_lib.sample(jax.random.key(4), env.params.rand)
    cfg = _only(**{flag: True})
    expected = set() if FIELD_OF_FLAG[flag] is None else {FIELD_OF_FLAG[flag]}
    out = dr_lib.apply_to_model(model, rand, cfg, ids)
    assert _changed_fields(out, model) == expected
    assert _per_env_fields(env.params, cfg) == expected
    if not expected:
        assert out is model
        return
    field = FIELD_OF_FLAG[flag]
    new, old = np.asarray(getattr(out, field)), np.asarray(getattr(model, field))
    r, legs = env.cfg.randomization, np.asarray(ids.joint_qvel)
    changed = np.argwhere(new != old)[:, 0]
    if flag in ("damping", "frictionloss"):
        lo, hi = getattr(r, f"{flag}_range")
        assert set(changed) <= set(legs.tolist()) and np.all((lo <= new[legs]) & (new[legs] <= hi))
        np.testing.assert_array_equal(np.delete(new, legs), np.delete(old, legs))
    elif flag == "armature":
        lo, hi = r.armature_scale_range
        scale = new[legs] / old[legs]
        assert np.all((lo - 1e-6 <= scale) & (scale <= hi + 1e-6))
        np.testing.assert_array_equal(np.delete(new, legs), np.delete(old, legs))
    elif flag == "contact_softness":
        lo, hi = r.contact_timeconst_range
        assert set(changed) == {ids.terrain_geom} and lo <= new[ids.terrain_geom, 0] <= hi
        assert new[ids.terrain_geom, 1] == old[ids.terrain_geom, 1]  # damping ratio kept
    elif flag == "torque_limit":
        lo, hi = r.torque_limit_scale_range
        scale = new[:, 1] / old[:, 1]
        assert np.all((lo - 1e-6 <= scale) & (scale <= hi + 1e-6)) and len(set(scale)) > 1
        limits = dr_lib.torque_limits(env.params.torque_limits, rand, cfg)
        np.testing.assert_allclose(limits, new[:, 1], rtol=1e-6)


def test_off_leaves_the_shared_model_and_builds_no_friction_rows(env, tcfg):
    rand = dr_lib.sample(jax.random.key(4), env.params.rand)
    shared = env.params.model
    assert dr_lib.apply_to_model(shared, rand, ALL_OFF, env.static.ids) is shared
    assert _per_env_fields(env.params, ALL_OFF) == set()
    limits = env.params.torque_limits
    assert dr_lib.torque_limits(limits, rand, ALL_OFF) is limits
    default = env_build.make_env(env_types.EnvConfig(bounds_margin=0.5), tcfg, jax.random.key(0),
                                 terrain_map=env.terrain)  # fmt: skip
    assert not np.any(np.asarray(default.params.model.dof_frictionloss))
    # Friction-loss rows only when that randomization is on: one per leg joint.
    rows = lambda m: mjx.make_data(m)._impl.efc_J.shape[0]
    assert rows(env.params.model) == rows(default.params.model) + 12
    # The terrain keeps MuJoCo's default solref, which nominal() restores.
    solref = np.asarray(default.params.model.geom_solref[default.static.ids.terrain_geom])
    assert solref[0] == pytest.approx(dr_lib.NOMINAL_TIMECONST)


def test_sampled_latency_follows_its_probabilities(env):
    keys = jax.random.split(jax.random.key(9), 3000)
    k = np.asarray(jax.vmap(dr_lib.sample, in_axes=(0, None))(keys, env.params.rand).latency_steps)
    share = np.bincount(k, minlength=3) / len(k)
    np.testing.assert_allclose(share, env.cfg.randomization.latency_probs, atol=0.03)
    # The existing fields keep their draws: key i of a 6-way split is field i's.
    key, p = jax.random.key(4), env.params.rand
    rand, keys = dr_lib.sample(key, p), jax.random.split(key, 6)
    lo, hi = p.friction_range
    assert rand.friction == jax.random.uniform(keys[0], (), minval=lo, maxval=hi)
    lo, hi = p.kd_scale_range
    assert rand.kd_scale == jax.random.uniform(keys[5], (), minval=lo, maxval=hi)


def test_delayed_action_picks_the_action_of_k_steps_ago():
    a, b, c = jnp.full(12, 1.0), jnp.full(12, 2.0), jnp.full(12, 3.0)
    for k, want in [(0, a), (1, b), (2, c)]:
        np.testing.assert_array_equal(dr_lib.delayed_action(a, b, c, jnp.int32(k)), want)


def _rollout(params, actions):
    """(qpos [T, B, 19], observed last actions [T, B, 12]) stepping `actions` [T, 12]."""
    state = RESET(params, jax.random.split(jax.random.key(3), B))
    qpos, observed = [], []
    for a in actions:
        state = STEP(params, state, jnp.broadcast_to(a, (B, 12)))
        assert not np.any(np.asarray(state.terminated | state.truncated))
        qpos.append(np.asarray(state.data.qpos))
        observed.append(np.asarray(state.obs.policy[:, -12:]))
    return np.stack(qpos), np.stack(observed)


def test_latency_delays_the_applied_action_by_k_control_steps(flat_eval):
    actions = 0.5 * jax.random.normal(jax.random.key(5), (5, 12))
    with_k = lambda k: flat_eval.replace(
        rand=flat_eval.rand.replace(latency_probs=jnp.eye(3, dtype=jnp.float32)[k])
    )
    undelayed, _ = _rollout(with_k(0), actions)
    for k in (1, 2):
        shifted = jnp.concatenate([jnp.zeros((k, 12)), actions[:-k]])
        expected, _ = _rollout(with_k(0), shifted)
        delayed, observed = _rollout(with_k(k), actions)
        np.testing.assert_array_equal(delayed, expected)
        assert not np.array_equal(delayed, undelayed)
        # The observation's last action is what the policy output, not what was applied.
        np.testing.assert_array_equal(observed, np.broadcast_to(actions[:, None], observed.shape))


def test_nominal_turns_everything_off_without_a_recompile(env, flat_eval):
    nominal = dr_lib.sample(jax.random.key(4), env.params.rand.nominal())
    model = dr_lib.apply_to_model(env.params.model, nominal, env.cfg.randomization, env.static.ids)
    legs = np.asarray(env.static.ids.joint_qvel)
    np.testing.assert_array_equal(model.dof_damping, env.params.model.dof_damping)
    assert not np.any(np.asarray(model.dof_frictionloss))
    np.testing.assert_allclose(model.dof_armature[legs], env.params.model.dof_armature[legs])
    np.testing.assert_allclose(model.geom_solref, env.params.model.geom_solref, rtol=1e-6)
    np.testing.assert_allclose(model.actuator_ctrlrange, env.params.model.actuator_ctrlrange)
    assert int(nominal.latency_steps) == 0
    state = RESET(env.params, jax.random.split(jax.random.key(1), B))
    out = STEP(env.params, state, jnp.zeros((B, 12)))
    STEP(flat_eval, out, jnp.zeros((B, 12)))
    assert all(bool(jnp.all(jnp.isfinite(x))) for x in jax.tree.leaves(out.data.qpos))
    assert TRACES["step"] == 1
    if hasattr(STEP, "_cache_size"):
        assert STEP._cache_size() == 1


OVERRIDES = [f"env.randomization.{f}=true" for f in NEW_FLAGS]


def test_keys_compose_are_listed_and_checked():
    cfg = config_lib.resolve(config_lib.compose(
        OVERRIDES + ["env.randomization.damping_range=[0.0,1.2]",
                     "env.randomization.latency_probs=[0.5,0.5,0.0]"]))  # fmt: skip
    r = cfg.env.randomization
    assert all(getattr(r, f) for f in NEW_FLAGS) and r.damping_range == (0.0, 1.2)
    assert r.latency_probs == (0.5, 0.5, 0.0)
    dr = config_lib.resolve(config_lib.compose(["experiment=blind_rough_dr"]))
    rough = config_lib.resolve(config_lib.compose(["experiment=blind_rough"]))
    assert all(getattr(dr.env.randomization, f) for f in NEW_FLAGS)
    assert dr.terrain == rough.terrain and dr.ppo == rough.ppo
    no_dr = dataclasses.replace(dr.env.randomization, **{f: False for f in NEW_FLAGS})
    assert dr.env.privileged_extras and not rough.env.privileged_extras
    assert dataclasses.replace(dr.env, randomization=no_dr, privileged_extras=False) == rough.env
    text = config_lib.help_text()
    for f in NEW_FLAGS:
        assert f"env.randomization.{f}" in text or f"{f}=" in text
    for bad in ["env.randomization.latency_probs=[0.5,0.5]",
                "env.randomization.damping_range=[1.0,0.5]"]:
        with pytest.raises(ValueError):
            config_lib.resolve(config_lib.compose([bad]))


def test_smoke_training_with_all_of_it_on_gives_finite_metrics(tmp_path):
    out = str(tmp_path / "smoke_dr")
    assert train.main(["experiment=smoke", "tensorboard=false", f"out_dir={out}", *OVERRIDES]) == 0
    lines = [json.loads(x) for x in open(os.path.join(out, "metrics.jsonl"))]
    numbers = [v for line in lines for v in line.values() if isinstance(v, (int, float))]
    assert lines and numbers and np.all(np.isfinite(numbers))
