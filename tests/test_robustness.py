"""Robustness sweep: model variants, the action delay, play's physics, the sweep's command."""

from __future__ import annotations

import dataclasses
import json

import mujoco
import numpy as np
import pytest

from catwalk_jax.deploy import model_variants as mv
from catwalk_jax.deploy import mujoco_sim, play
from catwalk_jax.go1 import model as go1

# Model fields and the variant parameters that may change them.
FIELDS = {
    "dof_damping": ("joint_damping", "abduction_damping"), "dof_frictionloss": ("frictionloss",),
    "dof_armature": ("armature",), "geom_solref": ("foot_solref",),
    "geom_solimp": ("foot_solimp",), "geom_friction": ("friction",),
    "body_mass": ("payload_kg",),
}  # fmt: skip
OPTIONS = {"iterations": "solver_iterations", "timestep": "physics_dt", "cone": "cone"}


@pytest.fixture(scope="module")
def base_model() -> mujoco.MjModel:
    return go1.build_mj_model(go1.HFieldSpec(nrow=8, ncol=8, cell_size=0.5))


def _differs(a, b) -> bool:
    return not np.array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.parametrize("variant", mv.ROBUSTNESS_GRID, ids=lambda v: v.name)
def test_each_variant_changes_exactly_the_fields_it_names(base_model, variant):
    model = mv.apply(base_model, variant)
    named = set(variant.changes())
    for field, params in FIELDS.items():
        changed = _differs(getattr(model, field), getattr(base_model, field))
        assert changed == bool(named & set(params)), (variant.name, field)
    for option, param in OPTIONS.items():
        # The nominal's accurate iterations differ from go1.xml's 1 in every variant.
        want = getattr(variant, param) if param != "cone" else mv.CONES[variant.cone]
        assert getattr(model.opt, option) == want, (variant.name, option)
    assert not _differs(base_model.dof_damping, np.zeros(base_model.nv))  # the base untouched


def test_variant_values_land_on_the_right_elements(base_model):
    abduction, hip_knee = mv.leg_dofs(base_model)
    model = mv.apply(base_model, mv.SECOND_MODEL)
    assert np.allclose(model.dof_damping[abduction], 1.0)
    assert np.allclose(model.dof_damping[hip_knee], 0.6)
    assert np.allclose(model.dof_damping[:6], 0.0)  # the free joint
    assert np.allclose(model.dof_frictionloss[6:], 0.2) and model.dof_frictionloss[:6].max() == 0
    feet_and_ground = mv.foot_contact_geoms(base_model)
    assert np.allclose(model.geom_solimp[feet_and_ground], mv.SOFT_SOLIMP)
    heavy = mv.apply(base_model, mv.variant_by_name("payload_plus2"))
    trunk = mujoco.mj_name2id(base_model, mujoco.mjtObj.mjOBJ_BODY, "trunk")
    assert heavy.body_mass[trunk] == pytest.approx(base_model.body_mass[trunk] + 2.0)
    slippery = mv.apply(base_model, mv.variant_by_name("friction_low"))
    assert slippery.geom_friction[feet_and_ground[-1], 0] == 0.5


def test_grid_names_are_unique_and_cover_every_parameter():
    names = [v.name for v in mv.ROBUSTNESS_GRID]
    assert len(set(names)) == len(names) and names[0] == "nominal"
    single = {k for v in mv.ROBUSTNESS_GRID[1:-1] for k in v.changes()}
    # The soft contact keeps the solref and lowers the impedance (solimp).
    unused = {"name", "abduction_damping", "foot_solref"}
    params = {f.name for f in dataclasses.fields(mv.ModelVariant)} - unused
    assert params <= single, params - single
    assert all(len(v.changes()) <= 2 for v in mv.ROBUSTNESS_GRID[1:-1])
    with pytest.raises(KeyError, match="known: nominal"):
        mv.variant_by_name("moon")


@pytest.mark.parametrize("k", [0, 1, 2])
def test_action_delay_applies_an_action_k_steps_later(k):
    delay = mv.ActionDelay(k, size=2)
    out = [delay.push(np.full(2, float(t + 1)))[0] for t in range(5)]
    assert out == [0.0] * k + [float(t + 1) for t in range(5 - k)]
    delay.reset()
    assert delay.push(np.full(2, 9.0))[0] == (9.0 if k == 0 else 0.0)


def test_play_physics_defaults_to_accurate_and_keeps_training():
    cfg = mujoco_sim.PlayConfig(policy="p.npz")
    assert mujoco_sim.physics_settings(cfg, 1) == (mv.ACCURATE_SOLVER_ITERATIONS, mv.SETTLE_S)
    assert mujoco_sim.physics_settings(cfg, 50) == (50, mv.SETTLE_S)
    training = dataclasses.replace(cfg, physics="training")
    assert mujoco_sim.physics_settings(training, 1) == (1, 0.0)
    assert mujoco_sim.physics_settings(dataclasses.replace(cfg, compare_mjx=True), 1) == (1, 0.0)
    explicit = dataclasses.replace(cfg, solver_iterations=3, settle_s=0.0)
    assert mujoco_sim.physics_settings(explicit, 1) == (3, 0.0)
    assert mujoco_sim.substeps(0.02, 0.002) == 10
    with pytest.raises(ValueError, match="not a multiple"):
        mujoco_sim.substeps(0.02, 0.003)


# ---------------------------------------------------------------------------------------------
# The sweep's command line.

BLIND_ROUGH = "catwalk_jax/policies/blind_rough.npz"


def test_short_sweep_writes_json_and_md_with_the_figures(tmp_path, capsys):
    from catwalk_jax.evaluate import robustness_cli

    out = tmp_path / "sweep"
    argv = ["protocol=robustness", f"policy={BLIND_ROUGH}", f"out={out}", "seconds=2",
            "variants=nominal,latency_2", "commands=4"]  # fmt: skip
    assert robustness_cli.main(argv) == 0
    result = json.loads((out / "robustness.json").read_text())
    entry = result["policies"]["blind_rough"]
    assert list(entry["rows"]) == ["nominal", "latency_2"]
    cell = entry["cells"]["nominal"]["0.5,0,0.5"]
    for figure in ("falls", "track_err_xy", "track_err_yaw", "base_height_mean", "apex_min",
                   "foot_sink", "duty_factor", "pass", "passed"):
        assert figure in cell, figure
    assert cell["falls"] == 0 and 0.2 < cell["base_height_mean"] < 0.4
    assert 0.0 < cell["foot_sink"] < 0.01 and len(cell["duty_factor"]) == 4
    assert set(entry["worst"]) >= {"falls", "track_err_xy", "track_err_yaw", "apex_min"}
    assert entry["worst"]["track_err_yaw"]["variant"] == "latency_2"  # 40 ms late: it stumbles
    md = (out / "robustness.md").read_text()
    assert "| nominal |" in md and "| latency_2 |" in md and "**" in md
    assert md.strip() in capsys.readouterr().out


def test_a_vision_policy_runs_the_sweep_with_its_camera(tmp_path, capsys):
    """One variant, one command, 0.5 s scored: the recurrent policy walks with its C MuJoCo
    depth camera (deploy/depth_camera.py)."""
    from catwalk_jax.evaluate import robustness_cli

    out = tmp_path / "eyes"
    argv = ["protocol=robustness", "policy=catwalk_jax/policies/vision_rough.npz", f"out={out}",
            "seconds=0.5", "variants=nominal", "commands=4"]  # fmt: skip
    assert robustness_cli.main(argv) == 0
    entry = json.loads((out / "robustness.json").read_text())["policies"]["vision_rough"]
    cell = entry["cells"]["nominal"]["0.5,0,0.5"]
    assert cell["falls"] == 0 and 0.2 < cell["base_height_mean"] < 0.4
    assert cell["track_err_xy"] is not None and "| nominal |" in capsys.readouterr().out


@pytest.mark.parametrize("argv, message", [
    (["seconds=0"], "seconds='0': must be > 0"),
    (["speed=3"], "unknown key 'speed'"),
    (["variants=nominal,moon"], "no variant 'moon'"),
    (["commands=7"], "commands='7': must be"),
    (["episodes=0"], "must be >= 1"),
    (["policy=nowhere.npz"], "no such policy file"),
])  # fmt: skip
def test_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, argv, message):
    from catwalk_jax.evaluate import robustness_cli

    out = tmp_path / "never"
    policy = [] if any(a.startswith("policy=") for a in argv) else [f"policy={BLIND_ROUGH}"]
    code = robustness_cli.main(["protocol=robustness", *policy, f"out={out}", *argv])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.startswith("error: ") and message in err and "\n" not in err, err
    assert not out.exists()


def test_a_non_empty_out_needs_overwrite(tmp_path, capsys):
    from catwalk_jax.evaluate import robustness_cli

    (tmp_path / "old.txt").write_text("x")
    code = robustness_cli.main(["protocol=robustness", f"policy={BLIND_ROUGH}", f"out={tmp_path}"])
    assert code == 2 and "overwrite=true" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.txt"]


def _cell(falls=0, xy=0.03, yaw=0.03, apex=0.05, duty=0.6):
    from catwalk_jax.evaluate import robustness as rb

    figures = {"falls": falls, "track_err_xy": xy, "track_err_yaw": yaw, "base_height_mean": 0.3,
               "apex_min": apex, "apex_min_leg": None if apex is None else "FR",
               "foot_sink": 0.003, "duty_factor": [duty] * 4}  # fmt: skip
    figures["pass"] = {t.figure: t.met(figures[t.figure]) for t in rb.TARGETS}
    figures["passed"] = all(figures["pass"].values())
    return figures


def test_targets_rows_and_worst_cells():
    from catwalk_jax.evaluate import robustness as rb

    assert _cell()["passed"] and not _cell(apex=None)["passed"]
    assert _cell(xy=0.07)["pass"] == {"falls": True, "track_err_xy": False,
                                      "track_err_yaw": True, "apex_min": True}
    assert not _cell(falls=1)["passed"] and not _cell(yaw=float("nan"))["passed"]
    table = {"nominal": {"a": _cell(), "b": _cell(xy=0.05)},
             "late": {"a": _cell(falls=2, xy=0.2, apex=None), "b": _cell(falls=1, yaw=0.3)}}
    row = rb.variant_row(table["late"])
    assert (row["falls"], row["track_err_xy"], row["track_err_yaw"]) == (3, 0.2, 0.3)
    assert row["apex_min"] is None and row["passed_cells"] == 0 and row["cells"] == 2
    assert rb.variant_row(table["nominal"])["passed_cells"] == 2
    worst = rb.worst_cells(table)
    assert worst["track_err_xy"] == {"variant": "late", "command": "a", "value": 0.2}
    assert worst["apex_min"]["variant"] == "late" and worst["falls"]["value"] == 2
    assert "falls" not in rb.worst_cells({"nominal": table["nominal"]})
    pooled = rb.pool([_cell(xy=0.02, apex=0.06), _cell(falls=1, xy=0.08, apex=0.045)])
    assert pooled["falls"] == 1 and pooled["track_err_xy"] == 0.08
    assert pooled["apex_min"] == 0.045 and not pooled["passed"]


def test_evaluate_dispatches_protocol_robustness(tmp_path):
    import subprocess
    import sys

    out = tmp_path / "never"
    proc = subprocess.run([sys.executable, "-m", "catwalk_jax.evaluate", "protocol=robustness",
                           f"policy={BLIND_ROUGH}", "variants=moon", f"out={out}"],
                          capture_output=True, text=True)  # fmt: skip
    assert proc.returncode == 2 and "error: variants='moon'" in proc.stderr, proc.stderr
    assert not out.exists()
