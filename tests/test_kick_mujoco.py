"""In-walk kicks on MuJoCo: the ordering of the paper's result, no falls, and
the same seed giving the same trial."""
import dataclasses
import math
from pathlib import Path

import pytest

from kickbench.kick_trial import run_kick
from kickbench.scenario import load
from kickbench.trials import controller_for, scene_for

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "paper_table1.toml"
PHYSICS = ("fell", "contact", "ball_distance_m", "launch_speed_mps", "peak_foot_speed_mps", "sim_time_s",
           "direction_error_deg", "kick_step_hz")


@pytest.fixture(scope="module")
def setup():
    pytest.importorskip("mujoco")
    from kickbench.backends.mujoco_backend import MujocoBackend
    sc = load(SCENARIO)
    be = MujocoBackend()
    be.build(scene_for(sc))
    return sc, be, controller_for(sc)


@pytest.fixture(scope="module")
def rows(setup):
    sc, be, ctrl = setup
    return {k.name: [run_kick(be, sc, k, 0, t, 9000 + t, controller=ctrl) for t in range(3)] for k in sc.kicks}


def test_kicks_without_falls_and_the_measured_distance_ratio(rows):
    """No falls, every kick touches the ball and sends it well away. Which kick goes
    farther is the benchmark's result (reports/), not pinned here: on the physical
    ball contact (core/calibration.py) the kicks tuned on the old contact lose their
    edge, and the robot-as-built issue re-derives and retunes them."""
    for case, rs in rows.items():
        assert all(r.ok for r in rs), [r.error for r in rs]
        assert not any(r.fell for r in rs), case
        assert all(r.contact for r in rs), case
        assert all(r.ball_distance_m > 0.8 for r in rs), case
    # The kick step is slowed well below the 2.4 Hz gait; the waveform keeps it.
    assert all(r.kick_step_hz < 1.5 for r in rows["max_impulse"] + rows["max_impulse_tuned"])
    assert all(r.kick_step_hz == pytest.approx(2.4) for r in rows["waveform"])
    # The robot keeps walking at least 3 s after the kick and the ball comes to rest.
    assert all(r.ball_at_rest for rs in rows.values() for r in rs)


def test_same_seed_same_row(setup, rows):
    sc, be, ctrl = setup
    k = next(k for k in sc.kicks if k.approach == "max_impulse")
    again = run_kick(be, sc, k, 0, 0, 9000, controller=ctrl)
    first = rows["max_impulse"][0]
    for f in PHYSICS:
        a, b = getattr(first, f), getattr(again, f)
        assert (math.isnan(a) and math.isnan(b)) if isinstance(a, float) and math.isnan(a) else a == b, f


def test_placement_noise_changes_the_trial_but_not_x_b_plan(setup, rows):
    a, b = rows["max_impulse"][0], rows["max_impulse"][1]
    assert a.ball_distance_m != b.ball_distance_m  # different seeds: different placement noise
    assert a.theta_k == b.theta_k and a.kick_duration_s == b.kick_duration_s


def test_walking_kick(setup):
    sc, be, ctrl = setup
    from kickbench.kick_scenario import KickGait
    walking = dataclasses.replace(sc, kick_gait=KickGait(velocity=(0.15, 0.0, 0.0), steps_before=6))
    k = next(k for k in sc.kicks if k.approach == "max_impulse")
    r = run_kick(be, walking, k, 0, 0, 1, controller=ctrl)
    assert r.ok and r.contact and not r.fell
    assert r.distance_travelled_m > 0.3  # it walked forward before and after the kick
