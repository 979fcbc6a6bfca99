"""The paper's Table I: mean / SD, min, max ball distance per approach, with falls,
the ratio of means, and the paper's own numbers beside ours."""
from __future__ import annotations

import math
from collections import defaultdict

import numpy as np

from .results import TrialRow

# Ficht & Behnke 2024, Table I (MuJoCo, 10 on-the-spot in-walk kicks each, no falls).
PAPER = {
    "waveform": dict(mean=5.28, sd=0.31, min=4.79, max=5.69, falls=0, n=10),
    "max_impulse": dict(mean=7.53, sd=0.42, min=6.79, max=7.98, falls=0, n=10),
}
PAPER_RATIO = 7.53 / 5.28
LABEL = {"waveform": "Waveform-based", "max_impulse": "Maximum impulse (ours)"}


def approach_stats(rows: list[TrialRow]) -> dict:
    d = np.array([r.ball_distance_m for r in rows if r.ok], float)
    n = len(rows)
    return dict(n=n, ok=len(d), mean=float(d.mean()) if len(d) else math.nan,
                sd=float(d.std(ddof=1)) if len(d) > 1 else math.nan,
                min=float(d.min()) if len(d) else math.nan, max=float(d.max()) if len(d) else math.nan,
                falls=sum(r.fell for r in rows), missed=sum(not r.contact for r in rows),
                errors=sum(not r.ok for r in rows),
                hz=float(np.nanmean([r.kick_step_hz for r in rows])) if rows else math.nan,
                launch=float(np.nanmean([r.launch_speed_mps for r in rows])) if rows else math.nan)


def paper_table(rows: list[TrialRow]) -> str:
    """Table I per backend, one line per kick case, with the paper's row for its approach."""
    by: dict[tuple[str, str], list[TrialRow]] = defaultdict(list)
    for r in rows:
        by[(r.backend, r.case)].append(r)
    out = []
    for backend in sorted({b for b, _ in by}):
        out.append(f"Kicking distance on {backend} (Table I form; paper: MuJoCo, Ficht & Behnke 2024)")
        out.append(f"{'case':22s} {'N':>3s} {'mean / SD (m)':>14s} {'min':>6s} {'max':>6s} {'falls':>6s} "
                   f"{'missed':>6s} {'step Hz':>7s} {'launch m/s':>10s} | {'paper mean / SD':>15s} {'min':>5s} {'max':>5s}")
        stats = {}
        cases = sorted({c for b, c in by if b == backend}, key=lambda c: (by[(backend, c)][0].approach != "waveform", c))
        for case in cases:
            rs = by[(backend, case)]
            approach = rs[0].approach
            s = stats[case] = dict(approach_stats(rs), approach=approach)
            p = PAPER.get(approach)
            paper = f"{p['mean']:8.2f} / {p['sd']:4.2f} {p['min']:5.2f} {p['max']:5.2f}" if p else ""
            out.append(f"{case:22s} {s['n']:3d} {s['mean']:7.2f} / {s['sd']:4.2f} {s['min']:6.2f} "
                       f"{s['max']:6.2f} {s['falls']:6d} {s['missed']:6d} {s['hz']:7.2f} {s['launch']:10.2f} | {paper}")
        wf = [s for s in stats.values() if s["approach"] == "waveform"]
        for case, s in stats.items():
            if s["approach"] == "max_impulse" and len(wf) == 1 and wf[0]["mean"] > 0:
                out.append(f"ratio of means ({case} / waveform): {s['mean'] / wf[0]['mean']:.2f}   paper: {PAPER_RATIO:.2f}")
        out.append("")
    return "\n".join(out).rstrip()
