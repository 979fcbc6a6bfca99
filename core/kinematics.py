"""Leg kinematics (closed-form 6-DOF IK, FK) and whole-body FK of the description.

Leg joints, in order: hip yaw (z), hip roll (x), hip pitch (y), knee (y),
ankle pitch (y), ankle roll (x). Hip axes intersect at the hip point, ankle axes
at the ankle point (see core/robot.py). Positive pitch about +y swings the foot
backwards; the knee is positive when flexed.

`leg_ik` and `leg_fk` take an array namespace `xp` (numpy or jax.numpy) and use
no value-dependent Python control flow, so they jit and vmap.
"""
from __future__ import annotations

import math

import numpy as np

from .robot import ADULT135, ANKLE_TO_SOLE, FOOT_X_OFFSET, HIP_DROP, HIP_Y, SHANK, THIGH, Robot
from .xputil import clip, fclip

# CPU fast paths. The functions below are written once for xp = numpy or jax.numpy; where
# `xp is np` and the arguments are float64 scalars / arrays, a fast path does the same
# floating-point operations on Python floats (IEEE doubles, the same bits as numpy's float64
# scalars) and builds the result with one np.array call instead of xp.asarray on a nested
# list of numpy scalars. Transcendental functions stay numpy's (np.sin, np.arctan2 ...: on
# this numpy they are SIMD implementations that can differ from the math module's in the last
# bit). Matrix products `a @ b` become `a.dot(b)` on the same arrays: for float64 operands of
# one or two dimensions numpy's dot and matmul make the same call (DOUBLE_dot for two vectors,
# cblas dgemv / dgemm with equivalent order and transpose flags otherwise), so the same bits,
# at a third of matmul's dispatch cost.
# tests/test_cpu_loop.py checks every fast path against the generic code, bit for bit.


def _is_f64(a, shape) -> bool:
    return type(a) is np.ndarray and a.shape == shape and a.dtype == np.float64


def _rot_x_cs(c: float, s: float) -> np.ndarray:
    z = 0.0 * c
    return np.array((1.0, z, z, z, c, -s, z, s, c)).reshape(3, 3)


def _rot_y_cs(c: float, s: float) -> np.ndarray:
    z = 0.0 * c
    return np.array((c, z, s, z, 1.0 + z, z, -s, z, c)).reshape(3, 3)


def _rot_z_cs(c: float, s: float) -> np.ndarray:
    z = 0.0 * c
    return np.array((c, -s, z, s, c, z, z, z, 1.0 + z)).reshape(3, 3)


def rot_x(xp, a):
    if xp is np and isinstance(a, float):  # Python float or np.float64
        return _rot_x_cs(float(np.cos(a)), float(np.sin(a)))
    c, s = xp.cos(a), xp.sin(a)
    return xp.asarray([[1.0, 0.0 * c, 0.0 * c], [0.0 * c, c, -s], [0.0 * c, s, c]])


def rot_y(xp, a):
    if xp is np and isinstance(a, float):
        return _rot_y_cs(float(np.cos(a)), float(np.sin(a)))
    c, s = xp.cos(a), xp.sin(a)
    return xp.asarray([[c, 0.0 * c, s], [0.0 * c, 1.0 + 0.0 * c, 0.0 * c], [-s, 0.0 * c, c]])


def rot_z(xp, a):
    if xp is np and isinstance(a, float):
        return _rot_z_cs(float(np.cos(a)), float(np.sin(a)))
    c, s = xp.cos(a), xp.sin(a)
    return xp.asarray([[c, -s, 0.0 * c], [s, c, 0.0 * c], [0.0 * c, 0.0 * c, 1.0 + 0.0 * c]])


def quat_to_mat(xp, q):
    """Rotation matrix of a unit quaternion (w, x, y, z)."""
    if xp is np and _is_f64(q, (4,)):
        w, x, y, z = q.tolist()
        return np.array((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                         2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                         2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y))).reshape(3, 3)
    w, x, y, z = q[0], q[1], q[2], q[3]
    return xp.asarray([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                       [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                       [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def hip_point(side: str) -> np.ndarray:
    """Hip point in the trunk frame."""
    return np.array([0.0, HIP_Y if side == "left" else -HIP_Y, -HIP_DROP])


def standing_ankle(side: str, hip_height: float, foot_y: float) -> np.ndarray:
    """The ankle point relative to the hip point (trunk-aligned axes) with the foot flat
    at y = +-foot_y under a trunk whose hip point is hip_height above the ground: the
    standing pose the controller and the kick plan start from."""
    sgn = 1.0 if side == "left" else -1.0
    return np.array([-FOOT_X_OFFSET, sgn * foot_y, ANKLE_TO_SOLE]) - np.array([0.0, 0.0, hip_height]) - \
        np.array([0.0, hip_point(side)[1], 0.0])


_DOWN: dict[float, np.ndarray] = {}


def _down(length: float) -> np.ndarray:
    """np.asarray([0.0, 0.0, -length]), one array per length (read-only)."""
    v = _DOWN.get(length)
    if v is None:
        v = _DOWN[length] = np.array([0.0, 0.0, -length])
        v.flags.writeable = False
    return v


def leg_fk(xp, q, thigh: float = THIGH, shank: float = SHANK):
    """Ankle point position and foot rotation relative to the hip point
    (trunk-aligned axes) for leg joint angles q (6,)."""
    if xp is np and _is_f64(q, (6,)):  # angles as Python floats, the constant vectors once
        c = [(float(np.cos(a)), float(np.sin(a))) for a in q.tolist()]
        r_hip = _rot_z_cs(*c[0]).dot(_rot_x_cs(*c[1])).dot(_rot_y_cs(*c[2]))
        knee = r_hip.dot(_down(thigh))
        r_shank = r_hip.dot(_rot_y_cs(*c[3]))
        ankle = knee + r_shank.dot(_down(shank))
        return ankle, r_shank.dot(_rot_y_cs(*c[4])).dot(_rot_x_cs(*c[5]))
    r_hip = rot_z(xp, q[0]) @ rot_x(xp, q[1]) @ rot_y(xp, q[2])
    knee = r_hip @ xp.asarray([0.0, 0.0, -thigh])
    r_shank = r_hip @ rot_y(xp, q[3])
    ankle = knee + r_shank @ xp.asarray([0.0, 0.0, -shank])
    r_foot = r_shank @ rot_y(xp, q[4]) @ rot_x(xp, q[5])
    return ankle, r_foot


def leg_ik(xp, ankle, r_foot, thigh: float = THIGH, shank: float = SHANK):
    """Joint angles (6,) putting the ankle point at `ankle` with foot rotation
    `r_foot`, both relative to the hip point with trunk-aligned axes.

    Returns (q, reachable). A target beyond the straight leg (|hip-ankle| >
    thigh + shank) is not reachable: the solution is the straight leg pointing
    at it (knee 0) and `reachable` is False, so callers can flag or clip it.
    """
    if xp is np and _is_f64(ankle, (3,)) and _is_f64(r_foot, (3, 3)):
        out = _leg_ik_np(ankle, r_foot, thigh, shank)
        if out is not None:
            return out
    r = r_foot.T @ (-ankle)  # ankle -> hip, in the foot frame
    c = xp.sqrt(xp.sum(r * r))
    reach = thigh + shank
    cos_knee = (c * c - thigh * thigh - shank * shank) / (2.0 * thigh * shank)
    knee = xp.arccos(clip(xp, cos_knee, -1.0, 1.0))
    alpha = xp.arcsin(clip(xp, thigh / c * xp.sin(np.pi - knee), -1.0, 1.0))
    ankle_roll = xp.arctan2(r[1], r[2])
    ankle_roll = xp.where(ankle_roll > np.pi / 2, ankle_roll - np.pi,
                          xp.where(ankle_roll < -np.pi / 2, ankle_roll + np.pi, ankle_roll))
    sign_z = xp.where(r[2] >= 0, 1.0, -1.0)
    ankle_pitch = -xp.arctan2(r[0], sign_z * xp.sqrt(r[1] * r[1] + r[2] * r[2])) - alpha
    rr = r_foot @ rot_x(xp, -ankle_roll) @ rot_y(xp, -ankle_pitch - knee)
    hip_yaw = xp.arctan2(-rr[0, 1], rr[1, 1])
    cz, sz = xp.cos(hip_yaw), xp.sin(hip_yaw)
    hip_roll = xp.arctan2(rr[2, 1], -rr[0, 1] * sz + rr[1, 1] * cz)
    hip_pitch = xp.arctan2(-rr[2, 0], rr[2, 2])
    q = xp.asarray([hip_yaw, hip_roll, hip_pitch, knee, ankle_pitch, ankle_roll])
    return q, c <= reach * (1.0 + 1e-9)


def _leg_ik_np(ankle, r_foot, thigh, shank, as_list: bool = False):
    """leg_ik's operations on Python floats (numpy's transcendental functions, the same `@`
    calls); None where thigh / c would not be a finite float (c zero or NaN), which the
    generic code then handles. `as_list`: the angles as a list of floats."""
    r = r_foot.T.dot(-ankle)
    c = math.sqrt(float(np.add.reduce(r * r, None)))  # xp.sum(r * r); sqrt is correctly rounded
    if not c > 0.0:
        return None
    r0, r1, r2 = r.tolist()
    reach = thigh + shank
    cos_knee = (c * c - thigh * thigh - shank * shank) / (2.0 * thigh * shank)
    knee = float(np.arccos(fclip(cos_knee, -1.0, 1.0)))
    alpha = float(np.arcsin(fclip(thigh / c * float(np.sin(np.pi - knee)), -1.0, 1.0)))
    ankle_roll = float(np.arctan2(r1, r2))
    ankle_roll = ankle_roll - np.pi if ankle_roll > np.pi / 2 else (
        ankle_roll + np.pi if ankle_roll < -np.pi / 2 else ankle_roll)
    sign_z = 1.0 if r2 >= 0 else -1.0
    ankle_pitch = -float(np.arctan2(r0, sign_z * math.sqrt(r1 * r1 + r2 * r2))) - alpha
    a = -ankle_roll
    b = -ankle_pitch - knee
    rr = r_foot.dot(_rot_x_cs(float(np.cos(a)), float(np.sin(a)))).dot(_rot_y_cs(float(np.cos(b)), float(np.sin(b))))
    (_, rr01, _), (_, rr11, _), (rr20, rr21, rr22) = rr.tolist()
    hip_yaw = float(np.arctan2(-rr01, rr11))
    cz, sz = float(np.cos(hip_yaw)), float(np.sin(hip_yaw))
    hip_roll = float(np.arctan2(rr21, -rr01 * sz + rr11 * cz))
    hip_pitch = float(np.arctan2(-rr20, rr22))
    q = [hip_yaw, hip_roll, hip_pitch, knee, ankle_pitch, ankle_roll]
    return (q if as_list else np.array(q)), np.bool_(c <= reach * (1.0 + 1e-9))


# --- Whole-body FK (numpy, for planning constants and model checks) ----------
def _axis_rot(axis, angle: float) -> np.ndarray:
    axis = np.asarray(axis, float)
    if axis[0]:
        return np.asarray(rot_x(np, np.float64(angle * axis[0])))
    if axis[1]:
        return np.asarray(rot_y(np, np.float64(angle * axis[1])))
    return np.asarray(rot_z(np, np.float64(angle * axis[2])))


def link_frames(q: dict[str, float], base_pos=(0.0, 0.0, 0.0), base_rot=None,
                robot: Robot = ADULT135) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """World (position, rotation) of every link frame for joint angles `q` (by name)."""
    base_rot = np.eye(3) if base_rot is None else np.asarray(base_rot, float)
    frames: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for link in robot.links:  # parents come before children in the description
        if link.parent is None:
            frames[link.name] = (np.asarray(base_pos, float), base_rot)
            continue
        pp, pr = frames[link.parent]
        pos = pp + pr @ np.asarray(link.pos)
        rot = pr @ _axis_rot(link.joint.axis, q.get(link.joint.name, 0.0)) if link.joint else pr
        frames[link.name] = (pos, rot)
    return frames


def center_of_mass(q: dict[str, float], base_pos=(0.0, 0.0, 0.0), base_rot=None,
                   robot: Robot = ADULT135) -> np.ndarray:
    frames = link_frames(q, base_pos, base_rot, robot)
    total = np.zeros(3)
    for link in robot.links:
        p, r = frames[link.name]
        total += link.mass * (p + r @ np.asarray(link.com))
    return total / robot.total_mass


def composite_inertia(names, q: dict[str, float], point, axis, robot: Robot = ADULT135) -> float:
    """Inertia of the links `names` about the line through `point` along `axis`
    (trunk frame at the origin, pose `q`), each with its joint's armature held as
    link inertia, as every engine integrates it (core.mjcf.compile_scene)."""
    from .urdf import inertia_with_armature
    frames = link_frames(q, robot=robot)
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    point = np.asarray(point, float)
    total = 0.0
    for name in names:
        link = robot.link(name)
        p, r = frames[name]
        c = p + r @ np.asarray(link.com)
        d = c - point
        world_inertia = r @ np.diag(inertia_with_armature(link)) @ r.T
        total += float(axis @ world_inertia @ axis) + link.mass * float(d @ d - (d @ axis) ** 2)
    return total
