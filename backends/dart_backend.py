"""DART backend: the Skeleton built in code from the single description.

DART's URDF loader rejects <capsule>, so the robot is built here directly from
`Scene.robot` (the same link tree core/urdf.py writes): a FreeJoint root (the
trunk) and RevoluteJoints, each link's inertia at its centre of mass, and
Box/Capsule/Sphere shapes placed with core.urdf.geom_frame. Only geoms with
`contact=True` get a collision aspect; the others are visual only. Collision
detection is DART's Bullet detector (FCL turns capsules into spheres).

Joints: FORCE actuators; viscous damping (DART integrates it implicitly),
Coulomb friction (a DART constraint, like MuJoCo's frictionloss) and position
limits with setLimitEnforcement(True). DART has no armature/rotor inertia
(no setArmature in dartpy 6.20): each joint's armature is added to its child
body's inertia about the joint axis (core.urdf.inertia_with_armature, the
same inertias the PyBullet URDF carries), recorded in FIDELITY.

Contact materials. DART combines friction by the minimum and restitution by
the product of the two shapes' values. As in the PyBullet backend, the floor is
two coincident static boxes, `floor` for the robot and `ball_floor` for the
ball, each blacklisted against the other's bodies, so that robot-floor,
ball-floor and ball-robot contacts get MuJoCo's parameters (core/mjcf.py):
robot shapes friction 1e3 (never the minimum) and restitution 1 (feet,
shanks) or 0 (trunk); `floor` friction foot_friction, restitution 0;
`ball_floor` friction 1e3, restitution 1; the ball friction turf.friction
and restitution e. DART bounces only when e |v_in| > 0.1 m/s
(DART_BOUNCING_VELOCITY_THRESHOLD). DART has no rolling friction: rolling
resistance is the project's turf model (core/turf.py) applied through
step()'s ball wrench (addExtForce/addExtTorque, world frame, at the centre).
"""
from __future__ import annotations

import numpy as np

from ..core.kinematics import quat_to_mat
from ..core.robot import JOINT_NAMES, STRIKER_PARK, Scene
from ..core.urdf import GeomFrame, geom_frame, inertia_with_armature
from .base import Backend, Observation, ResetState

GRAVITY = 9.81
BIG_FRICTION = 1e3  # never the minimum of a pair: the other shape sets the friction
FLOOR_THICKNESS = 1.0
FLOOR_HALF = 100.0  # m, half edge of the floor boxes

FIDELITY: dict[str, str] = {
    "armature": "approximated (dartpy 6.20 has no joint armature / rotor inertia): each joint's armature "
                "(0.015 kg m^2 per servo, the description's) is added to its child link's rotational inertia "
                "about the joint axis (the link's centre-of-mass inertia diagonal component along the axis += "
                "joint.armature; mass and centre of mass unchanged), core.urdf.inertia_with_armature, set with "
                "BodyNode.setInertia. MuJoCo and MJX hold it the same way (core.mjcf.compile_scene), so every "
                "engine integrates the same joint-space inertia",
    "joint damping": "DegreeOfFreedom damping coefficient (viscous, integrated implicitly by DART)",
    "joint friction loss": "Joint Coulomb friction (DART's JointCoulombFrictionConstraint)",
    "joint limits": "position limits with setLimitEnforcement(True) (JointLimitConstraint)",
    "restitution": "Newton-style coefficient, product of the two shapes' values, bounce only above "
                   "0.1 m/s (DART_BOUNCING_VELOCITY_THRESHOLD); ball value = scene.ball.restitution "
                   "(MuJoCo: an under-damped soft contact)",
    "friction combination": "minimum of the two shapes' values; a separate static floor for the ball gives "
                            "robot-floor, ball-floor and ball-robot friction as in the MJCF",
    "rolling friction": "none in DART; rolling resistance is core/turf.py's force/torque "
                        "(addExtForce/addExtTorque, world frame, at the ball centre)",
    "contact model": "hard LCP contact (Dantzig boxed LCP, 2-direction friction pyramid) with DART's "
                     "ERP 0.01 position correction; MuJoCo: soft convex contact",
    "collision detector": "Bullet (native capsules; FCL would replace capsules by spheres)",
    "capsule": "CapsuleShape (height = cylinder part, as in core.urdf)",
    "contact duration": "one impulse within 1-2 steps (1 from touch; a real ball: ~8.7 ms, MuJoCo's soft contact), "
                        "so the drive of a foot during the contact is lost: a 200 N push on a 4 kg striker at "
                        "1.5 m/s adds 0.072 m/s to the ball's exit speed (2.167 -> 2.239 m/s; the push of the one "
                        "step, restituted: (1 + e) F dt / (M + m)), against 0.386 m/s on MuJoCo "
                        "(tests/test_strike.py::test_driven_strike_contact_duration)",
    "warnings": "none exposed: dartpy 6.20 has no warning counter, callback or solver status in its Python API "
                "(DART writes its warnings, dtwarn, to its log on stderr; dartpy.common.warn only writes one), so a DART trial "
                "cannot turn an engine warning into a trial error as MuJoCo's do (data.warning). What a warning "
                "would flag is caught by kickbench's own checks on every control tick (kickbench/sim.py: a "
                "non-finite state, the ball over 40 m/s, a body over 20 m/s, a joint over 100 rad/s)",
}


def _mat_to_quat(r: np.ndarray) -> np.ndarray:
    """(w, x, y, z) of a rotation matrix, w >= 0."""
    t = np.trace(r)
    if t > 0.0:
        s = 2.0 * np.sqrt(t + 1.0)
        q = np.array([0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s])
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k])
        q = np.empty(4)
        q[0] = (r[k, j] - r[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (r[j, i] + r[i, j]) / s
        q[1 + k] = (r[k, i] + r[i, k]) / s
    q = q / np.linalg.norm(q)
    return q if q[0] >= 0.0 else -q




class DartBackend(Backend):
    name = "dart"
    extra = "dart"

    @classmethod
    def engine_version(cls) -> str:
        import dartpy
        return dartpy.__version__

    # -- building ------------------------------------------------------------
    def _iso(self, pos, rot=None):
        tf = self._dart.math.Isometry3()
        tf.set_identity()
        if rot is not None:
            tf.set_rotation(np.asarray(rot, float))
        tf.set_translation(np.asarray(pos, float))
        return tf

    def _shape(self, body, gf, friction: float, restitution: float, name: str):
        dyn = self._dart.dynamics
        if gf.kind == "box":
            shape = dyn.BoxShape(np.asarray(gf.dims, float))
        elif gf.kind == "sphere":
            shape = dyn.SphereShape(gf.dims[0])
        elif gf.kind == "capsule":
            shape = dyn.CapsuleShape(gf.dims[0], gf.dims[1])
        else:  # pragma: no cover - geom_frame already rejects it
            raise ValueError(gf.kind)
        node = body.createShapeNode(shape, name)
        node.setRelativeTransform(self._iso(gf.pos, gf.rot))
        node.createVisualAspect()
        if gf.contact:
            node.createCollisionAspect()
            dyn_aspect = node.createDynamicsAspect()
            dyn_aspect.setFrictionCoeff(friction)
            dyn_aspect.setRestitutionCoeff(restitution)
        return node

    def build(self, scene: Scene) -> None:
        import dartpy as dart
        self._dart = dart
        self.scene = scene
        self._make_world()

    def _make_world(self) -> None:
        """A new World with new Skeletons, collision detector and filter for
        self.scene: the whole engine state of this backend (see reset)."""
        dart = self._dart
        dyn = dart.dynamics
        scene = self.scene
        robot = scene.robot
        world = dart.simulation.World()
        world.setTimeStep(scene.timestep)
        world.setGravity(np.array([0.0, 0.0, -GRAVITY]))
        world.getConstraintSolver().setCollisionDetector(dart.collision.BulletCollisionDetector())
        self.world = world

        # Robot skeleton.
        skel = dyn.Skeleton(robot.name)
        bodies = {}
        ball_touch = {"l_foot", "r_foot", "l_shank", "r_shank"}
        for link in robot.links:
            if link.joint is None:
                joint, body = skel.createFreeJointAndBodyNodePair()
                joint.setName("root")
            else:
                props = dyn.RevoluteJointProperties()
                props.mName = link.joint.name
                props.mAxis = np.asarray(link.joint.axis, float)
                props.mT_ParentBodyToJoint = self._iso(link.pos)
                joint, body = skel.createRevoluteJointAndBodyNodePair(bodies[link.parent], props)
                j = link.joint
                joint.setActuatorType(dyn.ActuatorType.FORCE)
                joint.setPositionLowerLimit(0, j.lower)
                joint.setPositionUpperLimit(0, j.upper)
                joint.setLimitEnforcement(True)
                joint.setDampingCoefficient(0, j.damping)
                joint.setCoulombFriction(0, j.frictionloss)
            body.setName(link.name)
            # Armature folded into the body's inertia about the joint axis (FIDELITY).
            body.setInertia(dyn.Inertia(link.mass, np.asarray(link.com, float),
                                        np.diag(np.asarray(inertia_with_armature(link), float))))
            for g in link.geoms:
                self._shape(body, geom_frame(g), BIG_FRICTION, 1.0 if link.name in ball_touch else 0.0, g.name)
            bodies[link.name] = body
        skel.setSelfCollisionCheck(False)
        world.addSkeleton(skel)
        self.skel = skel
        self._bodies = bodies
        self._trunk = bodies[robot.links[0].name]
        self._bodies = list(bodies.values())
        self._root = skel.getJoint("root")
        self._dofs = np.array([skel.getJoint(n).getIndexInSkeleton(0) for n in JOINT_NAMES])
        self._n_dofs = skel.getNumDofs()
        self._feet = [bodies[f"{s}_foot"] for s in "lr"]

        # Ball.
        ball = scene.ball
        bskel = dyn.Skeleton("ball")
        bjoint, bbody = bskel.createFreeJointAndBodyNodePair()
        bjoint.setName("ball_root")
        bbody.setName("ball")
        bi = ball.inertia
        bbody.setInertia(dyn.Inertia(ball.mass, np.zeros(3), np.diag([bi, bi, bi])))
        self._shape(bbody, GeomFrame("ball", "sphere", (ball.radius,), np.zeros(3), np.eye(3), True),
                    scene.turf.friction, ball.restitution, "ball")
        world.addSkeleton(bskel)
        self.ball_skel, self._ball_joint, self._ball = bskel, bjoint, bbody

        # Floors (module doc): static boxes, top face at z = 0.
        floors = {}
        for fname, fric, rest in (("floor", scene.foot_friction, 0.0), ("ball_floor", BIG_FRICTION, 1.0)):
            fskel = dyn.Skeleton(fname)
            _, fbody = fskel.createWeldJointAndBodyNodePair()
            fbody.setName(fname)
            self._shape(fbody, GeomFrame(fname, "box", (2 * FLOOR_HALF, 2 * FLOOR_HALF, FLOOR_THICKNESS),
                                   np.array([0.0, 0.0, -FLOOR_THICKNESS / 2]), np.eye(3), True), fric, rest, fname)
            fskel.setMobile(False)
            world.addSkeleton(fskel)
            floors[fname] = fbody
        self._floor, self._ball_floor = floors["floor"], floors["ball_floor"]

        # Striker (strike test): a free box with the feet's materials (friction BIG_FRICTION, restitution
        # 1, so the pair gets the ball's friction and restitution), blacklisted against all but the ball.
        self.striker_skel = self._striker = self._striker_joint = None
        if scene.striker is not None:
            st = scene.striker
            sskel = dyn.Skeleton("striker")
            sjoint, sbody = sskel.createFreeJointAndBodyNodePair()
            sjoint.setName("striker_root")
            sbody.setName("striker")
            sbody.setInertia(dyn.Inertia(st.mass, np.zeros(3), np.diag(np.asarray(st.inertia, float))))
            self._shape(sbody, GeomFrame("striker", "box", tuple(2.0 * h for h in st.half_extents), np.zeros(3),
                                         np.eye(3), True), BIG_FRICTION, 1.0, "striker")
            sskel.setPositions(dyn.FreeJoint.convertToPositions(self._iso(STRIKER_PARK)))
            world.addSkeleton(sskel)
            self.striker_skel, self._striker_joint, self._striker = sskel, sjoint, sbody

        # Who touches whom.
        # The world's default filter is a BodyNodeCollisionFilter; CollisionOption is
        # returned by value in dartpy, so assigning a new filter would not stick.
        filt = world.getConstraintSolver().getCollisionOption().collisionFilter
        if not isinstance(filt, dart.collision.BodyNodeCollisionFilter):  # pragma: no cover
            raise RuntimeError("DART world has no BodyNodeCollisionFilter to extend")
        for lname, body in bodies.items():
            filt.addBodyNodePairToBlackList(body, self._ball_floor)
            if lname not in ball_touch:
                filt.addBodyNodePairToBlackList(body, self._ball)
        filt.addBodyNodePairToBlackList(self._ball, self._floor)
        filt.addBodyNodePairToBlackList(self._floor, self._ball_floor)
        if self._striker is not None:
            for other in (*bodies.values(), self._floor, self._ball_floor):
                filt.addBodyNodePairToBlackList(self._striker, other)
        self._filter = filt
        self._forces = np.zeros(self._n_dofs)
        self._reset_contacts = None

    # -- state -----------------------------------------------------------------
    def reset(self, state: ResetState) -> None:
        """Rebuild the World (Skeletons, collision detector and filter) and put
        `state` in it, so that a run depends on `state` alone, never on what ran
        before. World.reset() and the Skeletons' reset*() calls do not restore
        everything: BulletCollisionDetector keeps Bullet's overlapping-pair cache,
        whose persistent contact manifolds carry the previous run's contact points
        into the first steps of the next (the same walk run twice differed by up
        to 7e-3 rad in joint angles from the first control tick on; separating
        every body before the reset, which drops the pairs, removed it), and
        DART 6.20 keeps state that dartpy cannot reset, such as automatic
        deactivation's per-Skeleton rest bookkeeping (on by default). A rebuild
        costs about 7 ms."""
        self._make_world()
        skel = self.skel
        quat = np.asarray(state.base_quat, float)
        quat = quat / np.linalg.norm(quat)
        q = np.zeros(self._n_dofs)
        q[:6] = self._dart.dynamics.FreeJoint.convertToPositions(self._iso(state.base_pos, quat_to_mat(np, quat)))
        q[self._dofs] = state.joint_q
        skel.setPositions(q)
        qd = np.zeros(self._n_dofs)
        if state.joint_qd is not None:
            qd[self._dofs] = state.joint_qd
        skel.setVelocities(qd)
        if state.base_linvel is not None:
            self._root.setLinearVelocity(np.asarray(state.base_linvel, float))
        self.ball_skel.setPositions(self._dart.dynamics.FreeJoint.convertToPositions(self._iso(state.ball_pos)))
        if state.ball_vel is not None:
            self._ball_joint.setLinearVelocity(np.asarray(state.ball_vel, float))
        if self.striker_skel is not None:
            sp = STRIKER_PARK if state.striker_pos is None else state.striker_pos
            self.striker_skel.setPositions(self._dart.dynamics.FreeJoint.convertToPositions(self._iso(sp)))
            if state.striker_vel is not None:
                self._striker_joint.setLinearVelocity(np.asarray(state.striker_vel, float))
        elif state.striker_pos is not None or state.striker_vel is not None:
            self._require_striker()
        # Contacts of the reset pose (MuJoCo's reset runs mj_forward, which finds them too).
        self._reset_contacts = self._dart.collision.CollisionResult()
        self.world.checkCollision(self.world.getConstraintSolver().getCollisionOption(), self._reset_contacts)

    def place_ball(self, pos, vel=None) -> None:
        b = self.ball_skel
        b.resetVelocities()
        b.resetAccelerations()
        b.clearExternalForces()
        b.setPositions(self._dart.dynamics.FreeJoint.convertToPositions(self._iso(pos)))
        if vel is not None:
            self._ball_joint.setLinearVelocity(np.asarray(vel, float))

    def joint_state(self):
        return self.skel.getPositions()[self._dofs], self.skel.getVelocities()[self._dofs]

    def ball_state(self):
        b = self._ball
        world = self._dart.dynamics.Frame.World()
        return (np.array(b.getWorldTransform().translation()), np.array(b.getLinearVelocity(world, world)),
                np.array(b.getAngularVelocity(world, world)))

    def striker_state(self):
        self._require_striker()
        b = self._striker
        world = self._dart.dynamics.Frame.World()
        return np.array(b.getWorldTransform().translation()), np.array(b.getLinearVelocity(world, world))

    def step(self, torques, ball_force, ball_torque) -> None:
        f = self._forces
        f[self._dofs] = torques
        self.skel.setForces(f)
        bf = np.asarray(ball_force, float)
        bt = np.asarray(ball_torque, float)
        if bf.any() or bt.any():
            self._ball.addExtForce(bf, np.zeros(3), False, True)
            self._ball.addExtTorque(bt, False)
        if self._striker is not None and self.scene.striker.push != 0.0:
            # Striker.push, +x world at its centre of mass (the body origin); world.step() clears it.
            self._striker.addExtForce(np.array([self.scene.striker.push, 0.0, 0.0]), np.zeros(3), False, True)
        self.world.step()  # clears forces and external forces after the step
        self._reset_contacts = None

    def foot_contacts(self) -> np.ndarray:
        result = self._reset_contacts if self._reset_contacts is not None else self.world.getLastCollisionResult()
        out = np.zeros(2, bool)
        for c in result.getContacts():
            a = c.collisionObject1.getShapeFrame().asShapeNode().getBodyNodePtr()
            b = c.collisionObject2.getShapeFrame().asShapeNode().getBodyNodePtr()
            names = {a.getName(), b.getName()}
            if "floor" in names:
                if "l_foot" in names:
                    out[0] = True
                elif "r_foot" in names:
                    out[1] = True
        return out

    def observe(self) -> Observation:
        dart = self._dart
        world = dart.dynamics.Frame.World()
        tr = self._trunk
        tf = tr.getWorldTransform()
        r = np.array(tf.rotation())
        q, qd = self.joint_state()
        bp, bv, bw = self.ball_state()
        return Observation(
            t=float(self.world.getTime()), joint_q=q, joint_qd=qd, base_pos=np.array(tf.translation()),
            base_quat=_mat_to_quat(r), base_linvel=np.array(tr.getLinearVelocity(world, world)),
            gyro=np.array(tr.getAngularVelocity(world, tr)), ball_pos=bp, ball_vel=bv, ball_angvel=bw,
            foot_contact=self.foot_contacts())

    def fastest_body(self):
        # Each robot body's centre-of-mass velocity (world frame); reads only.
        best, speed = None, -1.0
        for body in self._bodies:
            v = float(np.linalg.norm(body.getCOMLinearVelocity()))
            if not v <= speed:
                best, speed = body.getName(), v
                if not speed == speed:
                    break
        return best, speed

    def total_mass(self) -> float:
        return float(self.skel.getMass())

    def ball_mass(self) -> float:
        return float(self.ball_skel.getMass())


__all__ = ["DartBackend", "FIDELITY"]
