"""Closed-loop real-time factor on one core next to raw mj_step throughput of the
same scene with zero torques, measured in the same process (their ratio is the
controller's and servo model's overhead)."""
import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from kickbench.backends.mujoco_backend import MujocoBackend  # noqa: E402
from kickbench.core.controller import Controller  # noqa: E402
from kickbench.core.gait import plan_steps  # noqa: E402
from kickbench.core.robot import Scene  # noqa: E402
from kickbench.sim import initial_state, simulate  # noqa: E402


def raw_rate(be, ctrl, plan, seconds):
    be.reset(initial_state(ctrl, plan, (20.0, 20.0, 0.11)))
    m, d = be.model, be.data
    n = int(seconds / m.opt.timestep)
    d.qfrc_applied[:] = 0.0
    t = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(m, d)
    return n / (time.perf_counter() - t)


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per measurement")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    be = MujocoBackend()
    be.build(Scene())
    ctrl = Controller()
    plan = plan_steps(int(args.seconds * 2.4), (0.0, 0.0, 0.0))
    dt = be.timestep
    raws, closed = [], []
    for _ in range(args.repeats):  # interleaved, so machine noise hits both
        raws.append(raw_rate(be, ctrl, plan, args.seconds) * dt)
        res = simulate(be, ctrl, plan, args.seconds)
        assert not res.fell and res.error is None, (res.fell, res.error)
        closed.append(res.real_time_factor)
    raw_rtf, loop_rtf = float(np.median(raws)), float(np.median(closed))
    print(f"mujoco {mujoco.__version__}, timestep {dt} s, control {ctrl.config.dt} s, {args.repeats} repeats (median)")
    print(f"raw mj_step, zero torques : {raw_rtf / dt:9.0f} steps/s  = {raw_rtf:6.1f} x real time")
    print(f"closed loop (walk in place): {loop_rtf / dt:9.0f} steps/s  = {loop_rtf:6.1f} x real time")
    print(f"ratio closed/raw           : {loop_rtf / raw_rtf:.2f}")


if __name__ == "__main__":
    main()
