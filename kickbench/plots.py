"""Plots: the paper's Fig. 3 leg-angle plot, distance distributions, heat maps, ball paths."""
from __future__ import annotations

from pathlib import Path

import numpy as np


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def leg_angle_plot(trace, setup, out: Path, title: str = "") -> Path:
    """Planned and measured (~) leg swing angle over the kick, phases marked (Fig. 3)."""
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
    ball_speed = np.linalg.norm(np.asarray(trace.ball_vel)[sel], axis=1)
    moving = np.nonzero(ball_speed > 0.05)[0]
    if len(moving):
        ax.axvline(tt[moving[0]], color="C3", lw=0.8)
        ax.text(tt[moving[0]], 0.02, " impact", transform=ax.get_xaxis_transform(), color="C3", fontsize=8)
    ax.set_xlabel("time since the kick started (s)")
    ax.set_ylabel(r"swing angle $\theta_l$ (rad)")
    ax.set_title(title or "Maximum-impulse kick: leg swing angle", fontsize=9)
    ax.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out
