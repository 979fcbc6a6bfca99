"""MJCF (MuJoCo / MJX) from the single robot, ball and field description."""
from __future__ import annotations

from xml.sax.saxutils import quoteattr

from .robot import STRIKER_PARK, Geom, Link, Robot, Scene

# Contact bits: robot geoms touch the floor; the ball touches only through the
# explicit <pair>s below, so it meets exactly the floor, feet and shanks.
FLOOR_BITS = dict(contype=1, conaffinity=2)
ROBOT_BITS = dict(contype=2, conaffinity=1)
BALL_CONTACT_GEOMS = ("l_foot_geom", "r_foot_geom", "l_shank_geom", "r_shank_geom")
# The robot's contact with the floor (floor and robot geoms alike, so MuJoCo's mix is this):
# as firm as MuJoCo's soft contact runs stably at the 1 ms step, a 5 ms time constant, critically
# damped, with an impedance of 0.95-0.99 over 1 mm. PyBullet and DART hold the feet rigidly; MuJoCo's
# default (solref 0.02, a 20 ms spring) let the stance foot sink 1.4-2.3 mm and stay flat on 3-4
# corners where the rigid floors let it rock onto one and spin, which moved the kicking foot's
# speed at contact by up to 5 % and the paper's kick / waveform ratio from 1.04 to 0.90
# (reports/cross_engine/foot_speed.md). 2 ms is at the stability limit (a rocking foot lifts and
# sinks back 1.4 mm). The ball's contacts are its own (the <pair>s below).
ROBOT_FLOOR_CONTACT = dict(solref="0.005 1", solimp="0.95 0.99 0.001")
# What the FIDELITY of MuJoCo and MJX says about it (PyBullet and DART name their rigid floor)
ROBOT_FLOOR_FIDELITY = ("firm soft contact (core.mjcf.ROBOT_FLOOR_CONTACT: solref 0.005, solimp 0.95-0.99 over 1 mm; "
                        "PyBullet and DART: rigid); MuJoCo's default 20 ms contact let the stance foot sink "
                        "1.4-2.3 mm and moved the kicking foot's speed by up to 5 % (reports/cross_engine/foot_speed.md)")


def _f(values) -> str:
    return " ".join(f"{v:.9g}" for v in values)


def _attrs(**kw) -> str:
    return " ".join(f"{k}={quoteattr(str(v))}" for k, v in kw.items())


def _geom_xml(g: Geom, friction: float) -> str:
    bits = dict(ROBOT_BITS, **ROBOT_FLOOR_CONTACT) if g.contact else dict(contype=0, conaffinity=0)
    rgba = "0.95 0.55 0.15 1" if "foot" in g.name else ("0.25 0.35 0.6 1" if g.contact else "0.7 0.7 0.75 1")
    common = dict(name=g.name, friction=f"{friction} 0 0", group=1 if g.contact else 2, rgba=rgba, **bits)
    if g.kind == "box":
        return f"<geom {_attrs(type='box', size=_f(g.size), pos=_f(g.pos), **common)}/>"
    if g.kind == "capsule":
        return f"<geom {_attrs(type='capsule', size=_f(g.size), fromto=_f(g.fromto), **common)}/>"
    if g.kind == "sphere":
        return f"<geom {_attrs(type='sphere', size=_f(g.size), pos=_f(g.pos), **common)}/>"
    raise ValueError(f"unknown geom kind {g.kind!r} for {g.name}")


def _body_xml(robot: Robot, link: Link, friction: float, indent: str, fixed_base: bool = False,
              base_height: float = 0.0) -> str:
    pos = (0.0, 0.0, base_height) if link.parent is None and fixed_base else link.pos
    lines = [f"{indent}<body {_attrs(name=link.name, pos=_f(pos))}>"]
    inner = indent + "  "
    if link.joint is None:
        if not fixed_base:
            lines.append(f"{inner}<freejoint name='root'/>")
        lines.append(f"{inner}<site name='imu' pos='0 0 0.15'/>")
    else:
        j = link.joint
        lines.append(f"{inner}<joint " + _attrs(
            name=j.name, type="hinge", axis=_f(j.axis), range=_f((j.lower, j.upper)),
            limited="true", armature="0", damping=f"{j.damping:.9g}",
            frictionloss=f"{j.frictionloss:.9g}") + "/>")
    lines.append(f"{inner}<inertial {_attrs(pos=_f(link.com), mass=f'{link.mass:.9g}', diaginertia=_f(link.inertia))}/>")
    for g in link.geoms:
        lines.append(inner + _geom_xml(g, friction))
    for child in robot.children(link.name):
        lines.append(_body_xml(robot, child, friction, inner))
    lines.append(f"{indent}</body>")
    return "\n".join(lines)


def ball_contact(scene: Scene):
    """The ball's soft contact (solref, solimp), from its pressure and a drop test (core/calibration.py)."""
    from .calibration import scene_ball_contact
    return scene_ball_contact(scene)


# Friction: an elliptic cone with impratio 10 makes MuJoCo's soft friction act
# like Coulomb friction (a ball launched sliding decelerates at 0.97-1.0 mu g;
# the pyramidal cone gave 0.5-0.8 mu g). MJX supports both.
CONE = "elliptic"
IMPRATIO = 10
IMPACT_FRICTION_TIMECONST = 0.002  # s: two physics steps, the smallest time constant MuJoCo resolves


def scene_mjcf(scene: Scene, solver: str = "Newton", iterations: int = 50, integrator: str = "implicitfast",
               fixed_base: bool = False, base_height: float = 1.2) -> str:
    """The whole scene. `fixed_base` welds the trunk in the air at `base_height`
    (for joint-level tests). Armature is written as 0: `compile_scene` puts it
    into the link inertias, as every engine holds it (docs/model.md)."""
    robot = scene.robot
    ball = scene.ball
    root = robot.links[0]
    bc = ball_contact(scene)
    bi = ball.inertia
    # Ball against the robot (and the striker): the tangential constraint settles in
    # IMPACT_FRICTION_TIMECONST, well inside the ~9 ms contact, so an impact stops the slip
    # the way rigid-body friction does (tests/test_strike.py, edge and grazing strikes); with
    # the ball's own solref it removed only 60-66 %. The floor pair keeps the ball's solref:
    # a stiffer one there makes a sliding ball hop.
    def pair(g):
        stiff = {} if g == "floor" else dict(solreffriction=_f((IMPACT_FRICTION_TIMECONST, 1.0)))
        mu = f"{scene.turf.friction} {scene.turf.friction} 0 0 0"
        attrs = _attrs(geom1="ball", geom2=g, condim=3, friction=mu, solref=_f(bc.solref), solimp=_f(bc.solimp), **stiff)
        return f"    <pair {attrs}/>"
    pairs = "\n".join(pair(g) for g in ("floor", *BALL_CONTACT_GEOMS, *(("striker",) if scene.striker is not None else ())))
    striker_body = ""
    if scene.striker is not None:  # strike test: a free box that touches the ball only, through its <pair>
        st = scene.striker
        striker_body = f"""
    <body name="striker" pos={quoteattr(_f(STRIKER_PARK))}>
      <freejoint name="striker_root"/>
      <inertial pos="0 0 0" {_attrs(mass=f'{st.mass:.9g}', diaginertia=_f(st.inertia))}/>
      <geom name="striker" type="box" size={quoteattr(_f(st.half_extents))} contype="0" conaffinity="0" rgba="0.8 0.2 0.2 1"/>
    </body>"""
    return f"""<mujoco model={quoteattr(robot.name + '_kick_scene')}>
  <compiler angle="radian" autolimits="true"/>
  <option timestep={quoteattr(f'{scene.timestep:.9g}')} gravity="0 0 -9.81" integrator={quoteattr(integrator)}
          solver={quoteattr(solver)} iterations={quoteattr(str(iterations))} cone="{CONE}" impratio="{IMPRATIO}"/>
  <visual><global offwidth="1280" offheight="720"/><quality shadowsize="4096"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5"/></visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.24 0.52 0.24" rgb2="0.20 0.45 0.20" width="512" height="512"/>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.6 0.75 0.9" rgb2="0.95 0.95 1" width="256" height="256"/>
    <material name="turf" texture="grid" texrepeat="20 20" texuniform="true"/>
  </asset>
  <worldbody>
    <light pos="2 -2 6" dir="-0.3 0.3 -1" directional="true" castshadow="false"/>
    <geom {_attrs(name='floor', type='plane', size='60 60 0.1', material='turf', friction=f'{scene.foot_friction} 0 0', **FLOOR_BITS, **ROBOT_FLOOR_CONTACT)}/>
{_body_xml(robot, root, scene.foot_friction, '    ', fixed_base, base_height)}
    <body name="ball" pos="1 0 {ball.radius:.9g}">
      <freejoint name="ball_root"/>
      <inertial pos="0 0 0" {_attrs(mass=f'{ball.mass:.9g}', diaginertia=_f((bi, bi, bi)))}/>
      <geom name="ball" type="sphere" size={quoteattr(f'{ball.radius:.9g}')} contype="0" conaffinity="0" rgba="0.95 0.95 0.95 1"/>
    </body>{striker_body}
  </worldbody>
  <contact>
{pairs}
  </contact>
</mujoco>
"""


def compile_scene(scene: Scene, **mjcf_options):
    """(MjModel, xml) of the scene with the servo armature held as link inertia.

    PyBullet and DART have no joint armature; the one form all three engines
    hold exactly is each joint's armature added to its child link's inertia
    about the joint axis (core.urdf.inertia_with_armature). MuJoCo's compiler
    rejects such an inertia (it breaks the triangle inequality), so it is set
    on the compiled model, as the PyBullet backend sets it after loading."""
    import mujoco

    from .urdf import inertia_with_armature
    xml = scene_mjcf(scene, **mjcf_options)
    model = mujoco.MjModel.from_xml_string(xml)
    for link in scene.robot.links:
        if link.joint is None:
            continue
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, link.name)
        if not (model.body_iquat[body] == (1.0, 0.0, 0.0, 0.0)).all():
            raise ValueError(f"{link.name}: inertia axes are not the link frame; cannot add armature")
        model.body_inertia[body] = inertia_with_armature(link)
    model.dof_armature[:] = 0.0
    return model, xml
