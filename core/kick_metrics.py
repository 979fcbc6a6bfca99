"""Kick metrics, defined once for every engine and for MJX.

Foot-ball contact is geometric and engine-neutral: forward kinematics of the
measured base pose and leg joint angles puts the kicking leg's foot box and shank
capsule (core/robot.py) in the world, and the ball touches the leg when its
centre is within radius + TOUCH_TOL of either (soft contacts penetrate, so any
distance below that counts). An accumulator `KickMetrics` is fed one `Sample` at
a time (`state = update(xp, state, sample)`) over the kick window, and `summary`
reads the metrics off it. Callers sample every physics step of a control tick
when `fine(xp, state)` says so at the tick's start (the ball within NEAR of the
leg, in contact, or slipping after a contact) and once per tick otherwise, so
contacts and the end of slip are resolved at the physics step while the CPU loop
pays per-step Python work only for the few hundred steps that need it.

Every function takes the array namespace `xp` (numpy or jax.numpy) first and has
no Python control flow on values (one numpy-only shortcut aside), so the same
code runs in the CPU loop (kickbench.kick_trial) and inside MJX's jitted,
vmapped physics scan (backends/mjx_backend.py): the rows mean the same.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .gait import LEFT, RIGHT
from .kinematics import hip_point, quat_to_mat, rot_x, rot_y, rot_z
from .robot import ADULT135, ANKLE_TO_SOLE, FOOT_HEIGHT, FOOT_TIP_X, SHANK, THIGH
from .trial_rules import TIME_EPS
from .turf import CONTACT_SLACK
from .xputil import clip, fclip, fmax, fmin

TOUCH_TOL = 0.002  # m beyond the ball radius that still counts as touching
SEPARATION = 0.005  # s out of contact before a new touch counts as a separate contact
SLIP_TOL = 0.05  # m/s: contact-point slip below this, on the ground: the ball rolls
REACH = 1.0  # m from the foot tip: the leg cannot touch the ball again in this kick
NEAR = 0.06  # m of clearance between ball and leg below which every physics step is sampled
WINDOW_AFTER = 1.0  # s after the kick step ends that the accumulator keeps sampling

# The kicking leg's collision geoms, from the description (both legs are the same).
_FOOT, _SHANK = ADULT135.link("r_foot").geoms[0], ADULT135.link("r_shank").geoms[0]
assert _FOOT.kind == "box" and _SHANK.kind == "capsule"
assert all((g.kind, g.size, g.pos, g.fromto) == (h.kind, h.size, h.pos, h.fromto) for g, h in
           ((_FOOT, ADULT135.link("l_foot").geoms[0]), (_SHANK, ADULT135.link("l_shank").geoms[0])))
FOOT_CENTRE = np.asarray(_FOOT.pos)  # foot frame (origin at the ankle point)
FOOT_HALF = np.asarray(_FOOT.size)
SHANK_ENDS = np.asarray(_SHANK.fromto).reshape(2, 3)  # shank frame (origin at the knee)
SHANK_RADIUS = float(_SHANK.size[0])
TIP = np.array([FOOT_TIP_X, 0.0, -ANKLE_TO_SOLE + FOOT_HEIGHT / 2])  # the foot tip: where the ball is placed from
HIPS = np.stack([hip_point("left"), hip_point("right")])  # indexed by the side
assert (LEFT, RIGHT) == (0, 1)


class Sample(NamedTuple):
    """One instant of a trial, engine-neutral (world frame)."""

    t: object
    base_pos: object  # (3,) trunk origin
    base_quat: object  # (4,) w, x, y, z
    leg_q: object  # (6,) the kicking leg's joints, core.robot.LEG_JOINTS order
    ball_pos: object  # (3,)
    ball_vel: object  # (3,)
    ball_angvel: object  # (3,)


class KickMetrics(NamedTuple):
    """Accumulator state (every field an array, so it is a jax scan carry)."""

    side: object  # kicking leg, core.gait.LEFT / RIGHT
    radius: object  # ball radius, m
    t_end: object  # last sample time that counts
    done: object  # all measured and the ball beyond reach: later samples change nothing
    clearance: object  # ball surface to the nearer leg geom at the last sample, m
    prev_t: object  # previous sample (nan before the first)
    prev_tip: object  # (3,)
    touching: object  # the previous sample touched
    last_touch_t: object
    contacts: object  # separate foot-ball contacts so far (int32)
    first_contact_t: object
    foot_speed_at_contact: object  # foot-tip speed over the step into the first contact
    peak_foot_speed: object  # largest foot-tip speed up to the first contact
    first_closed: object  # the first contact is over (out of contact for SEPARATION)
    launch_vel: object  # (3,) ball velocity at the end of the first contact
    launch_angvel: object  # (3,)
    slip_pending: object  # a contact ended and the ball has not started rolling yet
    rolling_speed: object  # ball speed at the end of slip after the last contact
    rolling_t: object


def leg_geoms(xp, base_pos, base_quat, leg_q, side):
    """World foot-box centre and rotation, shank capsule end points and foot-tip
    point of one leg, from the base pose and its joint angles (core.kinematics)."""
    r_base = quat_to_mat(xp, base_quat)
    if xp is np:  # a.dot(b): a @ b, the same BLAS call on float64 arrays (core/kinematics.py)
        r_thigh = r_base.dot(rot_z(xp, leg_q[0])).dot(rot_x(xp, leg_q[1])).dot(rot_y(xp, leg_q[2]))
        r_shank = r_thigh.dot(rot_y(xp, leg_q[3]))
        r_foot = r_shank.dot(rot_y(xp, leg_q[4])).dot(rot_x(xp, leg_q[5]))
        knee = base_pos + r_base.dot(HIPS[side]) - THIGH * r_thigh[:, 2]
        ankle = knee - SHANK * r_shank[:, 2]
        shank = knee + r_shank.dot(SHANK_ENDS.T).T
        return ankle + r_foot.dot(FOOT_CENTRE), r_foot, shank, ankle + r_foot.dot(TIP)
    r_thigh = r_base @ rot_z(xp, leg_q[0]) @ rot_x(xp, leg_q[1]) @ rot_y(xp, leg_q[2])
    r_shank = r_thigh @ rot_y(xp, leg_q[3])
    r_foot = r_shank @ rot_y(xp, leg_q[4]) @ rot_x(xp, leg_q[5])
    knee = base_pos + r_base @ xp.asarray(HIPS)[side] - THIGH * r_thigh[:, 2]
    ankle = knee - SHANK * r_shank[:, 2]
    shank = knee + (r_shank @ SHANK_ENDS.T).T
    return ankle + r_foot @ FOOT_CENTRE, r_foot, shank, ankle + r_foot @ TIP


def _norm(xp, v):
    if xp is np and type(v) is np.ndarray:  # v.dot(v): v @ v, the same DOUBLE_dot call
        return np.sqrt(v.dot(v))
    return xp.sqrt(v @ v)


def foot_ball_gap(xp, base_pos, base_quat, leg_q, side, ball_pos):
    """(distance from the ball centre to the nearer of the leg's foot box and shank
    capsule surface, 0 inside; world foot-tip point)."""
    centre, r_foot, shank, tip = leg_geoms(xp, base_pos, base_quat, leg_q, side)
    out = xp.maximum(xp.abs((ball_pos - centre) @ r_foot) - FOOT_HALF, 0.0)
    a, ab = shank[0], shank[1] - shank[0]
    if xp is np:  # the scalar maximum / minimum / clip on numpy scalars without ufunc calls, the same values
        s = fclip((ball_pos - a).dot(ab) / ab.dot(ab), 0.0, 1.0)
        d_shank = fmax(_norm(xp, ball_pos - a - s * ab) - SHANK_RADIUS, 0.0)
        return fmin(_norm(xp, out), d_shank), tip
    s = clip(xp, (ball_pos - a) @ ab / (ab @ ab), 0.0, 1.0)
    d_shank = xp.maximum(_norm(xp, ball_pos - a - s * ab) - SHANK_RADIUS, 0.0)
    return xp.minimum(_norm(xp, out), d_shank), tip


def touching(xp, base_pos, base_quat, leg_q, side, ball_pos, radius):
    """The ball touches the kicking leg's foot or shank (geometric, engine-neutral)."""
    gap, _ = foot_ball_gap(xp, base_pos, base_quat, leg_q, side, ball_pos)
    return gap < radius + TOUCH_TOL


def rolling_velocity(xp, angvel, radius):
    """Horizontal centre velocity at which spin `angvel` rolls without slip on
    the ground: r (omega x z)."""
    if xp is np and type(angvel) is np.ndarray and angvel.ndim == 1:
        return np.array((radius * angvel[1], -radius * angvel[0]))
    return xp.stack([radius * angvel[..., 1], -radius * angvel[..., 0]], axis=-1)


def init(xp, side, radius, t_end, like):
    """Fresh accumulator (when the ball is placed); dtypes follow the array `like`."""
    z = xp.zeros_like(like[..., 0])
    nan = z + np.nan
    nan3 = xp.zeros_like(like) + np.nan
    no = z > 1.0
    return KickMetrics(side=xp.asarray(side, dtype=xp.int32), radius=z + radius, t_end=z + t_end, done=no,
                       clearance=z + np.inf,
                       prev_t=nan, prev_tip=nan3, touching=no, last_touch_t=z - np.inf,
                       contacts=xp.asarray(0, dtype=xp.int32), first_contact_t=nan, foot_speed_at_contact=nan,
                       peak_foot_speed=nan, first_closed=no, launch_vel=nan3, launch_angvel=nan3, slip_pending=no,
                       rolling_speed=nan, rolling_t=nan)


def update(xp, s: KickMetrics, x: Sample) -> KickMetrics:
    """The accumulator after sample `x` (samples after t_end or once done change nothing)."""
    active = (x.t <= s.t_end + TIME_EPS) & ~s.done
    if xp is np and not active:  # numpy only: skip the kinematics
        return s
    gap, tip = foot_ball_gap(xp, x.base_pos, x.base_quat, x.leg_q, s.side, x.ball_pos)
    clearance = gap - s.radius
    touch = clearance < TOUCH_TOL
    apart = x.t - s.last_touch_t >= SEPARATION - TIME_EPS  # out of contact long enough since the last touch
    tip_speed = _norm(xp, tip - s.prev_tip) / (fmax if xp is np else xp.maximum)(x.t - s.prev_t, 1e-9)
    new = touch & ~s.touching & apart
    first = new & (s.contacts == 0)
    falling = ~touch & s.touching
    vh = x.ball_vel[:2]
    slip = _norm(xp, vh - rolling_velocity(xp, x.ball_angvel, s.radius))
    pending = s.slip_pending | falling  # every contact's end re-arms the end-of-slip search
    rolls = pending & ~touch & (x.ball_pos[2] <= s.radius + CONTACT_SLACK) & (slip < SLIP_TOL)
    contacts = s.contacts + new.astype(s.contacts.dtype)
    first_closed = s.first_closed | ((contacts > 0) & ~touch & apart)
    snap = falling & ~s.first_closed  # the first contact ends here (again, if it resumed within SEPARATION)
    slip_pending = pending & ~rolls
    if xp is np:  # numpy, active here: each where() evaluated only where its condition holds, else the old value
        return KickMetrics(
            side=s.side, radius=s.radius, t_end=s.t_end, clearance=clearance,
            done=first_closed & ~slip_pending & ~touch & (_norm(xp, x.ball_pos - tip) > REACH),
            prev_t=x.t, prev_tip=tip, touching=touch,
            last_touch_t=np.where(touch, x.t, s.last_touch_t) if touch else s.last_touch_t,
            contacts=contacts, first_contact_t=np.where(first, x.t, s.first_contact_t) if first else s.first_contact_t,
            foot_speed_at_contact=(np.where(first, tip_speed, s.foot_speed_at_contact) if first
                                   else s.foot_speed_at_contact),
            peak_foot_speed=(np.where(s.contacts == 0, np.fmax(s.peak_foot_speed, tip_speed), s.peak_foot_speed)
                             if s.contacts == 0 else s.peak_foot_speed),
            first_closed=first_closed, launch_vel=np.where(snap, x.ball_vel, s.launch_vel) if snap else s.launch_vel,
            launch_angvel=np.where(snap, x.ball_angvel, s.launch_angvel) if snap else s.launch_angvel,
            slip_pending=slip_pending,
            rolling_speed=(np.where(rolls, _norm(xp, vh), np.where(touch, np.nan, s.rolling_speed)) if rolls or touch
                           else s.rolling_speed),
            rolling_t=np.where(rolls, x.t, np.where(touch, np.nan, s.rolling_t)) if rolls or touch else s.rolling_t)
    nxt = KickMetrics(
        side=s.side, radius=s.radius, t_end=s.t_end, clearance=clearance,
        done=first_closed & ~slip_pending & ~touch & (_norm(xp, x.ball_pos - tip) > REACH),
        prev_t=x.t, prev_tip=tip, touching=touch, last_touch_t=xp.where(touch, x.t, s.last_touch_t),
        contacts=contacts, first_contact_t=xp.where(first, x.t, s.first_contact_t),
        foot_speed_at_contact=xp.where(first, tip_speed, s.foot_speed_at_contact),
        peak_foot_speed=xp.where(s.contacts == 0, xp.fmax(s.peak_foot_speed, tip_speed), s.peak_foot_speed),
        first_closed=first_closed, launch_vel=xp.where(snap, x.ball_vel, s.launch_vel),
        launch_angvel=xp.where(snap, x.ball_angvel, s.launch_angvel), slip_pending=slip_pending,
        rolling_speed=xp.where(rolls, _norm(xp, vh), xp.where(touch, np.nan, s.rolling_speed)),
        rolling_t=xp.where(rolls, x.t, xp.where(touch, np.nan, s.rolling_t)))
    return KickMetrics(*(xp.where(active, a, b) for a, b in zip(nxt, s)))


def fine(xp, s: KickMetrics):
    """Sample every physics step of the next tick: the ball is near the leg, in
    contact or just out of it, or slipping after a contact (and not done)."""
    return ~s.done & ((s.clearance < NEAR) | s.touching | s.slip_pending | ((s.contacts > 0) & ~s.first_closed))


def summary(xp, s: KickMetrics) -> dict:
    """Metrics of a (batch of) accumulator(s): arrays, nan where not measured."""
    v = s.launch_vel
    vh = xp.sqrt(v[..., 0] ** 2 + v[..., 1] ** 2)
    roll = rolling_velocity(xp, s.launch_angvel, s.radius)
    along = (roll[..., 0] * v[..., 0] + roll[..., 1] * v[..., 1]) / xp.maximum(vh, 1e-9)
    return dict(
        foot_speed_at_contact=s.foot_speed_at_contact, peak_foot_speed=s.peak_foot_speed,
        ball_speed_after_contact=vh, ball_speed3d_after_contact=xp.sqrt(xp.sum(v * v, axis=-1)),
        ball_spin_ratio_after_contact=xp.where(vh > 1e-6, along / xp.maximum(vh, 1e-9), np.nan),
        launch_elevation_deg=xp.degrees(xp.arctan2(v[..., 2], vh)), ball_contacts=s.contacts,
        rolling_speed=s.rolling_speed, first_contact_time=s.first_contact_t)


__all__ = ["KickMetrics", "Sample", "fine", "foot_ball_gap", "init", "summary", "touching", "update"]
