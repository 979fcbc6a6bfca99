"""The convergence tool (tools/convergence.py, kickbench.convergence): its statistics,
its scenario variants, and one very small real run on MuJoCo (one kick case, 1 trial
at dt and dt/4, 3 placements) whose outputs are checked for form and for real numbers."""
import json
import math
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from kickbench import convergence as cv
from kickbench.scenario import load

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper_table1.toml"


def test_offsets_are_exact_steps():
    o = cv.offsets(0.005, 0.0005)
    assert len(o) == 21 and o[0] == -0.005 and o[-1] == 0.005 and o[10] == 0.0
    assert all(math.isclose(b - a, 0.0005, abs_tol=1e-12) for a, b in zip(o, o[1:]))
    assert cv.offsets(0.001, 0.0005) == [-0.001, -0.0005, 0.0, 0.0005, 0.001]
    with pytest.raises(ValueError):
        cv.offsets(0.0012, 0.0005)


def test_step_stats():
    s = cv.step_stats([-1e-3, 0.0, 1e-3], [2.0, 2.1, 2.52])
    assert s["max_step_rel"] == pytest.approx(0.42 / 2.1)  # relative to the smaller neighbour
    assert s["max_step_between_m"] == [0.0, 1e-3]
    d = [2.0, 2.1, 2.52]
    mean = sum(d) / 3
    sd = math.sqrt(sum((x - mean) ** 2 for x in d) / 2)
    assert s["cv"] == pytest.approx(sd / mean)
    flat = cv.step_stats([0.0, 1.0, 2.0], [3.0, 3.0, 3.0])
    assert flat["max_step_rel"] == 0.0 and flat["cv"] == 0.0
    assert cv.step_stats([0.0, 1.0], [3.0, 0.0])["max_step_rel"] is None  # a miss: an infinite step
    assert cv.step_stats([0.0, 1.0], [3.0, math.nan])["max_step_rel"] is None


def test_variants_change_only_what_they_say():
    sc = load(PAPER)
    fine = cv.fine_scenario(sc, 4)
    assert fine.timestep == sc.timestep / 4 and fine.kicks == sc.kicks and fine.placements == sc.placements
    x_b, lateral, angle = cv.nominal_placement(sc)
    s = cv.sweep_scenario(sc, "x_b", 0.0015)
    assert s.placements.kind == "fixed" and s.placements.noise == 0.0 and s.kick_gait.start_jitter_s == 0.0
    assert s.placements.x_b == (x_b + 0.0015,) and s.placements.lateral == (lateral,)
    assert s.timestep == sc.timestep and s.kicks == sc.kicks
    s = cv.sweep_scenario(sc, "lateral", -0.002)
    assert s.placements.x_b == (x_b,) and s.placements.lateral == (lateral - 0.002,)
    assert sc.placements.noise > 0 and sc.kick_gait.start_jitter_s > 0  # the original is untouched
    # trial i of the timestep study is trial i of a normal run: the runner's cells and seeds
    tasks = cv.timestep_tasks(sc, "mujoco", trials=2, cases=["waveform"])
    assert sorted((t.variant, t.cell.trial) for t in tasks) == [("dt", 0), ("dt", 1), ("fine", 0), ("fine", 1)]
    with pytest.raises(ValueError):
        cv.timestep_tasks(sc, "mujoco", cases=["no_such_kick"])


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(v)


def _small_scenario(tmp_path: Path) -> Path:
    """The paper scenario's physics, robot, ball, placement and waveform kick, with a short walk
    and a short timeout (the ball is still rolling at the end: that is fine here)."""
    data = tomllib.loads(PAPER.read_text())
    kick = next(k for k in data["kick"] if k["name"] == "waveform")
    data["scenario"].update(name="convergence_test", trials=1)
    data["kick_gait"].update(steps_before=3, walk_after_s=0.5, timeout_s=5.0)
    lines = []
    for table in ("scenario", "physics", "robot", "ball", "turf", "gait", "kick_gait", "placement"):
        if table in data:
            lines.append(f"[{table}]")
            lines += [f"{k} = {_toml_value(v)}" for k, v in data[table].items()]
    lines.append("[[kick]]")
    lines += [f"{k} = {_toml_value(v)}" for k, v in kick.items()]
    path = tmp_path / "small.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.engine("mujoco")
def test_tool_small_run_on_mujoco(tmp_path):
    pytest.importorskip("mujoco")
    scenario = _small_scenario(tmp_path)
    sc = load(scenario)
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, str(ROOT / "tools" / "convergence.py"), "--scenario", str(scenario),
                           "--cases", "waveform", "--trials", "1", "--span-mm", "0.5", "--jobs", "2",
                           "--out", str(out), "--no-progress"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    res = json.loads((out / "convergence.json").read_text())

    # the timesteps, exactly, and the engines really ran at them
    assert res["timesteps"]["dt"] == sc.timestep
    assert res["timesteps"]["fine"] == sc.timestep / 4
    ts = res["timestep"]["mujoco"]
    assert list(ts) == ["waveform"]
    c = ts["waveform"]
    for side, dt in (("dt", sc.timestep), ("fine", sc.timestep / 4)):
        assert c[side]["timestep_s"] == dt and c[side]["n"] == 1 and c[side]["errors"] == 0
        (t,) = c[side]["trials"]
        assert t["engine_timestep_s"] == dt and t["trial"] == 0 and t["ok"] and t["contact"]
        assert math.isfinite(t["ball_distance_m"]) and t["ball_distance_m"] > 0.3
        assert t["sim_time_s"] > 2.0
    assert c["dt"]["trials"][0]["seed"] == c["fine"]["trials"][0]["seed"]  # same seed at both timesteps
    rel = (c["dt"]["mean_m"] - c["fine"]["mean_m"]) / c["fine"]["mean_m"]
    assert c["rel_diff"] == pytest.approx(rel)
    assert c["passed"] == (abs(rel) <= 0.05)

    # the placement sweep: 3 real, finite distances at the offsets asked for
    p = res["placement_sweep"]["mujoco"]["x_b"]["waveform"]
    assert p["offsets_m"] == [-0.0005, 0.0, 0.0005]
    assert len(p["distances_m"]) == 3 and all(math.isfinite(d) and d > 0.3 for d in p["distances_m"])
    x_b = cv.nominal_placement(sc)[0]
    assert p["ball_x_b_m"] == pytest.approx([x_b - 0.0005, x_b, x_b + 0.0005], abs=1e-12)  # the offset reached the trial
    assert all(p["contact"]) and all(p["ok"])
    assert p["max_step_rel"] == pytest.approx(cv.step_stats(p["offsets_m"], p["distances_m"])["max_step_rel"])
    assert res["engines"]["mujoco"] and res["commit"]

    md = (out / "convergence.md").read_text()
    assert "| mujoco | waveform | 1 |" in md and "## How to rerun" in md and "tools/convergence.py" in md
    assert ("**pass**" in md) or ("**FAIL**" in md)
    png = (out / "placement_sweep.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


@pytest.mark.engine("mujoco")
def test_sweep_is_deterministic_in_the_seed(tmp_path):
    """With noise and start jitter off, the trial index (seed) does not change the kick."""
    pytest.importorskip("mujoco")
    sc = load(_small_scenario(tmp_path))
    a = cv.placement_sweep(sc, "mujoco", offsets_m=[0.0], trial=0, cases=["waveform"])["waveform"]
    b = cv.placement_sweep(sc, "mujoco", offsets_m=[0.0], trial=3, cases=["waveform"])["waveform"]
    assert a["seed"] != b["seed"]
    assert a["distances_m"][0] > 0.3 and a["distances_m"] == b["distances_m"]
