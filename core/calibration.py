"""MuJoCo's ball contact from the ball's physical behaviour.

MuJoCo has no restitution coefficient: a ball bounces off an under-damped soft
contact, solref = (timeconst, dampratio), with impedance solimp. Each parameter
here comes from a measurable property of a size-5 ball:

- Stiffness from the inflation pressure. A pressurised shell pressed a depth d
  into a flat surface flattens a cap of area pi (2 r d), so F = 2 pi r p d:
  k = 5.5e4 N/m at 0.8 bar. With the ball's mass that is a natural frequency
  omega = sqrt(k / m) = 358 rad/s, a contact of about 8.7 ms, as measured for
  kicked balls (8-12 ms, shared/REFERENCE.md).
- Onset. Soft constraints switch on between two steps; with full impedance at
  zero depth the first step's penetration stores spring energy that depends on
  where in the step the impact began (e ranged 0.59-0.93 over impact phases at
  2 ms). The impedance therefore ramps linearly from 0.2 to 0.99 over the first
  4 mm, as the contact patch of a real ball grows, and the step is 1 ms: the
  rebound then stays within 0.584-0.631 over 20 impact phases at every drop
  height from 0.15 to 1.4 m (impacts at 1.3-5 m/s). A ramp from 0.01 over 5 mm
  (power 2) was flatter in phase but more elastic at slow impacts (0.65 at
  1.3 m/s), unlike the coefficient the hard-contact engines apply
  (tests/test_conformance.py, tools/physics_study.py).
- Damping from the drop test. The dampratio is found by bisection so that a
  1 m drop onto the turf rebounds with the configured restitution; the
  timeconst then follows from omega (timeconst = 1 / (omega dampratio)).

The same parameters serve ball-turf and ball-robot contacts: MuJoCo's contact
acts on the relative acceleration, so a heavier partner (foot, striker) sees
the same ball.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

BALL_SOLIMP = (0.2, 0.99, 0.004, 0.5, 1.0)  # dmin, dmax, width (m), midpoint, power (1: linear)
DROP_HEIGHT = 1.0  # m, centre height of the calibration drop
DROP_PHASES = 4  # impact phases averaged by the calibration


@dataclass(frozen=True)
class BallContact:
    solref: tuple[float, float]  # (timeconst s, dampratio)
    solimp: tuple[float, ...]
    stiffness: float  # N/m, from the pressure
    omega: float  # rad/s, natural frequency of the ball on a rigid surface


def pressure_stiffness(radius: float, pressure: float) -> float:
    """Contact stiffness (N/m) of a ball of `radius` inflated to gauge `pressure` (Pa)."""
    return 2.0 * math.pi * radius * pressure


def _drop_xml(radius, mass, inertia, friction, timestep, solref, solimp) -> str:
    return f"""<mujoco><option timestep="{timestep!r}" integrator="implicitfast" solver="Newton" iterations="50"
 cone="elliptic" impratio="10"/><worldbody><geom name="floor" type="plane" size="5 5 .1" contype="0" conaffinity="0"/>
<body name="ball" pos="0 0 1"><freejoint/><inertial pos="0 0 0" mass="{mass!r}" diaginertia="{inertia!r} {inertia!r} {inertia!r}"/>
<geom name="ball" type="sphere" size="{radius!r}" contype="0" conaffinity="0"/></body></worldbody>
<contact><pair geom1="ball" geom2="floor" condim="3" friction="{friction!r} {friction!r} 0 0 0"
 solref="{solref[0]!r} {solref[1]!r}" solimp="{' '.join(repr(v) for v in solimp)}"/></contact></mujoco>"""


def drop_restitution(model, radius: float, height: float) -> float:
    """Rebound of a ball dropped from centre height `height` in a ball-floor
    model: sqrt(apex / drop) of the first bounce."""
    import mujoco
    d = mujoco.MjData(model)
    d.qpos[2] = height
    t_fall = math.sqrt(2.0 * (height - radius) / 9.81)
    n = int((2.2 * t_fall + 0.05) / model.opt.timestep)
    touched, apex = False, -math.inf
    for _ in range(n):
        mujoco.mj_step(model, d)
        touched = touched or d.ncon > 0
        if touched:
            apex = max(apex, d.qpos[2])
    return math.sqrt(max(apex - radius, 0.0) / (height - radius))


def phase_heights(radius: float, height: float, timestep: float, n: int) -> list[float]:
    """Drop heights near `height` whose impacts begin at n evenly spread phases of a step."""
    g = 9.81
    k = math.ceil(math.sqrt(2.0 * (height - radius) / g) / timestep)
    return [radius + 0.5 * g * ((k + i / n) * timestep) ** 2 for i in range(n)]


@lru_cache(maxsize=16)
def mujoco_ball_contact(radius: float, mass: float, inertia: float, pressure: float, restitution: float,
                        friction: float, timestep: float) -> BallContact:
    """Ball contact parameters for MuJoCo (and MJX) at `timestep`, calibrated by drop test."""
    import mujoco
    if not 0.0 < restitution < 1.0:
        raise ValueError(f"ball restitution must be in (0, 1), got {restitution}")
    k = pressure_stiffness(radius, pressure)
    omega = math.sqrt(k / mass)
    heights = phase_heights(radius, DROP_HEIGHT, timestep, DROP_PHASES)

    def rebound(zeta: float) -> float:
        solref = (1.0 / (omega * zeta), zeta)
        m = mujoco.MjModel.from_xml_string(_drop_xml(radius, mass, inertia, friction, timestep, solref, BALL_SOLIMP))
        return sum(drop_restitution(m, radius, h) for h in heights) / len(heights)

    lo, hi = 0.01, 1.5  # more damping, less bounce
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if rebound(mid) > restitution else (lo, mid)
    zeta = 0.5 * (lo + hi)
    return BallContact(solref=(1.0 / (omega * zeta), zeta), solimp=BALL_SOLIMP, stiffness=k, omega=omega)


def scene_ball_contact(scene) -> BallContact:
    b = scene.ball
    return mujoco_ball_contact(b.radius, b.mass, b.inertia, b.pressure, b.restitution, scene.turf.friction,
                               scene.timestep)
