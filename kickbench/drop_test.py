"""Drop tests: when the ball lands, and with what restitution, on any backend."""
from __future__ import annotations

import math

import numpy as np

from .backends.base import ResetState
from .core.robot import JOINT_NAMES


def drop_ball(backend, height: float = 1.0, seconds: float = 1.2):
    """Drop the ball (centre at `height`) with the robot parked far away. Returns
    (first-touch time, restitution = rebound speed / impact speed)."""
    r = backend.scene.ball.radius
    backend.reset(ResetState(base_pos=np.array([-20.0, -20.0, 0.9]), base_quat=np.array([1.0, 0, 0, 0]),
                             joint_q=np.zeros(len(JOINT_NAMES)), ball_pos=np.array([0.0, 0.0, height])))
    dt = backend.timestep
    touch, v_in, v_out = None, None, None
    prev_vz = 0.0
    zero = np.zeros(len(JOINT_NAMES))
    for i in range(int(seconds / dt)):
        backend.step(zero, np.zeros(3), np.zeros(3))
        pos, vel, _ = backend.ball_state()
        if touch is None and pos[2] <= r + 1e-9:
            touch = (i + 1) * dt
        if v_in is None and vel[2] > prev_vz + 1e-6 and prev_vz < -1.0:
            v_in = -prev_vz  # velocity just before the contact reversed it
        if v_in is not None and v_out is None and vel[2] < prev_vz and prev_vz > 0:
            v_out = prev_vz  # top of the rebound's speed, as gravity takes over
            break
        prev_vz = vel[2]
    e = v_out / v_in if v_in and v_out else float("nan")
    return touch, e


def free_fall_time(height: float, radius: float, g: float = 9.81) -> float:
    return math.sqrt(2.0 * (height - radius) / g)
