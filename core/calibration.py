"""Engine contact parameters calibrated against the description's restitution.

MuJoCo: bounce comes from an under-damped contact with solref = (timeconst,
dampratio). For a linear spring-damper e = exp(-zeta pi / sqrt(1 - zeta^2));
MuJoCo's solimp makes the real contact slightly different, so the dampratio is
corrected by a drop test (tools/calibrate_restitution.py writes the table;
tests/test_ball_turf.py checks the rebound).
"""
from __future__ import annotations

import math

MUJOCO_BALL_TIMECONST = 0.01  # s; stiff enough for a 0.43 kg ball, > 2 timesteps

# restitution -> dampratio measured by tools/calibrate_restitution.py (drop from 1 m)
MUJOCO_BALL_DAMPRATIO: dict[float, float] = {}


def spring_damper_dampratio(e: float) -> float:
    if not 0.0 < e < 1.0:
        raise ValueError(f"ball restitution must be in (0, 1), got {e}")
    ln = math.log(e)
    return -ln / math.sqrt(math.pi**2 + ln * ln)


def mujoco_ball_solref(e: float) -> tuple[float, float]:
    key = round(e, 3)
    return (MUJOCO_BALL_TIMECONST, MUJOCO_BALL_DAMPRATIO.get(key, spring_damper_dampratio(e)))
