"""Eqs. 1-9 in the lateral plane and in between (core.kick_plan.derive_directional,
docs/kicks.md, "Lateral and omnidirectional"), tested the way the sagittal plan is
(tests/test_kick_plan.py, tests/test_kicks.py)."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from kickbench.core import kick_plan, kicks
from kickbench.core.controller import Controller, ControllerConfig
from kickbench.core.kinematics import hip_point, leg_fk, link_frames
from kickbench.core.robot import (ADULT135, ADULT135_PK, ANKLE_TO_SOLE, FOOT_HEIGHT, FOOT_WIDTH, FOOT_X_OFFSET,
                                  JOINT_NAMES, STALL_TORQUE)

R_B, X_B, SD = 0.11, 0.20, 0.01


def _ctrl(robot):
    return Controller(ControllerConfig(), robot=robot)


def derive(robot=ADULT135_PK, deg=90.0, x_b=X_B, f_g=0.7, **kw):
    ctrl = _ctrl(robot)
    cfg = ctrl.config
    return kick_plan.derive_directional(robot, "right", ctrl.standing_pose(), R_B, x_b, cfg.hip_height,
                                        cfg.gait.foot_y, SD, f_g, math.radians(deg), **kw)


@pytest.mark.parametrize("beta", [math.pi / 2, -math.pi / 2, -math.pi / 4, 0.3])
def test_swing_pose_puts_the_ankle_on_the_turned_circle(beta):
    """Eq. 9's circle laid along (cos beta, sin beta): the ankle moves R sin theta along it,
    rises R (1 - cos theta), the foot stays flat (the controller's IK)."""
    z_h, foot_y = 0.60, 0.10
    radius = z_h - R_B
    for theta in (-0.04, 0.0, 0.18, 0.45):
        ankle, r_foot = leg_fk(np, kick_plan.swing_pose("right", theta, z_h, R_B, foot_y, beta))
        along = radius * math.sin(theta)
        want = np.array([-FOOT_X_OFFSET + along * math.cos(beta), -foot_y - hip_point("right")[1] + along * math.sin(beta),
                         ANKLE_TO_SOLE - z_h + radius * (1 - math.cos(theta))])
        assert np.allclose(ankle, want, atol=1e-9) and np.allclose(r_foot, np.eye(3), atol=1e-9)
    # beta = 0 is the sagittal circle, bit for bit
    assert np.array_equal(kick_plan.swing_pose("right", 0.2, z_h, R_B, foot_y, 0.0),
                          kick_plan.swing_pose("right", 0.2, z_h, R_B, foot_y))


def test_direction_zero_is_the_sagittal_plan():
    """At 0 deg the joint-by-joint Eq. 4 is derive_max_impulse's (tau_h - tau_g) / (c I_l):
    the hip pitch binds, the hip roll's share of the swing is 0.7 % and changes omega_k by
    less than 0.1 %."""
    ctrl = _ctrl(ADULT135_PK)
    cfg = ctrl.config
    k0, d0 = kick_plan.derive_max_impulse(ADULT135_PK, "right", ctrl.standing_pose(), R_B, X_B, cfg.hip_height,
                                          cfg.gait.foot_y, SD, 0.7)
    k, d = derive(deg=0.0)
    assert k.direction == 0.0 and d.beta == 0.0 and d.limited_by == "kick step"
    for a, b in ((k.omega_k, k0.omega_k), (k.alpha_k, k0.alpha_k), (d.c_hip, d0.c_hip), (d.leg_inertia, d0.leg_inertia),
                 (d.gravity_torque, d0.gravity_torque), (d.tau_h, d0.tau_h), (k.t_k, k0.t_k)):
        assert a == pytest.approx(b, rel=1e-3)
    assert k.knee_gain == pytest.approx(k0.knee_gain, rel=1e-6) and k.theta_k == k0.theta_k
    assert min(d.joint_alpha, key=d.joint_alpha.get) == "r_hip_pitch"
    from kickbench.kick_trial import impact_centring_wait
    assert impact_centring_wait(k0, 0.7) == 0.0  # the sagittal plan fills its kick step: no wait, the paper's timing


def test_lateral_eq4_is_the_hip_roll_servos_over_the_leg_inertia_about_the_roll_axis():
    """Sideways the hip roll moves the leg (v_roll = 0.95 of the swing rate, the pitch 0.05):
    alpha_k = (tau_roll(|v_roll| omega_k) - tau_g) / |a_roll . I omega_l|, by hand from the
    description; tau_roll is the hip roll's 2 servos on the torque-speed line (25.8 N m
    stall), against the 8 of the pitch (thigh + shank) that bind forward."""
    robot = ADULT135_PK
    k, d = derive(robot, 90.0)
    assert kick_plan.joint_swing_torque(robot, "r_hip_roll", 0.0) == pytest.approx(2 * STALL_TORQUE)
    assert kick_plan.joint_swing_torque(robot, "r_hip_pitch", 0.0) == pytest.approx(8 * STALL_TORQUE)
    assert min(d.joint_alpha, key=d.joint_alpha.get) == "r_hip_roll" and k.alpha_k == d.joint_alpha["r_hip_roll"]
    v_yaw, v_roll, v_pitch = d.hip_rates
    assert abs(v_yaw) < 1e-6 and 0.9 < -v_roll < 1.0 and abs(v_pitch) < 0.1  # right leg outwards: roll negative
    # by hand: the leg below the hip roll joint about the hip point, armature held in the links
    q = dict(zip(JOINT_NAMES, _ctrl(robot).standing_pose()))
    frames = link_frames(q, robot=robot)
    a_roll = frames["r_hip_yaw_link"][1] @ np.array([1.0, 0.0, 0.0])
    a_pitch = frames["r_hip_roll_link"][1] @ np.array([0.0, 1.0, 0.0])
    w_leg = v_roll * a_roll + v_pitch * a_pitch
    below = ["r_thigh", "r_shank", "r_ankle_link", "r_foot"]
    lever = a_roll @ (kick_plan._inertia_tensor(robot, below, q, hip_point("right")) @ w_leg
                      + kick_plan._inertia_tensor(robot, ["r_hip_roll_link"], q, hip_point("right")) @ (v_roll * a_roll))
    # the roll share of the leg's composite inertia: within 10 % of the composite about the roll axis alone
    from kickbench.core.kinematics import composite_inertia
    i_roll = composite_inertia(below + ["r_hip_roll_link"], q, hip_point("right"), a_roll, robot=robot)
    assert abs(lever) == pytest.approx(abs(v_roll) * i_roll, rel=0.1)
    tau = 2 * STALL_TORQUE * (1 - abs(v_roll) * k.omega_k / 3.87)
    weight = (d.joint_alpha["r_hip_roll"] * abs(lever) - tau) * -1  # what the plan held for the leg's weight
    assert 0.0 <= weight < 5.0  # N m: the leg's weight about the roll axis at theta_k (a 3.4 kg leg a few cm out)
    assert k.alpha_k == pytest.approx((tau - weight) / abs(lever), rel=1e-9)
    # the torque left about the swing axis is alpha c I_l, as in the sagittal plan
    assert d.tau_h == pytest.approx(k.alpha_k * d.c_hip * d.leg_inertia, rel=1e-9)


def test_lateral_inertia_matches_mujocos_compiled_bodies():
    """I_l about the hip roll axis from the description equals MuJoCo's compiled body
    inertias about that axis (armature held in the links as the engines integrate it)."""
    mujoco = pytest.importorskip("mujoco")
    from kickbench.core.kinematics import composite_inertia
    from kickbench.core.mjcf import compile_scene
    from kickbench.core.robot import Scene
    q = _ctrl(ADULT135_PK).standing_pose()
    names = ["r_hip_roll_link", "r_thigh", "r_shank", "r_ankle_link", "r_foot"]
    qd = dict(zip(JOINT_NAMES, q))
    axis = link_frames(qd, robot=ADULT135_PK)["r_hip_yaw_link"][1] @ np.array([1.0, 0.0, 0.0])
    ours = composite_inertia(names, qd, hip_point("right"), axis, robot=ADULT135_PK)
    m = compile_scene(Scene(robot=ADULT135_PK), fixed_base=True, base_height=0.0)[0]
    d = mujoco.MjData(m)
    for n, v in zip(JOINT_NAMES, q):
        d.qpos[m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)]] = v
    mujoco.mj_kinematics(m, d)
    j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "r_hip_roll")
    hip, ax = d.xanchor[j], d.xaxis[j]
    total = 0.0
    for name in names:
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
        R = d.ximat[b].reshape(3, 3)
        inertia = R @ np.diag(m.body_inertia[b]) @ R.T
        r = d.xipos[b] - hip
        total += ax @ inertia @ ax + m.body_mass[b] * (r @ r - (r @ ax) ** 2)
    assert np.allclose(ax, axis, atol=1e-9) and ours == pytest.approx(total, rel=1e-6)


@pytest.mark.parametrize("deg", [15.0, 45.0, 90.0])
def test_planned_foot_meets_the_ball_at_theta_k(deg):
    """Eq. 1 along the target: at theta_k the strike point (tip, front-outer edge or outer
    side) has moved R sin theta_k along the direction, the gap to the ball within 2 mm at
    the scenario's 9 cm, before theta_ret; and the foot box spans the ball's centre height
    there, with the kick step's own lift (raised cosine over the single support) at the
    planned impact. Without the wait that centres the impact in the single support
    (kick_trial.impact_centring_wait) the sideways swing would meet the ball at 34 % of it,
    the lift still rising, the box's top edge 0.5 mm below the ball's centre."""
    from kickbench.kick_scenario import KickGait
    from kickbench.kick_trial import impact_centring_wait
    k, d = derive(deg=deg)
    gap = X_B - R_B
    assert k.radius * math.sin(k.theta_k) == pytest.approx(gap, abs=0.002)
    assert k.theta_k <= math.asin(gap / k.radius) <= k.theta_ret
    wait = impact_centring_wait(k, 0.7)
    assert wait > 0 and wait + k.t_k <= 1 / 0.7 + 1e-9
    s = (wait + k.t_impact) / (wait + k.t_k)
    assert s == pytest.approx(0.5)
    lift = KickGait().kick_lift * 0.5 * (1 - math.cos(2 * math.pi * s)) + k.radius * (1 - math.cos(k.theta_k))
    assert lift < R_B < lift + FOOT_HEIGHT
    early = k.t_impact / k.t_k
    assert KickGait().kick_lift * 0.5 * (1 - math.cos(2 * math.pi * early)) < lift
    # the strike point, and the direction of the offset in the foot frame
    sp = kick_plan.strike_point("right", math.radians(deg))
    assert sp[1] == pytest.approx(-FOOT_WIDTH / 2) and d.beta == pytest.approx(-math.radians(deg))
    p = k.param(0.05)
    dx, dy, dz, _ = kicks.kick_offset(np, kicks.MAX_IMPULSE, p, 0.05 + k.t_impact)
    assert math.hypot(dx, dy) == pytest.approx(k.radius * math.sin(k.theta_k), rel=1e-6)
    assert math.atan2(dy, dx) == pytest.approx(d.beta, abs=1e-9)


def test_the_prepare_keeps_clear_of_the_stance_foot():
    """Sideways the Prepare swings the foot towards the stance foot: the plan stops it
    FOOT_CLEARANCE short (room 1 cm of the 3 cm gap between feet at +-0.10 m), which is
    what limits omega_k; more room (a lower clearance) gives a faster kick, and without
    the limit the leg's roll range binds: the ankle roll that keeps the foot flat (+-0.6 rad)
    before the hip roll (-0.75 outwards)."""
    k, d = derive(deg=90.0)
    room = kick_plan.inward_room(0.10)
    assert room == pytest.approx(0.2 - FOOT_WIDTH - kick_plan.FOOT_CLEARANCE)
    assert d.limited_by == "clearance" and k.prepare
    assert d.inward_travel == pytest.approx(k.radius * math.sin(-k.theta_pre)) and d.inward_travel <= room + 1e-9
    assert k.theta_pre >= d.theta_pre_min - 1e-9 and d.inward_travel > 0.9 * room  # it uses what it may
    roomy, dr = derive(deg=90.0, clearance=-1.0)
    assert roomy.omega_k > k.omega_k and dr.limited_by == "joint r_ankle_roll"
    for plan in (d, dr):
        for j, (a, b) in plan.joint_extremes.items():
            jt = ADULT135_PK.joint(f"r_{j}")
            assert jt.lower - 1e-9 <= a <= b <= jt.upper + 1e-9
    assert dr.joint_extremes["ankle_roll"][1] == pytest.approx(ADULT135_PK.joint("r_ankle_roll").upper, abs=0.01)
    assert -0.75 < dr.joint_extremes["hip_roll"][0] < -0.55
    # forward the Prepare swings backwards: no clearance limit
    assert derive(deg=0.0)[1].theta_pre_min == -math.inf


def test_a_narrower_hip_roll_range_limits_the_sideways_kick():
    """The hip roll's outward range bounds theta_post sin(direction): a robot whose right
    hip roll stops at -0.3 rad kicks sideways more slowly, and its plan stays inside."""
    def narrow(link):
        if link.joint is not None and link.joint.name == "r_hip_roll":
            return dataclasses.replace(link, joint=dataclasses.replace(link.joint, lower=-0.3))
        return link
    robot = dataclasses.replace(ADULT135_PK, links=tuple(narrow(link) for link in ADULT135_PK.links), name="narrow")
    k, d = derive(robot, 90.0)
    assert d.limited_by == "joint r_hip_roll" and d.joint_extremes["hip_roll"][0] >= -0.3 - 1e-9
    assert k.omega_k < derive(ADULT135_PK, 90.0)[0].omega_k


@pytest.mark.parametrize("robot", [ADULT135, ADULT135_PK], ids=lambda r: r.name)
def test_every_direction_plans_a_kick_inside_the_budget_and_the_ceiling(robot):
    """0 to 90 deg: alpha_k is the weakest hip joint's, omega_k below the actuators' ceiling,
    t_k within the 0.7 Hz kick step, the knee modifier holding the knee at impact."""
    for deg in (0, 15, 30, 45, 60, 75, 90):
        k, d = derive(robot, float(deg))
        assert 0 < k.omega_k <= d.omega_ceiling and k.t_k <= 1 / 0.7 + 1e-9
        assert k.alpha_k == pytest.approx(min(d.joint_alpha.values()))
        rates = kick_plan.swing_rates("right", k.theta_k, k.z_h, R_B, 0.10, beta=d.beta)
        assert rates[3] + k.knee_gain == pytest.approx(0.0, abs=1e-9)


def test_kick_offset_turns_the_sagittal_offset_and_leaves_it_bit_for_bit():
    """kick_offset lays swing_offset's horizontal offset along beta; a parameter vector
    without a direction (every plan before directions) gives dy = 0 and dx = the sagittal
    offset exactly."""
    k = kicks.MaxImpulseKick(r_b=0.11, x_b=0.2, z_h=0.6, omega_k=3.0, alpha_k=12.0, theta_ext=0.04, knee_gain=-0.3)
    p = k.param(0.05)
    assert p[kicks.DIRECTION] == 0.0
    wf = kicks.WaveformKick(0.2, 0.05, 0.8, 0.5, 0.03).param(0.08, 0.33)
    for kind, par in ((kicks.MAX_IMPULSE, p), (kicks.WAVEFORM, wf)):
        turned = kicks.with_direction(par, -math.pi / 3)
        for tau in np.linspace(0.0, 1.2, 25):
            along, dz, dk = kicks.swing_offset(np, kind, par, tau)
            dx, dy, dz2, dk2 = kicks.kick_offset(np, kind, par, tau)
            assert dx == along and dy == 0.0 and dz2 == dz and dk2 == dk
            tx, ty, tz, tk = kicks.kick_offset(np, kind, turned, tau)
            assert tx == pytest.approx(along * 0.5) and ty == pytest.approx(-along * math.sqrt(3) / 2)
            assert tz == dz and tk == dk
    jax = pytest.importorskip("jax")
    jnp = jax.numpy
    f = jax.jit(lambda par, tau: jnp.stack(kicks.kick_offset(jnp, kicks.MAX_IMPULSE, par, tau)))
    turned = kicks.with_direction(p, -1.2)
    for tau in np.linspace(0.0, k.t_k + 0.2, 17):
        assert np.abs(np.asarray(f(jnp.asarray(turned), tau)) - np.array(kicks.kick_offset(np, kicks.MAX_IMPULSE, turned,
                                                                                          tau))).max() < 1e-5
