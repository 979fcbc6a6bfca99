"""Rolling resistance of the ball on turf: the project's own model, applied by
every backend as an external force and torque on the ball at every physics step.

While the ball touches the ground and moves, it gets a force -m a v_hat at its
centre and a torque that removes spin at the matching rate (I a / r about the
rolling axis), so a rolling ball decelerates at `a` without asking the contact
friction for anything. Engine-native rolling friction is off everywhere.
"""
from __future__ import annotations

import math

import numpy as np

from .xputil import clip

CONTACT_SLACK = 0.005  # m above the radius that still counts as touching
SPEED_EPS = 0.02  # m/s: below this the resistance fades linearly (no chatter at rest)
AT_REST = 1e-3  # m/s (and rad/s x radius): slower than this the ball is at rest and gets no wrench


def rolling_resistance(xp, pos, vel, angvel, radius, mass, inertia, decel):
    """Force (3,) and torque (3,) on the ball, world frame."""
    touching = pos[2] <= radius + CONTACT_SLACK
    vh = xp.stack([vel[0], vel[1], 0.0 * vel[2]])
    speed = xp.sqrt(vh[0] ** 2 + vh[1] ** 2)
    fade = clip(xp, speed / SPEED_EPS, 0.0, 1.0)
    direction = vh / xp.maximum(speed, 1e-9)
    spin_speed = xp.sqrt(angvel[0] ** 2 + angvel[1] ** 2) * radius
    moving = (speed >= AT_REST) | (spin_speed >= AT_REST)
    gain = xp.where(touching & moving, fade, 0.0)
    force = -mass * decel * gain * direction
    # Rolling axis for motion along d on the ground is z x d.
    roll_axis = xp.stack([-direction[1], direction[0], 0.0 * direction[0]])
    spin = angvel @ roll_axis
    spin_fade = clip(xp, xp.abs(spin) * radius / SPEED_EPS, 0.0, 1.0)
    torque = -inertia * decel / radius * xp.where(touching & moving, spin_fade, 0.0) * xp.sign(spin) * roll_axis
    return force, torque


def rolling_resistance_floats(pos, vel, angvel, radius, mass, inertia, decel):
    """`rolling_resistance` for one ball on CPU, in Python floats: the same formula
    without numpy's per-call cost on 3-vectors (it runs at every physics step)."""
    vx, vy = float(vel[0]), float(vel[1])
    wx, wy = float(angvel[0]), float(angvel[1])  # spin about z meets no rolling resistance
    if pos[2] > radius + CONTACT_SLACK:
        return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    speed = math.sqrt(vx * vx + vy * vy)
    if speed < AT_REST and math.sqrt(wx * wx + wy * wy) * radius < AT_REST:
        return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    fx, fy, tx, ty = rolling_wrench_xy(speed, vx, vy, wx, wy, radius, -mass * decel, -inertia * decel / radius)
    return (fx, fy, 0.0), (tx, ty, 0.0)


def rolling_wrench_xy(speed, vx, vy, wx, wy, radius, f_gain, t_gain):
    """The x and y force and torque of `rolling_resistance_floats` for a ball on the ground
    and not at rest, from its speed sqrt(vx^2 + vy^2), horizontal velocity and spin:
    f_gain = -mass decel, t_gain = -inertia decel / radius (the formula's own first
    products, so a caller may compute them once)."""
    fade = min(max(speed / SPEED_EPS, 0.0), 1.0)
    s = max(speed, 1e-9)
    dx, dy = vx / s, vy / s
    f = f_gain * fade
    ax, ay = -dy, dx  # rolling axis z x d
    spin = wx * ax + wy * ay
    spin_fade = min(max(abs(spin) * radius / SPEED_EPS, 0.0), 1.0)
    t = t_gain * spin_fade * math.copysign(1.0, spin) if spin != 0.0 else 0.0
    return f * dx, f * dy, t * ax, t * ay


def rolling_distance(speed: float, decel: float) -> float:
    """Distance a ball rolling at `speed` covers before it stops."""
    return float(speed) ** 2 / (2.0 * decel)


__all__ = ["rolling_resistance", "rolling_distance", "np"]
