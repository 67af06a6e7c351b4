"""benchmarks/convergence.py: a plateau is converged, a rising return or level is not."""

from __future__ import annotations

import importlib.util
import json
import pathlib

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("convergence",
                                               ROOT / "benchmarks" / "convergence.py")
convergence = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(convergence)


def _rows(ret, level, n: int = 40) -> list[dict]:
    """n log rows 10 s apart; `ret` and `level` map the time share t in (0, 1] to a value."""
    rows = []
    for i in range(1, n + 1):
        t = i / n
        rows.append({"wall_s": 10.0 * i, "env_steps": 1000 * i, "episode/return": ret(t),
                     "env/reward/tracking_lin_vel": 0.085 * min(1.0, 2 * t),
                     "env/reward/tracking_ang_vel": 0.025, "env/terrain/level": level(t)})
    return rows


def test_plateau_is_converged_and_tail_change_is_measured():
    rep = convergence.report(_rows(lambda t: 100.0 * min(1.0, 2 * t), lambda t: 1.2))
    assert rep["converged"]
    assert abs(rep["tail_change"]["return"]) < 1e-9 and rep["level_change"] == 0.0
    assert rep["at"][0.25]["return"] == pytest.approx(50.0, rel=0.1)
    assert rep["wall_s"] == 400.0 and rep["env_steps"] == 40_000


def test_rising_return_or_rising_level_is_not_converged():
    rising = convergence.report(_rows(lambda t: 100.0 * t, lambda t: 1.2))
    assert not rising["converged"] and rising["tail_change"]["return"] > 0.2
    climbing = convergence.report(_rows(lambda t: 100.0, lambda t: 6.0 * t))
    assert not climbing["converged"] and climbing["level_change"] == pytest.approx(1.5, abs=0.2)
    # the same climb is converged under a tolerance wider than it
    assert convergence.report(_rows(lambda t: 100.0, lambda t: 6.0 * t), level_tol=2.0)["converged"]


def test_nan_rows_are_skipped(tmp_path):
    rows = _rows(lambda t: 100.0, lambda t: 1.0)
    rows[-1]["episode/return"] = float("nan")  # no episode finished in the last chunk
    assert np.isfinite(convergence.value_at(rows, "episode/return", 1.0))
    for row in rows:  # a run that logs no curriculum level is judged on return and tracking
        del row["env/terrain/level"]
    rep = convergence.report(rows)
    assert np.isnan(rep["level_change"]) and rep["converged"]


def test_cli_prints_report_and_rejects_bad_input(tmp_path, capsys):
    run = tmp_path / "blind_flat_baseline"
    run.mkdir()
    (run / "metrics.jsonl").write_text(
        "\n".join(json.dumps(r) for r in _rows(lambda t: 100.0, lambda t: 1.0)))
    assert convergence.main([str(run), "--json", str(tmp_path / "c.json")]) == 0
    out = capsys.readouterr().out
    assert "blind_flat_baseline: 400 s" in out and "converged" in out
    assert json.loads((tmp_path / "c.json").read_text())["blind_flat_baseline"]["converged"]
    assert convergence.main([str(tmp_path / "nope")]) == 2
    assert "no metrics.jsonl" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:
        convergence.main([str(run), "--tail", "1.5"])
    assert exit_info.value.code == 2
