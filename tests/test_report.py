"""The report is generated from a small fixture trials.csv and contains the numbers."""
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from kickbench.report import bootstrap_ratio, wilson, write_report
from kickbench.results import TrialRow, append_row, read_rows


def _row(backend, case, approach, trial, dist, fell=False, **metrics):
    return TrialRow(scenario="fixture", backend=backend, case=case, approach=approach, placement=trial % 2, trial=trial,
                    seed=trial, ok=True, error="", fell=fell, fall_time_s=1.0 if fell else math.nan, sim_time_s=10.0,
                    wall_time_s=0.5, real_time_factor=20.0, walked_s=10.0, distance_travelled_m=0.1, ball_x_b_m=0.2,
                    ball_lateral_m=0.01 * trial, ball_angle_rad=0.0, contact=True, ball_distance_m=dist,
                    ball_at_rest=True, launch_speed_mps=2.0, launch_elevation_deg=5.0, direction_error_deg=1.0,
                    peak_foot_speed_mps=2.1, kick_duration_s=1.0, kick_step_hz=0.9, omega_k=3.87, alpha_k=20.0,
                    theta_k=0.18, engine_version="9.9.9", commit="abc123", **metrics)


METRICS = dict(planned_foot_speed_mps=1.9, foot_speed_at_contact_mps=1.5, ball_speed_after_contact_mps=1.8,
               ball_speed3d_after_contact_mps=1.85, ball_spin_ratio_after_contact=-0.1, rolling_speed_mps=1.2,
               first_contact_time_s=4.4)


@pytest.fixture
def fixture_dir(tmp_path):
    d = tmp_path / "run"
    d.mkdir()
    for i, dist in enumerate([2.0, 3.0, 4.0, 3.0]):
        append_row(d / "trials.csv", _row("mujoco", "waveform", "waveform", i, dist))
    for i, dist in enumerate([6.0, 5.0, 7.0, 6.0]):
        append_row(d / "trials.csv", _row("mujoco", "max_impulse", "max_impulse", i, dist, fell=(i == 0), **METRICS,
                                          ball_contacts=2 if i == 1 else 1))
    return d


def test_report_contains_the_expected_numbers(fixture_dir):
    out = write_report(fixture_dir)
    text = out.read_text()
    assert "| mujoco | waveform | waveform | 4 | 3.00 / 0.82 | 2.00 | 4.00 | 0 |" in text
    assert "| mujoco | max_impulse | max_impulse | 4 | 6.00 / 0.82 | 5.00 | 7.00 | 1 | 25% (4.6%–70%) |" in text
    assert "| mujoco | max_impulse | 6.00 | 3.00 | 2.00 |" in text  # ratio of means
    assert "7.53 / 0.42" in text and "5.28 / 0.31" in text  # the paper's Table I beside ours
    assert "mujoco 9.9.9" in text and "abc123" in text  # header from the rows
    assert "Known limitations" in text and "armature" in text
    for png in ("distances.png", "ball_paths.png"):
        assert (fixture_dir / png).stat().st_size > 5000


def test_where_the_distance_goes(fixture_dir):
    text = write_report(fixture_dir).read_text()
    # planned, foot at contact, ball after contact, spin ratio, rolling, 1.2^2 / (2 x 0.30), distance, 2+ contacts
    assert "| mujoco | max_impulse | 4 | 1.90 | 1.50 | 1.80 | -0.10 | 1.20 | 2.40 | 6.00 | 1 |" in text
    assert "| mujoco | waveform | 4 | – | – | – | – | – | – | 3.00 | 0 |" in text  # rows without the metrics
    assert (fixture_dir / "distance_budget.png").stat().st_size > 5000
    # the run's own turf deceleration, from run.json
    (fixture_dir / "run.json").write_text(json.dumps({"scenario": {"turf": {"rolling_deceleration": 0.5}}}))
    assert "| 1.20 | 1.44 | 6.00 |" in write_report(fixture_dir).read_text()


def test_no_distance_budget_for_rows_without_kick_metrics(tmp_path):
    append_row(tmp_path / "trials.csv", _row("mujoco", "waveform", "waveform", 0, 2.0))
    append_row(tmp_path / "trials.csv", _row("mujoco", "waveform", "waveform", 1, 3.0))
    text = write_report(tmp_path).read_text()
    assert "Where the distance goes" not in text and not (tmp_path / "distance_budget.png").exists()


def test_wilson_and_bootstrap():
    lo, hi = wilson(1, 4)
    assert (lo, hi) == pytest.approx((0.0456, 0.6994), abs=1e-3)
    assert wilson(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert wilson(10, 10) == pytest.approx((0.7225, 1.0), abs=1e-4)
    r, lo, hi = bootstrap_ratio(np.array([6.0, 5.0, 7.0, 6.0]), np.array([2.0, 3.0, 4.0, 3.0]))
    assert r == pytest.approx(2.0) and lo < 2.0 < hi


def test_report_on_missing_or_empty_results(tmp_path, capsys):
    from kickbench.cli import main
    assert main(["report", str(tmp_path)]) == 2
    assert "no trials.csv" in capsys.readouterr().err


def test_shipped_default_report_matches_its_rows():
    """reports/paper_table1 is generated from its own trials.csv, never edited by hand."""
    d = Path(__file__).resolve().parents[1] / "reports" / "paper_table1"
    rows = read_rows(d / "trials.csv")
    assert len(rows) >= 30
    text = (d / "report.md").read_text()
    for case in {r.case for r in rows}:
        ds = np.array([r.ball_distance_m for r in rows if r.case == case])
        assert f"| {case} | " in text and f"{ds.mean():.2f} / {ds.std(ddof=1):.2f}" in text


def test_report_lists_the_kick_plans_and_the_robot(fixture_dir):
    (fixture_dir / "run.json").write_text(json.dumps({"scenario": {"robot": "adult135_pk"}}))
    text = write_report(fixture_dir).read_text()
    plans = text.split("## Kick plans", 1)[1].split("\n## ", 1)[0]
    # the fixture's plan: omega_k 3.87, alpha_k 20, t_k 1.0 s (f_g 1.00 Hz), measured kick step 0.9 Hz
    row = next(line for line in plans.splitlines() if line.startswith("| max_impulse |"))
    assert "| 3.870 | 20.00 |" in row and "| 1.000 | 1.00 | 0.90 | 0.70 |" in row
    assert "waveform" not in plans
    assert "adult135_pk, the robot as built" in text


def test_report_shows_each_backends_recorded_settings(fixture_dir):
    (fixture_dir / "run.json").write_text(json.dumps({"backend_settings": {"mujoco": {"solver": "Newton",
                                                                                      "iterations": 4}}}))
    text = write_report(fixture_dir).read_text()
    section = text.split("## mujoco settings", 1)[1].split("\n## ", 1)[0]
    assert "| solver | Newton |" in section and "| iterations | 4 |" in section
    (fixture_dir / "run.json").write_text(json.dumps({}))
    assert "## mujoco settings" not in write_report(fixture_dir).read_text()  # nothing recorded, nothing shown


def test_small_fall_rates_keep_a_decimal():
    """0 falls in 1024 trials has a 95 % upper bound of 0.37 %: it must not print as 0 %."""
    from kickbench.report import _pct, wilson
    lo, hi = wilson(0, 1024)
    assert (_pct(lo), _pct(hi)) == ("0%", "0.4%")
    assert _pct(0.25) == "25%" and _pct(0.046) == "4.6%" and _pct(0.1) == "10%"


def test_directional_kicks_are_compared_with_the_waveform_of_their_own_direction():
    """In the omnidirectional scenario each swung kick is set beside the waveform kicked
    towards the same target: a 90 deg kick against the pooled waveform of every direction
    would borrow the forward waveform's distance."""
    import pandas as pd

    from kickbench.report import ratio_table
    rows = []
    for deg, wave, omni in ((0, 4.0, 5.0), (90, 0.5, 1.5)):
        for i in range(4):
            rows.append(dict(backend="mujoco", case=f"waveform@{deg}", approach="waveform", ok=True,
                             ball_distance_m=wave, target_direction_deg=float(deg)))
            rows.append(dict(backend="mujoco", case=f"omni@{deg}", approach="max_impulse", ok=True,
                             ball_distance_m=omni, target_direction_deg=float(deg)))
    text = "\n".join(ratio_table(pd.DataFrame(rows)))
    missed = pd.DataFrame(rows).assign(contact=True)
    missed.loc[missed.case == "waveform@90", "contact"] = [True, False, False, False]
    assert "| mujoco | omni@90 | 1.50 | 0.50 | – | the waveform met the ball in 1 of 4 |" in "\n".join(ratio_table(missed))
    assert "| mujoco | omni@0 | 5.00 | 4.00 | 1.25 |" in text
    assert "| mujoco | omni@90 | 1.50 | 0.50 | 3.00 |" in text
    # one forward waveform (older files: no direction column): every case against it, as before
    forward = pd.DataFrame([r for r in rows if r["case"] != "waveform@90"]).drop(columns="target_direction_deg")
    assert "| mujoco | omni@90 | 1.50 | 4.00 | 0.38 |" in "\n".join(ratio_table(forward))
