"""Plots: the paper's Fig. 3 leg-angle plot and the "where the distance goes" figure
(distance distributions, heat maps and ball paths are in kickbench.report)."""
from __future__ import annotations

from pathlib import Path

import numpy as np


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def leg_angle_plot(trace, setup, out: Path, title: str = "", impact_time: float | None = None) -> Path:
    """Planned and measured (~) leg swing angle over the kick, phases marked (Fig. 3).
    `impact_time` (sim time, e.g. the row's first_contact_time_s) marks the first foot-ball
    contact; without it the first tick the ball moves after its placement is marked."""
    plt = _plt()
    mi = setup.mi
    t = np.asarray(trace.t)
    t_kick = setup.t_kick_start
    sel = (t >= t_kick - 0.15) & (t <= t_kick + setup.t_k + 0.4)
    tt = t[sel] - t_kick
    fig, ax = plt.subplots(figsize=(6.4, 3.4), dpi=120)
    ax.plot(tt, np.asarray(trace.theta_plan)[sel], label=r"$\theta_l$ planned", color="C0")
    ax.plot(tt, np.asarray(trace.theta_meas)[sel], "--", label=r"$\tilde\theta_l$ measured", color="C1")
    if mi is not None:
        th = np.asarray(trace.theta_plan)[sel]
        om = np.gradient(np.nan_to_num(th), tt) if len(tt) > 2 else np.zeros_like(tt)
        ax2 = ax.twinx()
        ax2.plot(tt, om, color="C2", lw=0.8, alpha=0.6, label=r"$\omega_l$ planned")
        ax2.set_ylabel(r"$\omega_l$ (rad/s)", color="C2")
        bounds = np.cumsum([0.0, mi.t_pre, mi.t_sw, mi.t_ext, mi.t_ret])
        for b0, b1, name in zip(bounds[:-1], bounds[1:], "PSCR"):
            ax.axvspan(b0, b1, alpha=0.07 if name in "PC" else 0.14, color="grey")
            ax.text(0.5 * (b0 + b1), 0.97, name, transform=ax.get_xaxis_transform(), ha="center", va="top")
        ax.axhline(mi.theta_k, color="k", lw=0.6, ls=":")
        ax.text(tt[0], mi.theta_k, r" $\theta_k$", va="bottom", fontsize=8)
    t_imp = None
    if impact_time is not None and np.isfinite(impact_time):
        t_imp = float(impact_time) - t_kick
    else:  # the ball settles for a few ms where it is placed (before the kick step): skip that
        ball_speed = np.linalg.norm(np.asarray(trace.ball_vel)[sel], axis=1)
        moving = np.nonzero((ball_speed > 0.05) & (tt > 0.0))[0]
        t_imp = float(tt[moving[0]]) if len(moving) else None
    if t_imp is not None:
        ax.axvline(t_imp, color="C3", lw=0.8)
        ax.text(t_imp, 0.02, " impact", transform=ax.get_xaxis_transform(), color="C3", fontsize=8)
    ax.set_xlabel("time since the kick started (s)")
    ax.set_ylabel(r"swing angle $\theta_l$ (rad)")
    ax.set_title(title or "Maximum-impulse kick: leg swing angle", fontsize=9)
    ax.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out


def _mean_sd(v: np.ndarray) -> tuple[float, float]:
    """Mean and SD of the finite values (nan when there are none: a missing bar)."""
    v = v[np.isfinite(v)]
    return (float(v.mean()), float(v.std())) if len(v) else (np.nan, np.nan)


STAGES = (("planned_foot_speed_mps", "planned\nfoot"), ("foot_speed_at_contact_mps", "foot at\ncontact"),
          ("ball_speed_after_contact_mps", "ball after\ncontact"), ("rolling_speed_mps", "rolling\n(end of slip)"))


def distance_budget_plot(df, out: Path, decel: float) -> Path:
    """Where the distance goes, per case (colour) and backend (marker): the speed at
    each stage of the kick (mean +- SD over trials), then the distance a ball rolling
    at the rolling speed would cover (v^2 / 2a) beside the measured distance."""
    plt = _plt()
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch
    ok = df[df.ok]
    groups = sorted({(c, b) for b, c in zip(ok.backend, ok.case)})  # by case, then backend
    cases = sorted({c for c, _ in groups})
    backends = sorted({b for _, b in groups})
    marker = dict(zip(backends, "osD^v<>p*"))
    color = {c: f"C{i}" for i, c in enumerate(cases)}
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11.0, 4.2), dpi=120, gridspec_kw=dict(width_ratios=(1.0, 1.1)))
    x = np.arange(len(STAGES))
    for j, (c, b) in enumerate(groups):
        g = ok[(ok.backend == b) & (ok.case == c)]
        mean, sd = np.array([_mean_sd(g[col].astype(float).to_numpy()) for col, _ in STAGES]).T
        shift = 0.05 * (j - (len(groups) - 1) / 2)
        ax.errorbar(x + shift, mean, yerr=sd, color=color[c], marker=marker[b], ms=4, lw=1.0, capsize=2)
    ax.set_xticks(x, [label for _, label in STAGES], fontsize=8)
    ax.set_ylabel("speed (m/s)")
    ax.set_ylim(bottom=0.0)
    ax.set_title("Speed at each stage of the kick", fontsize=9)
    handles = [Line2D([], [], color=color[c], lw=1.5, label=c) for c in cases] + \
              [Line2D([], [], color="k", marker=marker[b], ls="", ms=4, label=b) for b in backends]
    ax.legend(handles=handles, fontsize=7, loc="lower left")
    w = 0.38
    for j, (c, b) in enumerate(groups):
        g = ok[(ok.backend == b) & (ok.case == c)]
        roll = g.rolling_speed_mps.astype(float).to_numpy() ** 2 / (2.0 * decel)
        dist = g.ball_distance_m.astype(float).to_numpy()
        for dx, v, alpha in ((-w / 2, roll, 0.35), (w / 2, dist, 1.0)):
            m, sd = _mean_sd(v)
            ax2.bar(j + dx, m, w, yerr=sd, color=color[c], alpha=alpha, capsize=2)
    ax2.set_xticks(range(len(groups)), [f"{b}\n{c}" for c, b in groups], fontsize=7, rotation=35, ha="right",
                   rotation_mode="anchor")
    ax2.set_ylabel("m")
    ax2.set_title(f"Distance: rolling speed's v^2 / 2a (a = {decel:.2f} m/s^2) vs measured", fontsize=9)
    ax2.legend(handles=[Patch(color="grey", alpha=0.35, label="rolling v^2 / 2a"),
                        Patch(color="grey", label="measured distance")], fontsize=7, loc="upper left")
    fig.suptitle("Where the distance goes (means +- SD over trials)", fontsize=10)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out
