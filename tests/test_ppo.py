"""PPO: GAE reference, config checks, probe envs, a control task, compile-once, determinism,
vmapped seeds. Tiny nets and batches throughout: most of the file's time is XLA compiles."""

import dataclasses

import control_tasks as ct
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from catwalk_jax import networks as nets
from catwalk_jax import ppo
from catwalk_jax.rl import actor_critic, losses, ppo_config

TINY = ppo_config.PPOConfig(
    num_envs=16,
    unroll_length=8,
    num_minibatches=2,
    num_epochs=4,
    actor_hidden_sizes=(16,),
    critic_hidden_sizes=(16,),
)


def _train(task, config, hyper=None, num_chunks=1, chunk_len=25, seed=0):
    init, train_step = ppo.make_train_step(task.reset, task.step, config, task.action_size)
    state = init(jax.random.PRNGKey(seed), hyper)
    chunk = ppo.make_train_chunk(train_step, chunk_len)
    for _ in range(num_chunks):
        state, metrics = chunk(state)
    return state, jax.device_get(metrics)


# ------------------------------------------------------------------------------------------
# GAE
# ------------------------------------------------------------------------------------------


def _gae_reference(r, v, nv, term, trunc, gamma, lam):
    """Plain reverse loop, one env at a time."""
    T, B = r.shape
    adv = np.zeros((T, B))
    for b in range(B):
        running = 0.0
        for t in reversed(range(T)):
            if term[t, b] or trunc[t, b]:
                running = 0.0  # the next step belongs to another episode
            bootstrap = 0.0 if term[t, b] else nv[t, b]
            delta = r[t, b] + gamma * bootstrap - v[t, b]
            running = delta + gamma * lam * running
            adv[t, b] = running
    return adv, adv + v


def test_gae_matches_python_loop_with_terminations_and_truncations():
    rng = np.random.default_rng(0)
    T, B = 37, 6
    r, v, nv = (rng.standard_normal((T, B)).astype(np.float32) for _ in range(3))
    term = rng.random((T, B)) < 0.1
    trunc = (rng.random((T, B)) < 0.1) & ~term
    adv, ret = jax.jit(losses.compute_gae)(r, v, nv, term, trunc, 0.97, 0.9)
    ref_adv, ref_ret = _gae_reference(r, v, nv, term, trunc, 0.97, 0.9)
    np.testing.assert_allclose(adv, ref_adv, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(ret, ref_ret, rtol=1e-5, atol=1e-5)


def test_gae_by_hand():
    # One env, 3 steps, reward 1, V(obs) = 0; next_values are V(obs_{t+1}) = 0 except at the
    # truncated step, whose final observation is worth 10.
    r = np.ones((3, 1), np.float32)
    v = np.zeros((3, 1), np.float32)
    nv = np.array([[0.0], [10.0], [0.0]], np.float32)
    no, at_1 = np.zeros((3, 1), bool), np.array([[False], [True], [False]])
    g, lam = 0.5, 1.0
    # Truncated at t=1: bootstrap 10 there; t=1 does not see t=2 (another episode).
    adv, _ = losses.compute_gae(r, v, nv, no, at_1, g, lam)
    np.testing.assert_allclose(adv[:, 0], [1 + 0.5 * 6, 1 + 0.5 * 10, 1])
    # Terminated at t=1: no bootstrap there.
    adv, _ = losses.compute_gae(r, v, nv, at_1, no, g, lam)
    np.testing.assert_allclose(adv[:, 0], [1.5, 1.0, 1.0])


# ------------------------------------------------------------------------------------------
# Config
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"num_envs": 0}, "num_envs=0"),
        (
            {"num_envs": 3, "unroll_length": 5, "num_minibatches": 4},
            "num_envs*unroll_length=15 is not divisible by num_minibatches=4",
        ),
        ({"activation": "gelu"}, "activation='gelu'"),
        ({"lr_schedule": "cosine"}, "lr_schedule='cosine'"),
        ({"normalizer_until": 0}, "normalizer_until=0"),
    ],
)
def test_config_validate_names_the_bad_value(changes, message):
    with pytest.raises(ValueError, match=message.replace("*", r"\*")):
        dataclasses.replace(TINY, **changes).validate()


def test_hyper_validate():
    ppo_config.PPOHyper().validate()
    with pytest.raises(ValueError, match="gamma"):
        ppo_config.PPOHyper(gamma=1.5).validate()


# ------------------------------------------------------------------------------------------
# Probe envs
# ------------------------------------------------------------------------------------------


def test_probe_constant_reward_terminal_value_is_one():
    config = dataclasses.replace(TINY, lr_schedule="fixed")
    _, m = _train(ct.constant_reward_task(1, terminate=True), config)
    np.testing.assert_allclose(m["train/value_mean"][-1], 1.0, atol=0.05)
    np.testing.assert_allclose(m["train/learning_rate"], 1e-3)  # "fixed" keeps it


def test_probe_constant_reward_truncated_value_bootstraps():
    """Cut by a time limit every 5 steps: V -> 1/(1-gamma) = 10, not the ~2.6 a learner that
    treated the time limit as terminal would find."""
    state, m = _train(ct.constant_reward_task(5, terminate=False), TINY, ppo_config.PPOHyper(gamma=0.9))
    np.testing.assert_allclose(m["train/value_mean"][-1], 10.0, rtol=0.03)
    # Adaptive KL: the policy barely moves (no advantage signal), so lr grows to max_lr.
    np.testing.assert_allclose(m["train/learning_rate"][-1], 1e-2, rtol=1e-5)
    # Episode trackers: every finished episode has return 5 and length 5.
    np.testing.assert_allclose(m["episode/return"], 5.0)
    np.testing.assert_allclose(m["episode/length"], 5.0)
    # All envs start together: 25 rollouts of 8 steps end 200 / 5 = 40 episodes per env.
    assert np.sum(m["episode/count"]) == 40 * TINY.num_envs
    assert int(state.iteration) == 25 and int(state.env_steps) == 25 * TINY.batch_size


def test_critic_warmup_holds_the_actor_and_the_learning_rate():
    task = ct.best_action_task(action_size=2)
    config = dataclasses.replace(TINY, critic_warmup_iterations=2)
    init, train_step = ppo.make_train_step(task.reset, task.step, config, task.action_size)
    step = jax.jit(train_step)
    states = [init(jax.random.PRNGKey(0))]
    for _ in range(3):
        states.append(step(states[-1])[0])
    leaves = [jax.tree.leaves(s.params) for s in states]
    n_actor = len(jax.tree.leaves(states[0].params.actor))
    lrs = [float(s.opt_state.hyperparams["learning_rate"]) for s in states]
    for k in (1, 2):  # the warm-up: the actor and the rate as they were, the critic trained
        assert all(np.array_equal(a, b) for a, b in zip(leaves[k][:n_actor], leaves[0]))
        assert not any(np.array_equal(a, b) for a, b in zip(leaves[k][n_actor:],
                                                             leaves[k - 1][n_actor:]))
        assert lrs[k] == lrs[0]
    assert not any(np.array_equal(a, b) for a, b in zip(leaves[3][:n_actor], leaves[2]))
    assert lrs[3] != lrs[0]  # the KL rule acts again (no KL in the warm-up: it would grow)


def test_env_step_counter_saturates_instead_of_wrapping():
    task = ct.constant_reward_task(1, terminate=True)
    init, train_step = ppo.make_train_step(task.reset, task.step, TINY, task.action_size)
    state = init(jax.random.PRNGKey(0)).replace(env_steps=jnp.asarray(2**31 - 100, jnp.int32))
    state, _ = ppo.make_train_chunk(train_step, 2)(state)  # 2 x 128 steps would pass 2^31
    assert int(state.env_steps) == 2**31 - 1 and int(state.iteration) == 2


def test_probe_best_action_policy_mean_picks_it():
    task = ct.best_action_task(action_size=2)
    config = dataclasses.replace(TINY, actor_hidden_sizes=(32, 32), critic_hidden_sizes=(32, 32))
    # 200 iterations: after 100 the worst grid point still missed by 0.08-0.14 over seeds
    # 0-3 (flax 0.12.8, optax 0.2.9), after 200 by 0.03-0.07, the mean error 0.01-0.02.
    state, _ = _train(task, config, num_chunks=8)
    policy = jax.jit(actor_critic.make_policy(config, nets.env_sizes(task.reset, 2)),
                     static_argnums=4)
    grid = jnp.stack(jnp.meshgrid(*[jnp.linspace(-0.9, 0.9, 5)] * 2), -1).reshape(-1, 2)
    obs = jax.vmap(task.reset)(jax.random.split(jax.random.PRNGKey(1), 25)).obs
    obs = obs.replace(policy=grid, critic=grid)
    action = policy(state.params, state.normalizer, obs, None, True)
    np.testing.assert_allclose(action, 0.5 * grid, atol=0.1)


# ------------------------------------------------------------------------------------------
# Continuous control: point-mass reaching
# ------------------------------------------------------------------------------------------

POINT_MASS_THRESHOLD = 80.0  # of at most 100; zero action scores 19, N(0, 1) actions 12


def test_point_mass_reaching_is_learned_on_cpu():
    # Speed is measured, not asserted: `benchmarks/ppo_vs_brax.py` times PPO on this task.
    task = ct.point_mass_task(episode_length=100)
    config = ppo_config.PPOConfig(
        num_envs=64,
        unroll_length=32,
        num_minibatches=4,
        num_epochs=5,
        actor_hidden_sizes=(64, 64),
        critic_hidden_sizes=(64, 64),
    )
    _, m = _train(task, config, num_chunks=6, chunk_len=10)
    final_return = float(np.nanmean(m["episode/return"][-3:]))
    assert final_return > POINT_MASS_THRESHOLD, (
        f"point mass: return {final_return:.1f} after {60 * config.batch_size} steps")


# ------------------------------------------------------------------------------------------
# Jit hygiene, determinism, vmapped seeds
# ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def point_mass_step():
    task = ct.point_mass_task(episode_length=20)
    config = dataclasses.replace(TINY, normalizer_until=200)
    init, train_step = ppo.make_train_step(task.reset, task.step, config, task.action_size)
    return task, config, init, train_step


def test_train_step_compiles_once(point_mass_step):
    _, config, init, train_step = point_mass_step
    traces = []

    def counted(state):
        traces.append(1)
        return train_step(state)

    chunk = ppo.make_train_chunk(counted, 2)
    state = init(jax.random.PRNGKey(0))
    for _ in range(3):
        state, metrics = chunk(state)
    assert len(traces) == 1
    assert int(state.iteration) == 6 and int(state.env_steps) == 6 * config.batch_size
    assert all(np.all(np.isfinite(v)) for k, v in metrics.items() if not k.startswith("episode"))
    # normalizer_until=200 froze both statistics after the second rollout (2 * 128 samples).
    assert int(state.normalizer.policy.count) == 256 == int(state.normalizer.critic.count)


def test_same_seed_same_metrics(point_mass_step):
    _, _, init, train_step = point_mass_step
    chunk = ppo.make_train_chunk(train_step, 3)
    (s1, m1), (s2, m2) = (chunk(init(jax.random.PRNGKey(7))) for _ in range(2))
    jax.tree.map(np.testing.assert_array_equal, jax.device_get(m1), jax.device_get(m2))
    jax.tree.map(np.testing.assert_array_equal, s1.params, s2.params)
    _, m3 = chunk(init(jax.random.PRNGKey(8)))
    assert m3["train/policy_loss"][-1] != m1["train/policy_loss"][-1]


def test_vmapped_seeds_equal_separate_runs(point_mass_step):
    _, _, init, train_step = point_mass_step
    keys = jax.random.split(jax.random.PRNGKey(3), 3)
    hypers = ppo_config.batch_hyper(ppo_config.PPOHyper(entropy_coef=jnp.array([0.0, 0.01, 0.02])), 3)
    batched = jax.vmap(init)(keys, hypers)
    batched, mb = ppo.make_train_chunk(jax.vmap(train_step), 2)(batched)
    single_chunk = ppo.make_train_chunk(train_step, 2)
    for i in range(3):
        pick = lambda tree, i=i: jax.tree.map(lambda x: x[i], tree)
        state, m = single_chunk(init(keys[i], pick(hypers)))
        for k in ("train/policy_loss", "train/value_loss", "train/kl", "env/distance"):
            np.testing.assert_allclose(mb[k][:, i], m[k], rtol=2e-4, atol=1e-6)
        close = lambda a, b: np.testing.assert_allclose(a, b, rtol=2e-4, atol=1e-5)
        jax.tree.map(close, pick(batched.params), state.params)


# ------------------------------------------------------------------------------------------
# Policy export and networks
# ------------------------------------------------------------------------------------------


def test_make_policy_applies_normalizer_and_matches_training_distribution(point_mass_step):
    task, config, init, train_step = point_mass_step
    state, _ = ppo.make_train_chunk(train_step, 2)(init(jax.random.PRNGKey(0)))
    sizes = nets.env_sizes(task.reset, task.action_size)
    assert (sizes.policy, sizes.critic, sizes.action) == (6, 7, 2)
    policy = jax.jit(actor_critic.make_policy(config, sizes), static_argnames="deterministic")
    obs = state.env_state.obs  # [B, ...]
    mean = policy(state.params.actor, state.normalizer, obs, None, deterministic=True)
    actor = actor_critic.make_networks(config, sizes).actor
    obs_n = obs.replace(
        policy=(obs.policy - state.normalizer.policy.mean) / (state.normalizer.policy.std + 1e-2)
    )
    _, (ref_mean, _) = actor.apply(state.params.actor, actor.init_carry((16,)), obs_n)
    np.testing.assert_allclose(mean, ref_mean, rtol=1e-5, atol=1e-6)
    sample = policy(state.params, state.normalizer, obs, jax.random.PRNGKey(0), deterministic=False)
    assert sample.shape == (16, 2) and not np.allclose(sample, mean)
    # Raw Gaussian (rsl_rl): samples are not squashed into [-1, 1].
    wide = nets.gaussian_sample(jax.random.PRNGKey(1), jnp.zeros((4096, 2)), jnp.ones((4096, 2)))
    assert float(jnp.max(jnp.abs(wide))) > 1.0


def test_gaussian_helpers_and_initial_std():
    actor = nets.make_mlp_actor(3, (8,), init_std=1.0)
    obs = ct.point_mass_task().reset(jax.random.PRNGKey(0)).obs
    params = actor.init(jax.random.PRNGKey(0), obs.replace(policy=jnp.zeros(5)))
    _, (mean, std) = actor.apply(params, actor.init_carry(()), obs.replace(policy=jnp.ones(5)))
    np.testing.assert_allclose(std, 1.0)
    assert float(jnp.max(jnp.abs(mean))) < 0.1  # 0.01-gain head: near-zero first mean
    dependent = nets.make_mlp_actor(3, (8,), init_std=0.5, std_mode="state_dependent")
    _, (_, std) = dependent.apply(
        dependent.init(jax.random.PRNGKey(0), obs), dependent.init_carry(()), obs
    )
    np.testing.assert_allclose(std, 0.5, rtol=0.05)
    m0, s0, m1, s1 = jnp.array([0.3]), jnp.array([0.5]), jnp.array([-0.2]), jnp.array([1.5])
    kl_ref = np.log(1.5 / 0.5) + (0.25 + 0.25) / (2 * 2.25) - 0.5
    np.testing.assert_allclose(nets.gaussian_kl(m0, s0, m1, s1), kl_ref, rtol=1e-6)
    np.testing.assert_allclose(nets.gaussian_kl(m0, s0, m0, s0), 0.0, atol=1e-7)
    x = jnp.array([0.7])
    lp_ref = -0.5 * ((0.7 - 0.3) / 0.5) ** 2 - np.log(0.5) - 0.5 * np.log(2 * np.pi)
    np.testing.assert_allclose(nets.gaussian_log_prob(m0, s0, x), lp_ref, rtol=1e-6)


def test_task_auto_reset_keeps_final_obs():
    task = ct.point_mass_task(episode_length=3)
    state = task.reset(jax.random.PRNGKey(0))
    step = jax.jit(task.step)
    for t in range(3):
        state = step(state, jnp.zeros(2))
    assert bool(state.truncated) and not bool(state.terminated)
    assert int(state.time) == 0  # reset to a new episode...
    assert not np.allclose(state.obs.policy, state.final_obs.policy)  # ...after the last obs
    np.testing.assert_allclose(
        state.final_obs.critic[-1], 0.0, atol=1e-6
    )  # no time left in the old one
