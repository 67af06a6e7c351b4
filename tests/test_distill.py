"""Teacher-student distillation (experiment=vision_distill, dagger.py): the teacher's labels
against its numpy policy, who drives the env for each beta, the supervised loss, the CLI run
with its exported student and continuation, and every bad input. Tiny shapes (a GRU of 8, an
8x6 camera, 4 envs x 4 steps); one rollout compile is shared by the rollout tests."""

import dataclasses
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from catwalk_jax import dagger, train
from catwalk_jax import env as env_lib
from catwalk_jax import networks as nets
from catwalk_jax.deploy import policy as deploy
from catwalk_jax.deploy import policy_file
from catwalk_jax.go1 import env_types
from catwalk_jax.rl import distill, losses
from catwalk_jax.rl import normalization as norm
from catwalk_jax.rl import ppo_config
from catwalk_jax.rl.contract import Observation
from catwalk_jax.training import config as config_lib
from catwalk_jax.training import teacher as teacher_lib
from catwalk_jax.training import trainer as trainer_lib
from catwalk_jax.vision import networks as nv

TINY = [
    "experiment=vision_distill", "ppo.num_envs=4", "ppo.num_minibatches=2", "ppo.num_epochs=2",
    "ppo.unroll_length=4", "ppo.vision.conv_channels=[4]", "ppo.vision.conv_kernels=[3]",
    "ppo.vision.conv_strides=[2]", "ppo.vision.encoder_hidden_sizes=[8]",
    "ppo.vision.latent_size=4", "ppo.vision.gru_size=8", "ppo.vision.head_hidden_sizes=[8]",
    "ppo.vision.estimator_hidden_sizes=[8]", "env.depth.width=8", "env.depth.height=6",
    "env.depth.march_steps=4", "env.depth.refine_steps=1", "terrain.tile_size=2.0",
    "terrain.platform_size=1.0", "terrain.cell_size=0.1", "terrain.border=2.0",
    "terrain.num_levels=1", "terrain.num_cols=2", "distill.beta_iterations=4",
    "progress=false", "tensorboard=false",
]  # fmt: skip
TEACHER_PPO = ppo_config.PPOConfig(actor_hidden_sizes=(16, 16))
SHIPPED_TEACHER = "catwalk_jax/policies/blind_table2_gait_swing.npz"


def _export_mlp(path, obs_size, env_cfg=None, seed=0):
    """A random feed-forward policy file reading `obs_size` observations, normalized with the
    shipped teacher's proprio statistics (and a 0.3 +- 0.1 m scan), so its actions are O(1)."""
    actor = nets.make_mlp_actor(12, TEACHER_PPO.actor_hidden_sizes, "elu")
    k_init, k_noise = jax.random.split(jax.random.key(seed))
    params = actor.init(k_init, Observation(jnp.zeros(obs_size), jnp.zeros(obs_size),
                                            jnp.zeros((0,))))  # fmt: skip
    leaves, tree = jax.tree.flatten(params)
    keys = jax.random.split(k_noise, len(leaves))
    params = jax.tree.unflatten(tree, [x + 0.1 * jax.random.normal(k, x.shape)
                                       for x, k in zip(leaves, keys)])  # fmt: skip
    shipped = deploy.Policy.load(config_lib.locate(SHIPPED_TEACHER))
    mean = np.full(obs_size, 0.3, np.float32)
    std = np.full(obs_size, 0.1, np.float32)
    n = min(obs_size, 48)
    mean[:n], std[:n] = shipped.obs_mean[:n], shipped.obs_std[:n]
    stats = norm.RunningStats(mean=jnp.asarray(mean), var=jnp.asarray(np.square(std)),
                              count=jnp.asarray(100, jnp.int32))  # fmt: skip
    policy_file.export_policy(str(path), params, stats, env_cfg or env_types.EnvConfig(),
                              TEACHER_PPO, {"experiment": "teacher", "iterations": 3})
    return str(path)


@pytest.fixture(scope="module")
def teachers(tmp_path_factory):
    root = tmp_path_factory.mktemp("teachers")
    return {
        "blind": _export_mlp(root / "blind.npz", 48),
        "scan": _export_mlp(root / "scan.npz", 235),
        "odd": _export_mlp(root / "odd.npz", 60),
        "scaled": _export_mlp(root / "scaled.npz", 48, env_types.EnvConfig(action_scale=0.5)),
    }


@pytest.fixture(scope="module")
def built(teachers):
    """(resolved, DistillSteps, teacher, jitted collect) of the tiny config, blind teacher."""
    overrides = TINY + [f"distill.teacher={teachers['blind']}"]
    resolved = config_lib.resolve(config_lib.compose(overrides))
    reset_fn, step_fn = env_lib.bind(trainer_lib.make_env(resolved))
    teacher = teacher_lib.load(teachers["blind"], resolved.env, resolved.ppo.batch_size)
    steps = dagger.make_distill_step(reset_fn, step_fn, resolved.ppo, resolved.distill, teacher, 12)
    return resolved, steps, teacher, jax.jit(steps.collect)


def test_labels_are_the_teacher_files_numpy_actions_on_the_privileged_obs(built, teachers):
    resolved, steps, _, collect = built
    state = steps.init(jax.random.key(0))
    _, traj, _ = collect(state, jnp.float32(0.0))
    critic = np.asarray(traj.obs.critic)
    assert traj.label.shape == (4, 4, 12) and critic.shape[-1] == 235
    want = deploy.Policy.load(teachers["blind"]).act(critic[..., :48])
    np.testing.assert_allclose(traj.label, want, atol=1e-4, rtol=1e-4)
    # A scan teacher reads the proprioception and the height scan, obs.critic[..., :235].
    scan = teacher_lib.load(teachers["scan"], resolved.env, 1)
    got = jax.jit(distill.teacher_action)(scan, critic)
    np.testing.assert_allclose(got, deploy.Policy.load(teachers["scan"]).act(critic), atol=1e-4,
                               rtol=1e-4)  # fmt: skip
    assert np.std(critic[..., 48:]) > 0  # the scan is not a constant: its weights matter


def test_beta_one_drives_the_env_with_the_teacher_and_beta_zero_with_the_student(built):
    _, steps, _, collect = built
    state = steps.init(jax.random.key(1))
    _, traj, stats = collect(state, jnp.float32(1.0))
    np.testing.assert_array_equal(traj.action, traj.label)
    assert np.all(np.asarray(stats["teacher_share"]) == 1.0)
    # The env received it: the next clean observation's previous action (entries 36:48).
    done = np.asarray(traj.terminated | traj.truncated)[:-1]
    prev = np.asarray(traj.obs.critic)[1:, :, 36:48]
    sent = np.clip(np.asarray(traj.action)[:-1], -10.0, 10.0)
    np.testing.assert_allclose(prev[~done], sent[~done], atol=1e-6)
    assert np.abs(sent).max() > 0.05  # the teacher's actions, not the default pose

    _, traj, stats = collect(state, jnp.float32(0.0))
    assert np.all(np.asarray(stats["teacher_share"]) == 0.0)
    assert np.abs(np.asarray(traj.action) - np.asarray(traj.label)).max() > 0.05
    # The student's own means: its fresh head (gain 0.01) gives small actions.
    assert np.abs(np.asarray(traj.action)).max() < 0.1


def test_beta_schedule_falls_linearly_to_zero():
    cfg = distill.DistillConfig(teacher="t.npz", beta=0.8, beta_iterations=4)
    got = [float(distill.beta_at(cfg, jnp.int32(i))) for i in range(7)]
    np.testing.assert_allclose(got, [0.8, 0.6, 0.4, 0.2, 0.0, 0.0, 0.0], atol=1e-6)
    constant = dataclasses.replace(cfg, beta_iterations=0)
    assert float(distill.beta_at(constant, jnp.int32(100))) == pytest.approx(0.8)


def test_loss_is_zero_on_the_students_own_actions_and_falls_on_the_teachers(built):
    resolved, steps, _, collect = built
    state = steps.init(jax.random.key(2))
    _, batch, _ = collect(state, jnp.float32(0.5))
    actor = nv.make_vision_actor(12, resolved.ppo.vision, True)
    hyper = ppo_config.PPOHyper(estimator_coef=0.0)
    normalizer = state.normalizer

    def loss(params, batch):
        return distill.distill_loss(params, normalizer, batch, hyper, actor, resolved.ppo)

    # Labelled by the student itself (its re-unrolled means), the loss and its gradient vanish:
    # the unroll reproduces the rollout's actions from the stored carries and resets.
    _, (means, _) = _unrolled(actor, state.params.actor, normalizer, batch, resolved.ppo)
    own = batch._replace(label=means)
    (value, _), grads = jax.value_and_grad(loss, has_aux=True)(state.params.actor, own)
    assert float(value) < 1e-12
    assert max(float(jnp.max(jnp.abs(g))) for g in jax.tree.leaves(grads)) < 1e-6

    # Labelled by the teacher: a few Adam steps on the fixed batch bring the loss down.
    opt = optax.adam(1e-2)
    params, opt_state = state.params.actor, opt.init(state.params.actor)

    @jax.jit
    def step(params, opt_state):
        (value, _), grads = jax.value_and_grad(loss, has_aux=True)(params, batch)
        updates, opt_state = opt.update(grads, opt_state, params)
        return optax.apply_updates(params, updates), opt_state, value

    values = []
    for _ in range(60):
        params, opt_state, value = step(params, opt_state)
        values.append(float(value))
    assert 0.01 < values[0] and values[-1] < 0.3 * values[0], values[::10]
    assert all(b <= a * 1.05 for a, b in zip(values[::10], values[10::10])), values[::10]


def _unrolled(actor, params, normalizer, batch, ppo_cfg):
    """The student's means re-unrolled over `batch` as distill_loss computes them."""
    obs = losses.normalize_obs(ppo_cfg, normalizer, batch.obs)
    done = batch.terminated | batch.truncated
    starts = jnp.concatenate([jnp.zeros_like(done[:1]), done[:-1]])
    first = jax.tree.map(lambda c: c[0], batch.carry)
    return nv.unroll(actor, params, first, obs, starts)


def test_student_starts_from_the_teachers_statistics(built, teachers):
    _, steps, teacher, _ = built
    state = steps.init(jax.random.key(3))
    policy = deploy.Policy.load(teachers["blind"])
    np.testing.assert_allclose(state.normalizer.policy.mean, policy.obs_mean, atol=1e-6)
    np.testing.assert_allclose(state.normalizer.policy.std, policy.obs_std, atol=1e-5)
    assert int(state.normalizer.policy.count) == int(teacher.obs_count) > 0
    assert state.params.critic is None


def _rows(run):
    with open(os.path.join(run, "metrics.jsonl")) as f:
        return [json.loads(line) for line in f]


def test_cli_trains_exports_a_recurrent_student_and_continues_it(teachers, tmp_path):
    run = str(tmp_path / "student")
    args = TINY + [f"distill.teacher={teachers['blind']}", "chunk_iterations=1"]
    assert train.main(args + ["iterations=2", f"out_dir={run}"]) == 0
    rows = _rows(run)
    assert [r["iteration"] for r in rows] == [1, 2]
    assert [r["train/beta"] for r in rows] == pytest.approx([1.0, 0.75])
    assert all(np.isfinite(r["train/action_loss"]) and r["train/teacher_share"] > 0.5
               for r in rows)  # fmt: skip
    policy = deploy.Policy.load(os.path.join(run, "policy.npz"))
    assert isinstance(policy, deploy.VisionPolicy) and policy.meta["recurrent"]
    assert policy.meta["experiment"] == "vision_distill"
    carry, action = policy.step(policy.initial_state(), np.zeros(48), np.full((6, 8), 1.0))
    assert action.shape == (12,) and np.all(np.isfinite(action))
    # A student goes on: from its run folder (the learner) and from its policy file.
    for source in (run, os.path.join(run, "policy.npz")):
        out = str(tmp_path / f"more{len(source)}")
        assert train.main(args + ["iterations=1", f"init_from={source}", f"out_dir={out}"]) == 0
        with open(os.path.join(out, "summary.json")) as f:
            assert json.load(f)["init_from"] == source


def test_vision_distill_trains_vision_roughs_student_in_vision_roughs_world():
    student, ppo_run = (config_lib.resolve(config_lib.compose([f"experiment={name}"]))
                        for name in ("vision_distill", "vision_rough"))
    assert student.env == ppo_run.env and student.terrain == ppo_run.terrain
    assert student.ppo.vision == ppo_run.ppo.vision and student.ppo.num_envs == ppo_run.ppo.num_envs
    assert ppo_run.distill is None and student.distill.beta == 1.0
    teacher = deploy.Policy.load(student.distill.teacher)
    assert teacher.meta["terrain_preset"] == "table2" and teacher.meta["network"] == "mlp"


@pytest.mark.parametrize("extra,needle", [
    (["distill.teacher=/nonexistent/teacher.npz"], "/nonexistent/teacher.npz"),
    (["distill.teacher=catwalk_jax/policies/vision_rough.npz"], "a vision_gru policy"),
    (["distill.teacher=ODD"], "reads 60 observations; allowed: 48"),
    (["distill.teacher=SCALED"], "action_scale=0.5"),
    (["distill.beta=1.5"], "distill.beta=1.5"),
    (["distill.beta=-0.1"], "distill.beta=-0.1"),
    (["distill.beta_iterations=-3"], "distill.beta_iterations=-3"),
    (["distill.teacher=''"], "a policy file is required"),
    (["experiment=smoke", "distill.teacher=BLIND"], "ppo.vision"),
    (["experiment=vision_rough", "distill.beta=0.5"], "a policy file is required"),
])  # fmt: skip
def test_bad_input_is_one_line_exit_2_and_writes_nothing(extra, needle, teachers, tmp_path,
                                                          capsys):
    names = {"ODD": teachers["odd"], "SCALED": teachers["scaled"], "BLIND": teachers["blind"]}
    extra = [e.split("=")[0] + "=" + names.get(e.split("=")[1], e.split("=")[1]) for e in extra]
    out = tmp_path / "never"
    base = [] if extra[0].startswith("experiment=") else ["experiment=vision_distill"]
    args = [*base, *extra, f"out_dir={out}"]
    assert train.main(args) == train.EXIT_USAGE
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and needle in err[0], err
    assert not out.exists()
