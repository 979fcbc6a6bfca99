"""Kick trajectories as offsets to the swing foot (filled in by the kick issue).

`swing_offset(xp, kind, param, tau)` returns (dx, dz, dknee): sagittal offsets
of the swing foot (m, along the foot's forward axis and up) and a knee-angle
modifier (rad), at time tau since the kick step started.
"""
from __future__ import annotations

NONE = 0


def swing_offset(xp, kind, param, tau):
    zero = 0.0 * tau
    return zero, zero, zero
