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
    # a plug-in's hint names the distribution that registers it (importlib.metadata), its entry
    # point and target, not a kickbench extra it does not have
    assert not broken.available and "kickbench[" not in broken.version
    assert "pip install --force-reinstall kickbench-example" in broken.version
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


def test_the_plugin_runs_the_conformance_suite_in_its_own_pytest_session():
    """kickbench.testing from a third-party package's own pytest run: the example plug-in's
    tests (tests/plugins/test_example_plugin.py: conformance_tests("example")) in a pytest
    session of their own, the plug-in on sys.path as if installed."""
    import os
    import subprocess
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(PLUGINS), *filter(None, [os.environ.get("PYTHONPATH")])]),
               MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    res = subprocess.run([sys.executable, "-m", "pytest", "-q", str(PLUGINS)], cwd=PLUGINS, env=env,
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-2000:]
    assert "23 passed" in res.stdout, res.stdout[-2000:]  # 22 conformance checks and the options test


def test_capabilities_protocols():
    from kickbench.backends.base import BatchedBackend, SettingsBackend, capabilities, is_batched
    from kickbench.backends.mjx_backend import MjxBackend
    from kickbench.backends.mujoco_backend import MujocoBackend
    mjx, mj = MjxBackend(), MujocoBackend()
    assert isinstance(mjx, BatchedBackend) and isinstance(mjx, SettingsBackend) and is_batched(MjxBackend)
    assert capabilities(mjx) == {"batched", "settings"}
    assert not isinstance(mj, BatchedBackend) and not is_batched(MujocoBackend) and capabilities(mj) == frozenset()


def test_backend_options_come_from_the_constructor(with_plugin):
    from kickbench.backends.registry import BackendOptionError, backend_option_spec, check_options
    spec = backend_option_spec("example")
    assert {k: (o.type, o.default) for k, o in spec.items()} == {"solver": (str, "PGS"), "iterations": (int, 50)}
    assert backend_option_spec("mujoco") == {} and backend_option_spec("mjx") == {}  # MjxOptions is no TOML scalar
    assert backend_option_spec("broken") is None  # cannot be imported: not checked here, refused when run
    with pytest.raises(BackendOptionError, match=r"x.toml: unknown key 'backend.example.solvr': backend 'example' "
                                                 r"takes the options solver \(a string, default 'PGS'\), iterations"):
        check_options("example", {"solvr": "CG"}, "x.toml")
    with pytest.raises(BackendOptionError, match=r"key 'backend.example.iterations' = 2.5: expected an integer"):
        check_options("example", {"iterations": 2.5})
    with pytest.raises(BackendOptionError, match="backend 'mujoco' takes no options"):
        check_options("mujoco", {"solver": "CG"})
    be = get_backend("example", {"solver": "CG", "iterations": 7})
    from kickbench.core.robot import Scene
    be.build(Scene())
    assert be.model.opt.solver == 1 and be.model.opt.iterations == 7  # CG


SCENARIO = """
[scenario]
name = "opts"
backends = ["example"]
[[walk]]
name = "stand"
duration_s = 0.5
"""


def test_scenario_backend_tables(with_plugin, tmp_path):
    from kickbench.results import content_hash
    from kickbench.scenario import ScenarioError, load
    from dataclasses import asdict
    p = tmp_path / "s.toml"
    p.write_text(SCENARIO + '[backend.example]\nsolver = "CG"\niterations = 20\n')
    sc = load(p)
    assert sc.options_for("example") == {"solver": "CG", "iterations": 20} and sc.options_for("mujoco") == {}
    p.write_text(SCENARIO)
    plain = load(p)
    assert content_hash(asdict(sc)) != content_hash(asdict(plain))  # options change rows: part of the content
    p.write_text(SCENARIO + "[backend.example]\n")  # an empty table is no option: the same content
    assert content_hash(asdict(load(p))) == content_hash(asdict(plain))
    for text, match in [('[backend.example]\nsolvr = "CG"\n', r"s.toml: unknown key 'backend.example.solvr': "
                                                                  r"backend 'example' takes the options solver"),
                        ('[backend.example]\niterations = "many"\n', r"key 'backend.example.iterations' = 'many': "
                                                                         r"expected an integer"),
                        ("[backend.mujoco]\niterations = 3\n", "backend 'mujoco' takes no options"),
                        ("[backend.nope]\nx = 1\n", r"key 'backend.nope' = \{'x': 1\}: expected a table "
                                                     r"\[backend.NAME\].*'example'"),
                        ("[backend]\nexample = 3\n", r"key 'backend.example' = 3: expected a table")]:
        p.write_text(SCENARIO + text)
        with pytest.raises(ScenarioError, match=match):
            load(p)


def test_shipped_run_keeps_its_content_hash():
    """Scenarios without [backend.<name>] tables hash as before the field existed."""
    import json
    from dataclasses import asdict
    from kickbench.results import content_hash
    from kickbench.scenario import load
    root = Path(__file__).resolve().parents[1]
    meta = json.loads((root / "reports" / "paper_table1" / "run.json").read_text())
    assert content_hash(asdict(load(root / "scenarios" / "paper_table1.toml"))) == meta["content_hash"]


def test_cli_backend_option(with_plugin, tmp_path, capsys):
    import json
    from kickbench import runner
    from kickbench.cli import main
    p = tmp_path / "s.toml"
    p.write_text(SCENARIO + '[backend.example]\nsolver = "CG"\n')
    out = tmp_path / "out"
    assert main(["run", str(p), "--jobs", "1", "--quiet", "--out", str(out), "--backend-option", "iterations=9"]) == 0
    meta = json.loads((out / "run.json").read_text())
    assert meta["scenario"]["backend_options"] == [["example", [["iterations", 9], ["solver", "CG"]]]]
    be = next(b for k, b in runner._BACKENDS.items() if k[0] == "example" and ("iterations", 9) in k[-1])
    assert be.model.opt.solver == 1 and be.model.opt.iterations == 9
    capsys.readouterr()
    for args, match in [(["example.iterations=x"], "key 'backend.example.iterations' = 'x': expected an integer"),
                        (["solver=Jacobi"], "backend 'example' refused its options .* solver must be one of"),
                        (["mujoco.x=1"], "backend 'mujoco' is not run here"),
                        (["iterations"], "expected KEY=VALUE or BACKEND.KEY=VALUE")]:
        argv = ["run", str(p), "--jobs", "1", "--quiet", "--out", str(tmp_path / "o2")]
        for a in args:
            argv += ["--backend-option", a]
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and __import__("re").search(match, err), err
        assert not (tmp_path / "o2").exists()
    argv = ["run", str(p), "--backend", "example", "--backend", "mujoco", "--jobs", "1", "--quiet",
            "--backend-option", "iterations=3"]
    assert main(argv) == 2 and "this run has the backends example, mujoco: name one" in capsys.readouterr().err
