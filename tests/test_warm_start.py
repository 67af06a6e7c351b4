"""Warm start from a policy file (`init_from=P.npz`): the file's actor and statistics go into a
fresh train state, nothing else does, and a misfit is one clear error. No env, no MJX: the
run end to end (with the critic warm-up) is in tests/test_train.py."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from policy_files import (
    ACT,
    CRITIC,
    OBS,
    export_random,
    params_only_state,
    resolved_stub,
    rewrite_policy,
)

from catwalk_jax import networks as nets
from catwalk_jax.deploy import policy as deploy
from catwalk_jax.go1 import env_types
from catwalk_jax.rl import actor_critic, losses, ppo_config
from catwalk_jax.rl import normalization as norm
from catwalk_jax.rl.contract import Observation
from catwalk_jax.training import warm_start


def _fresh_state(ppo_cfg, num_seeds=1, seed=5):
    """A train state with an untrained actor-critic and empty statistics, [S, ...] with seeds
    (the parts of a TrainState that a warm start reads or writes)."""
    networks = nets.make_actor_critic(nets.EnvSizes(OBS, CRITIC, ACT), ppo_cfg.actor_hidden_sizes,
                                      ppo_cfg.critic_hidden_sizes, ppo_cfg.activation,
                                      ppo_cfg.init_std, ppo_cfg.std_mode)  # fmt: skip
    obs = Observation(jnp.zeros(OBS), jnp.zeros(CRITIC), jnp.zeros((0,)))
    ka, kc = jax.random.split(jax.random.key(seed))
    params = losses.ActorCriticParams(networks.actor.init(ka, obs), networks.critic.init(kc, obs))
    normalizer = norm.init_obs_normalizer(OBS, CRITIC)
    if num_seeds > 1:
        params, normalizer = jax.tree.map(
            lambda x: jnp.broadcast_to(x, (num_seeds,) + x.shape), (params, normalizer))
    return params_only_state(params, normalizer)


@pytest.mark.parametrize("std_mode,num_seeds", [("log", 1), ("state_dependent", 1), ("log", 3)])
def test_merged_actor_acts_as_the_file_and_keeps_the_fresh_critic(tmp_path, std_mode, num_seeds):
    ppo_cfg = ppo_config.PPOConfig(actor_hidden_sizes=(64, 32), critic_hidden_sizes=(16,),
                            std_mode=std_mode)  # fmt: skip
    path, _, params, stats = export_random(tmp_path, ppo_cfg, extra={"iterations": 7})
    fresh = _fresh_state(ppo_cfg, num_seeds)
    start = warm_start.read_policy_file(path, fresh, resolved_stub(ppo_cfg, num_seeds=num_seeds))
    merged = warm_start.merge_policy_file(fresh, start)

    policy_fn = actor_critic.make_policy(ppo_cfg, nets.EnvSizes(OBS, CRITIC, ACT))
    rng = np.random.default_rng(0)
    sigma = np.sqrt(np.asarray(stats.var)) + 1e-3  # as test_deploy: near what the stats expect
    obs = (np.asarray(stats.mean) + 2.0 * sigma * rng.standard_normal((64, OBS))).astype(np.float32)
    batch = Observation(jnp.asarray(obs), jnp.zeros((64, CRITIC)), jnp.zeros((64, 0)))
    want = deploy.Policy.load(path).act(obs)
    for s in range(num_seeds):
        one = jax.tree.map(lambda x: x[s], merged) if num_seeds > 1 else merged
        got = np.asarray(policy_fn(one.params, one.normalizer, batch, None, deterministic=True))
        assert np.abs(got - want).max() < 1e-5 < np.abs(want).max()
        np.testing.assert_allclose(one.normalizer.policy.var, stats.var, rtol=1e-5, atol=1e-7)
    assert np.all(np.asarray(merged.normalizer.policy.count) == 7 * ppo_cfg.batch_size)
    for a, b in zip(jax.tree.leaves((fresh.params.critic, fresh.normalizer.critic)),
                    jax.tree.leaves((merged.params.critic, merged.normalizer.critic))):
        np.testing.assert_array_equal(a, b)
    inner, fresh_inner = merged.params.actor["params"], fresh.params.actor["params"]
    if std_mode == "log":  # the training std comes with the file
        np.testing.assert_allclose(inner["log_std"], np.broadcast_to(
            params["params"]["log_std"], inner["log_std"].shape), rtol=1e-6)
    else:  # a state-dependent head: the file keeps the mean's half, the std's half is fresh
        head, fresh_head = inner["MLP_0"]["Dense_2"], fresh_inner["MLP_0"]["Dense_2"]
        np.testing.assert_array_equal(head["kernel"][:, ACT:], fresh_head["kernel"][:, ACT:])
        np.testing.assert_array_equal(head["bias"][ACT:], fresh_head["bias"][ACT:])


def test_a_file_without_its_std_keeps_the_configs_initial_std(tmp_path):
    ppo_cfg = ppo_config.PPOConfig(actor_hidden_sizes=(16,), init_std=0.4)
    path, *_ = export_random(tmp_path, ppo_cfg)
    old = rewrite_policy(path, tmp_path / "old.npz", drop=("action_log_std",))
    fresh = _fresh_state(ppo_cfg)
    merged = warm_start.merge_policy_file(
        fresh, warm_start.read_policy_file(old, fresh, resolved_stub(ppo_cfg)))
    np.testing.assert_allclose(np.exp(merged.params.actor["params"]["log_std"]), 0.4, rtol=1e-6)


def test_misfits_are_one_line_errors(tmp_path):
    ppo_cfg = ppo_config.PPOConfig(actor_hidden_sizes=(16,))
    path, *_ = export_random(tmp_path, ppo_cfg)
    junk = tmp_path / "junk.npz"
    junk.write_text("not a policy")
    cases = [
        (path, ppo_config.PPOConfig(actor_hidden_sizes=(8,)),
         "MLP_0/Dense_0/kernel has shape (48, 16), this config's (48, 8)"),
        (path, ppo_config.PPOConfig(actor_hidden_sizes=(16, 16)), "lacks the actor's MLP_0/Dense_2"),
        (path, ppo_config.PPOConfig(actor_hidden_sizes=()), "file's MLP_0/Dense_1/kernel is not in"),
        (path, ppo_config.PPOConfig(actor_hidden_sizes=(16,), normalize_policy_obs=False),
         "ppo.normalize_policy_obs=false"),
        (path, ppo_config.PPOConfig(actor_hidden_sizes=(16,), normalizer_eps=1e-3),
         "obs_eps=0.01, this config's ppo.normalizer_eps=0.001"),
        (str(junk), ppo_cfg, "cannot read policy file"),
    ]
    for file, cfg, needle in cases:
        with pytest.raises(warm_start.WarmStartError) as err:
            warm_start.read_policy_file(file, _fresh_state(cfg), resolved_stub(cfg))
        assert needle in str(err.value) and "\n" not in str(err.value), str(err.value)


def test_other_actuation_settings_are_noted_not_refused(tmp_path):
    ppo_cfg = ppo_config.PPOConfig(actor_hidden_sizes=(16,))
    path, *_ = export_random(tmp_path, ppo_cfg, env_cfg=env_types.EnvConfig(kp=20.0))
    start = warm_start.read_policy_file(path, _fresh_state(ppo_cfg), resolved_stub(ppo_cfg))
    assert start.notes == ("kp is 20 in the file, 30 here",)


def test_the_check_scores_falls_and_tracking_per_half(tmp_path):
    import importlib.util
    import json
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    spec = importlib.util.spec_from_file_location("warm_start_check",
                                                  root / "benchmarks" / "warm_start_check.py")
    check = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(check)
    config = {"env": {"control_dt": 0.02,
                      "reward_weights": {"tracking_lin_vel": 2.0, "tracking_ang_vel": 1.0}}}
    row = lambda it, lin, tilt: {  # noqa: E731
        "iteration": it, "env/terminate/tilt": tilt, "env/terminate/contact": 0.0001,
        "env/reward/tracking_lin_vel": lin, "env/reward/tracking_ang_vel": 0.01,
        "train/reward_mean": 0.05, "train/value_loss": 0.1, "train/value_mean": 3.0,
        "train/action_std": 0.5}
    rows = [row(5, 0.02, 0.0), row(10, 0.04, 0.0), row(15, 0.036, 0.001), row(20, 0.036, 0.0)]
    h = check.halves(config, rows)
    assert h["first"]["lin"] == pytest.approx(0.75) and h["second"]["lin"] == pytest.approx(0.9)
    assert h["first"]["yaw"] == pytest.approx(0.5)
    assert h["first"]["falls_per_1k"] == pytest.approx(0.1)
    assert h["second"]["falls_per_1k"] == pytest.approx(0.6)
    assert h["last"]["iteration"] == 20
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.yaml").write_text("env:\n  control_dt: 0.02\n")
    (run / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in rows))
    line = check.table([("a run", str(run))]).splitlines()[-1]
    assert line.startswith("| a run | 0.10 / 0.60 |"), line
