"""URDF (PyBullet) and engine-neutral geometry frames from the single robot description.

`robot_urdf(robot)` emits the robot alone: the trunk is the root link (the
engine adds the floating base), every other link hangs on a revolute joint
whose origin is the link's `pos` in its parent frame (all frames are parallel
to the trunk in the zero pose, so every rpy is 0). Each link's <inertial> sits
at the link's centre of mass with the diagonal inertia of the description.

Only geoms with `contact=True` (foot boxes, shanks, trunk) get a <collision>;
every geom gets a <visual>. Capsules are written as URDF <capsule> (PyBullet
reads it; DART's URDF loader rejects it, which is why the DART backend builds
its Skeleton in code from the same description through `geom_frame`).

Joint <dynamics> carries the description's viscous damping and friction loss;
<limit> carries the position range, and effort = stall torque x servo count,
velocity = no-load speed (informational: the servo model of core/servo.py
applies the torque-speed envelope in every engine).

Armature. URDF has no armature (reflected rotor inertia) field, and neither
PyBullet nor DART has a joint armature. The closest either engine can take is
`inertia_with_armature(link)`: each joint's armature is added to its child
link's rotational inertia about the joint axis (the diagonal component of the
centre-of-mass inertia along the axis; mass and centre of mass unchanged, so the
link's inertia about the joint axis grows by exactly the armature). Both the
PyBullet and the DART backend give their bodies these inertias. It differs from
MuJoCo's dof_armature, which adds the armature to that joint's own diagonal
entry of the joint-space mass matrix (a rotor spinning with the joint's relative
rate): here it is a body inertia, spinning with the child link's absolute rate,
so it also loads the parent joints whose axes are parallel to it and the
floating base, and it enters the gyroscopic terms.

Such an inertia is not that of any rigid body: it breaks the triangle
inequality (e.g. a hip-yaw link gets I_zz = 0.0151 > I_xx + I_yy = 0.0003), and
URDF importers that check it (PyBullet's BulletURDFImporter, with or without
URDF_USE_INERTIA_FROM_FILE) set the whole inertia to zero. `robot_urdf`
therefore writes the description's own inertia by default; the PyBullet backend
sets the armature inertias after loading (changeDynamics localInertiaDiagonal,
which is not checked). `robot_urdf(robot, armature=True)` writes them into the
URDF for consumers that accept them.
"""
from __future__ import annotations

from dataclasses import dataclass
from xml.sax.saxutils import quoteattr

import numpy as np

from .robot import NO_LOAD_SPEED, STALL_TORQUE, Geom, Link, Robot


def _f(values) -> str:
    return " ".join(f"{float(v) + 0.0:.9g}" for v in values)  # + 0.0: no "-0"


@dataclass(frozen=True)
class GeomFrame:
    """A primitive in its link frame, in the form every engine takes.

    kind "box": dims = full edge lengths (x, y, z); "sphere": dims = (radius,);
    "capsule": dims = (radius, length of the cylinder part), axis along the
    local z of `rot`. `pos` is the primitive's centre, `rot` its rotation (3x3)."""

    name: str
    kind: str
    dims: tuple[float, ...]
    pos: np.ndarray
    rot: np.ndarray
    contact: bool


def _rot_z_to(d: np.ndarray) -> np.ndarray:
    """A rotation taking +z onto the unit vector d (shortest arc)."""
    z = np.array([0.0, 0.0, 1.0])
    d = d / np.linalg.norm(d)
    c = float(z @ d)
    if c > 1.0 - 1e-12:
        return np.eye(3)
    if c < -1.0 + 1e-12:
        return np.diag([1.0, -1.0, -1.0])  # half turn about x
    v = np.cross(z, d)
    s = np.linalg.norm(v)
    k = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]]) / s
    a = np.arctan2(s, c)
    return np.eye(3) + np.sin(a) * k + (1.0 - np.cos(a)) * (k @ k)


def geom_frame(g: Geom) -> GeomFrame:
    if g.kind == "box":
        return GeomFrame(g.name, "box", tuple(2.0 * v for v in g.size), np.asarray(g.pos, float), np.eye(3), g.contact)
    if g.kind == "sphere":
        return GeomFrame(g.name, "sphere", (float(g.size[0]),), np.asarray(g.pos, float), np.eye(3), g.contact)
    if g.kind == "capsule":
        a = np.asarray(g.fromto[:3], float)
        b = np.asarray(g.fromto[3:], float)
        length = float(np.linalg.norm(b - a))
        return GeomFrame(g.name, "capsule", (float(g.size[0]), length), 0.5 * (a + b), _rot_z_to(b - a), g.contact)
    raise ValueError(f"unknown geom kind {g.kind!r} for {g.name}")


def mat_to_rpy(r: np.ndarray) -> tuple[float, float, float]:
    """URDF rpy (fixed-axis x, y, z: R = Rz(yaw) Ry(pitch) Rx(roll))."""
    pitch = float(np.arcsin(-np.clip(r[2, 0], -1.0, 1.0)))
    if abs(r[2, 0]) < 1.0 - 1e-9:
        roll = float(np.arctan2(r[2, 1], r[2, 2]))
        yaw = float(np.arctan2(r[1, 0], r[0, 0]))
    else:  # gimbal lock: put everything in yaw
        roll = 0.0
        yaw = float(np.arctan2(-r[0, 1], r[1, 1]))
    return roll, pitch, yaw


def _geometry_xml(gf: GeomFrame) -> str:
    if gf.kind == "box":
        return f"<box size={quoteattr(_f(gf.dims))}/>"
    if gf.kind == "sphere":
        return f"<sphere radius={quoteattr(_f(gf.dims[:1]))}/>"
    return f"<capsule radius={quoteattr(_f(gf.dims[:1]))} length={quoteattr(_f(gf.dims[1:2]))}/>"


def inertia_with_armature(link: Link) -> tuple[float, float, float]:
    """The link's centre-of-mass inertia diagonal (link frame) plus its joint's
    armature about the joint axis: I + armature * a a^T for the unit axis a.
    Every joint axis of the description is a link-frame axis, so the result stays
    diagonal; any other axis is rejected. The root link (no joint) is unchanged."""
    inertia = np.asarray(link.inertia, float)
    if link.joint is None:
        return tuple(float(v) for v in inertia)
    a = np.asarray(link.joint.axis, float)
    a = a / np.linalg.norm(a)
    if np.count_nonzero(np.abs(a) > 1e-12) != 1:
        raise ValueError(f"joint {link.joint.name!r}: axis {link.joint.axis} is not a link-frame axis; "
                         "its armature would give the link an off-diagonal inertia")
    return tuple(float(v) for v in inertia + link.joint.armature * a * a)


def _link_xml(link: Link, indent: str, armature: bool = False) -> str:
    i = indent + "  "
    ixx, iyy, izz = inertia_with_armature(link) if armature else link.inertia
    lines = [f"{indent}<link name={quoteattr(link.name)}>",
             f"{i}<inertial>",
             f"{i}  <origin xyz={quoteattr(_f(link.com))} rpy=\"0 0 0\"/>",
             f"{i}  <mass value={quoteattr(f'{link.mass:.9g}')}/>",
             f"{i}  <inertia ixx=\"{ixx:.9g}\" ixy=\"0\" ixz=\"0\" iyy=\"{iyy:.9g}\" iyz=\"0\" izz=\"{izz:.9g}\"/>",
             f"{i}</inertial>"]
    for g in link.geoms:
        gf = geom_frame(g)
        origin = f"<origin xyz={quoteattr(_f(gf.pos))} rpy={quoteattr(_f(mat_to_rpy(gf.rot)))}/>"
        lines.append(f"{i}<visual name={quoteattr(g.name)}>{origin}<geometry>{_geometry_xml(gf)}</geometry></visual>")
        if g.contact:
            lines.append(f"{i}<collision name={quoteattr(g.name)}>{origin}<geometry>{_geometry_xml(gf)}</geometry></collision>")
    lines.append(f"{indent}</link>")
    return "\n".join(lines)


def _joint_xml(link: Link, indent: str) -> str:
    j = link.joint
    i = indent + "  "
    return "\n".join([
        f"{indent}<joint name={quoteattr(j.name)} type=\"revolute\">",
        f"{i}<parent link={quoteattr(link.parent)}/>",
        f"{i}<child link={quoteattr(link.name)}/>",
        f"{i}<origin xyz={quoteattr(_f(link.pos))} rpy=\"0 0 0\"/>",
        f"{i}<axis xyz={quoteattr(_f(j.axis))}/>",
        f"{i}<limit lower=\"{j.lower:.9g}\" upper=\"{j.upper:.9g}\" "
        f"effort=\"{STALL_TORQUE * j.servos:.9g}\" velocity=\"{NO_LOAD_SPEED:.9g}\"/>",
        f"{i}<dynamics damping=\"{j.damping:.9g}\" friction=\"{j.frictionloss:.9g}\"/>",
        f"{indent}</joint>"])


def robot_urdf(robot: Robot, armature: bool = False) -> str:
    """URDF text of `robot`; the first link (the trunk) is the root. Each link's
    <inertia> is the description's, or with `armature` `inertia_with_armature(link)`
    (URDF has no armature field; PyBullet's importer zeroes these inertias: see
    the module doc)."""
    root = robot.links[0]
    if root.parent is not None or root.joint is not None:
        raise ValueError("the first link of the description must be the root (no parent, no joint)")
    parts = [f"<?xml version=\"1.0\"?>", f"<robot name={quoteattr(robot.name)}>"]
    for link in robot.links:
        parts.append(_link_xml(link, "  ", armature))
    for link in robot.links[1:]:
        if link.joint is None or link.parent is None:
            raise ValueError(f"link {link.name!r}: every non-root link needs a parent and a joint")
        parts.append(_joint_xml(link, "  "))
    parts.append("</robot>")
    return "\n".join(parts) + "\n"


__all__ = ["GeomFrame", "geom_frame", "inertia_with_armature", "mat_to_rpy", "robot_urdf"]
