"""The kicking foot yawed for a directional kick (docs/kicks.md, "The kicking foot yawed"): the
hip yaw, the leg chain's first joint, turns the leg so that the hip pitch's 8 servos swing the
foot towards the target. Measured on MuJoCo it does not pay (the docs' table), so the shipped
plan leaves it off (kickbench.kick_trial.FOOT_YAW); these tests hold the plan and its
execution to what the derivation says, and the shipped plan to what it was."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from kickbench import kick_trial
from kickbench.core import kick_plan, kicks
from kickbench.core.controller import Controller, ControllerConfig
from kickbench.core.robot import ADULT135_PK, FOOT_LENGTH, FOOT_WIDTH, FOOT_X_OFFSET
from kickbench.scenario import load
from kickbench.trials import controller_for

ROOT = Path(__file__).resolve().parents[1]
R_B, X_B, SD = 0.11, 0.20, 0.01


def derive(deg, yaw=True):
    ctrl = Controller(ControllerConfig(), robot=ADULT135_PK)
    cfg = ctrl.config
    psi = math.radians(deg)
    phi = kick_plan.foot_yaw_for(ADULT135_PK, "right", psi) if yaw else 0.0
    return kick_plan.derive_directional(ADULT135_PK, "right", ctrl.standing_pose(), R_B, X_B, cfg.hip_height,
                                        cfg.gait.foot_y, SD, 0.7, psi, foot_yaw=phi)


def test_the_shipped_plan_does_not_yaw():
    assert kick_trial.FOOT_YAW is False
    sc = load(ROOT / "scenarios" / "omnidirectional.toml")
    ctrl = controller_for(sc)
    for k in sc.kicks:
        su = kick_trial.setup_kick(sc, k, ctrl, 0, 11)
        assert su.foot_yaw == 0.0 and su.yaw_time == 0.0 and math.isnan(su.t_place)
        assert not np.any(su.plan.kick_param[:, [kicks.FOOT_YAW, kicks.FOOT_YAW_TIME]])


def test_yaw_zero_is_the_unyawed_derivation_bit_for_bit():
    for deg in (15, 45, 90):
        k0, d0 = derive(deg, yaw=False)
        ctrl = Controller(ControllerConfig(), robot=ADULT135_PK)
        cfg = ctrl.config
        k1, d1 = kick_plan.derive_directional(ADULT135_PK, "right", ctrl.standing_pose(), R_B, X_B, cfg.hip_height,
                                              cfg.gait.foot_y, SD, 0.7, math.radians(deg))
        assert k0 == k1 and d0.joint_alpha == d1.joint_alpha and d0.foot_yaw == 0.0


def test_the_foot_yaw_is_the_hip_yaw_range_at_most():
    j = ADULT135_PK.joint("r_hip_yaw")
    assert kick_plan.foot_yaw_range(ADULT135_PK, "right") == pytest.approx(-j.lower, abs=2e-6)
    assert kick_plan.foot_yaw_for(ADULT135_PK, "right", math.radians(30)) == pytest.approx(math.radians(30))
    assert kick_plan.foot_yaw_for(ADULT135_PK, "right", math.pi / 2) < -j.lower


def test_yaw_widening_keeps_the_inner_edge_where_the_straight_foot_had_it():
    """The foot box turned by phi about the ankle and shifted out by yaw_widening reaches no
    further towards the other foot (+y for the right foot) than the straight foot's W / 2."""
    xs = np.array([FOOT_X_OFFSET - FOOT_LENGTH / 2, FOOT_X_OFFSET + FOOT_LENGTH / 2])
    corners = np.array([[x, y] for x in xs for y in (-FOOT_WIDTH / 2, FOOT_WIDTH / 2)])
    for phi in np.linspace(-math.pi / 2, 0.0, 13)[:-1]:  # the right foot turned outwards (clockwise)
        c, s = math.cos(phi), math.sin(phi)
        y = corners @ np.array([s, c]) + float(kicks.yaw_widening(np, phi))
        assert y.max() == pytest.approx(FOOT_WIDTH / 2, abs=1e-12)
    assert kicks.yaw_widening(np, 0.0) == 0.0


def test_kick_yaw_turns_before_the_kick_holds_and_turns_back():
    k = kicks.MaxImpulseKick(r_b=0.11, x_b=0.2, z_h=0.6, omega_k=3.0, alpha_k=25.0, theta_ext=0.04)
    p = k.param(0.6)
    assert kicks.kick_yaw(np, p, 0.3) == 0.0  # no yaw slot: none
    p[kicks.FOOT_YAW], p[kicks.FOOT_YAW_TIME] = -0.7, 0.4
    start, end = 0.6, 0.6 + k.t_k
    assert kicks.kick_yaw(np, p, 0.19) == 0.0 and kicks.kick_yaw(np, p, 0.4) == pytest.approx(-0.35)
    for tau in np.linspace(start, end, 7):
        assert kicks.kick_yaw(np, p, float(tau)) == pytest.approx(-0.7)
    assert kicks.kick_yaw(np, p, end + 0.2) == pytest.approx(-0.35) and kicks.kick_yaw(np, p, end + 0.41) == 0.0
    # the widening rides on dy, the sagittal offsets unchanged
    for tau in np.linspace(0.0, end + 0.5, 31):
        dx, dy, dz, dk = kicks.kick_offset(np, kicks.MAX_IMPULSE, p, float(tau))
        along, dz0, dk0 = kicks.swing_offset(np, kicks.MAX_IMPULSE, p, float(tau))
        assert dx == along and dz == dz0 and dk == dk0
        assert dy == pytest.approx(float(kicks.yaw_widening(np, kicks.kick_yaw(np, p, float(tau)))))


def test_at_45_deg_the_yawed_leg_swings_on_its_hip_pitch():
    """phi = 45 deg: the swing lies in the yawed leg's sagittal plane, the hip roll's share
    falls from 0.69 to under 0.05 per unit swing and the hip pitch binds; omega_k stays under
    the ceiling, the knee is held as in the sagittal plan, the hip yaw sits at -phi inside its
    range, and the planned foot is faster than the unyawed plan's."""
    k, d = derive(45.0)
    k0, d0 = derive(45.0, yaw=False)
    assert d.foot_yaw == pytest.approx(math.radians(45)) and d.swing_in_foot == pytest.approx(0.0, abs=1e-12)
    assert min(d.joint_alpha, key=d.joint_alpha.get) == "r_hip_pitch"
    assert min(d0.joint_alpha, key=d0.joint_alpha.get) == "r_hip_roll"
    assert abs(d.hip_rates[1]) < 0.05 < abs(d0.hip_rates[1])
    assert 0.0 < k.omega_k <= d.omega_ceiling and k.t_k <= 1 / 0.7 + 1e-9
    assert k.knee_gain == pytest.approx(-d.kappa)
    lo, hi = d.joint_extremes["hip_yaw"]
    assert lo == pytest.approx(-math.radians(45), abs=1e-9) and lo > ADULT135_PK.joint("r_hip_yaw").lower
    assert k.omega_k * k.radius > k0.omega_k * k0.radius


def test_at_90_deg_the_hip_yaw_range_leaves_the_roll_binding():
    """The hip yaw reaches 0.8 rad (45.8 deg): at 90 deg the swing runs 44.2 deg off the
    yawed leg's sagittal plane, so the hip roll still binds (with 0.66 of the swing instead
    of 0.95) and the knee follows the IK (the held knee would turn the rigid leg's path off
    the target)."""
    k, d = derive(90.0)
    assert d.foot_yaw == pytest.approx(0.8, abs=2e-6) and d.swing_in_foot == pytest.approx(math.pi / 2 - 0.8, abs=2e-6)
    assert min(d.joint_alpha, key=d.joint_alpha.get) == "r_hip_roll"
    assert 0.6 < abs(d.hip_rates[1]) < 0.7 and k.knee_gain == 0.0
    assert 0.0 < k.omega_k <= d.omega_ceiling
    for j, (lo, hi) in d.joint_extremes.items():
        joint = ADULT135_PK.joint(f"r_{j}")
        assert joint.lower <= lo and hi <= joint.upper, j


def test_the_yaw_turn_time_is_eq4_for_the_hip_yaw():
    ctrl = Controller(ControllerConfig(), robot=ADULT135_PK)
    cfg = ctrl.config
    t = kick_plan.foot_yaw_turn_time(ADULT135_PK, "right", ctrl.standing_pose(), 0.8, cfg.hip_height, R_B, cfg.gait.foot_y)
    alpha = 4 * 0.8 / t ** 2  # two halves of constant acceleration
    peak = math.sqrt(0.8 * alpha)
    assert 0.0 < peak < 3.87  # below the hip yaw's no-load speed
    assert kick_plan.foot_yaw_turn_time(ADULT135_PK, "right", ctrl.standing_pose(), 0.0, cfg.hip_height, R_B,
                                        cfg.gait.foot_y) == 0.0
    # a larger turn takes longer
    assert kick_plan.foot_yaw_turn_time(ADULT135_PK, "right", ctrl.standing_pose(), 0.4, cfg.hip_height, R_B,
                                        cfg.gait.foot_y) < t


def test_a_yawed_kick_step_plans_the_turns_and_places_the_ball_after_them(monkeypatch):
    monkeypatch.setattr(kick_trial, "FOOT_YAW", True)
    sc = load(ROOT / "scenarios" / "omnidirectional.toml")
    ctrl = controller_for(sc)
    kick = next(k for k in sc.kicks if k.name == "omni@45")
    su = kick_trial.setup_kick(sc, kick, ctrl, 0, 5)
    p = su.plan.kick_param[su.kick_step]
    assert su.foot_yaw == pytest.approx(-math.radians(45)) and p[kicks.FOOT_YAW] == su.foot_yaw
    assert p[kicks.FOOT_YAW_TIME] == su.yaw_time > 0.0
    ds = su.plan.ds[su.kick_step]
    wait = kick_trial.impact_centring_wait(su.mi, kick.kick_step_hz)
    assert p[0] == pytest.approx(ds + wait + su.yaw_time)
    assert su.step_duration == pytest.approx(ds + wait + 2 * su.yaw_time + su.mi.t_k)
    assert su.t_place == pytest.approx(su.plan.t0[su.kick_step] + p[0])
    # the toe's centre strikes (the swing lies in the yawed foot's sagittal plane)
    assert np.allclose(su.strike, kick_plan.strike_point("right", 0.0))


def test_the_controller_turns_the_foot_the_same_way_on_both_paths(monkeypatch):
    """A yawed kick step: the numpy fast path is the generic code bit for bit, and the swing
    leg's hip yaw reaches -phi."""
    from test_cpu_loop import GENERIC, _random_obs, same
    monkeypatch.setattr(kick_trial, "FOOT_YAW", True)
    sc = load(ROOT / "scenarios" / "omnidirectional.toml")
    ctrl = controller_for(sc)
    kick = next(k for k in sc.kicks if k.name == "omni@90")
    su = kick_trial.setup_kick(sc, kick, ctrl, 0, 5)
    plan = su.plan
    rng = np.random.default_rng(4)
    t_kick = plan.t0[su.kick_step] + plan.kick_param[su.kick_step][0]
    st = ctrl.init_state(np, plan)
    hip_yaw = kick_trial._leg(su.side)[0]
    yaws = []
    for o in _random_obs(rng, int((plan.t0[su.kick_step + 2]) / ctrl.config.dt), tilt=0.02):
        fast = ctrl.step(np, plan, st, o)
        assert same(fast, ctrl.step(GENERIC, plan, st, o)), float(st.t)
        if abs(float(fast[0].t) - t_kick) < 0.006:
            yaws.append(float(fast[1][hip_yaw]))
        st = fast[0]
    assert yaws and all(abs(y - su.foot_yaw) < 0.05 for y in yaws)
