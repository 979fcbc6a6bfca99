"""Filmstrip of a walking trial on MuJoCo: reports/walk_filmstrip.png."""
import argparse
from pathlib import Path

from kickbench.backends.mujoco_backend import MujocoBackend
from kickbench.core.controller import Controller
from kickbench.core.gait import plan_steps
from kickbench.core.robot import Scene
from kickbench.render import filmstrip

ap = argparse.ArgumentParser(description=__doc__)
ap.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "reports" / "walk_filmstrip.png"))
ap.add_argument("--vx", type=float, default=0.2)
args = ap.parse_args()
be = MujocoBackend()
be.build(Scene())
plan = plan_steps(12, (args.vx, 0.0, 0.0))
times = [1.5 + i * 0.21 for i in range(10)]
print(filmstrip(be, Controller(), plan, 4.0, Path(args.out), times=times,
                title=f"adult135 walking at {args.vx} m/s, 2.4 steps/s (MuJoCo)"))
