"""Position-controlled servo with a torque-speed envelope, shared by every backend.

torque = clip(kp (q_ref - q) - kd q_dot, lower(q_dot), upper(q_dot)), where the
envelope is the standard linear DC-motor line: the full stall torque at zero
speed, falling to zero at the no-load speed when driving, and the stall torque
when braking. The reachable joint speed is therefore limited to the no-load
speed. Every backend calls `servo_torque` at every physics step.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .robot import ADULT135, NO_LOAD_SPEED, STALL_TORQUE, Robot

# Position gains in N m/rad and N m s/rad per servo; a joint driven by n servos
# gets n times the gain, torque and armature.
LEG_KP, LEG_KD = 300.0, 6.0
ARM_KP, ARM_KD = 20.0, 0.5


@dataclass(frozen=True)
class ServoParams:
    kp: np.ndarray
    kd: np.ndarray
    stall: np.ndarray  # N m, stall torque times servo count
    no_load: np.ndarray  # rad/s

    def as_tuple(self):
        return (self.kp, self.kd, self.stall, self.no_load)


def servo_params(robot: Robot = ADULT135, leg_kp: float = LEG_KP, leg_kd: float = LEG_KD,
                 arm_kp: float = ARM_KP, arm_kd: float = ARM_KD,
                 stall: float = STALL_TORQUE, no_load: float = NO_LOAD_SPEED) -> ServoParams:
    kp, kd, st, nl = [], [], [], []
    for j in robot.joints:
        is_leg = j.name[:2] in ("l_", "r_") and any(k in j.name for k in ("hip", "knee", "ankle"))
        kp.append((leg_kp if is_leg else arm_kp) * j.servos)
        kd.append((leg_kd if is_leg else arm_kd) * j.servos)
        st.append(stall * j.servos)
        nl.append(no_load)
    return ServoParams(*(np.asarray(v, float) for v in (kp, kd, st, nl)))


def torque_limits(xp, qd, stall, no_load):
    """(lower, upper) torque available at joint speed qd."""
    r = qd / no_load
    upper = stall * xp.minimum(xp.maximum(1.0 - r, 0.0), 1.0)
    lower = -stall * xp.minimum(xp.maximum(1.0 + r, 0.0), 1.0)
    return lower, upper


def servo_torque(xp, q_ref, q, qd, kp, kd, stall, no_load):
    lower, upper = torque_limits(xp, qd, stall, no_load)
    return xp.minimum(xp.maximum(kp * (q_ref - q) - kd * qd, lower), upper)
