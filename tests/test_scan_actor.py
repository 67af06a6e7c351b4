"""The privileged-scan actor (`ppo.actor_input=privileged_scan`, experiment=scan_table2): it
reads obs.critic[..., :235], its mirror, its export (numpy and JAX runtimes), the numpy height
scan of C MuJoCo against the JAX env's, warm starts, a CLI run whose file is a
vision_distill teacher and plays in C MuJoCo, and the bad inputs."""

import dataclasses
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from policy_files import params_only_state, resolved_stub, rewrite_policy

from catwalk_jax import networks as nets
from catwalk_jax import terrain as terrain_lib
from catwalk_jax import env as env_lib
from catwalk_jax import train
from catwalk_jax.deploy import height_scan, mujoco_sim, play, policy_format
from catwalk_jax.deploy import policy as deploy
from catwalk_jax.deploy import policy_file
from catwalk_jax.deploy.terrain_rays import HeightGrid
from catwalk_jax.evaluate import jax_policy
from catwalk_jax.go1 import build as env_build
from catwalk_jax.go1 import env_types, sensing
from catwalk_jax.go1 import symmetry as go1_symmetry
from catwalk_jax.rl import actor_critic, distill, losses, ppo_config
from catwalk_jax.rl import normalization as norm
from catwalk_jax.rl import symmetry as symmetry_ppo
from catwalk_jax.rl.contract import Observation
from catwalk_jax.training import config as config_lib
from catwalk_jax.training import teacher as teacher_lib
from catwalk_jax.training import trainer as trainer_lib
from catwalk_jax.training import warm_start

SCAN = ppo_config.PPOConfig(actor_input="privileged_scan", actor_hidden_sizes=(32, 16),
                            critic_hidden_sizes=(16,))  # fmt: skip
PREFIX = ppo_config.PRIVILEGED_SCAN_SIZE
SCAN_TINY = [
    "experiment=scan_table2", "ppo.num_envs=4", "ppo.unroll_length=4", "ppo.num_minibatches=2",
    "ppo.num_epochs=1", "ppo.actor_hidden_sizes=[32,32]", "ppo.critic_hidden_sizes=[32,32]",
    "terrain.tile_size=2.0", "terrain.platform_size=1.0", "terrain.cell_size=0.1",
    "terrain.border=1.0", "terrain.num_levels=1", "terrain.num_cols=2", "chunk_iterations=1",
    "checkpoint_every=1", "progress=false", "tensorboard=false",
]  # fmt: skip
SHIPPED_BLIND = "catwalk_jax/policies/blind_table2_gait_swing.npz"


def _obs(rng, n: int, critic_size: int = PREFIX) -> Observation:
    """Raw observations [n]: proprioception around 0, the scan around 0.3 m."""
    critic = rng.normal(0.0, 1.0, (n, critic_size))
    critic[:, 48:PREFIX] = rng.normal(0.3, 0.1, (n, PREFIX - 48))
    return Observation(policy=jnp.asarray(rng.normal(0.0, 1.0, (n, 48)), jnp.float32),
                       critic=jnp.asarray(critic, jnp.float32), depth=jnp.zeros((n, 0)))


def _stats(x: np.ndarray) -> norm.RunningStats:
    x = np.asarray(x)
    return norm.RunningStats(mean=jnp.asarray(x.mean(0)), var=jnp.asarray(x.var(0)),
                             count=jnp.asarray(len(x), jnp.int32))  # fmt: skip


def _scan_actor(config=SCAN, critic_size=PREFIX, seed=0):
    """(networks, params perturbed off the near-zero init) of a privileged-scan actor-critic."""
    networks = actor_critic.make_networks(config, nets.EnvSizes(48, critic_size, 12))
    one = Observation(jnp.zeros(48), jnp.zeros(critic_size), jnp.zeros((0,)))
    ka, kc, kn = jax.random.split(jax.random.key(seed), 3)
    actor = networks.actor.init(ka, one)
    leaves, tree = jax.tree.flatten(actor)
    keys = jax.random.split(kn, len(leaves))
    actor = jax.tree.unflatten(tree, [x + 0.2 * jax.random.normal(k, x.shape)
                                      for x, k in zip(leaves, keys)])  # fmt: skip
    return networks, losses.ActorCriticParams(actor, networks.critic.init(kc, one))


def test_the_prefix_is_the_go1s_proprioception_and_scan_a_teacher_reads():
    assert PREFIX == env_types.POLICY_DIM + env_types.NUM_SCAN == 235
    assert PREFIX in teacher_lib.ALLOWED_OBS
    assert SCAN.actor_critic_prefix == PREFIX and ppo_config.PPOConfig().actor_critic_prefix == 0


def test_the_actor_reads_the_privileged_prefix_not_the_noisy_policy_field():
    rng = np.random.default_rng(0)
    networks, params = _scan_actor(critic_size=312)  # with the privileged extras
    obs = _obs(rng, 16, critic_size=312)

    def mean(o):
        return np.asarray(networks.actor.apply(params.actor, jnp.zeros((16, 0)), o)[1][0])

    base = mean(obs)
    other_noise = obs.replace(policy=obs.policy + 0.5)
    other_extras = obs.replace(critic=obs.critic.at[:, PREFIX:].add(1.0))
    other_scan = obs.replace(critic=obs.critic.at[:, 48:PREFIX].add(0.2))
    other_proprio = obs.replace(critic=obs.critic.at[:, :48].add(0.2))
    np.testing.assert_array_equal(mean(other_noise), base)
    np.testing.assert_array_equal(mean(other_extras), base)
    assert np.abs(mean(other_scan) - base).max() > 1e-3
    assert np.abs(mean(other_proprio) - base).max() > 1e-3
    # The policy normalizes the prefix with the critic's statistics (what an export stores).
    normalizer = norm.ObsNormalizer(policy=_stats(obs.policy), critic=_stats(obs.critic))
    policy_fn = actor_critic.make_policy(SCAN, nets.EnvSizes(48, 312, 12), networks)
    got = np.asarray(policy_fn(params, normalizer, obs, None, deterministic=True))
    stats = actor_critic.actor_input_stats(SCAN, normalizer)
    assert stats.mean.shape == (PREFIX,)
    x = (obs.critic[:, :PREFIX] - stats.mean) / (stats.std + SCAN.normalizer_eps)
    by_hand = Observation(policy=jnp.zeros((16, 48)), critic=x, depth=obs.depth)
    want = np.asarray(networks.actor.apply(params.actor, jnp.zeros((16, 0)), by_hand)[1][0])
    np.testing.assert_allclose(got, want, atol=1e-6)


@pytest.mark.parametrize("augment", [False, True])
def test_the_mirror_of_a_scan_actor_transition_is_consistent(augment):
    mirror = go1_symmetry.go1_mirror()
    rng = np.random.default_rng(1)
    n = 32
    obs = _obs(rng, n, critic_size=312)
    action = jnp.asarray(rng.normal(size=(n, 12)), jnp.float32)
    zeros = jnp.zeros((n,))
    batch = losses.Transition(obs, jnp.zeros((n, 0)), action, zeros, jnp.zeros((n, 12)),
                              jnp.ones((n, 12)), zeros, zeros, zeros, zeros.astype(bool),
                              zeros.astype(bool))  # fmt: skip
    doubled, _, _ = symmetry_ppo.augment(batch, zeros, zeros, mirror)
    # The mirrored copy's actor input is the 235-d mirror (48-d map | scan y-flip) of the
    # original's: the prefix of the mirrored privileged observation.
    first, second = doubled.obs.critic[:n, :PREFIX], doubled.obs.critic[n:, :PREFIX]
    np.testing.assert_array_equal(second, go1_symmetry.mirror_critic_obs(first))
    np.testing.assert_array_equal(doubled.action[n:], go1_symmetry.mirror_actions(action))
    # A mirror-equivariant scan actor has no mirror loss under symmetric statistics; a plain
    # one has.
    config = dataclasses.replace(SCAN, symmetry_augment=augment)
    networks, params = _scan_actor(config, critic_size=312)
    pooled = symmetry_ppo.with_mirrored(obs, mirror)
    normalizer = norm.ObsNormalizer(policy=_stats(pooled.policy), critic=_stats(pooled.critic))
    base = networks.actor

    def symmetric(p, carry, o):
        _, (m1, std) = base.apply(p, carry, o)
        _, (m2, _) = base.apply(p, carry, mirror.obs(o))
        return carry, (0.5 * (m1 + mirror.action(m2)), std)

    hyper = ppo_config.PPOHyper(mirror_loss_coef=1.0)
    loss = {}
    for name, actor in (("plain", base), ("symmetric", dataclasses.replace(base, apply=symmetric))):
        nets_ = dataclasses.replace(networks, actor=actor)
        _, metrics = losses.ppo_loss(params, normalizer, batch, zeros, zeros, hyper, nets_, config,
                                     None, mirror)  # fmt: skip
        loss[name] = float(metrics["mirror_loss"])
    assert loss["symmetric"] < 1e-10 < 1e-4 < loss["plain"], loss


def _export_scan(path, seed=0, env_cfg=None):
    """A random scan actor exported as training exports it: (path, params, normalizer)."""
    rng = np.random.default_rng(seed)
    networks, params = _scan_actor(seed=seed)
    obs = _obs(rng, 512)
    normalizer = norm.ObsNormalizer(policy=_stats(obs.policy), critic=_stats(obs.critic))
    stats = actor_critic.actor_input_stats(SCAN, normalizer)
    policy_file.export_policy(str(path), params.actor, stats, env_cfg or env_types.EnvConfig(),
                              SCAN, {"experiment": "unit", "iterations": 3})  # fmt: skip
    return str(path), networks, params, normalizer


def test_the_export_records_the_input_and_both_runtimes_act_as_the_jax_actor(tmp_path):
    path, networks, params, normalizer = _export_scan(tmp_path / "scan.npz")
    policy = deploy.Policy.load(path)
    meta = policy.meta
    assert policy.obs_size == PREFIX and meta["actor_input"] == "privileged_scan"
    assert sum(e["size"] for e in meta["obs_layout"]) == PREFIX
    assert meta["obs_layout"][-1]["name"] == "height_scan"
    assert len(meta["scan_x"]) * len(meta["scan_y"]) == env_types.NUM_SCAN
    assert meta["scan_clip"] == list(env_types.EnvConfig().scan_clip)
    obs = _obs(np.random.default_rng(2), 64)
    policy_fn = actor_critic.make_policy(SCAN, nets.EnvSizes(48, PREFIX, 12), networks)
    want = np.asarray(policy_fn(params, normalizer, obs, None, deterministic=True))
    got = policy.act(np.asarray(obs.critic))
    assert np.abs(got - want).max() < 1e-5 < np.abs(want).max()
    # The JAX evaluation's runtime and a distill teacher feed the file the same prefix of an
    # env Observation (here with the privileged extras after it).
    with_extras = obs.replace(critic=jnp.concatenate([obs.critic, jnp.ones((64, 77))], -1))
    jp = jax_policy.load_policy(path)
    _, got_jax = jax_policy.policy_step(jp.activation, None, jp.params, (), with_extras)
    assert np.abs(np.asarray(got_jax) - want).max() < 1e-5
    teacher = teacher_lib.load(path, env_types.EnvConfig(), batch_size=16)
    assert teacher.obs_size == PREFIX
    labels = np.asarray(distill.teacher_action(teacher, with_extras.critic))
    assert np.abs(labels - want).max() < 1e-5


def test_files_whose_input_does_not_add_up_are_refused(tmp_path):
    path, *_ = _export_scan(tmp_path / "scan.npz")
    cases = [
        (lambda m: m.update(actor_input="bogus"), "actor_input 'bogus'; this catwalk_jax reads "
         "policy, privileged_scan"),
        (lambda m: m.pop("scan_clip"), "metadata lacks scan_clip"),
        (lambda m: m.update(scan_y=[0.0]), "obs_layout gives 235 ending in a 17-point scan"),
    ]
    for i, (change, needle) in enumerate(cases):
        bad = rewrite_policy(path, tmp_path / f"bad{i}.npz", meta_change=change)
        with pytest.raises(policy_format.PolicyFileError) as err:
            deploy.Policy.load(bad)
        assert needle in str(err.value) and "\n" not in str(err.value), str(err.value)


def _fresh(config):
    _, params = _scan_actor(config, seed=9)
    return params_only_state(params, norm.init_obs_normalizer(48, PREFIX))


def _export_blind(path, seed=1):
    """A random 48-input actor of SCAN's sizes, exported as training exports it: (path, policy)."""
    blind_cfg = dataclasses.replace(SCAN, actor_input="policy")
    networks, params = _scan_actor(blind_cfg, seed=seed)
    obs = _obs(np.random.default_rng(seed), 512)
    policy_file.export_policy(str(path), params.actor, _stats(obs.policy), env_types.EnvConfig(),
                              blind_cfg, {"experiment": "unit", "iterations": 3})  # fmt: skip
    return str(path), deploy.Policy.load(str(path))


def _act(merged, obs):
    policy_fn = actor_critic.make_policy(SCAN, nets.EnvSizes(48, PREFIX, 12))
    return np.asarray(policy_fn(merged.params, merged.normalizer, obs, None, deterministic=True))


def test_a_blind_file_starts_the_scan_actor_blind_to_the_scan(tmp_path):
    path, blind = _export_blind(tmp_path / "blind.npz")
    fresh = _fresh(SCAN)
    start = warm_start.read_policy_file(path, fresh, resolved_stub(SCAN))
    assert any("scan inputs start at zero weight" in n for n in start.notes), start.notes
    merged = warm_start.merge_policy_file(fresh, start)
    obs = _obs(np.random.default_rng(4), 32)
    got = _act(merged, obs)
    # The file's actions on the clean proprioception, whatever the scan says ...
    want = blind.act(np.asarray(obs.critic[:, :48]))
    assert np.abs(got - want).max() < 1e-5 < np.abs(want).max()
    other = obs.replace(critic=obs.critic.at[:, 48:].set(-obs.critic[:, 48:]))
    np.testing.assert_allclose(_act(merged, other), got, atol=1e-6)
    # ... and the scan's rows still receive a gradient.
    grads = jax.grad(_act_sum)(merged.params, merged.normalizer, obs)
    kernel = grads.actor["params"]["MLP_0"]["Dense_0"]["kernel"]
    assert float(jnp.abs(kernel[48:]).max()) > 0.0
    np.testing.assert_array_equal(merged.normalizer.critic.mean[48:], 0.0)
    np.testing.assert_array_equal(merged.normalizer.critic.var[48:], 1.0)


def _act_sum(params, normalizer, obs):
    policy_fn = actor_critic.make_policy(SCAN, nets.EnvSizes(48, PREFIX, 12))
    return jnp.sum(policy_fn(params, normalizer, obs, None, deterministic=True))


def test_a_scan_file_starts_the_scan_actor_and_is_refused_by_a_blind_one(tmp_path):
    fresh = _fresh(SCAN)
    path, networks, params, normalizer = _export_scan(tmp_path / "scan.npz")
    start = warm_start.read_policy_file(path, fresh, resolved_stub(SCAN))
    merged = warm_start.merge_policy_file(fresh, start)
    np.testing.assert_array_equal(merged.normalizer.policy.mean, fresh.normalizer.policy.mean)
    np.testing.assert_allclose(merged.normalizer.critic.mean, normalizer.critic.mean[:PREFIX],
                               atol=1e-6)  # fmt: skip
    obs = _obs(np.random.default_rng(3), 32)
    want = deploy.Policy.load(path).act(np.asarray(obs.critic))
    assert np.abs(_act(merged, obs) - want).max() < 1e-5
    # Into a 48-input actor: refused (the scan's weights have nowhere to go).
    blind_cfg = dataclasses.replace(SCAN, actor_input="policy")
    with pytest.raises(warm_start.WarmStartError) as err:
        warm_start.read_policy_file(path, fresh, resolved_stub(blind_cfg))
    msg = str(err.value)
    assert "\n" not in msg and "actor_input=privileged_scan" in msg, msg


@pytest.fixture(scope="module")
def stairs_env():
    """A small Table II map (stairs up and down within the scan's reach of the spawn)."""
    tcfg = terrain_lib.preset("table2", tile_size=2.0, platform_size=0.6, cell_size=0.05,
                              border=1.0, num_levels=2)  # fmt: skip
    return env_build.make_env(env_types.EnvConfig(), tcfg, jax.random.key(0))


def test_the_numpy_scan_equals_the_jax_scan_on_stairs(stairs_env):
    env = stairs_env
    grid = HeightGrid.from_model(env.mj_model, env.static.ids.terrain_geom)
    names = terrain_lib.column_names(env.terrain_cfg)
    origins = np.asarray(env.terrain.origins)
    rng = np.random.default_rng(4)
    n = 64
    cols = rng.choice([c for c, t in enumerate(names) if t.startswith("stairs")], n)
    xy = origins[rng.integers(0, 2, n), cols, :2] + rng.uniform(-0.9, 0.9, (n, 2))
    z = rng.uniform(0.0, 0.6, n)
    yaw, roll = rng.uniform(-np.pi, np.pi, n), rng.uniform(-0.3, 0.3, n)
    quat = np.stack([np.cos(yaw / 2) * np.cos(roll / 2), np.cos(yaw / 2) * np.sin(roll / 2),
                     np.sin(yaw / 2) * np.sin(roll / 2), np.sin(yaw / 2) * np.cos(roll / 2)], -1)
    qpos = np.concatenate([xy, z[:, None], quat], -1)  # base xyz, quaternion (yaw then roll)
    lo, hi = env.cfg.scan_clip

    @jax.jit
    def jax_scan(q):  # go1/observation.ground_scan + observe's clip
        yaw_j = sensing.quat_to_rpy(q[3:7])[2]
        return jnp.clip(q[2] - terrain_lib.elevation_scan(env.terrain, q[:3], yaw_j), lo, hi)

    meta = {"scan_x": list(terrain_lib.SCAN_X), "scan_y": list(terrain_lib.SCAN_Y),
            "scan_clip": [lo, hi]}  # fmt: skip
    want = np.asarray(jax.vmap(jax_scan)(jnp.asarray(qpos, jnp.float32)))
    got = np.stack([height_scan.height_scan(meta, grid, q) for q in qpos])
    assert got.shape == (n, env_types.NUM_SCAN)
    assert np.ptp(got, axis=1).max() > 0.1  # the scans see steps
    err = np.abs(got - want).max()
    print(f"max |numpy scan - jax scan| on stairs: {err:.2e} m")
    assert err < 1e-4


def test_the_c_mujoco_observation_equals_the_envs_privileged_prefix(stairs_env, tmp_path):
    env = stairs_env
    grid = HeightGrid.from_model(env.mj_model, env.static.ids.terrain_geom)
    params = env_build.evaluation_params(env.params)
    names = terrain_lib.column_names(env.terrain_cfg)
    reset = jax.jit(env_lib.reset)
    path, *_ = _export_scan(tmp_path / "scan.npz")
    meta = {**deploy.Policy.load(path).meta, "obs_clip": float(env.cfg.obs_clip)}
    for i, col in enumerate(c for c, t in enumerate(names) if t.startswith("stairs")):
        if i == 2:
            break
        s = reset(params, jax.random.key(i), column=jnp.int32(col), level=jnp.int32(1))
        qpos, qvel = np.asarray(s.data.qpos), np.asarray(s.data.qvel)
        got = mujoco_sim.observation(meta, qpos, qvel, np.asarray(s.command),
                                     np.asarray(s.last_action), grid)
        want = np.asarray(s.obs.critic[:PREFIX])
        assert got.shape == (PREFIX,) and np.ptp(want[48:]) > 0.05
        assert np.abs(got - want).max() < 1e-4, np.abs(got - want).max()


@pytest.fixture(scope="module")
def scan_run(tmp_path_factory):
    """experiment=scan_table2 at a handful of envs, 2 iterations, through the CLI."""
    out = str(tmp_path_factory.mktemp("scan") / "run")
    assert train.main(SCAN_TINY + ["iterations=2", f"out_dir={out}"]) == 0
    return out


def test_a_cli_run_exports_a_235_input_teacher_that_acts_as_its_learner(scan_run):
    path = os.path.join(scan_run, "policy.npz")
    policy = deploy.Policy.load(path)
    assert policy.meta["obs_size"] == PREFIX and policy.meta["actor_input"] == "privileged_scan"
    assert policy.meta["experiment"] == "scan_table2"
    resolved = config_lib.resolve(config_lib.compose(SCAN_TINY + ["iterations=2"]))
    assert teacher_lib.read(path, resolved.env).obs_size == PREFIX
    trainer = trainer_lib.build(resolved)
    abstract = jax.eval_shape(trainer.init, jax.random.PRNGKey(resolved.train.seed))
    learned = warm_start.restore(scan_run, abstract)
    obs = _obs(np.random.default_rng(5), 32)
    obs = obs.replace(critic=learned.normalizer.critic.mean + 0.5 * obs.critic)
    want = np.asarray(trainer.policy_fn(learned.params, learned.normalizer, obs, None, True))
    got = policy.act(np.asarray(obs.critic))
    assert np.abs(got - want).max() < 1e-5


def test_the_run_plays_in_c_mujoco_and_continues_from_its_file(scan_run, tmp_path):
    path = os.path.join(scan_run, "policy.npz")
    out = tmp_path / "play"
    assert play.main([f"policy={path}", "terrain=flat", "seconds=1", f"out={out}",
                      "video=false"]) == 0  # fmt: skip
    assert json.loads((out / "metrics.json").read_text())["control_steps"] == 50
    more = tmp_path / "more"
    assert train.main(SCAN_TINY + ["iterations=1", f"init_from={path}", f"out_dir={more}"]) == 0


@pytest.mark.parametrize("args,needle", [
    (["experiment=smoke", "ppo.actor_input=bogus"],
     "ppo.actor_input='bogus' is not one of ('policy', 'privileged_scan')"),
    (["experiment=vision_rough", "ppo.actor_input=privileged_scan"],
     "allowed with ppo.vision: 'policy'"),
    (SCAN_TINY + [f"init_from={SHIPPED_BLIND}"],
     "MLP_0/Dense_3/kernel is not in this config's actor"),
])  # fmt: skip
def test_bad_input_is_one_line_exit_2_and_writes_nothing(args, needle, tmp_path, capsys):
    out = tmp_path / "never"
    assert train.main(args + [f"out_dir={out}"]) == train.EXIT_USAGE
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and needle in err[0], err
    assert not out.exists()
