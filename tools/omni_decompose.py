"""Decompose the omnidirectional maximum-impulse kick's distance (docs/kicks.md, "Why 90 deg
reaches a third ..." and "The kicking foot yawed"), MuJoCo, the scenario's seeds, per case and
plan (--yaw off: the shipped plan, the swing plane turned alone; on: the kicking foot yawed,
kickbench.kick_trial.FOOT_YAW). Columns, means over the trials unless said:

  falls; dist (m); err: mean |direction error| of the trials that moved the ball (deg);
  gap: the feet's smallest separation over all trials (m); planned: omega_k (z_h - r_b) (m/s);
  joints / trunk / total: the strike point's velocity along the target between the last two
  observations before the first contact (every physics step where the trial samples the kick
  finely, as near contact; ticks elsewhere: the docs' tables before 22c95da used ticks), from
  the leg's joint rates (the base held) / the base's motion / both (m/s);
  foot_contact, ball, rolling: TrialRow's foot speed at contact, ball speed after contact and
  rolling speed (m/s); ttc: the command to the first contact (s); hip_yaw: the measured hip
  yaw then (rad); heading: TrialRow's heading_error_deg; d_roll, d_yaw: the trunk's roll and
  yaw change from the kick's start (its Prepare) to its planned impact (deg); travel /
  travel_joints: the strike point's world travel along the target over that time, and the
  joints' share of it (m; the ball lies x_b - r_b = 0.09 m away); contact: the share of
  trials whose foot met the ball; ankle_pre, roll_rate_pre: the stance ankle roll's torque
  (N m) and the trunk's roll rate (rad/s) in the 0.1 s before the Prepare; ankle_swing,
  ankle_swing_max: the stance ankle roll's mean and largest |torque| from the Prepare to the
  planned impact (N m; a 19 kg robot on a 17 cm wide foot tips at M g W / 2 = 15.8 N m);
  hip_roll_moment: the kicking hip's torque (yaw, roll, pitch joints) about the trunk's roll
  axis then (N m).

    python tools/omni_decompose.py [--trials 5] [--cases omni@0,omni@45,omni@90] [--yaw both|on|off]
                                   [--diagnostic NAME]

--diagnostic changes the yawed plan (--yaw on) to isolate a part (docs/kicks.md, "The kicking
foot yawed"): shipped-swing (the yawed leg on the shipped plan's omega_k and alpha_k), no-shift
(no outward shift: the feet overlap), delay-only (the shipped plan delayed by the yawed plan's
two turns, no yaw), slow-turn (the turn in twice its time), held-knee (the knee modifier held
wherever the swing leaves the leg's sagittal plane).
"""
from __future__ import annotations

import argparse
import math
import sys

import numpy as np


def run(case: str, trials: int, yaw: bool, scenario: str):
    from kickbench import kick_trial
    from kickbench.backends.mujoco_backend import MujocoBackend
    from kickbench.core.kinematics import hip_point, leg_fk, quat_to_mat, rot_x, rot_z
    from kickbench.core.robot import ANKLE_TO_SOLE, FOOT_HEIGHT, FOOT_TIP_X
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
        observe = be.observe

        def spy(_observe=observe):  # every observation the trial makes (each tick, each physics step where it samples)
            obs = _observe()
            rec.append((float(obs.t), np.array(obs.base_pos), np.array(obs.base_quat), np.array(obs.joint_q),
                        np.array(be.data.qfrc_applied[be._d]), np.array(obs.gyro)))  # the last physics step's joint torques
            return obs
        be.observe = spy
        try:
            row, tr, su = kick_trial.run_kick(be, sc, kick, 0, trial, trial_seed(sc, names.index(case), 0, trial),
                                              trace=True)
        finally:
            be.observe = observe
        legs = kick_trial._leg(su.side)
        hip = hip_point("left" if su.side == 0 else "right")
        strike = np.array([su.strike[0], su.strike[1], -ANKLE_TO_SOLE + FOOT_HEIGHT / 2]) if su.strike is not None \
            else np.array([FOOT_TIP_X, 0.0, -ANKLE_TO_SOLE + FOOT_HEIGHT / 2])

        def point(base_pos, base_quat, jq):
            rb = quat_to_mat(np, base_quat)
            ankle, rf = leg_fk(np, jq[legs])
            return base_pos + rb @ (hip + ankle + rf @ strike)
        ts = np.array([r[0] for r in rec])
        tc = row.first_contact_time_s
        i = int(np.searchsorted(ts, tc)) - 1  # the last observation before contact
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
        # torques: the stance ankle roll's and the trunk's roll rate in the 0.1 s before the Prepare, the
        # stance ankle roll's mean and largest |.| from the Prepare to the planned impact, and the kicking
        # hip's torque vector (yaw, roll, pitch axes) about the trunk's roll axis then
        stance = kick_trial._leg(1 - su.side)
        t_kick = t_step + p0
        pre = [r for r in rec if t_kick - 0.1 <= r[0] < t_kick]
        swing = [r for r in rec if t_kick <= r[0] <= t_kick + su.mi.t_impact]

        def hip_roll_moment(r):
            qk, tk = r[3][legs], r[4][legs]
            a_r = rot_z(np, float(qk[0])) @ np.array([1.0, 0.0, 0.0])
            a_p = rot_z(np, float(qk[0])) @ rot_x(np, float(qk[1])) @ np.array([0.0, 1.0, 0.0])
            return float((tk[0] * np.array([0.0, 0.0, 1.0]) + tk[1] * a_r + tk[2] * a_p)[0])
        ankle_pre = float(np.mean([r[4][stance][5] for r in pre]))
        roll_rate_pre = float(np.mean([r[5][0] for r in pre]))
        ankle_swing = [r[4][stance][5] for r in swing]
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
                        contact=float(row.contact), ankle_pre=ankle_pre, roll_rate_pre=roll_rate_pre,
                        ankle_swing=float(np.mean(ankle_swing)), ankle_swing_max=float(np.max(np.abs(ankle_swing))),
                        hip_roll_moment=float(np.mean([hip_roll_moment(r) for r in swing]))))
    return out


def diagnose(name: str | None) -> None:
    """Patch the yawed plan for one diagnostic (module docstring)."""
    import dataclasses
    import functools

    from kickbench import kick_trial
    from kickbench.core import kick_plan, kicks
    if name is None:
        return
    plan_directional, turn_time = kick_trial.plan_directional, kick_trial.foot_yaw_turn_time
    if name == "shipped-swing":
        def pd(sc, kick, controller, x_b, foot_yaw=False):
            mi, der = plan_directional(sc, kick, controller, x_b, foot_yaw)
            mi0, _ = plan_directional(sc, kick, controller, x_b, False)
            return dataclasses.replace(mi, omega_k=mi0.omega_k, alpha_k=mi0.alpha_k), der
        kick_trial.plan_directional = pd
    elif name == "no-shift":
        kicks.yaw_widening = lambda xp, phi: 0.0 * phi
    elif name == "delay-only":
        phi = {}

        def pd(sc, kick, controller, x_b, foot_yaw=False):
            phi["v"] = kick_plan.foot_yaw_for(controller.robot, kick.leg, math.radians(kick.direction_deg))
            return plan_directional(sc, kick, controller, x_b, False)
        kick_trial.plan_directional = pd
        kick_trial.foot_yaw_turn_time = lambda robot, side, q, _phi, *a: turn_time(robot, side, q, phi["v"], *a)
    elif name == "slow-turn":
        kick_trial.foot_yaw_turn_time = lambda *a: 2.0 * turn_time(*a)
    elif name == "held-knee":
        kick_trial.derive_directional = functools.partial(kick_plan.derive_directional, hold_knee=True)
    else:
        raise SystemExit(f"unknown --diagnostic {name!r}")


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--cases", default="omni@0,omni@45,omni@90")
    ap.add_argument("--yaw", default="both", choices=("both", "on", "off"))
    ap.add_argument("--scenario", default=str(__import__("pathlib").Path(__file__).resolve().parents[1] / "scenarios" / "omnidirectional.toml"))
    ap.add_argument("--diagnostic", choices=("shipped-swing", "no-shift", "delay-only", "slow-turn", "held-knee"))
    a = ap.parse_args(argv)
    diagnose(a.diagnostic)
    keys = ("dist", "err", "gap", "planned", "joints", "trunk", "total", "foot_contact", "ball", "rolling", "ttc",
            "hip_yaw", "heading", "d_roll", "d_yaw", "travel", "travel_joints", "contact", "ankle_pre", "roll_rate_pre",
            "ankle_swing", "ankle_swing_max", "hip_roll_moment")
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
