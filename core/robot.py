"""adult135: a 20-joint, 1.35 m, 19 kg humanoid with NimbRo-OP2X proportions.

This module is the single source of truth for the robot. Every engine's model
(MJCF for MuJoCo/MJX, URDF for PyBullet/DART) is generated from `ADULT135`.

Where the numbers come from (see shared/REFERENCE.md):
- Segment lengths, hip spacing (y = +-0.08 m), shoulder spacing (y = +-0.2056 m)
  and link masses: the public NimbRo-OP2X xacro (AIS-Bonn/humanoid_op_ros,
  nimbro_op2x_base.xacro, BSD-3-Clause).
- Total mass 19 kg and height 1.35 m: Ficht et al., Humanoids 2018. The xacro
  links sum to 16.618 kg; the 2.382 kg difference (battery, electronics) is put
  in the trunk.
- Foot 0.30 x 0.17 m, centre 0.046 m ahead of the ankle: the xacro's collision hull.
- Actuators: Dynamixel XM540-W270 at 14.8 V (12.9 N m stall, 3.87 rad/s no-load),
  *unverified* for the OP2X. Two actuations of the same links (`robot_by_name`):
  `adult135`, serial legs with two servos on hip roll/pitch, knee and ankle pitch
  (10 per leg, the first model); `adult135_pk`, the OP2X's parallel-kinematics legs as
  NimbRo's software drives them (13 servos per leg, thigh = hip pitch, shank = hip pitch
  + knee, the foot held parallel to the hip by a linkage), see `build_adult135_pk`.

Modelling choices (ours, documented in docs/model.md):
- The parallel-linkage legs become the usual serial leg with the same lengths.
  Hip yaw, roll and pitch axes intersect at one "hip point"; ankle pitch and roll
  axes intersect at one "ankle point". The xacro's 0.061 + 0.03345 m between hip
  yaw and hip pitch is put above the hip point (along the yaw axis, so it changes
  nothing kinematically), and the 0.03345 m ankle pitch-to-roll offset is added to
  the ankle-to-sole height, so hip point to sole stays 0.685 m with a straight leg.
  This gives an exact closed-form 6-DOF leg IK (core/kinematics.py).
- The xacro puts every centre of mass at its joint frame and has no limits. Here
  each link's mass sits in a primitive solid whose centre is the link's centre of
  mass and whose uniform-density inertia is the link's inertia.
- Armature (reflected rotor inertia) 0.015 kg m^2 per servo and friction loss
  0.05 N m per servo are estimates (*unverified*), scaled by the servo count.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import lru_cache

import numpy as np

# --- Dimensions (m) -------------------------------------------------------
HIP_Y = 0.08  # hip yaw axes at y = +-0.08
HIP_DROP = 0.061 + 0.03345  # trunk origin (hip yaw level) to the hip point
THIGH = 0.29835
SHANK = 0.29835
ANKLE_TO_SOLE = 0.055 + 0.03345  # ankle point to sole plane
LEG_LENGTH = THIGH + SHANK + ANKLE_TO_SOLE  # hip point to sole, straight: 0.685
FOOT_LENGTH = 0.30
FOOT_WIDTH = 0.17
FOOT_HEIGHT = 0.07  # box from the sole up to just below the ankle point
FOOT_X_OFFSET = 0.046  # foot centre ahead of the ankle
FOOT_TIP_X = FOOT_X_OFFSET + FOOT_LENGTH / 2  # foot tip ahead of the ankle: 0.196
SHOULDER_Y = 0.2056
SHOULDER_Z = 0.28  # above the trunk origin
UPPER_ARM = 0.25
LOWER_ARM = 0.25
TRUNK_SIZE = (0.18, 0.30, 0.33)  # x, y, z of the trunk box, bottom at the origin
NECK_Z = 0.33
NECK_LENGTH = 0.05
HEAD_SIZE = (0.16, 0.16, 0.19)

# --- Actuator (Dynamixel XM540-W270 class at 14.8 V) ------------------------
STALL_TORQUE = 12.9  # N m per servo
NO_LOAD_SPEED = 3.87  # rad/s (37 rpm)
ARMATURE_PER_SERVO = 0.015  # kg m^2, estimate
FRICTIONLOSS_PER_SERVO = 0.05  # N m, estimate
DAMPING_PER_SERVO = 0.05  # N m s/rad, viscous, estimate

TOTAL_MASS = 19.0
XACRO_MASS = 16.618


@dataclass(frozen=True)
class Geom:
    """A primitive collision/visual shape in its link's frame.

    kind: "box" (size = half extents), "capsule" (size = (radius,), from/to the
    end points), "sphere" (size = (radius,)).
    """

    name: str
    kind: str
    size: tuple[float, ...]
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    fromto: tuple[float, float, float, float, float, float] | None = None
    contact: bool = True  # foot boxes, shanks and the trunk collide; others are visual


@dataclass(frozen=True)
class Joint:
    """A revolute joint. `servos`: on a serial robot (no `Robot.actuators`), the servos
    driving this joint (torque and gain multiplier); on every robot, the servo rotors
    whose armature, friction loss and damping the engines put on this joint (its child
    link, see docs/model.md, "Leg actuation"). `gear`: the reduction between those rotors
    and the joint (armature and damping scale with gear^2, friction loss with gear)."""

    name: str
    axis: tuple[float, float, float]
    lower: float
    upper: float
    servos: int = 1
    gear: float = 1.0

    @property
    def armature(self) -> float:
        return ARMATURE_PER_SERVO * self.servos * self.gear ** 2

    @property
    def frictionloss(self) -> float:
        return FRICTIONLOSS_PER_SERVO * self.servos * self.gear

    @property
    def damping(self) -> float:
        return DAMPING_PER_SERVO * self.servos * self.gear ** 2


@dataclass(frozen=True)
class Link:
    """A rigid body. `pos` is its frame origin in the parent frame (no rotation:
    every frame is parallel to the trunk in the zero pose). Inertia is the
    diagonal at the centre of mass, in the link frame."""

    name: str
    parent: str | None
    pos: tuple[float, float, float]
    joint: Joint | None
    mass: float
    com: tuple[float, float, float]
    inertia: tuple[float, float, float]
    geoms: tuple[Geom, ...] = field(default_factory=tuple)


@dataclass(frozen=True)
class Actuator:
    """One actuator coordinate: theta = sum(coef * q[joint] for joint, coef in row).

    A motor (`linkage` False) is `servos` servos behind a `gear` reduction, position
    controlled inside the torque-speed envelope (core/servo.py). A linkage (`linkage`
    True) has no motor: it is a rigid mechanism (the leg's parallelogram) held at `hold`
    by a stiff spring-damper (`kp`, `kd`) with no torque limit; its reference is `hold`,
    whatever the controller asks of the joints."""

    name: str
    row: tuple[tuple[str, float], ...]
    servos: int = 1
    gear: float = 1.0
    linkage: bool = False
    hold: float = 0.0  # rad, linkage reference
    kp: float = 0.0  # N m/rad, linkage stiffness
    kd: float = 0.0  # N m s/rad, linkage damping


@dataclass(frozen=True)
class Robot:
    """The link tree, and how it is actuated. `actuators` empty: serial, one actuator
    per joint (the identity map) with `Joint.servos` servos each. Otherwise the
    actuators' rows make the map theta = A q (`actuator_map`), and the servo model
    (core/servo.py) works in actuator space."""

    name: str
    links: tuple[Link, ...]
    actuators: tuple[Actuator, ...] = ()

    @property
    def joints(self) -> tuple[Joint, ...]:
        return tuple(link.joint for link in self.links if link.joint is not None)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    @property
    def total_mass(self) -> float:
        return sum(link.mass for link in self.links)

    def link(self, name: str) -> Link:
        for link in self.links:
            if link.name == name:
                return link
        raise KeyError(f"robot {self.name!r} has no link {name!r}")

    def joint(self, name: str) -> Joint:
        for j in self.joints:
            if j.name == name:
                return j
        raise KeyError(f"robot {self.name!r} has no joint {name!r}")

    def children(self, name: str) -> tuple[Link, ...]:
        return tuple(link for link in self.links if link.parent == name)


# --- Inertia of primitive solids -----------------------------------------
def box_inertia(mass: float, size: tuple[float, float, float]) -> tuple[float, float, float]:
    """Diagonal inertia of a uniform box with full edge lengths `size`."""
    x, y, z = size
    return (mass * (y * y + z * z) / 12, mass * (x * x + z * z) / 12, mass * (x * x + y * y) / 12)


def rod_inertia(mass: float, length: float, radius: float, axis: int = 2) -> tuple[float, float, float]:
    """Diagonal inertia of a uniform solid cylinder along `axis`."""
    along = 0.5 * mass * radius * radius
    across = mass * (3 * radius * radius + length * length) / 12
    out = [across, across, across]
    out[axis] = along
    return tuple(out)


def sphere_inertia(mass: float, radius: float, shell: bool = False) -> tuple[float, float, float]:
    k = 2.0 / 3.0 if shell else 2.0 / 5.0
    i = k * mass * radius * radius
    return (i, i, i)


def _leg(side: str) -> list[Link]:
    s = 1.0 if side == "left" else -1.0
    p = side[0]  # "l" / "r"
    hip_roll_range = (-0.35, 0.75) if s > 0 else (-0.75, 0.35)  # outward abduction larger
    ankle_roll_range = (-0.6, 0.6)
    # Centres of mass (link frame), chosen along each segment (see module doc).
    thigh_com = (0.0, 0.0, -0.12)
    shank_com = (0.0, 0.0, -0.11)
    foot_com = (FOOT_X_OFFSET, 0.0, -ANKLE_TO_SOLE + FOOT_HEIGHT / 2)
    return [
        Link(f"{p}_hip_yaw_link", "trunk", (0.0, s * HIP_Y, -HIP_DROP),
             Joint(f"{p}_hip_yaw", (0, 0, 1), -0.8, 0.8, servos=1),
             0.315, (0.0, 0.0, 0.045), rod_inertia(0.315, 0.06, 0.03),
             (Geom(f"{p}_hip_yaw_geom", "capsule", (0.03,), fromto=(0, 0, 0.03, 0, 0, 0.07), contact=False),)),
        Link(f"{p}_hip_roll_link", f"{p}_hip_yaw_link", (0.0, 0.0, 0.0),
             Joint(f"{p}_hip_roll", (1, 0, 0), *hip_roll_range, servos=2),
             0.527, (0.0, 0.0, 0.0), rod_inertia(0.527, 0.10, 0.035, axis=0),
             (Geom(f"{p}_hip_roll_geom", "capsule", (0.035,), fromto=(-0.05, 0, 0, 0.05, 0, 0), contact=False),)),
        Link(f"{p}_thigh", f"{p}_hip_roll_link", (0.0, 0.0, 0.0),
             Joint(f"{p}_hip_pitch", (0, 1, 0), -2.0, 1.0, servos=2),
             0.555, thigh_com, rod_inertia(0.555, THIGH, 0.04),
             (Geom(f"{p}_thigh_geom", "capsule", (0.045,), fromto=(0, 0, -0.04, 0, 0, -THIGH + 0.04), contact=False),)),
        Link(f"{p}_shank", f"{p}_thigh", (0.0, 0.0, -THIGH),
             Joint(f"{p}_knee_pitch", (0, 1, 0), 0.0, 2.5, servos=2),
             1.834, shank_com, rod_inertia(1.834, SHANK, 0.045),
             (Geom(f"{p}_shank_geom", "capsule", (0.045,), fromto=(0, 0, -0.05, 0, 0, -SHANK + 0.06), contact=True),)),
        Link(f"{p}_ankle_link", f"{p}_shank", (0.0, 0.0, -SHANK),
             Joint(f"{p}_ankle_pitch", (0, 1, 0), -1.2, 1.2, servos=2),
             0.527, (0.0, 0.0, 0.0), rod_inertia(0.527, 0.10, 0.035, axis=1),
             (Geom(f"{p}_ankle_geom", "capsule", (0.035,), fromto=(0, -0.05, 0, 0, 0.05, 0), contact=False),)),
        Link(f"{p}_foot", f"{p}_ankle_link", (0.0, 0.0, 0.0),
             Joint(f"{p}_ankle_roll", (1, 0, 0), *ankle_roll_range, servos=1),
             0.500, foot_com, box_inertia(0.500, (FOOT_LENGTH, FOOT_WIDTH, FOOT_HEIGHT)),
             (Geom(f"{p}_foot_geom", "box", (FOOT_LENGTH / 2, FOOT_WIDTH / 2, FOOT_HEIGHT / 2),
                   pos=foot_com, contact=True),)),
    ]


def _arm(side: str) -> list[Link]:
    s = 1.0 if side == "left" else -1.0
    p = side[0]
    return [
        Link(f"{p}_shoulder_link", "trunk", (0.0, s * SHOULDER_Y, SHOULDER_Z),
             Joint(f"{p}_shoulder_pitch", (0, 1, 0), -3.0, 3.0),
             0.160, (0.0, 0.0, 0.0), rod_inertia(0.160, 0.06, 0.03, axis=1),
             (Geom(f"{p}_shoulder_geom", "sphere", (0.035,), contact=False),)),
        Link(f"{p}_upper_arm", f"{p}_shoulder_link", (0.0, 0.0, 0.0),
             Joint(f"{p}_shoulder_roll", (1, 0, 0), *((-0.3, 1.6) if s > 0 else (-1.6, 0.3))),
             0.523, (0.0, 0.0, -UPPER_ARM / 2), rod_inertia(0.523, UPPER_ARM, 0.035),
             (Geom(f"{p}_upper_arm_geom", "capsule", (0.035,), fromto=(0, 0, -0.02, 0, 0, -UPPER_ARM), contact=False),)),
        Link(f"{p}_lower_arm", f"{p}_upper_arm", (0.0, 0.0, -UPPER_ARM),
             Joint(f"{p}_elbow_pitch", (0, 1, 0), -2.2, 0.0),
             0.475, (0.0, 0.0, -LOWER_ARM / 2), rod_inertia(0.475, LOWER_ARM, 0.03),
             (Geom(f"{p}_lower_arm_geom", "capsule", (0.03,), fromto=(0, 0, -0.02, 0, 0, -LOWER_ARM), contact=False),)),
    ]


def build_adult135() -> Robot:
    trunk_mass = 5.067 + (TOTAL_MASS - XACRO_MASS)
    trunk_com = (0.0, 0.0, 0.15)
    trunk = Link("trunk", None, (0.0, 0.0, 0.0), None, trunk_mass, trunk_com,
                 box_inertia(trunk_mass, TRUNK_SIZE),
                 (Geom("trunk_geom", "box", tuple(v / 2 for v in TRUNK_SIZE),
                       pos=(0.0, 0.0, TRUNK_SIZE[2] / 2), contact=True),))
    neck = Link("neck", "trunk", (0.0, 0.0, NECK_Z), Joint("neck_yaw", (0, 0, 1), -1.5, 1.5),
                0.196, (0.0, 0.0, 0.03), rod_inertia(0.196, 0.06, 0.03),
                (Geom("neck_geom", "capsule", (0.03,), fromto=(0, 0, 0, 0, 0, NECK_LENGTH), contact=False),))
    head = Link("head", "neck", (0.0, 0.0, NECK_LENGTH), Joint("head_pitch", (0, 1, 0), -0.8, 1.2),
                0.523, (0.0, 0.0, HEAD_SIZE[2] / 2), box_inertia(0.523, HEAD_SIZE),
                (Geom("head_geom", "box", tuple(v / 2 for v in HEAD_SIZE),
                      pos=(0.0, 0.0, HEAD_SIZE[2] / 2), contact=False),))
    links = [trunk, *_leg("left"), *_leg("right"), *_arm("left"), *_arm("right"), neck, head]
    return Robot("adult135", tuple(links))


ADULT135 = build_adult135()
JOINT_NAMES = ADULT135.joint_names
N_JOINTS = len(JOINT_NAMES)
LEG_JOINTS = ("hip_yaw", "hip_roll", "hip_pitch", "knee_pitch", "ankle_pitch", "ankle_roll")


def joint_index(name: str) -> int:
    return JOINT_NAMES.index(name)


def leg_joint_indices(side: str) -> np.ndarray:
    p = side[0]
    return np.array([joint_index(f"{p}_{j}") for j in LEG_JOINTS])


# --- Leg actuation as built: parallel-kinematics legs (docs/model.md, "Leg actuation") ---
# NimbRo-OP2X legs (AIS-Bonn/humanoid_op_ros): robotPKinterface.cpp,
# RobotPKInterface::addPKJointDependencies: commands thigh_pitch = hip_pitch,
# shank_pitch = hip_pitch + knee_pitch, ankle_roll = ankle_roll; feedback
# knee = shank - thigh, ankle_pitch = -shank (the parallelograms keep the foot parallel to
# the hip-roll link). Servos per actuator: config_xs1.yaml's servo types per joint,
# hip yaw MX-106G (1 servo, geared), hip roll and ankle roll MX-106DG (2, geared), thigh and
# shank MX-106Q (4): 1 + 2 + 4 + 4 + 2 = 13 per leg, the bill of materials' count, with 6
# pairs per leg = the BOM's 12 master-slave sync cables.
PK_SERVOS = {"hip_yaw": 1, "hip_roll": 2, "thigh_pitch": 4, "shank_pitch": 4, "ankle_roll": 2}
PK_GEARS = {"hip_yaw": 1.0, "hip_roll": 1.0, "thigh_pitch": 1.0, "shank_pitch": 1.0, "ankle_roll": 1.0}
# config_xs1.yaml's G and DG types count 8192 ticks per revolution (2:1) where Q counts 4096:
PK_GEARS_OP2 = {"hip_yaw": 2.0, "hip_roll": 2.0, "thigh_pitch": 1.0, "shank_pitch": 1.0, "ankle_roll": 2.0}
# The foot-pitch parallelogram: rigid, modelled as a stiff spring-damper in actuator space.
# 3000 N m/rad: 0.6 deg under the 30 N m of the robot's weight at the toe; the damping gives
# a damping ratio ~0.7 on the free foot (0.0067 kg m^2 about the ankle) at a 1 ms step.
LINKAGE_KP, LINKAGE_KD = 3000.0, 6.0
PK_ACTUATORS = ("hip_yaw", "hip_roll", "thigh_pitch", "shank_pitch", "foot_pitch", "ankle_roll")  # per leg, in LEG_JOINTS order


def _pk_leg_actuators(p: str, servos: dict, gears: dict, linkage_kp: float, linkage_kd: float) -> list[Actuator]:
    j = {k: f"{p}_{k}" for k in LEG_JOINTS}
    return [
        Actuator(f"{p}_hip_yaw", ((j["hip_yaw"], 1.0),), servos["hip_yaw"], gears["hip_yaw"]),
        Actuator(f"{p}_hip_roll", ((j["hip_roll"], 1.0),), servos["hip_roll"], gears["hip_roll"]),
        Actuator(f"{p}_thigh_pitch", ((j["hip_pitch"], 1.0),), servos["thigh_pitch"], gears["thigh_pitch"]),
        Actuator(f"{p}_shank_pitch", ((j["hip_pitch"], 1.0), (j["knee_pitch"], 1.0)),
                 servos["shank_pitch"], gears["shank_pitch"]),
        Actuator(f"{p}_foot_pitch", ((j["hip_pitch"], 1.0), (j["knee_pitch"], 1.0), (j["ankle_pitch"], 1.0)),
                 servos=0, linkage=True, hold=0.0, kp=linkage_kp, kd=linkage_kd),
        Actuator(f"{p}_ankle_roll", ((j["ankle_roll"], 1.0),), servos["ankle_roll"], gears["ankle_roll"]),
    ]


def build_adult135_pk(servos: dict | None = None, gears: dict | None = None, name: str = "adult135_pk",
                      linkage_kp: float = LINKAGE_KP, linkage_kd: float = LINKAGE_KD) -> Robot:
    """adult135's links with the NimbRo-OP2X leg actuation: per leg hip yaw, hip roll,
    thigh (= hip pitch), shank (= hip pitch + knee) and ankle roll motors, and the
    foot-pitch parallelogram (hip pitch + knee + ankle pitch = 0) as a stiff linkage.
    `servos` / `gears`: per-actuator servo counts and reductions, keys of PK_SERVOS
    (missing keys take PK_SERVOS / PK_GEARS), for a sensitivity.

    The engines' models get each motor's rotors (armature, friction loss, damping) on
    the joint whose child link turns with it: thigh rotors on hip pitch (the thigh), shank
    rotors on the knee (the shank's pitch rate relative to the hip-roll link is
    hip pitch + knee rate: exactly the shank actuator's), none on ankle pitch."""
    servos = {**PK_SERVOS, **(servos or {})}
    gears = {**PK_GEARS, **(gears or {})}
    for d, what in ((servos, "servos"), (gears, "gears")):
        unknown = set(d) - set(PK_SERVOS)
        if unknown:
            raise ValueError(f"{what}: unknown actuator(s) {sorted(unknown)}; known: {sorted(PK_SERVOS)}")
    if any(int(n) != n or n < 0 for n in servos.values()) or any(g <= 0 for g in gears.values()):
        raise ValueError(f"servo counts must be integers >= 0 and gears > 0: {servos}, {gears}")
    rotor = {"hip_yaw": "hip_yaw", "hip_roll": "hip_roll", "hip_pitch": "thigh_pitch",
             "knee_pitch": "shank_pitch", "ankle_roll": "ankle_roll"}  # joint -> actuator whose rotors it carries
    links = []
    for link in ADULT135.links:
        jt = link.joint
        if jt is not None and jt.name[:2] in ("l_", "r_") and jt.name[2:] in LEG_JOINTS:
            a = rotor.get(jt.name[2:])
            jt = replace(jt, servos=servos[a] if a else 0, gear=gears[a] if a else 1.0)
            link = replace(link, joint=jt)
        links.append(link)
    acts = []
    for p in "lr":
        acts += _pk_leg_actuators(p, servos, gears, linkage_kp, linkage_kd)
    acts += [Actuator(j.name, ((j.name, 1.0),), j.servos) for j in ADULT135.joints if j.name[:2] not in ("l_", "r_")
             or j.name[2:] not in LEG_JOINTS]
    by_joint = {a.row[-1][0]: a for a in acts}  # order the actuators like JOINT_NAMES (A lower triangular)
    return Robot(name, tuple(links), tuple(by_joint[n] for n in JOINT_NAMES))


ADULT135_PK = build_adult135_pk()
ADULT135_PK_GEARED = build_adult135_pk(gears=PK_GEARS_OP2, name="adult135_pk_geared")
ROBOTS: dict[str, Robot] = {r.name: r for r in (ADULT135, ADULT135_PK, ADULT135_PK_GEARED)}
ROBOT_NAMES = tuple(ROBOTS)


def robot_by_name(name: str) -> Robot:
    """A registered robot variant (ROBOT_NAMES): adult135 (serial legs, 10 servos per
    leg), adult135_pk (the NimbRo-OP2X parallel legs, 13 per leg), adult135_pk_geared
    (the same with 2:1 on hip yaw, hip roll and ankle roll)."""
    try:
        return ROBOTS[name]
    except KeyError:
        raise KeyError(f"unknown robot {name!r}; known robots: {', '.join(ROBOT_NAMES)}") from None


def actuator_names(robot: Robot) -> tuple[str, ...]:
    return tuple(a.name for a in robot.actuators) if robot.actuators else robot.joint_names


def actuator_map(robot: Robot) -> np.ndarray:
    """A (n_actuators, N_JOINTS) over JOINT_NAMES: actuator angles theta = A q, actuator
    velocities A qd, joint torques A^T tau by virtual work. The identity for a serial robot."""
    if robot.joint_names != JOINT_NAMES:
        raise ValueError(f"robot {robot.name!r}: joints differ from the canonical JOINT_NAMES")
    if not robot.actuators:
        return np.eye(N_JOINTS)
    A = np.zeros((len(robot.actuators), N_JOINTS))
    for i, a in enumerate(robot.actuators):
        for jn, c in a.row:
            A[i, JOINT_NAMES.index(jn)] += c
    return A


def leg_servo_count(robot: Robot, side: str = "left") -> int:
    """Servos in one leg (motors only; a linkage has none)."""
    p = side[0]
    if not robot.actuators:
        return sum(robot.joint(f"{p}_{j}").servos for j in LEG_JOINTS)
    legs = {f"{p}_{j}" for j in LEG_JOINTS}
    return sum(a.servos for a in robot.actuators if not a.linkage and any(jn in legs for jn, _ in a.row))


def robot_height(robot: Robot = ADULT135) -> float:
    """Standing height, sole to top of head, straight legs."""
    head_top = NECK_Z + NECK_LENGTH + HEAD_SIZE[2]
    return HIP_DROP + LEG_LENGTH + head_top


# --- Ball and field -----------------------------------------------------------
@dataclass(frozen=True)
class Ball:
    """FIFA size 5: r 0.11 m, 0.43 kg, thin shell (I = 2/3 m r^2)."""

    radius: float = 0.11
    mass: float = 0.43
    restitution: float = 0.6  # normal, ball-turf and ball-robot; each engine is checked against it by a drop test
    pressure: float = 0.8e5  # Pa, gauge (FIFA: 0.6-1.1 atm); sets every engine's ball contact stiffness (`stiffness`)

    @property
    def inertia(self) -> float:
        return 2.0 / 3.0 * self.mass * self.radius**2

    @property
    def stiffness(self) -> float:
        """N/m: a pressurised shell pressed d into a flat surface flattens a cap of area
        2 pi r d, so F = 2 pi r p d (core/calibration.py: MuJoCo's contact stiffness)."""
        return 2.0 * math.pi * self.radius * self.pressure

    @property
    def contact_time(self) -> float:
        """s: the ball's physical contact on a rigid surface, the linear spring-damper of
        `stiffness` whose rebound is `restitution` (its half period: 8.9 ms). MuJoCo's
        contact is built from the same stiffness and restitution (core/calibration.py)."""
        zeta = _damping_ratio(self.restitution)
        return math.pi / (math.sqrt(self.stiffness / self.mass) * math.sqrt(1.0 - zeta * zeta))


@dataclass(frozen=True)
class SteppedContact:
    """A spring-damper ball contact for an engine that steps it implicitly (PyBullet's
    contactStiffness / contactDamping; DART's ball contact, backends/dart_backend.py)."""

    stiffness: float  # k, N/m
    damping: float  # c, N s/m
    restitution: float  # rebound of the stepped contact on a rigid floor (= Ball.restitution)
    contact_time: float  # s, its duration on a rigid floor (pi / arg z steps)
    physical_time: float  # s, Ball.contact_time, the contact it stands for

    def normal_force(self, depth: float, approach: float, inv_mass: float, dt: float) -> float:
        """The normal force of one step, as Bullet's contact row with (k, c) gives it:
        F = k x' + c v' >= 0, with x' = depth + dt v' the penetration the step ends with
        and v' = approach - dt inv_mass F the approach speed after it (`approach`: the
        speed the step would end with without the contact; `inv_mass`: the pair's
        inverse mass along the normal). A contact found before the touch (depth < 0)
        is the same spring with the damper on v' + depth / dt, Bullet's speculative row."""
        k, c = self.stiffness, self.damping
        f = (k * depth + (dt * k + c) * approach + c * min(depth, 0.0) / dt) / (1.0 + dt * inv_mass * (dt * k + c))
        return max(f, 0.0)


def _damping_ratio(e: float) -> float:
    ln_e = math.log(e)
    return -ln_e / math.sqrt(math.pi**2 + ln_e**2)


def _stepped_pole(k: float, c: float, mass: float, dt: float) -> complex:
    """Per-step multiplier z of the implicitly stepped contact: Bullet's contact row
    (erp = dt k / (dt k + c), cfm = 1 / (dt k + c)) solves for F = k x' + c v', the
    penetration x' = x + dt v' and approach speed v' at the end of the step (backward
    Euler), so each step multiplies the state by z = 1 / (1 - dt s), s a root of
    m s^2 + c s + k = 0."""
    s = (-c + complex(c * c - 4.0 * mass * k) ** 0.5) / (2.0 * mass)
    if s.imag < 0.0:
        s = s.conjugate()
    return 1.0 / (1.0 - dt * s)


@lru_cache(maxsize=32)
def stepped_ball_contact(ball: Ball, dt: float) -> SteppedContact:
    """(k, c) of the implicitly stepped ball contact: the one that rebounds with
    ball.restitution and lasts ball.contact_time, MuJoCo's physical contact, at step dt.

    After the contact's half turn (pi / arg z steps) the state is -|z|^(pi / arg z)
    times what it was, so the stepped rebound is e_d = |z|^(pi / arg z) and the
    contact lasts dt pi / arg z. The z that gives e and T is |z| = e^(dt / T), arg z
    = pi dt / T; s = (1 - 1 / z) / dt then gives k = m |s|^2, c = -2 m Re s. Backward
    Euler damps by itself (|z| = 1 / sqrt(1 + (omega dt)^2) for c = 0), and at 1 ms
    that is more than e = 0.6 allows at T = 8.9 ms: c would be -5.5 N s/m (k 58.0
    kN/m), which no passive damper (and no PyBullet contactDamping) can be. So the damper is left out
    (c = 0) and k is the stiffness whose stepped rebound is e by itself: 47.1 kN/m
    (0.85 of the pressure's 55.3), a 9.8 ms contact. Steps up to 0.9 ms get e and T
    exactly (0.5 ms: k 56.8 kN/m, c 22.6 N s/m); dt -> 0 gives (ball.stiffness,
    2 zeta sqrt(k m)), the physical contact."""
    m, e, T = ball.mass, ball.restitution, ball.contact_time
    if not 0.0 < e < 1.0:
        raise ValueError(f"ball restitution must be in (0, 1), got {e}")
    z = e ** (dt / T) * complex(math.cos(math.pi * dt / T), math.sin(math.pi * dt / T))
    s = (1.0 - 1.0 / z) / dt
    k, c = m * abs(s) ** 2, -2.0 * m * s.real
    if c < 0.0:
        def rebound(kk: float) -> float:
            zz = _stepped_pole(kk, 0.0, m, dt)
            return abs(zz) ** (math.pi / math.atan2(zz.imag, zz.real))
        # c = 0 at this k rebounds less than c < 0 did; a softer spring turns in more steps of
        # less damping each, so the rebound rises as k falls.
        lo, hi, c = 0.0, k, 0.0
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if rebound(mid) > e else (lo, mid)
        k = 0.5 * (lo + hi)
    zk = _stepped_pole(k, c, m, dt)
    arg = math.atan2(zk.imag, zk.real)
    return SteppedContact(stiffness=k, damping=c, restitution=abs(zk) ** (math.pi / arg),
                          contact_time=dt * math.pi / arg, physical_time=T)


@dataclass(frozen=True)
class Turf:
    """Artificial turf. Rolling resistance is the project's own model
    (core/turf.py) applied as a force/torque by every backend; engine-native
    rolling friction is off everywhere."""

    rolling_deceleration: float = 0.30  # m/s^2 (B-Human's measured value)
    friction: float = 0.8  # Coulomb, ball-turf and foot-turf


@dataclass(frozen=True)
class Striker:
    """A rigid, axis-aligned box on a free joint for the strike test
    (tests/test_strike.py): it touches the ball only (not the floor, not the
    robot), with the ball contact the feet have. Backends park it far away
    unless a ResetState places it."""

    mass: float = 4.0  # kg
    half_extents: tuple[float, float, float] = (0.05, 0.10, 0.10)  # m; the -x/+x faces strike along x
    push: float = 0.0  # N along +x world on its centre of mass, every physics step (a driven strike); 0: free

    @property
    def inertia(self) -> tuple[float, float, float]:
        return box_inertia(self.mass, tuple(2.0 * h for h in self.half_extents))


STRIKER_PARK = (0.0, -20.0, 5.0)  # world position of an unplaced striker


@dataclass(frozen=True)
class Scene:
    robot: Robot = ADULT135
    ball: Ball = Ball()
    turf: Turf = Turf()
    timestep: float = 0.001  # physics step, s (every engine): 9 steps per ball contact (core/calibration.py)
    foot_friction: float = 1.0
    striker: Striker | None = None  # strike-test body; None: not built

    def with_ball(self, **kw) -> "Scene":
        return replace(self, ball=replace(self.ball, **kw))

    def with_turf(self, **kw) -> "Scene":
        return replace(self, turf=replace(self.turf, **kw))


__all__ = [
    "ADULT135", "ADULT135_PK", "ADULT135_PK_GEARED", "Actuator", "Ball", "Geom", "Joint", "JOINT_NAMES",
    "LEG_JOINTS", "Link", "N_JOINTS", "ROBOT_NAMES", "Robot", "Scene", "SteppedContact", "Striker", "STRIKER_PARK",
    "Turf",
    "actuator_map", "actuator_names", "build_adult135_pk", "joint_index", "leg_joint_indices", "leg_servo_count",
    "robot_by_name", "stepped_ball_contact",
]
