"""The paper's kick planned from the robot model (core/kick_plan.py, docs/kicks.md)."""
from __future__ import annotations

from pathlib import Path
import dataclasses
import math

import numpy as np
import pytest

from kickbench.core import kick_plan, kicks
from kickbench.core.controller import Controller, ControllerConfig
from kickbench.core.kinematics import hip_point, leg_fk
from kickbench.core.robot import ADULT135, ADULT135_PK, ANKLE_TO_SOLE, FOOT_X_OFFSET, NO_LOAD_SPEED, build_adult135_pk
from kickbench.core.servo import hip_swing_torque
from kickbench.scenario import ScenarioError, load, parse

R_B, X_B, SD = 0.11, 0.20, 0.01


def derive(robot, x_b=X_B, f_g=0.7, sd=SD, lift=0.0):
    ctrl = Controller(ControllerConfig(), robot=robot)
    cfg = ctrl.config
    return kick_plan.derive_max_impulse(robot, "right", ctrl.standing_pose(), R_B, x_b, cfg.hip_height,
                                        cfg.gait.foot_y, sd, f_g, lift)


def test_swing_pose_puts_the_ankle_on_eq9_circle():
    z_h, foot_y = 0.60, 0.10
    radius = z_h - R_B
    for theta in (-0.4, 0.0, 0.18, 0.5):
        ankle, r_foot = leg_fk(np, kick_plan.swing_pose("right", theta, z_h, R_B, foot_y))
        want = np.array([-FOOT_X_OFFSET + radius * math.sin(theta), -foot_y - hip_point("right")[1],
                         ANKLE_TO_SOLE - z_h + radius * (1 - math.cos(theta))])
        assert np.allclose(ankle, want, atol=1e-9) and np.allclose(r_foot, np.eye(3), atol=1e-9)


@pytest.mark.parametrize("robot", [ADULT135, ADULT135_PK], ids=lambda r: r.name)
def test_the_plan_is_eq4_on_the_torque_line_and_fills_the_kick_step(robot):
    k, d = derive(robot)
    # Eq. 4 at the kick speed: the line leaves exactly the torque the acceleration needs
    tau_line = float(hip_swing_torque(robot, d.c_hip * k.omega_k))
    assert tau_line - d.gravity_torque == pytest.approx(d.c_hip * d.leg_inertia * k.alpha_k, rel=1e-9)
    assert d.tau_h > 0 and 0 < k.omega_k < d.omega_ceiling
    # the fastest such kick in the budget: t_k = 1 / f_g, and 1 % faster no longer fits
    assert k.t_k == pytest.approx(1 / 0.7, rel=1e-6) and d.f_g == pytest.approx(0.7, rel=1e-6)
    faster = 1.01 * k.omega_k
    tau = float(hip_swing_torque(robot, d.c_hip * faster)) - d.gravity_torque
    slower_swing = kicks.MaxImpulseKick(R_B, X_B, k.z_h, faster, tau / (d.c_hip * d.leg_inertia), k.theta_ext,
                                        k.knee_gain)
    assert slower_swing.t_k > 1 / 0.7
    # the ceiling: the fastest actuator at its no-load speed (hip pitch, c = |dq_hip/dtheta| > 1)
    assert d.omega_ceiling == pytest.approx(3.87 / d.actuator_ratio) and d.c_hip > 1.0
    assert k.theta_ext == pytest.approx(2 * SD / (k.z_h - R_B))


def test_knee_drive_brings_the_shank_actuator_to_its_no_load_speed_at_impact():
    """adult135_pk: the knee extends so that the shank actuator (hip pitch + knee) turns at
    its no-load speed when the swing reaches omega_k; the thigh (hip pitch) stays below it."""
    k, d = derive(ADULT135_PK, lift=0.045)
    rates = kick_plan.swing_rates("right", k.theta_k, k.z_h, R_B, 0.10)
    assert rates[3] > 0.1 and d.kappa == pytest.approx(rates[3])  # Eq. 9's circle flexes the knee
    hip, knee = rates[2], rates[3] + k.knee_gain  # joint rates per unit swing rate at impact
    assert knee < 0 and d.knee_extension == pytest.approx(-knee) and not d.knee_limited
    assert abs(hip + knee) * k.omega_k == pytest.approx(NO_LOAD_SPEED, rel=1e-9)  # the shank actuator
    assert abs(hip) * k.omega_k < NO_LOAD_SPEED  # the thigh actuator, the hip's feasible plan
    # the knee drive does not touch the hip's plan (omega_k, alpha_k, the budget)
    k0, _ = derive(ADULT135_PK)
    assert (k.omega_k, k.alpha_k, k.t_k) == (k0.omega_k, k0.alpha_k, k0.t_k)


def test_knee_drive_keeps_the_sole_off_the_floor():
    """A serial knee extending pitches the foot toe down: the drive is cut where the lowest
    sole corner, carried by Eq. 9 and the kick step's lift, would touch the floor from the
    impact on; without the lift it is cut further, and never below holding the knee."""
    from kickbench.core.kicks import max_impulse_angle
    from kickbench.core.kinematics import standing_ankle
    k, d = derive(ADULT135, lift=0.045)
    k0, d0 = derive(ADULT135, lift=0.0)
    assert d.knee_limited and d0.knee_limited and 0.0 <= d0.knee_extension < d.knee_extension
    p = k.param(0.0)
    sole = standing_ankle("right", k.z_h, 0.10)[2] - ANKLE_TO_SOLE

    def clearance(t, kick):  # the lowest sole corner above the floor, carried by the kick step's lift
        th = float(max_impulse_angle(np, p, float(t))[0])
        q = kick_plan.swing_pose("right", th, kick.z_h, R_B, 0.10)
        return (kick_plan._lowest_sole(q, kick.knee_gain * th, False) - sole
                + 0.045 * 0.5 * (1 - math.cos(2 * math.pi * t / kick.t_k)))

    t_post = k.t_impact + k.t_ext + k.omega_k / k.alpha_k
    for t in np.linspace(k.t_impact, t_post, 9):
        assert clearance(t, k) >= -1e-6
    # 1 % more extension than the cut would touch it somewhere
    more = dataclasses.replace(k, knee_gain=k.knee_gain - 0.01 * d.knee_extension)
    assert min(clearance(t, more) for t in np.linspace(k.t_impact, t_post, 21)) < 0.0


def test_more_hip_torque_gives_a_faster_kick_and_a_longer_budget_too():
    serial, _ = derive(ADULT135)
    pk, _ = derive(ADULT135_PK)
    strong, _ = derive(build_adult135_pk(servos={"hip_yaw": 1, "hip_roll": 2, "thigh_pitch": 8, "shank_pitch": 8,
                                                 "ankle_roll": 2}, name="strong"))
    assert serial.omega_k < pk.omega_k < strong.omega_k
    slow, _ = derive(ADULT135_PK, f_g=0.4)
    assert slow.omega_k > pk.omega_k and slow.t_k == pytest.approx(1 / 0.4, rel=1e-6)


def test_gravity_resists_a_forward_swing():
    ctrl = Controller(ControllerConfig(), robot=ADULT135)
    q = ctrl.standing_pose()
    legs = [ADULT135.joint_names.index(f"r_{j}") for j in ("hip_yaw", "hip_roll", "hip_pitch", "knee_pitch",
                                                            "ankle_pitch", "ankle_roll")]
    torques = []
    for theta in (-0.3, 0.3):
        qq = q.copy()
        qq[legs] = kick_plan.swing_pose("right", theta, 0.60, R_B, 0.10)
        torques.append(kick_plan.leg_gravity_torque(ADULT135, "right", qq))
    assert torques[0] < 0 < torques[1]


def test_a_kick_step_too_short_for_any_kick_is_an_error():
    with pytest.raises(ValueError, match="no maximum-impulse kick fits a 2.4 Hz"):
        derive(ADULT135, f_g=2.4)
    with pytest.raises(ValueError, match="kick_step_hz"):
        derive(ADULT135, f_g=3.0)


def test_scenario_plan_robot_refuses_the_keys_it_derives():
    base = {"scenario": {"name": "s"}, "placement": {"kind": "fixed", "x_b": 0.2}}
    sc = parse({**base, "kick": [{"name": "k", "approach": "max_impulse", "plan": "robot"}]}, "s.toml")
    assert sc.kicks[0].plan == "robot" and sc.kicks[0].kick_step_hz == 0.7
    with pytest.raises(ScenarioError, match=r"s.toml.*kick\[0\].omega_k.*derives it"):
        parse({**base, "kick": [{"name": "k", "approach": "max_impulse", "plan": "robot", "omega_k": 3.0}]}, "s.toml")
    with pytest.raises(ScenarioError, match=r"kick\[0\].plan.*'explicit', 'robot'"):
        parse({**base, "kick": [{"name": "k", "approach": "max_impulse", "plan": "tuned"}]}, "s.toml")


def test_the_paper_scenario_names_the_derived_kick_the_papers():
    sc = load(Path(__file__).resolve().parents[1] / "scenarios" / "paper_table1.toml")
    by = {k.name: k for k in sc.kicks}
    assert sc.robot == "adult135_pk"
    assert by["max_impulse"].plan == "robot" and by["max_impulse_as_written"].plan == "explicit"
    assert dataclasses.asdict(by["max_impulse_as_written"])["alpha_scale"] == 1.0
