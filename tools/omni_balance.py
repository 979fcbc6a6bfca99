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
import json
import math
import re
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
SCENARIO = ROOT / "scenarios" / "omnidirectional.toml"


def variant_toml(text: str, direction: int, arms: bool, wait: str) -> str:
    """The scenario with its `omni` [[kick]] blocks replaced by two, in the scenario's case order
    (so every case keeps its seed, kickbench.seeds.trial_seed): the directions below `direction`
    with the impact-centring wait, and `direction` with the wait asked ('centre': no wait_s);
    the arms as asked on both (they do nothing at 0 deg)."""
    blocks = re.split(r"(?m)^(?=\[\[kick\]\])", text)
    head, rest = blocks[0], blocks[1:]
    first = next(i for i, b in enumerate(rest) if re.search(r'(?m)^name = "omni"', b))
    others = [b for b in rest if not re.search(r'(?m)^name = "omni"', b)]
    dirs = [d for d in range(0, 91, 15) if d < direction]
    common = ['[[kick]]', 'name = "omni"', 'approach = "max_impulse"', 'plan = "robot"', 'kick_step_hz = 0.7']
    arm = [f"arm_swing = {'true' if arms else 'false'}"]
    below = "\n".join(common + [f"direction_deg = {dirs}"] + (arm if any(d > 0 for d in dirs) else [])) + "\n\n"
    at = "\n".join(common + [f"direction_deg = [{direction}]"] + arm +
                   ([] if wait == "centre" else [f"wait_s = {float(wait)}"])) + "\n\n"
    return head + "".join(others[:first]) + (below if dirs else "") + at + "".join(others[first:])


def trial(args):
    direction, index, scenario = args
    import omni_stance
    from kickbench.scenario import load
    return omni_stance.trial((load(scenario).gait.foot_y, direction, index, scenario))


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
    text = a.scenario.read_text()
    variants = [(arms == "on", w) for arms in a.arms.split(",") for w in a.waits.split(",")]
    tmp = Path(tempfile.mkdtemp(prefix="omni_balance_"))
    files = {}
    for arms, w in variants:
        f = tmp / f"arms_{int(arms)}_wait_{w}.toml"
        f.write_text(variant_toml(text, a.direction, arms, w))
        files[arms, w] = f
    jobs = [(d, i, files[v]) for v in variants for d in (0, a.direction) for i in range(a.trials)]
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
