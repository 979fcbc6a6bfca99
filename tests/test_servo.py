"""The shared servo model: saturation, the torque-speed envelope, and a real
joint's step response in MuJoCo under it."""
import numpy as np
import pytest

from kickbench.core.robot import NO_LOAD_SPEED, STALL_TORQUE, Scene, JOINT_NAMES
from kickbench.core.servo import servo_params, servo_torque, torque_limits


def test_torque_saturates_at_stall_and_vanishes_at_no_load_speed():
    big_error = servo_torque(np, np.array([10.0]), np.zeros(1), np.zeros(1), np.array([100.0]), np.array([1.0]),
                             np.array([STALL_TORQUE]), np.array([NO_LOAD_SPEED]))
    assert big_error[0] == pytest.approx(STALL_TORQUE)
    lo, hi = torque_limits(np, np.array([NO_LOAD_SPEED / 2, NO_LOAD_SPEED, 2 * NO_LOAD_SPEED, -NO_LOAD_SPEED / 2]),
                           STALL_TORQUE, NO_LOAD_SPEED)
    # beyond no-load (2 x) the back-EMF brakes: even full forward command gives -stall
    assert hi == pytest.approx([STALL_TORQUE / 2, 0.0, -STALL_TORQUE, STALL_TORQUE])
    assert lo == pytest.approx([-STALL_TORQUE, -STALL_TORQUE, -STALL_TORQUE, -STALL_TORQUE / 2])
    lo, hi = torque_limits(np, np.array([1.5 * NO_LOAD_SPEED, -1.5 * NO_LOAD_SPEED]), STALL_TORQUE, NO_LOAD_SPEED)
    assert hi == pytest.approx([-STALL_TORQUE / 2, STALL_TORQUE]) and lo == pytest.approx([-STALL_TORQUE, STALL_TORQUE / 2])
    assert np.all(lo <= hi)
    # Braking (torque against the motion) keeps the full stall torque.
    brake = servo_torque(np, np.array([-10.0]), np.zeros(1), np.array([NO_LOAD_SPEED]), np.array([100.0]),
                         np.array([1.0]), np.array([STALL_TORQUE]), np.array([NO_LOAD_SPEED]))
    assert brake[0] == pytest.approx(-STALL_TORQUE)


def test_double_servo_joints_get_double_torque():
    sp = servo_params()
    knee = JOINT_NAMES.index("l_knee_pitch")
    yaw = JOINT_NAMES.index("l_hip_yaw")
    assert sp.stall[knee] == pytest.approx(2 * STALL_TORQUE)
    assert sp.stall[yaw] == pytest.approx(STALL_TORQUE)


def test_knee_step_response_in_mujoco():
    mujoco = pytest.importorskip("mujoco")
    from kickbench.core.mjcf import compile_scene
    m = compile_scene(Scene(), fixed_base=True)[0]
    d = mujoco.MjData(m)
    sp = servo_params()
    dof = np.array([m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)] for n in JOINT_NAMES])
    qadr = np.array([m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)] for n in JOINT_NAMES])
    k = JOINT_NAMES.index("l_knee_pitch")
    q_ref = np.zeros(20)
    q_ref[k] = 1.2
    taus, speeds, qs = [], [], []
    for _ in range(int(1.0 / m.opt.timestep)):
        tau = servo_torque(np, q_ref, d.qpos[qadr], d.qvel[dof], *sp.as_tuple())
        d.qfrc_applied[dof] = tau
        mujoco.mj_step(m, d)
        taus.append(tau[k]); speeds.append(d.qvel[dof[k]]); qs.append(d.qpos[qadr[k]])
    taus, speeds, qs = map(np.asarray, (taus, speeds, qs))
    assert taus[0] == pytest.approx(sp.stall[k])  # starts saturated
    assert speeds.max() <= NO_LOAD_SPEED + 1e-6  # never beyond the no-load speed
    assert speeds.max() > 0.8 * NO_LOAD_SPEED  # but gets close on a long move
    t_90 = np.argmax(qs >= 0.9 * 1.2) * m.opt.timestep
    assert 1.08 / NO_LOAD_SPEED < t_90 < 0.6  # speed-limited, yet fast
    assert qs[-1] == pytest.approx(1.2, abs=0.02)  # settles (gravity on the shank is small)


def test_parallel_leg_actuators_get_their_servo_counts():
    """adult135_pk (core/robot.py): thigh and shank 4 servos, hip roll and ankle roll 2,
    hip yaw 1 (13 per leg); the foot parallelogram is a linkage with no torque limit."""
    from kickbench.core.robot import ADULT135_PK, PK_SERVOS
    sp = servo_params(ADULT135_PK)
    for p in "lr":
        for a in ("hip_yaw", "hip_roll", "thigh_pitch", "shank_pitch", "ankle_roll"):
            assert sp.stall[sp.names.index(f"{p}_{a}")] == pytest.approx(PK_SERVOS[a] * STALL_TORQUE)
        link = sp.names.index(f"{p}_foot_pitch")
        assert np.isinf(sp.stall[link]) and sp.ref_map[link].sum() == 0.0
    assert sum(PK_SERVOS.values()) == 13


def test_a_back_driven_joint_cannot_free_wheel_past_no_load():
    """A joint pushed by an external torque (here gravity-free, a constant 5 N m along
    the motion) with its servo commanding full speed the same way settles where the motor's
    braking balances the push: below 1.4 x no-load, not free-wheeling (which the old
    envelope, clipped at zero torque beyond no-load, allowed)."""
    from kickbench.core.robot import ARMATURE_PER_SERVO
    inertia, push, dt = 0.05 + ARMATURE_PER_SERVO, 5.0, 1e-4
    qd = 0.0
    for _ in range(int(2.0 / dt)):
        lo, hi = torque_limits(np, np.array([qd]), STALL_TORQUE, NO_LOAD_SPEED)
        tau = float(np.clip(1e6, lo[0], hi[0]))  # the servo asks for more speed than it can give
        qd += (tau + push) / inertia * dt
    # steady state: stall (1 - r) + push = 0  ->  r = 1 + push / stall
    assert qd / NO_LOAD_SPEED == pytest.approx(1.0 + push / STALL_TORQUE, rel=1e-3)


@pytest.mark.parametrize("robot_name", ["adult135", "adult135_pk"])
@pytest.mark.parametrize("feedforward", [False, True])
def test_servo_hold_gives_joint_torque(robot_name, feedforward):
    """ServoHold (the CPU backends' inner loop) against the servo model's definition,
    joint_torque, over random references and states reaching beyond no-load speed and
    past the stall torque, so every branch of the envelope is taken."""
    from kickbench.core.robot import robot_by_name
    from kickbench.core.servo import ServoHold, actuator_torque, joint_torque
    sp = servo_params(robot_by_name(robot_name))
    rng = np.random.default_rng(7)
    on_line = braking = 0
    for _ in range(200):
        q_ref, q = rng.normal(0.0, 0.5, (2, 20))
        qd = rng.normal(0.0, 1.5 * NO_LOAD_SPEED, 20)
        qd_ref, tau_ff = (rng.normal(0.0, 2.0, 20), rng.normal(0.0, 5.0, 20)) if feedforward else (None, None)
        want = joint_torque(np, q_ref, q, qd, sp, qd_ref, tau_ff)
        got = ServoHold(sp, q_ref, qd_ref, tau_ff).torque(q, qd)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-9)
        A = np.eye(20) if sp.A is None else sp.A
        ref_map, ref_offset = (A, np.zeros(20)) if sp.A is None else (sp.ref_map, sp.ref_offset)
        tau_a = actuator_torque(np, q_ref, q, qd, *sp.as_tuple(), A, ref_map, ref_offset, qd_ref, tau_ff)
        lo, hi = torque_limits(np, A @ qd, sp.stall, sp.no_load)
        motor = np.isfinite(sp.stall)
        on_line += int(np.sum(motor & ((np.isclose(tau_a, hi) & (hi < sp.stall)) | (np.isclose(tau_a, lo) & (lo > -sp.stall)))))
        braking += int(np.sum(motor & (hi < 0)))
    assert on_line > 100 and braking > 100  # the sloped envelope and the braking branch both bound torques


def test_servo_hold_reuses_the_reference():
    """One ServoHold serves many steps: its torque depends only on the state it is given."""
    from kickbench.core.servo import ServoHold
    sp = servo_params()
    hold = ServoHold(sp, np.full(20, 0.2))
    a = hold.torque(np.zeros(20), np.zeros(20))
    hold.torque(np.ones(20), np.full(20, 3.0))
    np.testing.assert_array_equal(hold.torque(np.zeros(20), np.zeros(20)), a)
