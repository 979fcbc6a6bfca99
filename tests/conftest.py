import pytest


@pytest.fixture(scope="session")
def mujoco_backend():
    pytest.importorskip("mujoco")
    from kickbench.backends.mujoco_backend import MujocoBackend
    from kickbench.core.robot import Scene
    be = MujocoBackend()
    be.build(Scene())
    return be


@pytest.fixture(scope="session")
def load_tool():
    """A script of tools/ loaded as a module by its name (the tools are not a package)."""
    import importlib.util
    from pathlib import Path
    tools = Path(__file__).resolve().parents[1] / "tools"

    def load(name: str):
        spec = importlib.util.spec_from_file_location(name, tools / f"{name}.py")
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        return mod

    return load
