"""The sideways kick's balance levers, measured (issue 16; docs/kicks.md, "The arms against the
roll reaction"): the omnidirectional scenario's swung kick at one direction with the arms'
counter-swing on or off (kick key arm_swing) and the wait before its Prepare (kick key wait_s:
the impact-centring wait, or fixed values), on MuJoCo with the scenario's seeds. Per variant:
distance, foot speed at contact, direction error, falls and the feet's smallest gap, and the
ratio to the scenario's forward kick (omni@0, run alongside).

    python tools/omni_balance.py [--direction 90] [--waits centre,0,0.05,0.075,0.1,0.15,0.2]
                                 [--arms on,off] [--trials 10] [--jobs 2] [--out reports/omni_balance]
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
SCENARIO = ROOT / "scenarios" / "omnidirectional.toml"


def variant(sc, direction: int, arms: bool, wait: str):
    """The parsed scenario with its swung kicks (`omni@DEG`) given the arms as asked and
    omni@direction the wait asked ('centre': the impact-centring wait). The case order, and so
    every case's seed (kickbench.seeds.trial_seed), stays the scenario's."""
    def changed(k):
        if k.approach != "max_impulse" or not k.name.startswith("omni@"):
            return k
        k = dataclasses.replace(k, arm_swing=arms)
        if k.direction_deg == direction:
            k = dataclasses.replace(k, wait_s=None if wait == "centre" else float(wait))
        return k
    return dataclasses.replace(sc, kicks=tuple(changed(k) for k in sc.kicks))


def trial(args):
    sc, direction, index = args
    import omni_stance
    return dict(direction=direction, **omni_stance.case_trial(sc, f"omni@{direction}", index))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--direction", type=int, default=90)
    ap.add_argument("--waits", default="centre,0,0.05,0.075,0.1,0.15,0.2")
    ap.add_argument("--arms", default="on,off")
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--scenario", type=Path, default=SCENARIO)
    ap.add_argument("--out", type=Path, default=ROOT / "reports" / "omni_balance")
    a = ap.parse_args(argv)
    if not 0 < a.direction <= 90:
        ap.error("--direction: a sideways direction from 1 to 90 deg (wait_s acts on a swung kick)")
    from kickbench.scenario import load
    base = load(a.scenario)
    variants = [(arms == "on", w) for arms in a.arms.split(",") for w in a.waits.split(",")]
    jobs = [(variant(base, a.direction, *v), d, i) for v in variants for d in (0, a.direction) for i in range(a.trials)]
    with ProcessPoolExecutor(a.jobs) as pool:
        rows = list(pool.map(trial, jobs))
    per = len(rows) // len(variants)
    out, summary = [], []
    for n, (arms, w) in enumerate(variants):
        g = rows[n * per:(n + 1) * per]
        fwd = [r for r in g if r["direction"] == 0 and r["ok"]]
        side = [r for r in g if r["direction"] == a.direction and r["ok"]]
        dist = float(np.mean([r["dist"] for r in side]))
        s = dict(arms=arms, wait=w, trials=len(side), dist=dist,
                 dist_sd=float(np.std([r["dist"] for r in side], ddof=1)) if len(side) > 1 else math.nan,
                 forward=float(np.mean([r["dist"] for r in fwd])),
                 foot_contact=float(np.nanmean([r["foot_contact"] for r in side])),
                 err=float(np.nanmean([abs(r["err"]) for r in side if r["contact"]])),
                 falls=sum(r["fell"] for r in g if r["ok"]), missed=sum(not r["contact"] for r in side),
                 errors=sum(not r["ok"] for r in g), gap_min=min(r["gap"] for r in side))
        s["of_forward"] = s["dist"] / s["forward"]
        summary.append(s)
        out += [dict(r, arms=arms, wait=w) for r in g]
    import mujoco

    from kickbench.results import git_commit
    commit = git_commit(ROOT)
    meta = dict(commit=commit, mujoco=mujoco.__version__, direction=a.direction, trials=a.trials,
                command="python tools/omni_balance.py " + " ".join(argv if argv is not None else sys.argv[1:]))
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "omni_balance.json").write_text(json.dumps(dict(meta=meta, rows=out, summary=summary), indent=1))
    head = ["arms", "wait before the Prepare (s)", "N", f"{a.direction} deg distance mean / SD (m)",
            "foot at contact (m/s)", "0 deg distance (m)", f"{a.direction} / 0 deg", "mean abs direction error (deg)",
            "falls", "missed", "feet gap min (cm)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for s in summary:
        lines.append("| " + " | ".join([
            "on" if s["arms"] else "off", "impact-centring" if s["wait"] == "centre" else s["wait"], str(s["trials"]),
            f"{s['dist']:.2f} / {s['dist_sd']:.2f}", f"{s['foot_contact']:.2f}", f"{s['forward']:.2f}",
            f"{s['of_forward']:.2f}", f"{s['err']:.1f}", str(s["falls"]), str(s["missed"]),
            f"{100 * s['gap_min']:.1f}"]) + " |")
    text = [f"# The sideways kick's balance levers (MuJoCo {mujoco.__version__}, commit {commit})", "",
            f"`{meta['command']}`: the scenario's `omni@{a.direction}` with the arms' counter-swing (arm_swing) on or "
            "off and the wait before its Prepare (wait_s; impact-centring: the plan's own), beside the forward "
            f"kick omni@0, {a.trials} trials each with the scenario's seeds (docs/kicks.md, \"The arms against the "
            "roll reaction\").", "", *lines, ""]
    (a.out / "omni_balance.md").write_text("\n".join(text))
    print("\n".join(text))
    return 0


if __name__ == "__main__":
    sys.exit(main())
