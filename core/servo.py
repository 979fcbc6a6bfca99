"""Position-controlled servo with a torque-speed envelope, shared by every backend.

torque = clip(kp (q_ref - q) - kd q_dot, lower(q_dot), upper(q_dot)), where the
envelope is the standard linear DC-motor line: the full stall torque at zero
speed, falling to zero at the no-load speed when driving, and the stall torque
when braking; beyond the no-load speed the motor can only brake (`torque_limits`).
A motor alone therefore cannot drive its joint past the no-load speed. Every backend calls `joint_torque` (or, for a serial robot, `servo_torque`)
at every physics step.

Actuator space. A robot with `Robot.actuators` (core/robot.py, e.g. adult135_pk's
parallel legs) has a linear map theta = A q from the joints to its actuators. The servo
then works on the actuators: references A_ref q_ref + offset (a linkage holds its own
reference), positions A q and velocities A q_dot, each actuator's envelope and gains
(scaled by its servo count and gear), and the joint torques are A^T tau_actuator by
virtual work. For a serial robot `ServoParams.A` is None and `joint_torque` is exactly
`servo_torque` on the joints (no matrix product, the same bits as before).

Feed-forward (optional, off unless a caller passes it): NimbRo's servo command
(humanoid_op_ros, servomodel/servocommandgenerator.cpp,
ServoCommandGenerator::servoCommandFor / commandPartsFor) is the goal position plus an
offset for the outside torque (gravity, inertia: km * torque) and for the goal velocity
(viscous friction and back-EMF: viscous * vel, plus Stribeck terms); its `acc` argument
is not used in commandPartsFor. Here that is `qd_ref` (kd * A qd_ref added inside the
clip: the velocity part) and `tau_ff` (joint torques, mapped to the actuators by the
pseudo-inverse of A^T, added inside the clip). Accelerations are not fed forward.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .robot import ADULT135, JOINT_NAMES, LEG_JOINTS, NO_LOAD_SPEED, STALL_TORQUE, Robot, actuator_map

# Position gains in N m/rad and N m s/rad per servo; a joint driven by n servos
# gets n times the gain, torque and armature.
LEG_KP, LEG_KD = 300.0, 6.0
ARM_KP, ARM_KD = 20.0, 0.5

_LEG_JOINT_NAMES = frozenset(f"{p}_{j}" for p in "lr" for j in LEG_JOINTS)


@dataclass(frozen=True)
class ServoParams:
    """Per-actuator gains and envelope (per joint for a serial robot, A None).

    A: (n_act, N_JOINTS) actuator map, None for the identity; ref_map / ref_offset:
    the actuator references ref_map q_ref + ref_offset (A with a linkage's rows zeroed,
    and its held angle)."""

    kp: np.ndarray
    kd: np.ndarray
    stall: np.ndarray  # N m, stall torque times servo count (times gear)
    no_load: np.ndarray  # rad/s (over gear)
    A: np.ndarray | None = None
    ref_map: np.ndarray | None = None
    ref_offset: np.ndarray | None = None
    names: tuple[str, ...] = JOINT_NAMES  # actuator names

    def as_tuple(self):
        return (self.kp, self.kd, self.stall, self.no_load)

    def map_tuple(self):
        return (self.A, self.ref_map, self.ref_offset)


def servo_params(robot: Robot = ADULT135, leg_kp: float = LEG_KP, leg_kd: float = LEG_KD,
                 arm_kp: float = ARM_KP, arm_kd: float = ARM_KD,
                 stall: float = STALL_TORQUE, no_load: float = NO_LOAD_SPEED) -> ServoParams:
    if not robot.actuators:  # serial: one actuator per joint, Joint.servos each
        kp, kd, st, nl = [], [], [], []
        for j in robot.joints:
            is_leg = j.name[:2] in ("l_", "r_") and any(k in j.name for k in ("hip", "knee", "ankle"))
            kp.append((leg_kp if is_leg else arm_kp) * j.servos)
            kd.append((leg_kd if is_leg else arm_kd) * j.servos)
            st.append(stall * j.servos)
            nl.append(no_load)
        return ServoParams(*(np.asarray(v, float) for v in (kp, kd, st, nl)))
    A = actuator_map(robot)
    kp, kd, st, nl = (np.zeros(len(robot.actuators)) for _ in range(4))
    ref_map, ref_offset = A.copy(), np.zeros(len(robot.actuators))
    for i, a in enumerate(robot.actuators):
        if a.linkage:  # rigid: stiff, no torque limit, held at its own reference
            kp[i], kd[i], st[i], nl[i] = a.kp, a.kd, np.inf, np.inf
            ref_map[i] = 0.0
            ref_offset[i] = a.hold
            continue
        is_leg = any(jn in _LEG_JOINT_NAMES for jn, _ in a.row)
        g2 = a.gear * a.gear  # a position servo behind a gear: joint stiffness and damping scale with gear^2
        kp[i] = (leg_kp if is_leg else arm_kp) * a.servos * g2
        kd[i] = (leg_kd if is_leg else arm_kd) * a.servos * g2
        st[i] = stall * a.servos * a.gear
        nl[i] = no_load / a.gear
    return ServoParams(kp, kd, st, nl, A, ref_map, ref_offset, tuple(a.name for a in robot.actuators))


def torque_limits(xp, qd, stall, no_load):
    """(lower, upper) torque available at joint speed qd: the DC motor's line
    tau = stall (u - qd / no_load) for a command u in [-1, 1], held within +-stall
    (the current limit). Below the no-load speed that is the familiar envelope: full
    stall against the motion, falling to zero along it at no-load. Beyond the no-load
    speed (a joint driven faster by the rest of the body, e.g. a shank whipped by a
    braking thigh) the back-EMF exceeds the supply and the motor can only brake: even
    full forward command gives stall (1 - r) < 0. The envelope used to clip at zero
    there, which let back-driven joints free-wheel at up to twice the no-load speed."""
    r = qd / no_load
    upper = stall * xp.minimum(xp.maximum(1.0 - r, -1.0), 1.0)
    lower = -stall * xp.minimum(xp.maximum(1.0 + r, -1.0), 1.0)
    return lower, upper


def servo_torque(xp, q_ref, q, qd, kp, kd, stall, no_load):
    lower, upper = torque_limits(xp, qd, stall, no_load)
    return xp.minimum(xp.maximum(kp * (q_ref - q) - kd * qd, lower), upper)


_FF_MAPS: dict = {}


def _feedforward_map(A: np.ndarray) -> np.ndarray:
    """pinv(A^T): joint torques to actuator torques, once per actuator map (a physics
    step would otherwise pay an SVD)."""
    key = (A.shape, A.tobytes())
    if key not in _FF_MAPS:
        _FF_MAPS[key] = np.linalg.pinv(A.T)
    return _FF_MAPS[key]


def actuator_torque(xp, q_ref, q, qd, kp, kd, stall, no_load, A, ref_map, ref_offset, qd_ref=None, tau_ff=None):
    """Actuator torques (n_act,) for joint-space q_ref, q, qd (the servo in actuator space)."""
    th_ref = xp.matmul(ref_map, q_ref) + ref_offset
    th = xp.matmul(A, q)
    thd = xp.matmul(A, qd)
    lower, upper = torque_limits(xp, thd, stall, no_load)
    u = kp * (th_ref - th) - kd * thd
    if qd_ref is not None:
        u = u + kd * xp.matmul(ref_map, qd_ref)
    if tau_ff is not None:
        u = u + xp.matmul(xp.asarray(_feedforward_map(np.asarray(A))), tau_ff)
    return xp.minimum(xp.maximum(u, lower), upper)


def joint_torque(xp, q_ref, q, qd, servo: ServoParams, qd_ref=None, tau_ff=None):
    """Joint torques of the servo model, the one entry point every backend uses.

    Serial robot (servo.A None) without feed-forward: `servo_torque` on the joints,
    unchanged. Otherwise the servo works in actuator space and returns A^T tau_a."""
    kp, kd, stall, no_load = servo.as_tuple()
    if servo.A is None:
        if qd_ref is None and tau_ff is None:
            return servo_torque(xp, q_ref, q, qd, kp, kd, stall, no_load)
        eye = np.eye(len(kp))
        return actuator_torque(xp, q_ref, q, qd, kp, kd, stall, no_load, eye, eye, np.zeros(len(kp)), qd_ref, tau_ff)
    A, ref_map, ref_offset = servo.map_tuple()
    tau_a = actuator_torque(xp, q_ref, q, qd, kp, kd, stall, no_load, A, ref_map, ref_offset, qd_ref, tau_ff)
    return xp.matmul(A.T, tau_a)


@dataclass(frozen=True)
class _HoldConstants:
    A: np.ndarray | None
    AT: np.ndarray | None
    ref_map: np.ndarray | None
    ref_offset: np.ndarray | None
    ff_map: np.ndarray | None
    kp: np.ndarray
    kd: np.ndarray
    kb: np.ndarray  # stall / no_load: the back-EMF torque per unit speed (0 for a rigid linkage)
    kd_eff: np.ndarray
    hi: np.ndarray
    lo: np.ndarray


_HOLD_CACHE: dict[int, tuple[ServoParams, _HoldConstants]] = {}


def _hold_constants(servo: ServoParams) -> _HoldConstants:
    """ServoHold's reference-independent arrays, once per ServoParams object (a control
    tick would otherwise rebuild them). Keyed by identity; the entry keeps the object
    alive so that its id cannot be reused."""
    hit = _HOLD_CACHE.get(id(servo))
    if hit is not None and hit[0] is servo:
        return hit[1]
    kp, kd, stall, no_load = (np.asarray(v, float) for v in servo.as_tuple())
    A, ref_map, ref_offset = servo.map_tuple()
    with np.errstate(invalid="ignore", divide="ignore"):
        kb = np.where(np.isfinite(no_load) & np.isfinite(stall), stall / no_load, 0.0)
    if A is not None:
        A = np.ascontiguousarray(A, float)
    c = _HoldConstants(A=A, AT=None if A is None else np.ascontiguousarray(A.T), ref_map=ref_map, ref_offset=ref_offset,
                       ff_map=None if A is None else _feedforward_map(A), kp=kp, kd=kd, kb=kb, kd_eff=kd - kb,
                       hi=stall, lo=-stall)
    if len(_HOLD_CACHE) > 32:
        _HOLD_CACHE.clear()
    _HOLD_CACHE[id(servo)] = (servo, c)
    return c


class ServoHold:
    """The servo holding one reference (q_ref, and the optional qd_ref / tau_ff) for
    many physics steps: `joint_torque` with everything that does not depend on the
    measured state computed once, for the CPU backends' inner loop (a physics step
    pays about 6 us instead of 11 us of Python). Same torques as `joint_torque` up to
    rounding (tests/test_servo.py), by the identity
        clip(u, lower, upper) = clip(clip(u + b, -stall, stall) - b, -stall, stall)
    with b = stall qd / no_load, the back-EMF term of `torque_limits`' line."""

    def __init__(self, servo: ServoParams, q_ref, qd_ref=None, tau_ff=None):
        c = _hold_constants(servo)
        self.A, self.AT, self.kp, self.kd_eff, self.kb, self.hi, self.lo = (
            c.A, c.AT, c.kp, c.kd_eff, c.kb, c.hi, c.lo)
        q_ref = np.asarray(q_ref, float)
        target = c.kp * (q_ref if c.A is None else c.ref_map @ q_ref + c.ref_offset)
        if qd_ref is not None:
            qd_ref = np.asarray(qd_ref, float)
            target = target + c.kd * (qd_ref if c.A is None else c.ref_map @ qd_ref)
        if tau_ff is not None:
            ff = np.asarray(tau_ff, float)
            target = target + (ff if c.A is None else c.ff_map @ ff)
        self.target = target
        n = len(c.kp)
        self._v, self._b, self._u = np.empty(n), np.empty(n), np.empty(n)
        self._th, self._thd = (None, None) if c.A is None else (np.empty(n), np.empty(n))

    def torque(self, q, qd) -> np.ndarray:
        """Joint torques at the measured joint state (q, qd); a new array."""
        if self.A is None:
            th, thd = q, qd
        else:
            th, thd = self.A @ q, self.A @ qd
        v, b = self._v, self._b
        np.multiply(self.kb, thd, out=b)
        np.subtract(self.target, self.kp * th, out=v)
        v -= self.kd_eff * thd  # v = u + b
        np.maximum(v, self.lo, out=v)
        np.minimum(v, self.hi, out=v)
        v -= b
        np.maximum(v, self.lo, out=v)
        np.minimum(v, self.hi, out=v)
        return v.copy() if self.A is None else self.AT @ v

    def torque_into(self, q, qd, out) -> None:
        """`torque(q, qd)` written into `out` (an engine's joint-torque array): the same
        operations, every intermediate in a buffer of this hold."""
        self.torque_fn(q, qd, out)()

    def torque_fn(self, q, qd, out):
        """A function of no arguments that writes `torque(q, qd)` into `out`, reading q and qd
        (views of an engine's state) when it is called: the same operations, each
        intermediate in a buffer of this hold, every name bound once (the per-step cost of
        a physics step's servo is its dozen numpy calls)."""
        A, AT, kp, kd_eff, kb = self.A, self.AT, self.kp, self.kd_eff, self.kb
        hi, lo, target = self.hi, self.lo, self.target
        v, b, u = self._v, self._b, self._u
        mul, sub, mx, mn = np.multiply, np.subtract, np.maximum, np.minimum
        if A is None:
            def torque():
                mul(kb, qd, out=b)
                mul(kp, q, out=u)
                sub(target, u, out=v)
                mul(kd_eff, qd, out=u)
                sub(v, u, out=v)  # v = u + b
                mx(v, lo, out=v)
                mn(v, hi, out=v)
                sub(v, b, out=v)
                mx(v, lo, out=v)
                mn(v, hi, out=out)
            return torque
        th, thd, a_dot, at_dot = self._th, self._thd, A.dot, AT.dot

        def torque():
            a_dot(q, out=th)  # A.dot(q): A @ q, the same BLAS call (core/kinematics.py), into the buffer
            a_dot(qd, out=thd)
            mul(kb, thd, out=b)
            mul(kp, th, out=u)
            sub(target, u, out=v)
            mul(kd_eff, thd, out=u)
            sub(v, u, out=v)  # v = u + b
            mx(v, lo, out=v)
            mn(v, hi, out=v)
            sub(v, b, out=v)
            mx(v, lo, out=v)
            mn(v, hi, out=v)
            at_dot(v, out=out)
        return torque


def hip_swing_torque(robot: Robot, omega, side: str = "right", servo: ServoParams | None = None):
    """Hip-pitch torque the motors give a pure hip-pitch swing at hip speed `omega`
    (rad/s, either sign; magnitude returned), the knee held: the sum over motors a of
    |A[a, hip]| x envelope_a(A[a, hip] x omega), i.e. A^T of the actuators' torque-speed
    lines along the swing. A linkage is left out: the foot parallelogram turns at
    zero speed during the swing (the ankle counter-rotates) and does no work; it only
    carries the foot. Serial adult135: the hip's 2 servos, 2 x 12.9 (1 - omega/3.87);
    adult135_pk: thigh + shank, (4 + 4) x 12.9 (1 - omega/3.87).

    For Eq. 4's tau_h (docs/kicks.md). `servo` defaults to servo_params(robot)."""
    servo = servo or servo_params(robot)
    hip = JOINT_NAMES.index(f"{side[0]}_hip_pitch")
    A = np.eye(len(JOINT_NAMES)) if servo.A is None else np.asarray(servo.A)
    stall, no_load = np.asarray(servo.stall), np.asarray(servo.no_load)
    w = np.abs(np.asarray(omega, float))[..., None]
    c = np.abs(A[:, hip])
    motor = np.isfinite(stall) & (c > 0)
    env = stall[motor] * np.clip(1.0 - c[motor] * w / no_load[motor], 0.0, 1.0)
    return np.sum(c[motor] * env, axis=-1)

