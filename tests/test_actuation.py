"""Leg actuation as built (core/robot.py adult135_pk, core/servo.py in actuator space).

(a) virtual work: the map theta = A q against the actuator angles measured on the
    link frames (numerical differentiation), joint torques A^T tau_a, power;
(b) the serial robot: the servo torques are bit-identical to the per-joint formula;
(c) a pure hip swing gets the thigh's and the shank's torque;
(d) adult135_pk stands and walks in place on every engine that imports;
(e) a kick on MuJoCo; (f) MJX's physics step gives the numpy servo torques.
"""
from __future__ import annotations

import re

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from kickbench.backends.base import ResetState
from kickbench.backends.registry import backend_info, get_backend
from kickbench.core.controller import Controller, ControllerConfig, Feedback
from kickbench.core.gait import plan_steps
from kickbench.core.kinematics import link_frames
from kickbench.core.robot import (ADULT135, ADULT135_PK, JOINT_NAMES, LEG_JOINTS, N_JOINTS, NO_LOAD_SPEED, PK_SERVOS,
                                  ROBOT_NAMES, STALL_TORQUE, Scene, actuator_map, build_adult135_pk,
                                  leg_servo_count, robot_by_name)
from kickbench.core.servo import (LEG_KP, actuator_torque, hip_swing_torque, joint_torque, servo_params,
                                  servo_torque)
from kickbench.sim import simulate
from kickbench.trials import controller_for, feedback_for

PK = ADULT135_PK
RNG = np.random.default_rng(20240610)
SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "paper_table1.toml"

# Each actuator's angle, as the mechanism defines it: the pitch (or roll/yaw) of the link it
# turns relative to the body it sits on. The thigh actuator turns the thigh on the hip-roll
# link; the shank actuator sits on the knee body, which the thigh parallelogram keeps
# parallel to the hip-roll link, so it measures the shank's pitch relative to the hip-roll
# link; the foot parallelogram holds the ankle link's pitch relative to the hip-roll link.
_GEOMETRY = {
    "hip_yaw": ("trunk", "hip_yaw_link", "z"), "hip_roll": ("hip_yaw_link", "hip_roll_link", "x"),
    "thigh_pitch": ("hip_roll_link", "thigh", "y"), "shank_pitch": ("hip_roll_link", "shank", "y"),
    "foot_pitch": ("hip_roll_link", "ankle_link", "y"), "ankle_roll": ("ankle_link", "foot", "x"),
}


def _angle(r: np.ndarray, axis: str) -> float:
    """The angle of a rotation about one axis (r is that rotation up to round-off)."""
    if axis == "x":
        return float(np.arctan2(r[2, 1], r[1, 1]))
    if axis == "y":
        return float(np.arctan2(r[0, 2], r[0, 0]))
    return float(np.arctan2(r[1, 0], r[0, 0]))


def measured_actuator_angles(q: np.ndarray) -> np.ndarray:
    """theta_a(q) from the link frames (core.kinematics.link_frames), adult135_pk's actuator order."""
    fr = link_frames(dict(zip(JOINT_NAMES, q)))
    out = []
    for a in PK.actuators:
        p, kind = a.name[:2], a.name[2:]
        if p in ("l_", "r_") and kind in _GEOMETRY:
            base, link, axis = _GEOMETRY[kind]
            base = base if base == "trunk" else p + base
            rel = fr[base][1].T @ fr[p + link][1]
        else:  # arms and head: the joint itself
            link = next(l for l in PK.links if l.joint is not None and l.joint.name == a.name)
            rel = fr[link.parent][1].T @ fr[link.name][1]
            axis = "xyz"[int(np.argmax(np.abs(link.joint.axis)))]
        out.append(_angle(rel, axis))
    return np.array(out)


def _random_state(scale=0.5):
    return RNG.uniform(-scale, scale, N_JOINTS), RNG.uniform(-3.0, 3.0, N_JOINTS)


# -- (a) virtual work ------------------------------------------------------------------
def test_actuator_map_is_the_mechanism_and_virtual_work_holds():
    A = actuator_map(PK)
    eps = 1e-6
    for _ in range(5):
        q, qd = _random_state()
        # A against the numerical derivative of the measured actuator angles
        J = np.stack([(measured_actuator_angles(q + eps * e) - measured_actuator_angles(q - eps * e)) / (2 * eps)
                      for e in np.eye(N_JOINTS)], axis=1)
        np.testing.assert_allclose(J, A, atol=1e-7)
        np.testing.assert_allclose(measured_actuator_angles(q), A @ q, atol=1e-9)  # linear: theta = A q
        tau_a = RNG.uniform(-50.0, 50.0, N_JOINTS)
        np.testing.assert_allclose(A.T @ tau_a, J.T @ tau_a, atol=1e-5)
        # the servo's own output: joint torques = A^T (actuator torques), power conserved
        sp = servo_params(PK)
        q_ref = q + RNG.uniform(-0.2, 0.2, N_JOINTS)
        ta = actuator_torque(np, q_ref, q, qd, *sp.as_tuple(), *sp.map_tuple())
        tq = joint_torque(np, q_ref, q, qd, sp)
        np.testing.assert_allclose(tq, J.T @ ta, rtol=1e-6, atol=1e-6)
        assert float(tq @ qd) == pytest.approx(float(ta @ (A @ qd)), rel=1e-9, abs=1e-9)


def test_pk_map_as_in_nimbro():
    """robotPKinterface.cpp: thigh = hip pitch, shank = hip pitch + knee, ankle pitch =
    -shank (foot parallel); ankle roll, hip yaw and roll as they are; torques on the
    joints by virtual work: hip = thigh + shank (+ linkage), knee = shank (+ linkage)."""
    A = actuator_map(PK)
    for p in "lr":
        i = {j: JOINT_NAMES.index(f"{p}_{j}") for j in LEG_JOINTS}
        row = {a.name: k for k, a in enumerate(PK.actuators)}
        assert A[row[f"{p}_thigh_pitch"]].tolist() == np.eye(N_JOINTS)[i["hip_pitch"]].tolist()
        np.testing.assert_array_equal(A[row[f"{p}_shank_pitch"]], np.eye(N_JOINTS)[[i["hip_pitch"], i["knee_pitch"]]].sum(0))
        np.testing.assert_array_equal(A[row[f"{p}_foot_pitch"]],
                                      np.eye(N_JOINTS)[[i["hip_pitch"], i["knee_pitch"], i["ankle_pitch"]]].sum(0))
        for j in ("hip_yaw", "hip_roll", "ankle_roll"):
            np.testing.assert_array_equal(A[row[f"{p}_{j}"]], np.eye(N_JOINTS)[i[j]])
    assert np.linalg.det(A) == pytest.approx(1.0)
    # 13 servos per leg (the bill of materials), 10 on the serial model
    assert leg_servo_count(PK, "left") == leg_servo_count(PK, "right") == 13
    assert leg_servo_count(ADULT135) == 10
    assert sum(a.servos for a in PK.actuators) == 34  # + 3 per arm, 2 in the head


def test_registry():
    assert ROBOT_NAMES[0] == "adult135" and "adult135_pk" in ROBOT_NAMES
    assert robot_by_name("adult135") is ADULT135
    assert robot_by_name("adult135_pk") is PK
    # the same links: only the rotors each joint carries (servos, gear) differ
    for a, b in zip(PK.links, ADULT135.links, strict=True):
        assert dataclasses.replace(a, joint=None) == dataclasses.replace(b, joint=None)
        if a.joint is not None:
            assert dataclasses.replace(a.joint, servos=0, gear=1.0) == dataclasses.replace(b.joint, servos=0, gear=1.0)
    with pytest.raises(KeyError, match="adult135, adult135_pk"):
        robot_by_name("nimbro")


# -- (b) the serial robot is unchanged ---------------------------------------------------
def _old_servo(q_ref, q, qd):
    """The per-joint servo before actuator space (core/servo.py at the time): kp, kd and
    stall times Joint.servos, written out by hand (with today's envelope, which brakes
    beyond the no-load speed)."""
    kp, kd, st = [], [], []
    for j in ADULT135.joints:
        leg = j.name[:2] in ("l_", "r_") and any(k in j.name for k in ("hip", "knee", "ankle"))
        kp.append((300.0 if leg else 20.0) * j.servos)
        kd.append((6.0 if leg else 0.5) * j.servos)
        st.append(STALL_TORQUE * j.servos)
    kp, kd, st = (np.asarray(v, float) for v in (kp, kd, st))
    nl = np.full(N_JOINTS, NO_LOAD_SPEED)
    r = qd / nl
    upper = st * np.minimum(np.maximum(1.0 - r, -1.0), 1.0)
    lower = -st * np.minimum(np.maximum(1.0 + r, -1.0), 1.0)
    return np.minimum(np.maximum(kp * (q_ref - q) - kd * qd, lower), upper)


def test_serial_servo_is_bit_identical():
    sp = servo_params(ADULT135)
    assert sp.A is None
    for _ in range(200):
        q, qd = _random_state(1.0)
        qd = qd * 2.0  # through the envelope's corners
        q_ref = q + RNG.uniform(-1.0, 1.0, N_JOINTS)
        old = _old_servo(q_ref, q, qd)
        assert np.array_equal(joint_torque(np, q_ref, q, qd, sp), old)
        assert np.array_equal(servo_torque(np, q_ref, q, qd, *sp.as_tuple()), old)


def test_serial_run_servo_matches_the_formula_on_mujoco():
    """MuJoCo's inlined run_servo and Backend.run_servo (both core.servo.ServoHold) are
    bit-identical to each other, and within rounding of a hand loop with the old formula
    (ServoHold evaluates the same envelope in a rearranged, cheaper order)."""
    pytest.importorskip("mujoco")
    from kickbench.backends.base import Backend
    from kickbench.backends.mujoco_backend import MujocoBackend
    q0 = Controller().standing_pose()
    q_ref = q0 + RNG.uniform(-0.3, 0.3, N_JOINTS)
    state = ResetState(base_pos=np.array([0.0, 0.0, 2.0]), base_quat=np.array([1.0, 0, 0, 0]), joint_q=q0,
                       ball_pos=np.array([3.0, 0.0, 0.11]))
    runs = []
    for how in ("inlined", "base", "old"):
        be = MujocoBackend()
        be.build(Scene())
        be.reset(state)
        if how == "inlined":
            be.run_servo(q_ref, servo_params(), 200)
        elif how == "base":
            Backend.run_servo(be, q_ref, servo_params(), 200)
        else:
            for _ in range(200):
                q, qd = be.joint_state()
                be.step(_old_servo(q_ref, q, qd), *be.turf_wrench())
        runs.append(be.joint_state())
    assert np.array_equal(runs[0][0], runs[1][0]) and np.array_equal(runs[0][1], runs[1][1])
    for q, qd in runs[:2]:
        np.testing.assert_allclose(q, runs[2][0], rtol=0, atol=1e-10)
        np.testing.assert_allclose(qd, runs[2][1], rtol=0, atol=1e-8)
    assert np.abs(runs[2][1]).max() > 0.1  # the servo did move the joints


# -- (c) the hip swing gets thigh + shank ------------------------------------------------
def test_hip_swing_torque_from_the_allocation():
    n_t, n_s = PK_SERVOS["thigh_pitch"], PK_SERVOS["shank_pitch"]
    n_serial = ADULT135.joint("r_hip_pitch").servos
    for w in (0.0, 1.0, 2.5, NO_LOAD_SPEED, 5.0):
        line = STALL_TORQUE * max(0.0, 1.0 - w / NO_LOAD_SPEED)
        assert hip_swing_torque(PK, w) == pytest.approx((n_t + n_s) * line)
        assert hip_swing_torque(PK, -w) == pytest.approx((n_t + n_s) * line)
        assert hip_swing_torque(ADULT135, w) == pytest.approx(n_serial * line)
    assert hip_swing_torque(PK, 1.0) / hip_swing_torque(ADULT135, 1.0) == pytest.approx((n_t + n_s) / n_serial)
    # at the same servo count per actuator, the parallel leg doubles the hip's torque
    same = build_adult135_pk(servos={"thigh_pitch": n_serial, "shank_pitch": n_serial})
    assert hip_swing_torque(same, 1.0) / hip_swing_torque(ADULT135, 1.0) == pytest.approx(2.0)
    # a gear scales the torque and divides the speed
    geared = build_adult135_pk(gears={"thigh_pitch": 2.0})
    assert hip_swing_torque(geared, 0.0) == pytest.approx((2 * n_t + n_s) * STALL_TORQUE)


def test_hip_swing_in_mujoco_gets_both_actuators():
    """Fixed base, a large forward hip-pitch step: the servo puts thigh + shank stall on the
    hip (the shank's on the knee, which holds), and the leg swings faster than on the
    serial robot."""
    mujoco = pytest.importorskip("mujoco")
    from kickbench.core.mjcf import compile_scene
    hip, knee = JOINT_NAMES.index("r_hip_pitch"), JOINT_NAMES.index("r_knee_pitch")
    out = {}
    for robot in (ADULT135, PK):
        m = compile_scene(Scene(robot=robot), fixed_base=True)[0]
        d = mujoco.MjData(m)
        ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in JOINT_NAMES]
        qa, da = np.array([m.jnt_qposadr[i] for i in ids]), np.array([m.jnt_dofadr[i] for i in ids])
        sp = servo_params(robot)
        q_ref = np.zeros(N_JOINTS)
        q_ref[hip] = -1.5  # the serial ankle holds its angle; the linkage holds the foot parallel to the hip
        taus, qs = [], []
        for _ in range(400):
            tau = joint_torque(np, q_ref, d.qpos[qa], d.qvel[da], sp)
            d.qfrc_applied[da] = tau
            mujoco.mj_step(m, d)
            taus.append(tau.copy())
            qs.append(d.qpos[qa].copy())
        out[robot.name] = (np.array(taus), np.array(qs))
    n_t, n_s = PK_SERVOS["thigh_pitch"], PK_SERVOS["shank_pitch"]
    tau_pk, q_pk = out["adult135_pk"]
    tau_se, q_se = out["adult135"]
    assert tau_pk[0, hip] == pytest.approx(-(n_t + n_s) * STALL_TORQUE)
    assert tau_se[0, hip] == pytest.approx(-ADULT135.joint("r_hip_pitch").servos * STALL_TORQUE)
    assert np.abs(q_pk[:, knee]).max() < 0.05  # the knee holds: a pure hip swing
    t_04 = lambda q: int(np.argmax(q[:, hip] < -0.4))  # noqa: E731
    print(f"hip swing to -0.4 rad: {t_04(q_pk)} ms (adult135_pk), {t_04(q_se)} ms (adult135)")
    assert 0 < t_04(q_pk) < 0.75 * t_04(q_se)  # (speed-limited at 3.87 rad/s, so not 1/sqrt(4))


# -- (d) standing and walking on every engine ---------------------------------------------
ENGINES = ("mujoco", "pybullet", "dart")
_built = {}


@pytest.fixture(params=[pytest.param(n, marks=pytest.mark.engine(n)) for n in ENGINES])
def pk_backend(request):
    info = backend_info(request.param)
    if not info.available:
        pytest.skip(f"{request.param}: {info.version}")
    if request.param not in _built:
        b = get_backend(request.param)
        b.build(Scene(robot=PK))
        _built[request.param] = b
    return _built[request.param]


def _pk_controller() -> Controller:
    return Controller(ControllerConfig(feedback=feedback_for(PK)), robot=PK)


def test_pk_stands_still(pk_backend):
    res = simulate(pk_backend, _pk_controller(), plan_steps(0), 5.0, record=True)
    assert res.error is None, res.error
    assert not res.fell
    assert res.final.foot_contact.all()
    assert np.linalg.norm(res.final.base_pos[:2] - res.start.base_pos[:2]) < 0.05
    gyro = res.recording.arrays()["gyro"][100:]
    assert np.sqrt((gyro ** 2).mean()) < 0.05  # quiet (unscaled feedback: 1.6 rad/s rms on MuJoCo)
    fp = res.recording.arrays()["joint_q"]
    i = [JOINT_NAMES.index(f"l_{j}") for j in ("hip_pitch", "knee_pitch", "ankle_pitch")]
    assert np.abs(fp[:, i].sum(axis=1)).max() < 0.03  # the parallelogram holds the foot parallel to the hip


def test_pk_walks_in_place(pk_backend):
    res = simulate(pk_backend, _pk_controller(), plan_steps(24), 10.0)
    assert res.error is None, res.error
    assert not res.fell, f"fell at {res.fall_time}"
    assert res.final.base_pos[2] > 0.6
    assert np.linalg.norm(res.final.base_pos[:2] - res.start.base_pos[:2]) < 0.3


def test_controller_for_uses_the_scenario_robot():
    from kickbench.scenario import load
    sc = dataclasses.replace(load(SCENARIO), robot="adult135_pk")
    c = controller_for(sc)
    assert c.robot is PK and c.config.feedback == feedback_for(PK)
    assert feedback_for(ADULT135) == Feedback()
    assert feedback_for(PK).hip_pitch_rate == pytest.approx(Feedback().hip_pitch_rate * 2 / (PK_SERVOS["thigh_pitch"]
                                                                                       + PK_SERVOS["shank_pitch"]))
    sp = servo_params(PK)
    assert sp.kp[JOINT_NAMES.index("l_hip_pitch")] == LEG_KP * PK_SERVOS["thigh_pitch"]  # actuator order = joint order


def test_scenario_robot_key(tmp_path):
    from kickbench.scenario import ScenarioError, load
    from kickbench.trials import scene_for
    text = SCENARIO.read_text().replace('[robot]\nname = "adult135_pk"\n', "")
    # the tuned kick's explicit alpha_scale is adult135_pk's (4x the serial hip's tau_h): on the
    # serial robot its swing would leave the hip's range, which the parser refuses; drop it
    text = re.sub(r'\[\[kick\]\]\nname = "max_impulse_tuned".*?(?=\n\[|\Z)', "", text, flags=re.S)
    assert 'max_impulse_tuned' not in text
    p0 = tmp_path / "serial.toml"
    p0.write_text(text)
    assert load(p0).robot == "adult135" and load(SCENARIO).robot == "adult135_pk"
    p = tmp_path / "pk.toml"
    p.write_text(text + '\n[robot]\nname = "adult135_pk"\n')
    assert scene_for(load(p)).robot is PK
    p.write_text(text + '\n[robot]\nname = "op3"\n')
    with pytest.raises(ScenarioError, match=r"pk.toml: key 'robot.name' = 'op3'.*adult135_pk"):
        load(p)
    p.write_text(text + '\n[robot]\nnam = "adult135"\n')
    with pytest.raises(ScenarioError, match="unknown key 'robot.nam'"):
        load(p)


# -- (e) a kick -----------------------------------------------------------------------------
def test_pk_kick_on_mujoco():
    pytest.importorskip("mujoco")
    from kickbench.backends.mujoco_backend import MujocoBackend
    from kickbench.kick_trial import run_kick
    from kickbench.runner import trial_seed
    from kickbench.scenario import load
    from kickbench.trials import scene_for
    sc = dataclasses.replace(load(SCENARIO), robot="adult135_pk")
    be = MujocoBackend()
    be.build(scene_for(sc))
    names = [w.name for w in sc.walks] + [k.name for k in sc.kicks]
    k = next(k for k in sc.kicks if k.name == "max_impulse")
    row = run_kick(be, sc, k, 0, 0, trial_seed(sc, names.index(k.name), 0, 0), controller=controller_for(sc))
    print(f"adult135_pk {k.name}: {row.ball_distance_m:.2f} m, foot {row.foot_speed_at_contact_mps:.2f} m/s at "
          f"contact, kick step {row.kick_step_hz:.3f} Hz")
    assert row.ok, row.error
    assert not row.fell and row.contact
    assert row.ball_distance_m > 0.8


# -- (f) MJX ----------------------------------------------------------------------------------
@pytest.mark.engine("mjx")
def test_mjx_servo_torques_match_numpy():
    jax = pytest.importorskip("jax")
    pytest.importorskip("mujoco.mjx")
    from kickbench.backends.mjx_backend import MjxBackend, MjxOptions
    mb = MjxBackend(MjxOptions(), device=jax.devices("cpu")[0])
    mb.build(Scene(robot=PK))
    sp = servo_params(PK)
    step = jax.jit(mb._physics_step_fn(sp))
    q0 = Controller(robot=PK).standing_pose()
    d0 = mb.dx0
    for _ in range(3):
        q = (q0 + RNG.uniform(-0.2, 0.2, N_JOINTS)).astype(mb.float_dtype)
        qd = RNG.uniform(-2.0, 2.0, N_JOINTS).astype(mb.float_dtype)
        q_ref = (q + RNG.uniform(-0.3, 0.3, N_JOINTS)).astype(mb.float_dtype)
        mm = mb.mjx_model
        d = d0.replace(qpos=d0.qpos.at[mm.qadr].set(q), qvel=d0.qvel.at[mm.dadr].set(qd))
        d1 = step(mb.mx, d, q_ref)[0]
        got = np.asarray(d1.qfrc_applied)[mm.dadr]
        want = joint_torque(np, q_ref.astype(float), q.astype(float), qd.astype(float), sp)
        np.testing.assert_allclose(got, want, rtol=2e-4, atol=2e-3 * np.abs(want).max())


# -- feed-forward (optional; off unless passed) ------------------------------------------------
def test_feedforward_velocity_and_torque():
    for robot in (ADULT135, PK):
        sp = servo_params(robot)
        q, qd = _random_state(0.3)
        qd = 0.2 * qd  # inside the envelope
        for p in "lr":  # the feet parallel to the hips: where adult135_pk's linkage holds them
            h, k, a = (JOINT_NAMES.index(f"{p}_{j}") for j in ("hip_pitch", "knee_pitch", "ankle_pitch"))
            q[a] = -(q[h] + q[k])
        # no feed-forward: the plain servo (bit-identical for the serial robot)
        assert np.array_equal(joint_torque(np, q, q, qd, sp, None, None), joint_torque(np, q, q, qd, sp))
        # tracking the reference's velocity: the velocity term cancels the damping (motors)
        tau = joint_torque(np, q, q, qd, sp, qd_ref=qd)
        motors = np.isfinite(sp.stall)
        A = actuator_map(robot)
        np.testing.assert_allclose((np.linalg.pinv(A.T) @ tau)[motors], 0.0, atol=1e-9)
        # a torque feed-forward inside the envelope reaches the joints unchanged
        t_ff = RNG.uniform(-5.0, 5.0, N_JOINTS)
        np.testing.assert_allclose(joint_torque(np, q, q, np.zeros(N_JOINTS), sp, tau_ff=t_ff), t_ff, atol=1e-9)
