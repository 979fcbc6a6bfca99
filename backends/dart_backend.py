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

Robot-floor contacts are DART's: a hard LCP contact, friction the minimum of
the two shapes' values (robot shapes 1e3, never the minimum; the floor, a
static box with its top face at z = 0, foot_friction), no restitution.

The ball's contacts are this backend's own, because DART cannot hold a
compliant contact: its contact constraint is rigid (a boxed LCP on velocities,
with a global error reduction and constraint force mixing that dartpy 6.20 does
not expose and that would soften the robot's feet too), and a shape has only a
friction and a restitution coefficient (DynamicsAspect), no stiffness or
damping. So the ball and the striker have no collision aspect (DART's solver
never sees them), and before every step `_ball_contacts` finds the ball's
contacts with the turf (the plane z = 0), the feet and shanks (the only links
the ball touches, as in the MJCF) and the striker from the same primitive
geometry (sphere against plane, box and capsule), and applies each as a pair of
external forces at the contact point: the normal force of PyBullet's
contact row with the same k and c (core.robot.SteppedContact.normal_force:
F = k x' + c v' at the end of the step, backward Euler, with the pair's inverse
mass along the normal: the ball's and J M^-1 J^T of the partner's skeleton), and
Coulomb friction that stops the slip within the step when mu F allows it, with
the pair's tangential inverse mass (Bullet's friction row). Contacts act from
a gap of BALL_SPECULATIVE_DISTANCE on, like PyBullet's. Since DART integrates
an external force exactly as its velocity update does (semi-implicit Euler),
the stepped contact is Bullet's: a 1 m drop rebounds with e 0.594-0.599 over
20 impact phases and a ~10 ms contact (PyBullet 0.593-0.602), a striker leaves
within 0.1 % of PyBullet's.

DART has no rolling friction: rolling resistance is the project's turf model
(core/turf.py) applied through step()'s ball wrench (addExtForce/addExtTorque,
world frame, at the centre).
"""
from __future__ import annotations

import math

import numpy as np

from ..core.kinematics import quat_to_mat
from ..core.robot import JOINT_NAMES, STRIKER_PARK, Scene, stepped_ball_contact
from ..core.urdf import GeomFrame, geom_frame, inertia_with_armature
from .base import Backend, Observation, ResetState

GRAVITY = 9.81
BIG_FRICTION = 1e3  # never the minimum of a pair: the other shape sets the friction
FLOOR_THICKNESS = 1.0
FLOOR_HALF = 100.0  # m, half edge of the floor box
BALL_SPECULATIVE_DISTANCE = 0.02  # m: ball contacts act from this gap on, as PyBullet's (pybullet_backend)
BALL_TOUCH = ("l_foot", "r_foot", "l_shank", "r_shank")  # the links the ball touches (the MJCF's ball pairs)
# m/s: no ball and partner close faster than this (kickbench/sim.py fails a trial whose ball exceeds 40
# m/s or any body 20 m/s), so a partner `clear` m beyond reach cannot touch the ball for
# clear / (CLOSING_SPEED_BOUND dt) steps, and _ball_contacts skips its distance tests that long.
CLOSING_SPEED_BOUND = 60.0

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
    "restitution": "no coefficient: the ball bounces off the backend's compliant ball contact (DART's own contact "
                   "cannot be compliant, see 'contact model'), the spring-damper PyBullet's contact row makes "
                   "with k = 47.1 kN/m, c = 0 (core.robot.stepped_ball_contact): e = 0.594-0.599 over 20 impact "
                   "phases of a 1 m drop, 0.592-0.596 at 0.5 m, 0.595-0.600 at 1.5 m; robot-floor contacts have "
                   "restitution 0",
    "friction combination": "robot-floor: minimum of the two shapes' values (robot 1e3, floor foot_friction); "
                            "ball contacts: turf.friction, applied by the backend (as in the MJCF)",
    "rolling friction": "none in DART; rolling resistance is core/turf.py's force/torque "
                        "(addExtForce/addExtTorque, world frame, at the ball centre)",
    "contact model": "robot-floor: hard LCP contact (Dantzig boxed LCP, 2-direction friction pyramid) with DART's "
                     "ERP 0.01 position correction. Ball (turf, feet, shanks, striker): not representable in DART "
                     "(its contact constraint is rigid; the global ERP / CFM of its ContactConstraint are not in "
                     "dartpy 6.20 and would soften every contact; a shape holds only friction and restitution), "
                     "so the backend applies it as external forces before each step: PyBullet's compliant "
                     "contact row (core.robot.SteppedContact.normal_force, the pair's inverse mass from "
                     "J M^-1 J^T) and Coulomb friction that stops the slip within a step, bounded by mu F; "
                     "contacts from sphere-plane/box/capsule geometry of the description. The ball's contacts "
                     "are resolved one by one each step (Bullet: together, by iteration); MuJoCo: soft convex "
                     "contact",
    "collision detector (ball)": "none: the ball and striker have no collision aspect; their contacts come from "
                                 "the description's primitive shapes (_sphere_geom), including a gap up to "
                                 f"{BALL_SPECULATIVE_DISTANCE * 1e3:.0f} mm (PyBullet's speculative contact)",
    "robot-floor contact": "rigid (the hard contact above); MuJoCo and MJX: a firm soft contact, solref 0.005 "
                           "(core.mjcf.ROBOT_FLOOR_CONTACT), where their default 20 ms one let the stance foot sink",
    "collision detector": "robot-floor: Bullet (native capsules; FCL would replace capsules by spheres)",
    "capsule": "CapsuleShape (height = cylinder part, as in core.urdf)",
    "contact duration": "a compliant ball contact of 9-10 steps (the stepped spring: 9.8 ms; a real ball: 8-12 ms; MuJoCo's soft "
                        "contact: 7-8 steps in a 1 m drop, 8-12 in the strikes), so a foot's drive during the contact reaches the ball as on MuJoCo: a "
                        "200 N push on a 4 kg striker at 1.5 m/s adds 0.413 m/s to the ball's exit speed (2.157 -> "
                        "2.570 m/s), MuJoCo 0.386 (tests/test_strike.py::test_driven_strike_contact_duration; the "
                        "rigid one-step contact this replaced: 0.072). The stepped spring is 0.85 of the pressure "
                        "stiffness (47.1 against 55.3 kN/m) and lasts 9.8 ms against the physical 8.9 ms: Bullet's "
                        "implicit step damps by itself, and at 1 ms by more than e = 0.6 leaves for the physical "
                        "contact (core.robot.stepped_ball_contact)",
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




def _sphere_geom(p, r, centre, rot, kind, dims):
    """(normal from the geom towards the ball centre, gap from the ball's surface to the
    geom's (negative: penetration), the geom's surface point) for a ball at p."""
    if kind == "capsule":
        axis = rot[:, 2]
        s = float(np.clip((p - centre) @ axis, -0.5 * dims[1], 0.5 * dims[1]))
        d = p - (centre + s * axis)
        dist = float(np.linalg.norm(d))
        n = d / dist if dist > 0.0 else rot[:, 0]
        return n, dist - r - dims[0], centre + s * axis + dims[0] * n
    half = 0.5 * np.asarray(dims, float)
    local = rot.T @ (p - centre)
    inside = np.abs(local) <= half
    if inside.all():  # the centre inside the box: out through the nearest face
        i = int(np.argmin(half - np.abs(local)))
        n_local = np.zeros(3)
        n_local[i] = 1.0 if local[i] >= 0.0 else -1.0
        surface = local.copy()
        surface[i] = half[i] * n_local[i]
        return rot @ n_local, -(half[i] - abs(local[i])) - r, centre + rot @ surface
    surface = np.clip(local, -half, half)
    d = local - surface
    dist = float(np.linalg.norm(d))
    return rot @ (d / dist), dist - r, centre + rot @ surface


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
                self._shape(body, geom_frame(g), BIG_FRICTION, 0.0, g.name)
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
        # No collision aspect: DART's constraint solver never sees the ball; its contacts are
        # the compliant ones of _ball_contacts (module doc).
        self._shape(bbody, GeomFrame("ball", "sphere", (ball.radius,), np.zeros(3), np.eye(3), False),
                    scene.turf.friction, 0.0, "ball")
        world.addSkeleton(bskel)
        self.ball_skel, self._ball_joint, self._ball = bskel, bjoint, bbody

        # Floor (module doc): a static box, top face at z = 0, for the robot; the ball's turf is the
        # plane z = 0 of _ball_contacts.
        fskel = dyn.Skeleton("floor")
        _, fbody = fskel.createWeldJointAndBodyNodePair()
        fbody.setName("floor")
        self._shape(fbody, GeomFrame("floor", "box", (2 * FLOOR_HALF, 2 * FLOOR_HALF, FLOOR_THICKNESS),
                                     np.array([0.0, 0.0, -FLOOR_THICKNESS / 2]), np.eye(3), True),
                    scene.foot_friction, 0.0, "floor")
        fskel.setMobile(False)
        world.addSkeleton(fskel)
        self._floor = fbody

        # Striker (strike test): a free box that touches only the ball, through _ball_contacts (no
        # collision aspect: DART's solver never sees it).
        self.striker_skel = self._striker = self._striker_joint = None
        if scene.striker is not None:
            st = scene.striker
            sskel = dyn.Skeleton("striker")
            sjoint, sbody = sskel.createFreeJointAndBodyNodePair()
            sjoint.setName("striker_root")
            sbody.setName("striker")
            sbody.setInertia(dyn.Inertia(st.mass, np.zeros(3), np.diag(np.asarray(st.inertia, float))))
            self._shape(sbody, GeomFrame("striker", "box", tuple(2.0 * h for h in st.half_extents), np.zeros(3),
                                         np.eye(3), False), BIG_FRICTION, 0.0, "striker")
            sskel.setPositions(dyn.FreeJoint.convertToPositions(self._iso(STRIKER_PARK)))
            world.addSkeleton(sskel)
            self.striker_skel, self._striker_joint, self._striker = sskel, sjoint, sbody

        # Who touches whom.
        # The world's default filter is a BodyNodeCollisionFilter; CollisionOption is
        # returned by value in dartpy, so assigning a new filter would not stick.
        filt = world.getConstraintSolver().getCollisionOption().collisionFilter
        if not isinstance(filt, dart.collision.BodyNodeCollisionFilter):  # pragma: no cover
            raise RuntimeError("DART world has no BodyNodeCollisionFilter to extend")
        self.ball_contact = stepped_ball_contact(scene.ball, scene.timestep)
        self._far_steps = 0  # steps for which no partner can reach the ball (_ball_contacts)
        self._filter = filt  # robot-floor only: the ball and the striker have no collision aspect
        self._forces = np.zeros(self._n_dofs)
        self._reset_contacts = None

        # The ball's contact partners (_ball_contacts): the contact geoms of the links it touches and
        # the striker, each with its body, skeleton, frame in the body and a bounding radius about
        # the body origin (a cheap test before the distance).
        self._partners = []
        for lname in BALL_TOUCH:
            for g in robot.link(lname).geoms:
                if g.contact:
                    self._partners.append(self._partner(bodies[lname], skel, geom_frame(g), free=False))
        if self._striker is not None:
            self._partners.append(self._partner(self._striker, self.striker_skel, GeomFrame(
                "striker", "box", tuple(2.0 * h for h in scene.striker.half_extents), np.zeros(3), np.eye(3), False),
                free=True))

    @staticmethod
    def _partner(body, skel, gf: GeomFrame, free: bool) -> dict:
        if gf.kind == "box":
            reach = float(np.linalg.norm(gf.pos) + 0.5 * np.linalg.norm(gf.dims))
        elif gf.kind == "capsule":
            reach = float(np.linalg.norm(gf.pos) + 0.5 * gf.dims[1] + gf.dims[0])
        else:  # pragma: no cover - the ball touches boxes and capsules only
            raise ValueError(f"no ball contact with a {gf.kind}")
        return dict(body=body, skel=skel, gf=gf, reach=reach, free=free)

    def _ball_contacts(self) -> None:
        """The ball's compliant contacts for the coming step, as external forces on the ball
        and its partners (module doc): for each partner within BALL_SPECULATIVE_DISTANCE,
        the normal force of core.robot.SteppedContact (Bullet's contact row, with the pair's
        inverse mass along the normal) and Coulomb friction that ends the slip in the step
        if mu times that force allows (Bullet's friction row)."""
        scene = self.scene
        dt, ball, mu, bc = scene.timestep, scene.ball, scene.turf.friction, self.ball_contact
        r, m = ball.radius, ball.mass
        inv_t = 1.0 / m + r * r / ball.inertia  # the ball's inverse mass across a contact normal (shell spin)
        b = self._ball
        p = np.array(b.getWorldTransform().translation())
        near = []
        if self._far_steps > 0:
            self._far_steps -= 1
        else:
            margin = math.inf
            for pt in self._partners:
                tf = pt["body"].getWorldTransform()
                o = np.array(tf.translation())
                clear = float(np.linalg.norm(p - o)) - r - pt["reach"]  # a lower bound on the gap
                if clear < BALL_SPECULATIVE_DISTANCE:
                    rot = np.array(tf.rotation())
                    gf = pt["gf"]
                    n, gap, q = _sphere_geom(p, r, o + rot @ gf.pos, rot @ gf.rot, gf.kind, gf.dims)
                    if gap < BALL_SPECULATIVE_DISTANCE:
                        near.append((pt, n, gap, q, o, rot))
                margin = min(margin, clear - BALL_SPECULATIVE_DISTANCE)
            if not near:  # no partner can come within reach in the next _far_steps steps
                self._far_steps = max(0, int(margin / (CLOSING_SPEED_BOUND * dt)))
        on_turf = p[2] - r < BALL_SPECULATIVE_DISTANCE
        if not (on_turf or near):
            return
        world = self._dart.dynamics.Frame.World()
        v = np.array(b.getLinearVelocity(world, world))
        w = np.array(b.getAngularVelocity(world, world))
        force, torque = np.zeros(3), np.zeros(3)
        if on_turf:  # the plane z = 0: normal +z, the ball's inverse mass alone
            f_n = bc.normal_force(r - p[2], GRAVITY * dt - v[2], 1.0 / m, dt)
            if f_n > 0.0:
                sx, sy = v[0] - r * w[1], v[1] + r * w[0]  # contact-point slip, (0, 0, -r) from the centre
                speed = math.hypot(sx, sy)
                f = np.array([0.0, 0.0, f_n])
                if speed > 0.0:
                    f_t = min(speed / (dt * inv_t), mu * f_n) / speed
                    f[0], f[1] = -f_t * sx, -f_t * sy
                force += f
                torque += np.array([r * f[1], -r * f[0], 0.0])  # (0, 0, -r) x f
        for pt, n, gap, q, o, rot in near:
            arm = -r * n  # ball centre -> contact point
            v_rel = v + np.cross(w, arm)
            body, skel = pt["body"], pt["skel"]
            local = rot.T @ (q - o)
            v_rel = v_rel - np.array(body.getLinearVelocity(local, world, world))
            a_rel = 0.0 if pt["free"] else -GRAVITY  # the pair's relative z acceleration without contact
            jac = np.array(skel.getLinearJacobian(body, local, world))
            # The pair's inverse mass (3x3, world) at the contact: the ball's and J M^-1 J^T of the partner's.
            inv = np.eye(3) / m + (inv_t - 1.0 / m) * (np.eye(3) - np.outer(n, n)) + jac @ skel.getInvMassMatrix() @ jac.T
            approach = -(v_rel @ n + dt * a_rel * n[2])
            f_n = bc.normal_force(-gap, approach, float(n @ inv @ n), dt)
            if f_n <= 0.0:
                continue
            f = f_n * n
            slip = v_rel - (v_rel @ n) * n
            speed = float(np.linalg.norm(slip))
            if speed > 0.0:
                t = slip / speed
                f = f - min(speed / (dt * float(t @ inv @ t)), mu * f_n) * t
            force += f
            torque += np.cross(arm, f)
            body.addExtForce(-f, q, False, False)
        b.addExtForce(force, np.zeros(3), False, True)
        b.addExtTorque(torque, False)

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
        self._far_steps = 0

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
        self._ball_contacts()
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
