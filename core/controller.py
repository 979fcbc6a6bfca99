"""The walking (and kicking) controller as a functional core.

`Controller` holds only constants (configuration, preview gains, the CoM offset
of the model). `init_state` and `step` are pure functions of an explicit
`CtrlState`, the footstep `Plan` and an engine-neutral `Obs`, written against an
array namespace `xp`: numpy on CPU engines, jax.numpy (jit, vmap) on MJX.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from . import kicks
from .xputil import clip, fclip
from .gait import (GaitConfig, Plan, _foot_rows_np, foot_poses, preview_gains, preview_update, swing_phase,
                   zmp_reference)
from .kinematics import _leg_ik_np, _rot_z_cs, center_of_mass, hip_point, leg_ik, rot_y, rot_z, standing_ankle
from .robot import ADULT135, ANKLE_TO_SOLE, FOOT_X_OFFSET, HIP_DROP, JOINT_NAMES, SHANK, THIGH, Robot, leg_joint_indices

N_JOINTS = len(JOINT_NAMES)
_LEG = {side: leg_joint_indices(side) for side in ("left", "right")}
_HIP = {side: hip_point(side) for side in ("left", "right")}
_LEG_LIST = {side: idx.tolist() for side, idx in _LEG.items()}
_ARMS = {n: JOINT_NAMES.index(n) for n in JOINT_NAMES if not any(k in n for k in ("hip", "knee", "ankle"))}
# the joints of the arms' counter-swing (core.kicks.arm_swing), and how far inside its range each stays
_ARM_ROLL = np.array([JOINT_NAMES.index("l_shoulder_roll"), JOINT_NAMES.index("r_shoulder_roll")])
ARM_RANGE_MARGIN = 0.05  # rad


class Obs(NamedTuple):
    """What the controller sees: trunk orientation (w, x, y, z) and the trunk
    gyro (body frame, rad/s)."""

    quat: np.ndarray
    gyro: np.ndarray


class CtrlState(NamedTuple):
    t: np.ndarray  # time of the next tick
    com: np.ndarray  # (2, 3): x/y cart state (pos, vel, acc)
    esum: np.ndarray  # (2,): integral of ZMP error
    q_ref: np.ndarray  # (N_JOINTS,): last joint targets


@dataclass(frozen=True)
class Feedback:
    """IMU balance feedback: trunk attitude error (rad) and rate (rad/s) into the
    stance leg's hip and ankle pitch/roll targets. Values from a random search over
    walking (in place and forward, drift and falls) and both kicks without a fall
    on MuJoCo (docs/gait.md)."""

    hip_pitch: float = 0.75
    hip_pitch_rate: float = 0.055
    ankle_pitch: float = 0.4
    ankle_pitch_rate: float = 0.1
    hip_roll: float = 0.3
    hip_roll_rate: float = 0.02
    ankle_roll: float = 0.63
    ankle_roll_rate: float = 0.1
    swing_level: float = 0.5


@dataclass(frozen=True)
class ControllerConfig:
    dt: float = 0.01  # control period, s
    hip_height: float = 0.60  # hip point above the ground, m
    horizon: float = 1.6  # preview, s
    lean: float = 0.0  # trunk pitch, rad
    gait: GaitConfig = GaitConfig()
    feedback: Feedback = Feedback()
    arm_pose: tuple[tuple[str, float], ...] = (
        ("l_shoulder_pitch", 0.0), ("l_shoulder_roll", 0.15), ("l_elbow_pitch", -0.5),
        ("r_shoulder_pitch", 0.0), ("r_shoulder_roll", -0.15), ("r_elbow_pitch", -0.5),
        ("neck_yaw", 0.0), ("head_pitch", 0.3))


def _quat_tilt(xp, quat):
    """(roll, pitch) of the trunk from its quaternion, yaw-free."""
    if xp is np and type(quat) is np.ndarray and quat.shape == (4,) and quat.dtype == np.float64:
        w, x, y, z = quat.tolist()  # Python floats: the same operations (sqrt is correctly rounded)
        g0 = 2.0 * (x * z - w * y)
        g1 = 2.0 * (y * z + w * x)
        g2 = 1.0 - 2.0 * (x * x + y * y)
        return np.arctan2(g1, g2), np.arctan2(-g0, math.sqrt(g1 * g1 + g2 * g2))
    w, x, y, z = quat[0], quat[1], quat[2], quat[3]
    g0 = 2.0 * (x * z - w * y)
    g1 = 2.0 * (y * z + w * x)
    g2 = 1.0 - 2.0 * (x * x + y * y)
    return xp.arctan2(g1, g2), xp.arctan2(-g0, xp.sqrt(g1 * g1 + g2 * g2))


@dataclass(frozen=True)
class Controller:
    config: ControllerConfig = ControllerConfig()
    robot: Robot = ADULT135
    gains: object = field(init=False, repr=False)
    com_offset: np.ndarray = field(init=False, repr=False)  # CoM minus trunk origin, trunk frame
    z_c: float = field(init=False)
    arm_q: np.ndarray = field(init=False, repr=False)
    _grid: np.ndarray = field(init=False, repr=False, compare=False)  # dt * arange(horizon + 1), the preview times
    _fast_scatter: bool = field(init=False, repr=False, compare=False)
    _arm_roll: tuple = field(init=False, repr=False, compare=False)  # (pose, lowest, highest) of each shoulder roll

    def __post_init__(self):
        cfg = self.config
        q = self.standing_pose()
        trunk_z = cfg.hip_height + HIP_DROP
        com = center_of_mass(dict(zip(JOINT_NAMES, q)), base_pos=(0.0, 0.0, trunk_z))
        object.__setattr__(self, "com_offset", com - np.array([0.0, 0.0, trunk_z]))
        object.__setattr__(self, "z_c", float(com[2]))
        object.__setattr__(self, "gains", preview_gains(cfg.dt, float(com[2]), cfg.horizon))
        arm = np.zeros(N_JOINTS)
        for name, v in cfg.arm_pose:
            arm[JOINT_NAMES.index(name)] = v
        object.__setattr__(self, "arm_q", arm)
        object.__setattr__(self, "_grid", cfg.dt * np.arange(0, self.gains.Gd.shape[0] + 1))
        # step()'s numpy path adds the leg angles into arm_q by index instead of the 0/1 matrix
        # product of _scatter: the same bits for finite angles unless arm_q holds a -0.0.
        object.__setattr__(self, "_fast_scatter", not bool(np.any((arm == 0.0) & np.signbit(arm))))
        roll = []
        for i in _ARM_ROLL.tolist():
            j = self.robot.joint(JOINT_NAMES[i])
            roll.append((float(arm[i]), j.lower + ARM_RANGE_MARGIN, j.upper - ARM_RANGE_MARGIN))
        object.__setattr__(self, "_arm_roll", tuple(roll))

    # -- constants ---------------------------------------------------------
    def standing_pose(self) -> np.ndarray:
        """Joint angles standing with feet at +-foot_y under the hip height."""
        cfg = self.config
        q = np.zeros(N_JOINTS)
        for name, v in cfg.arm_pose:
            q[JOINT_NAMES.index(name)] = v
        for side in ("left", "right"):
            ql, ok = leg_ik(np, standing_ankle(side, cfg.hip_height, cfg.gait.foot_y), np.eye(3))
            if not ok:
                raise ValueError(f"hip_height {cfg.hip_height} m is beyond the straight leg")
            q[_LEG[side]] = ql
        return q

    def initial_trunk_pose(self, plan: Plan) -> np.ndarray:
        """Trunk origin (x, y, z) so that the CoM sits over the initial ZMP."""
        z = plan.zmp_from[0]
        return np.array([z[0] - self.com_offset[0], z[1] - self.com_offset[1],
                         self.config.hip_height + HIP_DROP])

    # -- pure functions ------------------------------------------------------
    def init_state(self, xp, plan: Plan) -> CtrlState:
        z0 = plan.zmp_from[0]
        com = xp.stack([xp.stack([z0[0], 0.0 * z0[0], 0.0 * z0[0]]), xp.stack([z0[1], 0.0 * z0[1], 0.0 * z0[1]])])
        q = xp.asarray(self.standing_pose())
        return CtrlState(t=xp.asarray(0.0) + 0.0 * z0[0], com=com, esum=xp.zeros(2) + 0.0 * z0[0], q_ref=q)

    def step(self, xp, plan: Plan, state: CtrlState, obs: Obs):
        """One control tick: returns (next state, joint targets (N_JOINTS,), info)."""
        if xp is np:
            return self._step_np(plan, state, obs)
        cfg = self.config
        g = self.gains
        dt = cfg.dt
        t = state.t
        horizon = g.Gd.shape[0]
        z_all = zmp_reference(xp, plan, t + dt * xp.arange(0, horizon + 1))
        z_now, z_fut = z_all[0], z_all[1:]
        cx, ex, px = preview_update(xp, g, state.com[0], state.esum[0], z_now[0], z_fut[:, 0])
        cy, ey, py = preview_update(xp, g, state.com[1], state.esum[1], z_now[1], z_fut[:, 1])
        t_next = t + dt

        phase = swing_phase(xp, plan, t_next)
        feet = foot_poses(xp, plan, t_next, phase)  # (2, 4)
        yaw = xp.arctan2(xp.sin(feet[0, 3]) + xp.sin(feet[1, 3]), xp.cos(feet[0, 3]) + xp.cos(feet[1, 3]))
        r_trunk = rot_z(xp, yaw) @ rot_y(xp, xp.asarray(cfg.lean) + 0.0 * yaw)
        off = r_trunk @ xp.asarray(self.com_offset)
        trunk = xp.asarray([cx[0] - off[0], cy[0] - off[1], 0.0 * cx[0] + cfg.hip_height + HIP_DROP])

        # Kick offsets on the swing foot, in the foot's frame: dx along its heading, dy to
        # its left (zero for a sagittal kick: docs/kicks.md, "Lateral and omnidirectional").
        k, tau, _ = phase
        dx, dy, dz, dknee = kicks.kick_offset(xp, plan.kick_kind[k], plan.kick_param[k], tau)
        swing_left = plan.swing[k] == 0
        swing_right = plan.swing[k] == 1

        roll, pitch = _quat_tilt(xp, obs.quat)
        fb = cfg.feedback
        e_pitch = pitch - cfg.lean
        e_roll = roll
        q = xp.asarray(self.arm_q)
        unreachable = xp.asarray(False)
        for i, side in enumerate(("left", "right")):
            is_swing = swing_left if i == 0 else swing_right
            f = feet[i]
            fyaw = f[3]
            ddx = xp.where(is_swing, dx, 0.0)
            ddy = xp.where(is_swing, dy, 0.0)
            ddz = xp.where(is_swing, dz, 0.0)
            heading = xp.asarray([xp.cos(fyaw), xp.sin(fyaw), 0.0 * fyaw])
            centre = xp.asarray([f[0] + heading[0] * ddx - heading[1] * ddy, f[1] + heading[1] * ddx + heading[0] * ddy,
                                 f[2] + ANKLE_TO_SOLE + ddz])
            ankle_w = centre - heading * FOOT_X_OFFSET
            # a kick with a foot yaw turns the swing foot about its ankle (core.kicks.kick_yaw)
            dyaw = kicks.kick_yaw(xp, plan.kick_param[k], tau)
            r_foot_w = rot_z(xp, xp.where(is_swing & (plan.kick_param[k][kicks.FOOT_YAW] != 0.0), fyaw + dyaw, fyaw))
            ankle_rel = r_trunk.T @ (ankle_w - trunk) - xp.asarray(hip_point(side))
            ql, ok = leg_ik(xp, ankle_rel, r_trunk.T @ r_foot_w)
            unreachable = unreachable | ~ok
            hip_roll_fb = xp.where(is_swing, -fb.swing_level * e_roll,
                                   fb.hip_roll * e_roll + fb.hip_roll_rate * obs.gyro[0])
            hip_pitch_fb = xp.where(is_swing, -fb.swing_level * e_pitch,
                                    fb.hip_pitch * e_pitch + fb.hip_pitch_rate * obs.gyro[1])
            ankle_pitch_fb = fb.ankle_pitch * e_pitch + fb.ankle_pitch_rate * obs.gyro[1]
            ankle_roll_fb = fb.ankle_roll * e_roll + fb.ankle_roll_rate * obs.gyro[0]
            # a yawed swing leg: the trunk-axis corrections turned into its yawed roll and pitch axes
            yawed = is_swing & (plan.kick_param[k][kicks.FOOT_YAW] != 0.0)
            c_y, s_y = xp.cos(dyaw), xp.sin(dyaw)
            hip_roll_fb, hip_pitch_fb = (xp.where(yawed, c_y * hip_roll_fb + s_y * hip_pitch_fb, hip_roll_fb),
                                         xp.where(yawed, c_y * hip_pitch_fb - s_y * hip_roll_fb, hip_pitch_fb))
            ankle_roll_fb, ankle_pitch_fb = (xp.where(yawed, c_y * ankle_roll_fb + s_y * ankle_pitch_fb, ankle_roll_fb),
                                             xp.where(yawed, c_y * ankle_pitch_fb - s_y * ankle_roll_fb, ankle_pitch_fb))
            ql = ql + xp.asarray([0.0 * e_pitch, hip_roll_fb, hip_pitch_fb,
                                xp.where(is_swing, dknee, 0.0),
                                ankle_pitch_fb, ankle_roll_fb])
            q = q + _scatter(xp, _LEG[side], ql)
        # the arms turned against a sideways kick's roll reaction (zero unless the kick asks for it)
        a = kicks.arm_swing(xp, plan.kick_param[k], tau)
        q = q + _scatter(xp, _ARM_ROLL, xp.stack([clip(xp, pose + a, lo, hi) - pose for pose, lo, hi in self._arm_roll]))
        state = CtrlState(t=t_next, com=xp.stack([cx, cy]), esum=xp.stack([ex, ey]), q_ref=q)
        info = dict(zmp_ref=z_now, zmp_model=xp.stack([px, py]), trunk_ref=trunk, feet=feet, kick_offset=(dx, dz),
                    unreachable=unreachable, step=k)
        return state, q, info

    def _step_np(self, plan: Plan, state: CtrlState, obs: Obs):
        """`step` for xp = numpy: the same floating-point operations in the same order, on
        Python floats where the generic code works on numpy scalars, with numpy's
        transcendental functions and the same products (tests/test_cpu_loop.py checks it
        against the generic code, bit for bit)."""
        cfg = self.config
        g = self.gains
        dt = cfg.dt
        t = state.t
        z_all = zmp_reference(np, plan, t + self._grid)
        z_now, z_fut = z_all[0], z_all[1:]
        cx, ex, px = preview_update(np, g, state.com[0], state.esum[0], z_now[0], z_fut[:, 0])
        cy, ey, py = preview_update(np, g, state.com[1], state.esum[1], z_now[1], z_fut[:, 1])
        t_next = t + dt

        phase = swing_phase(np, plan, t_next)
        k, tau, s = phase
        if isinstance(s, float):
            fl, fr = _foot_rows_np(plan, k, s)
            feet = np.array((fl, fr))  # foot_poses (2, 4)
        else:
            feet = foot_poses(np, plan, t_next, phase)
            fl, fr = feet.tolist()
        # the feet's heading cos / sin, used again by each leg below (the same np.cos / np.sin of the same yaw)
        cos_l, sin_l, cos_r, sin_r = (float(np.cos(fl[3])), float(np.sin(fl[3])), float(np.cos(fr[3])),
                                      float(np.sin(fr[3])))
        yaw = float(np.arctan2(sin_l + sin_r, cos_l + cos_r))
        r_trunk = rot_z(np, yaw).dot(rot_y(np, cfg.lean + 0.0 * yaw))  # a.dot(b): a @ b (core/kinematics.py)
        off0, off1, _ = r_trunk.dot(self.com_offset).tolist()
        cx0, cy0 = cx[0].item(), cy[0].item()
        trunk0, trunk1, trunk2 = cx0 - off0, cy0 - off1, 0.0 * cx0 + cfg.hip_height + HIP_DROP
        trunk = np.array((trunk0, trunk1, trunk2))

        dx, dy, dz, dknee = kicks.kick_offset(np, plan.kick_kind[k], plan.kick_param[k], tau)
        swing = plan.swing[k]
        yawed = float(plan.kick_param[k][kicks.FOOT_YAW]) != 0.0

        roll, pitch = _quat_tilt(np, obs.quat)
        roll, pitch = float(roll), float(pitch)
        gyro0, gyro1 = float(obs.gyro[0]), float(obs.gyro[1])
        fb = cfg.feedback
        e_pitch = pitch - cfg.lean
        e_roll = roll
        q = np.asarray(self.arm_q)
        q_list = self.arm_q.tolist() if self._fast_scatter else None
        unreachable = np.False_
        r_trunk_t = r_trunk.T
        for i, (side, f, h0, h1) in enumerate((("left", fl, cos_l, sin_l), ("right", fr, cos_r, sin_r))):
            is_swing = swing == i
            fyaw = f[3]
            ddx = float(dx) if is_swing else 0.0
            ddy = float(dy) if is_swing else 0.0
            ddz = float(dz) if is_swing else 0.0
            h2 = 0.0 * fyaw
            c0, c1, c2 = f[0] + h0 * ddx - h1 * ddy, f[1] + h1 * ddx + h0 * ddy, f[2] + ANKLE_TO_SOLE + ddz
            ankle_w0, ankle_w1, ankle_w2 = c0 - h0 * FOOT_X_OFFSET, c1 - h1 * FOOT_X_OFFSET, c2 - h2 * FOOT_X_OFFSET
            r_foot_w = _rot_z_cs(h0, h1)
            if is_swing and yawed:  # a kick with a foot yaw turns the swing foot about its ankle (core.kicks.kick_yaw)
                r_foot_w = rot_z(np, float(fyaw + kicks.kick_yaw(np, plan.kick_param[k], tau)))
            ankle_rel = r_trunk_t.dot(np.array((ankle_w0 - trunk0, ankle_w1 - trunk1, ankle_w2 - trunk2))) - _HIP[side]
            r_rel = r_trunk_t.dot(r_foot_w)
            out = _leg_ik_np(ankle_rel, r_rel, *_LEG_LENGTHS, as_list=True)
            if out is None:  # the generic code's edge cases
                ql, ok = leg_ik(np, ankle_rel, r_rel)
                ql = ql.tolist()
            else:
                ql, ok = out
            unreachable = unreachable | ~ok
            if is_swing:
                hip_roll_fb = -fb.swing_level * e_roll
                hip_pitch_fb = -fb.swing_level * e_pitch
            else:
                hip_roll_fb = fb.hip_roll * e_roll + fb.hip_roll_rate * gyro0
                hip_pitch_fb = fb.hip_pitch * e_pitch + fb.hip_pitch_rate * gyro1
            ankle_pitch_fb = fb.ankle_pitch * e_pitch + fb.ankle_pitch_rate * gyro1
            ankle_roll_fb = fb.ankle_roll * e_roll + fb.ankle_roll_rate * gyro0
            if is_swing and yawed:  # a yawed swing leg: the trunk-axis corrections turned into its roll and pitch axes
                dyaw = float(kicks.kick_yaw(np, plan.kick_param[k], tau))
                c_y, s_y = float(np.cos(dyaw)), float(np.sin(dyaw))
                hip_roll_fb, hip_pitch_fb = c_y * hip_roll_fb + s_y * hip_pitch_fb, c_y * hip_pitch_fb - s_y * hip_roll_fb
                ankle_roll_fb, ankle_pitch_fb = (c_y * ankle_roll_fb + s_y * ankle_pitch_fb,
                                                 c_y * ankle_pitch_fb - s_y * ankle_roll_fb)
            fbv = (0.0 * e_pitch, hip_roll_fb, hip_pitch_fb, float(dknee) if is_swing else 0.0,
                   ankle_pitch_fb, ankle_roll_fb)
            ql = [a + b for a, b in zip(ql, fbv)]
            if q_list is not None and math.isfinite(sum(ql)):  # else the generic product (NaN spreads)
                # q + _scatter(ql): the 0/1 product is ql at the leg's indices and +-0 elsewhere,
                # and x + (+-0) is x for the x here (arm_q holds no -0.0)
                for j, v in zip(_LEG_LIST[side], ql):
                    q_list[j] = q_list[j] + v
            else:
                if q_list is not None:
                    q, q_list = np.array(q_list), None
                q = q + _scatter(np, _LEG[side], np.array(ql))
        if q_list is not None:
            q = np.array(q_list)
        if float(plan.kick_param[k][kicks.ARM_SWING]) != 0.0:  # the arms' counter-swing (the generic code adds zeros)
            a = kicks.arm_swing(np, plan.kick_param[k], float(tau))
            off = [fclip(pose + a, lo, hi) - pose for pose, lo, hi in self._arm_roll]
            q = q + _scatter(np, _ARM_ROLL, np.array(off))
        state = CtrlState(t=t_next, com=np.array((cx, cy)), esum=np.array((ex, ey)), q_ref=q)
        info = dict(zmp_ref=z_now, zmp_model=np.array((px, py)), trunk_ref=trunk, feet=feet, kick_offset=(dx, dz),
                    unreachable=unreachable, step=k)
        return state, q, info


_LEG_LENGTHS = (THIGH, SHANK)
_SCATTER = {}


def _scatter(xp, idx: np.ndarray, values):
    """Vector of N_JOINTS zeros with `values` at the (static) indices `idx`."""
    key = tuple(idx.tolist())
    m = _SCATTER.get(key)
    if m is None:
        m = np.zeros((N_JOINTS, len(idx)))
        m[idx, np.arange(len(idx))] = 1.0
        _SCATTER[key] = m
    return xp.asarray(m) @ values
