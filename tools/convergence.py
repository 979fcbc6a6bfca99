"""Convergence study of the kick distance (issue 9, item 5): timestep and ball placement.

1. Timestep: every kick cell of the scenario (same seeds and trial numbers as
   `kickbench run`) at the scenario's timestep dt and at dt/4; per case the mean and
   SD at both and the relative difference of the means (target: within 5 %).
2. Placement: per kick case, the ball's x_b moved from -5 to +5 mm in 0.5 mm steps
   (21 placements), placement noise and start jitter off, one trial index: a
   deterministic distance(offset). Largest change between neighbouring placements
   (target: at most 10 %) and the coefficient of variation over the sweep.
   `--lateral` adds the same sweep of the lateral offset.

Writes OUT/convergence.json (every number), OUT/convergence.md (tables, pass/fail,
how to rerun) and OUT/placement_sweep.png. The core is kickbench.convergence.

    .venv/bin/python tools/convergence.py                      # full study, MuJoCo
    .venv/bin/python tools/convergence.py --backend mujoco --backend pybullet --backend dart --lateral
    .venv/bin/python tools/convergence.py --quick --out /tmp/conv   # 2 trials, 5 placements
"""
from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _rel(p) -> str:
    try:
        return str(Path(p).resolve().relative_to(ROOT))
    except ValueError:
        return str(p)


def _f(v, fmt=".3f") -> str:
    return "–" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, fmt)


def _pct(v, fmt="+.1f") -> str:
    return "–" if v is None else format(100 * v, fmt) + " %"


def _verdict(passed: bool) -> str:
    return "**pass**" if passed else "**FAIL**"


def markdown(res: dict, command: str, full_command: str, quick: bool) -> str:
    ts, pl = res["timesteps"], res["placement"]
    L = [f"# Convergence study: `{res['scenario']['name']}`", ""]
    if quick:
        L += ["> **Quick mode** (`--quick`): few trials and a short sweep, a smoke test of the tool. "
              "The numbers below are not the study; run the full command at the end.", ""]
    L += [f"- scenario: `{_rel(res['scenario']['path'])}` (seed {res['scenario']['seed']}, "
          f"{res['scenario']['trials']} trials per case in a normal run)",
          f"- engines: " + ", ".join(f"{b} {v}" for b, v in res["engines"].items()),
          f"- commit: `{res['commit']}`",
          f"- written: {datetime.now(timezone.utc).isoformat(timespec='seconds')}, "
          f"{res['jobs']} processes on {res['host']['cpus']} CPUs ({res['host']['node']}), "
          f"study wall time {res['wall_time_s']:.0f} s",
          f"- timesteps: dt = {ts['dt']:g} s against dt/{ts['factor']} = {ts['fine']:g} s "
          f"(control period {ts['control_dt']:g} s: {ts['decimation_dt']:.4g} and {ts['decimation_fine']:.4g} physics steps per tick)",
          ""]

    if res["timestep"]:
        L += [f"## Timestep: dt = {ts['dt']:g} s against dt/{ts['factor']} = {ts['fine']:g} s", "",
              f"All kick cells of the scenario with their normal seeds ({res['trials']} trials per case and "
              f"placement; trial i is trial i of `kickbench run`, same placement noise and start jitter). "
              f"Relative difference = (mean at dt - mean at dt/{ts['factor']}) / mean at dt/{ts['factor']}; "
              f"target: within {100 * res['targets']['timestep_rel']:.0f} %. The paired column is the same "
              f"difference trial by trial (same seed): its standard error says how well N trials resolve the "
              f"difference of the means.", "",
              f"| backend | case | N | mean / SD at dt (m) | mean / SD at dt/{ts['factor']} (m) | relative difference | "
              f"paired SE | largest paired change | falls (dt, dt/{ts['factor']}) | missed | errors | within 5 % |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for b, cases in res["timestep"].items():
            for case, c in cases.items():
                a, f = c["dt"], c["fine"]
                L.append(f"| {b} | {case} | {a['n']} | {_f(a['mean_m'])} / {_f(a['sd_m'])} | "
                         f"{_f(f['mean_m'])} / {_f(f['sd_m'])} | {_pct(c['rel_diff'])} | {_pct(c['paired_se_rel'], '.1f')} | "
                         f"{_pct(c['paired_max_abs_rel'], '.1f')} | {a['falls']}, {f['falls']} | "
                         f"{a['missed']}, {f['missed']} | {a['errors']}, {f['errors']} | {_verdict(c['passed'])} |")
        L += ["", "Cost (mean over these trials; the machine may be shared, so treat it as an upper bound):", "",
              "| backend | case | timestep (s) | wall s per trial | simulated s per trial | simulated s per wall s (one core) |",
              "|---|---|---|---|---|---|"]
        for b, cases in res["timestep"].items():
            for case, c in cases.items():
                for side in ("dt", "fine"):
                    s = c[side]
                    L.append(f"| {b} | {case} | {s['timestep_s']:g} | {_f(s['cost']['wall_s_per_trial'], '.2f')} | "
                             f"{_f(s['cost']['sim_s_per_trial'], '.1f')} | {_f(s['cost']['real_time_factor'], '.1f')} |")
        L.append("")

    if res["placement_sweep"]:
        offs = pl["offsets_m"]
        step = (offs[1] - offs[0]) * 1000 if len(offs) > 1 else 0.0
        nom = pl["nominal"]
        L += [f"## Placement: ball offset {1000 * offs[0]:+g} to {1000 * offs[-1]:+g} mm in {step:g} mm steps",
              "", f"Around the scenario's placement (x_b = {nom['x_b']:g} m, lateral = {nom['lateral']:g} m, "
              f"angle = {nom['angle']:g} rad), {len(offs)} placements per case, placement noise and start jitter "
              f"off, trial index {pl['trial']}: every other input is fixed, so distance(offset) is deterministic. "
              f"An x_b offset is what a scenario with that x_b runs: the maximum-impulse kick is replanned for it "
              f"(Eq. 4), the waveform kick does not depend on x_b. Largest step = the largest "
              f"|d(i+1) - d(i)| / min(d(i), d(i+1)) between neighbouring placements; target: at most "
              f"{100 * res['targets']['placement_step_rel']:.0f} %. CV = SD / mean over the sweep.", "",
              "![distance against ball offset](placement_sweep.png)", "",
              "| backend | axis | case | min (m) | max (m) | mean / SD (m) | CV | largest step | between (mm) | falls | missed | step <= 10 % |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for b, axes in res["placement_sweep"].items():
            for axis, cases in axes.items():
                for case, c in cases.items():
                    at = c["max_step_between_m"]
                    between = f"{1000 * at[0]:+g} → {1000 * at[1]:+g}" if at else "–"
                    L.append(f"| {b} | {axis} | {case} | {_f(c['min_m'])} | {_f(c['max_m'])} | {_f(c['mean_m'])} / "
                             f"{_f(c['sd_m'])} | {_pct(c['cv'], '.1f')} | {_pct(c['max_step_rel'], '.1f')} | {between} | "
                             f"{sum(c['fell'])} | {sum(not x for x in c['contact'])} | {_verdict(c['passed'])} |")
        for b, axes in res["placement_sweep"].items():
            for axis, cases in axes.items():
                names = list(cases)
                L += ["", f"Distance (m) against the {axis} offset, {b}:", "",
                      "| offset (mm) | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
                for i, o in enumerate(offs):
                    cells = []
                    for n in names:
                        c = cases[n]
                        mark = " (fell)" if c["fell"][i] else (" (missed)" if not c["contact"][i] else "")
                        cells.append(_f(c["distances_m"][i]) + mark)
                    L.append(f"| {1000 * o:+.1f} | " + " | ".join(cells) + " |")
        L.append("")

    verdicts = [c["passed"] for cases in res["timestep"].values() for c in cases.values()]
    verdicts += [c["passed"] for axes in res["placement_sweep"].values() for cases in axes.values() for c in cases.values()]
    L += ["## Verdict", "",
          f"{sum(verdicts)} of {len(verdicts)} checks pass." + ("" if all(verdicts) else " Failing checks are marked **FAIL** above."),
          "", "## How to rerun", "", "This file was written by:", "", "```", command, "```", "",
          "The full study (every trial of the scenario, 21 placements over +-5 mm):", "", "```", full_command, "```",
          "", "Every number, with every trial's seed, distance, fall and cost, is in `convergence.json`; the core "
          "functions are `kickbench.convergence.timestep_study` and `placement_sweep`.", ""]
    return "\n".join(L)


def plot(res: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [(b, axis, cases) for b, axes in res["placement_sweep"].items() for axis, cases in axes.items()]
    if not panels:
        return
    fig, axs = plt.subplots(1, len(panels), figsize=(6.4 * len(panels), 4.4), squeeze=False)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, (b, axis, cases) in zip(axs[0], panels):
        for i, (case, c) in enumerate(cases.items()):
            x = [1000 * o for o in c["offsets_m"]]
            y = [math.nan if v is None else v for v in c["distances_m"]]
            col = colors[i % len(colors)]
            step = "–" if c["max_step_rel"] is None else f"{100 * c['max_step_rel']:.1f} %"
            ax.plot(x, y, "o-", ms=3.5, color=col, label=f"{case} (largest step {step})")
            fx = [xx for xx, f in zip(x, c["fell"]) if f]
            fy = [yy for yy, f in zip(y, c["fell"]) if f]
            if fx:
                ax.plot(fx, fy, "x", color="k", ms=8, mew=1.5, label="fell" if i == 0 else None)
        ax.set_xlabel(f"ball {axis} offset (mm)" + (" (+ = farther)" if axis == "x_b" else " (+ = left)"))
        ax.set_ylabel("kick distance (m)")
        top = max((v for c in cases.values() for v in c["distances_m"] if v is not None), default=1.0)
        ax.set_ylim(0, 1.12 * top)
        ax.grid(alpha=0.3)
        ax.set_title(f"{res['scenario']['name']}, {b} {res['engines'].get(b, '')}, dt = {res['timesteps']['dt']:g} s",
                     fontsize=10)
        ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _clean(o):
    """JSON-safe: NaN and infinities become null, everywhere."""
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    return o


def main(argv=None) -> int:
    from kickbench import convergence as cv
    from kickbench.scenario import ScenarioError, load

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper_table1.toml"))
    ap.add_argument("--backend", action="append", help="backend (repeatable; default mujoco)")
    ap.add_argument("--trials", type=int, help="trials per case for the timestep study (default: the scenario's)")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--out", default=str(ROOT / "reports" / "convergence"))
    ap.add_argument("--cases", nargs="+", help="kick cases (default: all of the scenario's)")
    ap.add_argument("--factor", type=int, default=4, help="fine timestep = dt / factor (default 4)")
    ap.add_argument("--span-mm", type=float, default=5.0, help="sweep from -span to +span (default 5 mm)")
    ap.add_argument("--step-mm", type=float, default=0.5, help="sweep step (default 0.5 mm)")
    ap.add_argument("--sweep-trial", type=int, default=0, help="trial index of the placement sweep (default 0)")
    ap.add_argument("--placement", type=int, default=0, help="placement of the scenario to sweep around (default 0)")
    ap.add_argument("--lateral", action="store_true", help="also sweep the lateral offset")
    ap.add_argument("--no-timestep", action="store_true", help="skip the timestep study")
    ap.add_argument("--no-placement", action="store_true", help="skip the placement sweep")
    ap.add_argument("--quick", action="store_true", help="smoke test: 2 trials, 5 placements (-1 to +1 mm)")
    ap.add_argument("--check", action="store_true", help="exit 1 when a target is missed")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    if args.quick:
        args.trials = 2 if args.trials is None else args.trials
        args.span_mm = 1.0 if args.span_mm == 5.0 else args.span_mm
    backends = args.backend or ["mujoco"]
    try:
        sc = load(args.scenario)
    except ScenarioError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if not sc.kicks:
        print(f"error: {args.scenario} has no [[kick]] cases", file=sys.stderr)
        return 2
    if args.factor < 2:
        print("error: --factor must be at least 2", file=sys.stderr)
        return 2
    offs = cv.offsets(args.span_mm / 1000, args.step_mm / 1000)
    axes = ["x_b"] + (["lateral"] if args.lateral else [])
    t0 = time.perf_counter()
    res = cv.study(sc, backends, trials=args.trials, factor=args.factor, offsets_m=offs, axes=axes,
                   sweep_trial=args.sweep_trial, cases=args.cases, jobs=args.jobs, placement=args.placement,
                   do_timestep=not args.no_timestep, do_placement=not args.no_placement,
                   progress=not args.no_progress)
    argv_used = sys.argv[1:] if argv is None else list(argv)
    command = shlex.join([".venv/bin/python", "tools/convergence.py", *argv_used])
    full = shlex.join([".venv/bin/python", "tools/convergence.py", "--scenario", _rel(args.scenario),
                       *[x for b in backends for x in ("--backend", b)], *(["--lateral"] if args.lateral else []),
                       "--out", _rel(args.out)])
    res["mode"] = "quick" if args.quick else "full"
    res["command"] = command
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "convergence.json").write_text(json.dumps(_clean(res), indent=1, allow_nan=False, default=str) + "\n")
    (out / "convergence.md").write_text(markdown(res, command, full, args.quick))
    plot(res, out / "placement_sweep.png")

    ts = res["timesteps"]
    for b, cases in res["timestep"].items():
        print(f"\ntimestep {b}: dt = {ts['dt']:g} s vs dt/{ts['factor']} = {ts['fine']:g} s")
        print(f"  {'case':22s} {'N':>3s} {'mean/SD at dt':>15s} {'mean/SD at fine':>16s} {'rel diff':>9s}  within 5 %")
        for case, c in cases.items():
            a, f = c["dt"], c["fine"]
            print(f"  {case:22s} {a['n']:3d} {_f(a['mean_m']):>7s} / {_f(a['sd_m']):5s} {_f(f['mean_m']):>8s} / "
                  f"{_f(f['sd_m']):5s} {_pct(c['rel_diff']):>9s}  {'pass' if c['passed'] else 'FAIL'}")
    for b, axs in res["placement_sweep"].items():
        for axis, cases in axs.items():
            names = list(cases)
            print(f"\nplacement {b}, {axis} offset (mm) -> distance (m)")
            print("  " + f"{'offset':>7s} " + " ".join(f"{n:>18s}" for n in names))
            for i, o in enumerate(res["placement"]["offsets_m"]):
                print("  " + f"{1000 * o:+7.1f} " + " ".join(f"{_f(cases[n]['distances_m'][i]):>18s}" for n in names))
            for n, c in cases.items():
                print(f"  {n}: largest step {_pct(c['max_step_rel'], '.1f')}, CV {_pct(c['cv'], '.1f')}, "
                      f"{'pass' if c['passed'] else 'FAIL'}")
    print(f"\nwrote {out}/convergence.json, convergence.md, placement_sweep.png ({time.perf_counter() - t0:.0f} s)")
    verdicts = [c["passed"] for cs in res["timestep"].values() for c in cs.values()]
    verdicts += [c["passed"] for a in res["placement_sweep"].values() for cs in a.values() for c in cs.values()]
    return 1 if args.check and not all(verdicts) else 0


if __name__ == "__main__":
    raise SystemExit(main())
