"""Tune a kick honestly: search its free parameters for the strongest kick that
does not make the robot fall. The waveform baseline's amplitude and timing
(default), or the maximum-impulse kick's extension angle and knee modifier
(`--approach max_impulse`: the share of Eq. 4's acceleration, extension angle,
knee modifier and omega_k; everything else comes from Eqs. 1-9).

Procedure: every combination of the grid below is run as one [[kick]] approach of
the paper scenario (same gait, ball placement and noise, `--trials` seeded trials
each) on MuJoCo; configurations with any fall or any missed ball are discarded, and
the one with the largest mean ball distance wins. It prints the ranking and the
[[kick]] table to put in the scenarios.
"""
import argparse
import itertools
import tomllib
from pathlib import Path

import numpy as np

from kickbench.runner import default_jobs, run
from kickbench.scenario import parse

ROOT = Path(__file__).resolve().parents[1]
GRIDS = {
    "waveform": dict(forward=[0.10, 0.15, 0.20, 0.25, 0.30], peak=[0.5, 0.6, 0.7], width=[0.3, 0.4, 0.5],
                     backswing=[0.0, 0.05, 0.10], lift=[0.03]),
    "max_impulse": dict(alpha_scale=[0.4, 0.7, 1.0], theta_ext=[0.05, 0.15], knee_gain=[-0.9, -0.6, -0.3, 0.0],
                        omega_k=[3.0, 3.87]),
}


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper_table1.toml"))
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--jobs", type=int, default=default_jobs())
    ap.add_argument("--approach", choices=sorted(GRIDS), default="waveform")
    ap.add_argument("--out", help="results directory (default results/tune_<approach>)")
    args = ap.parse_args()
    args.out = args.out or str(ROOT / "results" / f"tune_{args.approach}")
    GRID = GRIDS[args.approach]
    data = tomllib.loads(Path(args.scenario).read_text())
    data["scenario"]["name"] = f"tune_{args.approach}"
    combos = [dict(zip(GRID, v)) for v in itertools.product(*GRID.values())]
    data["kick"] = [dict(name=f"c{i:03d}", approach=args.approach, **c) for i, c in enumerate(combos)]
    sc = parse(data, args.scenario + " (tuning grid)")
    rows = run(sc, ["mujoco"], args.trials, args.jobs, Path(args.out))
    ranking = []
    for i, c in enumerate(combos):
        rs = [r for r in rows if r.case == f"c{i:03d}"]
        falls = sum(r.fell for r in rs)
        missed = sum(not r.contact for r in rs)
        ok = all(r.ok for r in rs)
        ranking.append((falls == 0 and missed == 0 and ok, float(np.mean([r.ball_distance_m for r in rs])), falls, missed, c))
    ranking.sort(key=lambda x: (x[0], x[1]), reverse=True)
    print(f"{'valid':6s} {'mean m':>7s} {'falls':>5s} {'missed':>6s}  parameters")
    for valid, d, f, m, c in ranking:
        print(f"{str(valid):6s} {d:7.2f} {f:5d} {m:6d}  {c}")
    best = next((r for r in ranking if r[0]), None)
    if best is None:
        print("\nno configuration kicked without a fall")
        return 1
    print("\nchosen (strongest without a fall):")
    print(f"[[kick]]\nname = \"{args.approach}\"\napproach = \"{args.approach}\"")
    for k, v in best[4].items():
        print(f"{k} = {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
