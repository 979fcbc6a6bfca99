"""MuJoCo backend: the scene from core.mjcf, torques through qfrc_applied."""
from __future__ import annotations

import math

import numpy as np

from ..core.mjcf import ROBOT_FLOOR_FIDELITY, compile_scene
from ..core.kinematics import quat_to_mat
from ..core.robot import JOINT_NAMES, STRIKER_PARK, Scene
from ..core.servo import ServoHold, ServoParams
from ..core.turf import AT_REST, CONTACT_SLACK, rolling_wrench_xy
from .base import Backend, Observation, ResetState




FIDELITY: dict[str, str] = {
    "armature": "held as child-link inertia about the joint axis (0.015 kg m^2 per servo, core.mjcf.compile_scene), "
                "the form PyBullet and DART hold too, so every engine integrates the same joint-space inertia; "
                "dof_armature is 0",
    "joint damping": "native, integrated implicitly",
    "joint friction loss": "native frictionloss constraint",
    "joint limits": "native soft limit constraints",
    "restitution": "no coefficient: a soft ball contact with the stiffness of the inflated ball (2 pi r p, about "
                   "9 ms contacts), an impedance rising linearly from 0.2 to 0.99 over the first 4 mm and a dampratio "
                   "calibrated by a 1 m drop (core/calibration.py); e = 0.584-0.609 over 20 impact phases of a 1 m drop, "
                   "0.58-0.63 for drops from 0.15 to 1.4 m (tools/physics_study.py)",
    "friction combination": "explicit ball <pair>s (turf friction); robot-floor uses the geoms' friction",
    "rolling friction": "off (condim 3); rolling resistance is the core turf model's force and torque",
    "robot-floor contact": ROBOT_FLOOR_FIDELITY,
    "contact model": "soft, elliptic cone with impratio 10 (sliding friction within a few % of Coulomb), "
                     "Newton solver, 50 iterations, 1 ms step",
    "impact friction": "the ball-robot pairs' tangential constraint settles in 2 ms (solreffriction), so an "
                       "impact stops the slip like rigid-body friction: a grazing strike removes 0.99 of it, an edge "
                       "strike 6 cm below the ball's centre launches at 26.6 deg with spin ratio -0.226 (rigid: 26.0, "
                       "-0.204; tests/test_strike.py). With the ball's own solref it removed only 2/3; on the floor "
                       "pair the stiffer setting made a sliding ball hop, so the floor keeps the ball's solref",
    "contact duration": "soft, ~8.7 ms like a real ball (8 steps of 1 ms for a 1.5 m/s strike), so a driven foot "
                        "keeps pushing the ball during it: a 200 N push on a 4 kg striker at 1.5 m/s adds 0.386 m/s "
                        "to the ball's exit speed (2.197 -> 2.583 m/s), 5.3 times PyBullet's and DART's 0.072 m/s "
                        "(tests/test_strike.py::test_driven_strike_contact_duration)",
}


_NEXT, _PREV = np.array([1, 2, 0]), np.array([2, 0, 1])  # (i + 1) % 3 and (i + 2) % 3


class MujocoBackend(Backend):
    name = "mujoco"
    extra = "mujoco"

    @classmethod
    def engine_version(cls) -> str:
        import mujoco
        return mujoco.__version__

    def build(self, scene: Scene, **mjcf_options) -> None:
        import mujoco
        self._mj = mujoco
        self.scene = scene
        self.model, self.xml = compile_scene(scene, **mjcf_options)
        self.data = mujoco.MjData(self.model)
        m = self.model
        jid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in JOINT_NAMES]
        qadr = np.array([m.jnt_qposadr[j] for j in jid])
        dadr = np.array([m.jnt_dofadr[j] for j in jid])
        # The description lists joints in tree order, so they are contiguous here.
        self._q = slice(qadr[0], qadr[0] + len(qadr)) if np.all(np.diff(qadr) == 1) else qadr
        self._d = slice(dadr[0], dadr[0] + len(dadr)) if np.all(np.diff(dadr) == 1) else dadr
        root = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "root")
        ball = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "ball_root")
        self._root_q, self._root_d = m.jnt_qposadr[root], m.jnt_dofadr[root]
        self._ball_q, self._ball_d = m.jnt_qposadr[ball], m.jnt_dofadr[ball]
        self._ball_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "ball")
        self._floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
        self._feet = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{p}_foot_geom") for p in "lr"]
        self._striker_body = None
        if scene.striker is not None:
            sj = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "striker_root")
            self._striker_q, self._striker_d = m.jnt_qposadr[sj], m.jnt_dofadr[sj]
            self._striker_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "striker")
            self._push_striker()
        robot = [i for i in range(1, m.nbody) if i not in (self._ball_body, self._striker_body)]
        contiguous = np.all(np.diff(robot) == 1)
        self._robot_bodies = slice(robot[0], robot[-1] + 1) if contiguous else np.array(robot)
        roots = m.body_rootid[robot]
        self._robot_roots = int(roots[0]) if np.all(roots == roots[0]) else roots
        self._body_names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, i) for i in robot]
        self._warning_names = {int(getattr(mujoco.mjtWarning, n)): n for n in dir(mujoco.mjtWarning)
                               if n.startswith("mjWARN_")}
        self._views()

    def _views(self) -> None:
        """Views of MjData's arrays that the per-step and per-tick code reads and writes (the
        arrays live as long as self.data; an attribute access or a slice costs a Python
        call each, at every physics step)."""
        d, rq, rd, bq, bd = self.data, self._root_q, self._root_d, self._ball_q, self._ball_d
        self._v_contiguous = isinstance(self._q, slice) and isinstance(self._d, slice)
        if self._v_contiguous:  # index arrays would give copies
            self._v_qj, self._v_qdj, self._v_tau = d.qpos[self._q], d.qvel[self._d], d.qfrc_applied[self._d]
        self._v_base_pos, self._v_base_quat = d.qpos[rq:rq + 3], d.qpos[rq + 3:rq + 7]
        self._v_base_linvel, self._v_gyro = d.qvel[rd:rd + 3], d.qvel[rd + 3:rd + 6]
        self._v_ball_pos, self._v_ball_quat = d.qpos[bq:bq + 3], d.qpos[bq + 3:bq + 7]
        self._v_ball_vel, self._v_ball_w = d.qvel[bd:bd + 3], d.qvel[bd + 3:bd + 6]
        self._v_ball_qvel = d.qvel[bd:bd + 6]
        self._v_ball_xfrc = d.xfrc_applied[self._ball_body]
        self._last_hold = None  # (inputs, ServoHold, its torque function) of the last run_servo
        self._v_warnings = d.warning.number
        b, roots = self._robot_bodies, self._robot_roots
        self._v_bodies = isinstance(b, slice) and isinstance(roots, int)
        if self._v_bodies:
            self._v_cvel, self._v_xipos, self._v_root_com = d.cvel[b], d.xipos[b], d.subtree_com[roots]

    def fastest_body(self):
        # Linear velocity of each robot body's centre of mass from data.cvel (the spatial
        # velocity at the subtree centre of mass of the body's root), both of the state
        # mj_step last integrated from: one physics step behind, reads only.
        if self._v_bodies:
            cv = self._v_cvel
            r = self._v_xipos - self._v_root_com
        else:
            d, b = self.data, self._robot_bodies
            cv = d.cvel[b]
            r = d.xipos[b] - d.subtree_com[self._robot_roots]
        # v + w x r, its three components at once: (w1 r2 - w2 r1, w2 r0 - w0 r2, w0 r1 - w1 r0)
        v = cv[:, 3:] + (cv.take(_NEXT, axis=1) * r.take(_PREV, axis=1)
                         - cv.take(_PREV, axis=1) * r.take(_NEXT, axis=1))
        s = np.einsum("ij,ij->i", v, v)
        k = int(s.argmax())
        return self._body_names[k], float(np.sqrt(s[k]))

    def engine_warnings(self):
        # data.warning counts since mj_resetData (reset); after BADQPOS / BADQVEL / BADQACC
        # (a non-finite or huge value) MuJoCo has reset the state and counted it there.
        counts = self._v_warnings
        if not any(counts.tolist()):
            return []
        out = []
        for i in np.flatnonzero(counts):
            name = self._warning_names.get(int(i), f"warning {i}")
            out.append((name, int(counts[i]), name in ("mjWARN_BADQPOS", "mjWARN_BADQVEL", "mjWARN_BADQACC")))
        return out

    def _push_striker(self) -> None:
        # Striker.push along +x world at the striker's centre of mass. xfrc_applied persists over mj_step
        # (mj_resetData zeroes it), so it acts at every physics step, through step() and run_servo() alike.
        self.data.xfrc_applied[self._striker_body, :] = 0.0
        self.data.xfrc_applied[self._striker_body, 0] = self.scene.striker.push

    def reset(self, state: ResetState) -> None:
        mj, m, d = self._mj, self.model, self.data
        mj.mj_resetData(m, d)
        d.qpos[self._root_q:self._root_q + 3] = state.base_pos
        d.qpos[self._root_q + 3:self._root_q + 7] = state.base_quat
        d.qpos[self._q] = state.joint_q
        d.qpos[self._ball_q:self._ball_q + 3] = state.ball_pos
        d.qpos[self._ball_q + 3:self._ball_q + 7] = (1.0, 0.0, 0.0, 0.0)
        if state.ball_vel is not None:
            d.qvel[self._ball_d:self._ball_d + 3] = state.ball_vel
        if state.joint_qd is not None:
            d.qvel[self._d] = state.joint_qd
        if state.base_linvel is not None:
            d.qvel[self._root_d:self._root_d + 3] = state.base_linvel
        if self._striker_body is not None:
            sq, sd = self._striker_q, self._striker_d
            d.qpos[sq:sq + 3] = STRIKER_PARK if state.striker_pos is None else state.striker_pos
            d.qpos[sq + 3:sq + 7] = (1.0, 0.0, 0.0, 0.0)
            if state.striker_vel is not None:
                d.qvel[sd:sd + 3] = state.striker_vel
            self._push_striker()
        elif state.striker_pos is not None or state.striker_vel is not None:
            self._require_striker()
        mj.mj_forward(m, d)

    def place_ball(self, pos, vel=None) -> None:
        d = self.data
        d.qpos[self._ball_q:self._ball_q + 3] = pos
        d.qpos[self._ball_q + 3:self._ball_q + 7] = (1.0, 0.0, 0.0, 0.0)
        d.qvel[self._ball_d:self._ball_d + 6] = 0.0
        if vel is not None:
            d.qvel[self._ball_d:self._ball_d + 3] = vel
        self._mj.mj_forward(self.model, d)

    def joint_state(self):
        if self._v_contiguous:
            return self._v_qj.copy(), self._v_qdj.copy()
        return self.data.qpos[self._q].copy(), self.data.qvel[self._d].copy()

    def ball_state(self):
        return self._v_ball_pos.copy(), self._v_ball_vel.copy(), quat_to_mat(np, self._v_ball_quat).dot(self._v_ball_w)

    def striker_state(self):
        self._require_striker()
        d, sq, sd = self.data, self._striker_q, self._striker_d
        return d.qpos[sq:sq + 3].copy(), d.qvel[sd:sd + 3].copy()

    def step(self, torques, ball_force, ball_torque) -> None:
        d = self.data
        d.qfrc_applied[self._d] = torques
        d.xfrc_applied[self._ball_body, :3] = ball_force
        d.xfrc_applied[self._ball_body, 3:] = ball_torque
        self._mj.mj_step(self.model, d)

    def run_servo(self, q_ref: np.ndarray, servo: ServoParams, n_steps: int,
                  qd_ref: np.ndarray | None = None, tau_ff: np.ndarray | None = None) -> None:
        # Backend.run_servo's computation (core.servo.ServoHold, the servo model of
        # joint_torque) on views of MuJoCo's arrays, with the turf wrench of
        # core.turf.rolling_resistance_floats read from Python floats: the ball's world
        # angular velocity is its local one turned by its quaternion, written out.
        #
        # Per physics step: the servo writes straight into qfrc_applied (ServoHold.torque_fn),
        # and a ball on the ground whose wrench is certainly zero (at rest: rolling_resistance's
        # AT_REST test, its spin bounded by |w_local|) skips the quaternion and the wrench.
        # A tick sampled step by step (kickbench.sim's fine ticks) calls this once per step with
        # the same reference: the hold of the last call is used again while its inputs' bytes match.
        m, d, mj_step = self.model, self.data, self._mj.mj_step
        key = (servo, None if q_ref is None else np.asarray(q_ref, float).tobytes(),
               None if qd_ref is None else np.asarray(qd_ref, float).tobytes(),
               None if tau_ff is None else np.asarray(tau_ff, float).tobytes())
        last = self._last_hold
        if last is not None and last[0][0] is servo and last[0][1:] == key[1:]:
            hold, torque = last[1], last[2]
        else:
            hold = ServoHold(servo, q_ref, qd_ref, tau_ff)
            torque = hold.torque_fn(self._v_qj, self._v_qdj, self._v_tau) if self._v_contiguous else None
            self._last_hold = (key, hold, torque)
        if torque is None:  # index arrays: copies, not views
            qpos, qvel, qfrc, qs, ds = d.qpos, d.qvel, d.qfrc_applied, self._q, self._d
        ball_pos, ball_qvel, ball_quat = self._v_ball_pos, self._v_ball_qvel, self._v_ball_quat
        b, decel = self.scene.ball, self.scene.turf.rolling_deceleration
        radius = b.radius
        f_gain, t_gain = -b.mass * decel, -b.inertia * decel / radius  # rolling_resistance_floats' gains
        touch = radius + CONTACT_SLACK
        spin_rest2 = (0.25 * AT_REST / radius) ** 2  # |w_local|^2 below this: spin speed < AT_REST / 4
        xfrc = self._v_ball_xfrc
        pushed = any(xfrc.tolist())  # xfrc.any(): a nonzero (or NaN) entry
        for _ in range(n_steps):
            if torque is not None:
                torque()
            else:
                qfrc[ds] = hold.torque(qpos[qs], qvel[ds])
            if ball_pos[2] <= touch:
                vx, vy, _, lx, ly, lz = ball_qvel.tolist()
                speed = math.sqrt(vx * vx + vy * vy)
                if speed < AT_REST and lx * lx + ly * ly + lz * lz < spin_rest2:
                    at_rest = True
                else:
                    w, x, y, z = ball_quat.tolist()
                    wx = (1 - 2 * (y * y + z * z)) * lx + 2 * (x * y - w * z) * ly + 2 * (x * z + w * y) * lz
                    wy = 2 * (x * y + w * z) * lx + (1 - 2 * (x * x + z * z)) * ly + 2 * (y * z - w * x) * lz
                    at_rest = speed < AT_REST and math.sqrt(wx * wx + wy * wy) * radius < AT_REST
                if at_rest:  # rolling_resistance_floats' zero wrench
                    if pushed:
                        xfrc[:] = 0.0
                        pushed = False
                else:
                    fx, fy, tx, ty = rolling_wrench_xy(speed, vx, vy, wx, wy, radius, f_gain, t_gain)
                    xfrc[:] = (fx, fy, 0.0, tx, ty, 0.0)
                    pushed = True
            elif pushed:
                xfrc[:] = 0.0
                pushed = False
            mj_step(m, d)

    def total_mass(self) -> float:
        """Robot mass as compiled (all bodies but the world, the ball and a striker), for tests."""
        ball = self._mj.mj_name2id(self.model, self._mj.mjtObj.mjOBJ_BODY, "ball")
        return float(sum(self.model.body_mass[i] for i in range(1, self.model.nbody)
                         if i not in (ball, self._striker_body)))

    def ball_mass(self) -> float:
        return float(self.model.body_mass[self._ball_body])

    def observe(self) -> Observation:
        d = self.data
        floor = self._floor
        c = d.contact
        pairs = set(zip(c.geom1.tolist(), c.geom2.tolist()))  # the active contacts
        contact = np.array([(g, floor) in pairs or (floor, g) in pairs for g in self._feet])
        q, qd = self.joint_state()
        return Observation(
            t=float(d.time), joint_q=q, joint_qd=qd,
            base_pos=self._v_base_pos.copy(), base_quat=self._v_base_quat.copy(),
            base_linvel=self._v_base_linvel.copy(), gyro=self._v_gyro.copy(), ball_pos=self._v_ball_pos.copy(),
            ball_vel=self._v_ball_vel.copy(), ball_angvel=quat_to_mat(np, self._v_ball_quat).dot(self._v_ball_w),
            foot_contact=contact)
