"""Honest tuning (kickbench/tuning.py, issue 10 item 3): tuning seeds disjoint from
the evaluation seeds, common random numbers across configurations, a held-out stage
on a second disjoint seed set, and a tiny end-to-end run on MuJoCo."""
import dataclasses
import json
import math
from pathlib import Path

import pytest

from kickbench import tuning
from kickbench.runner import cells_for, trial_seed
from kickbench.scenario import load

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "paper_table1.toml"


def _runner_seeds(sc, trials):
    """The seeds kickbench.runner actually gives the scenario's cells (as _run_cell does)."""
    names = [w.name for w in sc.walks] + [k.name for k in sc.kicks]
    return {trial_seed(sc, names.index(c.case), c.placement, c.trial) for c in cells_for(sc, ["mujoco"], trials)}


def test_evaluation_seeds_cover_the_runners_seeds():
    sc = load(SCENARIO)
    ev = tuning.evaluation_seeds(sc)
    assert _runner_seeds(sc, sc.trials) <= ev
    assert _runner_seeds(sc, 100) <= ev  # issue 10's 100 trials per case
    assert len(ev) == len(sc.kicks) * tuning.EVAL_TRIALS_CHECKED


def test_derived_seeds_are_disjoint_from_the_evaluation():
    sc = load(SCENARIO)
    plan = tuning.plan_seeds(sc, 5, 20)
    ev = _runner_seeds(sc, tuning.EVAL_TRIALS_CHECKED)
    s1, s2 = set(plan.search_trial_seeds), set(plan.holdout_trial_seeds)
    assert len(s1) == 5 and len(s2) == 20
    assert not s1 & ev and not s2 & ev and not s1 & s2
    assert sc.seed not in (plan.search_seed, plan.holdout_seed) and plan.search_seed != plan.holdout_seed
    # the stage seeds are the runner's seeds of a one-kick variant with that scenario seed
    v = dataclasses.replace(sc, seed=plan.search_seed, kicks=sc.kicks[:1])
    assert plan.search_trial_seeds == tuple(trial_seed(v, 0, 0, t) for t in range(5))


def test_colliding_seed_derivations_raise():
    sc = load(SCENARIO)
    # the old tool: tuning on the scenario's own seed shares case 0's evaluation seeds
    with pytest.raises(tuning.SeedCollision, match="evaluation"):
        tuning.plan_seeds(sc, 5, 20, derive=lambda seed, salt: seed)
    # both stages on one derived seed: the held-out trials would repeat the search's
    with pytest.raises(tuning.SeedCollision, match="held-out"):
        tuning.plan_seeds(sc, 5, 20, derive=lambda seed, salt: seed + 1)
    with pytest.raises(tuning.SeedCollision):
        tuning.check_disjoint({"a": [1, 2, 3], "b": [4, 3]})
    tuning.check_disjoint({"a": [1, 2, 3], "b": [4, 5]})


def test_too_few_trials_and_bad_grids_are_refused(capsys, load_tool):
    sc = load(SCENARIO)
    with pytest.raises(tuning.TuningError, match="at least 5"):
        tuning.tune(sc, "waveform", trials=4)
    with pytest.raises(tuning.TuningError, match="at least 5"):
        tuning.tune(sc, "waveform", holdout_trials=2)
    with pytest.raises(tuning.TuningError, match="KEY one of"):
        tuning.parse_grid_overrides("waveform", ["omega_k=3.0"])
    assert tuning.parse_grid_overrides("waveform", ["forward=0.1,0.15"]) == {"forward": [0.1, 0.15]}
    cli = load_tool("tune_kick")
    with pytest.raises(SystemExit) as e:
        cli.main(["--trials", "2"])
    assert e.value.code == 2 and "at least 5 trials" in capsys.readouterr().err


@pytest.mark.engine("mujoco")
def test_tiny_tuning_run_on_mujoco(tmp_path):
    pytest.importorskip("mujoco")
    full = load(SCENARIO)
    kg = dataclasses.replace(full.kick_gait, steps_before=1, walk_after_s=0.5, timeout_s=4.0)
    sc = dataclasses.replace(full, kick_gait=kg)  # ~0.5 s of wall time per trial
    grid = dict(forward=[0.15, 0.20], peak=[0.7], width=[0.5], backswing=[0.05], lift=[0.03])
    res = tuning.tune(sc, "waveform", grid, trials=5, holdout_trials=5, top_k=2, jobs=2, out=tmp_path)

    jp, mp = tmp_path / "tuning_waveform.json", tmp_path / "tuning_waveform.md"
    assert jp.exists() and mp.exists()
    d = json.loads(jp.read_text())
    md = mp.read_text()
    assert "[[kick]]" in md and "disjoint" in md and "held-out" in md
    assert d["scenario_path"] == "scenarios/paper_table1.toml" and d["engine_version"] and d["commit"]
    assert d["grid"] == grid and len(d["search"]) == 2

    ev = _runner_seeds(full, tuning.EVAL_TRIALS_CHECKED)
    s1 = set(d["seeds"]["search_seeds_used"])
    s2 = set(d["seeds"]["holdout_seeds_used"])
    assert len(s1) == 5 and s2 and not s1 & ev and not s2 & ev and not s1 & s2
    # common random numbers: trial i of every configuration ran on the same seed
    assert {tuple(s["seeds"]) for s in d["search"]} == {tuple(d["seeds"]["search_trial_seeds"])}
    assert {tuple(s["seeds"]) for s in d["holdout"]} == {tuple(d["seeds"]["holdout_trial_seeds"])}
    for s in d["search"]:
        assert s["n"] == 5 and len(s["distances_m"]) == 5
        assert s["valid"] == (s["falls"] == 0 and s["misses"] == 0 and s["errors"] == 0)
    # the held-out stage re-ran the valid ones (top 2) on 5 trials each
    assert [s["config"] for s in d["holdout"]] and all(s["n"] == 5 for s in d["holdout"])
    assert {s["config"] for s in d["holdout"]} == {s["config"] for s in d["search"] if s["valid"]}

    w = d["winner"]
    assert w is not None and w["config"] in ("c000", "c001") and w["valid"]
    assert w["params"]["forward"] in (0.15, 0.20) and math.isfinite(w["mean_m"]) and w["mean_m"] > 0.3
    assert w["mean_m"] == max(s["mean_m"] for s in d["holdout"] if s["valid"])
    line = f"forward = {w['params']['forward']!r}"
    assert line in d["chosen_toml"] and line in md and res.winner["config"] == w["config"]


def test_grid_points_beyond_the_hip_range_are_excluded_with_the_reason():
    """The swing limit is checked on the scenario's robot: adult135_pk's thigh + shank give
    its plans 4x the serial hip's tau_h, so a smaller alpha_scale still stops the swing in range."""
    from dataclasses import replace
    sc = load(SCENARIO)
    assert sc.robot == "adult135_pk"
    grid = dict(alpha_scale=[0.05, 0.3, 1.0], theta_ext=[0.15], knee_gain=[-0.3], omega_k=[3.87])
    kicks, combos, excluded = tuning.configurations(sc, "max_impulse", grid)
    assert [c["alpha_scale"] for c in combos] == [0.3, 1.0] and [k.name for k in kicks] == ["c000", "c001"]
    assert len(excluded) == 1 and excluded[0]["params"]["alpha_scale"] == 0.05
    assert "hip pitch" in excluded[0]["reason"] and "theta_post" in excluded[0]["reason"]
    _, serial, _ = tuning.configurations(replace(sc, robot="adult135"), "max_impulse", grid)
    assert [c["alpha_scale"] for c in serial] == [1.0]
