"""tools/mjx_step_cost.py: each speed probe is the shipped model with exactly its one change."""
from pathlib import Path

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")
pytest.importorskip("mujoco.mjx")

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def sc_tool(load_tool):
    return load_tool("mjx_step_cost")


@pytest.fixture(scope="module")
def scene():
    from kickbench.scenario import load
    from kickbench.trials import scene_for
    return scene_for(load(REPO / "scenarios" / "placement_mjx.toml"))


def _model(tool, scene, name):
    v = next(v for v in tool.PROBES if v.name == name)
    return tool.variant_model(scene, v.options, v.opt)


def test_the_probes_change_only_what_they_name(sc_tool, scene):
    base = _model(sc_tool, scene, "shipped")
    assert base.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC and base.opt.timestep == pytest.approx(0.001)
    pyr = _model(sc_tool, scene, "pyramidal")
    assert pyr.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL and pyr.opt.iterations == base.opt.iterations
    assert _model(sc_tool, scene, "newton_2").opt.iterations == 2
    assert _model(sc_tool, scene, "ls_4").opt.ls_iterations == 4
    assert _model(sc_tool, scene, "cg_4").opt.solver == mujoco.mjtSolver.mjSOL_CG
    two = _model(sc_tool, scene, "step_2ms")
    assert two.opt.timestep == pytest.approx(0.002) and two.opt.cone == base.opt.cone
    feet = _model(sc_tool, scene, "feet_only")
    colliding = lambda m: int(np.count_nonzero(m.geom_contype | m.geom_conaffinity))  # noqa: E731
    assert colliding(feet) < colliding(base)
    # only the 2 ms probes leave the shipped 1 ms step, and only they halve the steps
    two_ms = ("step_2ms", "2ms_newton_1")
    for probe in sc_tool.PROBES:
        name, steps_factor = probe.name, probe.steps_per_sim_s
        m = _model(sc_tool, scene, name)
        assert (m.opt.timestep == pytest.approx(0.002)) == (name in two_ms) == (steps_factor == 0.5)
    both = _model(sc_tool, scene, "2ms_newton_1")
    assert both.opt.iterations == 1 and both.opt.cone == base.opt.cone


def test_the_timing_counts_the_batch_and_its_sizes(sc_tool, scene):
    import jax

    from kickbench.backends.mjx_backend import MjxBackend
    be = MjxBackend()
    be.build(scene)
    m = _model(sc_tool, scene, "shipped")
    qpos = np.tile(np.asarray(m.qpos0, np.float32), (2, 1))
    qvel = np.zeros((2, m.nv), np.float32)
    with jax.default_device(jax.devices("cpu")[0]):
        r = sc_tool.time_raw_steps(be.raw_step_fn(2), m, qpos, qvel, steps=2, repeats=1)
    assert r["finite"] and r["ncon"] > 0 and r["nefc"] >= r["ncon"]
    assert r["steps_per_s"] == pytest.approx(2 * 2 / r["run_s"])
