"""Strike test (issue 9, item 3): a rigid striker of known mass and speed hits the ball.

A free box (core.robot.Striker) that touches only the ball, with the ball
contact the feet have, moves horizontally along x at the ball, which hangs at
rest in the air. Gravity acts on both alike, so their relative motion is free,
and the horizontal velocities after the contact are compared with:

- momentum conservation with the configured restitution e (the normal
  relative speed goes from v to e v): the ball leaves at (1 + e) M / (M + m) v;
- momentum of the pair, M v_striker + m v_ball, unchanged;
- spin. Central strike: the line of centres passes through the ball centre, so
  the contact force does too and the ball leaves without spin. Grazing strike:
  the striker face also moves tangentially at u (+z). Friction at the contact
  point (-r, 0, 0) from the ball centre pushes the ball along +z, so it spins
  about +y. Its tangential impulse J_t is bounded twice: by Coulomb friction,
  |J_t| <= mu J_n with J_n = m dv_x, and by sticking, since friction only
  removes slip: J_t <= u / (1/m + r^2/I + 1/M + h_x^2/I_s), the impulse that
  ends the slip (ball translation and rotation, striker translation, and the
  striker's rotation about y, its face h_x ahead of its centre). Spin omega_y =
  J_t r / I. Every engine's friction ends the slip within the contact (PyBullet's
  and DART's as a hard friction row bounded by mu times the compliant normal
  force, MuJoCo's through the ball-robot pairs' 2 ms tangential time constant).

Driven strike (test_driven_strike_contact_duration): a kicking foot is driven
by its servos while it touches the ball, so the contact's duration decides how
much of the drive reaches the ball. The striker, touching the ball at reset
and moving at v, is struck once free and once pushed by a constant F along +x
(Striker.push). The pair gains F t of momentum; the ball's extra exit speed is
gain = F T / (M + m) R, T the contact's duration. Linear response (first order
in F): a push impulse F dt at time tau raises the striker's speed by F dt / M
and the pair's centre-of-mass speed by F dt / (M + m); the contact carries the
relative part to the exit as the free contact carries its own relative speed
w(t) (approach positive, w(0) = v), mirrored in time: the ball gains
F dt / (M + m) (1 - c w(T - tau) / v), where c in [0, 1] is the share of the
push the contact passes to the relative motion (c = 1 for a spring-damper or
an impulse; MuJoCo's soft constraint passes a share d, its impedance, straight
through to the ball, so c = 1 - d). Averaged over the contact:
R = 1 - (1/T) int c w / v dt, so with P and Q the free strike's compression
and rebound (the integrals of w+ / v and w- / v over the window)
1 - P / T <= R <= 1 + Q / T, and since -e v <= w <= v, 0 <= R <= 1 + e. An
impulse contact resolves in one step, with the push of that step in the
velocity it restitutes: R = 1 + e, T = 1 step, so a rigid contact passes a few
times less of the drive than a real ball's (PyBullet and DART had one until
their ball contact was made compliant: a gain of 0.072 m/s here against
MuJoCo's 0.386). Every engine's ball contact now lasts ~8-10 ms (MuJoCo's
soft contact, core/calibration.py; PyBullet's and DART's spring,
core.robot.stepped_ball_contact), so the same drive gives every ball the same
gain (within ENGINE_GAIN_TOL).

Every case runs on each engine that imports; a missing engine is skipped with
the extra that installs it. The timestep is the scene's.
"""
from __future__ import annotations

import numpy as np
import pytest

from kickbench.backends.base import Backend, ResetState
from kickbench.backends.registry import backend_info, get_backend
from kickbench.core.robot import N_JOINTS, STRIKER_PARK, Scene, Striker

ENGINES = ("mujoco", "pybullet", "dart")
BALL_POS = np.array([0.0, 0.0, 1.0])  # in the air, far from the parked robot and the floor
GAP = 0.002  # m, striker face to ball surface at reset
AFTER = 0.030  # s after separation at which the velocities are read
PHASES = 4  # impact phases (start gaps spread over one step's travel)
EXIT_TOL = 0.05  # issue 9: exit speed within 5 % of momentum conservation
MOMENTUM_TOL = 0.02
SPIN_TOL = 0.02  # central strike: |omega| r below 2 % of the exit speed
_built: dict[tuple[str, float], Backend] = {}


def _backend(name: str, mass: float, push: float = 0.0) -> Backend:
    info = backend_info(name)
    if not info.available:
        pytest.skip(f"{name}: {info.version}")
    key = (name, mass, push)
    if key not in _built:
        b = get_backend(name)
        b.build(Scene(striker=Striker(mass=mass, push=push)))
        _built[key] = b
    return _built[key]


def _engines():
    return [pytest.param(n, marks=pytest.mark.engine(n)) for n in ENGINES]


def _strike(b: Backend, v: float, u: float = 0.0, phase: float = 0.0):
    """Striker moving at (v, 0, u) at the resting ball; returns the velocities
    AFTER s after they separate and the contact's length in steps."""
    sc = b.scene
    r, hx = sc.ball.radius, sc.striker.half_extents[0]
    gap = GAP + phase * v * sc.timestep
    b.reset(ResetState(base_pos=np.array([-5.0, 0.0, 0.8]), base_quat=np.array([1.0, 0.0, 0.0, 0.0]),
                       joint_q=np.zeros(N_JOINTS), ball_pos=BALL_POS.copy(),
                       striker_pos=BALL_POS + np.array([-(r + hx + gap), 0.0, 0.0]),
                       striker_vel=np.array([v, 0.0, u])))
    zero, z3 = np.zeros(N_JOINTS), np.zeros(3)
    first = last = None
    n_after = round(AFTER / sc.timestep)
    max_steps = round((gap / v + 0.1 + AFTER) / sc.timestep)
    for n in range(1, max_steps + 1):
        b.step(zero, z3, z3)
        bp = b.ball_state()[0]
        sp = b.striker_state()[0]
        if bp[0] - sp[0] - r - hx <= 0.0:  # touching or pressed in (soft contact)
            first = first or n
            last = n
        elif first is not None and n - last >= n_after:
            break
    assert first is not None, f"{b.name}: the striker never reached the ball in {max_steps} steps"
    assert n - last >= n_after, f"{b.name}: ball and striker still in contact after {max_steps} steps"
    _, vb, wb = b.ball_state()
    _, vs = b.striker_state()
    return vb, wb, vs, last - first + 1


# (striker mass kg, speed m/s): a second speed (and the kick's foot speeds, ~1-2 m/s), a second mass.
CASES = [(4.0, 2.0), (4.0, 1.0), (4.0, 4.0), (1.0, 2.0)]


@pytest.mark.parametrize("mass,v", CASES)
@pytest.mark.parametrize("name", _engines())
def test_central_strike(name, mass, v):
    b = _backend(name, mass)
    sc = b.scene
    m, e, r = sc.ball.mass, sc.ball.restitution, sc.ball.radius
    predicted = (1.0 + e) * mass / (mass + m) * v
    rows = []
    for k in range(PHASES):
        vb, wb, vs, steps = _strike(b, v, phase=k / PHASES)
        rows.append((vb[0] / predicted, (mass * vs[0] + m * vb[0]) / (mass * v),
                     np.linalg.norm(wb) * r / vb[0], steps, abs(vb[1])))
    ratio, mom, spin, steps, vy = (np.array(c) for c in zip(*rows))
    msg = (f"{name} M={mass} kg v={v} m/s e={e} dt={sc.timestep}: exit/predicted {np.round(ratio, 4)}, "
           f"momentum after/before {np.round(mom, 4)}, |omega| r / exit speed {np.round(spin, 5)}, "
           f"contact steps {steps}")
    print(msg)
    assert np.all(np.abs(ratio - 1.0) <= EXIT_TOL), msg
    assert np.all(np.abs(mom - 1.0) <= MOMENTUM_TOL), msg
    assert np.all(spin < SPIN_TOL), msg
    assert np.all(vy < 1e-3 * v), msg  # no sideways push from a centred face


@pytest.mark.parametrize("name", _engines())
def test_grazing_strike(name):
    mass, v, u = 4.0, 2.0, 0.5
    b = _backend(name, mass)
    sc = b.scene
    ball, st = sc.ball, sc.striker
    m, e, r, inertia, mu = ball.mass, ball.restitution, ball.radius, ball.inertia, sc.turf.friction
    hx, hy, hz = st.half_extents
    i_s = mass * ((2 * hx) ** 2 + (2 * hz) ** 2) / 12.0  # striker about y
    vb, wb, vs, steps = _strike(b, v, u=u)
    predicted = (1.0 + e) * mass / (mass + m) * v
    ratio = vb[0] / predicted
    mom = (mass * vs[0] + m * vb[0]) / (mass * v)
    j_n = m * vb[0]  # normal impulse on the ball
    j_t = wb[1] * inertia / r  # tangential impulse, from the spin it gave
    j_stick = u / (1.0 / m + r * r / inertia + 1.0 / mass + hx * hx / i_s)
    w_stick = j_stick * r / inertia
    msg = (f"{name} M={mass} kg v={v} m/s u={u} m/s dt={sc.timestep}: exit/predicted {ratio:.4f}, momentum "
           f"after/before {mom:.4f}, omega {np.round(wb, 4)} rad/s, omega_y / sticking value {w_stick:.4f} = "
           f"{wb[1] / w_stick:.4f}, J_t / (mu J_n) = {j_t / (mu * j_n):.4f}, contact steps {steps}")
    print(msg)
    assert abs(ratio - 1.0) <= EXIT_TOL, msg
    assert abs(mom - 1.0) <= MOMENTUM_TOL, msg
    assert wb[1] > 0.05 * w_stick, msg  # spins about +y: the face dragged the contact point up
    assert abs(wb[0]) + abs(wb[2]) < 0.01 * abs(wb[1]), msg  # about y only
    assert j_t <= mu * j_n, msg  # Coulomb
    assert wb[1] <= 1.02 * w_stick, msg  # friction never reverses the slip


@pytest.mark.parametrize("name", _engines())
def test_striker_interface(name):
    """The striker is parked unless placed, is not robot mass, and a scene without one says so."""
    b = _backend(name, 4.0)
    assert b.total_mass() == pytest.approx(b.scene.robot.total_mass, abs=1e-9)
    b.reset(ResetState(base_pos=np.array([-5.0, 0.0, 0.8]), base_quat=np.array([1.0, 0.0, 0.0, 0.0]),
                       joint_q=np.zeros(N_JOINTS), ball_pos=BALL_POS.copy()))
    pos, vel = b.striker_state()
    np.testing.assert_allclose(pos, STRIKER_PARK, atol=1e-12)
    np.testing.assert_allclose(vel, 0.0, atol=1e-12)
    plain = get_backend(name)
    plain.build(Scene())
    with pytest.raises(ValueError, match="no striker"):
        plain.striker_state()
    with pytest.raises(ValueError, match="no striker"):
        plain.reset(ResetState(base_pos=np.array([-5.0, 0.0, 0.8]), base_quat=np.array([1.0, 0.0, 0.0, 0.0]),
                               joint_q=np.zeros(N_JOINTS), ball_pos=BALL_POS.copy(), striker_pos=np.zeros(3)))


# Driven strike: the kick's foot speed and mass scale, a push of about the peak contact force of the free
# strike (~230 N on MuJoCo; first-order response, measured: R changes by ~1 % from F = 100 to 200 N).
DRIVEN_MASS, DRIVEN_V, DRIVEN_PUSH = 4.0, 1.5, 200.0
TOUCH = -1e-6  # m, striker face pressed 1 um into the ball at reset: the contact acts from the first step
DRIVEN_AFTER = 0.005  # s after the ball's last velocity change (a pushed striker catches up within ~35 ms)
R_TOL = 0.05  # on R: second order in F and the 1 um start
ENGINE_GAIN_TOL = 0.15  # each engine's gain against MuJoCo's: the compliant contacts pass the same drive
_driven: dict[str, dict] = {}


def _driven_run(b: Backend, v: float):
    """Striker touching the resting ball, moving at v; the ball's x exit speed, the first and last step in
    which its x speed changed (the contact force acted), and the relative approach speed after each step
    (index 0: at reset)."""
    sc = b.scene
    r, hx = sc.ball.radius, sc.striker.half_extents[0]
    b.reset(ResetState(base_pos=np.array([-5.0, 0.0, 0.8]), base_quat=np.array([1.0, 0.0, 0.0, 0.0]),
                       joint_q=np.zeros(N_JOINTS), ball_pos=BALL_POS.copy(),
                       striker_pos=BALL_POS + np.array([-(r + hx + TOUCH), 0.0, 0.0]),
                       striker_vel=np.array([v, 0.0, 0.0])))
    zero, z3 = np.zeros(N_JOINTS), np.zeros(3)
    first = last = None
    w, vb_prev = [v], 0.0
    n_after = round(DRIVEN_AFTER / sc.timestep)
    max_steps = round((0.1 + DRIVEN_AFTER) / sc.timestep)
    for n in range(1, max_steps + 1):
        b.step(zero, z3, z3)
        vb, vs = b.ball_state()[1][0], b.striker_state()[1][0]
        w.append(vs - vb)
        if abs(vb - vb_prev) > 1e-9:
            first = first or n
            last = n
        elif first is not None and n - last >= n_after:
            break
        vb_prev = vb
    assert first is not None, f"{b.name}: the ball never moved in {max_steps} steps"
    assert n - last >= n_after, f"{b.name}: ball and striker still in contact after {max_steps} steps"
    gap = b.ball_state()[0][0] - b.striker_state()[0][0] - r - hx
    assert gap > 0.0, f"{b.name}: the ball's speed is steady but it still touches the striker (gap {gap} m)"
    return vb, first, last, np.array(w)


def _driven_result(name: str) -> dict:
    if name not in _driven:
        free_b = _backend(name, DRIVEN_MASS)
        driven_b = _backend(name, DRIVEN_MASS, DRIVEN_PUSH)
        sc = free_b.scene
        m, e, dt = sc.ball.mass, sc.ball.restitution, sc.timestep
        M, v, F = DRIVEN_MASS, DRIVEN_V, DRIVEN_PUSH
        vf, f1, l1, w_free = _driven_run(free_b, v)
        vd, f2, l2, _ = _driven_run(driven_b, v)
        T = l2 * dt  # the push acts from reset; the ball gets nothing after its last velocity change
        window = np.concatenate([w_free[1:], np.full(max(0, l2 + 1 - len(w_free)), w_free[-1])])[:l2]
        P = np.clip(window, 0.0, None).sum() * dt / v  # free compression (s), over the driven window
        Q = np.clip(-window, 0.0, None).sum() * dt / v  # free rebound (s)
        gain = vd - vf
        _driven[name] = dict(
            free=vf, driven=vd, gain=gain, steps_free=l1 - f1 + 1, steps=l2 - f2 + 1, first=(f1, f2), T=T,
            R=gain / (F * T / (M + m)), lo=1.0 - P / T, hi=1.0 + Q / T, r_kv=1.0 - (P - Q) / T, e=e)
    return _driven[name]


def _fmt(name: str, d: dict) -> str:
    return (f"{name} M={DRIVEN_MASS} kg v={DRIVEN_V} m/s F={DRIVEN_PUSH} N: exit free {d['free']:.4f}, driven "
            f"{d['driven']:.4f} m/s, gain {d['gain']:.4f} m/s; contact {d['steps_free']} steps free, {d['steps']} "
            f"driven (T = {d['T'] * 1e3:.1f} ms); R = gain / (F T / (M + m)) = {d['R']:.3f}, band from its free "
            f"strike [{d['lo']:.3f}, {d['hi']:.3f}] +- {R_TOL} within [0, 1 + e = {1 + d['e']:.2f}], "
            f"spring-damper value {d['r_kv']:.3f}")


@pytest.mark.parametrize("name", _engines())
def test_driven_strike_contact_duration(name):
    """A push during the contact reaches the ball in proportion to the contact's duration (module doc):
    R = gain / (F T / (M + m)) in the band that the engine's own free strike gives, the contact lasting at
    least 5 steps (an impulse contact: 1), and every engine's gain within ENGINE_GAIN_TOL of MuJoCo's."""
    d = _driven_result(name)
    msg = _fmt(name, d)
    print(msg)
    assert d["first"] == (1, 1), msg  # in contact from the first step, free and driven
    assert d["gain"] > 0.0, msg
    assert d["lo"] - R_TOL <= d["R"] <= d["hi"] + R_TOL, msg
    assert 0.0 <= d["R"] <= 1.0 + d["e"] + R_TOL, msg
    assert d["steps"] >= 5, msg
    if name != "mujoco" and backend_info("mujoco").available:
        ref = _driven_result("mujoco")
        ratio = d["gain"] / ref["gain"]
        pmsg = f"gain {name} / mujoco = {ratio:.3f} (need 1 +- {ENGINE_GAIN_TOL}); {msg}; {_fmt('mujoco', ref)}"
        print(pmsg)
        assert abs(ratio - 1.0) <= ENGINE_GAIN_TOL, pmsg


# How the engines resolve an impact (docs/kicks.md, "Across engines"): every engine over the
# ball's ~9 ms (MuJoCo's soft contact; PyBullet's and DART's compliant ball contact, which
# replaced one stiff impulse), and, since MuJoCo's ball-robot pairs got a 2 ms tangential time
# constant (core.mjcf.IMPACT_FRICTION_TIMECONST), every engine stops a grazing strike's slip, as
# rigid-body friction does.
CONTACT_STEPS = (5, 12)  # a ~9 ms contact at the 1 ms step; a rigid contact: 1-3


@pytest.mark.parametrize("name", _engines())
def test_engines_resolve_a_grazing_impact_alike(name):
    mass, v, u = 4.0, 2.0, 0.5
    b = _backend(name, mass)
    sc = b.scene
    m, r, inertia = sc.ball.mass, sc.ball.radius, sc.ball.inertia
    hx, hz = sc.striker.half_extents[0], sc.striker.half_extents[2]
    i_s = mass * ((2 * hx) ** 2 + (2 * hz) ** 2) / 12.0
    w_stick = u / (1.0 / m + r * r / inertia + 1.0 / mass + hx * hx / i_s) * r / inertia
    vb, wb, vs, steps = _strike(b, v, u=u)
    share = wb[1] / w_stick  # share of the slip the impact removed
    assert 0.95 < share < 1.02, f"{name}: slip removed {share:.3f}"
    assert CONTACT_STEPS[0] <= steps <= CONTACT_STEPS[1], f"{name}: {steps} contact steps"


def _rigid_edge_impact(m, r, inertia, mass, i_s, hx, hz, e, mu, v, d):
    """Ball velocity (x, z) and spin omega_y after the rigid striker's top front edge, moving
    at v along +x, hits the resting ball d below its centre: one impulse with restitution e
    on the normal and Coulomb friction mu (sticking if it can, else sliding), the ball
    translating and spinning, the striker translating and turning about y."""
    n = np.array([np.sqrt(r * r - d * d), d]) / r  # contact normal into the ball
    t = np.array([n[1], -n[0]])
    a, rho = -r * n, np.array([hx, hz])  # ball centre -> contact, striker centre -> edge
    cb, cs = np.array([a[1], -a[0]]), np.array([rho[1], -rho[0]])
    k = (1 / m + 1 / mass) * np.eye(2) + np.outer(cb, cb) / inertia + np.outer(cs, cs) / i_s
    u0 = np.array([-v, 0.0])  # contact-point velocity of the ball relative to the edge
    p = np.linalg.solve(k, -e * (u0 @ n) * n - u0)
    if abs(p @ t) > mu * (p @ n):  # it slides: the impulse leans on the friction cone
        direction = n - mu * np.sign(u0 @ t) * t
        p = direction * (-(1 + e) * (u0 @ n)) / (n @ k @ direction)
    return p / m, (a[1] * p[0] - a[0] * p[1]) / inertia


@pytest.mark.parametrize("name", _engines())
def test_edge_strike_below_centre_against_the_rigid_impulse(name):
    """The kicking foot meets the ball with the top front edge of its box, below the ball's
    centre (the box is 7 cm tall, the ball's centre 11 cm up). The striker's edge strikes
    6 cm below the centre: rigid-body mechanics gives a 26 deg launch with backspin (spin
    ratio -0.20). PyBullet and DART reproduce it, and so does MuJoCo since its ball-robot pairs
    got a 2 ms tangential time constant; with the ball's own solref its soft friction left 60 %
    of the spin and launched 5 deg higher (docs/kicks.md, "Across engines")."""
    mass, v, d = 4.0, 2.0, 0.06
    b = _backend(name, mass)
    sc = b.scene
    r, (hx, hy, hz) = sc.ball.radius, sc.striker.half_extents
    i_s = mass * ((2 * hx) ** 2 + (2 * hz) ** 2) / 12.0
    ball = BALL_POS.copy()
    edge_start = ball + np.array([-(np.sqrt(r * r - d * d) + GAP), 0.0, -d])
    b.reset(ResetState(base_pos=np.array([-5.0, 0.0, 0.8]), base_quat=np.array([1.0, 0.0, 0.0, 0.0]),
                       joint_q=np.zeros(N_JOINTS), ball_pos=ball, striker_pos=edge_start - np.array([hx, 0.0, hz]),
                       striker_vel=np.array([v, 0.0, 0.0])))
    window = 0.06
    zero, z3 = np.zeros(N_JOINTS), np.zeros(3)
    for _ in range(round(window / sc.timestep)):
        b.step(zero, z3, z3)
    _, vb, wb = b.ball_state()
    vz = vb[2] + 9.81 * window  # ball and striker fall alike: the launch without the fall
    va, wa = _rigid_edge_impact(sc.ball.mass, r, sc.ball.inertia, mass, i_s, hx, hz, sc.ball.restitution,
                                sc.turf.friction, v, d)
    elevation, rigid_elevation = np.degrees(np.arctan2(vz, vb[0])), np.degrees(np.arctan2(va[1], va[0]))
    spin, rigid_spin = r * wb[1] / vb[0], r * wa / va[0]
    msg = (f"{name}: speed {np.hypot(vb[0], vz):.3f} (rigid {np.linalg.norm(va):.3f}) m/s, elevation "
           f"{elevation:.1f} (rigid {rigid_elevation:.1f}) deg, spin ratio {spin:+.3f} (rigid {rigid_spin:+.3f})")
    print(msg)
    assert rigid_spin < -0.15 and 20.0 < rigid_elevation < 30.0  # the reference itself
    assert abs(np.hypot(vb[0], vz) / np.linalg.norm(va) - 1.0) < 0.05, msg
    assert abs(spin / rigid_spin - 1.0) < 0.2 and abs(elevation - rigid_elevation) < 2.0, msg
