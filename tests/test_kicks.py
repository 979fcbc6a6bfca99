"""The maximum-impulse kick's phases against hand-computed numbers, and the waveform."""
import math

import numpy as np
import pytest

from kickbench.core import kicks
from kickbench.core.kicks import MaxImpulseKick, WaveformKick, max_impulse_angle, swing_offset


def _kick(**kw):
    base = dict(r_b=0.11, x_b=0.20, z_h=0.60, omega_k=4.0, alpha_k=20.0, theta_ext=0.1)
    base.update(kw)
    return MaxImpulseKick(**base)


def test_phase_numbers_by_hand():
    k = _kick()
    # theta_k = atan2(0.09, 0.49); t_sw = 4/20 = 0.2 s; theta_sw = 20 * 0.04 / 2 = 0.4 rad
    assert k.theta_k == pytest.approx(math.atan2(0.09, 0.49))
    assert k.t_sw == pytest.approx(0.2)
    assert k.theta_sw == pytest.approx(0.4)
    assert k.theta_pre == pytest.approx(k.theta_k - 0.4)
    assert k.t_pre == pytest.approx(2 * math.sqrt(abs(k.theta_pre) / 20.0))
    assert k.t_ext == pytest.approx(0.1 / 4.0)
    assert k.theta_ret == pytest.approx(k.theta_k + 0.1)
    assert k.theta_post == pytest.approx(k.theta_ret + k.theta_sw)
    assert k.t_ret == pytest.approx(0.2 + 2 * math.sqrt(k.theta_post / 20.0))
    assert k.t_k == pytest.approx(k.t_pre + k.t_sw + k.t_ext + k.t_ret)
    assert k.f_g == pytest.approx(1 / k.t_k)


@pytest.mark.parametrize("x_b", [0.20, 0.45])  # with and without a Prepare phase
def test_angle_is_continuous_starts_and_ends_at_rest(x_b):
    k = _kick(x_b=x_b)
    assert k.prepare == (x_b == 0.20)
    p = k.param(0.0)
    ts = np.arange(0.0, k.t_k + 1e-4, 1e-4)
    th, om = (np.array(v) for v in zip(*[max_impulse_angle(np, p, t) for t in ts]))
    assert th[0] == pytest.approx(0.0, abs=1e-9) and om[0] == pytest.approx(0.0, abs=1e-9)
    end_th, end_om = max_impulse_angle(np, p, k.t_k - 1e-9)
    assert end_th == pytest.approx(0.0, abs=1e-6) and end_om == pytest.approx(0.0, abs=1e-5)
    assert max_impulse_angle(np, p, k.t_k + 0.1)[0] == 0.0
    # Continuity: no jumps larger than what omega and alpha allow in one sample.
    assert np.abs(np.diff(th)).max() <= k.omega_k * 1e-4 + 1e-9
    assert np.abs(np.diff(om)).max() <= k.alpha_k * 1e-4 + 1e-6
    # Peak speed is omega_k (the Return never exceeds it), reached at theta_k at the planned impact time.
    assert np.abs(om).max() == pytest.approx(k.omega_k, rel=1e-3)
    assert k.return_capped == (x_b == 0.45)
    th_i, om_i = max_impulse_angle(np, p, k.t_impact)
    assert th_i == pytest.approx(k.theta_k, abs=1e-6) and om_i == pytest.approx(k.omega_k, abs=1e-6)
    assert th.max() == pytest.approx(k.theta_post, abs=1e-6)
    if k.prepare:
        assert th.min() == pytest.approx(k.theta_pre, abs=1e-6)
    else:
        assert th.min() >= -1e-12 and k.t_pre == 0.0
        assert k.t_sw == pytest.approx(k.omega_k / k.alpha_k + (k.theta_k - k.theta_sw) / k.omega_k)


def test_planned_foot_meets_the_ball_at_theta_k():
    """At theta_k, Eq. 9's offsets put the foot tip on the ball's surface: within
    2 mm at the paper scenario's 9 cm gap; for any gap the foot meets the ball
    before theta_ret, inside the Continue phase that absorbs timing errors."""
    from kickbench.core.robot import FOOT_HEIGHT
    from kickbench.kick_scenario import KickGait
    lift = KickGait().kick_lift  # the kick step's own swing height, near its peak at impact
    for x_b, tol in ((0.15, 0.001), (0.2, 0.002), (0.3, 0.02)):
        k = _kick(x_b=x_b)
        gap = x_b - k.r_b
        x_o = k.radius * math.sin(k.theta_k)
        z_o = k.radius * (1 - math.cos(k.theta_k))
        # the foot's front face spans the ball's centre height, so contact is at the gap
        assert z_o + lift < k.r_b < z_o + lift + FOOT_HEIGHT
        assert x_o == pytest.approx(gap, abs=tol)
        theta_hit = math.asin(gap / k.radius)
        assert k.theta_k <= theta_hit <= k.theta_ret


def test_literal_eq1_would_be_absurd():
    k = _kick()
    literal = math.atan2(k.z_h - k.r_b, k.x_b - k.r_b)
    assert math.degrees(literal) > 75 and math.degrees(k.theta_k) < 15


def test_alpha_from_the_description_not_a_literal():
    mujoco = pytest.importorskip("mujoco")
    from kickbench.core.controller import Controller
    from kickbench.core.mjcf import compile_scene
    from kickbench.core.robot import ADULT135, JOINT_NAMES, NO_LOAD_SPEED, STALL_TORQUE, Scene
    q = Controller().standing_pose()
    i_l = kicks.leg_inertia("right", q)
    # Independent check with MuJoCo's own body frames and inertias.
    m = compile_scene(Scene(), fixed_base=True, base_height=0.0)[0]
    d = mujoco.MjData(m)
    for n, v in zip(JOINT_NAMES, q):
        d.qpos[m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)]] = v
    mujoco.mj_kinematics(m, d)
    hip = d.xanchor[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "r_hip_pitch")]
    axis = d.xaxis[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "r_hip_pitch")]
    total = 0.0
    for name in ("r_thigh", "r_shank", "r_ankle_link", "r_foot"):
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
        R = d.ximat[b].reshape(3, 3)
        inertia = R @ np.diag(m.body_inertia[b]) @ R.T
        r = d.xipos[b] - hip
        total += axis @ inertia @ axis + m.body_mass[b] * (r @ r - (r @ axis) ** 2)
    assert i_l == pytest.approx(total, rel=1e-9)
    k = kicks.plan_max_impulse("right", q, 0.11, 0.2, 0.6)
    tau = STALL_TORQUE * ADULT135.joint("r_hip_pitch").servos / 2  # omega_k = no-load: half the stall torque on average
    assert k.omega_k == NO_LOAD_SPEED
    assert k.alpha_k == pytest.approx(tau / i_l)
    with pytest.raises(ValueError, match="no-load"):
        kicks.plan_max_impulse("right", q, 0.11, 0.2, 0.6, omega_k=5.0)


def test_waveform_backswing_then_forward_peak():
    wf = WaveformKick(forward=0.2, backswing=0.05, peak=0.55, width=0.25, lift=0.03)
    ds, ss = 0.08, 0.33
    p = wf.param(ds, ss)
    taus = np.linspace(0, ds + ss, 400)
    dx = np.array([swing_offset(np, kicks.WAVEFORM, p, t)[0] for t in taus])
    dz = np.array([swing_offset(np, kicks.WAVEFORM, p, t)[1] for t in taus])
    assert dx[0] == 0.0 and abs(dx[-1]) < 1e-9 and dz.min() >= 0.0
    i_min, i_max = dx.argmin(), dx.argmax()
    assert dx[i_min] == pytest.approx(-0.05, abs=1e-3) and dx[i_max] == pytest.approx(0.2, abs=1e-3)
    assert i_min < i_max  # backswing first
    assert (taus[i_max] - ds) / ss == pytest.approx(0.55, abs=0.01)


@pytest.mark.parametrize("peak,width", [(0.6, 0.4), (0.5, 0.5), (0.7, 0.3)])
def test_waveform_starts_smoothly(peak, width):
    """No jump when the kick step begins: zero through double support, then a
    reference that leaves zero with zero slope (the old backswing began at -5 cm
    for peak 0.6, width 0.4)."""
    wf = WaveformKick(forward=0.1, backswing=0.1, peak=peak, width=width, lift=0.03)
    ds, ss = 0.08, 0.33
    p = wf.param(ds, ss)
    taus = np.linspace(0.0, ds + 0.02 * ss, 200)
    dx = np.array([swing_offset(np, kicks.WAVEFORM, p, t)[0] for t in taus])
    assert np.all(dx[taus <= ds] == 0.0)
    # a raised cosine leaves zero quadratically: 2 % into the single support it is at
    # most 0.5 (1 - cos(0.1 pi)) = 2.4 % of the backswing (the narrowest, 0.2-wide bump)
    assert np.abs(dx).max() < 0.03 * wf.backswing
    assert np.abs(np.diff(dx)).max() < 1e-3  # no jump (the old one was 50 mm)


def test_swing_offset_jits_and_matches_numpy():
    jax = pytest.importorskip("jax")
    jnp = jax.numpy
    k = _kick()
    p = k.param(0.05)
    f = jax.jit(lambda kind, par, tau: jnp.stack(swing_offset(jnp, kind, par, tau)))
    for tau in np.linspace(0.0, k.t_k + 0.2, 37):
        ref = np.array(swing_offset(np, kicks.MAX_IMPULSE, p, tau))
        got = np.asarray(f(kicks.MAX_IMPULSE, jnp.asarray(p), tau))
        assert np.abs(got - ref).max() < 1e-5
    assert np.all(np.asarray(f(kicks.NONE, jnp.asarray(p), 0.3)) == 0.0)


@pytest.mark.parametrize("peak, width", [(0.7, 0.5), (0.8, 0.5), (0.9, 0.3), (0.5, 0.3)])
def test_waveform_ends_at_touch_down(peak, width):
    """The forward bump is over when the foot lands: zero offset (dx and dz) with zero
    slope at the end of the single support, so the landed foot's reference does not jump
    back (peak 0.8, width 0.5 used to land 13 cm forward of the planned step). Its rise
    keeps the full width."""
    wf = WaveformKick(forward=0.2, backswing=0.05, peak=peak, width=width, lift=0.03)
    ds, ss = 0.08, 0.33
    p = wf.param(ds, ss)
    end = ds + ss
    for t in (end, end + 0.01):
        dx, dz, _ = swing_offset(np, kicks.WAVEFORM, p, t)
        assert abs(dx) < 1e-12 and abs(dz) < 1e-12
    h = 1e-4 * ss  # zero slope at touch-down: the offset leaves quadratically
    assert swing_offset(np, kicks.WAVEFORM, p, end - h)[0] < 1e-5 * wf.forward
    # the rise is unchanged: at s = peak - width / 2 the bump is at half height
    s_half = peak - width / 2
    dx_half = swing_offset(np, kicks.WAVEFORM, p, ds + s_half * ss)[0]
    back = swing_offset(np, kicks.WAVEFORM, WaveformKick(0.0, 0.05, peak, width, 0.0).param(ds, ss), ds + s_half * ss)[0]
    assert dx_half - back == pytest.approx(0.5 * wf.forward, rel=1e-9)
    assert swing_offset(np, kicks.WAVEFORM, p, ds + peak * ss)[0] == pytest.approx(wf.forward)


def test_explicit_plan_tau_h_is_the_running_robots():
    """Eq. 4's tau_h for the explicit plans comes from the robot that runs them: the
    hip's 2 servos on serial adult135, thigh + shank (4 + 4 servos) on adult135_pk,
    averaged along the torque-speed line from rest to omega_k."""
    from kickbench.core.controller import Controller
    from kickbench.core.robot import ADULT135, NO_LOAD_SPEED, STALL_TORQUE, robot_by_name
    pk = robot_by_name("adult135_pk")
    for omega in (2.0, NO_LOAD_SPEED):
        line = 1.0 - omega / (2.0 * NO_LOAD_SPEED)
        assert kicks.hip_torque("right", omega) == pytest.approx(2 * STALL_TORQUE * line)
        assert kicks.hip_torque("right", omega, ADULT135) == pytest.approx(2 * STALL_TORQUE * line)
        assert kicks.hip_torque("left", omega, pk) == pytest.approx(8 * STALL_TORQUE * line)
    q = Controller(robot=pk).standing_pose()
    k = kicks.plan_max_impulse("right", q, 0.11, 0.2, 0.6, robot=pk)
    assert k.alpha_k == pytest.approx(kicks.hip_torque("right", NO_LOAD_SPEED, pk) / kicks.leg_inertia("right", q, pk))
    serial = kicks.plan_max_impulse("right", Controller().standing_pose(), 0.11, 0.2, 0.6)
    assert k.alpha_k > 3.5 * serial.alpha_k
