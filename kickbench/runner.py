"""The benchmark matrix runner: every cell (backend x case x placement x trial),
parallel processes, one row appended per finished trial, resumable."""
from __future__ import annotations

import os
import signal
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Iterator

from .results import (ResultsError, ResumeInfo, TrialRow, append_row, check_out_dir, check_resume, content_hash, drop_rows,
                      git_commit, host_info, kickbench_version, prepare_csv, read_rows, write_run_json)
from .scenario import Scenario
from .seeds import trial_seed  # also kickbench.runner.trial_seed, the path tests and tools use
from .trial_rows import failed_row, stamped


@dataclass(frozen=True)
class Cell:
    backend: str
    case: str
    placement: int
    trial: int

    def key(self) -> tuple:
        return (self.backend, self.case, self.placement, self.trial)


def cells_for(sc: Scenario, backends: list[str], trials: int) -> list[Cell]:
    cells = []
    n_place = 1 if sc.placements is None else sc.placements.n
    for b in backends:
        for w in sc.walks:
            cells += [Cell(b, w.name, 0, t) for t in range(trials)]
        for k in sc.kicks:
            cells += [Cell(b, k.name, p, t) for p in range(n_place) for t in range(trials)]
    return cells


_BACKENDS: dict = {}


def _backend(name: str, sc: Scenario):
    from .backends.registry import get_backend
    from .trials import scene_for
    options = sc.options_for(name)  # [backend.<name>] / --backend-option: the constructor's keywords
    key = (name, sc.robot, sc.timestep, sc.ball, sc.turf, tuple(sorted(options.items())))
    if key not in _BACKENDS:
        be = get_backend(name, options) if options else get_backend(name)
        be.build(scene_for(sc))
        _BACKENDS[key] = be
    return _BACKENDS[key]


def run_cell(sc: Scenario, cell: Cell, stamp: dict | None = None) -> TrialRow:
    """Run one cell in this process, stamped with the engine version and commit.
    Any failure becomes a row with its error."""
    return stamped(_run_cell(sc, cell), stamp, cell.backend)


def _run_cell(sc: Scenario, cell: Cell) -> TrialRow:
    from .trials import run_walk
    names = [w.name for w in sc.walks] + [k.name for k in sc.kicks]
    case_index = names.index(cell.case)
    seed = trial_seed(sc, case_index, cell.placement, cell.trial)
    t0 = time.perf_counter()
    try:
        be = _backend(cell.backend, sc)
        walk = next((w for w in sc.walks if w.name == cell.case), None)
        if walk is not None:
            return run_walk(be, sc, walk, cell.trial, seed)
        from .kick_trial import run_kick
        kick = next(k for k in sc.kicks if k.name == cell.case)
        return run_kick(be, sc, kick, cell.placement, cell.trial, seed)
    except Exception as e:  # recorded, the run goes on
        return failed_row(sc, cell.backend, cell.case, _approach(sc, cell.case), cell.placement, cell.trial, seed,
                          f"{type(e).__name__}: {e}", time.perf_counter() - t0)


def _approach(sc: Scenario, case: str) -> str:
    return "walk" if any(w.name == case for w in sc.walks) else next(k.approach for k in sc.kicks if k.name == case)


def _is_batched(name: str) -> bool:
    from .backends.base import is_batched
    from .backends.registry import backend_info, _load
    info = backend_info(name)
    return info.available and is_batched(_load(info.target))


def run_batched(be, sc: Scenario, cells: list[Cell], stamp: dict | None = None) -> Iterator[TrialRow]:
    """Rows for `cells` on a batching backend `be` (MJX; kick cells only), yielded
    chunk by chunk: kickbench.batch_kicks turns the cells into the arrays of
    `be.simulate_batch` and its arrays into rows. The backend never sees a scenario."""
    from .batch_kicks import run_kick_cells
    return run_kick_cells(be, sc, cells, stamp)


# --- the process pool: a bounded window, clean stops, dead workers -----------------
WINDOW_PER_JOB = 4  # cells in flight per worker process: memory stays flat however many trials


class RunInterrupted(Exception):
    """SIGINT or SIGTERM stopped the run; every finished row is kept (run.json: "interrupted")."""

    def __init__(self, done: int, total: int, signame: str):
        super().__init__(f"{signame}: {done} of {total} trials done")
        self.done, self.total, self.signame = done, total, signame


class _Stop:
    """SIGINT / SIGTERM while a run is in progress. The first one asks the run to stop:
    nothing more is started, running trials finish. A second one kills the workers
    (or, in-process, raises KeyboardInterrupt into the running trial)."""

    def __init__(self):
        self.signame = ""
        self.count = 0
        self.on_second = None  # set by the pool loop: kill its workers
        self.on_first = None  # set by the pool loop: tell the workers to start nothing
        self._old = {}

    @property
    def requested(self) -> bool:
        return self.count > 0

    def _handle(self, signum, frame):
        self.count += 1
        if self.count == 1:
            self.signame = signal.Signals(signum).name
            if self.on_first is not None:
                self.on_first()
            return
        if self.on_second is not None:
            self.on_second()
        else:
            raise KeyboardInterrupt

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                self._old[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc):
        for s, h in self._old.items():
            signal.signal(s, h)
        return False


_SHARED = None  # in a worker: (slot, pids, cells, stop) shared with the run process


def _init_worker(counter, pids, cells, stop):
    """A worker ignores SIGINT (a terminal's Ctrl-C reaches the whole process group: the
    run process decides) and claims a slot where it records the cell it runs, so the run
    can tell which trial a dead worker was running."""
    global _SHARED
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    with counter.get_lock():
        slot = counter.value
        counter.value += 1
    if slot < len(pids):
        pids[slot] = os.getpid()
    _SHARED = (slot, pids, cells, stop)


def _worker(args):
    sc, cell, stamp, index = args
    shared = _SHARED
    if shared is not None and shared[3].value:
        return None  # the run is stopping: start nothing
    if shared is not None and shared[0] < len(shared[2]):
        shared[2][shared[0]] = index
    try:
        return run_cell(sc, cell, stamp)
    finally:
        if shared is not None and shared[0] < len(shared[2]):
            shared[2][shared[0]] = -1


def _death(code: int | None) -> str:
    if code is not None and code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        hint = " (e.g. the out-of-memory killer)" if -code == signal.SIGKILL else ""
        return f"killed by {name}{hint}"
    return f"exit code {code}"


def _worker_died_row(sc: Scenario, cell: Cell, stamp: dict | None, pid: int, code: int | None) -> TrialRow:
    names = [w.name for w in sc.walks] + [k.name for k in sc.kicks]
    seed = trial_seed(sc, names.index(cell.case), cell.placement, cell.trial)
    error = (f"WorkerDied: worker process {pid} died ({_death(code)}) while running this trial; "
             "the pool was restarted and the run went on")
    return stamped(failed_row(sc, cell.backend, cell.case, _approach(sc, cell.case), cell.placement, cell.trial, seed,
                              error), stamp, cell.backend)


def _cluster_failed_row(sc: Scenario, cell: Cell, stamp: dict | None, error: str) -> TrialRow:
    """A failed row for a trial a Dask cluster could not run (kickbench.cluster)."""
    return replace(_worker_died_row(sc, cell, stamp, 0, None), error=error)


def _run_pool(sc: Scenario, todo: list[Cell], jobs: int, stamp: dict, finish, stop: _Stop) -> None:
    """Run `todo` on `jobs` worker processes, at most WINDOW_PER_JOB x jobs cells in
    flight. A stop request (stop.requested) starts nothing more and waits for the
    running trials; a second one kills the workers. A worker that dies (SIGKILL, OOM)
    breaks the pool: the trial it ran becomes a failed row (WorkerDied), the pool is
    rebuilt and the other cells run again."""
    import multiprocessing as mp
    queue = list(enumerate(todo))[::-1]  # popped from the end: todo's order
    window = WINDOW_PER_JOB * jobs
    while queue and not stop.requested:
        counter = mp.Value("i", 0)
        pids, cells, flag = mp.RawArray("q", jobs), mp.RawArray("q", [-1] * jobs), mp.RawValue("b", 0)
        pool = ProcessPoolExecutor(max_workers=jobs, initializer=_init_worker, initargs=(counter, pids, cells, flag))
        pending: dict = {}

        def kill_workers(pool=pool):
            for p in list((pool._processes or {}).values()):
                p.kill()

        stop.on_first = lambda flag=flag: setattr(flag, "value", 1)
        stop.on_second = kill_workers
        broken = False
        try:
            while (queue or pending) and not broken:
                while queue and len(pending) < window and not stop.requested:
                    i, c = queue.pop()
                    pending[pool.submit(_worker, (sc, c, stamp, i))] = (i, c)
                if stop.requested and not pending:
                    break
                # (on a stop the cells not started come back at once as None: the workers see the
                # stop flag. Futures are never cancelled: a cancelled one breaks 3.11's
                # terminate_broken when a worker is killed afterwards.)
                done, _ = wait(list(pending), timeout=0.2, return_when=FIRST_COMPLETED)
                for f in done:
                    i, c = pending.pop(f)
                    if f.cancelled():
                        continue
                    exc = f.exception()
                    if isinstance(exc, BrokenProcessPool):
                        broken = True
                        pending[f] = (i, c)  # settled below, with the rest of the broken pool
                        continue
                    if exc is not None:
                        raise exc
                    row = f.result()
                    if row is not None:
                        finish(row)
                    elif not stop.requested:
                        queue.append((i, c))
            if broken:
                procs = dict(pool._processes or {})
                running = {pids[s]: cells[s] for s in range(jobs) if cells[s] >= 0}
                pool.shutdown(wait=True)  # the broken pool's workers are joined
                for f, (i, c) in list(pending.items()):  # finished before the pool broke
                    if f.done() and not f.cancelled() and f.exception() is None:
                        del pending[f]
                        if f.result() is not None:
                            finish(f.result())
                time.sleep(0.1)  # a SIGTERM to the whole process group reaches this process too
                dead = {pid: p.exitcode for pid, p in procs.items() if p.exitcode not in (0, None, -signal.SIGTERM)}
                if not dead:  # no death to tell apart from the pool's own SIGTERMs: every running trial
                    dead = {pid: procs[pid].exitcode if pid in procs else None for pid in running}
                failed = set()
                if not stop.requested:
                    for pid, code in dead.items():
                        if pid in running:
                            finish(_worker_died_row(sc, todo[running[pid]], stamp, pid, code))
                            failed.add(running[pid])
                rest = sorted({i for i, _ in pending.values()} - failed)
                queue += [(i, todo[i]) for i in rest[::-1]]
                queue.sort(key=lambda ic: -ic[0])
                pending.clear()
        finally:
            stop.on_first = stop.on_second = None
            flag.value = 1  # whatever is still queued (an exception above) starts nothing
            if pending and stop.count > 1:
                kill_workers()
            pool.shutdown(wait=True)


def engine_versions(backends: list[str]) -> dict[str, str]:
    from .backends.registry import backend_info
    out = {}
    for b in backends:
        info = backend_info(b)
        out[b] = info.version if info.available else f"unavailable: {info.version}"
    return out


def engine_fidelity(backends: list[str]) -> dict[str, dict[str, str]]:
    from .backends.registry import backend_info, fidelity
    return {b: fidelity(b) for b in backends if backend_info(b).available}


def run(sc: Scenario, backends: list[str], trials: int, jobs: int, out_dir: Path | None,
        progress: bool = True, rerun: bool = False, rerun_failed: bool = False, append_new: bool = False,
        warn=None, scheduler: str | None = None, local_cluster: int | None = None) -> list[TrialRow]:
    """Run the matrix. With `out_dir`, rows already in trials.csv are skipped
    (resume) and every new row is appended the moment its trial ends. A trials.csv
    of another run (results.check_resume: scenario content in run.json and in each
    row's scenario_hash, kickbench and engine versions) raises results.ResultsError
    before anything is written, unless `rerun` (its trials.csv and run.json are
    deleted: start over) or, for another scenario content only, `append_new` (its rows
    are kept as they are, only the cells not on disk run, run.json records every
    content hash in the file). `rerun_failed`: rows with ok=false among this run's
    cells are removed from trials.csv (an atomic rewrite) and run again. `warn(line)`
    gets the warning when the file mixes scenario versions (default: stderr).
    `scheduler` (a Dask scheduler's address) or `local_cluster` (N: a LocalCluster of N
    worker processes) runs every trial on Dask (kickbench.cluster) instead of local
    processes; batching backends (MJX) are refused there (ValueError)."""
    import sys

    warn = warn or (lambda line: print(line, file=sys.stderr))
    if scheduler is not None or local_cluster is not None:
        batching_names = [b for b in backends if _is_batched(b)]
        if batching_names:
            raise ValueError(f"backend {batching_names[0]!r} batches trials on this host's accelerator: "
                             "--scheduler / --cluster run CPU backends only")
    cells = cells_for(sc, backends, trials)
    done: dict[tuple, TrialRow] = {}
    csv_path = None
    engines = engine_versions(backends)
    scenario = asdict(sc)
    this_hash = content_hash(scenario)
    resume = ResumeInfo()
    dropped = 0
    others: dict[str, int] = {}  # rows kept of another scenario content (--append-new), per hash
    if out_dir is not None:
        csv_path = out_dir / "trials.csv"
        check_out_dir(out_dir)
        if rerun:
            for p in (csv_path, out_dir / "run.json"):
                if p.is_file():
                    try:
                        p.unlink()
                    except OSError as e:
                        raise ResultsError(f"{p}: --rerun cannot delete it: {e.strerror or e}") from None
        resume = check_resume(out_dir, scenario, kickbench_version(), engines, append_new=append_new)
        try:
            out_dir.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise ResultsError(f"{out_dir}: --out cannot be created: {e.strerror or e}") from None
        if not os.access(out_dir, os.W_OK | os.X_OK):
            raise ResultsError(f"{out_dir}: --out is not writable")
        prepare_csv(csv_path)  # a torn last line cut before reading and appending
        if rerun_failed:
            wanted = {c.key() for c in cells}
            dropped = drop_rows(csv_path, {r.key() for r in read_rows(csv_path) if not r.ok and r.key() in wanted})
        for r in read_rows(csv_path):
            if r.scenario == sc.name or append_new or r.scenario_hash in resume.other_hashes:
                done[r.key()] = r
        for r in done.values():
            if r.scenario_hash != this_hash:
                others[r.scenario_hash] = others.get(r.scenario_hash, 0) + 1
        if others:
            kinds = ", ".join(f"{k} rows of {h.split(':', 1)[-1][:12] or '(none)'}" for h, k in sorted(others.items()))
            warn(f"warning: {csv_path} mixes scenario versions: {kinds} kept beside this scenario's "
                 f"{this_hash.split(':', 1)[-1][:12]} (run.json content_hashes records each; "
                 "kickbench report says so at its top; --rerun starts over)")
    todo = [c for c in cells if c.key() not in done]
    with _maybe_cluster(scheduler, local_cluster) as client:
        return _run(sc, backends, trials, jobs, out_dir, progress, rerun_failed, cells, done, csv_path, engines,
                    scenario, this_hash, resume, dropped, others, todo, client, scheduler)


def _maybe_cluster(scheduler, local_cluster):
    from contextlib import nullcontext
    if scheduler is None and local_cluster is None:
        return nullcontext(None)
    from .cluster import connect
    return connect(scheduler, local_cluster)


def _run(sc, backends, trials, jobs, out_dir, progress, rerun_failed, cells, done, csv_path, engines, scenario,
         this_hash, resume, dropped, others, todo, client, scheduler) -> list[TrialRow]:
    from tqdm import tqdm
    cluster_meta = None
    if client is not None:
        from .cluster import check_workers
        reported = check_workers(client, backends, kickbench_version(), engines, engine_versions)
        cluster_meta = dict(scheduler=client.scheduler.address, kind="scheduler" if scheduler else "local",
                            workers=reported)
    started = time.time()
    meta = dict(scenario=scenario, content_hash=this_hash, kickbench_version=kickbench_version(),
                backends=backends, trials=trials, jobs=jobs, commit=git_commit(),
                engines=engines, fidelity=engine_fidelity(backends), host=host_info(),
                started=started, cells=len(cells),
                resumed=len(cells) - len(todo))
    if cluster_meta is not None:
        meta["dask"] = cluster_meta
    if others:  # --append-new (now or before): the file mixes scenario versions
        meta.update(content_hashes=[*sorted(others), this_hash],
                    previous_scenarios={h: v for h, v in resume.previous_scenarios.items() if h in others})
    if rerun_failed:
        meta["rerun_failed"] = dropped
    if out_dir is not None:
        try:
            write_run_json(out_dir / "run.json", dict(meta, status="running"))
        except OSError as e:
            raise ResultsError(f"{out_dir / 'run.json'}: cannot be written: {e.strerror or e}") from None
    stamp = dict(engines=meta["engines"], commit=meta["commit"], scenario_hash=this_hash)
    rows = dict(done)
    bar = tqdm(total=len(cells), initial=len(cells) - len(todo), unit="trial", disable=not progress,
               dynamic_ncols=True, desc=sc.name)

    def finish(row: TrialRow):
        if not row.scenario_hash:  # rows of a batching backend (kickbench.batch_kicks) are stamped here
            row = replace(row, scenario_hash=this_hash)
        rows[row.key()] = row
        if csv_path is not None:
            append_row(csv_path, row)
        bar.update(1)

    # Backends that batch trials on one device (MJX) get all their cells at once
    # (run_batched), yielding rows chunk by chunk; every other backend runs a cell per process.
    batching = {b: _is_batched(b) for b in {c.backend for c in todo}}  # one registry look-up per backend
    from .backends.base import SettingsBackend
    batched = [c for c in todo if batching[c.backend]]
    todo = [c for c in todo if not batching[c.backend]]
    jobs = max(1, min(jobs, len(todo))) if todo else 1
    stop = _Stop()
    try:
        stop.__enter__()
        for name in sorted({c.backend for c in batched}):
            be = _backend(name, sc)
            if out_dir is not None and isinstance(be, SettingsBackend):  # e.g. MJX's speed settings, for the report
                meta.setdefault("backend_settings", {})[name] = be.settings()
                write_run_json(out_dir / "run.json", dict(meta, status="running"))
            for row in run_batched(be, sc, [c for c in batched if c.backend == name], stamp):
                finish(row)
                if stop.requested:
                    break
            if stop.requested:
                break
        if todo and client is not None:
            from .cluster import run_on_cluster
            run_on_cluster(client, sc, todo, stamp, finish, stop,
                           dict(kickbench=meta["kickbench_version"], engines={b: engines[b] for b in backends}),
                           WINDOW_PER_JOB, run_cell, engine_versions, _cluster_failed_row)
        elif todo and jobs == 1:
            for c in todo:
                if stop.requested:
                    break
                finish(run_cell(sc, c, stamp))
        elif todo and not stop.requested:
            _run_pool(sc, todo, jobs, stamp, finish, stop)
    except KeyboardInterrupt:  # a second signal in-process, or Ctrl-C before the handlers were in place
        stop.count = max(stop.count, 1)
        stop.signame = stop.signame or "SIGINT"
    finally:
        stop.__exit__()
        bar.close()
        if out_dir is not None:  # the status counts the rows on disk
            on_disk = {r.key() for r in read_rows(csv_path)} & {c.key() for c in cells}
            write_run_json(out_dir / "run.json", dict(meta, status="complete" if len(on_disk) == len(cells) else "interrupted",
                                                      wall_time_s=time.time() - started, rows=len(on_disk)))
    if stop.requested and len({c.key() for c in cells} & set(rows)) < len(cells):
        raise RunInterrupted(len({c.key() for c in cells} & set(rows)), len(cells), stop.signame)
    return [rows[c.key()] for c in cells if c.key() in rows]


def default_jobs() -> int:
    return os.cpu_count() or 1
