"""Physical sanity on MJX (issue 12): the batch loop fails a trial whose state leaves the
bounds of core.sanity (the same ones kickbench.sim checks on the CPU backends), freezes
it at that tick, and the runner's row says ok=false naming what diverged and when; the
valid trials of the same batch are bit-identical to a batch without the faulty ones.

Two compiled shapes on jax's CPU device (a walk batch, a kick batch), short horizons."""
from __future__ import annotations

import math
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import pytest

jax = pytest.importorskip("jax")
pytest.importorskip("mujoco.mjx")

from kickbench import sim  # noqa: E402
from kickbench.backends import mjx_backend  # noqa: E402
from kickbench.backends.mjx_backend import MjxBackend, MjxOptions, stack_plans  # noqa: E402
from kickbench.core import sanity  # noqa: E402
from kickbench.core.controller import Controller  # noqa: E402
from kickbench.core.gait import plan_steps  # noqa: E402
from kickbench.core.robot import Scene  # noqa: E402

pytestmark = pytest.mark.engine("mjx")
ROOT = Path(__file__).resolve().parents[1]


def test_one_definition_of_the_bounds():
    for name in ("FALL_HEIGHT", "FALL_TILT", "BALL_SPEED_MAX", "BODY_SPEED_MAX", "JOINT_SPEED_MAX",
                 "DIVERGED_SPEED"):
        assert getattr(sim, name) is getattr(sanity, name), name
    assert mjx_backend.FALL_HEIGHT is sanity.FALL_HEIGHT and mjx_backend.FALL_TILT is sanity.FALL_TILT
    assert sanity.describe(sanity.BALL_SPEED, 0.0, 100.0) == "ball at 100 m/s > 40 m/s at t=0.000 s"
    assert sanity.describe(sanity.BODY_SPEED, 0.01, math.nan, "trunk") == \
        "non-finite velocity of body trunk at t=0.010 s"
    with pytest.raises(ValueError):
        sanity.describe(sanity.OK, 0.0)


@pytest.fixture(scope="module")
def walk_backend():
    be = MjxBackend(MjxOptions(), device=jax.devices("cpu")[0])
    be.build(Scene())
    return be


def test_batch_fails_unphysical_trials(walk_backend):
    be, ctrl = walk_backend, Controller()
    plans = stack_plans([plan_steps(2, pad_to=6)] * 4)
    ball = np.array([(1.0, 0.0, 0.11)] * 4)
    ball_vel = np.array([(0.0, 0.0, 0.0), (100.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)])
    trunk_vel = np.array([(0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (30.0, 0.0, 0.0), (19.9, 0.0, 0.0)])
    res = be.simulate_batch(ctrl, plans, ball, 0.3, ball_vel=ball_vel, base_linvel=trunk_vel)
    print({i: (res.diverge_error(i), float(res.sim_time[i])) for i in range(4)})
    assert list(res.diverged) == [False, True, True, True]
    assert res.diverge_code[0] == sanity.OK and np.isnan(res.diverge_time[0]) and res.diverge_error(0) == ""
    # faulty from the start (kickbench.sim checks the initial state too): frozen there
    assert res.diverge_code[1] == sanity.BALL_SPEED and res.diverge_time[1] == 0.0
    assert res.diverge_error(1) == "ball at 100 m/s > 40 m/s at t=0.000 s"
    assert res.diverge_code[2] == sanity.BODY_SPEED and res.diverge_time[2] == 0.0
    assert res.diverge_error(2).startswith("body ") and "30 m/s > 20 m/s at t=0.000 s" in res.diverge_error(2)
    for i in (1, 2):
        assert res.sim_time[i] == 0.0 and not res.fell[i]
        np.testing.assert_array_equal(res.trunk_final[i], res.trunk_start[i])
    # the trunk shoved at 19.9 m/s (within the bounds at t=0): the feet drag, the robot pitches and
    # a body above the trunk passes 20 m/s within the loop (from d.cvel, as MujocoBackend.fastest_body)
    assert res.diverge_code[3] == sanity.BODY_SPEED and res.diverge_time[3] > 0.0
    assert res.diverge_error(3).startswith("body ") and res.diverge_value[3] > sanity.BODY_SPEED_MAX
    assert res.sim_time[3] == pytest.approx(res.diverge_time[3] - 0.01, abs=1e-6)  # the last sane tick
    # the valid trial is bit-identical to the same trial in an all-valid batch (the same program)
    ok = be.simulate_batch(ctrl, plans, ball, 0.3, ball_vel=np.zeros((4, 3)), base_linvel=np.zeros((4, 3)))
    assert res.compile_time > 0 and ok.compile_time == 0.0  # the compile cache's key is stable
    assert not ok.diverged.any()
    for k, v in res.__dict__.items():
        if isinstance(v, np.ndarray) and v.ndim >= 1 and v.shape[0] == 4:
            assert getattr(ok, k)[0].tobytes() == v[0].tobytes(), k
    for k, v in res.kick.items():
        assert ok.kick[k][0].tobytes() == v[0].tobytes(), k


def test_compile_key_is_by_value(walk_backend):
    be = walk_backend
    sp = __import__("kickbench.core.servo", fromlist=["servo_params"]).servo_params(Controller().robot)
    k1 = be.compile_key(Controller(), sp, 4, 30, 6, 0)
    k2 = be.compile_key(Controller(), sp, 4, 30, 6, 0)  # another controller object, the same program
    assert k1 == k2 and hash(k1) == hash(k2)
    assert be.compile_key(Controller(), replace(sp, kp=sp.kp * 2), 4, 30, 6, 0) != k1
    assert be.compile_key(Controller(), sp, 8, 30, 6, 0) != k1


def test_ball_place_must_be_a_ballplacement(walk_backend):
    with pytest.raises(TypeError, match="BallPlacement"):
        walk_backend.simulate_batch(Controller(), stack_plans([plan_steps(2, pad_to=6)]), (1.0, 0.0, 0.11), 0.1,
                                    ball_place=(0.5, 0, (0.1, 0.0)))


def test_diverged_kick_row_is_a_failed_row():
    """The runner's rows (kickbench.batch_kicks) for a kick batch where one trial's ball
    starts at 100 m/s: that row is ok=false naming the ball and t=0; the other row is
    identical to the same batch without the fault."""
    from kickbench.runner import Cell, run_batched
    from kickbench.scenario import load
    from kickbench.trials import scene_for

    sc = load(ROOT / "scenarios" / "paper_table1.toml")
    sc = replace(sc, kick_gait=replace(sc.kick_gait, timeout_s=0.3))
    k = sc.kicks[0].name
    cells = [Cell("mjx", k, 0, 0), Cell("mjx", k, 0, 1)]
    be = MjxBackend(MjxOptions(), device=jax.devices("cpu")[0])
    be.build(scene_for(sc))
    clean = list(run_batched(be, sc, cells))
    orig = be.simulate_batch

    def launched(*a, **kw):  # the parked ball of the second trial starts at 100 m/s
        return orig(*a, ball_vel=np.array([(0.0, 0.0, 0.0), (100.0, 0.0, 0.0)]), **kw)

    be.simulate_batch = launched
    faulty = list(run_batched(be, sc, cells))
    assert [r.ok for r in clean] == [True, True]
    assert [r.ok for r in faulty] == [True, False]
    assert faulty[1].error == "diverged: ball at 100 m/s > 40 m/s at t=0.000 s"
    assert faulty[1].sim_time_s == 0.0
    skip = ("wall_time_s", "real_time_factor")
    a = {c: v for c, v in asdict(clean[0]).items() if c not in skip}
    b = {c: v for c, v in asdict(faulty[0]).items() if c not in skip}
    assert repr(a) == repr(b)  # bit-identical, nan included


def test_walks_on_mjx_are_refused_by_scenario_validation():
    """The backend declares what it runs (Backend.cases); the scenario refuses the rest."""
    from kickbench.scenario import ScenarioError, parse
    assert MjxBackend.cases == frozenset({"kick"})
    walk = {"scenario": {"name": "w", "backends": ["mujoco", "mjx"]}, "walk": [{"name": "in_place", "duration_s": 3.0}]}
    with pytest.raises(ScenarioError) as e:
        parse(walk, "w.toml")
    msg = str(e.value)
    assert msg.startswith("w.toml: key 'scenario.backends' = 'mjx'") and "[[kick]] cases only" in msg
    assert "in_place" in msg and "mujoco" in msg
    assert parse(dict(walk, scenario={"name": "w", "backends": ["mujoco"]}), "w.toml").backends == ("mujoco",)
