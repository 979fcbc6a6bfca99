"""The omnidirectional kick against the stance width (issue 16; docs/kicks.md, "The stance").

The sideways kick's Prepare swings the foot towards the stance foot, so the room between the
feet (core.kick_plan.inward_room: 2 foot_y - FOOT_WIDTH - FOOT_CLEARANCE) bounds its swing.
This runs the omnidirectional scenario's swung kick (`omni`) at each gait half-width foot_y
(the scenario's [gait] foot_y: the whole trial walks at that stance, and the plan is derived
for it) and each direction, on MuJoCo with the scenario's seeds, and writes per stance and
direction: the plan (omega_k, what limits it, planned foot speed), distance, the ratio to the
same stance's forward kick and to the scenario's own forward kick, direction error, falls and
the feet's smallest gap.

    python tools/omni_stance.py [--stances 0.10,0.12,0.13,0.14,0.15] [--directions 0,45,90]
                                [--trials 10] [--jobs 2] [--out reports/omni_stance]
"""
from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import math
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "omnidirectional.toml"


def scenario_at(foot_y: float, scenario: Path = SCENARIO):
    """The scenario with its gait's half-width set to foot_y (the scenario parser's range)."""
    from kickbench.scenario import load
    sc = load(scenario)
    return dataclasses.replace(sc, gait=dataclasses.replace(sc.gait, foot_y=float(foot_y)))


def plan_at(foot_y: float, direction: int, scenario: Path = SCENARIO) -> dict:
    """The derived plan of `omni@direction` at this stance (x_b as in the scenario)."""
    from kickbench.kick_trial import placement_values, plan_directional
    from kickbench.trials import controller_for
    sc = scenario_at(foot_y, scenario)
    kick = next(k for k in sc.kicks if k.name == f"omni@{direction}")
    mi, der = plan_directional(sc, kick, controller_for(sc), placement_values(sc, 0)[0])
    return dict(omega_k=mi.omega_k, alpha_k=mi.alpha_k, t_k=mi.t_k, theta_pre=mi.theta_pre, limited_by=der.limited_by,
                planned_foot=mi.omega_k * mi.radius)


_BUILT: dict = {}  # in a worker: one built MuJoCo backend per scene (a stance or a kick key changes no scene)


def case_trial(sc, case: str, index: int) -> dict:
    """One MuJoCo trial of `case` of the parsed scenario `sc`, with the scenario's seed for it:
    the row's fields these studies report."""
    from kickbench.backends.mujoco_backend import MujocoBackend
    from kickbench.kick_trial import run_kick
    from kickbench.seeds import trial_seed
    from kickbench.trials import scene_for
    scene = scene_for(sc)
    be = _BUILT.get(repr(scene))
    if be is None:
        be = _BUILT[repr(scene)] = MujocoBackend()
        be.build(scene)
    names = [w.name for w in sc.walks] + [k.name for k in sc.kicks]
    kick = next(k for k in sc.kicks if k.name == case)
    row = run_kick(be, sc, kick, 0, index, trial_seed(sc, names.index(case), 0, index))
    return dict(trial=index, ok=row.ok, error=row.error, fell=row.fell, dist=row.ball_distance_m,
                err=row.direction_error_deg, gap=row.min_feet_gap_m, foot_contact=row.foot_speed_at_contact_mps,
                ball=row.ball_speed_after_contact_mps, contact=row.contact)


def trial(args) -> dict:
    """One MuJoCo trial of omni@direction at this stance."""
    foot_y, direction, index, scenario = args
    return dict(foot_y=foot_y, direction=direction,
                **case_trial(_scenario_at(foot_y, scenario), f"omni@{direction}", index))


_scenario_at = functools.lru_cache(maxsize=None)(scenario_at)  # a worker parses each stance's scenario once


def summarise(rows: list[dict], plans: dict, base_foot_y: float) -> list[dict]:
    """Per stance and direction: means over the trials, ratios to the forward kick."""
    out = []
    fwd = {fy: np.mean([r["dist"] for r in rows if r["foot_y"] == fy and r["direction"] == 0 and r["ok"]])
           for fy in {r["foot_y"] for r in rows}}
    for (fy, d), p in sorted(plans.items()):
        g = [r for r in rows if r["foot_y"] == fy and r["direction"] == d]
        ok = [r for r in g if r["ok"]]
        dist = float(np.mean([r["dist"] for r in ok])) if ok else math.nan
        moved = [r for r in ok if r["contact"] and math.isfinite(r["err"])]
        out.append(dict(foot_y=fy, direction=d, trials=len(g), errors=len(g) - len(ok), **p, dist=dist,
                        dist_sd=float(np.std([r["dist"] for r in ok], ddof=1)) if len(ok) > 1 else math.nan,
                        of_forward=dist / fwd[fy] if fy in fwd and fwd[fy] > 0 else math.nan,
                        of_scenario_forward=dist / fwd[base_foot_y] if base_foot_y in fwd else math.nan,
                        err=float(np.mean([abs(r["err"]) for r in moved])) if moved else math.nan,
                        falls=sum(r["fell"] for r in ok), missed=sum(not r["contact"] for r in ok),
                        gap_min=min((r["gap"] for r in ok), default=math.nan),
                        foot_contact=float(np.nanmean([r["foot_contact"] for r in ok])) if ok else math.nan))
    return out


def markdown(summary: list[dict], base_foot_y: float) -> list[str]:
    head = ["foot_y (m)", "room (cm)", "direction (deg)", "N", "omega_k (rad/s)", "limited by", "planned foot (m/s)",
            "foot at contact (m/s)", "distance mean / SD (m)", "of this stance's 0 deg",
            f"of the 0 deg kick at {base_foot_y:g} m", "mean abs direction error (deg)", "falls", "missed",
            "feet gap min (cm)"]
    from kickbench.core.kick_plan import inward_room
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for s in summary:
        lines.append("| " + " | ".join([
            f"{s['foot_y']:.2f}", f"{100 * inward_room(s['foot_y']):.0f}", str(s["direction"]), str(s["trials"]),
            f"{s['omega_k']:.2f}", s["limited_by"], f"{s['planned_foot']:.2f}", f"{s['foot_contact']:.2f}",
            f"{s['dist']:.2f} / {s['dist_sd']:.2f}", f"{s['of_forward']:.2f}", f"{s['of_scenario_forward']:.2f}",
            f"{s['err']:.1f}", str(s["falls"]), str(s["missed"]), f"{100 * s['gap_min']:.1f}"]) + " |")
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stances", default="0.10,0.12,0.13,0.14,0.15", help="gait half-widths foot_y, m")
    ap.add_argument("--directions", default="0,45,90", help="target directions, deg (cases omni@DEG)")
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--scenario", type=Path, default=SCENARIO)
    ap.add_argument("--out", type=Path, default=ROOT / "reports" / "omni_stance")
    a = ap.parse_args(argv)
    from kickbench.scenario import load
    base = load(a.scenario).gait.foot_y
    stances = sorted({float(v) for v in a.stances.split(",")} | {base})
    directions = sorted({int(v) for v in a.directions.split(",")} | {0})
    plans = {(fy, d): plan_at(fy, d, a.scenario) for fy in stances for d in directions}
    jobs = [(fy, d, i, a.scenario) for fy in stances for d in directions for i in range(a.trials)]
    with ProcessPoolExecutor(a.jobs) as pool:
        rows = list(pool.map(trial, jobs))
    summary = summarise(rows, plans, base)
    a.out.mkdir(parents=True, exist_ok=True)
    import mujoco

    from kickbench.results import git_commit
    commit = git_commit(ROOT)
    meta = dict(commit=commit, mujoco=mujoco.__version__, scenario=str(a.scenario.relative_to(ROOT)) if
                a.scenario.is_relative_to(ROOT) else str(a.scenario), trials=a.trials, stances=stances,
                directions=directions, command="python tools/omni_stance.py " + " ".join(argv or sys.argv[1:]))
    (a.out / "omni_stance.json").write_text(json.dumps(dict(meta=meta, rows=rows, summary=summary), indent=1))
    text = [f"# The omnidirectional kick against the stance width (MuJoCo {mujoco.__version__}, commit {commit})", "",
            f"`{meta['command']}`: the scenario's `omni` cases, {a.trials} trials each with the scenario's seeds, the "
            "whole trial at each gait half-width foot_y (the plan derived for it). Room: how far the kicking foot may "
            "move towards the stance foot and keep the plan's 2 cm (core.kick_plan.inward_room).", "",
            *markdown(summary, base), ""]
    (a.out / "omni_stance.md").write_text("\n".join(text))
    print("\n".join(text))
    return 0


if __name__ == "__main__":
    sys.exit(main())
