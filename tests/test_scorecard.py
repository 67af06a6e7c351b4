"""The elegance scorecard: its definitions on synthetic gaits with known answers, aggregation,
verdicts and claims, the command line's bad input, and end-to-end runs on a shipped policy."""

import json
import math
import pathlib

import numpy as np
import pytest

from catwalk_jax.evaluate import scorecard as sc
from catwalk_jax.evaluate import scorecard_cli, scorecard_report
from catwalk_jax.evaluate.gait_record import concat_episodes
from catwalk_jax.evaluate.gait_synthetic import synthetic_record

TROT = (0.0, 0.5, 0.5, 0.0)  # touchdown phases, FR, FL, RR, RL
PACE = (0.0, 0.5, 0.0, 0.5)
BOUND = (0.0, 0.0, 0.5, 0.5)
PRONK = (0.0, 0.0, 0.0, 0.0)
WALK_LS = (0.75, 0.25, 0.5, 0.0)  # lateral sequence: RL, FL, RR, FR
WALK_DS = (0.25, 0.75, 0.5, 0.0)  # diagonal sequence: RL, FR, RR, FL
GALLOP_T = (0.5, 0.65, 0.0, 0.15)  # transverse
GALLOP_R = (0.65, 0.5, 0.0, 0.15)  # rotary
CANTER = (1 / 3, 2 / 3, 0.0, 1 / 3)
SHIPPED = pathlib.Path(sc.__file__).parents[1] / "policies"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def episode(phases, duty=0.5, cmd=(0.5, 0.0, 0.0), **kw):
    """One synthetic episode (20-step strides, 400 steps) that ran command `cmd`."""
    rec = synthetic_record(phases, duty, period_steps=20, num_steps=400, **kw)
    return rec.replace(command=np.broadcast_to(np.asarray(cmd, float), rec.command.shape))


def figures(record):
    """{figure: value} of a one-episode record."""
    return {k: float(v[0]) for k, v in sc.episode_figures(record).items()}


# ---------------------------------------------------------------------------------------------
# Definitions on synthetic gaits.


def test_perfect_trot_is_all_symmetric_with_zero_indices():
    f = figures(episode(TROT))
    assert f["symmetric_share"] == 1.0 and f["trot_share"] == 1.0
    assert f["walk_share"] == f["pace_share"] == f["pronk_share"] == 0.0
    assert f["three_legged_share"] == 0.0 and f["flight_share"] == 0.0
    for key in sc.FIGURE_BY_KEY:
        if key.startswith("si_"):
            assert f[key] == pytest.approx(0.0, abs=1e-12), key


def test_pronk_is_all_pronk_and_not_symmetric():
    f = figures(episode(PRONK, 0.6))
    assert f["pronk_share"] == 1.0 and f["symmetric_share"] == 0.0
    assert f["flight_share"] == pytest.approx(0.4)  # 8 of 20 steps with every foot up


@pytest.mark.parametrize("duty", [(0.5, 0.5, 0.5, 0.0), (0.5, 0.5, 0.5, 1.0)],
                         ids=["leg held up", "leg never lifted"])  # fmt: skip
def test_three_legged_gait_is_three_legged_and_not_symmetric(duty):
    f = figures(episode(TROT, duty))
    assert f["three_legged_share"] == 1.0
    assert f["symmetric_share"] == 0.0 and f["pronk_share"] == 0.0


@pytest.mark.parametrize("phases, duty, name", [
    (TROT, 0.5, "trot"), (PACE, 0.5, "pace"), (WALK_LS, 0.75, "walk"), (WALK_DS, 0.75, "walk"),
    ((0.3, 0.8, 0.8, 0.3), 0.5, "trot"),  # every phase shifted: the same trot
])  # fmt: skip
def test_symmetric_gaits_are_named_by_limb_phase(phases, duty, name):
    f = figures(episode(phases, duty))
    assert f["symmetric_share"] == 1.0
    assert f[f"{name}_share"] == 1.0
    assert f["walk_share"] + f["trot_share"] + f["pace_share"] == 1.0


@pytest.mark.parametrize("phases", [BOUND, GALLOP_T, GALLOP_R, CANTER],
                         ids=["bound", "transverse gallop", "rotary gallop", "canter"])
def test_bound_gallop_canter_are_not_symmetric(phases):
    f = figures(episode(phases, 0.4))
    assert f["symmetric_share"] == 0.0 and f["pronk_share"] == 0.0


def test_lame_leg_has_the_constructed_duty_factor_index():
    f = figures(episode(TROT, (0.5, 0.5, 0.5, 0.6)))  # RL stands 60 % of the stride
    assert f["symmetric_share"] == 1.0  # footfall timing is unchanged
    # rear pair SI = 0.1 / 0.55, front pair 0; fore/hind: 0.5 vs 0.55
    assert f["si_lr_duty_factor"] == pytest.approx(0.5 * 0.1 / 0.55)
    assert f["si_fh_duty_factor"] == pytest.approx(0.05 / 0.525)
    assert f["si_lr_stride_length"] == pytest.approx(0.0, abs=1e-12)


def test_lower_swing_apex_on_one_side_has_the_constructed_index():
    f = figures(episode(TROT, apex=(0.06, 0.04, 0.06, 0.04)))  # left feet lower
    assert f["si_lr_clearance"] == pytest.approx(0.02 / 0.05)
    assert f["si_fh_clearance"] == pytest.approx(0.0, abs=1e-12)
    assert f["clearance"] == pytest.approx(0.05, abs=1e-3)  # the swing top, to the 20 ms grid


def test_symmetry_band_is_a_tenth_of_a_cycle_either_side_of_half():
    swing = np.full((1, 4), 0.5)

    def kind(phase):
        return sc.classify_strides(np.asarray([phase], float), swing)[0][0]

    assert kind(TROT) == "symmetric"
    assert kind((0.0, 0.4, 0.5, 0.0)) == "symmetric"  # fore lag 0.40: on the band's edge
    assert kind((0.0, 0.6, 0.5, 0.0)) == "symmetric"
    assert kind((0.0, 0.39, 0.5, 0.0)) == "other"  # just outside
    assert kind((0.0, 0.5, 0.5, 0.62)) == "other"  # hind pair outside
    assert kind((0.0, 0.1, 0.05, 0.0)) == "pronk"  # every footfall within 0.1 cycle
    assert kind((0.0, 0.11, 0.05, 0.0)) == "other"
    assert kind((0.0, np.nan, 0.5, 0.0)) == "other"  # a leg without a footfall
    # On whole records: a fore pair 0.4 apart is symmetric, 0.35 is not.
    assert figures(episode((0.0, 0.4, 0.5, 0.0)))["symmetric_share"] == 1.0
    assert figures(episode((0.0, 0.35, 0.5, 0.0)))["symmetric_share"] == 0.0


def test_idle_legs_make_three_legged_or_other_strides():
    phase = np.asarray([TROT] * 3, float)
    swing = np.asarray([[0.5, 0.5, 0.5, 0.05], [0.5, 0.5, 0.95, 0.05], [0.5] * 4])
    kind, name = sc.classify_strides(phase, swing)
    assert kind.tolist() == ["three_legged", "other", "symmetric"]
    assert name.tolist() == ["", "", "trot"]


def test_constant_base_height_has_zero_std_and_a_bob_has_its_rms():
    flat = figures(episode(TROT))
    assert flat["base_height_std"] == 0.0 and flat["roll_rms"] == 0.0
    rec = episode(TROT)
    bob = 0.31 + 0.02 * np.sin(2 * np.pi * np.arange(rec.shape[0]) / 20)
    f = figures(rec.replace(base_height=bob[:, None]))
    assert f["base_height_std"] == pytest.approx(0.02 / math.sqrt(2), rel=1e-3)


# ---------------------------------------------------------------------------------------------
# Aggregation, targets, verdicts, claims.


def test_aggregate_spreads_over_seeds_and_episodes():
    a = sc.aggregate([np.array([1.0, 2.0, 3.0]), np.array([4.0, 5.0, 6.0])])
    assert a["mean"] == pytest.approx(3.5)
    assert a["seed_std"] == pytest.approx(np.std([2.0, 5.0], ddof=1))
    assert a["episode_std"] == pytest.approx(np.std(np.arange(1.0, 7.0), ddof=1))
    assert (a["n_seeds"], a["n_episodes"], a["per_seed"]) == (2, 6, [2.0, 5.0])
    one = sc.aggregate([np.array([1.0, np.nan, 3.0])])  # NaN: no data, left out
    assert one["seed_std"] is None and one["mean"] == 2.0 and one["n_episodes"] == 2
    assert sc.aggregate([np.array([np.nan])])["mean"] is None


def test_targets():
    assert sc.Target("<=", 0.05).met(0.05) and not sc.Target("<=", 0.05).met(0.0501)
    assert sc.Target(">=", 0.95).met(0.95) and not sc.Target(">=", 0.95).met(0.9)
    band = sc.Target("between", 0.04, 0.08)
    assert band.met(0.04) and band.met(0.08) and not band.met(0.0399) and not band.met(0.081)
    rel = sc.Target("<=", 0.7, relative=True)
    assert rel.met(0.69, baseline=1.0) and not rel.met(0.71, baseline=1.0)
    assert not rel.met(0.1, baseline=None)  # no baseline, no pass
    assert not sc.Target("<=", 1.0).met(None) and not sc.Target("<=", 1.0).met(float("nan"))


def _config(episodes_by_cmd):
    """A record whose episodes ran the given {command: [records]}, in command order."""
    return concat_episodes([r for recs in episodes_by_cmd.values() for r in recs])


SLOW, FAST = (0.3, 0.0, 0.0), (1.0, 0.0, 0.0)


def test_a_figure_passes_only_if_it_meets_its_target_at_every_command():
    good = _config({SLOW: [episode(TROT, cmd=SLOW)] * 2, FAST: [episode(TROT, cmd=FAST)] * 2})
    limp = _config({SLOW: [episode(TROT, cmd=SLOW)] * 2,
                    FAST: [episode(TROT, (0.5, 0.5, 0.5, 0.0), cmd=FAST)] * 2})  # fmt: skip
    card = sc.scorecard({"s0": good, "s1": limp}, baseline=None, name="x", commands=[SLOW, FAST])
    sym = card["figures"]["symmetric_share"]
    slow, fast = (sym["per_command"][sc.command_label(c)] for c in (SLOW, FAST))
    assert slow["mean"] == 1.0 and slow["pass"] and slow["seed_std"] == 0.0
    assert fast["mean"] == 0.5 and not fast["pass"]  # one seed three-legged at 1 m/s
    assert fast["seed_std"] == pytest.approx(np.std([1.0, 0.0], ddof=1))
    assert sym["verdict"] == "FAIL" and sym["all"]["mean"] == 0.75
    assert card["figures"]["pronk_share"]["verdict"] == "PASS"
    assert card["figures"]["cot"]["verdict"] == "FAIL"  # no baseline: relative targets fail
    assert card["figures"]["trot_share"]["verdict"] == "info"
    assert card["judged"] == sum(f.target is not None for f in sc.FIGURES)


@pytest.mark.parametrize("base_apex, touchdown", [(0.12, "PASS"), (0.07, "FAIL")])
def test_relative_targets_use_the_baselines_figure_at_the_same_command(base_apex, touchdown):
    # The synthetic swing's touchdown speed is proportional to its apex: ratio 0.5 or 0.86.
    seed = _config({SLOW: [episode(TROT, cmd=SLOW)], FAST: [episode(TROT, cmd=FAST)]})
    base = _config({SLOW: [episode(TROT, cmd=SLOW, apex=base_apex)],
                    FAST: [episode(TROT, cmd=FAST, apex=base_apex)]})  # fmt: skip
    card = sc.scorecard({"s0": seed}, base, name="x", commands=[SLOW, FAST])
    td = card["figures"]["touchdown_vz"]
    cell = td["per_command"][sc.command_label(SLOW)]
    assert cell["mean"] / cell["baseline"] == pytest.approx(0.06 / base_apex, rel=1e-6)
    assert cell["bounds"][1] == pytest.approx(0.7 * cell["baseline"])
    assert td["verdict"] == touchdown
    assert card["figures"]["cot"]["verdict"] == "PASS"  # equal work and speed: equal CoT
    assert cell["seed_std"] is None  # one seed: n/a


def _stats(per_seed):
    return sc.aggregate([np.asarray(v, float) for v in per_seed])


def _card(name, per_seed):
    stats = _stats(per_seed)
    return {"name": name, "seeds": list(range(len(per_seed))),
            "figures": {"cot": {"all": stats, "per_command": {"c": stats}}}}  # fmt: skip


@pytest.mark.parametrize("a, b, claim", [
    ([[1.0, 1.0], [1.1, 1.1], [0.9, 0.9]], [[2.0, 2.0], [2.1, 2.1], [1.9, 1.9]], True),
    ([[1.0, 1.0], [2.0, 2.0], [3.0, 3.0]], [[2.0, 2.0], [3.0, 3.0], [4.0, 4.0]], False),  # 1 = sd
    ([[1.0, 1.2]], [[1.5, 1.7]], True),  # one seed: the episode spread (0.14) decides
    ([[1.0, 2.0]], [[1.5, 2.5]], False),  # episode spread 0.71 > 0.5
    ([[1.0]], [[2.0]], False),  # no spread at all: never a claim
])  # fmt: skip
def test_claims_need_a_difference_larger_than_the_larger_spread(a, b, claim):
    rows = sc.claims(_card("a", a), _card("b", b))
    assert [r["scope"] for r in rows] == ["all", "c"]
    assert all(r["claim"] is claim for r in rows), rows
    assert rows[0]["diff"] == pytest.approx(np.mean(a) - np.mean(b))


def test_claim_threshold_mixes_seed_counts_by_the_episode_spread():
    three, one = _stats([[1.0, 1.0], [2.0, 2.0], [3.0, 3.0]]), _stats([[5.0, 5.5]])
    assert sc.claim_threshold(three, one) == pytest.approx(max(three["episode_std"],
                                                               one["episode_std"]))  # fmt: skip


# ---------------------------------------------------------------------------------------------
# Command line.


def _main(args, capsys):
    rc = scorecard_cli.main(args)
    captured = capsys.readouterr()
    return rc, captured.err.strip(), captured.out


@pytest.mark.parametrize("bad, needle", [
    (["protocol=gallop"], "not one of elegance, compare"),
    (["episodes=0"], "episodes='0'"),
    (["episodes=two"], "episodes='two'"),
    (["speed=2"], "unknown key 'speed'"),
    (["NOPOLICY"], "policy= is required"),
    (["name="], "name= is empty"),
    (["policy=/no/such/seed.npz"], "/no/such/seed.npz"),
    (["baseline=/no/such/base.npz"], "/no/such/base.npz"),
    (["overwrite=maybe"], "overwrite='maybe'"),
])  # fmt: skip
def test_bad_input_exits_2_with_one_line_and_creates_nothing(tmp_path, capsys, bad, needle):
    out = tmp_path / "card"
    args = [a for a in bad if a != "NOPOLICY"]
    if not any(a.startswith("protocol=") for a in args):
        args.insert(0, "protocol=elegance")
    if "NOPOLICY" not in bad and not any(a.startswith("policy=") for a in args):
        args.append(f"policy={SHIPPED / 'blind_flat_shaped.npz'}")
    rc, err, _ = _main(args + [f"out={out}"], capsys)
    assert rc == 2, err
    assert err.startswith("error: ") and "\n" not in err and needle in err, err
    assert not out.exists()


@pytest.mark.parametrize("protocol, keys", [("elegance", ("policy", "episodes", "baseline")),
                                            ("compare", ("first scorecard.json", "second scorecard"))])  # fmt: skip
def test_help_of_a_protocol_lists_its_keys(capsys, protocol, keys):
    rc, err, out = _main([f"protocol={protocol}", "-h"], capsys)
    assert rc == 0 and not err
    assert all(k in out for k in keys), out
    assert "overwrite" in out if protocol == "elegance" else "overwrite" not in out


def test_a_non_empty_out_is_kept_without_overwrite(tmp_path, capsys):
    out = tmp_path / "card"
    out.mkdir()
    (out / "scorecard.md").write_text("mine")
    rc, err, _ = _main(["protocol=elegance", f"policy={SHIPPED / 'blind_flat_shaped.npz'}",
                        f"out={out}"], capsys)  # fmt: skip
    assert rc == 2 and "overwrite=true" in err and "\n" not in err
    assert [p.name for p in out.iterdir()] == ["scorecard.md"]
    assert (out / "scorecard.md").read_text() == "mine"


def test_compare_reports_claims_and_rejects_bad_files(tmp_path, capsys):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps(_card("shaped", [[1.0, 1.0], [1.1, 1.1], [0.9, 0.9]])))
    b.write_text(json.dumps(_card("baseline", [[2.0, 2.0], [2.1, 2.1], [1.9, 1.9]])))
    rc, err, out = _main(["protocol=compare", f"a={a}", f"b={b}"], capsys)
    assert rc == 0, err
    assert "| cot | all | 1.000 | 2.000 | -1.000 | 0.100 | claim |" in out
    for bad, needle in (([f"a={a}"], "b= is required"), ([f"a={a}", f"b={b}", "c=1"], "'c'"), ([f"a={a}", f"b={tmp_path}/x.json"], "x.json"),
                        ([f"a={a}", "b=" + str(tmp_path)], "cannot read")):  # fmt: skip
        rc, err, _ = _main(["protocol=compare", *bad], capsys)
        assert rc == 2 and needle in err and "\n" not in err, err


# ---------------------------------------------------------------------------------------------
# End to end (MJX rollouts of a shipped policy).


@pytest.mark.slow
def test_scorecard_of_the_baseline_against_itself(tmp_path):
    """A reduced protocol object (2 commands, 2 episodes, 0.5 + 2 s): the files, their content,
    and the known answers of a policy scored against itself as baseline."""
    protocol = sc.Protocol(commands=((0.6, 0.0, 0.0), (0.0, 0.4, 0.0)), settle_s=0.5,
                           scored_s=2.0, episodes=2)  # fmt: skip
    base = str(SHIPPED / "blind_flat_baseline.npz")
    card = scorecard_cli.run_scorecard([base], name="baseline", protocol=protocol,
                                       baseline=base, out_dir=tmp_path / "card")  # fmt: skip
    files = {p.name for p in (tmp_path / "card").iterdir()}
    assert files == {"scorecard.json", "scorecard.md", "scorecard.png"} == set(card["files"])
    assert (tmp_path / "card" / "scorecard.png").read_bytes()[:8] == PNG_MAGIC
    saved = json.loads((tmp_path / "card" / "scorecard.json").read_text())  # strict JSON
    assert card["baseline_run"] == "seed0"  # the same file runs once
    assert set(saved["figures"]) == set(sc.FIGURE_BY_KEY)
    labels = [sc.command_label(c) for c in protocol.commands]
    for entry in saved["figures"].values():
        assert list(entry["per_command"]) == labels
        assert entry["verdict"] in ("PASS", "FAIL", "info")
        assert entry["all"]["seed_std"] is None  # one seed
    cot, td = saved["figures"]["cot"], saved["figures"]["touchdown_vz"]
    assert cot["verdict"] == "PASS"  # equal to itself
    assert td["verdict"] == "FAIL"  # not 0.7 x itself
    for c in labels:
        assert cot["per_command"][c]["mean"] == pytest.approx(cot["per_command"][c]["baseline"])
        assert cot["per_command"][c]["n_episodes"] == 2
    md = (tmp_path / "card" / "scorecard.md").read_text()
    assert all(entry["label"] in md for entry in saved["figures"].values())
    assert md == scorecard_report.markdown(saved)


@pytest.mark.slow
def test_cli_runs_the_real_protocol(tmp_path, capsys):
    """The real command, one episode per command: 5 x 21 s of the shipped baseline."""
    out = tmp_path / "card"
    base = SHIPPED / "blind_flat_baseline.npz"
    rc, err, printed = _main(["protocol=elegance", f"policy={base}", "name=baseline",
                              "episodes=1", f"out={out}"], capsys)  # fmt: skip
    assert rc == 0, err
    card = json.loads((out / "scorecard.json").read_text())
    assert card["protocol"]["seconds"] == 21.0 and card["protocol"]["episodes"] == 1
    assert card["command_labels"] == [sc.command_label(c) for c in sc.Protocol().commands]
    assert card["figures"]["symmetric_share"]["per_command"]["vx=1 vy=0 wz=0"]["n_episodes"] == 1
    assert "# Elegance scorecard: baseline" in printed and "done: " in printed
    assert card["ends"]["seed0"] == {"contact": 0, "tilt": 0, "non_finite": 0,
                                     "out_of_bounds": 0}  # the field is large enough
