"""Calibrate MuJoCo's ball-turf contact to a restitution coefficient with a drop test.

MuJoCo has no restitution coefficient: bounce comes from an under-damped contact,
solref = (timeconst, dampratio). This bisects the dampratio until a ball dropped
from 1 m rebounds with the requested e, and prints the table for core/calibration.py.
"""
import argparse
from dataclasses import replace

from kickbench.backends.mujoco_backend import MujocoBackend
from kickbench.core.calibration import MUJOCO_BALL_TIMECONST
from kickbench.core.robot import Scene
from kickbench.drop_test import drop_ball


def rebound(e_target: float, dampratio: float) -> float:
    be = MujocoBackend()
    be.build(Scene(), solref_override=(MUJOCO_BALL_TIMECONST, dampratio))
    return drop_ball(be)[1]


def calibrate(e: float) -> float:
    lo, hi = 0.0, 1.0  # more damping, less bounce
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if rebound(e, mid) > e:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("restitution", type=float, nargs="*", default=[0.5, 0.6, 0.7, 0.8])
    args = ap.parse_args()
    print("MUJOCO_BALL_DAMPRATIO = {")
    for e in args.restitution:
        print(f"    {e}: {calibrate(e):.6f},")
    print("}")


if __name__ == "__main__":
    main()
