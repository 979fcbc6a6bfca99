import numpy as np
import pytest

from kickbench.core.kinematics import center_of_mass, leg_fk, leg_ik, link_frames
from kickbench.core.robot import ADULT135, SHANK, THIGH


def test_fk_ik_round_trip():
    rng = np.random.default_rng(1)
    lo = np.array([-0.6, -0.4, -1.4, 0.05, -0.9, -0.5])
    hi = np.array([0.6, 0.4, 0.7, 2.2, 0.9, 0.5])
    for _ in range(500):
        q = rng.uniform(lo, hi)
        ankle, r_foot = leg_fk(np, q)
        q2, ok = leg_ik(np, ankle, r_foot)
        assert ok
        ankle2, r2 = leg_fk(np, q2)
        assert np.abs(ankle2 - ankle).max() < 1e-6
        assert np.abs(r2 - r_foot).max() < 1e-6
        assert np.abs(q2 - q).max() < 1e-6


def test_unreachable_target_is_flagged_and_points_at_it():
    target = np.array([0.05, 0.02, -(THIGH + SHANK) - 0.1])
    q, ok = leg_ik(np, target, np.eye(3))
    assert not ok
    assert q[3] == pytest.approx(0.0, abs=1e-9)  # straight knee
    ankle, _ = leg_fk(np, q)
    direction = target / np.linalg.norm(target)
    assert ankle / np.linalg.norm(ankle) == pytest.approx(direction, abs=1e-6)


def test_whole_body_fk_matches_mujoco():
    mujoco = pytest.importorskip("mujoco")
    from kickbench.core.mjcf import scene_mjcf
    from kickbench.core.robot import JOINT_NAMES, Scene
    m = mujoco.MjModel.from_xml_string(scene_mjcf(Scene()))
    d = mujoco.MjData(m)
    rng = np.random.default_rng(2)
    q = {n: float(rng.uniform(-0.3, 0.3)) for n in JOINT_NAMES}
    q["l_knee_pitch"] = q["r_knee_pitch"] = 0.5
    d.qpos[:3] = (0.1, -0.2, 0.8)
    for n, v in q.items():
        d.qpos[m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)]] = v
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    frames = link_frames(q, base_pos=(0.1, -0.2, 0.8))
    for link in ADULT135.links:
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, link.name)
        assert d.xpos[b] == pytest.approx(frames[link.name][0], abs=1e-9), link.name
    robot_bodies = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, l.name) for l in ADULT135.links]
    com_mj = sum(m.body_mass[b] * d.xipos[b] for b in robot_bodies) / 19.0
    assert center_of_mass(q, base_pos=(0.1, -0.2, 0.8)) == pytest.approx(com_mj, abs=1e-9)
