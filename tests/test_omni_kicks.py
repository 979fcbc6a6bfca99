"""Direction handling of the lateral and omnidirectional kicks (docs/kicks.md, "Lateral and
omnidirectional"): the scenario keys, where the ball lies, the walk-turn plan, the refusal
of batching backends, the trial's columns and the report's section. Fast: one MuJoCo trial."""
from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from kickbench.core import kicks
from kickbench.core.gait import RIGHT
from kickbench.core.kick_plan import FOOT_CLEARANCE, inward_room, strike_point
from kickbench.core.robot import FOOT_LENGTH, FOOT_TIP_X, FOOT_WIDTH, FOOT_X_OFFSET
from kickbench.kick_trial import setup_kick, turn_plan
from kickbench.results import TrialRow, append_row, read_rows_strict
from kickbench.scenario import ScenarioError, load, parse
from kickbench.trials import controller_for

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "omnidirectional.toml"
BASE = {"scenario": {"name": "s"}, "robot": {"name": "adult135_pk"}, "placement": {"kind": "fixed", "x_b": 0.2}}


def _sc(*kick_tables, **extra):
    return parse({**BASE, **extra, "kick": list(kick_tables)}, "s.toml")


def test_the_shipped_scenario_sweeps_seven_directions_for_three_approaches():
    sc = load(SCENARIO)
    by = {}
    for k in sc.kicks:
        base, deg = k.name.split("@")
        assert float(deg) == k.direction_deg
        by.setdefault(base, []).append(k)
    assert set(by) == {"omni", "waveform", "turn"}
    for base, ks in by.items():
        assert [k.direction_deg for k in ks] == [0, 15, 30, 45, 60, 75, 90]
    assert all(k.aim == "turn" and k.plan == "robot" for k in by["turn"])
    assert all(k.aim == "swing" and k.plan == "robot" for k in by["omni"])
    assert sc.placements.noise > 0 and sc.trials >= 20


def test_direction_keys_are_validated():
    mi = {"name": "k", "approach": "max_impulse", "plan": "robot"}
    sc = _sc(dict(mi, direction_deg=45))
    assert sc.kicks[0].name == "k" and sc.kicks[0].direction_deg == 45.0 and sc.kicks[0].omni
    assert not _sc(mi).kicks[0].omni  # the sagittal kick: no direction, no turn
    assert [k.name for k in _sc(dict(mi, direction_deg=[0, 90])).kicks] == ["k@0", "k@90"]
    for bad, key, says in [
        (dict(mi, direction_deg=95), "direction_deg", "from 0 (forward) to 90"),
        (dict(mi, direction_deg=-10), "direction_deg", "from 0 (forward) to 90"),
        (dict(mi, direction_deg=[15, 15]), "direction_deg", "each direction once"),
        (dict(mi, aim="around"), "aim", "'swing', 'turn'"),
        (dict(mi, turn_rate=0.5), "turn_rate", "unless aim = 'turn'"),
        (dict(mi, aim="turn", turn_rate=2.0), "turn_rate", "yaw rate from 0.1 to 0.8"),
        ({"name": "k", "approach": "max_impulse", "direction_deg": 30}, "direction_deg", "plan = 'robot' derives"),
    ]:
        with pytest.raises(ScenarioError, match=rf"s.toml: key 'kick\[0\].{key}'.*{re.escape(says)}"):
            _sc(bad)
    # an explicit plan may turn to face the target and kick forward
    assert _sc({"name": "k", "approach": "max_impulse", "direction_deg": 30, "aim": "turn"}).kicks[0].aim == "turn"


def test_batching_backends_are_refused_for_omnidirectional_cases():
    """MJX batches sagittal kicks only: a scenario (or a --backend override, which gets the
    same check) naming it with a direction or a turn is one clear error at validation."""
    mi = {"name": "side", "approach": "max_impulse", "plan": "robot", "direction_deg": 90}
    with pytest.raises(ScenarioError, match=r"s.toml: key 'scenario.backends' = 'mjx'.*batches sagittal kicks only.*"
                                            r"side.*run those on one of .*mujoco"):
        parse({**BASE, "scenario": {"name": "s", "backends": ["mjx"]}, "kick": [mi]}, "s.toml")
    # forward kicks still run on it
    parse({**BASE, "scenario": {"name": "s", "backends": ["mjx"]},
           "kick": [{"name": "fwd", "approach": "max_impulse", "plan": "robot"}]}, "s.toml")


def test_cli_refuses_mjx_for_the_shipped_scenario(tmp_path, capsys):
    pytest.importorskip("mujoco.mjx")
    from kickbench.cli import main
    out = tmp_path / "o"
    assert main(["run", str(SCENARIO), "--backend", "mjx", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "batches sagittal kicks only" in err and "omni@15" in err and not out.exists()


def _setup(deg, aim="swing", approach="max_impulse", **kw):
    table = {"name": "k", "approach": approach, "direction_deg": deg, "aim": aim, **kw}
    if approach == "max_impulse":
        table["plan"] = "robot"
    sc = _sc(table, placement={"kind": "fixed", "x_b": 0.2, "noise": 0.0})
    return sc, setup_kick(sc, sc.kicks[0], controller_for(sc), 0, 1)


@pytest.mark.parametrize("deg", [0.0, 30.0, 90.0])
def test_the_ball_lies_x_b_from_the_strike_point_along_the_target(deg):
    """Right leg: 90 deg is beside the foot, outwards (-y), level with the foot's centre;
    in between, along the direction from the front-outer edge; 0 is the sagittal kick's
    place x_b ahead of the tip."""
    sc, su = _setup(deg)
    foot = su.plan.foot_to[su.kick_step, RIGHT]
    assert su.side == RIGHT and su.heading == foot[2] == 0.0
    psi = math.radians(deg)
    target = np.array([math.cos(psi), -math.sin(psi)])
    assert su.target_yaw == pytest.approx(-psi) and su.beta == pytest.approx(-psi)
    ankle = foot[:2] - np.array([FOOT_X_OFFSET, 0.0])
    edge = ankle + strike_point("right", psi)
    assert np.allclose(su.ball_pos[:2], edge + 0.2 * target, atol=1e-12) and su.ball_pos[2] == sc.ball.radius
    if deg == 90.0:
        assert su.ball_pos[0] == pytest.approx(foot[0]) and su.ball_pos[1] == pytest.approx(foot[1] - FOOT_WIDTH / 2 - 0.2)
    elif deg == 0.0:
        sagittal = _sc({"name": "k", "approach": "max_impulse", "plan": "robot"},
                       placement={"kind": "fixed", "x_b": 0.2, "noise": 0.0})
        old = setup_kick(sagittal, sagittal.kicks[0], controller_for(sagittal), 0, 1)
        assert np.allclose(su.ball_pos, old.ball_pos, atol=1e-12)
        assert np.array_equal(edge, ankle + [FOOT_TIP_X, 0.0]) and FOOT_TIP_X == FOOT_X_OFFSET + FOOT_LENGTH / 2
    else:
        assert np.allclose(strike_point("right", psi), [FOOT_TIP_X, -FOOT_WIDTH / 2])
    # the kick step swings along the target: the planned foot at the planned impact has moved towards the ball
    p = su.plan.kick_param[su.kick_step]
    assert p[kicks.DIRECTION] == pytest.approx(su.beta) and su.mi.direction == pytest.approx(su.beta)
    dx, dy, _, _ = kicks.kick_offset(np, kicks.MAX_IMPULSE, p, p[0] + su.mi.t_impact)
    assert np.array([dx, dy]) @ target == pytest.approx(0.09, abs=0.002)
    assert su.t_command == su.plan.t0[su.kick_step] and su.turn_steps == 0
    # the impact is centred in the kick step's single support (within the 0.7 Hz budget)
    ss = su.step_duration - su.plan.ds[su.kick_step]
    impact = p[0] + su.mi.t_impact - su.plan.ds[su.kick_step]
    if deg > 0.0:
        assert impact / ss == pytest.approx(0.5) and ss <= 1 / 0.7 + 1e-9
    else:
        assert p[0] == su.plan.ds[su.kick_step] and ss == pytest.approx(1 / 0.7)  # the paper's kick, unchanged


def test_the_waveform_turns_and_its_backswing_keeps_clear_of_the_stance_foot():
    sc, su = _setup(90.0, approach="waveform", backswing=0.05)
    room = inward_room(sc.gait.foot_y)
    assert room == pytest.approx(2 * 0.10 - FOOT_WIDTH - FOOT_CLEARANCE) and su.backswing == pytest.approx(room)
    p = su.plan.kick_param[su.kick_step]
    taus = np.linspace(0.0, su.step_duration, 200)
    dy = np.array([kicks.kick_offset(np, kicks.WAVEFORM, p, t)[1] for t in taus])
    assert dy.max() == pytest.approx(room, abs=1e-3) and dy.min() == pytest.approx(-0.2, abs=1e-3)  # in, then out
    _, fwd = _setup(0.0, approach="waveform", backswing=0.05)
    assert np.isnan(fwd.backswing) or fwd.backswing == 0.05


def test_turn_then_kick_plans_leading_steps_to_face_the_target():
    """90 deg at 0.5 rad/s: 2 x 0.5 x 0.417 = 0.417 rad per leading step, so 4 leading
    steps (of the kicking leg, each followed by the other foot) of pi/8, the kick step
    after them on the kicking leg, facing the target, kicking forward."""
    n, wz = turn_plan(math.pi / 2, 0.5, 1 / 2.4, "right")
    assert n == 4 and wz == pytest.approx(-math.pi / 2 / (4 * 2 / 2.4))
    assert turn_plan(0.0, 0.5, 1 / 2.4, "right") == (0, 0.0) and turn_plan(0.3, 0.5, 1 / 2.4, "left")[1] > 0
    sc, su = _setup(90.0, aim="turn", turn_rate=0.5)
    kk, p = su.kick_step, su.plan
    steps_before = sc.kick_gait.steps_before
    assert su.turn_steps == 8 and kk == steps_before + 8 + 1 and p.swing[kk] == RIGHT
    assert su.heading == pytest.approx(-math.pi / 2) and su.target_yaw == pytest.approx(-math.pi / 2) and su.beta == 0.0
    yaws = p.foot_to[:, RIGHT, 2]
    turn = np.diff(yaws[steps_before:kk + 1])
    assert np.all(turn <= 1e-12) and -turn.min() <= 2 * 0.5 / 2.4 + 1e-9  # never faster than turn_rate
    assert su.t_command == p.t0[steps_before + 1] < p.t0[kk]
    assert su.mi.direction == 0.0 and su.mi.omega_k == pytest.approx(_setup(0.0)[1].mi.omega_k, rel=1e-3)
    # the ball lies ahead of the turned foot's tip, along the target
    tip = p.foot_to[kk, RIGHT, :2] + FOOT_LENGTH / 2 * np.array([math.cos(su.heading), math.sin(su.heading)])
    assert np.allclose(su.ball_pos[:2], tip + 0.2 * np.array([0.0, -1.0]), atol=1e-9)


def test_a_sideways_kick_on_mujoco_sends_the_ball_outwards():
    """One trial of the paper's kick swung sideways (90 deg) on MuJoCo: the foot meets the
    ball, it travels outwards within 15 deg of the target, no fall, the feet stay apart,
    and the kick reaches the ball within a second of its command."""
    pytest.importorskip("mujoco")
    from kickbench.backends.mujoco_backend import MujocoBackend
    from kickbench.kick_trial import run_kick
    from kickbench.trials import scene_for
    sc = load(SCENARIO)
    kick = next(k for k in sc.kicks if k.name == "omni@90")
    be = MujocoBackend()
    be.build(scene_for(sc))
    r = run_kick(be, sc, kick, 0, 0, 12345)
    assert r.ok and not r.fell and r.contact and r.ball_distance_m > 0.8
    assert abs(r.direction_error_deg) < 15.0 and r.target_direction_deg == 90.0
    assert 0.2 < r.time_to_contact_s < 1.0 and r.min_feet_gap_m > 0.0 and abs(r.heading_error_deg) < 5.0


def _row(case, direction, dist, err, trial, **kw):
    base = dict(scenario="omni", backend="mujoco", case=case, approach="max_impulse", placement=0, trial=trial,
                seed=trial, ok=True, error="", fell=False, fall_time_s=math.nan, sim_time_s=10.0, wall_time_s=0.5,
                real_time_factor=20.0, walked_s=10.0, distance_travelled_m=0.1, ball_x_b_m=0.2, ball_lateral_m=0.0,
                ball_angle_rad=0.0, contact=True, ball_distance_m=dist, ball_at_rest=True, direction_error_deg=err,
                foot_speed_at_contact_mps=1.5, target_direction_deg=direction, time_to_contact_s=0.4,
                min_feet_gap_m=0.01, heading_error_deg=-0.3)
    base.update(kw)
    return TrialRow(**base)


def test_the_report_has_a_per_direction_table(tmp_path):
    from kickbench.report import write_report
    d = tmp_path / "run"
    d.mkdir()
    for i in range(3):
        append_row(d / "trials.csv", _row("omni@0", 0.0, 3.0 + 0.1 * i, -1.0, i))
        append_row(d / "trials.csv", _row("omni@90", 90.0, 1.5, 4.0 - 8.0 * (i == 2), i))
        append_row(d / "trials.csv", _row("turn@90", 90.0, 3.3, 2.0, i, time_to_contact_s=4.0, turn_steps=8))
    text = write_report(d).read_text()
    section = text.split("## Lateral and omnidirectional kicks", 1)[1].split("\n## ", 1)[0]
    # omni at 90: 1.5 m, half the 0 deg mean of 3.1 m; |error| mean (4 + 4 + 4) / 3, signed (4 + 4 - 4) / 3
    row = next(line for line in section.splitlines() if line.startswith("| mujoco | 90 | omni |"))
    assert "| 3 | 1.50 / 0.00 | 0.48 | 4.0 / +1.3 | 0 | 0 | 0 | 0.40 |" in row
    assert any(line.startswith("| mujoco | 90 | turn |") and "| 4.00 |" in line for line in section.splitlines())
    summary = next(line for line in section.splitlines() if line.startswith("| mujoco | omni |"))
    assert "| 0, 90 | 6 | 4.0 (90) | 0 | 0 | 0.48 (90 deg) |" in summary
    assert (d / "omni_directions.png").exists()
    # a forward-only run has no such section
    e = tmp_path / "fwd"
    e.mkdir()
    append_row(e / "trials.csv", _row("max_impulse", 0.0, 3.0, 1.0, 0))
    assert "Lateral and omnidirectional" not in write_report(e).read_text()


def test_old_trials_files_without_the_new_columns_still_load(tmp_path):
    new = ["target_direction_deg", "time_to_contact_s", "min_feet_gap_m", "heading_error_deg", "turn_steps"]
    path = tmp_path / "trials.csv"
    append_row(path, _row("omni@0", 0.0, 3.0, 1.0, 0))
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    keep = [i for i, c in enumerate(header) if c not in new]
    path.write_text("\n".join(",".join(line.split(",")[i] for i in keep) for line in lines) + "\n")
    (r,) = read_rows_strict(path)
    assert r.ball_distance_m == 3.0 and math.isnan(r.target_direction_deg) and math.isnan(r.time_to_contact_s)
    assert r.turn_steps == 0
