"""The GPU campaign scripts: gpu_collect.sh packs a campaign small enough for a device call to
return; gpu_campaign.sh refuses to start on a machine that lacks a module or given a bad plan."""

from __future__ import annotations

import os
import pathlib
import subprocess
import tarfile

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
