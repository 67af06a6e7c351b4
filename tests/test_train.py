"""The training command: configs, outputs, resume, sweeps and clear errors."""

import dataclasses
import json
import os
import re
import shutil
import subprocess
import sys

import jax
import numpy as np
import pytest

from catwalk_jax import train
from catwalk_jax.training import checkpoint as ckpt
from catwalk_jax.training import config as config_lib
from catwalk_jax.training import stopping
from catwalk_jax.training import trainer as trainer_lib

SMOKE = ["experiment=smoke", "tensorboard=true"]


@pytest.mark.parametrize("name", config_lib.experiment_names())
def test_every_experiment_composes(name):
    resolved = config_lib.resolve(config_lib.compose([f"experiment={name}"]))
    assert resolved.train.experiment == name
    assert resolved.ppo.batch_size % resolved.ppo.num_minibatches == 0


def test_vision_rough_triples_tracking_weights():
    base = config_lib.resolve(config_lib.compose(["experiment=blind_rough"])).env.reward_weights
    vision = config_lib.resolve(config_lib.compose(["experiment=vision_rough"])).env.reward_weights
    assert vision.tracking_lin_vel == pytest.approx(3 * base.tracking_lin_vel)
    assert vision.tracking_ang_vel == pytest.approx(3 * base.tracking_ang_vel)


GAIT_TERMS = ("trot_contact", "airborne", "short_swing", "foot_impact", "swing_height",
              "landing_speed")


def test_gait_experiment_differs_from_its_pair_only_by_the_gait_terms():
    resolve = lambda name: config_lib.resolve(config_lib.compose([f"experiment={name}"]))
    pair, gait = resolve("blind_table2_symmetric"), resolve("blind_table2_gait")
    for name in config_lib.experiment_names():
        # The others keep the paper's terms only (scan_table2 is the swing recipe's scan twin).
        if not name.startswith("blind_table2_gait") and name != "scan_table2":
            weights = resolve(name).env.reward_weights
            assert all(getattr(weights, t) == 0.0 for t in GAIT_TERMS), name
    assert sum(getattr(gait.env.reward_weights, t) != 0.0 for t in GAIT_TERMS) == 4
    no_gait = dataclasses.replace(gait.env.reward_weights, **{t: 0.0 for t in GAIT_TERMS})
    assert no_gait == pair.env.reward_weights
    assert dataclasses.replace(gait.env, reward_weights=pair.env.reward_weights) == pair.env
    assert gait.ppo == pair.ppo and gait.terrain == pair.terrain and gait.hyper == pair.hyper
    # blind_table2_gait_swing adds the fifth term, nothing else.
    swing = resolve("blind_table2_gait_swing")
    assert swing.env.reward_weights.swing_height < 0.0
    no_swing = dataclasses.replace(swing.env.reward_weights, swing_height=0.0)
    assert dataclasses.replace(swing.env, reward_weights=no_swing) == gait.env
    assert swing.ppo == gait.ppo and swing.terrain == gait.terrain and swing.hyper == gait.hyper
    # blind_table2_gait_landing adds the sixth to blind_table2_gait_swing, nothing else.
    landing = resolve("blind_table2_gait_landing")
    assert landing.env.reward_weights.landing_speed < 0.0
    no_landing = dataclasses.replace(landing.env.reward_weights, landing_speed=0.0)
    assert dataclasses.replace(landing.env, reward_weights=no_landing) == swing.env
    assert (landing.ppo, landing.terrain, landing.hyper) == (swing.ppo, swing.terrain, swing.hyper)


def test_scan_table2_is_the_swing_recipe_with_the_scan_actor():
    resolve = lambda name: config_lib.resolve(config_lib.compose([f"experiment={name}"]))
    scan, swing = resolve("scan_table2"), resolve("blind_table2_gait_swing")
    assert scan.ppo.actor_input == "privileged_scan" and swing.ppo.actor_input == "policy"
    assert dataclasses.replace(scan.ppo, actor_input="policy") == swing.ppo
    assert (scan.env, scan.terrain, scan.hyper) == (swing.env, swing.terrain, swing.hyper)
    assert scan.train.iterations == swing.train.iterations


QUIET_TERMS = ("foot_impact", "joint_power", "orientation", "lin_vel_z")


def test_quiet_experiments_differ_from_their_pairs_only_where_they_say():
    resolve = lambda name: config_lib.resolve(config_lib.compose([f"experiment={name}"]))
    swing, quiet = resolve("blind_table2_gait_swing"), resolve("blind_table2_gait_quiet")
    # Each quiet weight is a firmer penalty of the same term, nothing else changes.
    for term in QUIET_TERMS:
        assert getattr(quiet.env.reward_weights, term) < getattr(swing.env.reward_weights, term)
    back = {t: getattr(swing.env.reward_weights, t) for t in QUIET_TERMS}
    assert dataclasses.replace(quiet.env.reward_weights, **back) == swing.env.reward_weights
    assert dataclasses.replace(quiet.env, reward_weights=swing.env.reward_weights) == swing.env
    assert quiet.ppo == swing.ppo and quiet.terrain == swing.terrain and quiet.hyper == swing.hyper
    # The _dr variant adds the unit-to-unit randomization and the privileged critic alone.
    dr = resolve("blind_table2_gait_quiet_dr")
    assert dr.env.privileged_extras and not quiet.env.privileged_extras
    assert dr.env.randomization == resolve("blind_rough_dr").env.randomization
    assert dr.env.randomization != quiet.env.randomization
    same = dataclasses.replace(
        dr.env, privileged_extras=False, randomization=quiet.env.randomization
    )
    assert same == quiet.env
    assert dr.ppo == quiet.ppo and dr.terrain == quiet.terrain and dr.hyper == quiet.hyper

def test_sweep_expands_to_cartesian_product():
    jobs = config_lib.expand_sweep(["seed=0,1,2", "hyper.learning_rate=1e-3,3e-4", "iterations=5"])
    assert len(jobs) == 6
    assert ["seed=2", "hyper.learning_rate=0.0003", "iterations=5"] in jobs


def _final_params(run_dir):
    meta = ckpt.read_meta(os.path.join(run_dir, "checkpoints"))
    assert meta["latest_step"] > 0
    resolved = config_lib.resolve(config_lib.load_run_config(run_dir))
    trainer = trainer_lib.build(resolved)
    abstract = jax.eval_shape(trainer.init, jax.random.PRNGKey(resolved.train.seed))
    step, state = ckpt.restore(os.path.join(run_dir, "checkpoints"), abstract)
    return step, jax.tree.leaves(state.params)


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("runs") / "smoke")
    assert train.main(SMOKE + [f"out_dir={out}", "iterations=4"]) == 0
    return out


def test_smoke_writes_every_output(smoke_run):
    files = set(os.listdir(smoke_run))
    assert {"config.yaml", "metrics.jsonl", "tensorboard", "checkpoints", "policy.npz",
            "learner", "summary.json"} <= files
    assert any(f.startswith("events.") for f in os.listdir(os.path.join(smoke_run, "tensorboard")))
    lines = [json.loads(x) for x in open(os.path.join(smoke_run, "metrics.jsonl"))]
    assert [r["iteration"] for r in lines] == [1, 2, 3, 4]
    assert all(np.isfinite(r["train/value_loss"]) for r in lines)
    summary = json.load(open(os.path.join(smoke_run, "summary.json")))
    assert summary["iterations"] == 4 and summary["env_steps"] == 4 * 16
    ckpts = os.listdir(os.path.join(smoke_run, "checkpoints"))
    steps = sorted(int(s) for s in ckpts if s.isdigit())
    assert steps[-1] == 4


def test_interrupt_and_resume_matches_uninterrupted(smoke_run, tmp_path):
    interrupted = str(tmp_path / "interrupted")
    assert train.main(SMOKE + [f"out_dir={interrupted}", "iterations=2"]) == 0
    assert train.main([f"resume={interrupted}", "iterations=4"]) == 0
    step_a, resumed = _final_params(interrupted)
    step_b, straight = _final_params(smoke_run)
    assert step_a == step_b == 4
    for a, b in zip(resumed, straight):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_export_every_leaves_a_policy_when_a_run_is_cut_short(tmp_path, monkeypatch):
    from catwalk_jax.deploy import policy as deploy
    from catwalk_jax.deploy import policy_format
    from catwalk_jax.training import runlog

    real_log = runlog.RunLogger.log

    def log_then_die_at_3(self, iteration, env_steps, metrics):
        if iteration == 3:
            raise KeyboardInterrupt  # the machine is taken back mid-run
        real_log(self, iteration, env_steps, metrics)

    monkeypatch.setattr(runlog.RunLogger, "log", log_then_die_at_3)
    out = str(tmp_path / "cut")
    with pytest.raises(KeyboardInterrupt):
        train.main(SMOKE + [f"out_dir={out}", "iterations=4", "export_every=2"])
    summary = json.load(open(os.path.join(out, "summary.json")))
    assert summary["in_progress"] is True and summary["iterations"] == 2
    assert summary["env_steps"] == 2 * 16 and "train/value_loss" in summary["final_metrics"]
    assert policy_format.read_meta(os.path.join(out, "policy.npz"))["iterations"] == 2
    assert not any(name.startswith(".") for name in os.listdir(out))  # no temporary left


def test_sigterm_saves_at_the_chunk_end_and_resumes_as_uninterrupted(smoke_run, tmp_path,
                                                                        monkeypatch, capsys,
                                                                        request):
    import signal

    from catwalk_jax.training import runlog

    # As in a terminal, whatever launched pytest (a shell's background job ignores SIGINT).
    outer_int = signal.signal(signal.SIGINT, signal.default_int_handler)
    request.addfinalizer(lambda: signal.signal(signal.SIGINT, outer_int))
    real_log = runlog.RunLogger.log
    signals = {2: [signal.SIGTERM]}  # iteration -> signals sent while it is logged

    def log_and_signal(self, iteration, env_steps, metrics):
        real_log(self, iteration, env_steps, metrics)
        for signum in signals.get(iteration, []):
            os.kill(os.getpid(), signum)

    monkeypatch.setattr(runlog.RunLogger, "log", log_and_signal)
    before = signal.getsignal(signal.SIGTERM)
    evaluated = []
    monkeypatch.setattr(train, "_evaluate", lambda cfg, out_dir: evaluated.append(out_dir))
    out = str(tmp_path / "preempted")
    assert train.main(SMOKE + [f"out_dir={out}", "iterations=4", "evaluate=true"]) == (
        128 + signal.SIGTERM)
    assert signal.getsignal(signal.SIGTERM) is before
    err = capsys.readouterr().err
    assert f"resume={out}" in err and "the evaluation was skipped" in err
    summary = json.load(open(os.path.join(out, "summary.json")))
    assert summary["stopped_by_signal"] == "SIGTERM" and summary["iterations"] == 2
    assert not evaluated and (f"catwalk_jax.evaluate policy=smoke={out}/policy.npz terrain=flat "
                              f"episodes=4 seconds=10 out={out}/eval`"
                              in summary["evaluation_skipped"])
    assert "in_progress" not in summary and os.path.exists(os.path.join(out, "policy.npz"))
    signals.clear()
    assert train.main([f"resume={out}", "iterations=4"]) == 0
    (step_a, resumed), (step_b, straight) = _final_params(out), _final_params(smoke_run)
    assert step_a == step_b == 4
    for a, b in zip(resumed, straight):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))

    signals[1] = [signal.SIGINT, signal.SIGINT]  # a second Ctrl-C does not wait for the chunk
    capsys.readouterr()
    assert train.main(SMOKE + [f"out_dir={tmp_path / 'aborted'}", "iterations=4"]) == (
        128 + signal.SIGINT)
    err = capsys.readouterr().err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    assert "error: aborted by a second SIGINT at once, without saving" in err
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler

    signals[1] = [signal.SIGTERM]  # a sweep stops with its first run: the second never starts
    root = tmp_path / "sweep"
    assert train.main(["-m", "experiment=smoke", "seed=0,1", "iterations=2",
                       f"out_dir={root}"]) == 128 + signal.SIGTERM
    assert (root / "0" / "policy.npz").exists() and not (root / "1").exists()


def test_skipped_evaluation_command_keeps_a_spaced_folder_as_one_argument():
    import shlex

    cfg = config_lib.resolve(config_lib.compose(["experiment=smoke"])).train
    out = "/tmp/my runs/smoke 1"
    argv = shlex.split(trainer_lib._evaluate_command(cfg, out))
    assert argv[:3] == ["python", "-m", "catwalk_jax.evaluate"]
    assert f"policy=smoke={out}/policy.npz" in argv and f"out={out}/eval" in argv


def test_cpu_compiler_options_leave_what_xla_flags_sets(monkeypatch):
    """The CPU builds' options apply unless XLA_FLAGS sets them (the suite sets both)."""
    cpu = jax.default_backend() == "cpu"
    monkeypatch.setenv("XLA_FLAGS", "--xla_backend_optimization_level=0 "
                                    "--xla_cpu_use_fusion_emitters=false")
    assert trainer_lib.cpu_compiler_options(1) is None
    monkeypatch.setenv("XLA_FLAGS", "--xla_backend_optimization_level=2")
    assert trainer_lib.cpu_compiler_options(1) == (
        {"xla_cpu_use_fusion_emitters": False} if cpu else None)
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
    expected = {"xla_backend_optimization_level": 1, "xla_cpu_use_fusion_emitters": False}
    assert trainer_lib.cpu_compiler_options(1) == (expected if cpu else None)


def test_an_ignored_signal_stays_ignored(request):
    import signal

    outer_int = signal.signal(signal.SIGINT, signal.SIG_IGN)
    request.addfinalizer(lambda: signal.signal(signal.SIGINT, outer_int))
    stop = stopping.StopRequest()
    restore = stop.install()
    assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    assert signal.getsignal(signal.SIGTERM) == stop.handle  # a bound method: a new one each time
    restore()
    assert signal.getsignal(signal.SIGTERM) != stop.handle
    assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN


def test_init_from_carries_the_learner_into_fresh_envs(smoke_run, tmp_path):
    from catwalk_jax.training import warm_start

    resolved = config_lib.resolve(config_lib.load_run_config(smoke_run))
    trainer = trainer_lib.build(resolved)
    fresh = trainer.init(jax.random.PRNGKey(7))
    merged = warm_start.merge(fresh, warm_start.restore(smoke_run, fresh))
    _, final_params = _final_params(smoke_run)  # the full checkpoint at the run's end
    for a, b in zip(jax.tree.leaves(merged.params), final_params):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert int(merged.normalizer.policy.count) > 0 == int(fresh.normalizer.policy.count)
    for a, b in zip(jax.tree.leaves(merged.env_state), jax.tree.leaves(fresh.env_state)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert int(merged.iteration) == 0
    out = str(tmp_path / "warm")
    assert train.main(SMOKE + [f"out_dir={out}", "iterations=1", f"init_from={smoke_run}",
                               "hyper.learning_rate=0.0002"]) == 0
    summary = json.load(open(os.path.join(out, "summary.json")))
    assert summary["init_from"] == smoke_run and summary["iterations"] == 1


def test_init_from_a_policy_file_starts_from_its_actor(smoke_run, tmp_path, capsys):
    # The smoke config itself (its compiled step is shared); the critic warm-up is in test_ppo.
    from catwalk_jax.deploy import policy as deploy
    from catwalk_jax.deploy import policy_format

    src, out = os.path.join(smoke_run, "policy.npz"), str(tmp_path / "from_file")
    assert train.main(SMOKE + [f"out_dir={out}", "iterations=1", f"init_from={src}",
                               "seed=1"]) == 0  # another seed: another untrained actor
    assert f"warm start: the actor and observation statistics of {src}" in capsys.readouterr().out
    assert json.load(open(os.path.join(out, "summary.json")))["init_from"] == src
    resolved = config_lib.resolve(config_lib.load_run_config(out))
    trainer = trainer_lib.build(resolved)
    state = ckpt.restore(os.path.join(out, "checkpoints"),
                         jax.eval_shape(trainer.init, jax.random.PRNGKey(1)))[1]
    untrained = trainer.init(jax.random.PRNGKey(1)).params.actor
    kernel = lambda actor: np.asarray(actor["params"]["MLP_0"]["Dense_0"]["kernel"])  # noqa: E731
    start = deploy.Policy.load(src).weights[0]
    # Two Adam steps of lr 1e-3 from the file's weights, far nearer than the untrained actor.
    assert np.abs(kernel(state.params.actor) - start).max() < 0.01
    assert np.abs(kernel(untrained) - start).max() > 0.1


def test_init_from_a_misfit_is_refused_before_any_folder(smoke_run, tmp_path, capsys):
    for bad, needle in [(str(tmp_path / "nope"), "neither a policy file nor a run folder"),
                        (smoke_run, "does not match this config"),
                        (os.path.join(smoke_run, "policy.npz"), "has shape (48, 32), this "
                         "config's (48, 16)")]:
        out = tmp_path / "never"
        _expect_usage_error(["experiment=smoke", f"out_dir={out}", f"init_from={bad}",
                             "ppo.actor_hidden_sizes=[16,16]"], capsys, needle)
        assert not out.exists()
    before = sorted(os.listdir(smoke_run))
    # iterations past the finished 4: a finished run is left alone before anything is read
    _expect_usage_error([f"resume={smoke_run}", "iterations=6", "ppo.actor_hidden_sizes=[16,16]"],
                        capsys,
                        "['Dense_0']['bias'] has shape (32,), this config's (16,)")
    assert sorted(os.listdir(smoke_run)) == before


def test_multirun_and_vmapped_seeds(tmp_path, capsys):
    root = str(tmp_path / "sweep")
    assert train.main(["-m", "experiment=smoke", "hyper.learning_rate=0.003,0.0003",
                       "iterations=1", "tensorboard=false", f"out_dir={root}"]) == 0
    assert sorted(os.listdir(root)) == ["0", "1"]
    p0 = json.load(open(os.path.join(root, "0", "summary.json")))
    p1 = json.load(open(os.path.join(root, "1", "summary.json")))
    assert p0["final_metrics"]["train/value_loss"] != p1["final_metrics"]["train/value_loss"]
    # Only traced hyperparameters differ: the second run reuses the first one's compiled step.
    _, first_run, second_run = capsys.readouterr().out.split("[multirun]")
    assert "hyper.learning_rate=0.0003" in second_run
    assert "compiling the train step" not in second_run
    # The first run's one chunk includes the compile, so there is no rate to report.
    assert "s, no steady chunk to time)" in first_run
    assert re.search(r"done: .* s, [\d,]+ env steps/s\)", second_run)
    seeds = str(tmp_path / "seeds")
    assert train.main(["experiment=smoke", "num_seeds=2", "iterations=1", "tensorboard=false",
                       f"out_dir={seeds}"]) == 0
    assert "compiling the train step" in capsys.readouterr().out  # a new static config
    assert os.path.isfile(os.path.join(seeds, "policy.npz"))


def test_vmapped_seeds_with_full_size_networks_finish(tmp_path):
    """num_seeds=2 with 512-wide layers, in a child process with a deadline: the seeds' init
    runs one after the other, since XLA:CPU deadlocked on their batched orthogonal
    initializers (two QR decompositions at once) and the run never started."""
    out = tmp_path / "seeds"
    wide = "[512,256,128]"
    cmd = [sys.executable, "-m", "catwalk_jax.train", "experiment=smoke", "num_seeds=2",
           "iterations=1", "tensorboard=false", f"ppo.actor_hidden_sizes={wide}",
           f"ppo.critic_hidden_sizes={wide}", f"out_dir={out}"]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert os.path.isfile(os.path.join(out, "policy.npz"))


def _expect_usage_error(args, capsys, needle):
    assert train.main(args) == train.EXIT_USAGE
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and needle in err[0], err


@pytest.mark.parametrize("args,needle", [
    (["experiment=nope"], "'nope'"),
    (["experiment=smoke", "no_such_key=1"], "no_such_key"),
    (["experiment=smoke", "ppo.num_envs=0"], "num_envs=0"),
    (["experiment=smoke", "ppo.num_envs=3", "ppo.num_minibatches=5"], "num_minibatches=5"),
    (["experiment=smoke", "terrain.columns=[[flat,1.0],[rails,-0.5]]"], "-0.5"),
    (["experiment=smoke", "resume=/nonexistent/run"], "/nonexistent/run"),
    (["--frobnicate"], "--frobnicate"),
])
def test_bad_input_is_one_line_exit_2(args, needle, capsys, tmp_path):
    _expect_usage_error(args, capsys, needle)


def test_unwritable_and_existing_out_dir_are_refused_untouched(smoke_run, tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    _expect_usage_error(SMOKE + [f"out_dir={blocker}/run"], capsys, "cannot write")
    before = sorted(os.listdir(smoke_run))
    _expect_usage_error(SMOKE + [f"out_dir={smoke_run}"], capsys, "already exists")
    assert sorted(os.listdir(smoke_run)) == before


def test_corrupted_checkpoint_is_refused_untouched(smoke_run, tmp_path, capsys):
    run = str(tmp_path / "damaged")
    shutil.copytree(smoke_run, run)
    # Every step: a damaged latest one alone falls back to the one before (test_resume.py).
    steps = [d for d in os.listdir(os.path.join(run, "checkpoints")) if d.isdigit()]
    for root, _, files in (w for d in steps for w in os.walk(os.path.join(run, "checkpoints", d))):
        for name in files:
            with open(os.path.join(root, name), "wb") as f:
                f.write(b"garbage")
    snapshot = {os.path.join(r, f): os.path.getmtime(os.path.join(r, f))
                for r, _, fs in os.walk(run) for f in fs}
    _expect_usage_error([f"resume={run}", "iterations=6"], capsys, "damaged")
    after = {os.path.join(r, f): os.path.getmtime(os.path.join(r, f))
             for r, _, fs in os.walk(run) for f in fs}
    assert after == snapshot


def test_non_finite_training_stops_with_exit_3(tmp_path, capsys):
    out = str(tmp_path / "diverge")
    # Only traced hyperparameters change, so the smoke run's compiled step is reused: the
    # adaptive rule would clip the rate to max_lr, hence max_lr too.
    code = train.main(SMOKE + [f"out_dir={out}", "iterations=4", "hyper.learning_rate=1e30",
                               "hyper.max_lr=1e30", "hyper.max_grad_norm=1e30"])
    assert code == train.EXIT_NON_FINITE
    assert "non-finite" in capsys.readouterr().err


def test_cli_entry_point_runs_as_module(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "catwalk_jax.train", "experiment=smoke",
                           "ppo.num_envs=-1"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().startswith("error: ") and len(proc.stderr.strip().splitlines()) == 1
