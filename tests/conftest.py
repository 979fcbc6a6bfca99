import pytest


@pytest.fixture(scope="session")
def mujoco_backend():
    pytest.importorskip("mujoco")
    from kickbench.backends.mujoco_backend import MujocoBackend
    from kickbench.core.robot import Scene
    be = MujocoBackend()
    be.build(Scene())
    return be
