"""The policies shipped in catwalk_jax/policies: complete files that walk in C MuJoCo."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from catwalk_jax.deploy import play, policy_format
from catwalk_jax.deploy import policy as deploy

SHIPPED = policy_format.shipped_policies()
EXPECTED = {"blind_flat_baseline", "blind_flat_shaped", "blind_rough", "blind_table2_gait",
            "blind_table2_gait_swing", "isaaclab_like"}


def _check_provenance(name, path, meta):
    assert meta["experiment"] == name and meta["commit"], name
    assert meta["training"]["card"].startswith("NVIDIA"), name
    assert meta["training"]["env_steps"] > 10_000_000, name
    with open(path[:-4] + ".yaml") as f:
        assert f"experiment: {name}" in f.read()


def test_the_blind_policies_ship_with_config_and_provenance():
    assert set(SHIPPED) == EXPECTED
    for name, path in SHIPPED.items():
        assert os.path.getsize(path) < 2_000_000, name  # small files only
        policy = deploy.Policy.load(path)
        meta = policy.meta
        _check_provenance(name, path, meta)
        obs = np.zeros(meta["obs_size"], np.float32)
        obs[8] = -1.0  # gravity straight down in the body frame
        action = policy.act(obs)
        assert action.shape == (12,) and np.all(np.isfinite(action))


def test_shipped_flat_policy_walks_20s_in_c_mujoco(tmp_path):
    """The sim-to-sim check on a trained policy: no fall, and it follows 0.5 m/s forward."""
    out = tmp_path / "play"
    code = play.main([f"policy={SHIPPED['blind_flat_shaped']}", "terrain=flat", "seconds=20",
                      f"out={out}", "video=false", "command=0.5,0,0"])  # fmt: skip
    assert code == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["falls"] == 0
    assert metrics["track_err_xy"] < 0.15
    assert metrics["scalars"]["speed_mean"] == pytest.approx(0.5, abs=0.1)


# Mean swing apex (m) in C MuJoCo at 0.6 m/s: the swing term's policy is held to the scorecard's
# 4-8 cm, the other's swing is known to be higher.
GAIT_POLICY_APEX = {"blind_table2_gait": (0.04, 0.16), "blind_table2_gait_swing": (0.04, 0.08)}


@pytest.mark.parametrize("name", sorted(GAIT_POLICY_APEX))
def test_shipped_gait_policy_trots_in_c_mujoco(tmp_path, name):
    """The gait terms' policies keep their trot outside MJX: diagonal pairs, even duty factors."""
    out = tmp_path / "play"
    code = play.main([f"policy={SHIPPED[name]}", "terrain=flat", "seconds=10",
                      f"out={out}", "video=false", "command=0.6,0,0"])  # fmt: skip
    assert code == 0
    scalars = json.loads((out / "metrics.json").read_text())["scalars"]
    assert scalars["falls"] == 0 and scalars["flight_share"] < 0.01
    assert scalars["gait_share_trot"] >= 0.8 and scalars["gait_share_three_legged"] == 0.0
    assert scalars["si_lr_duty_factor"] < 0.1 and scalars["si_fh_duty_factor"] < 0.1
    low, high = GAIT_POLICY_APEX[name]
    assert low <= scalars["clearance"] <= high


def test_the_vision_policy_ships_and_steps_in_numpy():
    """Listed only on request (it needs the depth camera), with provenance, and it acts."""
    everything = policy_format.shipped_policies(recurrent=True)
    assert set(everything) == EXPECTED | {"vision_rough"}
    path = everything["vision_rough"]
    assert os.path.getsize(path) < 3_000_000
    policy = deploy.Policy.load(path)
    assert type(policy) is deploy.VisionPolicy and policy.meta["recurrent"]
    _check_provenance("vision_rough", path, policy.meta)
    obs = np.zeros(policy.meta["obs_size"], np.float32)
    obs[8] = -1.0
    depth = np.full(policy.meta["depth_shape"], 1.5, np.float32)
    state, action = policy.step(policy.initial_state(), obs, depth)
    assert state.shape == (policy.gru_size,) and np.any(state != 0)
    assert action.shape == (12,) and np.all(np.isfinite(action))
