"""PyBullet and DART backends: the same description, ball/turf physics and controller as MuJoCo.

Every test runs on each engine that imports; a missing engine is skipped with
the extra that installs it. The backend checks live in kickbench.testing (the
conformance suite any plug-in runs by name, `conformance_tests`); this module runs
them on the built-in CPU engines through its `backend` and `name` fixtures.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from kickbench.backends.base import Backend
from kickbench.core.robot import ADULT135, JOINT_NAMES, Scene
from kickbench.core.urdf import geom_frame, robot_urdf
from kickbench.physics_checks import drop_phases
from kickbench.testing import G, built_backend as _backend
from kickbench.testing import (test_backend_class, test_ball_touches_only_feet_and_shanks,  # noqa: F401  (collected here)
                               test_drop_first_touch, test_drop_restitution, test_drop_restitution_other_heights,
                               test_effective_joint_inertia, test_free_flight_matches_mujoco,
                               test_knee_step_response_in_free_fall, test_reset_pose_contacts, test_reset_round_trip,
                               test_rolling_deceleration, test_same_seed_same_trajectory, test_sliding_friction,
                               test_stand_still, test_total_mass, test_walk_in_place)

ENGINES = ("mujoco", "pybullet", "dart")


@pytest.fixture(params=[pytest.param(n, marks=pytest.mark.engine(n)) for n in ENGINES])
def backend(request) -> Backend:
    return _backend(request.param)


@pytest.fixture(params=[pytest.param(n, marks=pytest.mark.engine(n)) for n in ENGINES])
def name(request) -> str:
    return request.param


# -- description ------------------------------------------------------------------
def test_urdf_from_description():
    import xml.etree.ElementTree as ET
    root = ET.fromstring(robot_urdf(ADULT135))
    links = root.findall("link")
    joints = root.findall("joint")
    assert [l.get("name") for l in links] == [l.name for l in ADULT135.links]
    assert tuple(j.get("name") for j in joints) == JOINT_NAMES
    assert all(j.get("type") == "revolute" for j in joints)
    assert math.isclose(sum(float(l.find("inertial/mass").get("value")) for l in links), ADULT135.total_mass)
    n_collision = sum(len(l.findall("collision")) for l in links)
    assert n_collision == sum(g.contact for l in ADULT135.links for g in l.geoms) == 5
    # A capsule's cylinder spans its fromto.
    g = ADULT135.link("l_shank").geoms[0]
    gf = geom_frame(g)
    a, bpt = np.asarray(g.fromto[:3]), np.asarray(g.fromto[3:])
    ends = [gf.pos + gf.rot @ np.array([0, 0, s * gf.dims[1] / 2]) for s in (-1, 1)]
    assert min(np.linalg.norm(ends[0] - a) + np.linalg.norm(ends[1] - bpt),
               np.linalg.norm(ends[0] - bpt) + np.linalg.norm(ends[1] - a)) < 1e-12


# -- the compliant ball contact of PyBullet and DART -------------------------------
def _stepped_drop(bc, scene, height: float) -> float:
    """A 1 m drop under core.robot.SteppedContact.normal_force alone (the ball on a rigid floor,
    semi-implicit Euler as every engine steps it, contacts from the speculative distance on):
    the rebound, sqrt(apex / drop height) as physics_checks.drop measures it."""
    dt, r, m = scene.timestep, scene.ball.radius, scene.ball.mass
    z, vz, touched, apex = height, 0.0, False, -math.inf
    for _ in range(int(round(1.4 / dt))):
        x = r - z
        f = bc.normal_force(x, G * dt - vz, 1.0 / m, dt) if x > -0.02 else 0.0
        touched = touched or f > 0.0
        vz += dt * (f / m - G)
        z += dt * vz
        if touched:
            apex = max(apex, z)
    return math.sqrt(max(apex - r, 0.0) / (height - r))


def test_stepped_ball_contact():
    """The compliant ball contact of PyBullet and DART (core.robot.stepped_ball_contact), derived
    from the ball alone: at 1 ms its stepped rebound is the ball's restitution with no damper and
    a spring below the pressure stiffness (the implicit step damps by itself); on a fine step it is
    the physical contact, the pressure stiffness with the damper of e and Ball.contact_time; and a
    drop under its force law alone rebounds with e at every impact phase."""
    from kickbench.core.calibration import phase_heights
    from kickbench.core.robot import Ball, stepped_ball_contact
    ball = Ball()
    bc = stepped_ball_contact(ball, 0.001)
    assert bc.damping == 0.0 and 0.8 < bc.stiffness / ball.stiffness < 0.9
    assert bc.restitution == pytest.approx(ball.restitution, abs=1e-9)
    assert ball.contact_time < bc.contact_time < 1.15 * ball.contact_time
    fine = stepped_ball_contact(ball, 1e-5)
    ln_e = math.log(ball.restitution)
    zeta = -ln_e / math.sqrt(math.pi ** 2 + ln_e ** 2)
    assert fine.stiffness == pytest.approx(ball.stiffness, rel=2e-3)
    assert fine.damping == pytest.approx(2.0 * zeta * math.sqrt(ball.stiffness * ball.mass), rel=2e-2)
    assert fine.contact_time == pytest.approx(ball.contact_time, rel=1e-9)
    half = stepped_ball_contact(ball, 0.0005)  # a step short enough for a damper: e and T exactly
    assert half.damping > 0.0 and half.contact_time == pytest.approx(ball.contact_time, rel=1e-9)
    scene = Scene()
    e = [_stepped_drop(bc, scene, h) for h in phase_heights(ball.radius, 1.0, scene.timestep, 20)]
    assert max(abs(v - ball.restitution) for v in e) <= 0.01, e


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.engine(n)) for n in ("pybullet", "dart")])
def test_ball_contact_follows_the_stepped_law(name):
    """PyBullet (Bullet's contact row with the ball's contactStiffness / contactDamping) and DART
    (the backend's own ball contact) step the same law: their 1 m drops rebound as the force law
    alone does at each of 10 impact phases, within 0.002 (measured: DART 1e-16, PyBullet 7e-4, whose
    partner bodies add Bullet's default contactDamping of 0.1 N s/m)."""
    from kickbench.core.calibration import phase_heights
    b = _backend(name)
    scene = b.scene
    heights = phase_heights(scene.ball.radius, 1.0, scene.timestep, 10)
    got = [d.restitution for d in drop_phases(b, 1.0, 10)]
    want = [_stepped_drop(b.ball_contact, scene, h) for h in heights]
    assert np.abs(np.array(got) - np.array(want)).max() <= 0.002, (name, np.round(got, 4), np.round(want, 4))
