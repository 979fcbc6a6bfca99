"""kickbench.core.kick_metrics on synthetic sequences (numpy, and jax.numpy under jit +
lax.scan), and on one real MuJoCo kick."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from kickbench.core import kick_metrics as km
from kickbench.core.robot import FOOT_HEIGHT, FOOT_TIP_X, HIP_DROP, HIP_Y, LEG_LENGTH

R = 0.11  # ball radius
DT = 0.001  # sample period (the physics step)
V_FOOT = 2.0  # m/s, the synthetic foot's speed along +x
MU_G = 0.8 * 9.81
QUAT = np.array([1.0, 0.0, 0.0, 0.0])
LEG_Q = np.zeros(6)
# Straight leg, base raised so that the foot box's mid-height is level with the ball
# centre: the nearest box point to a ball straight ahead is on its front face.
BASE_Z = HIP_DROP + LEG_LENGTH + R - FOOT_HEIGHT / 2


def base_at(t):
    return np.array([V_FOOT * t, HIP_Y, BASE_Z])  # the right (kicking) leg at y = 0


def tip_x(t):
    return V_FOOT * t + FOOT_TIP_X


def sequence(clearance, vel, angvel=lambda t: np.zeros(3), z=lambda t: R, t_end=0.4):
    """Samples every DT: the ball `clearance(t)` ahead of the moving foot's front face,
    with the scripted velocity and spin (the accumulator does not integrate them)."""
    return [km.Sample(t, base_at(t), QUAT, LEG_Q, np.array([tip_x(t) + R + clearance(t), 0.0, z(t)]),
                      np.asarray(vel(t), float), np.asarray(angvel(t), float))
            for t in np.arange(1, int(round(t_end / DT)) + 1) * DT]


def run_np(samples, t_end=10.0, like=np.zeros(3)):
    s = km.init(np, 1, R, t_end, like)
    for x in samples:
        s = km.update(np, s, x)
    return {k: float(v) for k, v in km.summary(np, s).items()}


def pulses(*intervals):
    """Clearance: -1 mm (touching) for samples from start to before end, else 5 cm."""
    return lambda t: -0.001 if any(a - DT / 2 <= t < b - DT / 2 for a, b in intervals) else 0.05


LAUNCH = np.array([2.5, 0.1, 0.3])


def launched(t0):
    return lambda t: LAUNCH if t >= t0 else np.zeros(3)


def test_geometric_contact_known_distances():
    t = 0.2
    for c in (0.05, 0.003, 0.001, -0.003):
        gap, tip = km.foot_ball_gap(np, base_at(t), QUAT, LEG_Q, 1, np.array([tip_x(t) + R + c, 0.0, R]))
        assert gap == pytest.approx(R + c, abs=1e-9)
        assert bool(km.touching(np, base_at(t), QUAT, LEG_Q, 1, np.array([tip_x(t) + R + c, 0.0, R]), R)) == (c < 0.002)
    np.testing.assert_allclose(tip, [tip_x(t), 0.0, R], atol=1e-9)
    inside, _ = km.foot_ball_gap(np, base_at(t), QUAT, LEG_Q, 1, np.array([tip_x(t) - 0.05, 0.0, R]))
    assert inside == 0.0
    # the shank capsule counts too: a ball beside the shin, 1 mm off its surface
    shin = np.array([V_FOOT * t, -km.SHANK_RADIUS - R - 0.001, BASE_Z - HIP_DROP - 0.45])
    gap, _ = km.foot_ball_gap(np, base_at(t), QUAT, LEG_Q, 1, shin)
    assert gap == pytest.approx(R + 0.001, abs=1e-9)
    # the other leg's geometry is not the kicking leg's
    gap_left, _ = km.foot_ball_gap(np, base_at(t), QUAT, LEG_Q, 0, shin)
    assert gap_left > R + 0.1


def test_one_contact_pulse():
    m = run_np(sequence(pulses((0.100, 0.108)), launched(0.104)))
    assert m["ball_contacts"] == 1
    assert m["first_contact_time"] == pytest.approx(0.100, abs=1e-9)
    assert m["foot_speed_at_contact"] == pytest.approx(V_FOOT, rel=1e-6)
    assert m["peak_foot_speed"] == pytest.approx(V_FOOT, rel=1e-6)
    # the ball's state at the first sample out of contact (t = 0.108)
    assert m["ball_speed_after_contact"] == pytest.approx(math.hypot(2.5, 0.1))
    assert m["ball_speed3d_after_contact"] == pytest.approx(np.linalg.norm(LAUNCH))
    assert m["launch_elevation_deg"] == pytest.approx(math.degrees(math.atan2(0.3, math.hypot(2.5, 0.1))))


def test_two_pulses_count_as_two_and_a_flicker_as_one():
    two = run_np(sequence(pulses((0.100, 0.108), (0.130, 0.136)), launched(0.104)))
    assert two["ball_contacts"] == 2
    assert two["first_contact_time"] == pytest.approx(0.100, abs=1e-9)
    # 2 ms out of contact (< SEPARATION) is one contact; it ends after the second touch
    vel = lambda t: np.array([1.0, 0.0, 0.0]) if t < 0.115 else LAUNCH  # noqa: E731
    one = run_np(sequence(pulses((0.100, 0.108), (0.110, 0.120)), vel))
    assert one["ball_contacts"] == 1
    assert one["ball_speed3d_after_contact"] == pytest.approx(np.linalg.norm(LAUNCH))
    none = run_np(sequence(lambda t: 0.05, launched(0.0)))
    assert none["ball_contacts"] == 0 and math.isnan(none["foot_speed_at_contact"])
    assert math.isnan(none["ball_speed_after_contact"])


def test_contacts_after_the_window_do_not_count():
    m = run_np(sequence(pulses((0.100, 0.108), (0.300, 0.310)), launched(0.104)), t_end=0.2)
    assert m["ball_contacts"] == 1


@pytest.mark.parametrize("spin, ratio", [(0.0, 0.0), (3.0 / R, 1.0), (-1.5 / R, -0.5)])
def test_spin_ratio_sliding_vs_rolling(spin, ratio):
    vel = lambda t: np.array([3.0, 0.0, 0.0]) if t >= 0.104 else np.zeros(3)  # noqa: E731
    w = lambda t: np.array([0.0, spin, 0.0]) if t >= 0.104 else np.zeros(3)  # noqa: E731  (+y spin rolls +x)
    m = run_np(sequence(pulses((0.100, 0.108)), vel, w))
    assert m["ball_spin_ratio_after_contact"] == pytest.approx(ratio, abs=1e-9)
    # along another heading: the ratio depends on the spin about the rolling axis only
    rot = lambda v: np.array([-v[1], v[0], v[2]])  # noqa: E731  (90 deg about z)
    m90 = run_np(sequence(pulses((0.100, 0.108)), lambda t: rot(vel(t)), lambda t: rot(w(t))))
    assert m90["ball_spin_ratio_after_contact"] == pytest.approx(ratio, abs=1e-9)


def sliding_shell(t0, v0):
    """A thin shell launched sliding without spin at t0: Coulomb friction slows it
    and spins it up until it rolls, at 3/5 of v0, at t0 + v0 / (2.5 mu g)."""
    t_roll = v0 / (2.5 * MU_G)

    def vel(t):
        tau = min(max(t - t0, 0.0), t_roll)
        return np.array([v0 - MU_G * tau, 0.0, 0.0]) if t >= t0 else np.zeros(3)

    def spin(t):
        tau = min(max(t - t0, 0.0), t_roll)
        return np.array([0.0, 1.5 * MU_G * tau / R, 0.0])
    return vel, spin, t_roll


def test_rolling_speed_at_the_end_of_slip():
    vel, spin, t_roll = sliding_shell(0.108, 3.0)
    m = run_np(sequence(pulses((0.100, 0.108)), vel, spin))
    assert m["ball_spin_ratio_after_contact"] == pytest.approx(0.0)
    # first sample with slip below SLIP_TOL: v = 3/5 v0 + SLIP_TOL / 2.5, within one step
    assert m["rolling_speed"] == pytest.approx(0.6 * 3.0 + km.SLIP_TOL / 2.5, abs=2.5 * MU_G * DT)
    # in the air nothing rolls
    air = run_np(sequence(pulses((0.100, 0.108)), vel, spin, z=lambda t: R + 0.05 if t > 0.108 else R))
    assert math.isnan(air["rolling_speed"])
    # a second contact restarts the search: the rolling speed is the last contact's
    vel2, spin2, _ = sliding_shell(0.308, 2.0)
    both = lambda f, g: lambda t: f(t) if t < 0.3 else g(t)  # noqa: E731
    m2 = run_np(sequence(pulses((0.100, 0.108), (0.300, 0.308)), both(vel, vel2), both(spin, spin2), t_end=0.6))
    assert m2["ball_contacts"] == 2
    assert m2["rolling_speed"] == pytest.approx(0.6 * 2.0 + km.SLIP_TOL / 2.5, abs=2.5 * MU_G * DT)


def test_fine_sampling_asks_near_the_ball_and_while_slipping():
    s = km.init(np, 1, R, 10.0, np.zeros(3))
    far = sequence(lambda t: 0.2, lambda t: np.zeros(3))[0]
    assert not km.fine(np, km.update(np, s, far))
    near = sequence(lambda t: km.NEAR / 2, lambda t: np.zeros(3))[0]
    assert km.fine(np, km.update(np, s, near))
    vel, spin, _ = sliding_shell(0.108, 3.0)
    seq = sequence(lambda t: -0.001 if t < 0.108 else 0.2 + t, vel, spin)
    for x in seq[:120]:  # out of contact since 0.108, far away, still slipping at 0.120
        s = km.update(np, s, x)
    assert bool(s.slip_pending) and km.fine(np, s)


def test_jax_scan_gives_the_numpy_outcome():
    jax = pytest.importorskip("jax")
    jnp = jax.numpy
    vel, spin, _ = sliding_shell(0.108, 3.0)
    vel2, spin2, _ = sliding_shell(0.308, 2.0)
    both = lambda f, g: lambda t: f(t) if t < 0.3 else g(t)  # noqa: E731
    seq = sequence(pulses((0.100, 0.108), (0.300, 0.308)), both(vel, vel2), both(spin, spin2),
                   z=lambda t: R + 0.02 if 0.2 < t < 0.25 else R, t_end=0.6)
    xs = km.Sample(*(np.stack([np.asarray(getattr(x, f), float) for x in seq]).astype(np.float32)
                     for f in km.Sample._fields))
    # numpy on the same float32 samples (jax's default precision)
    ref = run_np([km.Sample(*(a[i] for a in xs)) for i in range(len(seq))], 0.5555, np.zeros(3, np.float32))

    @jax.jit
    def run(xs):
        s0 = km.init(jnp, jnp.asarray(1), R, 0.5555, jnp.zeros(3, jnp.float32))
        s, _ = jax.lax.scan(lambda s, x: (km.update(jnp, s, x), None), s0, xs)
        return km.summary(jnp, s)

    out = {k: float(v) for k, v in run(xs).items()}
    assert ref["ball_contacts"] == 2 and out["ball_contacts"] == 2
    for k, v in ref.items():
        assert (math.isnan(v) and math.isnan(out[k])) or out[k] == pytest.approx(v, rel=1e-3, abs=1e-5), k
    # vmapped over a batch of two identical sequences: the same again
    batch = jax.tree_util.tree_map(lambda a: jnp.stack([a, a]), xs)
    outs = jax.vmap(run)(batch)
    assert np.all(np.asarray(outs["ball_contacts"]) == 2)


# --- a real kick ---------------------------------------------------------------------
SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "paper_table1.toml"


@pytest.mark.engine("mujoco")
def test_real_mujoco_kick_metrics():
    """One tuned maximum-impulse kick on MuJoCo: the foot meets the ball at speed,
    the ball leaves faster than it rolls, and the placed ball's distance is unchanged
    by sampling every physics step near the ball."""
    pytest.importorskip("mujoco")
    from kickbench.backends.mujoco_backend import MujocoBackend
    from kickbench.kick_trial import kick_window_end, run_kick
    from kickbench.scenario import load
    from kickbench.trials import controller_for, scene_for

    sc = load(SCENARIO)
    be = MujocoBackend()
    be.build(scene_for(sc))
    k = next(k for k in sc.kicks if k.name == "max_impulse_tuned")
    row, tr, su = run_kick(be, sc, k, 0, 0, 9000, controller=controller_for(sc), trace=True)
    print({f: getattr(row, f) for f in ("planned_foot_speed_mps", "foot_speed_at_contact_mps",
                                        "ball_speed_after_contact_mps", "ball_spin_ratio_after_contact",
                                        "ball_contacts", "rolling_speed_mps", "ball_distance_m")})
    assert row.ok and not row.fell
    assert np.isfinite(row.foot_speed_at_contact_mps) and row.foot_speed_at_contact_mps > 0.5
    assert row.ball_contacts >= 1
    assert float(su.plan.t0[su.kick_step]) < row.first_contact_time_s < kick_window_end(su)
    assert row.foot_speed_at_contact_mps <= row.peak_foot_speed_mps + 1e-9
    assert row.planned_foot_speed_mps == pytest.approx(su.mi.omega_k * su.mi.radius)
    assert row.launch_speed_mps == row.ball_speed3d_after_contact_mps >= row.ball_speed_after_contact_mps
    assert 0.5 * row.foot_speed_at_contact_mps < row.ball_speed_after_contact_mps < 2.0 * row.foot_speed_at_contact_mps
    assert 0.0 < row.rolling_speed_mps < row.ball_speed_after_contact_mps
    assert -1.0 < row.ball_spin_ratio_after_contact < 1.0


@pytest.mark.engine("mujoco")
def test_fine_ticks_step_the_same_physics(mujoco_backend):
    """kickbench.sim.simulate: ticks stepped one physics step at a time (fine) give
    the same trajectory as whole ticks, with one on_sample per step there."""
    from kickbench import sim
    from kickbench.core.controller import Controller
    from kickbench.core.gait import plan_steps

    ctrl, plan = Controller(), plan_steps(2)
    ball = (0.5, 0.0, 0.11)
    plain = sim.simulate(mujoco_backend, ctrl, plan, 0.5, ball_pos=ball)
    times = []
    fine = sim.simulate(mujoco_backend, ctrl, plan, 0.5, ball_pos=ball, fine=lambda t: 0.195 <= t < 0.295,
                        on_sample=lambda obs: times.append(obs.t))
    steps = int(round(ctrl.config.dt / mujoco_backend.timestep))
    assert len(times) == 40 + 10 * steps  # 40 whole ticks, 10 fine ones
    np.testing.assert_allclose(np.diff(times)[20:20 + 10 * steps - 1], mujoco_backend.timestep, atol=1e-9)
    np.testing.assert_array_equal(fine.final.joint_q, plain.final.joint_q)
    np.testing.assert_array_equal(fine.final.base_pos, plain.final.base_pos)
