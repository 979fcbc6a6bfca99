"""Backends by name, third-party backends through the entry point, clear
messages for engines that are not installed."""
import sys
from pathlib import Path

import pytest

from kickbench.backends.registry import BackendUnavailable, backend_info, get_backend, list_backends

PLUGINS = Path(__file__).parent / "plugins"


@pytest.fixture
def with_plugin(monkeypatch):
    monkeypatch.syspath_prepend(str(PLUGINS))
    yield
    sys.modules.pop("kickbench_example", None)


def test_mujoco_is_listed_with_its_version():
    import mujoco
    info = backend_info("mujoco")
    assert info.available and info.version == mujoco.__version__


def test_unknown_backend_names_the_known_ones():
    with pytest.raises(BackendUnavailable, match="unknown backend 'nope'.*mujoco"):
        get_backend("nope")


def test_missing_engine_is_unavailable_with_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "mujoco", None)  # as if mujoco were not installed
    sys.modules.pop("kickbench.backends.mujoco_backend", None)
    info = backend_info("mujoco")
    assert not info.available
    assert "pip install 'kickbench[mujoco]'" in info.version
    with pytest.raises(BackendUnavailable, match=r"kickbench\[mujoco\]"):
        get_backend("mujoco")
    sys.modules.pop("kickbench.backends.mujoco_backend", None)


def test_entry_point_backend_is_found_and_runs(with_plugin):
    names = {i.name: i for i in list_backends()}
    assert names["example"].available and names["example"].version.startswith("example-0.1")
    broken = names["broken"]
    # a plug-in's hint names its entry point and module, not a kickbench extra it does not have
    assert not broken.available and "kickbench[" not in broken.version
    assert "entry point 'broken'" in broken.version and "kickbench_example_missing_engine:Backend" in broken.version
    from kickbench.core.controller import Controller
    from kickbench.core.gait import plan_steps
    from kickbench.core.robot import Scene
    from kickbench.sim import simulate
    be = get_backend("example")
    be.build(Scene())
    assert be.model.opt.solver == 0  # PGS
    res = simulate(be, Controller(), plan_steps(4), 3.0)
    assert res.error is None and not res.fell


def test_cli_lists_backends(capsys):
    from kickbench.cli import main
    assert main(["backends"]) == 0
    out = capsys.readouterr().out
    assert "mujoco" in out and "available" in out
