"""The benchmark matrix runner: every cell (backend x case x placement x trial),
parallel processes, one row appended per finished trial, resumable."""
from __future__ import annotations

import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Iterator

from .results import (TrialRow, append_row, check_resume, content_hash, git_commit, host_info, kickbench_version,
                      prepare_csv, read_rows, write_run_json)
from .scenario import Scenario
from .seeds import trial_seed  # also kickbench.runner.trial_seed, the path tests and tools use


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
    key = (name, sc.robot, sc.timestep, sc.ball, sc.turf)
    if key not in _BACKENDS:
        be = get_backend(name)
        be.build(scene_for(sc))
        _BACKENDS[key] = be
    return _BACKENDS[key]


def run_cell(sc: Scenario, cell: Cell, stamp: dict | None = None) -> TrialRow:
    """Run one cell in this process, stamped with the engine version and commit.
    Any failure becomes a row with its error."""
    row = _run_cell(sc, cell)
    if stamp:
        row = replace(row, engine_version=stamp.get("engines", {}).get(cell.backend, ""), commit=stamp.get("commit", ""))
    return row


def _run_cell(sc: Scenario, cell: Cell) -> TrialRow:
    from .results import NAN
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
        approach = "walk" if any(w.name == cell.case for w in sc.walks) else \
            next(k.approach for k in sc.kicks if k.name == cell.case)
        return TrialRow(scenario=sc.name, backend=cell.backend, case=cell.case, approach=approach,
                        placement=cell.placement, trial=cell.trial, seed=seed, ok=False,
                        error=f"{type(e).__name__}: {e}", fell=False, fall_time_s=NAN, sim_time_s=0.0,
                        wall_time_s=time.perf_counter() - t0, real_time_factor=NAN, walked_s=0.0,
                        distance_travelled_m=NAN)


def _is_batched(name: str) -> bool:
    from .backends.registry import backend_info, _load
    info = backend_info(name)
    return info.available and getattr(_load(info.target), "batched", False)


def run_batched(be, sc: Scenario, cells: list[Cell], stamp: dict | None = None) -> Iterator[TrialRow]:
    """Rows for `cells` on a batching backend `be` (MJX; kick cells only), yielded
    chunk by chunk: kickbench.batch_kicks turns the cells into the arrays of
    `be.simulate_batch` and its arrays into rows. The backend never sees a scenario."""
    from .batch_kicks import run_kick_cells
    return run_kick_cells(be, sc, cells, stamp)


def _worker(args):
    sc, cell, stamp = args
    return run_cell(sc, cell, stamp)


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
        progress: bool = True, rerun: bool = False) -> list[TrialRow]:
    """Run the matrix. With `out_dir`, rows already in trials.csv are skipped
    (resume) and every new row is appended the moment its trial ends. A trials.csv
    of another run (results.check_resume: scenario content, kickbench and engine
    versions) raises results.ResultsError before anything is written, unless `rerun`
    (its trials.csv and run.json are deleted: start over)."""
    from tqdm import tqdm

    cells = cells_for(sc, backends, trials)
    done: dict[tuple, TrialRow] = {}
    csv_path = None
    engines = engine_versions(backends)
    scenario = asdict(sc)
    if out_dir is not None:
        csv_path = out_dir / "trials.csv"
        if rerun:
            for p in (csv_path, out_dir / "run.json"):
                if p.is_file():
                    p.unlink()
        check_resume(out_dir, scenario, kickbench_version(), engines)
        out_dir.mkdir(parents=True, exist_ok=True)
        prepare_csv(csv_path)  # a torn last line cut before reading and appending
        for r in read_rows(csv_path):
            if r.scenario == sc.name:
                done[r.key()] = r
    todo = [c for c in cells if c.key() not in done]
    started = time.time()
    meta = dict(scenario=scenario, content_hash=content_hash(scenario), kickbench_version=kickbench_version(),
                backends=backends, trials=trials, jobs=jobs, commit=git_commit(),
                engines=engines, fidelity=engine_fidelity(backends), host=host_info(),
                started=started, cells=len(cells),
                resumed=len(cells) - len(todo))
    if out_dir is not None:
        write_run_json(out_dir / "run.json", dict(meta, status="running"))
    stamp = dict(engines=meta["engines"], commit=meta["commit"])
    rows = dict(done)
    bar = tqdm(total=len(cells), initial=len(cells) - len(todo), unit="trial", disable=not progress,
               dynamic_ncols=True, desc=sc.name)

    def finish(row: TrialRow):
        rows[row.key()] = row
        if csv_path is not None:
            append_row(csv_path, row)
        bar.update(1)

    # Backends that batch trials on one device (MJX) get all their cells at once
    # (run_batched), yielding rows chunk by chunk; every other backend runs a cell per process.
    batching = {b: _is_batched(b) for b in {c.backend for c in todo}}  # one registry look-up per backend
    batched = [c for c in todo if batching[c.backend]]
    todo = [c for c in todo if not batching[c.backend]]
    jobs = max(1, min(jobs, len(todo))) if todo else 1
    try:
        for name in sorted({c.backend for c in batched}):
            be = _backend(name, sc)
            if out_dir is not None and hasattr(be, "settings"):  # e.g. MJX's speed settings, for the report
                meta.setdefault("backend_settings", {})[name] = be.settings()
                write_run_json(out_dir / "run.json", dict(meta, status="running"))
            for row in run_batched(be, sc, [c for c in batched if c.backend == name], stamp):
                finish(row)
        if todo and jobs == 1:
            for c in todo:
                finish(run_cell(sc, c, stamp))
        elif todo:
            with ProcessPoolExecutor(max_workers=jobs) as pool:
                futures = [pool.submit(_worker, (sc, c, stamp)) for c in todo]
                for f in as_completed(futures):
                    finish(f.result())
    finally:
        bar.close()
        if out_dir is not None:  # the status counts the rows on disk
            on_disk = {r.key() for r in read_rows(csv_path)} & {c.key() for c in cells}
            write_run_json(out_dir / "run.json", dict(meta, status="complete" if len(on_disk) == len(cells) else "interrupted",
                                                      wall_time_s=time.time() - started, rows=len(on_disk)))
    return [rows[c.key()] for c in cells if c.key() in rows]


def default_jobs() -> int:
    return os.cpu_count() or 1
