"""Offscreen MuJoCo rendering of a trial: a filmstrip PNG (MUJOCO_GL=egl)."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np


def filmstrip(backend, controller, plan, duration: float, out: Path, frames: int = 8, ball_pos=(20.0, 20.0, 0.11),
              width: int = 320, height: int = 400, times=None, camera_distance: float = 2.6, azimuth: float = 120.0,
              title: str | None = None) -> Path:
    """Run the trial on the MuJoCo backend and tile `frames` snapshots in one PNG."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import mujoco

    from .sim import simulate

    times = list(times) if times is not None else list(np.linspace(0.0, duration, frames + 1)[1:])
    renderer = mujoco.Renderer(backend.model, height=height, width=width)
    cam = mujoco.MjvCamera()
    cam.distance, cam.azimuth, cam.elevation = camera_distance, azimuth, -15.0
    shots: list[tuple[float, np.ndarray]] = []

    def tick(obs, info):
        if times and obs.t >= times[0] - 1e-9:
            cam.lookat[:] = (obs.base_pos[0] + 0.3 * (ball_pos[0] < 10), obs.base_pos[1], 0.55)
            renderer.update_scene(backend.data, cam)
            shots.append((obs.t, renderer.render().copy()))
            times.pop(0)
        return False

    simulate(backend, controller, plan, duration, ball_pos=ball_pos, on_tick=tick, stop_on_fall=False)
    renderer.close()
    fig, axes = plt.subplots(1, len(shots), figsize=(2.0 * len(shots), 2.6), dpi=110)
    for ax, (t, img) in zip(np.atleast_1d(axes), shots):
        ax.imshow(img)
        ax.set_title(f"t = {t:.2f} s", fontsize=8)
        ax.axis("off")
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out
