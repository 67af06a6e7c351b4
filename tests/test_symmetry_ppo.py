"""PPO's symmetry options (rl/symmetry.py): minibatch augmentation, the mirror loss, the
mirror-symmetric normalizer, config refusals, and a Go1 smoke run with both options on.

The control tasks are mirror-symmetric in y: the point mass's obs (pos, vel, target - pos)
and the bandit's context flip their y components, actions their second one."""

import dataclasses
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import control_tasks as ct  # benchmarks/, on the path through conftest.py

from catwalk_jax import networks as nets
from catwalk_jax import ppo, train
from catwalk_jax.go1.symmetry import SignedPermutation
from catwalk_jax.rl import actor_critic, losses
from catwalk_jax.rl import contract as types
from catwalk_jax.rl import normalization as norm
from catwalk_jax.rl import symmetry as symmetry_ppo
from catwalk_jax.training import config as config_lib

TINY = ppo.PPOConfig(num_envs=16, unroll_length=8, num_minibatches=2, num_epochs=2,
                     actor_hidden_sizes=(16,), critic_hidden_sizes=(16,))  # fmt: skip


def _flip_y(size: int, keep_last: int = 0) -> SignedPermutation:
    """Negate every second component of [..., size] (the y ones), keeping the last few."""
    sign = np.tile([1.0, -1.0], size // 2 + 1)[:size].astype(np.float32)
    sign[size - keep_last:] = 1.0
    return SignedPermutation(np.arange(size), sign)


def _mirror(policy: SignedPermutation, critic: SignedPermutation) -> types.Mirror:
    action = _flip_y(2)
    return types.Mirror(obs=lambda o: o.replace(policy=policy(o.policy), critic=critic(o.critic)),
                        action=action)  # fmt: skip


POINT_MASS_MIRROR = _mirror(_flip_y(6), _flip_y(7, keep_last=1))  # critic + time left
BANDIT_MIRROR = _mirror(_flip_y(2), _flip_y(2))


def _symmetric_actor(base: nets.ActorNetwork, mirror: types.Mirror) -> nets.ActorNetwork:
    """mu(o) = (f(o) + A f(M o)) / 2: mirror-equivariant for any parameters (M, A involutions;
    it sees normalized observations, which commute with M when the statistics are symmetric)."""

    def apply(params, carry, obs):
        _, (m1, std) = base.apply(params, carry, obs)
        _, (m2, _) = base.apply(params, carry, mirror.obs(obs))
        return carry, (0.5 * (m1 + mirror.action(m2)), std)

    return dataclasses.replace(base, apply=apply)


def _run(task, config, mirror, hyper=None, networks=None, iterations=2):
    init, train_step = ppo.make_train_step(task.reset, task.step, config, task.action_size,
                                           networks=networks, mirror=mirror)  # fmt: skip
    state, metrics = ppo.make_train_chunk(train_step, iterations)(
        init(jax.random.PRNGKey(0), hyper))
    return state, jax.device_get(metrics)


def test_augment_doubles_the_minibatch_and_the_loss_is_finite():
    task = ct.point_mass_task(episode_length=20)
    networks = actor_critic.make_networks(TINY, nets.env_sizes(task.reset, 2))
    obs = jax.vmap(task.reset)(jax.random.split(jax.random.PRNGKey(0), 8)).obs
    n = 8
    batch = losses.Transition(
        obs, jnp.zeros((n, 0)), jax.random.normal(jax.random.PRNGKey(1), (n, 2)),
        -jnp.ones(n), jnp.zeros((n, 2)), jnp.ones((n, 2)), jnp.arange(n, dtype=jnp.float32),
        jnp.zeros(n), jnp.ones(n), jnp.zeros(n, bool), jnp.zeros(n, bool),
    )  # fmt: skip
    adv, ret = jnp.linspace(-1, 1, n), jnp.linspace(0, 2, n)
    big, adv2, ret2 = symmetry_ppo.augment(batch, adv, ret, POINT_MASS_MIRROR)
    assert big.obs.policy.shape == (2 * n, 6) and big.action.shape == (2 * n, 2)
    assert adv2.shape == ret2.shape == big.log_prob.shape == big.value.shape == (2 * n,)
    np.testing.assert_array_equal(big.obs.policy[:n], obs.policy)
    np.testing.assert_array_equal(big.obs.policy[n:], POINT_MASS_MIRROR.obs(obs).policy)
    np.testing.assert_array_equal(big.obs.critic[n:, -1], obs.critic[:, -1])  # time left kept
    np.testing.assert_array_equal(big.action[n:], batch.action * jnp.array([1.0, -1.0]))
    for a, b in ((adv2, adv), (ret2, ret), (big.log_prob, batch.log_prob), (big.value, batch.value)):
        np.testing.assert_array_equal(a, jnp.concatenate([b, b]))

    params = losses.ActorCriticParams(networks.actor.init(jax.random.PRNGKey(2), obs),
                                      networks.critic.init(jax.random.PRNGKey(3), obs))
    normalizer = norm.init_obs_normalizer(6, 7)
    hyper = ppo.PPOHyper(mirror_loss_coef=0.1)
    results = {}
    for aug in (False, True):
        config = dataclasses.replace(TINY, symmetry_augment=aug)
        loss, m = losses.ppo_loss(params, normalizer, batch, adv, ret, hyper, networks, config,
                                  mirror=POINT_MASS_MIRROR)  # fmt: skip
        assert np.isfinite(float(loss)) and all(np.isfinite(float(v)) for v in m.values())
        results[aug] = (float(loss), m)
    # Same mirror loss either way (the same means); the value loss also sees mirrored obs.
    np.testing.assert_allclose(results[True][1]["mirror_loss"], results[False][1]["mirror_loss"],
                               rtol=1e-5)  # fmt: skip
    assert results[True][1]["value_loss"] != results[False][1]["value_loss"]
    _, plain = losses.ppo_loss(params, normalizer, batch, adv, ret, hyper, networks, TINY)
    assert "mirror_loss" not in plain


@pytest.mark.parametrize("augment", [False, True])
def test_mirror_loss_is_zero_for_a_symmetric_actor_and_positive_for_a_plain_one(augment):
    task = ct.best_action_task(action_size=2)
    config = dataclasses.replace(TINY, symmetry_augment=augment)
    hyper = ppo.PPOHyper(mirror_loss_coef=0.1)
    plain = actor_critic.make_networks(config, nets.env_sizes(task.reset, 2))
    symmetric = dataclasses.replace(plain, actor=_symmetric_actor(plain.actor, BANDIT_MIRROR))
    _, m_sym = _run(task, config, BANDIT_MIRROR, hyper, symmetric, iterations=3)
    _, m_plain = _run(task, config, BANDIT_MIRROR, hyper, plain, iterations=3)
    assert np.all(np.isfinite(m_plain["train/policy_loss"]))
    assert np.all(m_plain["train/mirror_loss"] > 1e-6)
    if augment:  # symmetric statistics: normalization commutes with the mirror every iteration
        assert np.all(m_sym["train/mirror_loss"] < 1e-12)
    else:  # only the first iteration (empty statistics) is exact; the rest barely moves
        assert m_sym["train/mirror_loss"][0] < 1e-12
        assert np.all(m_sym["train/mirror_loss"] < 1e-2 * m_plain["train/mirror_loss"])


def test_mirror_loss_coef_pulls_a_plain_actor_towards_symmetry():
    task = ct.best_action_task(action_size=2)
    runs = {c: _run(task, TINY, BANDIT_MIRROR, ppo.PPOHyper(mirror_loss_coef=c), iterations=10)[1]
            for c in (0.0, 10.0)}  # fmt: skip
    assert runs[10.0]["train/mirror_loss"][-1] < 0.5 * runs[0.0]["train/mirror_loss"][-1]


def test_normalizer_statistics_are_mirror_symmetric_with_augmentation():
    task = ct.point_mass_task(episode_length=20)
    states = {aug: _run(task, dataclasses.replace(TINY, symmetry_augment=aug), POINT_MASS_MIRROR)[0]
              for aug in (False, True)}  # fmt: skip
    for field, flip in (("policy", _flip_y(6)), ("critic", _flip_y(7, keep_last=1))):
        sym, plain = getattr(states[True].normalizer, field), getattr(states[False].normalizer, field)
        assert int(sym.count) == 2 * int(plain.count) == 2 * 2 * TINY.batch_size
        np.testing.assert_allclose(flip(sym.mean), sym.mean, atol=1e-6)  # mirror(mean) == mean
        np.testing.assert_allclose(sym.mean[flip.sign < 0], 0.0, atol=1e-6)
        np.testing.assert_allclose(sym.var[flip.index], sym.var, rtol=1e-6)
        assert np.max(np.abs(plain.mean[flip.sign < 0])) > 1e-3  # not so without augmentation


def test_symmetry_options_are_refused_where_they_cannot_work():
    task = ct.point_mass_task()
    with pytest.raises(ValueError, match="symmetry_augment need the env's mirror"):
        ppo.make_train_step(task.reset, task.step, dataclasses.replace(TINY, symmetry_augment=True),
                            2)  # fmt: skip
    init, _ = ppo.make_train_step(task.reset, task.step, TINY, 2)
    with pytest.raises(ValueError, match="mirror_loss_coef > 0 need the env's mirror"):
        init(jax.random.PRNGKey(0), ppo.PPOHyper(mirror_loss_coef=0.1))
    with pytest.raises(ValueError, match="mirror_loss_coef=-1"):
        ppo.PPOHyper(mirror_loss_coef=-1.0).validate()
    for override in ("ppo.symmetry_augment=true", "hyper.mirror_loss_coef=0.1"):
        with pytest.raises(config_lib.ConfigError, match="not supported with the recurrent") as err:
            config_lib.resolve(config_lib.compose(["experiment=vision_rough", override]))
        assert "\n" not in str(err.value)
    config_lib.resolve(config_lib.compose(["experiment=vision_rough"]))  # off: fine


@pytest.mark.slow  # compiles the Go1 smoke train chunk with augmentation (about a minute cold)
def test_go1_smoke_training_with_augmentation_and_mirror_loss(tmp_path):
    out = str(tmp_path / "smoke_symmetry")
    args = ["experiment=smoke", "ppo.symmetry_augment=true", "hyper.mirror_loss_coef=0.1",
            "tensorboard=false", f"out_dir={out}"]  # fmt: skip
    assert train.main(args) == 0
    with open(os.path.join(out, "metrics.jsonl")) as f:
        lines = [json.loads(x) for x in f]
    assert [r["iteration"] for r in lines] == [1, 2]
    for key in ("train/mirror_loss", "train/policy_loss", "train/value_loss"):
        assert all(np.isfinite(r[key]) for r in lines), key
    assert lines[0]["train/mirror_loss"] > 0


def test_symmetrized_statistics_are_those_of_the_data_pooled_with_its_mirror():
    from catwalk_jax.go1 import symmetry as go1_symmetry

    mirror = go1_symmetry.go1_mirror()
    rng = np.random.default_rng(0)
    n = 4096
    raw = types.Observation(policy=jnp.asarray(rng.normal(0.3, 2.0, (n, 48)), jnp.float32),
                            critic=jnp.asarray(rng.normal(-0.2, 1.5, (n, 235)), jnp.float32),
                            depth=jnp.zeros((n, 0)))  # fmt: skip
    pooled = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), raw, mirror.obs(raw))

    def stats(x):
        return norm.RunningStats(mean=x.mean(0), var=x.var(0), count=jnp.int32(len(x)))

    normalizer = norm.ObsNormalizer(policy=stats(raw.policy), critic=stats(raw.critic))
    sym = symmetry_ppo.symmetrize_normalizer(normalizer, mirror)
    for field in ("policy", "critic"):
        got, want = getattr(sym, field), stats(getattr(pooled, field))
        np.testing.assert_allclose(got.mean, want.mean, atol=1e-5)
        np.testing.assert_allclose(got.var, want.var, rtol=1e-4)
        assert int(got.count) == n  # the count is kept
        assert np.max(np.abs(got.mean - getattr(normalizer, field).mean)) > 0.1  # it moved
    twice = symmetry_ppo.symmetrize_normalizer(sym, mirror)  # symmetric stats stay put
    np.testing.assert_allclose(twice.policy.mean, sym.policy.mean, atol=1e-6)
    np.testing.assert_allclose(twice.critic.var, sym.critic.var, rtol=1e-6)
