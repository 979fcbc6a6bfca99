"""Convergence study of the kick result (issue 9, item 5).

Two measurements, both run through the normal runner (`runner.cells_for`,
`runner.run_cell`), so the scene, the seeds and the trial numbering are those of
a normal run of the scenario:

* **Timestep convergence** (`timestep_study`): every kick cell of the scenario at
  its `[physics] timestep` dt and at dt / factor (default 4), same seeds, same
  trials. Trial i at either timestep is trial i of `kickbench run`.
* **Placement sensitivity** (`placement_sweep`): the ball's x_b (or lateral
  offset) moved in small steps around the scenario's placement, with placement
  noise and start jitter off and one fixed trial index: a deterministic
  function distance(offset). A changed x_b is what a scenario with that x_b would
  run, so the maximum-impulse kick is replanned for it (Eq. 4's theta_k moves by
  about 0.1 mrad per 0.5 mm); the waveform kick does not depend on x_b.

`study` runs both in one process pool and returns one JSON-ready dict; the
command-line front end is tools/convergence.py.
"""
from __future__ import annotations

import math
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, replace
from typing import Iterable, Sequence

import numpy as np

from . import runner
from .results import TrialRow
from .scenario import Scenario

TIMESTEP_TARGET = 0.05  # |mean(dt) - mean(dt/4)| / mean(dt/4)
STEP_TARGET = 0.10  # largest change between neighbouring placements, relative
STEP_M = 0.0005  # 0.5 mm
SPAN_M = 0.005  # +-5 mm
AXES = ("x_b", "lateral")


def offsets(span_m: float = SPAN_M, step_m: float = STEP_M) -> list[float]:
    """-span .. +span in `step_m` steps, exact multiples of the step (no drift)."""
    n = int(round(span_m / step_m))
    if n < 0 or not math.isclose(n * step_m, span_m, rel_tol=1e-9, abs_tol=1e-12):
        raise ValueError(f"span {span_m} m is not a whole number of {step_m} m steps")
    return [round(i * step_m, 12) for i in range(-n, n + 1)]


# --- scenario variants (dataclasses.replace; the TOML is never edited) -----------
def fine_scenario(sc: Scenario, factor: int = 4) -> Scenario:
    return replace(sc, timestep=sc.timestep / factor)


def deterministic_scenario(sc: Scenario) -> Scenario:
    """No placement noise and no start jitter: the trial's seed no longer matters."""
    return replace(sc, placements=replace(sc.placements, noise=0.0),
                   kick_gait=replace(sc.kick_gait, start_jitter_s=0.0))


def nominal_placement(sc: Scenario, placement: int = 0) -> tuple[float, float, float]:
    from .kick_trial import placement_values
    return placement_values(sc, placement)


def sweep_scenario(sc: Scenario, axis: str, offset_m: float, placement: int = 0) -> Scenario:
    """A one-placement, deterministic scenario with the ball `offset_m` along `axis`
    ('x_b' or 'lateral') from placement `placement` of `sc`."""
    if axis not in AXES:
        raise ValueError(f"axis must be one of {AXES}, not {axis!r}")
    x_b, lateral, angle = nominal_placement(sc, placement)
    if axis == "x_b":
        x_b += offset_m
    else:
        lateral += offset_m
    pl = replace(sc.placements, kind="fixed", x_b=(x_b,), lateral=(lateral,), angle=(angle,), count=1, noise=0.0)
    return replace(sc, placements=pl, kick_gait=replace(sc.kick_gait, start_jitter_s=0.0))


# --- tasks and the pool ---------------------------------------------------------
@dataclass(frozen=True)
class Task:
    study: str  # "timestep" | "placement"
    variant: str  # "dt" | "fine" | axis name
    value: float  # the timestep (s) or the offset (m)
    sc: Scenario
    cell: runner.Cell


def _kick_cells(sc: Scenario, backend: str, trials: int, cases: Sequence[str] | None) -> list[runner.Cell]:
    kicks = {k.name for k in sc.kicks}
    if cases:
        unknown = sorted(set(cases) - kicks)
        if unknown:
            raise ValueError(f"unknown kick case(s) {unknown}; the scenario has {sorted(kicks)}")
    wanted = set(cases) if cases else kicks
    return [c for c in runner.cells_for(sc, [backend], trials) if c.case in wanted]


def timestep_tasks(sc: Scenario, backend: str, trials: int | None = None, factor: int = 4,
                   cases: Sequence[str] | None = None) -> list[Task]:
    trials = sc.trials if trials is None else trials
    fine = fine_scenario(sc, factor)
    return ([Task("timestep", "fine", fine.timestep, fine, c) for c in _kick_cells(fine, backend, trials, cases)] +
            [Task("timestep", "dt", sc.timestep, sc, c) for c in _kick_cells(sc, backend, trials, cases)])


def placement_tasks(sc: Scenario, backend: str, offsets_m: Iterable[float], axis: str = "x_b", trial: int = 0,
                    cases: Sequence[str] | None = None, placement: int = 0) -> list[Task]:
    tasks = []
    for off in offsets_m:
        s = sweep_scenario(sc, axis, off, placement)
        tasks += [Task("placement", axis, off, s, replace(c, trial=trial))
                  for c in _kick_cells(s, backend, 1, cases)]
    return tasks


def _work(task: Task) -> tuple[TrialRow, float]:
    row = runner.run_cell(task.sc, task.cell)
    try:
        engine_dt = float(runner._backend(task.cell.backend, task.sc).timestep)  # the one run_cell used (cached)
    except Exception:  # the row already carries the error
        engine_dt = math.nan
    return row, engine_dt


def run_tasks(tasks: list[Task], jobs: int = 1, progress: bool = False) -> list[tuple[Task, TrialRow, float]]:
    """Run every task (each one trial); results in the order of `tasks`. Batched
    backends (MJX) run their cells on the device, one call per scenario variant."""
    results: dict[int, tuple[TrialRow, float]] = {}
    batching = {b: runner._is_batched(b) for b in {t.cell.backend for t in tasks}}
    batched = [i for i, t in enumerate(tasks) if batching[t.cell.backend]]
    pooled = [i for i, t in enumerate(tasks) if not batching[t.cell.backend]]
    from tqdm import tqdm
    bar = tqdm(total=len(tasks), unit="trial", dynamic_ncols=True, desc="convergence", disable=not progress)
    try:
        groups: dict[tuple, list[int]] = {}
        for i in batched:
            t = tasks[i]
            groups.setdefault((t.cell.backend, t.study, t.variant, t.value), []).append(i)
        for idx in groups.values():
            t0 = tasks[idx[0]]
            be = runner._backend(t0.cell.backend, t0.sc)
            by_key = {tasks[i].cell.key(): i for i in idx}
            for row in runner.run_batched(be, t0.sc, [tasks[i].cell for i in idx], {}):
                results[by_key[row.key()]] = (row, float(be.timestep))
                bar.update(1)
        jobs = max(1, min(jobs, len(pooled))) if pooled else 1
        if jobs == 1:
            for i in pooled:
                results[i] = _work(tasks[i])
                bar.update(1)
        elif pooled:
            with ProcessPoolExecutor(max_workers=jobs) as pool:
                futures = {pool.submit(_work, tasks[i]): i for i in pooled}
                for f in as_completed(futures):
                    results[futures[f]] = f.result()
                    bar.update(1)
    finally:
        bar.close()
    return [(t, *results[i]) for i, t in enumerate(tasks)]


# --- statistics -----------------------------------------------------------------
def _num(v) -> float | None:
    """A JSON-safe number: NaN and infinities become None."""
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def _mean_sd(d: np.ndarray) -> tuple[float, float]:
    mean = float(d.mean()) if len(d) else math.nan
    sd = float(d.std(ddof=1)) if len(d) > 1 else math.nan
    return mean, sd


def trial_record(row: TrialRow, engine_dt: float) -> dict:
    return dict(trial=row.trial, placement=row.placement, seed=row.seed, ok=row.ok, error=row.error, fell=row.fell,
                contact=row.contact, ball_distance_m=_num(row.ball_distance_m), ball_x_b_m=_num(row.ball_x_b_m),
                ball_lateral_m=_num(row.ball_lateral_m), launch_speed_mps=_num(row.launch_speed_mps),
                sim_time_s=_num(row.sim_time_s), wall_time_s=_num(row.wall_time_s),
                real_time_factor=_num(row.real_time_factor), engine_timestep_s=_num(engine_dt))


def _cost(rows: list[TrialRow]) -> dict:
    wall = np.array([r.wall_time_s for r in rows], float)
    sim = np.array([r.sim_time_s for r in rows], float)
    return dict(trials=len(rows), wall_s_per_trial=_num(wall.mean()) if len(wall) else None,
                sim_s_per_trial=_num(sim.mean()) if len(sim) else None,
                real_time_factor=_num(sim.sum() / wall.sum()) if len(wall) and wall.sum() > 0 else None)


def summarize_timestep(results: list[tuple[Task, TrialRow, float]], target: float = TIMESTEP_TARGET) -> dict:
    """Per backend and case: mean/SD at dt and at the fine timestep, the relative
    difference of the means, and the paired (same seed) differences."""
    out: dict = {}
    res = [r for r in results if r[0].study == "timestep"]
    for backend in sorted({t.cell.backend for t, _, _ in res}):
        by_case: dict = {}
        cases = list(dict.fromkeys(t.cell.case for t, _, _ in res if t.cell.backend == backend))
        for case in cases:
            mine = [(t, r, e) for t, r, e in res if t.cell.backend == backend and t.cell.case == case]
            side = {}
            for variant in ("dt", "fine"):
                v = [(t, r, e) for t, r, e in mine if t.variant == variant]
                rows = [r for _, r, _ in v]
                d = np.array([r.ball_distance_m for r in rows if r.ok], float)
                mean, sd = _mean_sd(d)
                side[variant] = dict(timestep_s=v[0][0].value if v else None,
                                     engine_timestep_s=_num(v[0][2]) if v else None,
                                     n=len(rows), n_ok=int(len(d)), falls=sum(r.fell for r in rows),
                                     missed=sum(not r.contact for r in rows), errors=sum(not r.ok for r in rows),
                                     mean_m=_num(mean), sd_m=_num(sd), cv=_num(sd / mean) if mean else None,
                                     cost=_cost(rows),
                                     trials=[trial_record(r, e) for _, r, e in sorted(v, key=lambda x: x[0].cell.key())])
            a, b = side["dt"], side["fine"]
            rel = (a["mean_m"] - b["mean_m"]) / b["mean_m"] if a["mean_m"] is not None and b["mean_m"] else math.nan
            # paired by (placement, trial): the same seed at both timesteps
            fine_by = {(t.cell.placement, t.cell.trial): r for t, r, _ in mine if t.variant == "fine"}
            pairs = [(r.ball_distance_m, fine_by[(t.cell.placement, t.cell.trial)].ball_distance_m)
                     for t, r, _ in mine if t.variant == "dt" and (t.cell.placement, t.cell.trial) in fine_by
                     and r.ok and fine_by[(t.cell.placement, t.cell.trial)].ok]
            diff = np.array([p - q for p, q in pairs], float)
            se = float(diff.std(ddof=1) / math.sqrt(len(diff))) if len(diff) > 1 else math.nan
            ok_all = a["errors"] == 0 and b["errors"] == 0 and a["n"] > 0 and b["n"] > 0
            by_case[case] = dict(dt=a, fine=b, rel_diff=_num(rel),
                                 paired_n=len(diff), paired_mean_diff_m=_num(diff.mean()) if len(diff) else None,
                                 paired_se_rel=_num(se / b["mean_m"]) if b["mean_m"] else None,
                                 paired_max_abs_rel=_num(np.max(np.abs(diff)) / b["mean_m"]) if len(diff) and b["mean_m"] else None,
                                 target=target, passed=bool(ok_all and math.isfinite(rel) and abs(rel) <= target))
        out[backend] = by_case
    return out


def step_stats(off_m: Sequence[float], dist: Sequence[float]) -> dict:
    """Largest relative change between neighbouring placements, |d1 - d0| / min(d0, d1)
    (the larger of the two distances is at most that much above the smaller), and
    the sweep's mean, SD and coefficient of variation."""
    d = np.asarray(dist, float)
    o = np.asarray(off_m, float)
    if len(d) < 2 or not np.all(np.isfinite(d)):
        max_rel, at = math.nan, None
    else:
        lo = np.minimum(d[:-1], d[1:])
        with np.errstate(divide="ignore", invalid="ignore"):
            rel = np.where(lo > 0, np.abs(np.diff(d)) / lo, np.where(np.diff(d) == 0, 0.0, np.inf))
        i = int(np.argmax(rel))
        max_rel, at = float(rel[i]), [float(o[i]), float(o[i + 1])]
    mean, sd = _mean_sd(d) if np.all(np.isfinite(d)) else (math.nan, math.nan)
    return dict(max_step_rel=_num(max_rel), max_step_between_m=at, mean_m=_num(mean), sd_m=_num(sd),
                cv=_num(sd / mean) if mean else None, min_m=_num(d.min()) if len(d) else None,
                max_m=_num(d.max()) if len(d) else None)


def summarize_placement(results: list[tuple[Task, TrialRow, float]], target: float = STEP_TARGET) -> dict:
    out: dict = {}
    res = [r for r in results if r[0].study == "placement"]
    for backend in sorted({t.cell.backend for t, _, _ in res}):
        for axis in [a for a in AXES if any(t.variant == a and t.cell.backend == backend for t, _, _ in res)]:
            mine = [(t, r, e) for t, r, e in res if t.cell.backend == backend and t.variant == axis]
            by_case = {}
            for case in dict.fromkeys(t.cell.case for t, _, _ in mine):
                pts = sorted(((t.value, r, e) for t, r, e in mine if t.cell.case == case), key=lambda x: x[0])
                off = [p[0] for p in pts]
                dist = [p[1].ball_distance_m if p[1].ok else math.nan for p in pts]
                st = step_stats(off, dist)
                clean = all(p[1].ok and p[1].contact for p in pts)
                passed = bool(clean and st["max_step_rel"] is not None and st["max_step_rel"] <= target)
                by_case[case] = dict(offsets_m=off, distances_m=[_num(x) for x in dist],
                                     fell=[p[1].fell for p in pts], contact=[p[1].contact for p in pts],
                                     ok=[p[1].ok for p in pts], trial=pts[0][1].trial if pts else None,
                                     seed=pts[0][1].seed if pts else None,
                                     ball_x_b_m=[_num(p[1].ball_x_b_m) for p in pts],
                                     ball_lateral_m=[_num(p[1].ball_lateral_m) for p in pts],
                                     cost=_cost([p[1] for p in pts]), target=target, passed=passed, **st)
            out.setdefault(backend, {})[axis] = by_case
    return out


# --- the public entry points ----------------------------------------------------
def timestep_study(sc: Scenario, backend: str = "mujoco", trials: int | None = None, factor: int = 4,
                   cases: Sequence[str] | None = None, jobs: int = 1, progress: bool = False) -> dict:
    """{case: {...}} for one backend: see `summarize_timestep`."""
    res = run_tasks(timestep_tasks(sc, backend, trials, factor, cases), jobs, progress)
    return summarize_timestep(res).get(backend, {})


def placement_sweep(sc: Scenario, backend: str = "mujoco", offsets_m: Iterable[float] | None = None,
                    axis: str = "x_b", trial: int = 0, cases: Sequence[str] | None = None, jobs: int = 1,
                    placement: int = 0, progress: bool = False) -> dict:
    """{case: {...}} for one backend and axis: see `summarize_placement`."""
    offs = offsets() if offsets_m is None else list(offsets_m)
    res = run_tasks(placement_tasks(sc, backend, offs, axis, trial, cases, placement), jobs, progress)
    return summarize_placement(res).get(backend, {}).get(axis, {})


def study(sc: Scenario, backends: Sequence[str] = ("mujoco",), trials: int | None = None, factor: int = 4,
          offsets_m: Sequence[float] | None = None, axes: Sequence[str] = ("x_b",), sweep_trial: int = 0,
          cases: Sequence[str] | None = None, jobs: int | None = None, placement: int = 0,
          do_timestep: bool = True, do_placement: bool = True, progress: bool = False) -> dict:
    """Both studies for every backend in one process pool; a JSON-ready dict."""
    from dataclasses import asdict

    from .core.controller import ControllerConfig
    from .results import git_commit, host_info
    jobs = jobs or os.cpu_count() or 1
    trials = sc.trials if trials is None else trials
    offs = offsets() if offsets_m is None else list(offsets_m)
    tasks: list[Task] = []
    for b in backends:
        if do_timestep:
            tasks += timestep_tasks(sc, b, trials, factor, cases)
        if do_placement:
            for axis in axes:
                tasks += placement_tasks(sc, b, offs, axis, sweep_trial, cases, placement)
    started = time.time()
    t0 = time.perf_counter()
    res = run_tasks(tasks, jobs, progress)
    wall = time.perf_counter() - t0
    control_dt = ControllerConfig().dt
    dt, fine = sc.timestep, fine_scenario(sc, factor).timestep
    x_b, lateral, angle = nominal_placement(sc, placement)
    return dict(
        scenario=dict(path=sc.path, name=sc.name, trials=sc.trials, seed=sc.seed, config=asdict(sc)),
        backends=list(backends), engines=runner.engine_versions(list(backends)), commit=git_commit(), host=host_info(),
        started=started, wall_time_s=wall, jobs=jobs, trials=trials,
        timesteps=dict(dt=dt, fine=fine, factor=factor, control_dt=control_dt,
                       decimation_dt=control_dt / dt, decimation_fine=control_dt / fine),
        placement=dict(nominal=dict(x_b=x_b, lateral=lateral, angle=angle), index=placement, axes=list(axes),
                       offsets_m=offs, trial=sweep_trial, noise=0.0, start_jitter_s=0.0),
        targets=dict(timestep_rel=TIMESTEP_TARGET, placement_step_rel=STEP_TARGET),
        timestep=summarize_timestep(res) if do_timestep else {},
        placement_sweep=summarize_placement(res) if do_placement else {})
