"""The GPU campaign scripts: gpu_collect.sh packs a campaign small enough for a device call to
return; gpu_campaign.sh refuses to start on a machine that lacks a module or given a bad plan."""

from __future__ import annotations

import os
import pathlib
import subprocess
import tarfile
import time

import pytest

SCRIPT = pathlib.Path(__file__).resolve().parents[1] / "benchmarks" / "gpu_collect.sh"
CAMPAIGN = SCRIPT.with_name("gpu_campaign.sh")


def _fake_campaign(root: pathlib.Path) -> None:
    """Two runs whose learner/ kept three and two steps (orbax keeps several), plus the
    files every collect must bring back."""
    for run, steps in {"isaaclab_like": (300, 400, 1925), "blind_rough": (100, 1000)}.items():
        run_dir = root / "runs" / run
        for step in steps:
            (run_dir / "learner" / str(step) / "default").mkdir(parents=True)
            (run_dir / "learner" / str(step) / "default" / "arrays").write_bytes(b"x" * 64)
        (run_dir / "learner" / "catwalk_meta.json").write_text("{}")
        (run_dir / "checkpoints").mkdir()
        (run_dir / "checkpoints" / "big").write_bytes(b"y" * 64)
        for name in ("policy.npz", "metrics.jsonl", "summary.json", "config.yaml"):
            (run_dir / name).write_text(name)
    (root / "jax_cache").mkdir()
    (root / "log.txt").write_text("log\n")
    (root / "DONE").touch()


@pytest.mark.skipif(not SCRIPT.exists(), reason="benchmarks/ not in this checkout")
def test_pack_keeps_only_the_newest_learner_step(tmp_path):
    campaign, out = tmp_path / "campaign", tmp_path / "out"
    _fake_campaign(campaign)
    out.mkdir()
    env = dict(os.environ, CAMPAIGN_DIR=str(campaign), OUT=str(out))
    proc = subprocess.run(["bash", str(SCRIPT), "5"], env=env, capture_output=True, text=True,
                          timeout=60)  # fmt: skip
    assert "campaign DONE" in proc.stdout, proc.stdout + proc.stderr
    with tarfile.open(out / "results.tar.gz") as tar:
        names = {n.removeprefix("./") for n in tar.getnames()}
    learner_steps = {n.split("/")[3] for n in names if n.count("/") >= 3 and "/learner/" in n}
    assert learner_steps == {"1925", "1000", "catwalk_meta.json"}
    for run, newest in (("isaaclab_like", 1925), ("blind_rough", 1000)):
        assert {f"runs/{run}/policy.npz", f"runs/{run}/metrics.jsonl",
                f"runs/{run}/learner/{newest}/default/arrays"} <= names
    assert not any(n.startswith(("jax_cache", "runs/isaaclab_like/checkpoints")) for n in names)
    assert "log.txt" in names


@pytest.mark.skipif(not CAMPAIGN.exists(), reason="benchmarks/ not in this checkout")
@pytest.mark.parametrize("plan, modules, named", [
    ("vision", "json no_such_module_for_this_test", "no_such_module_for_this_test"),
    ("nope", "json", "plan 'nope' unknown"),
])
def test_campaign_refuses_to_start_and_launches_nothing(tmp_path, plan, modules, named):
    campaign = tmp_path / "campaign"
    env = dict(os.environ, CAMPAIGN_DIR=str(campaign), CAMPAIGN_MODULES=modules)
    proc = subprocess.run(["bash", str(CAMPAIGN), "start", plan], env=env, capture_output=True,
                          text=True, timeout=60, cwd=CAMPAIGN.parents[1])  # fmt: skip
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert named in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert not campaign.exists()


def _dry_campaign(tmp_path, plan, **env_vars):
    """Run `gpu_campaign.sh start PLAN` with a `python3` that only records its arguments, so
    the plan's wiring (which runs, which warm start) is checked without JAX or a GPU."""
    campaign, bin_dir = tmp_path / "campaign", tmp_path / "bin"
    bin_dir.mkdir()
    fake = bin_dir / "python3"
    fake.write_text(f'#!/bin/sh\necho "$@" >> {tmp_path / "python3_calls"}\n')
    fake.chmod(0o755)
    env = dict(os.environ, CAMPAIGN_DIR=str(campaign), PATH=f"{bin_dir}:{os.environ['PATH']}",
               **env_vars)  # fmt: skip
    proc = subprocess.run(["bash", str(CAMPAIGN), "start", plan], env=env, capture_output=True,
                          text=True, timeout=60, cwd=CAMPAIGN.parents[1])  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    for _ in range(300):  # the run is detached: wait for its end marker
        if (campaign / "DONE").exists():
            break
        time.sleep(0.1)
    assert (campaign / "DONE").exists(), (campaign / "driver.log").read_text()
    trains = [line for line in (tmp_path / "python3_calls").read_text().splitlines()
              if line.startswith("-m catwalk_jax.train")]  # fmt: skip
    return campaign, trains


@pytest.mark.skipif(not CAMPAIGN.exists(), reason="benchmarks/ not in this checkout")
def test_plan_vision_goes_on_from_a_policy_file(tmp_path):
    policy = CAMPAIGN.parents[1] / "catwalk_jax" / "policies" / "vision_rough.npz"
    _, trains = _dry_campaign(tmp_path, "vision", INIT_FROM=str(policy), VISION_MIN="4",
                              VBENCH_S="0")  # fmt: skip
    (train,) = trains
    args = train.split()
    assert {"experiment=vision_rough", "time_limit_min=4", "ppo.num_envs=3072",
            f"init_from={policy.resolve()}", "ppo.critic_warmup_iterations=50",
            "ppo.init_std=0.5"} <= set(args)  # the file carries its std: init_std unused


@pytest.mark.skipif(not CAMPAIGN.exists(), reason="benchmarks/ not in this checkout")
@pytest.mark.parametrize("init_from", [None, "none"])
def test_plan_finish_trains_isaaclab_like_from_the_shipped_file_until_the_lease_ends(tmp_path,
                                                                                      init_from):
    lease_end = int(time.time()) + 1000  # deadline 60 s before; 100 s for compile and packing
    chosen = {} if init_from is None else {"INIT_FROM": init_from}
    campaign, trains = _dry_campaign(tmp_path, "finish", BENCH_S="0", VBENCH_S="0",
                                     LEASE_END=str(lease_end), **chosen)  # fmt: skip
    (train,) = trains
    args = set(train.split())
    assert {"experiment=isaaclab_like", "ppo.num_envs=8192"} <= args
    shipped = campaign / "src" / "catwalk_jax" / "policies" / "isaaclab_like.npz"
    warm = {f"init_from={shipped}", "ppo.critic_warmup_iterations=50", "ppo.init_std=0.5"}
    if init_from is None:  # the default: go on from the shipped file
        assert warm <= args
    else:  # from scratch: no warm-start argument at all
        assert not any(a.startswith(("init_from=", "ppo.critic_warmup", "ppo.init_std"))
                       for a in args)
    minutes = float(next(a for a in args if a.startswith("time_limit_min=")).partition("=")[2])
    assert 13.5 <= minutes <= 14.0  # (1000 - 60 - 100) s, less the seconds the start took


@pytest.mark.skipif(not CAMPAIGN.exists(), reason="benchmarks/ not in this checkout")
@pytest.mark.parametrize("lease_s, expect_train", [(1000, True), (350, False)])
def test_plan_vision_without_minutes_trains_until_the_lease_ends(tmp_path, lease_s,
                                                                   expect_train):
    policy = CAMPAIGN.parents[1] / "catwalk_jax" / "policies" / "vision_rough.npz"
    campaign, trains = _dry_campaign(tmp_path, "vision", INIT_FROM=str(policy),
                                     LEASE_END=str(int(time.time()) + lease_s))  # fmt: skip
    calls = (tmp_path / "python3_calls").read_text()
    assert "-m catwalk_jax.bench" not in calls  # a deadline skips the benchmark by default
    if not expect_train:  # (350 - 60 - 160) s is under the 3 minutes worth a compile
        assert trains == []
        return
    (train,) = trains
    args = set(train.split())
    assert {"experiment=vision_rough", f"init_from={policy.resolve()}"} <= args
    minutes = float(next(a for a in args if a.startswith("time_limit_min=")).partition("=")[2])
    assert 12.5 <= minutes <= 13.0  # (1000 - 60 - 160) s, less the seconds the start took
    assert "min of training (plan vision)" in (campaign / "log.txt").read_text()
