"""Issue 12, clean stops: `kickbench run` as a real subprocess. SIGINT (to the whole
process group, as a terminal's Ctrl-C) or SIGTERM (to the run process alone) stops it
within 5 s with exit code 130, every finished row kept, run.json "interrupted" and one
line saying how to resume; the resume completes the run. A SIGKILLed worker becomes a
failed row (or its trial runs again) and the run completes."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from kickbench.results import read_rows

pytest.importorskip("mujoco")

# trials of about 0.3 s wall each (a 3 s stand), 12 of them: the run is still going when the signal
# comes after its first row (6 trials of 1 s, ~0.09 s each, once all finished before it: rc 0)
TRIALS = 12
SCENARIO = f"""
[scenario]
name = "clean_stops"
trials = {TRIALS}
seed = 2
[[walk]]
name = "stand"
duration_s = 3.0
"""


def _start(tmp_path: Path, jobs: int, *extra: str) -> tuple[subprocess.Popen, Path, list[str]]:
    sc = tmp_path / "s.toml"
    sc.write_text(SCENARIO)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "kickbench.cli", "run", str(sc), "--jobs", str(jobs), "--out", str(out), "--quiet",
           *extra]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    return proc, out, cmd


def _wait_rows(proc, out: Path, n: int, timeout: float = 120.0) -> int:
    csv_path = out / "trials.csv"
    deadline = time.time() + timeout
    while time.time() < deadline and proc.poll() is None:
        if csv_path.exists() and len(read_rows(csv_path)) >= n:
            return len(read_rows(csv_path))
        time.sleep(0.02)
    raise AssertionError(f"no {n} rows in {timeout} s (rc {proc.poll()})")


def _children(pid: int) -> list[int]:
    """The run's worker processes: children with the run's own command line (forked)."""
    own = Path(f"/proc/{pid}/cmdline").read_bytes()
    kids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            if ppid == pid and (d / "cmdline").read_bytes() == own:
                kids.append(int(d.name))
        except (OSError, ValueError, IndexError):
            continue
    return kids


@pytest.mark.parametrize("how,jobs", [("SIGINT to the group", 2), ("SIGTERM to the run", 1)])
def test_a_signal_stops_cleanly_and_the_run_resumes(tmp_path, how, jobs):
    proc, out, cmd = _start(tmp_path, jobs)
    try:
        _wait_rows(proc, out, 1)
        t0 = time.time()
        if how.startswith("SIGINT"):
            os.killpg(proc.pid, signal.SIGINT)
        else:
            os.kill(proc.pid, signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=30)
        elapsed = time.time() - t0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, (stdout, stderr)
    assert elapsed < 5.0, f"the stop took {elapsed:.1f} s"
    assert "Traceback" not in stderr and "Traceback" not in stdout
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "interrupted" in lines[0] and "resume with: " in lines[0], stderr
    rows = read_rows(out / "trials.csv")
    meta = json.loads((out / "run.json").read_text())
    assert 1 <= len(rows) < TRIALS and all(r.ok for r in rows)
    assert meta["status"] == "interrupted" and meta["rows"] == len(rows)
    assert _children(proc.pid) == [] if Path(f"/proc/{proc.pid}").exists() else True
    # the printed command resumes: the finished rows stay, the rest run, each once
    resume = lines[0].split("resume with: ", 1)[1]
    assert resume.endswith(" ".join(cmd[3:])), resume
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    after = read_rows(out / "trials.csv")
    assert sorted(r.trial for r in after) == list(range(TRIALS))
    kept = {r.trial for r in rows}
    assert [repr(r) for r in after if r.trial in kept] == [repr(r) for r in rows]  # the same rows, untouched
    assert json.loads((out / "run.json").read_text())["status"] == "complete"


def test_a_killed_worker_is_a_failed_row_and_the_run_completes(tmp_path):
    proc, out, cmd = _start(tmp_path, 2)
    try:
        _wait_rows(proc, out, 1)
        workers = _children(proc.pid)
        assert len(workers) == 2, workers
        os.kill(workers[0], signal.SIGKILL)
        stdout, stderr = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert "Traceback" not in stderr, stderr
    rows = read_rows(out / "trials.csv")
    assert sorted(r.trial for r in rows) == list(range(TRIALS))  # every trial once: retried or a failed row
    failed = [r for r in rows if not r.ok]
    assert len(failed) <= 1
    for r in failed:
        assert r.error.startswith(f"WorkerDied: worker process {workers[0]} died (killed by SIGKILL")
    assert proc.returncode == (1 if failed else 0)
    assert json.loads((out / "run.json").read_text())["status"] == "complete"


def test_a_second_sigint_kills_the_running_trials(tmp_path):
    """Long trials: the first Ctrl-C waits for them, the second one ends them (no row for
    a killed trial) and the run still exits 130 with run.json "interrupted"."""
    sc = tmp_path / "s.toml"
    sc.write_text(SCENARIO.replace("duration_s = 3.0", "duration_s = 60.0"))
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "kickbench.cli", "run", str(sc), "--jobs", "2", "--out", str(out),
                             "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        deadline = time.time() + 60
        while time.time() < deadline and not (out / "run.json").exists():
            time.sleep(0.02)
        time.sleep(1.0)  # the workers are in their trials
        os.killpg(proc.pid, signal.SIGINT)
        time.sleep(0.5)
        assert proc.poll() is None, "the first SIGINT should wait for the running trials"
        t0 = time.time()
        os.killpg(proc.pid, signal.SIGINT)
        _, stderr = proc.communicate(timeout=30)
        elapsed = time.time() - t0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130 and elapsed < 5.0, (proc.returncode, elapsed, stderr)
    assert "Traceback" not in stderr and len(stderr.strip().splitlines()) == 1, stderr
    assert read_rows(out / "trials.csv") == []
    assert json.loads((out / "run.json").read_text())["status"] == "interrupted"
