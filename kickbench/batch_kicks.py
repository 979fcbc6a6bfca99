"""Kick trials as one batch on a batching backend (MJX): the same setup, plans and
ball-placement protocol as kickbench.kick_trial, the same TrialRow per trial."""
from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Iterator

import numpy as np

from .backends.mjx_backend import BallPlacement
from .core import kick_metrics as km
from .core.gait import Plan
from .kick_trial import PARKED_BALL, kick_window_end, metric_columns, planned_foot_speed, setup_kick
from .results import NAN, TrialRow
from .scenario import Scenario
from .seeds import trial_seed
from .trials import controller_for


def ball_offset(su) -> np.ndarray:
    """Ball centre relative to the kicking foot's measured tip (world xy), as
    kick_trial.ball_in_front with the tip at the origin."""
    fwd = np.array([math.cos(su.heading), math.sin(su.heading)])
    left = np.array([-fwd[1], fwd[0]])
    xy = fwd * su.x_b * math.cos(su.angle) + left * (su.x_b * math.sin(su.angle) + su.lateral) + su.noise
    return np.array([xy[0], xy[1], 0.0])


def walk_end_time(sc: Scenario, su) -> float:
    """End of the walk after the kick step: from then on the trial ends when its ball
    rests (kick_trial.run_kick's walk_end)."""
    return float(su.plan.t0[su.kick_step] + su.step_duration) + sc.kick_gait.walk_after_s


def run_kick_cells(backend, sc: Scenario, cells, stamp: dict | None = None, chunk: int | None = None) -> Iterator[TrialRow]:
    """Rows for `cells` (kick cells only) on a batching backend, `chunk` trials per
    device batch (default: the backend's chunk_size, else 4096). The runner's entry
    for a batching backend: the scenario's cells become stacked plans and ball
    placements for `backend.simulate_batch`, whose arrays become one TrialRow per
    cell, the same protocol and columns as the CPU backends (kickbench.kick_trial)."""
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
    stamp = stamp or {}
    for lo in range(0, len(cells), chunk):
        part = range(lo, min(lo + chunk, len(cells)))
        plans = Plan(*(np.stack(x) for x in zip(*[setups[i].plan for i in part])))
        # yaw 0: the offset is already in the world frame
        place = BallPlacement(time=np.array([float(setups[i].plan.t0[setups[i].kick_step]) for i in part]),
                              side=np.array([setups[i].side for i in part], np.int32),
                              offset=np.stack([ball_offset(setups[i])[:2] for i in part]), yaw=np.zeros(len(part)),
                              window_end=np.array([kick_window_end(setups[i]) for i in part]),
                              rest_after=np.array([walk_end[i] for i in part]))  # the trial ends at rest, as on CPU
        t_wall = time.perf_counter()
        res = backend.simulate_batch(controller, plans, np.asarray(PARKED_BALL), duration, ball_place=place,
                                     chunk_size=per_call)
        wall = (time.perf_counter() - t_wall) / len(part)
        for j, i in enumerate(part):
            yield _row(sc, backend.name, kicks[cells[i].case], cells[i], seeds[i], setups[i], res, j, wall, stamp,
                       controller)


def _row(sc, backend_name, kick, cell, seed, su, res, j, wall, stamp, controller) -> TrialRow:
    disp = res.ball_final[j, :2] - res.ball_start[j, :2]
    dist = float(np.hypot(*disp))
    fwd = np.array([math.cos(su.heading), math.sin(su.heading)])
    touched = bool(res.ball_touch[j]) and int(res.kick["ball_contacts"][j]) > 0  # as kick_trial._row
    direction = math.degrees(math.atan2(fwd[0] * disp[1] - fwd[1] * disp[0], fwd @ disp)) if dist > 0.05 else NAN
    sim = float(res.sim_time[j])
    mi = su.mi
    walk_end = walk_end_time(sc, su)
    trunk = res.trunk_final[j, :2] - res.trunk_start[j, :2]
    row = TrialRow(
        scenario=sc.name, backend=backend_name, case=kick.name, approach=kick.approach, placement=cell.placement,
        trial=cell.trial, seed=seed, ok=not bool(res.diverged[j]),
        error=f"diverged: {res.diverge_error(j)}" if res.diverged[j] else "", fell=bool(res.fell[j]),
        fall_time_s=float(res.fall_time[j]) if res.fell[j] else NAN, sim_time_s=sim, wall_time_s=wall,
        real_time_factor=sim / wall if wall > 0 else NAN, walked_s=float(res.fall_time[j]) if res.fell[j] else sim,
        distance_travelled_m=float(np.hypot(*trunk)), ball_x_b_m=su.x_b, ball_lateral_m=su.lateral,
        ball_angle_rad=su.angle, contact=touched, ball_distance_m=dist if touched else 0.0,
        ball_at_rest=bool(km.ball_at_rest(np, sim, walk_end, float(res.ball_rest_since[j]))),
        direction_error_deg=direction, kick_duration_s=su.t_k,
        kick_step_hz=1.0 / su.step_duration, omega_k=mi.omega_k if mi else NAN, alpha_k=mi.alpha_k if mi else NAN,
        theta_k=mi.theta_k if mi else NAN,
        theta_ext=mi.theta_ext if mi else NAN, knee_gain=mi.knee_gain if mi else NAN,
        **metric_columns({k: v[j] for k, v in res.kick.items()}, planned_foot_speed(su)))
    return replace(row, engine_version=stamp.get("engines", {}).get(backend_name, ""), commit=stamp.get("commit", ""))
