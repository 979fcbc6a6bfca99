"""`kickbench report DIR`: DIR/report.md and PNG plots, generated from DIR/trials.csv."""
from __future__ import annotations

import math
import platform
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from .core.robot import Turf
from .core.turf import rolling_distance
from .paper_table import LABEL, PAPER, PAPER_RATIO
from .plots import distance_budget_plot
from .results import ResultsError, TrialRow, read_rows_strict
from .tables import markdown

APPROACHES = ("waveform", "max_impulse")


def wilson(k: int, n: int) -> tuple[float, float]:
    """95 % Wilson score interval of a proportion k / n (scipy.stats.binomtest)."""
    if n == 0:
        return (math.nan, math.nan)
    from scipy.stats import binomtest
    ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    return (float(ci.low), float(ci.high))


def _ratio_of_means(a, b, axis=-1):
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.mean(a, axis=axis) / np.mean(b, axis=axis)


def bootstrap_ratio(a: np.ndarray, b: np.ndarray, n: int = 5000, seed: int = 0) -> tuple[float, float, float]:
    """Ratio of means a / b with a 95 % bootstrap interval (scipy.stats.bootstrap, BCa,
    the two samples resampled independently, seeded). Where BCa is undefined (constant
    samples: no jackknife spread) the percentile interval; a sample of one trial has none
    (nan)."""
    import warnings

    from scipy.stats import bootstrap
    a, b = np.asarray(a, float), np.asarray(b, float)
    if len(a) == 0 or len(b) == 0 or b.mean() == 0:
        return (math.nan, math.nan, math.nan)
    r = float(a.mean() / b.mean())
    lo = hi = math.nan
    if len(a) < 2 or len(b) < 2:  # scipy's bootstrap needs two observations per sample
        return (r, lo, hi)
    for method in ("BCa", "percentile"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # degenerate data: BCa gives nan, the percentile method follows
            ci = bootstrap((a, b), _ratio_of_means, n_resamples=n, confidence_level=0.95, method=method,
                           vectorized=True, random_state=np.random.default_rng(seed)).confidence_interval
        lo, hi = float(ci.low), float(ci.high)
        if math.isfinite(lo) and math.isfinite(hi):
            break
    return (r, lo, hi)


def _f(v, fmt=".2f"):
    return "–" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, fmt)


def _frame(rows: list[TrialRow]):
    import pandas as pd
    return pd.DataFrame([r.__dict__ for r in rows])


def _pct(p: float) -> str:
    """A rate as a percentage; below 10 % with one decimal, so that the upper bound of 0 falls
    in 1024 trials reads 0.4 %, not 0 %."""
    return f"{p:.0%}" if p == 0.0 or p >= 0.1 else f"{p:.1%}"


def kick_table(df) -> list[str]:
    header = ["backend", "case", "approach", "N", "mean / SD (m)", "min", "max", "falls", "fall rate (95 % CI)",
              "missed", "errors", "launch (m/s)", "peak foot (m/s)", "kick step (Hz)"]
    rows = []
    for (backend, case, approach), g in df.groupby(["backend", "case", "approach"], sort=True):
        ok = g[g.ok]
        d = ok.ball_distance_m.to_numpy(float)
        n = len(g)
        falls = int(g.fell.sum())
        lo, hi = wilson(falls, n)
        rows.append([backend, case, approach, n,
                     f"{_f(d.mean() if len(d) else math.nan)} / {_f(d.std(ddof=1) if len(d) > 1 else math.nan)}",
                     _f(d.min() if len(d) else math.nan), _f(d.max() if len(d) else math.nan), falls,
                     f"{_pct(falls / n)} ({_pct(lo)}–{_pct(hi)})", int((~g.contact).sum()), int((~g.ok).sum()),
                     _f(ok.launch_speed_mps.mean()), _f(ok.peak_foot_speed_mps.mean()), _f(ok.kick_step_hz.mean())])
    return markdown(header, rows)


def ratio_table(df) -> list[str]:
    """Each maximum-impulse case against the waveform rows of the same backend and, where
    the waveform was kicked towards several target directions (the omnidirectional
    scenario), of the same direction: pooling them would compare a 90 deg kick with the
    forward waveform's distance too."""
    header = ["backend", "maximum-impulse case", "mean (m)", "mean waveform (m)", "ratio", "95 % bootstrap CI", "paper"]
    rows = []
    wave = df[(df.approach == "waveform") & df.ok]
    directions = wave.target_direction_deg.astype(float).fillna(0.0) if "target_direction_deg" in df else None
    by_direction = directions is not None and directions.nunique() > 1
    for (backend, case), g in df[df.approach == "max_impulse"].groupby(["backend", "case"], sort=True):
        a = g[g.ok].ball_distance_m.to_numpy(float)
        same = wave.backend == backend
        if by_direction:
            same &= np.isclose(directions, float(g.target_direction_deg.astype(float).fillna(0.0).mean()))
        b = wave[same].ball_distance_m.to_numpy(float)
        met = int(wave[same].contact.astype(bool).sum()) if "contact" in wave else len(b)
        if len(b) and 2 * met < len(b):  # a ratio to the few centimetres of a missed kick says nothing
            rows.append([backend, case, _f(a.mean() if len(a) else math.nan), _f(b.mean()), "–",
                         f"the waveform met the ball in {met} of {len(b)}", f"{PAPER_RATIO:.2f}"])
            continue
        r, lo, hi = bootstrap_ratio(a, b)
        rows.append([backend, case, _f(a.mean() if len(a) else math.nan), _f(b.mean() if len(b) else math.nan), _f(r),
                     f"{_f(lo)}–{_f(hi)}", f"{PAPER_RATIO:.2f}"])
    return markdown(header, rows)


def paper_comparison(df) -> list[str]:
    rows = []
    for approach in APPROACHES:
        p = PAPER[approach]
        rows.append([LABEL[approach], "paper (MuJoCo, NimbRo-OP2X)", p["n"], f"{p['mean']:.2f} / {p['sd']:.2f}",
                     f"{p['min']:.2f}", f"{p['max']:.2f}", p["falls"]])
        for (backend, case), g in df[df.approach == approach].groupby(["backend", "case"], sort=True):
            d = g[g.ok].ball_distance_m.to_numpy(float)
            if len(d) == 0:
                continue
            rows.append([LABEL[approach], f"kickbench {backend}, `{case}`", len(g),
                         f"{d.mean():.2f} / {_f(d.std(ddof=1) if len(d) > 1 else math.nan)}", f"{d.min():.2f}",
                         f"{d.max():.2f}", int(g.fell.sum())])
    return markdown(["approach", "source", "N", "mean / SD (m)", "min", "max", "falls"], rows)


def budget_table(df, decel: float) -> list[str]:
    """Where the distance goes: planned foot speed -> foot at contact -> ball after
    contact -> rolling -> distance, means per backend and case (kick_metrics)."""
    header = ["backend", "case", "N", "planned foot (m/s)", "foot at contact (m/s)", "ball after contact (m/s)",
              "spin ratio", "rolling (m/s)", "roll v^2/2a (m)", "distance (m)", "2+ contacts"]
    rows = []
    for (backend, case), g in df[df.ok].groupby(["backend", "case"], sort=True):
        roll = np.array([rolling_distance(v, decel) for v in g.rolling_speed_mps.astype(float)])
        mean = lambda col: _f(float(np.nanmean(g[col].astype(float))) if g[col].notna().any() else math.nan)  # noqa: E731
        rows.append([backend, case, len(g), mean("planned_foot_speed_mps"), mean("foot_speed_at_contact_mps"),
                     mean("ball_speed_after_contact_mps"), mean("ball_spin_ratio_after_contact"),
                     mean("rolling_speed_mps"), _f(float(np.nanmean(roll)) if np.isfinite(roll).any() else math.nan),
                     _f(g.ball_distance_m.mean()), int((g.ball_contacts >= 2).sum())])
    return markdown(header, rows)


def rolling_deceleration(directory: Path) -> float:
    """The run's turf rolling deceleration (run.json's scenario), else the default."""
    import json
    try:
        return float(json.loads((directory / "run.json").read_text())["scenario"]["turf"]["rolling_deceleration"])
    except (OSError, KeyError, TypeError, ValueError):
        return Turf().rolling_deceleration


BUDGET_NOTE = (
    "Means over trials. Planned foot: omega_k (z_h - r_b) for the maximum-impulse kick (Eq. 9's lever), the "
    "planned swing foot's peak forward speed for the waveform. Foot at contact: the kicking foot tip's speed over "
    "the physics step into the first foot-ball contact (FK of the measured joints; contact is geometric, the "
    "same on every engine). Ball after contact: horizontal speed when the first contact ends. Spin ratio: "
    "r (omega x z) . v / |v|^2 then (1 rolls, 0 slides without spin). Rolling: ball speed when it stops slipping "
    "after its last foot contact. Roll v^2/2a: the distance a ball rolling at that speed covers at the turf's "
    "a = {a:.2f} m/s^2. 2+ contacts: trials where the foot touched the ball again (>= 5 ms apart).")


def cost_table(df) -> list[str]:
    rows = []
    for backend, g in df.groupby("backend", sort=True):
        wall = g.wall_time_s.to_numpy(float)
        sim = g.sim_time_s.to_numpy(float)
        rows.append([backend, len(g), f"{wall.mean():.2f}", f"{sim.sum() / max(wall.sum(), 1e-12):.1f}"])
    return markdown(["backend", "trials", "wall time per trial (s)", "simulated s per wall s"], rows)


def walk_table(df) -> list[str]:
    rows = [[backend, case, len(g), f"{g.walked_s.mean():.1f}", f"{g.distance_travelled_m.mean():.2f}",
             int(g.fell.sum()), f"{g.real_time_factor.mean():.1f}"]
            for (backend, case), g in df.groupby(["backend", "case"], sort=True)]
    return markdown(["backend", "case", "trials", "walked (s)", "travelled (m)", "falls", "real-time factor"], rows)


# --- lateral and omnidirectional kicks ----------------------------------------------
def _omni_rows(df):
    """The kick rows of a scenario with target directions (docs/kicks.md, "Lateral and
    omnidirectional"), with `base` (the case name before '@DEG') and `direction` columns;
    None when no row has a direction other than forward or a walk-turn."""
    if "target_direction_deg" not in df or not df.target_direction_deg.notna().any():
        return None
    g = df[df.target_direction_deg.notna()]
    if not ((g.target_direction_deg > 0).any() or (g.turn_steps > 0).any()):
        return None
    return g.assign(base=g.case.str.split("@").str[0], direction=g.target_direction_deg.round(6))


def omni_table(df) -> list[str]:
    """Per backend, target direction and case (the case name before '@DEG'): distance, its
    share of the same case's forward (0 deg) mean, direction error (mean |error| and signed
    mean, from the target), falls, misses, time from the kick command to the ball contact,
    the foot's speed at contact, the feet's smallest separation and the heading error."""
    g = _omni_rows(df)
    if g is None:
        return []
    lines = ["| backend | direction (deg) | case | N | distance mean / SD (m) | of 0 deg | direction error mean abs / "
             "signed (deg) | falls | missed | errors | time to contact (s) | foot at contact (m/s) | feet gap min (cm) | "
             "heading error (deg) |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for (backend, direction, base), c in g.groupby(["backend", "direction", "base"], sort=True):
        ok = c[c.ok]
        d = ok.ball_distance_m.to_numpy(float)
        fwd = g[(g.backend == backend) & (g.base == base) & (g.direction == 0) & g.ok].ball_distance_m.to_numpy(float)
        err = ok.direction_error_deg.to_numpy(float)
        err = err[np.isfinite(err)]
        ttc = ok.time_to_contact_s.to_numpy(float)
        share = d.mean() / fwd.mean() if len(d) and len(fwd) and fwd.mean() > 0 else math.nan
        lines.append(
            f"| {backend} | {direction:g} | {base} | {len(c)} | {_f(d.mean() if len(d) else math.nan)} / "
            f"{_f(d.std(ddof=1) if len(d) > 1 else math.nan)} | {_f(share)} | "
            f"{_f(np.abs(err).mean() if len(err) else math.nan, '.1f')} / {_f(err.mean() if len(err) else math.nan, '+.1f')} | "
            f"{int(c.fell.sum())} | {int((~c.contact).sum())} | {int((~c.ok).sum())} | "
            f"{_f(float(np.nanmean(ttc)) if np.isfinite(ttc).any() else math.nan)} | "
            f"{_f(float(np.nanmean(ok.foot_speed_at_contact_mps.astype(float))) if ok.foot_speed_at_contact_mps.notna().any() else math.nan)} | "
            f"{_f(100 * float(np.nanmin(ok.min_feet_gap_m.astype(float))) if ok.min_feet_gap_m.notna().any() else math.nan, '.1f')} | "
            f"{_f(float(np.nanmean(ok.heading_error_deg.astype(float))) if ok.heading_error_deg.notna().any() else math.nan, '+.1f')} |")
    return lines


def omni_summary(df) -> list[str]:
    """Per backend and case: the worst direction's mean |direction error|, the falls over
    every direction, and the largest direction's mean distance over the forward one's."""
    g = _omni_rows(df)
    if g is None:
        return []
    lines = ["| backend | case | directions | trials | worst mean abs direction error (deg, at) | falls | missed | "
             "distance at the largest direction / at 0 deg |", "|---|---|---|---|---|---|---|---|"]
    for (backend, base), c in g.groupby(["backend", "base"], sort=True):
        worst, at = -math.inf, math.nan
        for direction, e in c[c.ok].groupby("direction"):
            v = e.direction_error_deg.to_numpy(float)
            v = np.abs(v[np.isfinite(v)])
            m = v.mean() if len(v) else math.inf  # no ball moved: no direction reached
            if m > worst:
                worst, at = m, direction
        dirs = sorted(c.direction.unique())
        top = c[(c.direction == dirs[-1]) & c.ok].ball_distance_m.mean()
        zero = c[(c.direction == 0) & c.ok].ball_distance_m.mean()
        worst_txt = f"no ball moved at {at:g}" if worst == math.inf else f"{_f(worst, '.1f')} ({at:g})"
        lines.append(f"| {backend} | {base} | {', '.join(f'{x:g}' for x in dirs)} | {len(c)} | "
                     f"{worst_txt} | {int(c.fell.sum())} | {int((~c.contact).sum())} | "
                     f"{_f(top / zero if zero and zero > 0 else math.nan)} ({dirs[-1]:g} deg) |")
    return lines


OMNI_NOTE = (
    "Direction: the target from the robot's heading before any turn, 0 forward, 90 sideways outwards on the kicking "
    "leg's side. Cases: the name before '@DEG' (docs/kicks.md, \"Lateral and omnidirectional\"). Direction error: the "
    "ball's travel (start to rest) from the target, over trials that moved the ball; mean abs is the mean of its "
    "magnitude, signed the mean with sign (+: towards the robot's left). Time to contact: from the kick command (the "
    "first step that is not walking in place as before: the kick step, or the first walk-turn step) to the first "
    "foot-ball contact. Feet gap min: the two foot boxes' smallest separation in the kick step over the trials "
    "(negative: they overlap; no engine collides the robot with itself). Heading error: the measured trunk yaw "
    "minus the planned heading when the kick step begins (the walk-turn's error for a turned kick). The sections "
    "above compare each maximum-impulse case with the waveform rows pooled over every direction and with the "
    "paper's forward kicks, and ball_paths.png draws each ball from the heading by its direction error, which "
    "for these rows is measured from the target: read the directions here.")


def plot_omni(df, out: Path) -> Path | None:
    """Distance and mean |direction error| against the target direction, per backend and case."""
    g = _omni_rows(df)
    if g is None:
        return None
    plt = _plt()
    backends = sorted(g.backend.unique())
    fig, axes = plt.subplots(2, len(backends), figsize=(4.2 * len(backends), 5.6), dpi=120, squeeze=False)
    for col, b in enumerate(backends):
        for i, (base, c) in enumerate(g[(g.backend == b) & g.ok].groupby("base", sort=True)):
            m = c.groupby("direction").agg(dist=("ball_distance_m", "mean"), sd=("ball_distance_m", "std"),
                                           err=("direction_error_deg",
                                                lambda v: float(np.abs(v[v.notna()]).mean()) if v.notna().any() else math.nan))
            axes[0, col].errorbar(m.index, m.dist, yerr=m.sd.fillna(0.0), marker="o", ms=3, capsize=2, label=base,
                                  color=f"C{i}")
            axes[1, col].plot(m.index, m.err, marker="o", ms=3, label=base, color=f"C{i}")
        axes[0, col].set_title(b, fontsize=9)
        axes[0, col].set_ylabel("ball distance (m)")
        axes[1, col].set_ylabel("mean |direction error| (deg)")
        axes[1, col].set_xlabel("target direction (deg, 90 = sideways outwards)")
        axes[1, col].axhline(10.0, color="0.6", lw=0.8, ls="--")
        axes[0, col].legend(fontsize=7)
    fig.suptitle("Kicks towards a target direction", fontsize=9)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out


# --- plots --------------------------------------------------------------------------
def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_distances(df, out: Path) -> Path:
    plt = _plt()
    groups = sorted({(b, c) for b, c in zip(df.backend, df.case)})
    fig, ax = plt.subplots(figsize=(max(4.0, 1.3 * len(groups) + 1), 3.4), dpi=120)
    data = [df[(df.backend == b) & (df.case == c) & df.ok].ball_distance_m.to_numpy(float) for b, c in groups]
    ax.boxplot(data, showmeans=True)
    for i, d in enumerate(data, start=1):
        ax.plot(np.full(len(d), i) + np.linspace(-0.12, 0.12, len(d)), d, ".", alpha=0.5, color="k", ms=3)
    ax.set_xticks(range(1, len(groups) + 1), [f"{b}\n{a}" for b, a in groups], fontsize=8)
    ax.set_ylabel("ball distance (m)")
    ax.set_title("Ball distance per backend and kick", fontsize=9)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out


def plot_ball_paths(df, out: Path) -> Path:
    """Top view: each trial's ball from its start (x_b ahead of the kicking foot,
    lateral offset) to where it came to rest, from the row's distance and direction."""
    plt = _plt()
    backends = sorted(df.backend.unique())
    fig, axes = plt.subplots(1, len(backends), figsize=(4.2 * len(backends), 3.6), dpi=120, squeeze=False)
    for ax, b in zip(axes[0], backends):
        for approach, color in zip(APPROACHES, ("C0", "C1")):
            g = df[(df.backend == b) & (df.approach == approach) & df.ok]
            for i, r in enumerate(g.itertuples()):
                x0 = r.ball_x_b_m * math.cos(r.ball_angle_rad)
                y0 = r.ball_lateral_m + r.ball_x_b_m * math.sin(r.ball_angle_rad)
                err = math.radians(r.direction_error_deg) if not math.isnan(r.direction_error_deg) else 0.0
                x1, y1 = x0 + r.ball_distance_m * math.cos(err), y0 + r.ball_distance_m * math.sin(err)
                ax.plot([x0, x1], [y0, y1], color=color, alpha=0.4, lw=0.8, label=approach if i == 0 else None)
                ax.plot([x1], [y1], "o", color=color, ms=2)
        ax.set_title(b, fontsize=9)
        ax.set_xlabel("forward from the kicking foot tip (m)")
        ax.set_ylabel("lateral (m)")
        ax.axis("equal")
        ax.legend(fontsize=7)
    fig.suptitle("Ball travel, start to rest (top view)", fontsize=9)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out


def plot_placement_heatmaps(df, out: Path, value: str = "ball_distance_m", label: str = "mean ball distance (m)") -> Path | None:
    """Heat map over the placement space (x_b by lateral offset), per backend and approach."""
    plt = _plt()
    groups = [(b, a) for b in sorted(df.backend.unique()) for a in APPROACHES if ((df.backend == b) & (df.approach == a)).any()]
    if not groups or df.placement.nunique() < 4:
        return None
    fig, axes = plt.subplots(1, len(groups), figsize=(3.6 * len(groups), 3.2), dpi=120, squeeze=False)
    vmin, vmax = float(df[value].astype(float).min()), float(df[value].astype(float).max())  # one scale for all panels
    xb_edges = np.linspace(df.ball_x_b_m.min(), df.ball_x_b_m.max() + 1e-9, 7)
    lat_edges = np.linspace(df.ball_lateral_m.min(), df.ball_lateral_m.max() + 1e-9, 7)
    for ax, (b, a) in zip(axes[0], groups):
        g = df[(df.backend == b) & (df.approach == a)]
        vals = g[value].astype(float).to_numpy()
        s, _, _ = np.histogram2d(g.ball_x_b_m, g.ball_lateral_m, [xb_edges, lat_edges], weights=vals)
        c, _, _ = np.histogram2d(g.ball_x_b_m, g.ball_lateral_m, [xb_edges, lat_edges])
        with np.errstate(invalid="ignore", divide="ignore"):
            m = s / c
        im = ax.imshow(m.T, origin="lower", aspect="auto", extent=[xb_edges[0], xb_edges[-1], lat_edges[0], lat_edges[-1]],
                       cmap="viridis", vmin=vmin, vmax=vmax)
        fig.colorbar(im, ax=ax, fraction=0.046)
        ax.set_title(f"{b} / {a}", fontsize=8)
        ax.set_xlabel("x_b (m)")
        ax.set_ylabel("lateral (m)")
    fig.suptitle(label + " over ball placements", fontsize=9)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out


def settings_section(directory: Path, df) -> list[str]:
    """Each backend's speed/accuracy settings as the run recorded them (run.json's
    backend_settings, e.g. MJX's solver budget), so every report shows what they were."""
    import json
    try:
        recorded = json.loads((directory / "run.json").read_text()).get("backend_settings") or {}
    except (OSError, ValueError):
        recorded = {}
    lines = []
    for backend in sorted(set(df.backend)):
        settings = recorded.get(backend)
        if not settings:
            continue
        lines += [f"## {backend} settings", "", "From run.json (docs/backends.md and the backend's docs say what "
                  "each one does).", "", *markdown(["setting", "value"], [[k, v] for k, v in settings.items()]), ""]
    return lines

def plan_table(df) -> list[str]:
    """Each maximum-impulse case's plan (the same on every backend) beside its measured
    kick step: the paper's f_g = 1 / t_k (Eq. 10) and the step with its double support."""
    header = ["case", "omega_k (rad/s)", "alpha_k (rad/s^2)", "theta_ext (rad)", "knee_gain", "t_k (s)",
              "f_g = 1 / t_k (Hz)", "kick step incl. double support (Hz)", "paper f_g"]
    rows = []
    mi = df[df.approach == "max_impulse"]
    for case, g in mi.groupby("case", sort=True):
        m = g.mean(numeric_only=True)
        rows.append([case, _f(m.omega_k, ".3f"), _f(m.alpha_k), _f(m.theta_ext, ".3f"), _f(m.knee_gain, ".3f"),
                     _f(m.kick_duration_s, ".3f"), _f(1.0 / m.kick_duration_s), _f(m.kick_step_hz), "0.70"])
    return markdown(header, rows) if len(mi) else []


def run_robot(directory: Path) -> str:
    """The robot variant the run used (run.json's scenario), or adult135 for older runs."""
    import json
    try:
        return json.loads((directory / "run.json").read_text())["scenario"].get("robot", "adult135")
    except (OSError, ValueError, KeyError, TypeError):
        return "adult135"


ROBOT_SENTENCE = {
    "adult135": "ours is the adult135 serial model (2 servos per leg pitch joint)",
    "adult135_pk": "ours is adult135_pk, the robot as built: parallel-kinematics legs with 13 servos per leg "
                   "(thigh and shank actuators, docs/model.md)",
    "adult135_pk_geared": "ours is adult135_pk_geared, the parallel legs with NimbRo's 2:1 geared hip and ankle "
                          "roll servos (docs/model.md)",
}


# --- the report -----------------------------------------------------------------------
def fidelity_section(directory: Path) -> list[str]:
    """Each engine's FIDELITY (what it cannot represent and what it does instead), as
    recorded in run.json when the run started."""
    import json
    try:
        fid = json.loads((directory / "run.json").read_text()).get("fidelity") or {}
    except (OSError, ValueError):
        fid = {}
    if not fid:
        return ["Not recorded in run.json (a run older than the fidelity record); see docs/backends.md.", ""]
    lines = []
    for engine, items in fid.items():
        lines += [f"**{engine}**", "", *markdown(["what", "how"], [[k, v] for k, v in items.items()]), ""]
    return lines


def run_meta(directory: Path, required: bool = False) -> dict | None:
    """DIR/run.json as a dict; None when there is none (unless `required`). A run.json
    that is not readable JSON of an object is a ResultsError."""
    import json
    path = directory / "run.json"
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        if required:
            raise ResultsError(f"{path}: missing: the report needs the run's record (scenario, engines, fidelity), "
                               "which `kickbench run --out DIR` writes beside trials.csv") from None
        return None
    except IsADirectoryError:
        raise ResultsError(f"{path}: is a directory, not a run.json") from None
    except UnicodeDecodeError as e:
        raise ResultsError(f"{path}: not UTF-8 text (byte {e.object[e.start:e.start + 1]!r} at offset {e.start}): "
                           "not a run.json") from None
    except OSError as e:
        raise ResultsError(f"{path}: cannot read: {e.strerror or e}") from None
    try:
        meta = json.loads(text)
    except ValueError as e:
        raise ResultsError(f"{path}: not readable JSON ({e}): a corrupt run.json") from None
    if not isinstance(meta, dict):
        raise ResultsError(f"{path}: a JSON {type(meta).__name__}, not the object kickbench writes")
    return meta


def mixed_versions(df, meta: dict | None) -> list[str]:
    """The report's opening warning when trials.csv holds rows of more than one scenario
    content (`kickbench run --append-new`, or rows an older kickbench wrote without the
    hash beside newer ones): the tables pool them."""
    counts = df.scenario_hash.fillna("").astype(str).value_counts()
    if len(counts) < 2:
        return []
    current = (meta or {}).get("content_hash")
    parts = [f"`{h.split(':', 1)[-1][:12]}` {n} rows" + (" (run.json's: the latest)" if h == current else "")
             if h else f"{n} rows without a hash (older kickbench)" for h, n in sorted(counts.items())]
    return [f"> **Warning: this trials.csv mixes {len(counts)} scenario versions** ({'; '.join(parts)}): "
            "rows were kept from an earlier scenario content (`kickbench run --append-new`). The tables below pool "
            "them; run.json's `previous_scenarios` holds the earlier contents. To compare one version only, "
            "rerun into a fresh --out.", ""]


def _hashes(df, meta: dict | None) -> str:
    found = sorted({h for h in df.scenario_hash.astype(str) if h})
    if found:
        return ", ".join(f"`{h}`" for h in found)
    recorded = (meta or {}).get("content_hash")
    return f"`{recorded}` (run.json; the rows predate the scenario_hash column)" if recorded else "not recorded"


def write_report(directory: Path, title: str | None = None, require_run_json: bool = False) -> Path:
    """DIR/report.md and its plots. A trials.csv or run.json that is not one (binary,
    torn, a foreign header, corrupt JSON) is a ResultsError; `require_run_json` (the CLI)
    refuses a directory without run.json."""
    if not directory.exists():
        raise ResultsError(f"{directory}: no such directory")
    if not directory.is_dir():
        raise ResultsError(f"{directory}: not a directory (give the results directory holding trials.csv)")
    csv_path = directory / "trials.csv"
    if not csv_path.exists():
        raise FileNotFoundError(f"{csv_path}: no trials.csv (run `kickbench run SCENARIO --out {directory}` first)")
    rows = read_rows_strict(csv_path)
    meta = run_meta(directory, required=require_run_json)
    df = _frame(rows)
    kicks = df[df.approach != "walk"]
    walks = df[df.approach == "walk"]
    robot = run_robot(directory)
    scen = ", ".join(sorted(df.scenario.unique()))
    engines = sorted({f"{b} {v}" for b, v in zip(df.backend, df.engine_version) if v})
    commits = sorted({c for c in df.commit if c})
    lines = [f"# kickbench report: {title or scen}", "",
             f"- generated: {datetime.now(timezone.utc).isoformat(timespec='seconds')} from `{csv_path.name}` "
             f"({len(df)} trials)",
             f"- kickbench commit: {', '.join(commits) or 'unknown'}",
             f"- engines: {', '.join(engines) or 'unknown'}",
             f"- machine: {platform.machine()}, {platform.system()}, Python {platform.python_version()}",
             f"- scenario content: {_hashes(df, meta)}",
             "", *mixed_versions(df, meta)]
    if len(kicks):
        lines += ["## Kicking distance and falls (the paper's Table I, per backend)", "", *kick_table(kicks), "",
                  "Fall-rate intervals are 95 % Wilson score intervals.", "",
                  "## Maximum impulse vs waveform", "", *ratio_table(kicks), "",
                  "## Beside the paper's Table I", "", *paper_comparison(kicks), "",
                  "The paper's robot is the real NimbRo-OP2X model with its parallel linkages and its own "
                  f"servo and turf parameters; {ROBOT_SENTENCE.get(robot, 'ours is ' + robot)}, with the "
                  "XM540-W270 torque-speed line (docs/model.md). Compare ratios, not metres.", ""]
        plans = plan_table(kicks)
        if plans:
            lines += ["## Kick plans", "", *plans, "",
                      "Per case, means over trials (a plan depends on the trial's x_b only through theta_k). "
                      "`plan = \"robot\"` cases are derived from the robot model (docs/kicks.md).", ""]
        omni = omni_table(kicks)
        if omni:
            lines += ["## Lateral and omnidirectional kicks", "", *omni_summary(kicks), "", *omni, "", OMNI_NOTE, "",
                      "![omni_directions](omni_directions.png)", ""]
            plot_omni(kicks, directory / "omni_directions.png")
        plots = [plot_distances(kicks, directory / "distances.png"), plot_ball_paths(kicks, directory / "ball_paths.png")]
        heat = plot_placement_heatmaps(kicks, directory / "placement_distance.png")
        heat_fall = plot_placement_heatmaps(kicks.assign(fell=kicks.fell.astype(float)), directory / "placement_falls.png",
                                            "fell", "fall rate")
        if kicks.foot_speed_at_contact_mps.notna().any():  # rows older than kick_metrics lack these columns
            decel = rolling_deceleration(directory)
            lines += ["## Where the distance goes", "", *budget_table(kicks, decel), "", BUDGET_NOTE.format(a=decel), "",
                      "![distance_budget](distance_budget.png)", ""]
            distance_budget_plot(kicks, directory / "distance_budget.png", decel)
        from .render import gif_section  # DIR/kick_<case>.gif, where `kickbench report --gifs` wrote them
        lines += gif_section(directory, sorted(kicks.case.unique()))
        lines += ["## Plots", ""]
        for p in [*plots, heat, heat_fall]:
            if p is not None:
                lines.append(f"![{p.stem}]({p.name})")
        for extra in ("leg_angle.png", "kick_filmstrip.png"):  # written by tools/plot_kick.py, if run
            if (directory / extra).exists():
                lines.append(f"![{extra[:-4]}]({extra})")
        lines.append("")
    if len(walks):
        lines += ["## Walking", "", *walk_table(walks), ""]
    lines += settings_section(directory, df)
    lines += ["## Engine cost", "", *cost_table(df), "",
              "## Engine fidelity", "", *fidelity_section(directory),
              "## Known limitations", "",
              (f"- The robot ({robot}) models the NimbRo-OP2X's parallel legs as an actuator map on serial joints "
               "with a stiff foot linkage; " if robot != "adult135" else
               "- The robot is a serial-leg model of the NimbRo-OP2X (parallel linkages not modelled); ")
              + "servo counts, armature, damping and friction loss are estimates (docs/model.md).",
              "- The gait is open-loop in position (no footstep adaptation from the measured state); walking in "
              "place drifts by centimetres per step.",
              "- Ball restitution 0.6 (turf and foot), ball-turf friction 0.8 and rolling deceleration 0.30 m/s^2 "
              "are stated defaults, not measured on a real pitch. Every engine resolves a ball impact over its "
              "physical duration (about 9 ms): MuJoCo and MJX by their soft contact, PyBullet by the ball's "
              "contactStiffness / contactDamping and DART by the backend's own penalty contact, both derived from "
              "the ball (core.robot.stepped_ball_contact; docs/backends.md, \"The ball's contact\"). A rigid "
              "striker's impact and a driven striker's push agree across engines (tests/test_strike.py); for a "
              "foot that rises through the impact MuJoCo's ball still leaves a few per cent faster and higher "
              "(the distance-budget table).",
              "- The ball is placed x_b ahead of the kicking foot's measured tip when the kick step begins, as a "
              "robot that has approached the ball would see it; placement noise is added then.",
              "- After a fall, CPU backends keep simulating and measure the ball where it stops; MJX freezes the "
              "trial's outcome (ball included) at the fall tick. No trial in the shipped reports fell, so their "
              "distances are unaffected.",
              "- Launch speed, launch elevation and peak foot speed are kick_metrics' (end of the first contact; "
              "up to the first contact); rows written before it hold the older maxima over 10 ms ticks.",
              ""]
    out = directory / "report.md"
    out.write_text("\n".join(lines))
    return out
