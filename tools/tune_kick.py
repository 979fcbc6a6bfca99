"""Tune a kick honestly: search its free parameters for the strongest kick that
does not make the robot fall. The waveform baseline's amplitude and timing
(default), or the maximum-impulse kick's share of Eq. 4's acceleration, extension
angle, knee modifier and omega_k (`--approach max_impulse`; everything else comes
from Eqs. 1-9).

Protocol (kickbench/tuning.py): every grid configuration runs `--trials` (>= 5)
trials on search seeds, the same seeds for every configuration; configurations with
any fall, missed ball or error are discarded; the top `--top-k` (5) by search mean
re-run on `--holdout-trials` (20) held-out seeds; the best held-out mean wins. Both
seed sets are derived from the scenario's seed and checked disjoint from every
evaluation seed of the scenario before anything runs. Writes
OUT/tuning_<approach>.json and .md (default OUT = reports/tuning) and prints the
tables and the [[kick]] table to put in the scenarios.
"""
import argparse
from pathlib import Path

from kickbench import tuning
from kickbench.runner import default_jobs
from kickbench.scenario import ScenarioError, load

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper_table1.toml"))
    ap.add_argument("--approach", choices=sorted(tuning.GRIDS), default="waveform")
    ap.add_argument("--trials", type=int, default=tuning.DEFAULT_TRIALS,
                    help=f"search trials per configuration (at least {tuning.MIN_TRIALS})")
    ap.add_argument("--holdout-trials", type=int, default=tuning.DEFAULT_HOLDOUT_TRIALS,
                    help=f"held-out trials per re-run configuration (at least {tuning.MIN_TRIALS})")
    ap.add_argument("--top-k", type=int, default=tuning.DEFAULT_TOP_K,
                    help="valid configurations re-run on the held-out seeds")
    ap.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2,...",
                    help="replace one grid axis (repeatable), e.g. --grid forward=0.10,0.15")
    ap.add_argument("--backend", default="mujoco")
    ap.add_argument("--jobs", type=int, default=default_jobs())
    ap.add_argument("--out", default=str(ROOT / "reports" / "tuning"),
                    help="directory for tuning_<approach>.json / .md (default reports/tuning)")
    ap.add_argument("--quiet", action="store_true", help="no progress bars")
    args = ap.parse_args(argv)
    if args.trials < tuning.MIN_TRIALS:
        ap.error(f"--trials {args.trials}: honest tuning needs at least {tuning.MIN_TRIALS} trials per "
                 f"configuration (issue 10: a 2-trial winner's 3.76 m was 2.69 m over 10 trials)")
    if args.holdout_trials < tuning.MIN_TRIALS:
        ap.error(f"--holdout-trials {args.holdout_trials}: the held-out stage needs at least {tuning.MIN_TRIALS} trials")
    if args.top_k < 1:
        ap.error(f"--top-k {args.top_k}: re-run at least one configuration")
    try:
        grid = tuning.parse_grid_overrides(args.approach, args.grid)
        sc = load(args.scenario)
    except (tuning.TuningError, ScenarioError) as e:
        ap.error(str(e))
    from kickbench.backends.registry import BackendUnavailable, backend_info
    try:
        info = backend_info(args.backend)
    except BackendUnavailable as e:
        ap.error(str(e))
    if not info.available:
        ap.error(f"backend {args.backend!r} is unavailable: {info.version}")

    try:
        res = tuning.tune(sc, args.approach, grid, trials=args.trials, holdout_trials=args.holdout_trials,
                          top_k=args.top_k, backend=args.backend, jobs=args.jobs, out=Path(args.out),
                          command=tuning.command_line(), progress=not args.quiet)
    except (tuning.TuningError, ScenarioError) as e:
        ap.error(str(e))
    print(f"\nStage 1: search ({res.trials} trials per configuration)\n")
    print(tuning.table(res.search))
    print(f"\nStage 2: held-out ({res.holdout_trials} trials per configuration)\n")
    print(tuning.table(res.holdout, holdout=True) if res.holdout else "no valid configuration in the search")
    print("\n" + tuning.disjoint_sentence(res))
    print(f"\nwrote {res.files['json']} and {res.files['md']}")
    if res.winner is None:
        print("\nno configuration kicked without a fall, a miss or an error on the held-out seeds")
        return 1
    print("\nchosen (best held-out mean, no fall, no miss):")
    print(tuning.kick_toml(res))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
