"""PyBullet and DART backends: the same description, ball/turf physics and controller as MuJoCo.

Every test runs on each engine that imports; a missing engine is skipped with
the extra that installs it.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from kickbench.backends.base import Backend, ResetState
from kickbench.backends.registry import backend_info, get_backend
from kickbench.core.controller import Controller
from kickbench.core.gait import plan_steps
from kickbench.core.robot import ADULT135, JOINT_NAMES, N_JOINTS, Scene
from kickbench.core.urdf import geom_frame, robot_urdf
from kickbench.physics_checks import (INERTIA_POSES, drop_phases, effective_inertia, idle as _idle,
                                     park_robot as _park_robot, reference_inertia, sliding_friction)
from kickbench.physics_checks import drop as _drop_result
from kickbench.sim import simulate

ENGINES = ("mujoco", "pybullet", "dart")
G = 9.81
_built: dict[str, Backend] = {}


def _backend(name: str) -> Backend:
    info = backend_info(name)
    if not info.available:
        pytest.skip(f"{name}: {info.version}")
    if name not in _built:
        b = get_backend(name)
        b.build(Scene())
        _built[name] = b
    return _built[name]


@pytest.fixture(params=[pytest.param(n, marks=pytest.mark.engine(n)) for n in ENGINES])
def backend(request) -> Backend:
    return _backend(request.param)


# -- description and interface ----------------------------------------------------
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


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.engine(n)) for n in ENGINES])
def test_backend_class(name):
    info = backend_info(name)
    if not info.available:
        pytest.skip(f"{name}: {info.version}")
    b = get_backend(name)
    assert b.name == name and b.extra == name
    import importlib
    mod = importlib.import_module(type(b).__module__)
    assert isinstance(mod.FIDELITY, dict) and "armature" in mod.FIDELITY and "rolling friction" in mod.FIDELITY


def test_total_mass(backend):
    scene = backend.scene
    assert backend.total_mass() == pytest.approx(scene.robot.total_mass, abs=1e-9)
    assert backend.total_mass() + backend.ball_mass() == pytest.approx(
        sum(l.mass for l in scene.robot.links) + scene.ball.mass, abs=1e-9)


def test_reset_round_trip(backend):
    rng = np.random.default_rng(1)
    lo = np.array([j.lower for j in ADULT135.joints])
    hi = np.array([j.upper for j in ADULT135.joints])
    q = lo + (hi - lo) * rng.uniform(0.2, 0.8, N_JOINTS)
    qd = rng.uniform(-1.0, 1.0, N_JOINTS)
    quat = np.array([0.9, 0.2, -0.3, 0.25])
    quat /= np.linalg.norm(quat)
    st = ResetState(base_pos=np.array([0.3, -0.2, 2.0]), base_quat=quat, joint_q=q, ball_pos=np.array([2.0, 1.0, 0.5]),
                    ball_vel=np.array([1.0, -0.5, 2.0]), joint_qd=qd, base_linvel=np.array([0.5, 0.2, 1.0]))
    backend.reset(st)
    o = backend.observe()
    assert o.t == 0.0
    np.testing.assert_allclose(o.base_pos, st.base_pos, atol=1e-9)
    np.testing.assert_allclose(o.base_quat * np.sign(o.base_quat[0]), quat, atol=1e-9)
    np.testing.assert_allclose(o.joint_q, q, atol=1e-9)
    np.testing.assert_allclose(o.joint_qd, qd, atol=1e-9)
    np.testing.assert_allclose(o.base_linvel, st.base_linvel, atol=1e-9)
    np.testing.assert_allclose(o.gyro, 0.0, atol=1e-9)
    np.testing.assert_allclose(o.ball_pos, st.ball_pos, atol=1e-9)
    np.testing.assert_allclose(o.ball_vel, st.ball_vel, atol=1e-9)
    np.testing.assert_allclose(o.ball_angvel, 0.0, atol=1e-9)
    assert not o.foot_contact.any()


def test_free_flight_matches_mujoco(backend):
    """Same state, same torques and ball wrench, no contact: the engines agree with
    MuJoCo on every observed quantity, so frames (trunk-frame gyro, world linear
    velocity, w-x-y-z quaternions) and the canonical joint order mean the same thing
    everywhere. MuJoCo is given the armature model of the other two engines (which
    have no joint armature): dof_armature zeroed and each joint's armature added to
    its child body's inertia about the joint axis (core.urdf.inertia_with_armature).
    Neither MuJoCo's own armature nor none at all is the same dynamics: against
    them the joint angles differ by about 0.035 and 0.36 rad after these 40 ms."""
    import mujoco

    from kickbench.core.urdf import inertia_with_armature
    mj_info = backend_info("mujoco")
    if not mj_info.available:
        pytest.skip(f"mujoco: {mj_info.version}")
    if backend.name == "mujoco":
        pytest.skip("MuJoCo is the reference of this comparison")
    mj = get_backend("mujoco")
    mj.build(Scene())
    m = mj.model
    for link in ADULT135.links:
        if link.joint is not None:
            body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, link.name)
            assert np.array_equal(m.body_iquat[body], [1.0, 0.0, 0.0, 0.0])  # inertia axes = link frame
            m.body_inertia[body] = inertia_with_armature(link)
    m.dof_armature[:] = 0.0
    rng = np.random.default_rng(0)
    lo = np.array([j.lower for j in ADULT135.joints])
    hi = np.array([j.upper for j in ADULT135.joints])
    quat = np.array([0.9, 0.2, -0.3, 0.25])
    quat /= np.linalg.norm(quat)
    st = ResetState(base_pos=np.array([0.3, -0.2, 3.0]), base_quat=quat,
                    joint_q=lo + (hi - lo) * rng.uniform(0.4, 0.6, N_JOINTS), ball_pos=np.array([2.0, 1.0, 0.5]),
                    ball_vel=np.array([1.0, -0.5, 2.0]), joint_qd=rng.uniform(-1, 1, N_JOINTS) * 0.5,
                    base_linvel=np.array([0.5, 0.2, 1.0]))
    tau = rng.uniform(-2.0, 2.0, N_JOINTS)
    obs = []
    for b in (mj, backend):
        b.reset(st)
        for _ in range(20):
            b.step(tau, np.array([0.1, 0.0, 0.0]), np.array([0.0, 0.01, 0.0]))
        obs.append(b.observe())
    ref, o = obs
    assert o.t == pytest.approx(ref.t)
    np.testing.assert_allclose(o.base_pos, ref.base_pos, atol=1e-3)
    np.testing.assert_allclose(o.base_quat, ref.base_quat, atol=2e-3)
    np.testing.assert_allclose(o.base_linvel, ref.base_linvel, atol=0.02)
    np.testing.assert_allclose(o.gyro, ref.gyro, atol=0.05)
    np.testing.assert_allclose(o.joint_q, ref.joint_q, atol=0.03)
    np.testing.assert_allclose(o.ball_pos, ref.ball_pos, atol=1e-6)
    np.testing.assert_allclose(o.ball_vel, ref.ball_vel, atol=1e-6)
    np.testing.assert_allclose(o.ball_angvel, ref.ball_angvel, atol=1e-6)


def test_reset_pose_contacts(backend):
    """Like MuJoCo (whose reset runs mj_forward), observe() right after reset reports
    the contacts of the reset pose: soles on the floor touch, 1 cm above do not."""
    from dataclasses import replace

    from kickbench.sim import initial_state
    plan = plan_steps(0)
    st = initial_state(Controller(), plan, (3.0, 0.0, backend.scene.ball.radius))
    backend.reset(st)
    assert backend.observe().foot_contact.all()
    backend.reset(replace(st, base_pos=st.base_pos + np.array([0.0, 0.0, 0.01])))
    assert not backend.observe().foot_contact.any()


# -- ball and turf ------------------------------------------------------------------
def test_drop_first_touch(backend):
    scene = backend.scene
    h = 1.0
    t_touch = _drop_result(backend, h).t_touch
    t_free = math.sqrt(2.0 * (h - scene.ball.radius) / G)
    assert abs(t_touch - t_free) <= 2 * scene.timestep, (t_touch, t_free)


def test_drop_restitution(backend):
    """A 1 m drop rebounds with the configured restitution at every impact phase:
    20 heights whose impacts begin evenly spread across one physics step."""
    scene = backend.scene
    e = [d.restitution for d in drop_phases(backend, 1.0, 20)]
    assert min(e) >= scene.ball.restitution - 0.03 and max(e) <= scene.ball.restitution + 0.03, \
        f"{backend.name}: e {min(e):.3f}-{max(e):.3f} over 20 impact phases"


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


@pytest.mark.parametrize("height", [0.5, 1.5])
def test_drop_restitution_other_heights(backend, height):
    """Restitution holds away from the calibration height (impact at 2.9 and 5.2 m/s)."""
    scene = backend.scene
    e = [d.restitution for d in drop_phases(backend, height, 5, duration=2.0)]
    assert max(abs(v - scene.ball.restitution) for v in e) <= 0.05, (backend.name, height, e)


def test_sliding_friction(backend):
    """A ball launched sliding without spin decelerates at mu g while it slips, and
    stays on the turf: the engine's friction is the configured Coulomb friction."""
    mu, hop = sliding_friction(backend)
    assert mu == pytest.approx(backend.scene.turf.friction, rel=0.10), f"{backend.name}: mu_eff {mu:.3f}"
    assert hop < 1e-3, f"{backend.name}: the sliding ball hops {1e3 * hop:.2f} mm"


def test_rolling_deceleration(backend):
    """A ball rolling at 2 m/s slows at the turf's rolling deceleration. The reset
    gives no spin, so it is launched sliding at 2 / 0.6 m/s: friction spins a thin
    shell up to pure rolling at 0.6 v0 = 2 m/s (1 / (1 + I / (m r^2)) = 3/5)."""
    scene = backend.scene
    dt, r = scene.timestep, scene.ball.radius
    backend.reset(_park_robot((0.0, 0.0, r), (2.0 / 0.6, 0.0, 0.0)))
    states = _idle(backend, int(round(3.5 / dt)))
    t = dt * np.arange(1, len(states) + 1)
    speed = np.array([np.hypot(s[1][0], s[1][1]) for s in states])
    slip = np.array([s[1][0] - s[2][1] * r for s in states])
    k0 = int(np.argmax(np.abs(slip) < 0.01))
    assert 0.0 < t[k0] < 0.5, "the ball never reached pure rolling"
    assert speed[k0] == pytest.approx(2.0, abs=0.1)
    sel = t > t[k0] + 0.2
    # A soft contact rolls on a radius a little below r (MuJoCo's ball sits in the turf a little).
    assert np.abs(slip[sel] / speed[sel]).max() < 0.01
    settled = t > 0.2  # a soft contact (MuJoCo) starts a few mm deep and lifts the ball that much
    assert np.all(np.array([s[0][2] for s in states])[settled] < r + 0.005)  # stays on the turf
    decel = -np.polyfit(t[sel], speed[sel], 1)[0]
    assert decel == pytest.approx(scene.turf.rolling_deceleration, rel=0.05)


def test_ball_touches_only_feet_and_shanks(backend):
    """Robot floating (falls with the ball, so only contact changes their relative
    motion); the ball is thrown at a geom's front face at 1 m/s."""
    def link_origin(name, base):
        o = np.array(base, float)
        while name is not None:
            link = ADULT135.link(name)
            o = o + np.asarray(link.pos)
            name = link.parent
        return o

    r = backend.scene.ball.radius
    base = np.array([0.0, 0.0, 5.0])
    for link_name, hits in (("trunk", False), ("l_foot", True), ("r_shank", True), ("l_thigh", False),
                            ("head", False), ("r_lower_arm", False)):
        gf = geom_frame(ADULT135.link(link_name).geoms[0])
        centre = link_origin(link_name, base) + gf.pos
        half_x = gf.dims[0] / 2 if gf.kind == "box" else gf.dims[0]
        backend.reset(ResetState(base_pos=base, base_quat=np.array([1.0, 0, 0, 0]), joint_q=np.zeros(N_JOINTS),
                                 ball_pos=centre + np.array([half_x + r + 0.01, 0.0, 0.0]),
                                 ball_vel=np.array([-1.0, 0.0, 0.0])))
        _idle(backend, 25, turf=False)
        o = backend.observe()
        rel = o.ball_vel[0] - o.base_linvel[0]
        assert (rel > -0.5) == hits, (link_name, rel)


# -- closed loop -----------------------------------------------------------------------
def test_stand_still(backend):
    """plan_steps(0) stands for the whole run: no step, the trunk stays put."""
    plan = plan_steps(0)
    assert np.all(plan.swing == -1)
    res = simulate(backend, Controller(), plan, 5.0)
    assert res.error is None, res.error
    assert not res.fell, f"fell at {res.fall_time}"
    assert res.sim_time == pytest.approx(5.0, abs=0.011)
    assert res.final.foot_contact.all()
    assert np.linalg.norm(res.final.base_pos[:2] - res.start.base_pos[:2]) < 0.05


def test_walk_in_place(backend):
    res = simulate(backend, Controller(), plan_steps(24), 10.0)
    assert res.error is None, res.error
    assert not res.fell, f"fell at {res.fall_time}"
    assert res.sim_time == pytest.approx(10.0, abs=0.011)
    assert res.final.base_pos[2] > 0.6
    assert np.linalg.norm(res.final.base_pos[:2] - res.start.base_pos[:2]) < 0.3


def test_knee_step_response_in_free_fall(backend):
    """The servo model on one joint: the robot falls freely (uniform gravity does not
    act on its joints), the knee steps from 0.2 to 1.2 rad under core.servo."""
    from kickbench.core.robot import NO_LOAD_SPEED
    from kickbench.core.servo import servo_params
    k = JOINT_NAMES.index("l_knee_pitch")
    q0 = np.zeros(N_JOINTS)
    q0[k] = 0.2
    backend.reset(ResetState(base_pos=np.array([0.0, 0.0, 8.0]), base_quat=np.array([1.0, 0, 0, 0]), joint_q=q0,
                             ball_pos=np.array([5.0, 5.0, 0.11])))
    q_ref = q0.copy()
    q_ref[k] = 1.2
    sp = servo_params()
    qs, qds = [], []
    for _ in range(int(round(0.5 / backend.timestep))):
        backend.run_servo(q_ref, sp, 1)
        q, qd = backend.joint_state()
        qs.append(q[k])
        qds.append(qd[k])
    qs, qds = np.array(qs), np.array(qds)
    # The envelope caps the speed; with the armature held as child-link inertia (every
    # engine) the shank keeps spinning while the hip brakes: 3.96-3.98 rad/s measured.
    assert qds.max() <= NO_LOAD_SPEED * 1.04
    assert qds.max() > 0.7 * NO_LOAD_SPEED
    assert qs[-1] == pytest.approx(1.2, abs=0.05)
    t90 = (np.argmax(qs > 0.2 + 0.9 * 1.0) + 1) * backend.timestep
    assert 0.9 / NO_LOAD_SPEED < t90 < 0.45


def test_same_seed_same_trajectory(backend):
    plan = plan_steps(4, (0.1, 0.0, 0.0))
    a = simulate(backend, Controller(), plan, 2.5).final
    b = simulate(backend, Controller(), plan, 2.5).final
    np.testing.assert_array_equal(a.joint_q, b.joint_q)
    np.testing.assert_array_equal(a.base_pos, b.base_pos)


# -- the same leg on every engine ----------------------------------------------------
@pytest.mark.parametrize("pose", list(INERTIA_POSES))
@pytest.mark.parametrize("joint", ["r_hip_pitch", "r_knee_pitch"])
def test_effective_joint_inertia(backend, joint, pose):
    """Every engine integrates the same joint-space inertia: the effective inertia
    each joint sees agrees with the description's (compiled) value within 3 %."""
    if not backend_info("mujoco").available:
        pytest.skip("the reference inertia is computed with MuJoCo's mj_solveM")
    ref = reference_inertia(backend.scene, joint, INERTIA_POSES[pose])
    got = effective_inertia(backend, joint, INERTIA_POSES[pose])
    assert got == pytest.approx(ref, rel=0.03), f"{backend.name} {joint} {pose}: {got:.4f} vs {ref:.4f} kg m^2"
