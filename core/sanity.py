"""Physical sanity of a trial: the fall thresholds and the bounds every engine's trial
checks (kickbench.sim on the CPU backends, the scanned loop of the MJX backend).

A trial whose state leaves the bounds is a failed row (ok = false) whose error names
what diverged and the sim time (`describe`); the checks only observe, so valid
trials are unchanged. Engine-neutral and import-free, so that backends (which may
import only core) and the trial layer share one definition.
"""
from __future__ import annotations

import math

FALL_HEIGHT = 0.5  # trunk origin below this: fallen
FALL_TILT = math.radians(45.0)  # trunk tilted more than this: fallen
_COS_FALL_TILT = math.cos(FALL_TILT)

BALL_SPEED_MAX = 40.0  # m/s: nothing in this benchmark legitimately comes near it (the hardest
#   kicks launch the ball below 10 m/s; a professional's shot is about 35 m/s). Also bounds the
#   ball's spin surface speed |omega| r.
BODY_SPEED_MAX = 20.0  # m/s, any robot body's centre of mass: the servos' no-load speed (3.87 rad/s)
#   swings a 0.7 m leg at under 3 m/s per joint, a fall from the trunk's 1.35 m height reaches
#   5 m/s; the fastest body of the paper_table1 kicks peaks at 2.1 m/s on all three CPU engines.
#   20 m/s is 4x the fall and 10x the kicks, far below a blow-up (hundreds of m/s)
JOINT_SPEED_MAX = 100.0  # rad/s: 25x the servos' no-load speed
DIVERGED_SPEED = JOINT_SPEED_MAX  # the former name of the joint bound

# What failed, as an int code (the MJX loop returns one per trial; 0: nothing). The
# checks run in this order and the first failing one is reported.
OK = 0
NON_FINITE = 1  # a non-finite state value
JOINT_SPEED = 2  # a joint faster than JOINT_SPEED_MAX
BALL_SPEED = 3  # the ball faster than BALL_SPEED_MAX
BALL_SPIN = 4  # the ball's spin surface speed |omega| r above BALL_SPEED_MAX
BODY_SPEED = 5  # a robot body's centre of mass faster than BODY_SPEED_MAX (or non-finite)
CODE_NAMES = {OK: "ok", NON_FINITE: "non_finite", JOINT_SPEED: "joint_speed", BALL_SPEED: "ball_speed",
              BALL_SPIN: "ball_spin", BODY_SPEED: "body_speed"}


def fallen(xp, base_pos, base_quat):
    """The robot has fallen: its trunk origin below FALL_HEIGHT or its z axis tilted more
    than FALL_TILT from the vertical (base_quat w, x, y, z; the z axis's vertical
    component is 1 - 2 (x^2 + y^2)). The one fall rule of every engine and loop."""
    return (base_pos[2] < FALL_HEIGHT) | (1.0 - 2.0 * (base_quat[1] ** 2 + base_quat[2] ** 2) < _COS_FALL_TILT)


def describe(code: int, t: float, value: float = math.nan, name: str = "") -> str:
    """The error text of a failed check (without the "diverged: " prefix): `code` what
    failed, `t` the sim time, `value` the offending speed, `name` the state field
    (NON_FINITE), joint (JOINT_SPEED) or body (BODY_SPEED)."""
    if code == NON_FINITE:
        return f"non-finite {name or 'state'} at t={t:.3f} s"
    if code == JOINT_SPEED:
        return f"joint {name} at {value:.3g} rad/s > {JOINT_SPEED_MAX:g} rad/s at t={t:.3f} s"
    if code == BALL_SPEED:
        return f"ball at {value:.3g} m/s > {BALL_SPEED_MAX:g} m/s at t={t:.3f} s"
    if code == BALL_SPIN:
        return f"ball spin surface speed {value:.3g} m/s > {BALL_SPEED_MAX:g} m/s at t={t:.3f} s"
    if code == BODY_SPEED:
        if not math.isfinite(value):
            return f"non-finite velocity of body {name} at t={t:.3f} s"
        return f"body {name} at {value:.3g} m/s > {BODY_SPEED_MAX:g} m/s at t={t:.3f} s"
    raise ValueError(f"no failed check has code {code!r}")
