"""How big a cluster the shipped sweeps need: trials x measured seconds per trial.

Seconds per trial come from a results directory's rows (`wall_time_s` of ok rows, median
per backend and case; a case missing there takes its backend's median over all cases).
Trial counts come from each scenario file (cases x placements x trials), on every CPU
engine that the results measured, at the scenario's own trial count or `--trials`.

    python tools/cluster_sizing.py --measured reports/cross_engine [--trials 100] [--cores 2 64 512]
"""
from __future__ import annotations

import argparse
import statistics
import sys
from collections import defaultdict
from pathlib import Path

from kickbench.results import read_rows
from kickbench.runner import cells_for
from kickbench.scenario import load

REPO = Path(__file__).resolve().parents[1]


def seconds_per_trial(run_dir: Path) -> tuple[dict, dict]:
    """(median wall s per (backend, case), median per backend) over the ok rows."""
    by_case, by_backend = defaultdict(list), defaultdict(list)
    for r in read_rows(run_dir / "trials.csv"):
        if r.ok:
            by_case[(r.backend, r.case)].append(r.wall_time_s)
            by_backend[r.backend].append(r.wall_time_s)
    return ({k: statistics.median(v) for k, v in by_case.items()},
            {k: statistics.median(v) for k, v in by_backend.items()})


def sizing(scenario: Path, backends: list[str], trials: int | None, per_case: dict, per_backend: dict) -> dict:
    sc = load(scenario)
    cells = cells_for(sc, backends, trials or sc.trials)
    cpu_s = defaultdict(float)
    for c in cells:
        cpu_s[c.backend] += per_case.get((c.backend, c.case), per_backend[c.backend])
    return dict(scenario=sc.name, trials_per_engine=len(cells) // len(backends), cpu_s=dict(cpu_s))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--measured", type=Path, default=REPO / "reports" / "cross_engine",
                    help="a results directory whose rows give the seconds per trial")
    ap.add_argument("--trials", type=int, default=None, help="trials per case (default: each scenario's own)")
    ap.add_argument("--cores", type=int, nargs="+", default=[2, 64, 512], help="worker cores to size for")
    ap.add_argument("scenarios", nargs="*", type=Path,
                    help="scenario files (default: the shipped CPU scenarios with kicks)")
    args = ap.parse_args(argv)
    per_case, per_backend = seconds_per_trial(args.measured)
    backends = sorted(per_backend)
    files = args.scenarios or sorted(p for p in (REPO / "scenarios").glob("*.toml")
                                     if "mjx" not in p.stem and p.stem != "walk")
    print(f"Seconds per trial: median wall time of the ok rows in {args.measured} "
          f"(one single-threaded worker per core): " +
          ", ".join(f"{b} {per_backend[b]:.2f} s" for b in backends) + ".\n")
    head = "| scenario | trials per engine | " + " | ".join(f"{b} CPU h" for b in backends) + " | all engines CPU h | " + \
        " | ".join(f"wall on {n} cores" for n in args.cores) + " |"
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    for f in files:
        try:
            s = sizing(f, backends, args.trials, per_case, per_backend)
        except Exception as e:  # a scenario this tool cannot size is named, not fatal
            print(f"| {f.stem} | not sized: {e} |", file=sys.stderr)
            continue
        total = sum(s["cpu_s"].values())
        walls = []
        for n in args.cores:
            w = max(total / n, max(per_backend.values()))  # no faster than one trial
            walls.append(f"{w / 3600:.1f} h" if w >= 3600 else f"{w / 60:.0f} min" if w >= 60 else f"{w:.0f} s")
        print(f"| {s['scenario']} | {s['trials_per_engine']} | " +
              " | ".join(f"{s['cpu_s'][b] / 3600:.2f}" for b in backends) + f" | {total / 3600:.2f} | " +
              " | ".join(walls) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
