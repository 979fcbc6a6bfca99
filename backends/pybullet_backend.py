"""PyBullet backend: the robot from core.urdf, the ball and the turf built in code.

One p.DIRECT client per instance. The robot is loaded with
URDF_USE_INERTIA_FROM_FILE as a floating-base multibody (the trunk is the URDF
root); torques go in through TORQUE_CONTROL at every step, one physics substep
of scene.timestep. PyBullet has no joint armature: each link's inertia about
its joint axis carries it (core.urdf.inertia_with_armature, set with
changeDynamics after loading; see FIDELITY).

Contact materials. PyBullet combines two bodies' lateral friction by
multiplying them, and has no per-pair override. MuJoCo's scene (core/mjcf.py)
has three kinds of contact: robot-floor (friction scene.foot_friction, no
bounce), ball-floor and ball-robot (friction turf.friction, the ball's soft
contact). One floor cannot give all three with products, so the floor is two
coincident static planes: `floor` touches only the robot (friction
foot_friction) and `ball_floor` touches only the ball (friction 1). Robot
contact geoms have friction 1, the ball turf.friction. So robot-floor =
foot_friction x 1, ball-floor = ball-foot = turf.friction x 1. No contact has
a restitution coefficient (every body's is 0): the robot's contacts do not
bounce, and the ball's bounce is its compliant contact (below).

The ball's contact is compliant, as a real ball's and MuJoCo's are: every ball
contact (turf, feet, shanks, striker) is a spring-damper through the ball's
contactStiffness / contactDamping, k and c from core.robot.stepped_ball_contact
(the ball's pressure stiffness, restitution and contact time, for Bullet's
implicit step: k = 47.1 kN/m, c = 0 at 1 ms, a ~10 ms contact rebounding with
e = 0.6). The other bodies carry no such setting, so robot-floor contacts stay
Bullet's hard ones.

Rolling and spinning friction are 0 everywhere: rolling resistance is the
project's turf model (core/turf.py), applied through step()'s ball wrench.

`FIDELITY` records what PyBullet cannot represent and what this backend does
instead; the benchmark's report prints it.
"""
from __future__ import annotations

import os
import tempfile

import numpy as np

from ..core.kinematics import quat_to_mat
from ..core.robot import JOINT_NAMES, STRIKER_PARK, Scene, stepped_ball_contact
from ..core.urdf import inertia_with_armature, robot_urdf
from .base import Backend, Observation, ResetState

GRAVITY = 9.81
SOLVER_ITERATIONS = 50  # PyBullet's default; enough for the 8 foot contact points
RESTITUTION_VELOCITY_THRESHOLD = 0.05  # m/s (PyBullet's setting; every restitution coefficient here is 0)
FOOT_CONTACT_DISTANCE = 1e-3  # m: a foot closer than this to the floor touches it
# Ball contacts. Per-body contact stiffness/damping make Bullet's contact row
# ERP = h k / (h k + c), CFM = 1 / (h k + c): it solves for F = k x' + c v' with
# the penetration x' and approach speed v' at the end of the step, a spring-damper
# stepped by backward Euler (core.robot.stepped_ball_contact calibrates k and c
# for it; measured: the law holds to 0.5 N in a drop). A contact found before the
# touch (distance d > 0) asks for F = k (h v' - d) + c (v' - d / h): the same
# spring on the penetration the step would end with, so the contact starts in
# the step in which the ball reaches the surface, whatever the impact's phase
# (processing only touching contacts, as the hard contact did, lets the first
# step's penetration vary with the phase: e 0.602-0.665 over 20 phases of a 1 m
# drop, against 0.593-0.602 with them). Contacts are kept up to
# BALL_SPECULATIVE_DISTANCE, Bullet's contact-breaking threshold: 20 mm,
# a step's travel at 20 m/s. The partner's default contactDamping (0.1 N s/m)
# adds to the ball's.
BALL_SPECULATIVE_DISTANCE = 0.02
MAX_JOINT_VELOCITY = 1000.0  # PyBullet clamps joint and base speeds at 100 (m/s, rad/s) by default

FIDELITY: dict[str, str] = {
    "armature": "approximated (PyBullet has no joint armature / reflected rotor inertia): each joint's armature "
                "(0.015 kg m^2 per servo, the description's) is added to its child link's rotational inertia "
                "about the joint axis (the link's centre-of-mass inertia diagonal component along the axis += "
                "joint.armature; mass and centre of mass unchanged), core.urdf.inertia_with_armature, set with "
                "changeDynamics(localInertiaDiagonal) after loading the URDF (whose importer would zero these "
                "inertias: they break the triangle inequality). MuJoCo and MJX hold it the same way (core.mjcf.compile_scene), "
                "so every engine integrates the same joint-space inertia",
    "joint damping": "URDF <dynamics damping> -> PyBullet jointDamping (viscous, applied explicitly by the engine)",
    "joint friction loss": "URDF friction is not simulated by PyBullet; the default velocity motor is kept with "
                           "target velocity 0 and max force = frictionloss (constraint-based Coulomb friction, "
                           "PyBullet's documented way; MuJoCo frictionloss is also a constraint)",
    "joint limits": "URDF limits -> PyBullet joint-limit constraints",
    "restitution": "no coefficient (every body's is 0): the ball bounces off its compliant contact, a spring "
                   "k = 47.1 kN/m with no damper (c = 0) stepped implicitly by Bullet, whose own damping per step "
                   "gives e = 0.6 (core.robot.stepped_ball_contact); e = 0.593-0.602 over 20 impact phases of a "
                   "1 m drop, 0.592-0.596 at 0.5 m and 0.594-0.606 at 1.5 m (a linear contact: e does not "
                   "depend on the speed). "
                   "MuJoCo: a soft contact from the same pressure stiffness, calibrated by drop test",
    "friction combination": "product of the two bodies' lateral friction; a separate static plane for the ball "
                            "gives robot-floor, ball-floor and ball-robot friction as in the MJCF",
    "rolling friction": "engine rollingFriction/spinningFriction 0; rolling resistance is core/turf.py's "
                        "force/torque applied with applyExternalForce/Torque (WORLD_FRAME, ball COM)",
    "contact model": "robot-floor: hard velocity-level LCP (sequential impulse) with ERP position correction; "
                     "ball (turf, feet, shanks, striker): the compliant contact above, with Coulomb friction as "
                     "hard rows bounded by mu times its normal force; MuJoCo: soft convex contact",
    "robot-floor contact": "rigid (the hard contact above); MuJoCo and MJX: a firm soft contact, solref 0.005 "
                           "(core.mjcf.ROBOT_FLOOR_CONTACT), where their default 20 ms one let the stance foot sink",
    "capsule": "native capsule",
    "linear/angular body damping": "set to 0 (PyBullet default 0.04)",
    "contact duration": "a compliant ball contact of 9-10 steps (the stepped spring: 9.8 ms; a real ball: 8-12 ms; MuJoCo's soft "
                        "contact: 7-8 steps in a 1 m drop, 8-12 in the strikes), so a foot's drive during the contact reaches the ball as on MuJoCo: a "
                        "200 N push on a 4 kg striker at 1.5 m/s adds 0.412 m/s to the ball's exit speed (2.156 -> "
                        "2.568 m/s), MuJoCo 0.386 (tests/test_strike.py::test_driven_strike_contact_duration; the "
                        "rigid one-step contact this replaced: 0.072). The stepped spring is 0.85 of the pressure "
                        "stiffness (47.1 against 55.3 kN/m) and lasts 9.8 ms against the physical 8.9 ms: Bullet's "
                        "implicit step damps by itself, and at 1 ms by more than e = 0.6 leaves for the physical "
                        "contact (core.robot.stepped_ball_contact)",
    "warnings": "none exposed: PyBullet 3.2.7 prints its warnings (b3Warning) to the process's stdout and has no "
                "warning counter or callback in its Python API, so a PyBullet trial cannot turn an engine warning "
                "into a trial error as MuJoCo's do (data.warning). What a warning would flag is caught by "
                "kickbench's own checks on every control tick (kickbench/sim.py: a non-finite state, the ball "
                "over 40 m/s, a body over 20 m/s, a joint over 100 rad/s). setPhysicsEngineParameter("
                "reportSolverAnalytics=1) makes stepSimulation return each island's solver residual (NaN after "
                "a non-finite state): not used, the same state is already a trial error",
}




class PybulletBackend(Backend):
    name = "pybullet"
    extra = "pybullet"

    @classmethod
    def engine_version(cls) -> str:
        import pybullet
        from importlib.metadata import PackageNotFoundError, version
        try:
            return version("pybullet")
        except PackageNotFoundError:  # pragma: no cover - built from source
            return str(pybullet.getAPIVersion())

    def __init__(self) -> None:
        super().__init__()
        self._client: int | None = None

    # -- building ------------------------------------------------------------
    def build(self, scene: Scene) -> None:
        import pybullet as p
        self._p = p
        self.close()
        self.scene = scene
        self._client = c = p.connect(p.DIRECT)
        p.resetSimulation(physicsClientId=c)
        p.setGravity(0.0, 0.0, -GRAVITY, physicsClientId=c)
        p.setPhysicsEngineParameter(fixedTimeStep=scene.timestep, numSubSteps=0,
                                    numSolverIterations=SOLVER_ITERATIONS,
                                    restitutionVelocityThreshold=RESTITUTION_VELOCITY_THRESHOLD,
                                    deterministicOverlappingPairs=1, physicsClientId=c)
        robot = scene.robot
        self.urdf = robot_urdf(robot)  # the description's inertias; armature is added below (FIDELITY)
        with tempfile.TemporaryDirectory() as tmp:
            path = os.path.join(tmp, f"{robot.name}.urdf")
            with open(path, "w") as fh:
                fh.write(self.urdf)
            self.robot_id = rid = p.loadURDF(path, [0.0, 0.0, 1.0], flags=p.URDF_USE_INERTIA_FROM_FILE,
                                             useFixedBase=False, physicsClientId=c)
        # Engine indices of the canonical joints; link index == joint index.
        by_name = {}
        link_by_name = {robot.links[0].name: -1}
        for i in range(p.getNumJoints(rid, physicsClientId=c)):
            info = p.getJointInfo(rid, i, physicsClientId=c)
            by_name[info[1].decode()] = i
            link_by_name[info[12].decode()] = i
        self._j = [by_name[n] for n in JOINT_NAMES]
        self._links = link_by_name
        self._feet = [link_by_name[f"{s}_foot"] for s in "lr"]
        self._com_local = np.asarray(robot.links[0].com, float)  # PyBullet's base frame is the trunk COM

        # Floors: one for the robot, one for the ball (see the module doc).
        plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=c)
        self.floor_id = p.createMultiBody(0.0, plane, physicsClientId=c)
        plane2 = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=c)
        self.ball_floor_id = p.createMultiBody(0.0, plane2, physicsClientId=c)
        ball = scene.ball
        sphere = p.createCollisionShape(p.GEOM_SPHERE, radius=ball.radius, physicsClientId=c)
        self.ball_id = bid = p.createMultiBody(ball.mass, sphere, basePosition=[1.0, 0.0, ball.radius],
                                               physicsClientId=c)
        bi = ball.inertia
        self.ball_contact = bc = stepped_ball_contact(ball, scene.timestep)  # see BALL_SPECULATIVE_DISTANCE

        common = dict(rollingFriction=0.0, spinningFriction=0.0, physicsClientId=c)
        p.changeDynamics(self.floor_id, -1, lateralFriction=scene.foot_friction, restitution=0.0, **common)
        p.changeDynamics(self.ball_floor_id, -1, lateralFriction=1.0, restitution=0.0, **common)
        p.changeDynamics(bid, -1, mass=ball.mass, localInertiaDiagonal=[bi, bi, bi], lateralFriction=scene.turf.friction,
                         restitution=0.0, linearDamping=0.0, angularDamping=0.0,
                         contactProcessingThreshold=BALL_SPECULATIVE_DISTANCE, contactStiffness=bc.stiffness,
                         contactDamping=bc.damping, **common)
        p.changeDynamics(rid, -1, linearDamping=0.0, angularDamping=0.0, physicsClientId=c)
        ball_touch = {"l_foot", "r_foot", "l_shank", "r_shank"}
        for link in robot.links:
            k = link_by_name[link.name]
            p.changeDynamics(rid, k, lateralFriction=1.0, restitution=0.0, **common)
            p.changeDynamics(rid, k, maxJointVelocity=MAX_JOINT_VELOCITY, physicsClientId=c)
            if link.joint is not None:
                # Armature folded into the link's inertia about its joint axis (FIDELITY). Set here, not
                # in the URDF: the importer zeroes an inertia that breaks the triangle inequality, as
                # these do; changeDynamics takes it as given (checked below).
                p.changeDynamics(rid, k, localInertiaDiagonal=list(inertia_with_armature(link)), physicsClientId=c)
        for link in robot.links:
            k = link_by_name[link.name]
            held = np.asarray(p.getDynamicsInfo(rid, k, physicsClientId=c)[2])
            if not np.allclose(held, inertia_with_armature(link), rtol=1e-9, atol=0.0):
                raise RuntimeError(f"PyBullet holds inertia {held} for {link.name}, "
                                   f"expected {inertia_with_armature(link)}")
        p.changeDynamics(bid, -1, maxJointVelocity=MAX_JOINT_VELOCITY, physicsClientId=c)  # also caps base speed

        # Who touches whom: robot-ball only at feet and shanks; each floor only its own.
        for name, k in link_by_name.items():
            p.setCollisionFilterPair(rid, self.ball_floor_id, k, -1, 0, physicsClientId=c)
            if name not in ball_touch:
                p.setCollisionFilterPair(rid, bid, k, -1, 0, physicsClientId=c)
        p.setCollisionFilterPair(bid, self.floor_id, -1, -1, 0, physicsClientId=c)

        # Striker (strike test): a free box with the feet's ball materials (friction 1: the product is
        # the ball's friction, and the ball's compliant contact applies to the pair), touching the ball only.
        self.striker_id = None
        if scene.striker is not None:
            st = scene.striker
            box = p.createCollisionShape(p.GEOM_BOX, halfExtents=list(st.half_extents), physicsClientId=c)
            self.striker_id = sid = p.createMultiBody(st.mass, box, basePosition=list(STRIKER_PARK),
                                                      physicsClientId=c)
            p.changeDynamics(sid, -1, mass=st.mass, localInertiaDiagonal=list(st.inertia), lateralFriction=1.0,
                             restitution=0.0, linearDamping=0.0, angularDamping=0.0,
                             maxJointVelocity=MAX_JOINT_VELOCITY, **common)
            for k in link_by_name.values():
                p.setCollisionFilterPair(rid, sid, k, -1, 0, physicsClientId=c)
            for fid in (self.floor_id, self.ball_floor_id):
                p.setCollisionFilterPair(sid, fid, -1, -1, 0, physicsClientId=c)

        # Joint friction loss as the velocity motor's maximum force (module doc).
        self._friction = np.array([robot.joint(n).frictionloss for n in JOINT_NAMES])
        p.setJointMotorControlArray(rid, self._j, p.VELOCITY_CONTROL, targetVelocities=[0.0] * len(self._j),
                                    forces=self._friction.tolist(), physicsClientId=c)
        self._n = 0

    def close(self) -> None:
        if self._client is not None:
            try:
                self._p.disconnect(physicsClientId=self._client)
            except Exception:  # pragma: no cover - already gone
                pass
            self._client = None

    def __del__(self):  # pragma: no cover - interpreter shutdown
        try:
            self.close()
        except Exception:
            pass

    # -- state -----------------------------------------------------------------
    def reset(self, state: ResetState) -> None:
        p, c, rid = self._p, self._client, self.robot_id
        quat = np.asarray(state.base_quat, float)
        quat = quat / np.linalg.norm(quat)
        r = quat_to_mat(np, quat)
        com = np.asarray(state.base_pos, float) + r @ self._com_local
        p.resetBasePositionAndOrientation(rid, com.tolist(), [quat[1], quat[2], quat[3], quat[0]], physicsClientId=c)
        v = np.zeros(3) if state.base_linvel is None else np.asarray(state.base_linvel, float)
        p.resetBaseVelocity(rid, v.tolist(), [0.0, 0.0, 0.0], physicsClientId=c)
        qd = np.zeros(len(self._j)) if state.joint_qd is None else np.asarray(state.joint_qd, float)
        for k, j in enumerate(self._j):
            p.resetJointState(rid, j, float(state.joint_q[k]), float(qd[k]), physicsClientId=c)
        p.resetBasePositionAndOrientation(self.ball_id, np.asarray(state.ball_pos, float).tolist(), [0, 0, 0, 1],
                                          physicsClientId=c)
        bv = np.zeros(3) if state.ball_vel is None else np.asarray(state.ball_vel, float)
        p.resetBaseVelocity(self.ball_id, bv.tolist(), [0.0, 0.0, 0.0], physicsClientId=c)
        if self.striker_id is not None:
            sp = STRIKER_PARK if state.striker_pos is None else state.striker_pos
            sv = np.zeros(3) if state.striker_vel is None else np.asarray(state.striker_vel, float)
            p.resetBasePositionAndOrientation(self.striker_id, np.asarray(sp, float).tolist(), [0, 0, 0, 1],
                                              physicsClientId=c)
            p.resetBaseVelocity(self.striker_id, sv.tolist(), [0.0, 0.0, 0.0], physicsClientId=c)
        elif state.striker_pos is not None or state.striker_vel is not None:
            self._require_striker()
        # Re-arm the friction motors (resetJointState leaves them, but be explicit).
        p.setJointMotorControlArray(rid, self._j, p.VELOCITY_CONTROL, targetVelocities=[0.0] * len(self._j),
                                    forces=self._friction.tolist(), physicsClientId=c)
        # Contacts of the reset pose (MuJoCo's reset runs mj_forward, which finds them too).
        p.performCollisionDetection(physicsClientId=c)
        self._n = 0

    def joint_state(self):
        states = self._p.getJointStates(self.robot_id, self._j, physicsClientId=self._client)
        return np.array([s[0] for s in states]), np.array([s[1] for s in states])

    def place_ball(self, pos, vel=None) -> None:
        p, c = self._p, self._client
        p.resetBasePositionAndOrientation(self.ball_id, np.asarray(pos, float).tolist(), [0, 0, 0, 1],
                                          physicsClientId=c)
        v = np.zeros(3) if vel is None else np.asarray(vel, float)
        p.resetBaseVelocity(self.ball_id, v.tolist(), [0.0, 0.0, 0.0], physicsClientId=c)

    def ball_state(self):
        p, c = self._p, self._client
        pos, _ = p.getBasePositionAndOrientation(self.ball_id, physicsClientId=c)
        lin, ang = p.getBaseVelocity(self.ball_id, physicsClientId=c)
        return np.array(pos), np.array(lin), np.array(ang)

    def striker_state(self):
        self._require_striker()
        p, c = self._p, self._client
        pos, _ = p.getBasePositionAndOrientation(self.striker_id, physicsClientId=c)
        lin, _ = p.getBaseVelocity(self.striker_id, physicsClientId=c)
        return np.array(pos), np.array(lin)

    def step(self, torques, ball_force, ball_torque) -> None:
        p, c = self._p, self._client
        p.setJointMotorControlArray(self.robot_id, self._j, p.TORQUE_CONTROL,
                                    forces=np.asarray(torques, float).tolist(), physicsClientId=c)
        f = np.asarray(ball_force, float)
        m = np.asarray(ball_torque, float)
        if f.any() or m.any():
            pos, _ = p.getBasePositionAndOrientation(self.ball_id, physicsClientId=c)
            p.applyExternalForce(self.ball_id, -1, f.tolist(), pos, p.WORLD_FRAME, physicsClientId=c)
            p.applyExternalTorque(self.ball_id, -1, m.tolist(), p.WORLD_FRAME, physicsClientId=c)
        if self.striker_id is not None and self.scene.striker.push != 0.0:
            # Striker.push, +x world at its centre of mass (the base frame); stepSimulation clears it.
            spos, _ = p.getBasePositionAndOrientation(self.striker_id, physicsClientId=c)
            p.applyExternalForce(self.striker_id, -1, [self.scene.striker.push, 0.0, 0.0], spos, p.WORLD_FRAME,
                                 physicsClientId=c)
        p.stepSimulation(physicsClientId=c)
        self._n += 1

    def _base(self):
        p, c = self._p, self._client
        com, q_xyzw = p.getBasePositionAndOrientation(self.robot_id, physicsClientId=c)
        v_com, w = p.getBaseVelocity(self.robot_id, physicsClientId=c)
        quat = np.array([q_xyzw[3], q_xyzw[0], q_xyzw[1], q_xyzw[2]])
        r = quat_to_mat(np, quat)
        arm = r @ self._com_local
        w = np.array(w)
        return np.array(com) - arm, quat, np.array(v_com) - np.cross(w, arm), r.T @ w

    def foot_contacts(self) -> np.ndarray:
        p, c = self._p, self._client
        out = np.zeros(2, bool)
        for k, link in enumerate(self._feet):
            pts = p.getContactPoints(self.robot_id, self.floor_id, link, -1, physicsClientId=c)
            out[k] = any(pt[8] <= FOOT_CONTACT_DISTANCE for pt in pts)
        return out

    def observe(self) -> Observation:
        pos, quat, v, gyro = self._base()
        q, qd = self.joint_state()
        bp, bv, bw = self.ball_state()
        return Observation(t=self._n * self.scene.timestep, joint_q=q, joint_qd=qd, base_pos=pos, base_quat=quat, base_linvel=v,
                           gyro=gyro, ball_pos=bp, ball_vel=bv, ball_angvel=bw, foot_contact=self.foot_contacts())

    def fastest_body(self):
        # The velocity of each link's centre of mass (its inertial frame) and the base's; reads only.
        p, c, rid = self._p, self._client, self.robot_id
        names = [n for n, k in self._links.items() if k >= 0]
        states = p.getLinkStates(rid, [self._links[n] for n in names], computeLinkVelocity=1, physicsClientId=c)
        best, speed = next(n for n, k in self._links.items() if k < 0), float(np.linalg.norm(p.getBaseVelocity(rid, physicsClientId=c)[0]))
        for n, st in zip(names, states):
            v = float(np.linalg.norm(st[6]))
            if not v <= speed:  # a larger speed, or NaN
                best, speed = n, v
                if not speed == speed:
                    break
        return best, speed

    def total_mass(self) -> float:
        """Robot mass as PyBullet holds it (base + links), for tests."""
        p, c = self._p, self._client
        return sum(p.getDynamicsInfo(self.robot_id, k, physicsClientId=c)[0] for k in self._links.values())

    def ball_mass(self) -> float:
        return self._p.getDynamicsInfo(self.ball_id, -1, physicsClientId=self._client)[0]


__all__ = ["FIDELITY", "PybulletBackend"]
