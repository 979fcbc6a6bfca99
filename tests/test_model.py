"""The compiled MuJoCo model equals the single description."""
import numpy as np
import pytest

from kickbench.core.robot import ADULT135, FOOT_LENGTH, FOOT_WIDTH, JOINT_NAMES, LEG_LENGTH, THIGH, SHANK, Scene, robot_height

mujoco = pytest.importorskip("mujoco")
from kickbench.core.mjcf import compile_scene  # noqa: E402
from kickbench.core.urdf import inertia_with_armature  # noqa: E402


@pytest.fixture(scope="module")
def model():
    return compile_scene(Scene())[0]


def test_description_matches_published_dimensions():
    assert ADULT135.total_mass == pytest.approx(19.0, abs=1e-9)
    assert robot_height() == pytest.approx(1.35, abs=0.005)
    assert THIGH == SHANK == pytest.approx(0.29835)
    assert LEG_LENGTH == pytest.approx(0.685, abs=0.001)  # 2 x 0.29835 + 0.055 + 0.03345
    assert (FOOT_LENGTH, FOOT_WIDTH) == (0.30, 0.17)
    assert len(JOINT_NAMES) == 20


def test_total_and_link_masses(model):
    robot_bodies = [i for i in range(model.nbody) if mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, i) not in ("world", "ball")]
    assert sum(model.body_mass[i] for i in robot_bodies) == pytest.approx(19.0, abs=1e-6)
    for link in ADULT135.links:
        b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, link.name)
        assert b >= 0, link.name
        assert model.body_mass[b] == pytest.approx(link.mass, rel=1e-7), link.name
        # Diagonal in the link frame, plus the joint's armature about its axis (core.mjcf.compile_scene).
        assert tuple(model.body_inertia[b]) == pytest.approx(inertia_with_armature(link), rel=1e-6), link.name
        assert model.body_ipos[b] == pytest.approx(np.asarray(link.com), abs=1e-9), link.name


def test_joint_limits_armature_damping(model):
    for j in ADULT135.joints:
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j.name)
        assert jid >= 0, j.name
        assert model.jnt_limited[jid]
        assert tuple(model.jnt_range[jid]) == pytest.approx((j.lower, j.upper)), j.name
        dof = model.jnt_dofadr[jid]
        assert model.dof_armature[dof] == 0.0, j.name  # held in the child link's inertia instead
        assert model.dof_damping[dof] == pytest.approx(j.damping), j.name
        assert model.dof_frictionloss[dof] == pytest.approx(j.frictionloss), j.name
        assert tuple(model.jnt_axis[jid]) == pytest.approx(j.axis), j.name


def test_ball_is_a_thin_shell(model):
    b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "ball")
    ball = Scene().ball
    assert model.body_mass[b] == pytest.approx(0.43)
    assert model.body_inertia[b] == pytest.approx([2 / 3 * 0.43 * 0.11**2] * 3)


def test_only_primitive_collision_shapes(model):
    allowed = {mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_SPHERE,
               mujoco.mjtGeom.mjGEOM_PLANE}
    assert set(int(t) for t in model.geom_type) <= set(int(a) for a in allowed)
