"""Every TrialRow is made here: a kick trial's from its engine-neutral outcome (the CPU
loop's and a batching backend's alike), a walk's, and a failed trial's."""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .core import trial_rules
from .results import NAN, TrialRow


@dataclass
class KickOutcome:
    """What one kick trial produced, in engine-neutral numbers: what kickbench.kick_trial
    reads off the CPU loop, and kickbench.batch_kicks off one lane of a batch."""

    error: str  # "" when the trial ran to its end
    fell: bool
    fall_time: float  # nan if it did not fall
    sim_time: float  # when the trial ended
    wall_time: float  # s of wall time for the trial (a batch's share per trial)
    trunk_start: np.ndarray  # (2+,) world trunk origin at the start ...
    trunk_final: np.ndarray  # ... and at the end
    ball_start: np.ndarray  # (3,) where the ball was placed
    ball_final: np.ndarray  # (3,) where it was at the end
    moved: bool  # trial_rules.TrialTicks.moved
    rest_since: float  # trial_rules.TrialTicks.rest_since at the end
    kick: dict | None  # core.kick_metrics.summary of the trial (None: the ball was never placed)
    min_feet_gap: float = math.inf  # smallest foot-box separation in the kick step (CPU loop only)
    yaw_at_kick: float = NAN  # measured trunk yaw when the kick step began (directional kicks, CPU loop)


def stamped(row: TrialRow, stamp: dict | None, backend: str) -> TrialRow:
    """`row` with the run's engine version, commit and scenario hash (kickbench.runner's stamp)."""
    if not stamp:
        return row
    return replace(row, engine_version=stamp.get("engines", {}).get(backend, ""), commit=stamp.get("commit", ""),
                   scenario_hash=stamp.get("scenario_hash", row.scenario_hash))


def failed_row(sc, backend: str, case: str, approach: str, placement: int, trial: int, seed: int, error: str,
               wall_time: float = NAN) -> TrialRow:
    """The row of a trial that produced no outcome (an exception, a worker that died)."""
    return TrialRow(scenario=sc.name, backend=backend, case=case, approach=approach, placement=placement,
                    trial=trial, seed=seed, ok=False, error=error, fell=False, fall_time_s=NAN, sim_time_s=0.0,
                    wall_time_s=wall_time, real_time_factor=NAN, walked_s=0.0, distance_travelled_m=NAN)


def walk_row(sc, backend: str, case: str, trial: int, seed: int, res) -> TrialRow:
    """A walking trial's row from kickbench.sim.simulate's result."""
    start = res.start.base_pos if res.start is not None else np.zeros(3)
    end = res.final.base_pos if res.final is not None else start
    walked = res.fall_time if res.fell else res.sim_time
    return TrialRow(
        scenario=sc.name, backend=backend, case=case, approach="walk", placement=0, trial=trial,
        seed=seed, ok=res.error is None, error=res.error or "", fell=res.fell,
        fall_time_s=res.fall_time if res.fell else NAN, sim_time_s=res.sim_time, wall_time_s=res.wall_time,
        real_time_factor=res.real_time_factor, walked_s=float(walked),
        distance_travelled_m=float(np.hypot(*(end[:2] - start[:2]))))


def kick_row(sc, backend: str, kick, placement: int, trial: int, seed: int, su, walk_end: float,
             planned_foot_speed: float, o: KickOutcome) -> TrialRow:
    """A kick trial's row. `su`: its kickbench.kick_trial.KickSetup; `walk_end`: the end of
    its walk (kick_trial.walk_end_time); `planned_foot_speed`: kick_trial.planned_foot_speed."""
    disp = np.asarray(o.ball_final, float)[:2] - np.asarray(o.ball_start, float)[:2]
    dist = float(np.hypot(*disp))
    contacts = int(o.kick["ball_contacts"]) if o.kick is not None else 0
    touched = bool(trial_rules.kicked(np, bool(o.moved), contacts))
    # from the target direction (the heading for a sagittal kick)
    yaw = su.target_yaw if su.omni else su.heading
    fwd = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    direction_err = math.degrees(math.atan2(fwd[0] * disp[1] - fwd[1] * disp[0], fwd[:2] @ disp)) if dist > 0.05 else NAN
    at_rest = trial_rules.ball_at_rest(np, o.sim_time, walk_end, o.rest_since)
    trunk = np.asarray(o.trunk_final, float)[:2] - np.asarray(o.trunk_start, float)[:2]
    mi = su.mi
    return TrialRow(
        scenario=sc.name, backend=backend, case=kick.name, approach=kick.approach, placement=placement,
        trial=trial, seed=seed, ok=not o.error, error=o.error, fell=bool(o.fell),
        fall_time_s=float(o.fall_time) if o.fell else NAN, sim_time_s=float(o.sim_time), wall_time_s=o.wall_time,
        real_time_factor=o.sim_time / o.wall_time if o.wall_time > 0 else NAN,
        walked_s=float(o.fall_time if o.fell else o.sim_time), distance_travelled_m=float(np.hypot(*trunk)),
        ball_x_b_m=su.x_b, ball_lateral_m=su.lateral, ball_angle_rad=su.angle, contact=touched,
        ball_distance_m=dist if touched else 0.0, ball_at_rest=bool(at_rest), direction_error_deg=direction_err,
        kick_duration_s=su.t_k, kick_step_hz=1.0 / su.step_duration,
        omega_k=mi.omega_k if mi else NAN, alpha_k=mi.alpha_k if mi else NAN, theta_k=mi.theta_k if mi else NAN,
        theta_ext=mi.theta_ext if mi else NAN, knee_gain=mi.knee_gain if mi else NAN,
        **metric_columns(o.kick, planned_foot_speed),
        **omni_columns(su, o))


def omni_columns(su, o: KickOutcome) -> dict:
    """The lateral and omnidirectional kicks' columns (filled for every kick): the target
    direction, the time from the kick command to the first foot-ball contact, the feet's
    smallest separation in the kick step, the measured heading's error at the kick step
    and the walk-turn's steps."""
    first = float(o.kick["first_contact_time"]) if o.kick is not None else NAN
    out = dict(target_direction_deg=math.degrees(su.target_direction), time_to_contact_s=first - su.t_command,
               min_feet_gap_m=o.min_feet_gap if math.isfinite(o.min_feet_gap) else NAN, turn_steps=su.turn_steps)
    if su.omni and math.isfinite(o.yaw_at_kick):
        err = o.yaw_at_kick - su.heading
        out["heading_error_deg"] = math.degrees(math.atan2(math.sin(err), math.cos(err)))
    return out


def metric_columns(m: dict | None, planned: float) -> dict:
    """TrialRow's kick-metric columns from kick_metrics.summary of one trial."""
    if m is None:
        return dict(planned_foot_speed_mps=planned)
    f = {k: float(v) for k, v in m.items()}
    return dict(
        planned_foot_speed_mps=planned, launch_speed_mps=f["ball_speed3d_after_contact"],
        launch_elevation_deg=f["launch_elevation_deg"], peak_foot_speed_mps=f["peak_foot_speed"],
        foot_speed_at_contact_mps=f["foot_speed_at_contact"], ball_speed_after_contact_mps=f["ball_speed_after_contact"],
        ball_speed3d_after_contact_mps=f["ball_speed3d_after_contact"],
        ball_spin_ratio_after_contact=f["ball_spin_ratio_after_contact"], ball_contacts=int(m["ball_contacts"]),
        rolling_speed_mps=f["rolling_speed"], first_contact_time_s=f["first_contact_time"])


__all__ = ["KickOutcome", "failed_row", "kick_row", "metric_columns", "omni_columns", "stamped", "walk_row"]
