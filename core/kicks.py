"""The two kicks, as offsets to the swing foot of the kick step.

`swing_offset(xp, kind, param, tau)` returns (dx, dz, dknee): sagittal offsets
of the swing foot (m, along the foot's forward axis and up) and a knee-angle
modifier (rad) at time `tau` since the kick step started. It is pure and
branch-free (xp = numpy or jax.numpy); `kind` and `param` come from the plan.

Maximum-impulse kick (Ficht & Behnke 2024, Eqs. 1-9)
-----------------------------------------------------
Kick angle (Eq. 1). The paper prints theta_k = atan2(z_h - r_b, x_b - r_b). With
Eq. 9 (x_o = R sin theta, z_o = R (1 - cos theta), R = z_h - r_b) theta is the
leg's swing angle from the vertical, so the argument order reads as atan2(x, y):
the leg line through the hip point, tilted by theta, reaches the height of the
ball's centre (r_b above the ground) at R tan theta ahead of the hip, which is
x_b - r_b (the gap between the foot tip and the ball) when

    theta_k = atan2(x_b - r_b, z_h - r_b).

Read literally (atan2(y, x)) the kick angle would be about 80 degrees for any
sensible ball distance. With Eq. 9's offsets the foot tip reaches R sin theta_k
ahead, short of the gap by R (tan - sin) theta_k (about 1 mm at a 9 cm gap);
tests/test_kicks.py checks that the planned foot meets the ball at theta_k.

Phases, each with constant acceleration +-alpha_k (Eqs. 2-8):
  Prepare (only if theta_pre < 0): -alpha to theta_pre / 2, +alpha to theta_pre at rest,
      t_pre = 2 sqrt(|theta_pre| / alpha);
  Swing: +alpha for t_sw = omega_k / alpha over theta_sw = alpha t_sw^2 / 2, reaching
      theta_k at omega_k;
  Continue: omega_k for t_ext = theta_ext / omega_k up to theta_ret = theta_k + theta_ext;
  Return: -alpha for t_sw to theta_post = theta_ret + theta_sw at rest, then back to zero in
      two symmetric halves, t_ret = t_sw + 2 sqrt(|theta_post| / alpha). Where those halves
      would swing back faster than omega_k (sqrt(alpha theta_post) > omega_k), the return
      accelerates to omega_k, cruises, and stops, so no phase exceeds the joint's speed.
  t_k = t_pre + t_sw + t_ext + t_ret and the kick step's gait frequency f_g = 1 / t_k.
When theta_pre >= 0 the swing-up is "on the way" (the case the paper leaves aside):
there is no Prepare phase; the leg accelerates from zero to omega_k (over theta_sw) and
cruises at omega_k until theta_k, so the swing lasts t_sw + (theta_k - theta_sw) / omega_k.

alpha_k = tau_h / I_l (Eq. 4): I_l is the kicking leg's composite inertia about the
hip pitch axis in the kick pose, from the robot description, plus the hip servos'
armature; tau_h is the servo model's hip-pitch torque averaged over the swing: on the
linear torque-speed line the torque available while accelerating from 0 to omega_k
averages stall (1 - omega_k / (2 omega_0)).

Waveform kick (the baseline)
----------------------------
Pavlichenko et al. 2023 give "parametric in-walk kicks through waveforms" without
a public definition. Ours: over the kick step's single support (nominal gait
frequency, phase s in [0, 1]), the swing foot gets

    dx(s) = -backswing * bump(s; c_back, w) + forward * bump(s; peak, w, w_fall)
    dz(s) = lift * bump(s; peak, w, w_fall)

with bump(s; c, w) = (1 + cos(pi (s - c) / w)) / 2 for |s - c| < w, else 0, and
c_back = peak - w; the forward bump falls over w_fall = min(w, 1 - peak) after its peak, so
it is over at touch-down: a smooth backswing, then a forward swing that peaks at `peak`,
added to the gait's normal swing trajectory. Amplitude and timing are parameters;
tools/tune_kick.py (kickbench/tuning.py) searches them for the strongest kick that does not fall.

Direction (the lateral and omnidirectional kicks, docs/kicks.md)
-----------------------------------------------------------------
Both kicks' horizontal offset runs along one horizontal direction of the foot frame,
beta = param[DIRECTION] (rad, + = the foot's left): `kick_offset` returns
(dx, dy, dz, dknee) with (dx, dy) = offset (cos beta, sin beta). For the maximum-impulse
kick this is Eq. 9's foot circle turned about the vertical through the hip into the
target direction: x_o, z_o of Eq. 9 with x_o laid along (cos beta, sin beta). beta = 0
(every kick planned before directions existed: the slot was zero) is the sagittal
kick, bit for bit (cos 0 = 1, sin 0 = 0).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .xputil import clip, fclip, fmax, fmin

NONE, MAX_IMPULSE, WAVEFORM = 0, 1, 2
N_PARAM = 17
DIRECTION = 15  # param slot of the kick direction beta in the foot frame (rad, + = left)
FOOT_YAW = 13  # param slot of the kicking foot's yaw phi about its ankle during the kick (rad, + = left; 0: none)
FOOT_YAW_TIME = 14  # param slot of the time the foot takes to turn by phi (before the Prepare) and back (after the Return)
ARM_SWING = 16  # param slot of the arms' counter-swing about the trunk's roll axis (rad, signed; 0: none; arm_swing below)


@dataclass(frozen=True)
class MaxImpulseKick:
    """Phase parameters of one maximum-impulse kick (all angles in rad)."""

    r_b: float
    x_b: float
    z_h: float
    omega_k: float
    alpha_k: float
    theta_ext: float
    knee_gain: float = 0.0
    direction: float = 0.0  # beta: the swing plane's direction in the foot frame (rad, + = left; 0 sagittal)

    @property
    def radius(self) -> float:
        """R = z_h - r_b, the lever of Eq. 9."""
        return self.z_h - self.r_b

    @property
    def theta_k(self) -> float:
        return math.atan2(self.x_b - self.r_b, self.z_h - self.r_b)

    @property
    def t_accel(self) -> float:
        return self.omega_k / self.alpha_k

    @property
    def theta_sw(self) -> float:
        return 0.5 * self.alpha_k * self.t_accel**2

    @property
    def prepare(self) -> bool:
        """True when theta_pre is not on the way (a swing-up is needed)."""
        return self.theta_k - self.theta_sw < 0.0

    @property
    def theta_pre(self) -> float:
        return self.theta_k - self.theta_sw if self.prepare else 0.0

    @property
    def t_pre(self) -> float:
        return 2.0 * math.sqrt(abs(self.theta_pre) / self.alpha_k)

    @property
    def t_sw(self) -> float:
        """Swing time: omega_k / alpha_k, plus the cruise when there is no Prepare."""
        cruise = 0.0 if self.prepare else (self.theta_k - self.theta_sw) / self.omega_k
        return self.t_accel + cruise

    @property
    def t_ext(self) -> float:
        return self.theta_ext / self.omega_k

    @property
    def theta_ret(self) -> float:
        return self.theta_k + self.theta_ext

    @property
    def theta_post(self) -> float:
        return self.theta_ret + self.theta_sw

    @property
    def return_capped(self) -> bool:
        """True when the symmetric return of Eq. 8 would swing back faster than
        omega_k (sqrt(alpha theta_post) > omega_k); the return then cruises at omega_k."""
        return math.sqrt(self.alpha_k * abs(self.theta_post)) > self.omega_k

    @property
    def t_ret(self) -> float:
        if not self.return_capped:
            return self.t_accel + 2.0 * math.sqrt(abs(self.theta_post) / self.alpha_k)
        cruise = (abs(self.theta_post) - self.omega_k**2 / self.alpha_k) / self.omega_k
        return self.t_accel + 2.0 * self.t_accel + cruise

    @property
    def t_k(self) -> float:
        return self.t_pre + self.t_sw + self.t_ext + self.t_ret

    @property
    def f_g(self) -> float:
        return 1.0 / self.t_k

    @property
    def t_impact(self) -> float:
        """Time after the kick starts at which theta reaches theta_k."""
        return self.t_pre + self.t_sw

    def segments(self) -> list[tuple[float, float]]:
        """(duration, acceleration) of each constant-acceleration piece: Prepare (2),
        Swing, its cruise (no-Prepare case), Continue, Return (decelerate, back
        down, cruise at -omega_k when capped, stop)."""
        a = self.alpha_k
        h_pre = 0.5 * self.t_pre
        cruise = self.t_sw - self.t_accel
        if self.return_capped:
            h_post = self.t_accel
            back = (abs(self.theta_post) - self.omega_k**2 / a) / self.omega_k
        else:
            h_post = math.sqrt(abs(self.theta_post) / a)
            back = 0.0
        return [(h_pre, -a), (h_pre, a), (self.t_accel, a), (cruise, 0.0), (self.t_ext, 0.0),
                (self.t_accel, -a), (h_post, -a), (back, 0.0), (h_post, a)]

    def param(self, t_start: float) -> np.ndarray:
        """Packed parameter vector for the plan (see swing_offset)."""
        seg = self.segments()
        p = np.zeros(N_PARAM)
        p[0] = t_start
        p[1:10] = [d for d, _ in seg]
        p[10] = self.alpha_k
        p[11] = self.radius
        p[12] = self.knee_gain
        p[DIRECTION] = self.direction
        return p


def max_impulse_angle(xp, param, t):
    """Swing angle and rate (theta_l, omega_l) at time t since the kick started,
    from the packed parameters: integrates the constant-acceleration pieces."""
    if xp is np and isinstance(t, float):  # one time: Python floats, the same operations
        return _max_impulse_angle_floats(np.asarray(param).tolist(), t)
    durations = [param[1 + i] for i in range(9)]
    a = param[10]
    signs = (-1.0, 1.0, 1.0, 0.0, 0.0, -1.0, -1.0, 0.0, 1.0)
    theta = 0.0 * t
    omega = 0.0 * t
    start = 0.0 * t
    out_th, out_om = 0.0 * t, 0.0 * t
    for d, s in zip(durations, signs):
        acc = s * a
        dt = clip(xp, t - start, 0.0, d)
        inside = (t >= start) & (t < start + d)
        th_i = theta + omega * dt + 0.5 * acc * dt * dt
        om_i = omega + acc * dt
        out_th = xp.where(inside, th_i, out_th)
        out_om = xp.where(inside, om_i, out_om)
        theta = theta + omega * d + 0.5 * acc * d * d
        omega = omega + acc * d
        start = start + d
    return out_th, out_om


_SIGNS = (-1.0, 1.0, 1.0, 0.0, 0.0, -1.0, -1.0, 0.0, 1.0)


def _max_impulse_angle_floats(p: list, t: float):
    """max_impulse_angle for one time on Python floats (the clip as core.xputil.fclip)."""
    a = p[10]
    theta = omega = start = out_th = out_om = 0.0 * t
    for d, s in zip(p[1:10], _SIGNS):
        acc = s * a
        dt = fclip(t - start, 0.0, d)
        if (t >= start) and (t < start + d):
            out_th = theta + omega * dt + 0.5 * acc * dt * dt
            out_om = omega + acc * dt
        theta = theta + omega * d + 0.5 * acc * d * d
        omega = omega + acc * d
        start = start + d
    return out_th, out_om


def _bump_float(s: float, c: float, w: float) -> float:
    u = (s - c) / fmax(w, 1e-6)
    return 0.5 * (1.0 + float(np.cos(np.pi * u))) if abs(u) < 1.0 else 0.0 * u


def _waveform_offset_floats(p: list, tau: float):
    """waveform_offset for one time on Python floats: the same operations (the branch not
    taken by a where() is not computed)."""
    ds, ss, fwd, back, peak, width, lift = p[:7]
    s = fclip((tau - ds) / fmax(ss, 1e-6), 0.0, 1.0)
    fall_width = fmax(fmin(width, 1.0 - peak), 1e-6)
    fb = _bump_float(s, peak, width) if s <= peak else _bump_float(s, peak, fall_width)
    back_width = fmin(width, fmax(peak - width, 0.0))
    bb = _bump_float(s, peak - width, back_width) if back_width > 0.0 else 0.0 * s
    return fwd * fb - back * bb, lift * fb


@dataclass(frozen=True)
class WaveformKick:
    forward: float = 0.20  # m, forward swing amplitude
    backswing: float = 0.06  # m
    peak: float = 0.5  # phase of the forward peak in the single support
    width: float = 0.3  # half-width of each bump, in phase
    lift: float = 0.03  # m, extra lift at the forward peak

    def param(self, ds: float, ss: float) -> np.ndarray:
        p = np.zeros(N_PARAM)
        p[:7] = [ds, ss, self.forward, self.backswing, self.peak, self.width, self.lift]
        return p


def _bump(xp, s, c, w):
    u = (s - c) / xp.maximum(w, 1e-6)
    return xp.where(xp.abs(u) < 1.0, 0.5 * (1.0 + xp.cos(np.pi * u)), 0.0 * u)


def waveform_offset(xp, param, tau):
    if xp is np and isinstance(tau, float):
        return _waveform_offset_floats(np.asarray(param).tolist(), tau)
    ds, ss, fwd, back, peak, width, lift = (param[i] for i in range(7))
    s = clip(xp, (tau - ds) / xp.maximum(ss, 1e-6), 0.0, 1.0)
    # The forward bump rises over `width`; its fall is shortened where it would outlast the
    # single support (peak + width > 1), so the offset is back to zero, with zero slope, at
    # touch-down: otherwise the landed foot's reference jumps back when the next phase begins.
    fall_width = xp.maximum(xp.minimum(width, 1.0 - peak), 1e-6)
    fb = xp.where(s <= peak, _bump(xp, s, peak, width), _bump(xp, s, peak, fall_width))
    # The backswing bump is centred at peak - width; where it would begin before the
    # single support (peak < 2 width) it is narrowed to begin there, from zero with
    # zero slope, so the foot reference does not jump back when the kick step starts.
    back_width = xp.minimum(width, xp.maximum(peak - width, 0.0))
    bb = xp.where(back_width > 0.0, _bump(xp, s, peak - width, back_width), 0.0 * s)
    dx = fwd * fb - back * bb
    return dx, lift * fb


def with_direction(param: np.ndarray, beta: float) -> np.ndarray:
    """A copy of a packed kick parameter vector whose horizontal offset runs along
    beta (rad, foot frame, + = left) instead of the foot's forward axis."""
    p = np.array(param, float)
    p[DIRECTION] = float(beta)
    return p


def kick_offset(xp, kind, param, tau):
    """(dx, dy, dz, dknee) of the kick step's swing foot at time tau since the step
    started: the horizontal offset of `swing_offset` laid along the kick direction
    beta = param[DIRECTION] of the foot frame (dx forward, dy to the foot's left), plus,
    for a kick with a foot yaw (param[FOOT_YAW] != 0), the outward shift that keeps the
    yawed foot's inner edge where the straight foot's was (`yaw_widening`)."""
    along, dz, dknee = swing_offset(xp, kind, param, tau)
    beta = param[DIRECTION]
    dx, dy = along * xp.cos(beta), along * xp.sin(beta)
    if xp is np:
        if float(param[FOOT_YAW]) != 0.0:
            dy = dy + yaw_widening(np, kick_yaw(np, param, tau))
        return dx, dy, dz, dknee
    dy = xp.where(param[FOOT_YAW] != 0.0, dy + yaw_widening(xp, kick_yaw(xp, param, tau)), dy)
    return dx, dy, dz, dknee


def kick_yaw(xp, param, tau):
    """The kicking foot's yaw about its ankle (rad, foot frame, + = left) at time tau since
    the kick step started: 0 -> phi = param[FOOT_YAW] in the FOOT_YAW_TIME T before the
    kick starts (param[0]), held through the kick's t_k (the sum of its segments), phi -> 0 in
    the T after it; each turn two halves of constant +-acceleration 4 phi / T^2 (the
    Prepare's profile). Zero when param[FOOT_YAW] is 0."""
    phi, turn, start = param[FOOT_YAW], param[FOOT_YAW_TIME], param[0]
    t_k = sum(param[1 + i] for i in range(9))

    def ramp(u):  # 0 -> 1 over u in [0, 1], constant +-acceleration halves
        u = clip(xp, u, 0.0, 1.0)
        return xp.where(u < 0.5, 2.0 * u * u, 1.0 - 2.0 * (1.0 - u) * (1.0 - u))
    t_turn = xp.maximum(turn, 1e-6) if xp is not np else max(float(turn), 1e-6)
    up = ramp((tau - (start - turn)) / t_turn)
    down = ramp((tau - (start + t_k)) / t_turn)
    return phi * (up - down)


def arm_swing(xp, param, tau):
    """The arms' counter-swing (rad about the trunk's forward axis, + = towards the left) at
    time tau since the kick step started: a maximum-impulse kick swung sideways rolls the
    kicking leg about the hip, and the hip's reaction rolls the trunk the other way, which
    the stance foot's ankle can hold only up to its tipping moment (docs/kicks.md, "The arms
    against the roll reaction"). The arms turned against the leg take part of that reaction
    in the trunk: 0 -> param[ARM_SWING] over the Prepare (from the kick's start, so the arms
    are moving when the leg's swing accelerates: the servos lag their target), held through
    the Swing and the Continue, back to 0 over the Return, each a raised cosine. The servos
    cannot follow the rise (they saturate at once), which is the point: their largest
    reaction comes while the leg accelerates. Zero when the slot is 0."""
    amp = param[ARM_SWING]
    start = param[0]
    rise = param[1] + param[2]
    hold_end = start + rise + param[3] + param[4] + param[5]
    fall = param[6] + param[7] + param[8] + param[9]
    if xp is np:
        amp, start, rise, hold_end, fall = (float(v) for v in (amp, start, rise, hold_end, fall))
        rise, fall = max(rise, 1e-6), max(fall, 1e-6)
        up = fclip((tau - start) / rise, 0.0, 1.0)
        down = fclip((tau - hold_end) / fall, 0.0, 1.0)
        return amp * 0.5 * (float(np.cos(np.pi * down)) - float(np.cos(np.pi * up)))
    up = clip(xp, (tau - start) / xp.maximum(rise, 1e-6), 0.0, 1.0)
    down = clip(xp, (tau - hold_end) / xp.maximum(fall, 1e-6), 0.0, 1.0)
    return amp * 0.5 * (xp.cos(np.pi * down) - xp.cos(np.pi * up))


def yaw_widening(xp, phi):
    """How far (m) the foot box's inner edge moves towards the other foot when the foot
    turns by phi about its ankle, signed outwards (the sign of phi: a foot turned outwards
    swings its heel inwards): (FOOT_LENGTH / 2 - FOOT_X_OFFSET) |sin phi| +
    FOOT_WIDTH / 2 (cos phi - 1), for |phi| <= pi / 2. The kick shifts the foot out by it,
    so the stance foot's clearance is the straight foot's (core.kick_plan.inward_room)."""
    from .robot import FOOT_LENGTH, FOOT_WIDTH, FOOT_X_OFFSET
    heel = FOOT_LENGTH / 2 - FOOT_X_OFFSET
    return heel * xp.sin(phi) + xp.sign(phi) * (FOOT_WIDTH / 2) * (xp.cos(phi) - 1.0)


def swing_offset(xp, kind, param, tau):
    """(offset, dz, dknee) of the kick step's swing foot at time tau since the step
    started: the horizontal offset along the kick direction (the foot's forward axis
    for a sagittal kick, see kick_offset), the lift and the knee modifier."""
    if xp is np and int(kind) == NONE:  # numpy only: skip the kick maths on ordinary steps
        return 0.0 * tau, 0.0 * tau, 0.0 * tau
    if xp is np and isinstance(tau, float):  # one time: only the kind's own offsets (the where()s' values)
        p = np.asarray(param).tolist()
        zero = 0.0 * tau
        if kind == MAX_IMPULSE:
            theta, _ = _max_impulse_angle_floats(p, tau - p[0])
            r = p[11]
            return r * float(np.sin(theta)), r * (1.0 - float(np.cos(theta))), p[12] * theta
        if kind == WAVEFORM:
            dx, dz = _waveform_offset_floats(p, tau)
            return dx, dz, zero
        return zero, zero, zero
    theta, _ = max_impulse_angle(xp, param, tau - param[0])
    r = param[11]
    mi_dx, mi_dz, mi_knee = r * xp.sin(theta), r * (1.0 - xp.cos(theta)), param[12] * theta
    wf_dx, wf_dz = waveform_offset(xp, param, tau)
    is_mi = kind == MAX_IMPULSE
    is_wf = kind == WAVEFORM
    zero = 0.0 * tau
    dx = xp.where(is_mi, mi_dx, xp.where(is_wf, wf_dx, zero))
    dz = xp.where(is_mi, mi_dz, xp.where(is_wf, wf_dz, zero))
    dknee = xp.where(is_mi, mi_knee, zero)
    return dx, dz, dknee


# --- planning helpers (numpy, once per trial) ---------------------------------------
def leg_inertia(side: str, q_pose: np.ndarray, robot=None) -> float:
    """I_l: composite inertia of the kicking leg below the hip pitch joint about the
    hip pitch axis, in pose `q_pose` (canonical joint order), with the leg servos'
    armature (reflected rotor inertia) held in the link inertias as every engine does.
    `robot` defaults to adult135 (the parallel legs carry their rotors elsewhere)."""
    from .kinematics import composite_inertia, hip_point, link_frames
    from .robot import ADULT135, JOINT_NAMES
    robot = robot or ADULT135
    p = side[0]
    names = [f"{p}_thigh", f"{p}_shank", f"{p}_ankle_link", f"{p}_foot"]
    q = dict(zip(JOINT_NAMES, q_pose))
    axis = link_frames(q, robot=robot)[f"{p}_hip_roll_link"][1] @ np.array([0.0, 1.0, 0.0])  # turned by hip yaw and roll
    return composite_inertia(names, q, hip_point(side), axis, robot=robot)


def hip_torque(side: str, omega_k: float, robot=None) -> float:
    """tau_h of the explicit plans (`max_impulse_as_written`, `max_impulse_tuned`): the
    hip-pitch swing torque of the running robot's motors (core.servo.hip_swing_torque:
    the hip's 2 servos on serial adult135, thigh + shank on adult135_pk) averaged over
    an acceleration from rest to omega_k. The torque-speed line is linear, so the
    average is its value at omega_k / 2. `robot` defaults to adult135. The plan
    derived from the robot (core/kick_plan.py) takes the torque left at omega_k instead."""
    from .robot import ADULT135
    from .servo import hip_swing_torque
    return float(hip_swing_torque(robot or ADULT135, 0.5 * float(omega_k), side))


def plan_max_impulse(side: str, q_pose: np.ndarray, r_b: float, x_b: float, z_h: float,
                     omega_k: float | None = None, theta_ext: float = 0.15, knee_gain: float = 0.0,
                     alpha_scale: float = 1.0, robot=None) -> MaxImpulseKick:
    """The kick for a ball at x_b. alpha_k = alpha_scale * tau_h / I_l: alpha_scale = 1
    is Eq. 4 as written; a smaller value plans a slower swing-up that the servo can
    follow (its torque falls along the torque-speed line, gravity and the trunk's
    reaction take their share), a free parameter tuned like the waveform's. tau_h and
    I_l are the running `robot`'s (default adult135)."""
    from .robot import NO_LOAD_SPEED
    omega_k = NO_LOAD_SPEED if omega_k is None else float(omega_k)
    if not 0.0 < omega_k <= NO_LOAD_SPEED + 1e-12:
        raise ValueError(f"omega_k must be in (0, {NO_LOAD_SPEED}] rad/s (the hip's no-load speed), got {omega_k}")
    if x_b <= r_b:
        raise ValueError(f"x_b ({x_b} m) must exceed the ball radius ({r_b} m): the ball would overlap the foot")
    if not 0.0 < alpha_scale <= 1.0:
        raise ValueError(f"alpha_scale must be in (0, 1], got {alpha_scale}")
    alpha = alpha_scale * hip_torque(side, omega_k, robot) / leg_inertia(side, q_pose, robot)
    return MaxImpulseKick(r_b=r_b, x_b=x_b, z_h=z_h, omega_k=omega_k, alpha_k=alpha, theta_ext=theta_ext,
                          knee_gain=knee_gain)
