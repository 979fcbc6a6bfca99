"""tools/mjx_accuracy_cost.py: the probes it runs, the scenario it gives each, and its comparison
of a probe's trials with the shipped ones."""
import dataclasses
import math
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def tool(load_tool):
    pytest.importorskip("mujoco")
    return load_tool("mjx_accuracy_cost")


def test_the_probes_are_the_speed_probes_a_kick_trial_can_carry(tool):
    names = [p.name for p in tool.PROBES]
    assert names[0] == "shipped" and "pyramidal" not in names  # a cone edit is not an MjxOptions change
    assert {"newton_1", "cg_4", "feet_only", "step_2ms", "2ms_newton_1", "newton_8"} <= set(names)


def test_a_probe_scenario_sets_the_physics_step_and_the_end_time(tool):
    from kickbench.scenario import load
    sc = load(REPO / "scenarios" / "paper_table1.toml")
    by_name = {p.name: p for p in tool.PROBES}
    two = tool.probe_scenario(sc, by_name["2ms_newton_1"], 12.0)
    assert two.timestep == pytest.approx(0.002) and two.kick_gait.timeout_s == 12.0
    assert tool.probe_scenario(sc, by_name["newton_1"], 12.0).timestep == sc.timestep == pytest.approx(0.001)
    assert dataclasses.replace(two, timestep=sc.timestep, kick_gait=sc.kick_gait) == sc  # nothing else changes


def test_compare_pairs_the_same_trials(tool):
    base = [(3.0, False, True, ""), (3.2, False, True, ""), (3.4, False, True, "")]
    probe = [(2.5, True, True, ""), (3.3, False, False, ""), (math.nan, False, False, "diverged: x")]
    r = tool.compare(base, probe)
    # the diverged trial drops out of the paired means: (2.5 + 3.3) / 2 - (3.0 + 3.2) / 2
    assert r["diff_of_means"] == pytest.approx(-0.2)
    assert r["rel_diff"] == pytest.approx(-0.2 / 3.1)
    assert r["paired_max_abs"] == pytest.approx(0.5) and r["paired_median_abs"] == pytest.approx(0.3)
    assert (r["falls"], r["misses"], r["errors"], r["first_error"]) == (1, 1, 1, "diverged: x")  # an error is no miss
    assert r["n"] == 3 and r["se"] > 0


def test_the_paper_robot_diverges_at_the_2ms_step(tool):
    """Why the 2 ms probes fail on paper_table1 (docs/mjx.md): CPU MuJoCo, too, diverges in the
    first 20 ms on the parallel-leg robot at a 2 ms step, and runs at the shipped 1 ms."""
    from kickbench import runner
    from kickbench.scenario import load
    sc = load(REPO / "scenarios" / "paper_table1.toml")
    cell = runner.Cell("mujoco", "max_impulse", 0, 0)
    short = dataclasses.replace(sc.kick_gait, timeout_s=0.2)
    ok = runner.run_cell(dataclasses.replace(sc, kick_gait=short), cell)
    bad = runner.run_cell(dataclasses.replace(sc, timestep=0.002, kick_gait=short), cell)
    assert ok.ok and not ok.error
    assert not bad.ok and bad.error.startswith("diverged:")


def test_render_recomputes_the_comparisons_from_the_stored_trials(tool):
    base = {"kick": [[3.0, False, True, ""], [3.2, False, True, ""]]}
    bad = {"kick": [[float("nan"), False, False, "diverged: ankle"], [float("nan"), False, False, "diverged: ankle"]]}
    probe = {"kick": [[3.3, False, True, ""], [3.5, True, True, ""]]}
    rec = lambda name, trials: dict(name=name, gives_up=f"{name} costs", wall_s=1.0, trials=trials)  # noqa: E731
    out = dict(commit="abc", device="cpu", jax="0", mujoco="0", scenario="s.toml", trials=2, placements=None,
               timeout_s=16.0, probes=[rec("shipped", base), rec("newton_1", probe), rec("step_2ms", bad),
                                      dict(name="cg_4", gives_up="cg costs", error="RuntimeError: boom")])
    text = tool.render(out)
    assert "vs shipped +0.300 m (+9.7 %" in text and "falls 1/2" in text
    assert "errors 2" in text and "first error: diverged: ankle" in text and "cg_4         FAILED: RuntimeError: boom" in text
    step_line = next(line for line in text.splitlines() if "errors 2" in line)
    assert "vs shipped" not in step_line  # every trial diverged: nothing to compare
    assert "step_2ms     step_2ms costs" in text


def test_a_failed_shipped_run_stops_the_tool_with_its_error_kept(tool, monkeypatch, tmp_path):
    pytest.importorskip("jax")
    ran = []

    def fail(sc, probe, *args):
        ran.append(probe.name)
        raise RuntimeError("no device")

    monkeypatch.setattr(tool, "run_probe", fail)
    out = tmp_path / "r.json"
    assert tool.main(["--variants", "newton_1", "--json", str(out)]) == 1
    assert ran == ["shipped"]  # nothing to compare the probes with: none runs
    import json
    rec = json.loads(out.read_text())["probes"]
    assert [r["name"] for r in rec] == ["shipped"] and rec[0]["error"] == "RuntimeError: no device"
    assert "shipped      FAILED: RuntimeError: no device" in out.with_suffix(".txt").read_text()
