"""benchmarks/ship_policy.py: a campaign run's policy lands with its provenance, nothing
clobbered."""

from __future__ import annotations

import importlib.util
import json
import pathlib
import shutil

import numpy as np
import pytest

from catwalk_jax.deploy import policy as deploy
from catwalk_jax.deploy import policy_format

ROOT = pathlib.Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("ship_policy",
                                               ROOT / "benchmarks" / "ship_policy.py")
ship_policy = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(ship_policy)


@pytest.fixture
def run_dir(tmp_path):
    """A campaign-like run folder: policy.npz, config.yaml, summary.json."""
    run = tmp_path / "runs" / "blind_rough"
    run.mkdir(parents=True)
    src = policy_format.shipped_policies()["blind_rough"]
    shutil.copyfile(src, run / "policy.npz")
    shutil.copyfile(src[:-4] + ".yaml", run / "config.yaml")
    summary = {"device": "NVIDIA H100 80GB HBM3", "wall_s": 725.8, "iterations": 1050,
               "env_steps": 206438400, "steady_env_steps_per_s": 307804.83,
               "final_metrics": {"env/terrain/level": 5.996, "env/terrain/upper_share": 0.4999,
                                 "episode/return": 84.34, "env/reward/tracking_lin_vel": 0.084}}
    (run / "summary.json").write_text(json.dumps(summary))
    return run


def test_ship_writes_header_provenance_and_config(run_dir, tmp_path):
    out = tmp_path / "policies"
    code = ship_policy.main([str(run_dir), "--name", "blind_rough", "--commit", "abc1234",
                             "--command", "python -m catwalk_jax.train experiment=blind_rough",
                             "--shared-with", "vision_rough", "--date", "2026-12-14",
                             "--out-dir", str(out)])
    assert code == 0
    meta = deploy.Policy.load(str(out / "blind_rough.npz")).meta
    assert meta["commit"] == "abc1234"
    training = meta["training"]
    assert training["card"] == "NVIDIA H100 80GB HBM3"
    assert training["shared_gpu_with"] == ["vision_rough"]
    assert training["steady_env_steps_per_s"] == 307804.8
    assert training["final_upper_share"] == pytest.approx(0.4999)
    assert training["command"].endswith("experiment=blind_rough")
    assert (out / "blind_rough.yaml").read_text() == (run_dir / "config.yaml").read_text()
    with np.load(run_dir / "policy.npz") as a, np.load(out / "blind_rough.npz") as b:
        assert np.array_equal(a["layer0_w"], b["layer0_w"])
    assert "cut_short_at_iteration" not in training


def test_ship_of_a_run_cut_short_says_where(run_dir, tmp_path):
    summary = json.loads((run_dir / "summary.json").read_text())
    (run_dir / "summary.json").write_text(json.dumps({**summary, "in_progress": True}))
    out = tmp_path / "policies"
    assert ship_policy.main([str(run_dir), "--name", "blind_rough", "--commit", "abc1234",
                             "--command", "c", "--out-dir", str(out)]) == 0
    training = deploy.Policy.load(str(out / "blind_rough.npz")).meta["training"]
    assert training["cut_short_at_iteration"] == 1050


def test_ship_refuses_to_overwrite_and_names_missing_files(run_dir, tmp_path, capsys):
    out = tmp_path / "policies"
    out.mkdir()
    (out / "blind_rough.npz").write_bytes(b"keep me")
    args = [str(run_dir), "--name", "blind_rough", "--commit", "c", "--command", "x",
            "--out-dir", str(out)]
    assert ship_policy.main(args) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert (out / "blind_rough.npz").read_bytes() == b"keep me"
    (run_dir / "summary.json").unlink()
    assert ship_policy.main([*args, "--overwrite"]) == 2
    err = capsys.readouterr().err
    assert "summary.json" in err and len(err.strip().splitlines()) == 1
    assert (out / "blind_rough.npz").read_bytes() == b"keep me"


def test_ship_refuses_a_damaged_policy_file_in_one_line(run_dir, tmp_path, capsys):
    (run_dir / "policy.npz").write_bytes(b"not an archive")
    out = tmp_path / "policies"
    args = [str(run_dir), "--name", "blind_rough", "--commit", "c", "--command", "x",
            "--out-dir", str(out)]
    assert ship_policy.main(args) == 2
    err = capsys.readouterr().err
    assert "cannot read policy file" in err and len(err.strip().splitlines()) == 1
    assert not out.exists() or not any(out.iterdir())



def test_ship_continued_from_keeps_the_earlier_record_and_adds_totals(run_dir, tmp_path):
    out = tmp_path / "policies"
    first = [str(run_dir), "--name", "blind_rough", "--commit", "aaa1111", "--command", "first",
             "--date", "2026-12-15", "--out-dir", str(out)]
    assert ship_policy.main(first) == 0
    earlier = tmp_path / "earlier.npz"
    shutil.copyfile(out / "blind_rough.npz", earlier)
    second = [str(run_dir), "--name", "blind_rough", "--commit", "bbb2222", "--command", "second",
              "--out-dir", str(out), "--overwrite", "--continued-from", str(earlier)]
    assert ship_policy.main(second) == 0
    assert ship_policy.main([*second[:-1], str(out / "blind_rough.npz")]) == 0  # a third run
    training = policy_format.read_meta(str(out / "blind_rough.npz"))["training"]
    assert training["command"] == "second"
    assert training["continued_from"]["command"] == "second"
    assert training["continued_from"]["continued_from"]["commit"] == "aaa1111"
    assert training["continued_from"]["continued_from"]["command"] == "first"
    assert training["total_wall_s"] == pytest.approx(3 * 725.8)
    assert training["total_env_steps"] == 3 * 206438400


def test_ship_continued_from_a_bad_file_is_one_line_and_writes_nothing(run_dir, tmp_path,
                                                                        capsys):
    out = tmp_path / "policies"
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a policy")
    code = ship_policy.main([str(run_dir), "--name", "blind_rough", "--commit", "c",
                             "--command", "x", "--out-dir", str(out), "--continued-from",
                             str(bad)])
    assert code == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --continued-from:") and str(bad) in err
    assert not (out / "blind_rough.npz").exists()


def test_shipped_config_keeps_no_machine_paths():
    text = ("experiment: isaaclab_like\nout_dir: /scratch/job7/runs/isaaclab_like\n"
            "init_from: /scratch/job7/src/catwalk_jax/policies/isaaclab_like.npz\n"
            "compile_cache: /home/job7/.cache/catwalk_jax/jax\nseed: 0\n")
    shipped = ship_policy.portable_config(text, "isaaclab_like")
    assert shipped == ("experiment: isaaclab_like\nout_dir: runs/isaaclab_like\n"
                       "init_from: catwalk_jax/policies/isaaclab_like.npz\nseed: 0\n")
    assert ship_policy.portable_config("init_from: /data/a.npz\n", "x") == "init_from: a.npz\n"
    assert ship_policy.portable_config("init_from: runs/a\n", "x") == "init_from: runs/a\n"
