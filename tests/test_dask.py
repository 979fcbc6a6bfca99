"""Issue 13, item 1: CPU trials on a Dask cluster. A real `dask scheduler` and two
`dask worker` processes on localhost run a small kick scenario through --scheduler
with the rows of a local run (less the timing columns); a worker SIGKILLed mid-run
loses and duplicates no trial; --cluster local:2 gives the default path's rows;
workers of another version are refused; MJX stays local; a default run never
imports dask."""
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import asdict
from pathlib import Path

import pytest

from kickbench.results import read_rows

pytest.importorskip("mujoco")

TIMING = {"wall_time_s", "real_time_factor"}  # the only host-dependent columns of a row

SCENARIO = """
[scenario]
name = "dask_kick"
trials = {trials}
seed = 13
[kick_gait]
steps_before = 1
walk_after_s = 0.3
timeout_s = {timeout}
[placement]
kind = "fixed"
x_b = 0.2
noise = 0.01
[[kick]]
name = "mi"
approach = "max_impulse"
"""


def _scenario(tmp_path: Path, trials: int = 3, timeout: float = 3.0) -> Path:
    p = tmp_path / f"s{trials}_{timeout}.toml"
    p.write_text(SCENARIO.format(trials=trials, timeout=timeout))
    return p


def _cmd(sc: Path, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "kickbench.cli", "run", str(sc), "--out", str(out), "--quiet", *extra]


def _comparable(rows) -> dict:
    """{cell key: the row less its timing columns}, NaN made comparable."""
    out = {}
    for r in rows:
        d = {k: ("nan" if isinstance(v, float) and math.isnan(v) else v) for k, v in asdict(r).items() if k not in TIMING}
        assert r.key() not in out, f"duplicate row {r.key()}"
        out[r.key()] = d
    return out


@pytest.fixture(scope="module")
def local_rows(tmp_path_factory):
    """The default path's rows (one process), per scenario file content."""
    from kickbench.runner import run
    from kickbench.scenario import load
    cache = {}

    def get(sc_path: Path):  # read back from its trials.csv, as the other runs' rows
        text = sc_path.read_text()
        if text not in cache:
            sc = load(sc_path)
            out = tmp_path_factory.mktemp("local")
            run(sc, ["mujoco"], sc.trials, 1, out, progress=False)
            cache[text] = _comparable(read_rows(out / "trials.csv"))
        return cache[text]
    return get


def _same(got: dict, want: dict):
    assert got.keys() == want.keys()
    diffs = [(k, f, got[k][f], want[k][f]) for k in want for f in want[k] if got[k][f] != want[k][f]]
    assert not diffs, diffs[:5]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop(procs):
    for p in procs:
        if p.poll() is None:
            try:
                os.killpg(p.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
    for p in procs:
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            p.wait(timeout=10)


@pytest.fixture(scope="module")
def cluster():
    """tcp address of a real `dask scheduler` with two `dask worker` processes (1 thread each)."""
    distributed = pytest.importorskip("distributed")
    dask_cli = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    procs = []
    try:
        procs.append(subprocess.Popen([*dask_cli, "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True))
        for _ in range(2):
            procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", addr, "--nworkers", "1",
                                           "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1"],
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True))
        with distributed.Client(addr, timeout="30s") as c:
            c.wait_for_workers(2, timeout=60)
        yield addr
    finally:
        _stop(procs)


def _wait_first_row(proc, out: Path, timeout: float = 90.0) -> None:
    """Until the run has written a row (or ended, or `timeout` s passed)."""
    deadline = time.time() + timeout
    while time.time() < deadline and proc.poll() is None:
        if (out / "trials.csv").exists() and len(read_rows(out / "trials.csv")) >= 1:
            return
        time.sleep(0.02)


def _worker_pids(addr: str) -> dict:
    import distributed
    with distributed.Client(addr, timeout="30s") as c:
        return c.run(os.getpid)


def test_scheduler_rows_equal_a_local_run(tmp_path, cluster, local_rows):
    sc = _scenario(tmp_path)
    out = tmp_path / "out"
    p = subprocess.run(_cmd(sc, out, "--scheduler", cluster), capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    _same(_comparable(read_rows(out / "trials.csv")), local_rows(sc))
    meta = json.loads((out / "run.json").read_text())
    assert meta["status"] == "complete" and meta["dask"]["scheduler"] == cluster
    assert len(meta["dask"]["workers"]) == 2
    assert all(w["engines"] == meta["engines"] and w["kickbench"] == meta["kickbench_version"]
               for w in meta["dask"]["workers"].values())
    # resume: everything is on disk, nothing runs again
    p = subprocess.run(_cmd(sc, out, "--scheduler", cluster), capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert len(read_rows(out / "trials.csv")) == 3


def test_a_sigkilled_worker_loses_and_duplicates_no_trial(tmp_path, cluster, local_rows):
    sc = _scenario(tmp_path, trials=6, timeout=5.0)
    out = tmp_path / "out"
    pids = _worker_pids(cluster)
    proc = subprocess.Popen(_cmd(sc, out, "--scheduler", cluster), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    try:
        _wait_first_row(proc, out)
        assert proc.poll() is None, "the run ended before a worker could be killed"
        os.kill(sorted(pids.values())[0], signal.SIGKILL)  # mid-trial: both workers are busy (6 trials, 2 workers)
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert sorted(_worker_pids(cluster).values()) != sorted(pids.values())  # the nanny restarted the killed one
    rows = read_rows(out / "trials.csv")
    assert len(rows) == 6  # none lost, none twice (_comparable asserts unique keys)
    _same(_comparable(rows), local_rows(sc))  # the killed trial ran again on a worker, same result


def test_workers_of_another_version_are_refused(cluster):
    import distributed
    from kickbench.cluster import ClusterError, check_workers
    from kickbench.results import kickbench_version
    from kickbench.runner import engine_versions
    kb, engines = kickbench_version(), engine_versions(["mujoco"])
    with distributed.Client(cluster, timeout="30s") as c:
        assert len(check_workers(c, ["mujoco"], kb, engines, engine_versions)) == 2
        with pytest.raises(ClusterError, match=f"runs kickbench {kb}, this client 9.9"):
            check_workers(c, ["mujoco"], "9.9", engines, engine_versions)
        with pytest.raises(ClusterError, match="has mujoco .*, this client '0.0.1'"):
            check_workers(c, ["mujoco"], kb, {"mujoco": "0.0.1"}, engine_versions)


def test_local_cluster_rows_equal_the_default_path(tmp_path, local_rows):
    pytest.importorskip("distributed")
    sc = _scenario(tmp_path)
    out = tmp_path / "out"
    p = subprocess.run(_cmd(sc, out, "--cluster", "local:2"), capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    _same(_comparable(read_rows(out / "trials.csv")), local_rows(sc))
    assert json.loads((out / "run.json").read_text())["dask"]["kind"] == "local"


def test_dask_flags_are_refused_clearly(tmp_path, capsys):
    from kickbench.cli import main
    sc = _scenario(tmp_path)
    assert main(["run", str(sc), "--cluster", "local:0", "--quiet"]) == 2
    assert "--cluster 'local:0': expected local or local:N" in capsys.readouterr().err
    assert main(["run", str(sc), "--cluster", "local:2", "--scheduler", "tcp://127.0.0.1:1", "--quiet"]) == 2
    assert "give one of the two" in capsys.readouterr().err
    from kickbench.backends.registry import backend_info
    if backend_info("mjx").available:
        assert main(["run", str(sc), "--backend", "mjx", "--cluster", "local:2", "--quiet"]) == 2
        err = capsys.readouterr().err
        assert "'mjx' batches trials" in err and "runs locally" in err and err.count("\n") == 1


def test_a_default_run_never_imports_dask(tmp_path):
    sc = _scenario(tmp_path, trials=1)
    code = ("import sys; from kickbench.cli import main; rc = main(['run', %r, '--jobs', '1', '--quiet']); "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed'))); sys.exit(rc)" % str(sc))
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip().splitlines()[-1] == "[]"


def test_ctrl_c_on_a_local_cluster_keeps_the_rows(tmp_path):
    """SIGINT to the whole process group (a terminal's Ctrl-C: the LocalCluster's workers
    get it too): exit 130, the finished rows kept and none twice, run.json interrupted,
    one line saying how to resume."""
    pytest.importorskip("distributed")
    sc = _scenario(tmp_path, trials=8, timeout=5.0)
    out = tmp_path / "out"
    proc = subprocess.Popen(_cmd(sc, out, "--cluster", "local:2"), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    try:
        _wait_first_row(proc, out)
        os.killpg(proc.pid, signal.SIGINT)
        t0 = time.time()
        _, err = proc.communicate(timeout=30)
        assert time.time() - t0 < 15
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, err
    rows = read_rows(out / "trials.csv")
    assert 1 <= len(rows) < 8 and all(r.ok for r in rows), [r.error for r in rows]
    _comparable(rows)  # none twice
    assert json.loads((out / "run.json").read_text())["status"] == "interrupted"
    assert "resume with:" in err.strip().splitlines()[-1]
