"""MuJoCo's ball contact parameters for a restitution coefficient.

MuJoCo has no restitution coefficient: bounce comes from an under-damped soft
contact, solref = (timeconst, dampratio). The dampratio comes from the linear
spring-damper relation e = exp(-zeta pi / sqrt(1 - zeta^2)); the drop test in
tests/test_conformance.py measures what it gives: e = 0.59 for e = 0.6 at most
impact phases (up to 0.94 for impacts that begin just after a step boundary),
recorded in docs/backends.md.
"""
from __future__ import annotations

import math

MUJOCO_BALL_TIMECONST = 0.01  # s: 5 physics steps, stiff enough for a 0.43 kg ball


def spring_damper_dampratio(e: float) -> float:
    if not 0.0 < e < 1.0:
        raise ValueError(f"ball restitution must be in (0, 1), got {e}")
    ln = math.log(e)
    return -ln / math.sqrt(math.pi**2 + ln * ln)


def mujoco_ball_solref(e: float) -> tuple[float, float]:
    return (MUJOCO_BALL_TIMECONST, spring_damper_dampratio(e))
