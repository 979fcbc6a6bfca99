"""MJCF (MuJoCo / MJX) from the single robot, ball and field description."""
from __future__ import annotations

from xml.sax.saxutils import quoteattr

from .robot import Geom, Link, Robot, Scene

# Contact bits: robot geoms touch the floor; the ball touches only through the
# explicit <pair>s below, so it meets exactly the floor, feet and shanks.
FLOOR_BITS = dict(contype=1, conaffinity=2)
ROBOT_BITS = dict(contype=2, conaffinity=1)
BALL_CONTACT_GEOMS = ("l_foot_geom", "r_foot_geom", "l_shank_geom", "r_shank_geom")


def _f(values) -> str:
    return " ".join(f"{v:.9g}" for v in values)


def _attrs(**kw) -> str:
    return " ".join(f"{k}={quoteattr(str(v))}" for k, v in kw.items())


def _geom_xml(g: Geom, friction: float) -> str:
    bits = ROBOT_BITS if g.contact else dict(contype=0, conaffinity=0)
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
            limited="true", armature=f"{j.armature:.9g}", damping=f"{j.damping:.9g}",
            frictionloss=f"{j.frictionloss:.9g}") + "/>")
    lines.append(f"{inner}<inertial {_attrs(pos=_f(link.com), mass=f'{link.mass:.9g}', diaginertia=_f(link.inertia))}/>")
    for g in link.geoms:
        lines.append(inner + _geom_xml(g, friction))
    for child in robot.children(link.name):
        lines.append(_body_xml(robot, child, friction, inner))
    lines.append(f"{indent}</body>")
    return "\n".join(lines)


def ball_solref(scene: Scene) -> tuple[float, float]:
    """MuJoCo has no restitution coefficient: bounce comes from an under-damped
    contact (timeconst, dampratio) from the spring-damper relation (core/calibration.py)."""
    from .calibration import mujoco_ball_solref
    return mujoco_ball_solref(scene.ball.restitution)


def scene_mjcf(scene: Scene, solref_override: tuple[float, float] | None = None,
               solver: str = "Newton", iterations: int = 50, integrator: str = "implicitfast",
               fixed_base: bool = False, base_height: float = 1.2) -> str:
    """The whole scene. `fixed_base` welds the trunk in the air at `base_height`
    (for joint-level tests)."""
    robot = scene.robot
    ball = scene.ball
    root = robot.links[0]
    sr = solref_override if solref_override is not None else ball_solref(scene)
    bi = ball.inertia
    pairs = "\n".join(
        f"    <pair {_attrs(geom1='ball', geom2=g, condim=3, friction=f'{scene.turf.friction} {scene.turf.friction} 0 0 0', solref=_f(sr))}/>"
        for g in ("floor", *BALL_CONTACT_GEOMS))
    return f"""<mujoco model={quoteattr(robot.name + '_kick_scene')}>
  <compiler angle="radian" autolimits="true"/>
  <option timestep={quoteattr(f'{scene.timestep:.9g}')} gravity="0 0 -9.81" integrator={quoteattr(integrator)}
          solver={quoteattr(solver)} iterations={quoteattr(str(iterations))} cone="pyramidal"/>
  <visual><global offwidth="1280" offheight="720"/><quality shadowsize="4096"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5"/></visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.24 0.52 0.24" rgb2="0.20 0.45 0.20" width="512" height="512"/>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.6 0.75 0.9" rgb2="0.95 0.95 1" width="256" height="256"/>
    <material name="turf" texture="grid" texrepeat="20 20" texuniform="true"/>
  </asset>
  <worldbody>
    <light pos="2 -2 6" dir="-0.3 0.3 -1" directional="true" castshadow="false"/>
    <geom {_attrs(name='floor', type='plane', size='60 60 0.1', material='turf', friction=f'{scene.foot_friction} 0 0', **FLOOR_BITS)}/>
{_body_xml(robot, root, scene.foot_friction, '    ', fixed_base, base_height)}
    <body name="ball" pos="1 0 {ball.radius:.9g}">
      <freejoint name="ball_root"/>
      <inertial pos="0 0 0" {_attrs(mass=f'{ball.mass:.9g}', diaginertia=_f((bi, bi, bi)))}/>
      <geom name="ball" type="sphere" size={quoteattr(f'{ball.radius:.9g}')} contype="0" conaffinity="0" rgba="0.95 0.95 0.95 1"/>
    </body>
  </worldbody>
  <contact>
{pairs}
  </contact>
</mujoco>
"""
