"""The matrix runner: resume after a kill, rows for diverged trials, determinism,
and randomization that does not depend on the backend."""
import csv
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from kickbench import runner
from kickbench.results import TrialRow, append_row, read_rows
from kickbench.scenario import load

TIMING = {"wall_time_s", "real_time_factor"}
SCENARIO = """
[scenario]
name = "resume_test"
trials = 2
seed = 3
[kick_gait]
steps_before = 3
walk_after_s = 0.5
timeout_s = 8.0
[placement]
kind = "fixed"
x_b = 0.2
noise = 0.01
[[walk]]
name = "stand"
duration_s = 1.0
[[walk]]
name = "steps"
steps = 3
[[kick]]
name = "max_impulse"
approach = "max_impulse"
"""


def _physics(path: Path) -> list[dict]:
    rows = list(csv.DictReader(open(path)))
    return sorted(({k: v for k, v in r.items() if k not in TIMING} for r in rows),
                  key=lambda r: (r["case"], r["trial"]))


def _cmd(sc_path, out):
    return [sys.executable, "-m", "kickbench.cli", "run", str(sc_path), "--backend", "mujoco", "--jobs", "1",
            "--out", str(out), "--quiet"]


def test_killed_and_resumed_run_equals_uninterrupted(tmp_path):
    sc_path = tmp_path / "s.toml"
    sc_path.write_text(SCENARIO)
    full, part = tmp_path / "full", tmp_path / "part"
    subprocess.run(_cmd(sc_path, full), check=True, capture_output=True, timeout=300)
    assert len(_physics(full / "trials.csv")) == 6
    proc = subprocess.Popen(_cmd(sc_path, part), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    csv_path = part / "trials.csv"
    deadline = time.time() + 120
    while time.time() < deadline and (not csv_path.exists() or len(read_rows(csv_path)) < 2):
        time.sleep(0.05)
    proc.kill()
    proc.wait()
    done_before = len(read_rows(csv_path))
    assert 2 <= done_before < 6, "the kill came too late to test a resume"
    res = subprocess.run(_cmd(sc_path, part), check=True, capture_output=True, text=True, timeout=300)
    assert len(read_rows(csv_path)) == 6  # nothing lost, nothing twice
    assert _physics(csv_path) == _physics(full / "trials.csv")
    assert "max_impulse" in res.stdout and "stand" in res.stdout  # the table covers the whole matrix


def test_half_written_line_is_dropped(tmp_path):
    p = tmp_path / "trials.csv"
    row = TrialRow(scenario="s", backend="mujoco", case="c", approach="walk", placement=0, trial=0, seed=1, ok=True,
                   error="", fell=False, fall_time_s=float("nan"), sim_time_s=1.0, wall_time_s=0.1,
                   real_time_factor=10.0, walked_s=1.0, distance_travelled_m=0.0)
    append_row(p, row)
    with open(p, "a") as f:
        f.write("s,mujoco,c,walk,0,1,2,tr")  # killed mid-write
    got = read_rows(p)
    assert len(got) == 1 and got[0].key() == row.key() and got[0].sim_time_s == 1.0


def test_diverging_engine_is_recorded_and_the_run_goes_on(tmp_path, monkeypatch):
    import numpy as np
    from kickbench.backends import registry
    from kickbench.backends.mujoco_backend import MujocoBackend

    class Exploding(MujocoBackend):
        def step(self, torques, ball_force, ball_torque):
            super().step(torques, ball_force, ball_torque)
            if self.data.time > 0.5:
                self.data.qvel[:] = np.nan

        def run_servo(self, q_ref, servo, n_steps):  # the generic path, through step()
            return super(MujocoBackend, self).run_servo(q_ref, servo, n_steps)

    monkeypatch.setattr(registry, "get_backend", lambda name: Exploding())
    runner._BACKENDS.clear()
    sc_path = tmp_path / "s.toml"
    sc_path.write_text(SCENARIO)
    sc = load(sc_path)
    rows = runner.run(sc, ["mujoco"], 1, 1, tmp_path / "out", progress=False)
    runner._BACKENDS.clear()
    assert len(rows) == 3
    assert all(not r.ok and r.error.startswith("diverged") for r in rows), [r.error for r in rows]
    assert len(read_rows(tmp_path / "out" / "trials.csv")) == 3


def test_trial_randomization_is_backend_independent():
    sc = load(Path(__file__).resolve().parents[1] / "scenarios" / "paper_table1.toml")
    cells = runner.cells_for(sc, ["mujoco", "pybullet"], 3)
    seeds = {}
    for c in cells:
        names = [w.name for w in sc.walks] + [k.name for k in sc.kicks]
        seeds.setdefault((c.case, c.placement, c.trial), set()).add(
            runner.trial_seed(sc, names.index(c.case), c.placement, c.trial))
    assert all(len(s) == 1 for s in seeds.values())  # the same seed on every backend
    assert len({next(iter(s)) for s in seeds.values()}) == len(seeds)  # and distinct across trials
