"""Decompose the omnidirectional maximum-impulse kick's distance (docs/kicks.md, "Why 90 deg
reaches a third ..." and "The kicking foot yawed"), MuJoCo, the scenario's seeds, per case and
plan (--yaw off: the shipped plan, the swing plane turned alone; on: the kicking foot yawed,
kickbench.kick_trial.FOOT_YAW). Columns, means over the trials unless said:

  falls; dist (m); err: mean |direction error| of the trials that moved the ball (deg);
  gap: the feet's smallest separation over all trials (m); planned: omega_k (z_h - r_b) (m/s);
  joints / trunk / total: the strike point's velocity along the target on the tick before the
  first contact, from the leg's joint rates (the base held) / the base's motion / both (m/s);
  foot_contact, ball, rolling: TrialRow's foot speed at contact, ball speed after contact and
  rolling speed (m/s); ttc: the command to the first contact (s); hip_yaw: the measured hip
  yaw then (rad); heading: TrialRow's heading_error_deg; d_roll, d_yaw: the trunk's roll and
  yaw change from the kick's start (its Prepare) to its planned impact (deg); travel /
  travel_joints: the strike point's world travel along the target over that time, and the
  joints' share of it (m; the ball lies x_b - r_b = 0.09 m away); contact: the share of
  trials whose foot met the ball.

    python tools/omni_decompose.py [--trials 5] [--cases omni@0,omni@45,omni@90] [--yaw both|on|off]
"""
from __future__ import annotations

import argparse
import math
import sys

import numpy as np


def run(case: str, trials: int, yaw: bool, scenario: str):
    from kickbench import kick_trial
    from kickbench.backends.mujoco_backend import MujocoBackend
    from kickbench.core.kinematics import hip_point, leg_fk, quat_to_mat
    from kickbench.core.robot import ANKLE_TO_SOLE, FOOT_HEIGHT
    from kickbench.scenario import load
    from kickbench.seeds import trial_seed
    from kickbench.trials import scene_for
    sc = load(scenario)
    names = [w.name for w in sc.walks] + [k.name for k in sc.kicks]
    kick = next(k for k in sc.kicks if k.name == case)
    kick_trial.FOOT_YAW = yaw
    be = MujocoBackend()
    be.build(scene_for(sc))
    out = []
    for trial in range(trials):
        rec = []
        orig = kick_trial.measured_foot

        def spy(obs, side, _orig=orig):
            rec.append((float(obs.t), np.array(obs.base_pos), np.array(obs.base_quat), np.array(obs.joint_q)))
            return _orig(obs, side)
        kick_trial.measured_foot = spy
        try:
            row, tr, su = kick_trial.run_kick(be, sc, kick, 0, trial, trial_seed(sc, names.index(case), 0, trial),
                                              trace=True)
        finally:
            kick_trial.measured_foot = orig
        legs = kick_trial._leg(su.side)
        hip = hip_point("left" if su.side == 0 else "right")
        strike = np.array([su.strike[0], su.strike[1], -ANKLE_TO_SOLE + FOOT_HEIGHT / 2]) if su.strike is not None \
            else np.array([kick_trial.FOOT_TIP_X, 0.0, -ANKLE_TO_SOLE + FOOT_HEIGHT / 2])

        def point(base_pos, base_quat, jq):
            rb = quat_to_mat(np, base_quat)
            ankle, rf = leg_fk(np, jq[legs])
            return base_pos + rb @ (hip + ankle + rf @ strike)
        ts = np.array([r[0] for r in rec])
        tc = row.first_contact_time_s
        i = int(np.searchsorted(ts, tc)) - 1  # the last tick before contact
        i = max(min(i, len(rec) - 1), 1)
        a, b = rec[i - 1], rec[i]
        dt = b[0] - a[0]
        v_total = (point(b[1], b[2], b[3]) - point(a[1], a[2], a[3])) / dt
        v_joint = (point(b[1], b[2], b[3]) - point(b[1], b[2], a[3])) / dt  # the joints' motion, the base held at b
        # the trunk's roll and yaw and the strike point's travel along the target from the kick's
        # start (its Prepare) to its planned impact, in the world
        t_step = float(su.plan.t0[su.kick_step])
        p0 = float(su.plan.kick_param[su.kick_step][0])

        def at(t):
            j = min(int(np.searchsorted(ts, t)), len(rec) - 1)
            return rec[j]

        def rpy(q):
            r = quat_to_mat(np, q)
            return math.degrees(math.atan2(r[2, 1], r[2, 2])), math.degrees(math.atan2(r[1, 0], r[0, 0]))
        s0, s1 = at(t_step + p0), at(t_step + p0 + su.mi.t_impact)
        (roll0, yaw0), (roll1, yaw1) = rpy(s0[2]), rpy(s1[2])
        ty = su.target_yaw
        dvec = np.array([math.cos(ty), math.sin(ty), 0.0])
        travel = float((point(s1[1], s1[2], s1[3]) - point(s0[1], s0[2], s0[3])) @ dvec)
        travel_legs = float((point(s1[1], s1[2], s1[3]) - point(s1[1], s1[2], s0[3])) @ dvec)
        d = np.array([math.cos(ty), math.sin(ty), 0.0])
        yaw_meas = np.nan
        if su.foot_yaw != 0.0:  # the measured hip yaw when the kick starts and at contact
            yaw_meas = float(b[3][legs][0])
        out.append(dict(dist=row.ball_distance_m, err=row.direction_error_deg, fell=row.fell, gap=row.min_feet_gap_m,
                        planned=row.planned_foot_speed_mps, foot_contact=row.foot_speed_at_contact_mps,
                        ball=row.ball_speed_after_contact_mps, rolling=row.rolling_speed_mps,
                        joints=float(v_joint @ d), trunk=float((v_total - v_joint) @ d), total=float(v_total @ d),
                        ttc=row.time_to_contact_s, hip_yaw=yaw_meas, heading=row.heading_error_deg,
                        d_roll=roll1 - roll0, d_yaw=yaw1 - yaw0, travel=travel, travel_joints=travel_legs,
                        contact=float(row.contact)))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--cases", default="omni@0,omni@45,omni@90")
    ap.add_argument("--yaw", default="both", choices=("both", "on", "off"))
    ap.add_argument("--scenario", default=str(__import__("pathlib").Path(__file__).resolve().parents[1] / "scenarios" / "omnidirectional.toml"))
    a = ap.parse_args(argv)
    keys = ("dist", "err", "gap", "planned", "joints", "trunk", "total", "foot_contact", "ball", "rolling", "ttc",
            "hip_yaw", "heading", "d_roll", "d_yaw", "travel", "travel_joints", "contact")
    print("case yaw falls " + " ".join(keys))
    for case in a.cases.split(","):
        for yaw in ((False, True) if a.yaw == "both" else (a.yaw == "on",)):
            if case.endswith("@0") and yaw:
                continue  # 0 deg has no yaw
            rows = run(case, a.trials, yaw, a.scenario)
            m = {k: np.nanmean([r[k] for r in rows]) if not all(np.isnan(r[k]) for r in rows) else np.nan for k in keys}
            m["gap"] = min(r["gap"] for r in rows)
            m["err"] = np.nanmean([abs(r["err"]) for r in rows]) if any(np.isfinite(r["err"]) for r in rows) else np.nan
            print(case, "on" if yaw else "off", sum(r["fell"] for r in rows),
                  " ".join(f"{m[k]:.3f}" for k in keys), flush=True)


if __name__ == "__main__":
    sys.exit(main())
