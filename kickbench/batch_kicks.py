"""Kick trials as one batch on a batching backend (MJX): the same setup, plans and
ball-placement protocol as kickbench.kick_trial, the same rules (core.trial_rules), and
the same TrialRow per trial (kickbench.trial_rows)."""
from __future__ import annotations

import time

import numpy as np

from .backends.mjx_backend import BallPlacement
from .core.gait import Plan
from .kick_trial import (PARKED_BALL, ball_offset, kick_window_end, placement_time, planned_foot_speed, setup_kick,
                         walk_end_time)
from .scenario import Scenario
from .seeds import trial_seed
from .trial_rows import KickOutcome, kick_row, stamped
from .trials import controller_for


def run_kick_cells(backend, sc: Scenario, cells, stamp: dict | None = None, chunk: int | None = None):
    """Rows for `cells` (kick cells only) on a batching backend, `chunk` trials per
    device batch (default: the backend's chunk_size, else 4096). The runner's entry
    for a batching backend: the scenario's cells become stacked plans and ball
    placements for `backend.simulate_batch`, whose arrays become one KickOutcome and
    TrialRow per cell (kickbench.trial_rows), as the CPU loop's do. A fall does not end
    a kick trial (stop_on_fall off), as on CPU."""
    chunk = chunk or getattr(backend, "chunk_size", 4096)
    controller = controller_for(sc)
    names = [w.name for w in sc.walks] + [k.name for k in sc.kicks]
    kicks = {k.name: k for k in sc.kicks}
    if any(c.case not in kicks for c in cells):
        raise ValueError(f"backend {backend.name!r} batches kick trials only; walk cases run on CPU backends")
    seeds = [trial_seed(sc, names.index(c.case), c.placement, c.trial) for c in cells]
    probe = [setup_kick(sc, kicks[c.case], controller, c.placement, s) for c, s in zip(cells, seeds)]
    pad = max(len(su.plan.t0) for su in probe)
    setups = [setup_kick(sc, kicks[c.case], controller, c.placement, s, pad_to=pad) for c, s in zip(cells, seeds)]
    duration = sc.kick_gait.timeout_s
    walk_end = [walk_end_time(sc, su) for su in setups]
    per_call = min(chunk, len(cells))  # every call this size (the last one padded): one compiled shape
    for lo in range(0, len(cells), chunk):
        part = range(lo, min(lo + chunk, len(cells)))
        plans = Plan(*(np.stack(x) for x in zip(*[setups[i].plan for i in part])))
        # yaw 0: the offset (core.trial_rules.placement_offset) is already in the world frame
        place = BallPlacement(time=np.array([placement_time(setups[i]) for i in part]),
                              side=np.array([setups[i].side for i in part], np.int32),
                              offset=np.stack([ball_offset(setups[i]) for i in part]), yaw=np.zeros(len(part)),
                              window_end=np.array([kick_window_end(setups[i]) for i in part]),
                              rest_after=np.array([walk_end[i] for i in part]))  # the trial ends at rest, as on CPU
        t_wall = time.perf_counter()
        res = backend.simulate_batch(controller, plans, np.asarray(PARKED_BALL), duration, ball_place=place,
                                     chunk_size=per_call, stop_on_fall=False)
        wall = (time.perf_counter() - t_wall) / len(part)
        for j, i in enumerate(part):
            su, cell = setups[i], cells[i]
            row = kick_row(sc, backend.name, kicks[cell.case], cell.placement, cell.trial, seeds[i], su, walk_end[i],
                           planned_foot_speed(su), outcome(res, j, wall))
            yield stamped(row, stamp, backend.name)


def outcome(res, j: int, wall: float) -> KickOutcome:
    """Trial `j` of a batching backend's BatchResult as an engine-neutral KickOutcome."""
    placed = res.ball_placed is None or bool(res.ball_placed[j])
    return KickOutcome(
        error=f"diverged: {res.diverge_error(j)}" if res.diverged[j] else "", fell=bool(res.fell[j]),
        fall_time=float(res.fall_time[j]), sim_time=float(res.sim_time[j]), wall_time=wall,
        trunk_start=res.trunk_start[j], trunk_final=res.trunk_final[j], ball_start=res.ball_start[j],
        ball_final=res.ball_final[j], moved=bool(res.ball_moved[j]), rest_since=float(res.ball_rest_since[j]),
        kick={k: v[j] for k, v in res.kick.items()} if placed else None)


__all__ = ["outcome", "run_kick_cells"]
