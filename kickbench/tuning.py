"""Honest tuning of a kick's free parameters (tools/tune_kick.py is its command line).

The protocol, so that a tuned kick's score is not flattered by the search:

1. **Search.** Every configuration of the grid runs `trials` (>= 5) trials per ball
   placement on the *search seeds*: the scenario's seed replaced by
   `derive_seed(seed, TUNE_SALT)`. Each configuration runs as the only [[kick]] of
   its own scenario variant (`dataclasses.replace`), so its trial i gets the runner's
   seed `trial_seed(variant, 0, placement, i)`: the same seed for every configuration
   (common random numbers: configurations are compared on the same placement noise
   and start phase).
2. **Validity.** A configuration is valid only with no fall, no missed ball and no
   simulation error over all its trials.
3. **Held-out.** The `top_k` (5) valid configurations by search mean run again on
   `holdout_trials` (20) trials on the *held-out seeds*
   (`derive_seed(seed, HOLDOUT_SALT)`). The winner is the best held-out mean among
   those still valid there.

Before anything runs, the evaluation seeds of the original scenario (every case,
placement and trial 0..max(trials, EVAL_TRIALS_CHECKED)-1, exactly as
kickbench.runner seeds them) and the seeds of both stages are computed, and
`check_disjoint` raises `SeedCollision` if any seed is shared between two of the
three sets. After the runs, every row's recorded seed is checked against the plan.

Random placements (`[placement] kind = "random"`) are drawn from the scenario's seed
too (kick_trial.placement_values), so the tuning stages see fresh draws from the same
ranges, not the evaluation's placements.
"""
from __future__ import annotations

import itertools
import math
import shlex
import sys
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from .results import TrialRow, git_commit, write_run_json
from .runner import Cell, run_cell
from .seeds import trial_seed
from .scenario import Scenario, parse

GRIDS = {
    # Each axis brackets its optimum (peak 0.8 and theta_ext 0.0 added when the optimum sat
    # on the old grid's edge; peak 0.9, the scenario's largest, and alpha_scale 0.3 and 0.5 when
    # adult135_pk's optima sat at 0.8 and 0.4); alpha_scale reaches down to 0.1 since tau_h
    # is the running robot's (adult135_pk's thigh + shank give 4x the serial hip's torque,
    # so its optimum, 0.7 of the serial tau_h, is 0.18 of its own);
    # width stops at the scenario's largest allowed half-width, 0.5.
    "waveform": dict(forward=[0.10, 0.15, 0.20, 0.25, 0.30], peak=[0.5, 0.6, 0.7, 0.8, 0.9], width=[0.3, 0.4, 0.5],
                     backswing=[0.0, 0.05, 0.10, 0.15], lift=[0.03]),
    "max_impulse": dict(alpha_scale=[0.1, 0.15, 0.2, 0.25, 0.3, 0.5, 0.7, 1.0], theta_ext=[0.0, 0.05, 0.15], knee_gain=[-0.9, -0.6, -0.3, 0.0],
                        omega_k=[3.0, 3.87]),
}
MIN_TRIALS = 5  # fewer trials per configuration overstate the winner (issue 10: 3.76 m on 2 trials, 2.69 m on 10)
DEFAULT_TRIALS = 5
DEFAULT_HOLDOUT_TRIALS = 20
DEFAULT_TOP_K = 5
TUNE_SALT = 0x7475_6E65  # "tune"
HOLDOUT_SALT = 0x686F_6C64  # "hold"
EVAL_TRIALS_CHECKED = 1024  # evaluation trials checked at least (issue 10: 100 per CPU engine, 1024 on MJX)


class SeedCollision(RuntimeError):
    """A tuning seed equals an evaluation seed (or the two tuning stages share one)."""


class TuningError(ValueError):
    """Invalid tuning arguments (too few trials, unknown grid key, ...)."""


# --- seeds -------------------------------------------------------------------------
def derive_seed(seed: int, salt: int) -> int:
    """A scenario seed for a tuning stage, derived from the evaluation seed and a salt."""
    return int(np.random.SeedSequence([seed, salt]).generate_state(1)[0])


def _n_place(sc: Scenario) -> int:
    return 1 if sc.placements is None else sc.placements.n


def stage_trial_seeds(sc: Scenario, stage_seed: int, trials: int) -> list[int]:
    """The runner's seeds of a tuning stage, ordered (placement, trial): every
    configuration runs as case 0 of a variant whose scenario seed is `stage_seed`."""
    v = replace(sc, seed=stage_seed)
    return [trial_seed(v, 0, p, t) for p in range(_n_place(sc)) for t in range(trials)]


def evaluation_seeds(sc: Scenario, trials: int | None = None) -> set[int]:
    """Every seed kickbench.runner gives the scenario's own cells (walks: placement 0;
    kicks: every placement), for trials 0 .. max(sc.trials, trials) - 1."""
    n = max(sc.trials, EVAL_TRIALS_CHECKED if trials is None else trials)
    seeds = set()
    for ci, _ in enumerate(sc.walks):
        seeds.update(trial_seed(sc, ci, 0, t) for t in range(n))
    for ki, _ in enumerate(sc.kicks):
        ci = len(sc.walks) + ki
        seeds.update(trial_seed(sc, ci, p, t) for p in range(_n_place(sc)) for t in range(n))
    return seeds


def check_disjoint(sets: dict[str, Iterable[int]]) -> None:
    """Raise SeedCollision if any two of the named seed sets share a seed, or if a
    stage repeats a seed within itself."""
    named = {}
    for name, seeds in sets.items():
        seeds = list(seeds)
        if len(set(seeds)) != len(seeds):
            raise SeedCollision(f"the {name} seeds repeat a seed within themselves")
        named[name] = set(seeds)
    for (a, sa), (b, sb) in itertools.combinations(named.items(), 2):
        common = sa & sb
        if common:
            raise SeedCollision(f"{len(common)} seed(s) shared by the {a} and the {b} seeds, e.g. {min(common)}: "
                                "tuning would be scored on evaluation trials")


@dataclass(frozen=True)
class SeedPlan:
    evaluation_seed: int
    search_seed: int  # scenario seed of stage 1
    holdout_seed: int  # scenario seed of stage 2
    search_trial_seeds: tuple[int, ...]  # (placement, trial) order
    holdout_trial_seeds: tuple[int, ...]
    evaluation_trials_checked: int
    evaluation_seeds_checked: int


def plan_seeds(sc: Scenario, trials: int, holdout_trials: int, derive: Callable[[int, int], int] = derive_seed,
               eval_trials: int | None = None) -> SeedPlan:
    """The seeds of both stages, checked disjoint from each other and from the
    evaluation's; raises SeedCollision otherwise."""
    s1, s2 = derive(sc.seed, TUNE_SALT), derive(sc.seed, HOLDOUT_SALT)
    seeds1 = stage_trial_seeds(sc, s1, trials)
    seeds2 = stage_trial_seeds(sc, s2, holdout_trials)
    ev = evaluation_seeds(sc, eval_trials)
    check_disjoint({"evaluation": ev, "stage-1 search": seeds1, "stage-2 held-out": seeds2})
    return SeedPlan(sc.seed, s1, s2, tuple(seeds1), tuple(seeds2),
                    max(sc.trials, EVAL_TRIALS_CHECKED if eval_trials is None else eval_trials), len(ev))


# --- grid --------------------------------------------------------------------------
def parse_grid_overrides(approach: str, items: Iterable[str]) -> dict[str, list[float]]:
    """`key=v1,v2,...` strings into a grid override; keys must be in GRIDS[approach]."""
    allowed = GRIDS[approach]
    out = {}
    for item in items:
        key, sep, vals = item.partition("=")
        key = key.strip()
        if not sep or key not in allowed:
            raise TuningError(f"--grid {item!r}: expected KEY=V1,V2,... with KEY one of {sorted(allowed)} "
                              f"(approach {approach!r})")
        try:
            values = [float(v) for v in vals.split(",") if v.strip()]
        except ValueError:
            raise TuningError(f"--grid {item!r}: values must be numbers separated by commas") from None
        if not values or len(set(values)) != len(values):
            raise TuningError(f"--grid {item!r}: give one or more distinct values")
        out[key] = values
    return out


def configurations(sc: Scenario, approach: str, grid: dict[str, list[float]]):
    """The grid's configurations as KickApproach entries named c000, c001, ...,
    each validated by the scenario parser (ranges, the hip limit of the swing).
    Returns (kicks, combos, excluded): excluded lists {params, reason} of the grid
    points the parser refuses (e.g. a swing beyond the hip's joint range)."""
    from .scenario import ScenarioError
    if approach not in GRIDS:
        raise TuningError(f"approach {approach!r}: expected one of {sorted(GRIDS)}")
    pl = sc.placements
    kicks, combos, excluded = [], [], []
    for v in itertools.product(*grid.values()):
        c = dict(zip(grid, v))
        data = {"scenario": {"name": "tuning grid"}, "robot": {"name": sc.robot},  # the swing limit is the robot's
                "kick": [dict(name=f"c{len(kicks):03d}", approach=approach, **c)]}
        if pl is not None:
            data["placement"] = dict(kind=pl.kind, x_b=list(pl.x_b), lateral=list(pl.lateral), angle=list(pl.angle),
                                     count=pl.count, noise=pl.noise)
        try:
            kicks += parse(data, f"{sc.path} (tuning grid)").kicks
            combos.append(c)
        except ScenarioError as e:
            excluded.append(dict(params=c, reason=str(e).split(": ", 1)[-1]))
    return kicks, combos, excluded


# --- running -----------------------------------------------------------------------
def _task(args) -> TrialRow:
    sc, cell, stamp = args
    return run_cell(sc, cell, stamp)


def _variant(sc: Scenario, stage: str, seed: int, kick) -> Scenario:
    return replace(sc, name=f"{sc.name}_tuning_{stage}", seed=seed, walks=(), kicks=(kick,))


def run_stage(sc: Scenario, kicks, stage: str, stage_seed: int, trials: int, backend: str, stamp: dict,
              pool=None, progress: bool = False) -> dict[str, list[TrialRow]]:
    """Run every kick of `kicks` (placements x trials) as case 0 of its own variant
    with scenario seed `stage_seed`; rows per kick name, ordered (placement, trial)."""
    from .runner import _backend, _is_batched, run_batched
    tasks = [(_variant(sc, stage, stage_seed, k), Cell(backend, k.name, p, t), stamp)
             for k in kicks for p in range(_n_place(sc)) for t in range(trials)]
    rows: dict[tuple, TrialRow] = {}
    from tqdm import tqdm
    bar = tqdm(total=len(tasks), unit="trial", disable=not progress, dynamic_ncols=True, desc=stage)
    try:
        if _is_batched(backend):  # e.g. MJX: one batch per configuration, in this process
            for k in kicks:
                v = _variant(sc, stage, stage_seed, k)
                for r in run_batched(_backend(backend, v), v, [c for _, c, _ in tasks if c.case == k.name], stamp):
                    rows[r.key()] = r
                    bar.update(1)
        elif pool is None:
            for t in tasks:
                r = _task(t)
                rows[r.key()] = r
                bar.update(1)
        else:
            from concurrent.futures import as_completed
            for f in as_completed([pool.submit(_task, t) for t in tasks]):
                r = f.result()
                rows[r.key()] = r
                bar.update(1)
    finally:
        bar.close()
    return {k.name: [rows[c.key()] for _, c, _ in tasks if c.case == k.name] for k in kicks}


def summarize(name: str, params: dict, rows: list[TrialRow]) -> dict:
    d = np.array([r.ball_distance_m for r in rows if r.ok], float)
    d = d[np.isfinite(d)]
    falls = sum(r.fell for r in rows)
    misses = sum(r.ok and not r.contact for r in rows)
    errors = sum(not r.ok for r in rows)
    nan = float("nan")
    return dict(config=name, params=params, n=len(rows), mean_m=float(d.mean()) if d.size else nan,
                sd_m=float(d.std(ddof=1)) if d.size > 1 else nan, min_m=float(d.min()) if d.size else nan,
                max_m=float(d.max()) if d.size else nan, falls=falls, misses=misses, errors=errors,
                valid=bool(rows) and falls == 0 and misses == 0 and errors == 0,
                distances_m=[float(r.ball_distance_m) for r in rows], seeds=[int(r.seed) for r in rows],
                error_messages=sorted({r.error for r in rows if r.error}))


def _rank_key(s: dict):
    return (s["valid"], s["mean_m"] if math.isfinite(s["mean_m"]) else -math.inf)


@dataclass
class TuningResult:
    approach: str
    backend: str
    grid: dict
    trials: int
    holdout_trials: int
    top_k: int
    seeds: SeedPlan
    search: list  # summaries, ranked (valid first, by mean)
    holdout: list  # summaries of the re-run configurations, ranked
    winner: dict | None  # the held-out summary of the winner
    scenario_path: str
    scenario: dict
    commit: str
    engine_version: str
    command: str
    files: dict = field(default_factory=dict)
    excluded: list = field(default_factory=list)  # grid points the scenario parser refuses, with the reason


def tune(sc: Scenario, approach: str, grid: dict[str, list[float]] | None = None, trials: int = DEFAULT_TRIALS,
         holdout_trials: int = DEFAULT_HOLDOUT_TRIALS, top_k: int = DEFAULT_TOP_K, backend: str = "mujoco",
         jobs: int = 1, out: Path | str | None = None, command: str | None = None, progress: bool = False,
         derive: Callable[[int, int], int] = derive_seed) -> TuningResult:
    """Run the protocol (module docstring) on scenario `sc`; `grid` overrides keys of
    GRIDS[approach]. With `out`, writes tuning_<approach>.json and .md there."""
    if approach not in GRIDS:
        raise TuningError(f"approach {approach!r}: expected one of {sorted(GRIDS)}")
    if trials < MIN_TRIALS:
        raise TuningError(f"trials = {trials}: the search needs at least {MIN_TRIALS} trials per configuration "
                          f"(fewer overstate the winner)")
    if holdout_trials < MIN_TRIALS:
        raise TuningError(f"holdout_trials = {holdout_trials}: the held-out stage needs at least {MIN_TRIALS} trials")
    if top_k < 1:
        raise TuningError(f"top_k = {top_k}: re-run at least one configuration")
    if sc.placements is None or sc.kick_gait is None:
        raise TuningError(f"{sc.path}: the scenario has no kick setup ([placement], [kick_gait])")
    unknown = set(grid or {}) - set(GRIDS[approach])
    if unknown:
        raise TuningError(f"grid keys {sorted(unknown)}: expected keys of {sorted(GRIDS[approach])}")
    full_grid = {k: list((grid or {}).get(k, v)) for k, v in GRIDS[approach].items()}
    kicks, combos, excluded = configurations(sc, approach, full_grid)
    params = {k.name: c for k, c in zip(kicks, combos)}
    seeds = plan_seeds(sc, trials, holdout_trials, derive)

    from .runner import engine_versions
    engine = engine_versions([backend])[backend]
    commit = git_commit()
    stamp = dict(engines={backend: engine}, commit=commit)
    pool = None
    if jobs > 1:
        from concurrent.futures import ProcessPoolExecutor
        pool = ProcessPoolExecutor(max_workers=jobs)
    try:
        rows1 = run_stage(sc, kicks, "search", seeds.search_seed, trials, backend, stamp, pool, progress)
        _check_rows(rows1, seeds.search_trial_seeds, "stage-1 search")
        search = sorted((summarize(n, params[n], rs) for n, rs in rows1.items()), key=_rank_key, reverse=True)
        chosen = [s["config"] for s in search if s["valid"]][:top_k]
        by_name = {k.name: k for k in kicks}
        rows2 = run_stage(sc, [by_name[n] for n in chosen], "holdout", seeds.holdout_seed, holdout_trials, backend,
                          stamp, pool, progress) if chosen else {}
        _check_rows(rows2, seeds.holdout_trial_seeds, "stage-2 held-out")
    finally:
        if pool is not None:
            pool.shutdown()
    s1 = {s["config"]: s for s in search}
    holdout = sorted((dict(summarize(n, params[n], rs), search_mean_m=s1[n]["mean_m"]) for n, rs in rows2.items()),
                     key=_rank_key, reverse=True)
    winner = next((s for s in holdout if s["valid"]), None)
    res = TuningResult(approach=approach, backend=backend, grid=full_grid, trials=trials,
                       holdout_trials=holdout_trials, top_k=top_k, seeds=seeds, search=search, holdout=holdout,
                       winner=winner, scenario_path=_repo_path(sc.path), scenario=asdict(sc), commit=commit,
                       engine_version=engine, excluded=excluded,
                       command=command or f"kickbench.tuning.tune(approach={approach!r}, grid={grid!r}, "
                                          f"trials={trials}, holdout_trials={holdout_trials}, top_k={top_k})")
    if out is not None:
        write_reports(res, Path(out))
    return res


def _repo_path(path) -> str:
    """The scenario's path relative to the repository when it lies inside it."""
    root = Path(__file__).resolve().parents[1]
    try:
        return str(Path(path).resolve().relative_to(root))
    except ValueError:
        return str(path)


def _check_rows(rows: dict[str, list[TrialRow]], planned: tuple[int, ...], stage: str) -> None:
    """Every configuration's trials ran on exactly the planned seeds, in order
    (common random numbers, and what was checked disjoint is what ran)."""
    for name, rs in rows.items():
        got = tuple(int(r.seed) for r in rs)
        if got != planned:
            raise SeedCollision(f"{stage}: configuration {name} ran on seeds {got[:3]}..., not the planned "
                                f"{planned[:3]}...")


# --- reports -----------------------------------------------------------------------
def _f(v: float, nd: int = 2) -> str:
    return "-" if not math.isfinite(v) else f"{v:.{nd}f}"


def _params(p: dict) -> str:
    return ", ".join(f"{k}={v:g}" for k, v in p.items())


def table(summaries: list[dict], holdout: bool = False) -> str:
    head = ["rank", "config", "parameters", "trials", "mean m", "SD m", "min m", "max m", "falls", "misses",
            "errors", "valid"]
    if holdout:
        head.insert(4, "search mean m")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for i, s in enumerate(summaries, 1):
        cells = [str(i), s["config"], _params(s["params"]), str(s["n"]), _f(s["mean_m"]), _f(s["sd_m"]),
                 _f(s["min_m"]), _f(s["max_m"]), str(s["falls"]), str(s["misses"]), str(s["errors"]),
                 "yes" if s["valid"] else "no"]
        if holdout:
            cells.insert(4, _f(s["search_mean_m"]))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def kick_toml(res: TuningResult) -> str:
    if res.winner is None:
        return ""
    lines = ["[[kick]]", f'name = "{res.approach}"', f'approach = "{res.approach}"',
             f"# tuned by tools/tune_kick.py: best held-out mean {res.winner['mean_m']:.2f} m over "
             f"{res.winner['n']} trials (search {res.winner['search_mean_m']:.2f} m over "
             f"{next(s['n'] for s in res.search if s['config'] == res.winner['config'])})"]
    lines += [f"{k} = {v!r}" for k, v in res.winner["params"].items()]
    return "\n".join(lines)


def disjoint_sentence(res: TuningResult) -> str:
    s = res.seeds
    return (f"The search seeds (scenario seed {s.search_seed}, {len(s.search_trial_seeds)} trial seeds) and the "
            f"held-out seeds (scenario seed {s.holdout_seed}, {len(s.holdout_trial_seeds)} trial seeds) are "
            f"disjoint from each other and from all {s.evaluation_seeds_checked} evaluation seeds of "
            f"{res.scenario_path} (seed {s.evaluation_seed}, every case and placement, trials 0-"
            f"{s.evaluation_trials_checked - 1}), checked seed by seed before the runs.")


def markdown(res: TuningResult) -> str:
    n_cfg = len(res.search)
    out = [f"# Tuning: {res.approach} on {res.backend}", "",
           f"Scenario `{res.scenario_path}` ({res.scenario['name']}), commit `{res.commit}`, "
           f"{res.backend} {res.engine_version}.", "",
           "Command:", "", "```", res.command, "```", "",
           disjoint_sentence(res), "",
           f"Protocol: {n_cfg} configurations x {res.trials} trials on the search seeds (common random numbers: "
           f"trial i of every configuration has the same seed); valid = no fall, no miss, no error; the top "
           f"{res.top_k} valid by search mean re-run on {res.holdout_trials} held-out trials; the winner is the best "
           f"held-out mean still valid.", "",
           "Grid: " + "; ".join(f"{k} = {v}" for k, v in res.grid.items()), "",
           *([f"Excluded by the scenario's checks ({len(res.excluded)} grid points, not run): "
              + "; ".join(", ".join(f"{k}={v:g}" for k, v in e["params"].items()) for e in res.excluded)
              + f". First reason: {res.excluded[0]['reason']}", ""] if res.excluded else []),
           f"## Stage 1: search ({res.trials} trials per configuration)", "", table(res.search), "",
           f"## Stage 2: held-out ({res.holdout_trials} trials per configuration)", "",
           table(res.holdout, holdout=True) if res.holdout else "No valid configuration in the search.", "",
           "## Chosen", ""]
    if res.winner is None:
        out.append("No configuration stayed valid on the held-out seeds: nothing chosen.")
    else:
        out += ["```toml", kick_toml(res), "```"]
    return "\n".join(out) + "\n"


def report_dict(res: TuningResult) -> dict:
    d = asdict(res)
    d["seeds"]["derivation"] = (f"scenario seed -> int(SeedSequence([seed, salt]).generate_state(1)[0]), "
                                f"salt {TUNE_SALT:#x} (search) and {HOLDOUT_SALT:#x} (held-out); trial seeds "
                                f"kickbench.runner.trial_seed(variant, 0, placement, trial)")
    d["seeds"]["disjoint_from_evaluation"] = True
    d["seeds"]["search_seeds_used"] = sorted({x for s in res.search for x in s["seeds"]})
    d["seeds"]["holdout_seeds_used"] = sorted({x for s in res.holdout for x in s["seeds"]})
    d["chosen_toml"] = kick_toml(res)
    return d


def write_reports(res: TuningResult, out: Path) -> tuple[Path, Path]:
    out.mkdir(parents=True, exist_ok=True)
    jp, mp = out / f"tuning_{res.approach}.json", out / f"tuning_{res.approach}.md"
    res.files = {"json": str(jp), "md": str(mp)}
    write_run_json(jp, report_dict(res))
    mp.write_text(markdown(res))
    return jp, mp


def command_line(argv: list[str] | None = None) -> str:
    argv = sys.argv if argv is None else argv
    return shlex.join([".venv/bin/python", *argv])
