"""Issue 12, reliability: physical sanity on every CPU trial (a blown-up state is a
failed row naming what diverged and when), validation that refuses what cannot be
physical, and resume keyed on the scenario's content."""
import json
import math
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from kickbench import runner, sim
from kickbench.backends.base import Observation
from kickbench.cli import main
from kickbench.results import ResultsError, TrialRow, append_row, prepare_csv, read_rows
from kickbench.scenario import CONTROL_PERIOD, ScenarioError, load, parse

SCENARIO = """
[scenario]
name = "reliability"
trials = 1
seed = 5
[kick_gait]
steps_before = 2
walk_after_s = 0.5
timeout_s = 4.0
[placement]
kind = "fixed"
x_b = 0.2
[[walk]]
name = "stand"
duration_s = 0.6
[[kick]]
name = "mi"
approach = "max_impulse"
"""


def _sc(text=SCENARIO):
    return parse(tomllib.loads(text), "s.toml")


def _obs(**kw):
    z3 = np.zeros(3)
    base = dict(t=1.25, joint_q=np.zeros(20), joint_qd=np.zeros(20), base_pos=np.array([0.0, 0.0, 0.9]),
                base_quat=np.array([1.0, 0.0, 0.0, 0.0]), base_linvel=z3, gyro=z3, ball_pos=np.array([1.0, 0.0, 0.11]),
                ball_vel=z3, ball_angvel=z3, foot_contact=np.ones(2, bool))
    base.update(kw)
    return Observation(**base)


# --- physical sanity -----------------------------------------------------------------
def test_check_finite_bounds():
    sim.check_finite(_obs(ball_vel=np.array([39.0, 0.0, 0.0])), ("r_foot", 19.0), 0.11)  # within the bounds
    cases = [
        (dict(ball_vel=np.array([41.0, 0.0, 0.0])), None, "ball at 41 m/s > 40 m/s at t=1.250 s"),
        (dict(ball_angvel=np.array([0.0, 400.0, 0.0])), None, "ball spin surface speed 44 m/s"),
        (dict(ball_vel=np.array([np.nan, 0.0, 0.0])), None, "non-finite ball_vel at t=1.250 s"),
        (dict(gyro=np.array([np.inf, 0.0, 0.0])), None, "non-finite gyro"),
        (dict(base_linvel=np.array([25.0, 0.0, 0.0])), None, "body trunk at 25 m/s > 20 m/s"),
        ({}, ("l_foot", 21.0), "body l_foot at 21 m/s > 20 m/s at t=1.250 s"),
        ({}, ("l_foot", float("nan")), "non-finite velocity of body l_foot"),
        (dict(joint_qd=np.r_[np.zeros(19), 150.0]), None, "joint head_pitch at 150 rad/s > 100 rad/s"),
    ]
    for kw, body, msg in cases:
        with pytest.raises(sim.SimulationDiverged, match=msg.replace("+", r"\+")):
            sim.check_finite(_obs(**kw), body, 0.11)


@pytest.mark.parametrize("name", ["mujoco", "pybullet", "dart"])
def test_every_cpu_backend_reports_its_fastest_body(name):
    from kickbench.backends.registry import backend_info, get_backend
    from kickbench.backends.base import ResetState
    from kickbench.core.robot import Scene
    if not backend_info(name).available:
        pytest.skip(f"{name} not installed")
    be = get_backend(name)
    be.build(Scene())
    be.reset(ResetState(base_pos=np.array([0.0, 0.0, 1.0]), base_quat=np.array([1.0, 0.0, 0.0, 0.0]),
                        joint_q=np.zeros(20), ball_pos=np.array([2.0, 0.0, 0.11]),
                        base_linvel=np.array([25.0, 0.0, 0.0])))
    be.step(np.zeros(20), np.zeros(3), np.zeros(3))
    body, speed = be.fastest_body()
    assert 20.0 < speed < 30.0 and isinstance(body, str) and body
    with pytest.raises(sim.SimulationDiverged, match=r"body \S+ at 2\d(\.\d)? m/s > 20 m/s"):
        sim.check_finite(be.observe(), be.fastest_body(), 0.11)
    assert be.engine_warnings() == []
    be.close()


def _backend_with(monkeypatch, cls):
    from kickbench.backends import registry
    monkeypatch.setattr(registry, "get_backend", lambda name: cls())
    runner._BACKENDS.clear()


@pytest.fixture
def clean_cache():
    runner._BACKENDS.clear()
    yield
    runner._BACKENDS.clear()


def test_a_ball_launched_at_190_mps_is_a_failed_row(monkeypatch, clean_cache):
    # the symptom of a too-coarse timestep: the ball leaves at 190 m/s; the row used to be ok=true
    from kickbench.backends.mujoco_backend import MujocoBackend

    class Launching(MujocoBackend):
        def run_servo(self, q_ref, servo, n_steps, qd_ref=None, tau_ff=None):
            super().run_servo(q_ref, servo, n_steps, qd_ref, tau_ff)
            if 2.0 <= self.data.time < 2.0 + 0.011:
                self.data.qvel[self._ball_d:self._ball_d + 3] = (190.0, 0.0, 5.0)

    _backend_with(monkeypatch, Launching)
    sc = _sc()
    row = runner.run_cell(sc, runner.Cell("mujoco", "mi", 0, 0))
    assert not row.ok and row.error.startswith("diverged: ball at 190 m/s > 40 m/s at t=2.0"), row.error
    assert row.sim_time_s == pytest.approx(2.0, abs=0.02)


def test_a_mujoco_reset_of_a_nan_state_is_a_trial_error(monkeypatch, clean_cache):
    # NaN velocities inside a control tick: MuJoCo warns (BADQVEL), resets the state to
    # the model's default, and the tick ends on a finite state; before, the trial went on
    from kickbench.backends.mujoco_backend import MujocoBackend

    class NanMidTick(MujocoBackend):
        def step(self, torques, ball_force, ball_torque):
            if abs(self.data.time - 0.305) < 1e-6:
                self.data.qvel[:] = np.nan
            super().step(torques, ball_force, ball_torque)

        def run_servo(self, q_ref, servo, n_steps, qd_ref=None, tau_ff=None):  # the generic path, through step()
            return super(MujocoBackend, self).run_servo(q_ref, servo, n_steps, qd_ref, tau_ff)

    _backend_with(monkeypatch, NanMidTick)
    row = runner.run_cell(_sc(), runner.Cell("mujoco", "stand", 0, 0))
    assert not row.ok
    assert row.error.startswith("diverged: mujoco reset a non-finite state (mjWARN_BADQVEL x1) in the control tick "
                                "from t=0.300 s"), row.error


def test_other_engine_warnings_are_trial_errors(monkeypatch, clean_cache):
    from kickbench.backends.mujoco_backend import MujocoBackend

    class Warns(MujocoBackend):
        def engine_warnings(self):
            return [("mjWARN_CONTACTFULL", 3, False)] if self.data.time > 0.205 else []

    _backend_with(monkeypatch, Warns)
    row = runner.run_cell(_sc(), runner.Cell("mujoco", "stand", 0, 0))
    assert not row.ok and row.error.startswith("engine warning: mujoco warned (mjWARN_CONTACTFULL x3) in the control "
                                               "tick from t=0.200 s"), row.error


def test_valid_trials_pass_the_checks(clean_cache):
    sc = _sc()
    rows = [runner.run_cell(sc, c) for c in runner.cells_for(sc, ["mujoco"], 1)]
    assert all(r.ok for r in rows), [r.error for r in rows]
    kick = next(r for r in rows if r.case == "mi")
    assert kick.contact and 0.3 < kick.launch_speed_mps < sim.BALL_SPEED_MAX


# --- validation ----------------------------------------------------------------------
def _refused(tmp_path, text, *needles):
    p = tmp_path / "s.toml"
    p.write_text(text)
    with pytest.raises(ScenarioError) as e:
        load(p)
    msg = str(e.value)
    assert str(p) in msg and all(n in msg for n in needles), msg
    out = tmp_path / "out"
    assert main(["run", str(p), "--out", str(out), "--quiet"]) == 2
    assert not out.exists()
    return msg


def test_control_period_is_the_controllers():
    from kickbench.core.controller import ControllerConfig
    assert CONTROL_PERIOD == ControllerConfig().dt


@pytest.mark.parametrize("ts, ok", [(0.001, True), (0.0005, True), (0.0004, True), (0.00025, True), (0.0001, True),
                                    (0.0003, False), (0.0007, False), (0.002, False), (0.005, False), (0.01, False),
                                    (0.00005, False)])
def test_timestep_must_divide_the_control_period_and_resolve_the_contact(tmp_path, ts, ok):
    text = SCENARIO + f"[physics]\ntimestep = {ts!r}\n"
    if ok:
        assert _sc(text).timestep == ts
    else:
        msg = _refused(tmp_path, text, "physics.timestep", repr(ts), "divides the 0.01 s control period",
                       "0.001 s", "restitution")
        assert "0.0005" in msg


@pytest.mark.parametrize("edit, key", [
    (("x_b = 0.2", "x_b = nan"), "placement.x_b"),
    (("x_b = 0.2", "x_b = [0.2, inf]"), "placement.x_b[1]"),
    (("duration_s = 0.6", "duration_s = 0.6\nvelocity = [0.1, nan, 0.0]"), "walk[0].velocity[1]"),
    (("walk_after_s = 0.5", "walk_after_s = -inf"), "kick_gait.walk_after_s"),
    (('approach = "max_impulse"', 'approach = "max_impulse"\nomega_k = nan'), "kick[0].omega_k"),
])
def test_non_finite_numbers_anywhere_are_refused(tmp_path, edit, key):
    text = SCENARIO.replace(*edit, 1)
    assert text != SCENARIO
    _refused(tmp_path, text, f"key '{key}'", "a finite number")


@pytest.mark.parametrize("edit, needles", [
    (("seed = 5", "seed = 5\nbackends = []"), ("scenario.backends", "[]", "a non-empty list")),
    (("seed = 5", 'seed = 5\nbackends = ["mujoco", "mujoco"]'), ("scenario.backends", "each backend once", "'mujoco'")),
    (('name = "stand"', 'name = ""'), ("walk[0].name", "''", "a non-empty case name")),
    (('name = "stand"', 'name = "  "'), ("walk[0].name", "a non-empty case name")),
    (('name = "mi"', 'name = ""'), ("kick[0].name", "''", "a non-empty case name")),
    (("duration_s = 0.6", "duration = 0.6"), ("unknown key 'walk[0].duration'", "duration_s")),  # misspelt
])
def test_meaningless_input_is_refused(tmp_path, edit, needles):
    text = SCENARIO.replace(*edit, 1)
    assert text != SCENARIO
    _refused(tmp_path, text, *needles)


def test_cli_refuses_an_empty_out_and_a_backend_twice(tmp_path, capsys):
    p = tmp_path / "s.toml"
    p.write_text(SCENARIO)
    assert main(["run", str(p), "--out", "", "--quiet"]) == 2
    assert "--out ''" in capsys.readouterr().err
    out = tmp_path / "o"
    assert main(["run", str(p), "--backend", "mujoco", "--backend", "mujoco", "--out", str(out), "--quiet"]) == 2
    assert "'mujoco' is given 2 times" in capsys.readouterr().err
    assert not out.exists()


# --- resume keyed on content -----------------------------------------------------------
WALK_ONLY = SCENARIO.split("[[kick]]")[0].replace("[kick_gait]\nsteps_before = 2\nwalk_after_s = 0.5\ntimeout_s = 4.0\n"
                                                 "[placement]\nkind = \"fixed\"\nx_b = 0.2\n", "")


def _run(tmp_path, text, out, *extra):
    p = tmp_path / "s.toml"
    p.write_text(text)
    return main(["run", str(p), "--jobs", "1", "--out", str(out), "--quiet", *extra])


def test_run_json_records_the_content_and_versions(tmp_path):
    out = tmp_path / "o"
    assert _run(tmp_path, WALK_ONLY, out) == 0
    meta = json.loads((out / "run.json").read_text())
    assert meta["content_hash"].startswith("sha256:") and meta["kickbench_version"] == "0.1.0"
    assert meta["engines"]["mujoco"] and meta["status"] == "complete" and meta["rows"] == 1


def test_an_edited_scenario_is_refused_and_rerun_starts_over(tmp_path, capsys):
    out = tmp_path / "o"
    assert _run(tmp_path, WALK_ONLY, out) == 0
    before = (out / "trials.csv").read_bytes()
    meta_before = (out / "run.json").read_bytes()
    capsys.readouterr()
    edited = WALK_ONLY + "[ball]\nmass = 0.45\n"
    assert _run(tmp_path, edited, out) == 2
    err = capsys.readouterr().err
    assert "ball.mass: 0.43 -> 0.45" in err and "--rerun" in err and "1 rows" in err, err
    assert (out / "trials.csv").read_bytes() == before and (out / "run.json").read_bytes() == meta_before
    assert _run(tmp_path, WALK_ONLY.replace("seed = 5", "seed = 6"), out) == 2
    assert "seed: 5 -> 6" in capsys.readouterr().err
    assert _run(tmp_path, WALK_ONLY.replace('"reliability"', '"other"'), out) == 2  # another scenario's rows
    assert "name: 'reliability' -> 'other'" in capsys.readouterr().err
    assert _run(tmp_path, edited, out, "--rerun") == 0
    rows = read_rows(out / "trials.csv")
    assert len(rows) == 1 and json.loads((out / "run.json").read_text())["scenario"]["ball"]["mass"] == 0.45
    # more trials, another description, another path: the same content, resumed
    assert _run(tmp_path, edited.replace("trials = 1", "trials = 2").replace("seed = 5", 'seed = 5\ndescription = "x"'),
                out) == 0
    rows2 = read_rows(out / "trials.csv")
    assert len(rows2) == 2 and _text(rows2[0]) == _text(rows[0])


def test_versions_and_foreign_run_json_are_refused(tmp_path, capsys):
    out = tmp_path / "o"
    assert _run(tmp_path, WALK_ONLY, out) == 0
    meta_path = out / "run.json"
    meta = json.loads(meta_path.read_text())
    for change, needle in [(dict(kickbench_version="0.0.9"), "kickbench version: '0.0.9' -> '0.1.0'"),
                           (dict(engines={"mujoco": "2.0.0"}), "engine mujoco: '2.0.0' -> "),
                           (dict(content_hash=None), "content hash")]:
        meta_path.write_text(json.dumps(dict(meta, **change)))
        capsys.readouterr()
        assert _run(tmp_path, WALK_ONLY, out) == 2
        assert needle in capsys.readouterr().err
    legacy = {k: v for k, v in meta.items() if k != "content_hash"}
    meta_path.write_text(json.dumps(legacy))
    assert _run(tmp_path, WALK_ONLY, out) == 2
    assert "no content hash" in capsys.readouterr().err
    meta_path.write_text("{not json")
    assert _run(tmp_path, WALK_ONLY, out) == 2
    assert "not readable JSON" in capsys.readouterr().err
    meta_path.unlink()
    assert _run(tmp_path, WALK_ONLY, out) == 2
    assert "no run.json" in capsys.readouterr().err


def _text(row, skip=("wall_time_s", "real_time_factor")):
    from kickbench.results import _fmt
    return tuple(_fmt(getattr(row, c)) for c in TrialRow.columns() if c not in skip)


def _row(trial):
    return TrialRow(scenario="s", backend="mujoco", case="c", approach="walk", placement=0, trial=trial, seed=1,
                    ok=True, error="", fell=False, fall_time_s=float("nan"), sim_time_s=1.0, wall_time_s=0.1,
                    real_time_factor=10.0, walked_s=1.0, distance_travelled_m=0.0)


def test_the_writer_repairs_a_torn_last_line(tmp_path):
    p = tmp_path / "trials.csv"
    append_row(p, _row(0))
    with open(p, "a") as f:
        f.write("s,mujoco,c,walk,0,1,2,tr")  # killed mid-write: no final newline
    append_row(p, _row(1))  # used to glue onto the torn line, losing both
    assert [r.trial for r in read_rows(p)] == [0, 1]
    assert p.read_bytes().endswith(b"\n") and p.read_bytes().count(b"\n") == 3
    with open(p, "ab") as f:
        f.write(b"s,mujoco")
    assert prepare_csv(p) == len(b"s,mujoco") and prepare_csv(p) == 0
    q = tmp_path / "torn_header.csv"
    q.write_text("scenario,backend,ca")
    append_row(q, _row(2))
    assert [r.trial for r in read_rows(q)] == [2]


def test_the_writer_refuses_a_foreign_header(tmp_path, capsys):
    p = tmp_path / "trials.csv"
    p.write_text("a,b,c\n1,2,3\n")
    with pytest.raises(ResultsError, match="not a kickbench trials.csv"):
        append_row(p, _row(0))
    assert p.read_text() == "a,b,c\n1,2,3\n"
    q = tmp_path / "bin.csv"
    q.write_bytes(b"\xff\xfe\x00garbage")  # no newline: not our header's prefix, never cut
    with pytest.raises(ResultsError):
        append_row(q, _row(0))
    assert q.read_bytes() == b"\xff\xfe\x00garbage"
    out = tmp_path / "o"
    out.mkdir()
    (out / "trials.csv").write_text("a,b,c\n")
    assert _run(tmp_path, WALK_ONLY, out) == 2
    assert "not a kickbench trials.csv" in capsys.readouterr().err
    assert sorted(x.name for x in out.iterdir()) == ["trials.csv"]  # no run.json written


def test_a_torn_line_on_resume_is_rerun_not_glued(tmp_path):
    out = tmp_path / "o"
    text = WALK_ONLY.replace("trials = 1", "trials = 2")
    assert _run(tmp_path, text, out) == 0
    full = read_rows(out / "trials.csv")
    data = (out / "trials.csv").read_bytes()
    (out / "trials.csv").write_bytes(data[:-40])  # the last row torn
    assert _run(tmp_path, text, out) == 0
    again = read_rows(out / "trials.csv")
    assert sorted(map(_text, again)) == sorted(map(_text, full)) and len(again) == 2
    meta = json.loads((out / "run.json").read_text())
    assert meta["status"] == "complete" and meta["rows"] == 2 and meta["resumed"] == 1
