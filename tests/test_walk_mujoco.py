"""Closed-loop walking on MuJoCo with the servo model's limited torque."""
import numpy as np
import pytest

from kickbench.core.controller import Controller
from kickbench.core.gait import plan_steps
from kickbench.sim import FALL_HEIGHT, simulate, trunk_tilt


@pytest.fixture(scope="module")
def ctrl():
    return Controller()


def test_walk_in_place_30s_without_falling(mujoco_backend, ctrl):
    plan = plan_steps(int((30.0 - 1.6) * 2.4), (0.0, 0.0, 0.0))
    res = simulate(mujoco_backend, ctrl, plan, 30.0, record=True)
    assert res.error is None
    assert not res.fell
    assert res.sim_time == pytest.approx(30.0, abs=0.02)
    rec = res.recording.arrays()
    assert rec["base_pos"][:, 2].min() > FALL_HEIGHT + 0.1
    assert max(trunk_tilt(q) for q in rec["base_quat"]) < np.radians(15)
    # It really steps: each foot leaves the ground many times.
    lifts = np.sum(np.diff(rec["contact"][:, 0].astype(int)) == -1)
    assert lifts > 25


def test_walk_forward_20_steps_without_falling(mujoco_backend, ctrl):
    plan = plan_steps(20, (0.2, 0.0, 0.0))
    res = simulate(mujoco_backend, ctrl, plan, float(plan.t0[-1] + 0.5))
    assert res.error is None
    assert not res.fell
    travelled = res.final.base_pos[0] - res.start.base_pos[0]
    planned = 20 * 0.2 / 2.4
    assert 0.6 * planned < travelled < 1.5 * planned


def test_same_seed_same_trajectory(mujoco_backend, ctrl):
    plan = plan_steps(6, (0.1, 0.0, 0.0))
    a = simulate(mujoco_backend, ctrl, plan, 3.0).final
    b = simulate(mujoco_backend, ctrl, plan, 3.0).final
    assert np.array_equal(a.joint_q, b.joint_q) and np.array_equal(a.base_pos, b.base_pos)


def test_fall_is_detected_not_raised(mujoco_backend, ctrl):
    from kickbench.core.servo import servo_params
    weak = servo_params(leg_kp=5.0, leg_kd=0.1)  # far too soft to stand
    res = simulate(mujoco_backend, ctrl, plan_steps(0), 5.0, servo=weak)
    assert res.fell and res.error is None
    assert res.fall_time < 5.0
