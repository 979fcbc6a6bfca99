"""Why the kicking foot is faster or slower on one engine than another (issue 10): the
foot-tip velocity at the first foot-ball contact decomposed into the trunk's motion and
each kicking-leg joint's qd_j * dtip/dq_j, per engine and case of paper_table1, with the
servos' torque against their torque-speed limits, the stance foot's slip and sink and the
trunk's pitch rate; then two controlled experiments that separate the robot's dynamics
from the floor contact:

- open loop: the q_ref sequence a trial's controller produced on one engine, played on
  every engine from the same reset (the IMU feedback taken out);
- in the air: the kick step's q_ref played with the trunk pinned 1 m above the floor
  (its pose and velocity reset after every physics step: no floor, no stance foot).

    python tools/foot_speed_decomposition.py [--trials 5] [--out reports/cross_engine]

Writes foot_speed.md, foot_speed.png and foot_speed.json in --out.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from kickbench.backends.base import Observation, ResetState  # noqa: E402
from kickbench.backends.registry import backend_info, get_backend  # noqa: E402
from kickbench.core import kick_metrics as km  # noqa: E402
from kickbench.core.gait import LEFT  # noqa: E402
from kickbench.core.kinematics import quat_to_mat  # noqa: E402
from kickbench.core.robot import LEG_JOINTS, leg_joint_indices  # noqa: E402
from kickbench.core.servo import actuator_torque, servo_params, torque_limits  # noqa: E402
from kickbench.kick_trial import PARKED_BALL, run_kick, setup_kick  # noqa: E402
from kickbench.results import git_commit  # noqa: E402
from kickbench.scenario import load  # noqa: E402
from kickbench.seeds import trial_seed  # noqa: E402
from kickbench.sim import initial_state  # noqa: E402
from kickbench.trials import controller_for, scene_for  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ENGINES = ("mujoco", "pybullet", "dart")
CASES = ("waveform", "max_impulse")
FD_STEP = 1e-6  # rad, central differences of the foot tip
PIN_HEIGHT = 1.0  # m of extra trunk height in the air experiment: the feet clear the floor
SAT_TOL = 1e-6  # N m: a servo torque this close to its envelope is saturated
# The prototype (not the shipped physics): MuJoCo's robot-floor contact made stiffer than the
# MuJoCo defaults (solref (0.02, 1), solimp (0.9, 0.95, 0.001)) that core/mjcf.py leaves on the
# floor and robot geoms; set on the compiled model's floor and robot geoms (the ball has its
# own <pair>s, unaffected). "stiff": the smallest time constant the 1 ms step allows (2 dt);
# "firm": 5 ms, impedance 0.95-0.99.
FLOORS = {"stiff floor": ((0.002, 1.0), (0.99, 0.999, 0.001)), "firm floor": ((0.005, 1.0), (0.95, 0.99, 0.001))}
MUJOCO_DEFAULT_FLOOR = ((0.02, 1.0), (0.9, 0.95, 0.001))


def floor_contact(setting: str):
    """A `prepare` for a MuJoCo backend: its robot-floor contact set to FLOORS[setting]."""
    solref, solimp = FLOORS[setting]

    def prepare(be) -> None:
        m = be.model
        for g in range(m.ngeom):
            if g == be._floor or m.geom_contype[g] == 2:  # the floor; the robot's colliding geoms (mjcf.ROBOT_BITS)
                m.geom_solref[g] = solref
                m.geom_solimp[g][:3] = solimp
    return prepare


stiff_floor = floor_contact("stiff floor")


def _copy(obs: Observation) -> Observation:
    return Observation(*(np.array(v, copy=True) if isinstance(v, np.ndarray) else v for v in obs))


class Step:
    """What one physics step did: the reference held, the actuator torques applied (from
    the state before the step) with their envelope, and the observation after it."""

    __slots__ = ("q_ref", "tau_a", "lo", "hi", "thd", "obs", "feet")

    def __init__(self, q_ref, tau_a, lo, hi, thd, obs, feet=None):
        self.q_ref, self.tau_a, self.lo, self.hi, self.thd, self.obs = q_ref, tau_a, lo, hi, thd, obs
        self.feet = feet  # per foot (left, right): (contact points, total normal force N, largest point's share)


def foot_loads(b):
    """Each foot's floor contact after the last step, from the engine's own contact list:
    (number of contact points, total normal force, the largest point's share of it)."""
    pts = [[], []]
    if b.name == "mujoco":
        import mujoco
        d, fr = b.data, np.zeros(6)
        for i in range(d.ncon):
            con = d.contact[i]
            for k in (0, 1):
                if {con.geom1, con.geom2} == {b._feet[k], b._floor}:
                    mujoco.mj_contactForce(b.model, d, i, fr)
                    pts[k].append(fr[0])
    elif b.name == "pybullet":
        for k in (0, 1):
            for pt in b._p.getContactPoints(b.robot_id, b.floor_id, b._feet[k], -1, physicsClientId=b._client):
                pts[k].append(pt[9])
    elif b.name == "dart":
        for c in b.world.getLastCollisionResult().getContacts():
            names = {c.collisionObject1.getShapeFrame().asShapeNode().getBodyNodePtr().getName(),
                     c.collisionObject2.getShapeFrame().asShapeNode().getBodyNodePtr().getName()}
            for k, foot in enumerate(("l_foot", "r_foot")):
                if names == {foot, "floor"}:
                    pts[k].append(abs(float(np.asarray(c.force)[2])))
    out = []
    for p in pts:
        n = np.asarray(p, float)
        total = float(n.sum()) if len(n) else 0.0
        out.append((int((n > 1e-6).sum()), total, float(n.max() / total) if total > 1e-6 else float("nan")))
    return out


def recording_backend(engine: str, window=(0.0, math.inf), pin=None):
    """An instance of `engine`'s backend that steps one physics step at a time (the same
    physics) and records a Step for every step that ends inside `window` (s), plus every
    reference it was asked to hold (per control tick: `ticks`). `pin`: None, or "air" to
    hold the trunk still after every step (its pose as reset, zero velocity)."""
    cls = type(get_backend(engine))

    class Recording(cls):
        def reset(self, state):
            super().reset(state)
            self.steps, self.ticks, self.placed = [], [], []
            self._pinned = None
            if pin == "air":
                self._pinned = _pin_state(self)

        def place_ball(self, pos, vel=None):
            super().place_ball(pos, vel)
            self.placed.append((self.observe().t, np.array(pos, float)))

        def run_servo(self, q_ref, servo, n_steps, qd_ref=None, tau_ff=None):
            q_ref = np.array(q_ref, float)
            self.ticks.append((self._time(), q_ref, n_steps))
            A, ref_map, ref_offset = servo.map_tuple()
            for _ in range(n_steps):
                q, qd = self.joint_state()
                t_before = self._time()
                rec = window[0] <= t_before + self.timestep <= window[1]
                if rec:
                    tau_a = actuator_torque(np, q_ref, q, qd, *servo.as_tuple(), A, ref_map, ref_offset, qd_ref, tau_ff)
                    thd = A @ qd
                    lo, hi = torque_limits(np, thd, servo.stall, servo.no_load)
                super().run_servo(q_ref, servo, 1, qd_ref, tau_ff)
                if self._pinned is not None:
                    _restore_pin(self, self._pinned)
                if rec:
                    self.steps.append(Step(q_ref, tau_a, lo, hi, thd, _copy(self.observe()), foot_loads(self)))

        def _time(self):
            if self.name == "mujoco":
                return float(self.data.time)
            if self.name == "pybullet":
                return self._n * self.scene.timestep
            return float(self.world.getTime())

    return Recording()


# -- the trunk pinned in the air (engine-specific: each engine's own base state) ----------
def _pin_state(b):
    if b.name == "mujoco":
        rq = b._root_q
        return b.data.qpos[rq:rq + 7].copy()
    if b.name == "pybullet":
        return b._p.getBasePositionAndOrientation(b.robot_id, physicsClientId=b._client)
    if b.name == "dart":
        return b.skel.getPositions()[:6].copy()
    raise ValueError(b.name)


def _restore_pin(b, pinned):
    if b.name == "mujoco":
        rq, rd = b._root_q, b._root_d
        b.data.qpos[rq:rq + 7] = pinned
        b.data.qvel[rd:rd + 6] = 0.0
        b._mj.mj_forward(b.model, b.data)
    elif b.name == "pybullet":
        p, c = b._p, b._client
        p.resetBasePositionAndOrientation(b.robot_id, pinned[0], pinned[1], physicsClientId=c)
        p.resetBaseVelocity(b.robot_id, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=c)
    else:
        pos, vel = b.skel.getPositions(), b.skel.getVelocities()
        pos[:6], vel[:6] = pinned, 0.0
        b.skel.setPositions(pos)
        b.skel.setVelocities(vel)


# -- the decomposition --------------------------------------------------------------------
def tip_jacobian(base_pos, base_quat, leg_q, side) -> np.ndarray:
    """(3, 6) d tip / d q_j of the kicking leg, base pose held, by central differences."""
    J = np.empty((3, 6))
    for j in range(6):
        dq = np.zeros(6)
        dq[j] = FD_STEP
        plus = km.leg_geoms(np, base_pos, base_quat, leg_q + dq, side)[3]
        minus = km.leg_geoms(np, base_pos, base_quat, leg_q - dq, side)[3]
        J[:, j] = (plus - minus) / (2 * FD_STEP)
    return J


def decompose(obs: Observation, side: int) -> dict:
    """Foot-tip velocity (world) as trunk linear + trunk angular x lever + sum_j qd_j J_j."""
    legs = leg_joint_indices("left" if side == LEFT else "right")
    leg_q, leg_qd = obs.joint_q[legs], obs.joint_qd[legs]
    tip = km.leg_geoms(np, obs.base_pos, obs.base_quat, leg_q, side)[3]
    omega = quat_to_mat(np, obs.base_quat) @ obs.gyro  # world
    J = tip_jacobian(obs.base_pos, obs.base_quat, leg_q, side)
    parts = {"trunk linear": np.asarray(obs.base_linvel, float), "trunk angular x lever": np.cross(omega, tip - obs.base_pos)}
    for j, name in enumerate(LEG_JOINTS):
        parts[name] = J[:, j] * leg_qd[j]
    total = sum(parts.values())
    return dict(tip=tip, parts=parts, total=total, leg_qd=leg_qd, omega=omega)


def stance_foot(obs: Observation, prev: Observation, side: int) -> dict:
    """The stance foot's box: horizontal speed of its centre, its lowest corner's height."""
    other = 1 - side
    legs = leg_joint_indices("left" if other == LEFT else "right")
    c, r, _, _ = km.leg_geoms(np, obs.base_pos, obs.base_quat, obs.joint_q[legs], other)
    c0, r0, _, _ = km.leg_geoms(np, prev.base_pos, prev.base_quat, prev.joint_q[legs], other)
    dr = r @ r0.T
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * km.FOOT_HALF
    low = float((c + corners @ r.T)[:, 2].min())
    v = (c - c0) / (obs.t - prev.t)
    return dict(slip=float(np.hypot(v[0], v[1])), vz=float(v[2]), low_z=low,
                yaw_rate=float((dr[1, 0] - dr[0, 1]) / 2 / (obs.t - prev.t)),
                tilt_deg=float(np.degrees(np.arccos(min(1.0, r[2, 2])))))


def first_contact_index(steps: list[Step], t_contact: float) -> int:
    ts = np.array([s.obs.t for s in steps])
    i = int(np.argmin(np.abs(ts - t_contact)))
    if abs(ts[i] - t_contact) > 1e-6:
        raise RuntimeError(f"no recorded step at the first contact t = {t_contact} (nearest {ts[i]})")
    return i


def contact_analysis(steps: list[Step], i: int, side: int, servo, t_step0: float) -> dict:
    obs, prev = steps[i].obs, steps[i - 1].obs
    d = decompose(obs, side)
    v = d["total"]
    speed = float(np.linalg.norm(v))
    vhat = v / speed
    tip_prev = km.leg_geoms(np, prev.base_pos, prev.base_quat, prev.joint_q[leg_joint_indices(
        "left" if side == LEFT else "right")], side)[3]
    fd = (d["tip"] - tip_prev) / (obs.t - prev.t)
    names = list(servo.names)
    p = "l" if side == LEFT else "r"
    leg_acts = [n for n in names if n.startswith(p + "_") and n[2:] in
                ("hip_yaw", "hip_roll", "thigh_pitch", "shank_pitch", "foot_pitch", "ankle_roll")]
    st = steps[i]
    acts = {}
    # saturation over the swing: from the kick step's start to the contact
    sw = [s for s in steps[:i + 1] if s.obs.t >= t_step0]
    for n in leg_acts:
        a = names.index(n)
        lo, hi, tau = st.lo[a], st.hi[a], st.tau_a[a]
        sat = [(abs(s.tau_a[a] - s.hi[a]) < SAT_TOL or abs(s.tau_a[a] - s.lo[a]) < SAT_TOL) for s in sw
               if np.isfinite(s.hi[a])]
        acts[n] = dict(thd=float(st.thd[a]), tau=float(tau), lo=float(lo), hi=float(hi),
                       saturated=bool(np.isfinite(hi) and (abs(tau - hi) < SAT_TOL or abs(tau - lo) < SAT_TOL)),
                       sat_fraction=float(np.mean(sat)) if sat else float("nan"), no_load=float(servo.no_load[a]))
    sf = stance_foot(obs, prev, side)
    # over the kick step up to contact: the stance foot's largest yaw rate, tilt and sink
    idx = [k for k in range(1, i + 1) if steps[k].obs.t >= t_step0]
    sfs = [stance_foot(steps[k].obs, steps[k - 1].obs, side) for k in idx]
    sf["max_yaw_rate"] = max(abs(x["yaw_rate"]) for x in sfs)
    sf["max_tilt_deg"] = max(x["tilt_deg"] for x in sfs)
    sf["min_low_z"] = min(x["low_z"] for x in sfs)
    other = 1 - side  # the stance foot's floor load: points, and how much of it one point carries
    loads = [steps[k].feet[other] for k in idx if steps[k].feet is not None]
    if loads:
        sf["points_at_contact"] = steps[i].feet[other][0]
        sf["share_at_contact"] = steps[i].feet[other][2]
        sf["max_share"] = float(np.nanmax([x[2] for x in loads]))
        sf["one_corner_fraction"] = float(np.mean([x[2] > 0.9 for x in loads]))
    hy = names.index(("r" if side == LEFT else "l") + "_hip_yaw")  # the stance leg's hip yaw
    sf["hip_yaw_sat"] = float(np.mean([abs(abs(steps[k].tau_a[hy]) - servo.stall[hy]) < SAT_TOL or
                                       abs(steps[k].tau_a[hy] - steps[k].hi[hy]) < SAT_TOL or
                                       abs(steps[k].tau_a[hy] - steps[k].lo[hy]) < SAT_TOL for k in idx]))
    omega = d["omega"]
    lever = d["tip"] - obs.base_pos
    split = {ax: float(np.cross(omega * np.eye(3)[k], lever) @ vhat) for k, ax in enumerate("xyz")}
    gy = obs.gyro
    return dict(
        t=obs.t, speed=speed, fd_speed=float(np.linalg.norm(fd)), fd_vec=fd.tolist(), vec=v.tolist(),
        along={k: float(c @ vhat) for k, c in d["parts"].items()}, parts={k: c.tolist() for k, c in d["parts"].items()},
        leg_qd=dict(zip(LEG_JOINTS, d["leg_qd"].tolist())), actuators=acts, stance=sf,
        trunk_pitch_rate=float(gy[1]), trunk_omega_world=omega.tolist(), trunk_angular_split=split, trunk_vel=np.asarray(obs.base_linvel).tolist(),
        tip_z=float(d["tip"][2]), trunk_z=float(obs.base_pos[2]))


def _series(ts, v) -> dict:
    """A speed series for the JSON and the plot: 0.1 ms and 0.1 mm/s."""
    return dict(t=np.round(ts, 4).tolist(), v=np.round(v, 4).tolist())


def tip_speed_series(steps: list[Step], side: int, t0: float):
    legs = leg_joint_indices("left" if side == LEFT else "right")
    ts = np.array([s.obs.t for s in steps])
    tips = np.array([km.leg_geoms(np, s.obs.base_pos, s.obs.base_quat, s.obs.joint_q[legs], side)[3] for s in steps])
    v = np.linalg.norm(np.diff(tips, axis=0), axis=1) / np.diff(ts)
    return (ts[1:] - t0), v


# -- the trials ----------------------------------------------------------------------------
def run_trial(engine: str, sc, kick, trial: int, prepare=None, label: str | None = None, keep_steps: bool = False) -> dict:
    """One trial on a recording backend; with `keep_steps` its recorded physics steps too
    (`_steps`: tools/swing_budget.py)."""
    case_index = len(sc.walks) + [k.name for k in sc.kicks].index(kick.name)
    seed = trial_seed(sc, case_index, 0, trial)
    ctrl = controller_for(sc)
    su = setup_kick(sc, kick, ctrl, 0, seed)
    t_step0 = float(su.plan.t0[su.kick_step])
    t_end = t_step0 + su.step_duration + 0.1
    be = recording_backend(engine, window=(t_step0 - 0.02, t_end))
    be.build(scene_for(sc))
    if prepare is not None:
        prepare(be)
    t_wall = time.perf_counter()
    row, tr, su = run_kick(be, sc, kick, 0, trial, seed, controller=ctrl, trace=True)
    wall = time.perf_counter() - t_wall
    servo = servo_params(ctrl.robot)
    out = dict(engine=label or engine, case=kick.name, trial=trial, seed=seed, distance=row.ball_distance_m,
               foot_speed_row=row.foot_speed_at_contact_mps, t_contact=row.first_contact_time_s,
               elevation=row.launch_elevation_deg, ball_speed=row.ball_speed_after_contact_mps,
               rolling=row.rolling_speed_mps, fell=row.fell, wall_s=wall, t_step0=t_step0,
               t_single=float(su.t_kick_start))
    if not row.contact or not math.isfinite(row.first_contact_time_s):
        out["error"] = "no contact"
        return out
    i = first_contact_index(be.steps, row.first_contact_time_s)
    out["contact"] = contact_analysis(be.steps, i, su.side, servo, t_step0)
    ts, v = tip_speed_series(be.steps, su.side, t_step0)
    out["series"] = _series(ts, v)
    # the references the controller sent (one per control tick), for the open-loop replay
    out["_ticks"] = be.ticks
    out["_placed"] = be.placed
    out["_setup"] = (su, seed, row.first_contact_time_s)
    out["_start"] = next((s.obs for s in be.steps if s.obs.t >= t_step0 - 1e-9), None)
    if keep_steps:
        out["_steps"] = be.steps
    return out


def _contact_from_steps(steps: list[Step], side: int, radius: float, ball_pos, t_from: float):
    """First foot-ball contact of a recorded run (the kick metrics' rule, every step sampled)."""
    m = km.init(np, side, radius, math.inf, np.asarray(ball_pos, float))
    legs = leg_joint_indices("left" if side == LEFT else "right")
    for i, s in enumerate(steps):
        o = s.obs
        if o.t < t_from:
            continue
        m = km.update(np, m, km.Sample(o.t, o.base_pos, o.base_quat, o.joint_q[legs], o.ball_pos, o.ball_vel,
                                       o.ball_angvel))
        if m.contacts > 0:
            return i, float(m.foot_speed_at_contact)
    return None, float("nan")


def open_loop(engine: str, source: dict, sc, prepare=None, label: str | None = None) -> dict:
    """`source`'s per-tick references played on `engine` from the same reset, the ball put
    where and when the source trial put it."""
    su, seed, t_c = source["_setup"]
    ctrl = controller_for(sc)
    t_step0 = float(su.plan.t0[su.kick_step])
    be = recording_backend(engine, window=(t_step0 - 0.02, t_c + 0.05))
    be.build(scene_for(sc))
    if prepare is not None:
        prepare(be)
    be.reset(initial_state(ctrl, su.plan, PARKED_BALL))
    servo = servo_params(ctrl.robot)
    (t_place, ball_pos), = source["_placed"]
    placed = False
    for t_src, q_ref, n in source["_ticks"]:  # the source's run_servo calls, in order
        t = be._time()
        if not placed and t >= t_place - 1e-9:
            be.place_ball(ball_pos)
            placed = True
        if t > t_c + 0.05:
            break
        be.run_servo(q_ref, servo, n)
    i, fs = _contact_from_steps(be.steps, su.side, sc.ball.radius, ball_pos, t_place)
    res = dict(engine=label or engine, source=source["engine"], case=source["case"], trial=source["trial"], foot_speed=fs)
    if i is None:
        res["error"] = "no contact"
        return res
    res["contact"] = contact_analysis(be.steps, i, su.side, servo, t_step0)
    ts, v = tip_speed_series(be.steps, su.side, t_step0)
    res["series"] = _series(ts, v)
    return res


def in_air(engine: str, source: dict, sc) -> dict:
    """The kick step's references of `source` played with the trunk pinned in the air,
    from the source's joint state at the kick step's start: the robot's own dynamics and
    servo, no floor. Returns the tip speed series relative to the trunk and its value at
    the source's contact time."""
    su, seed, t_c = source["_setup"]
    start = source["_start"]
    ctrl = controller_for(sc)
    t_step0 = float(su.plan.t0[su.kick_step])
    be = recording_backend(engine, window=(0.0, math.inf), pin="air")
    be.build(scene_for(sc))
    base = np.array(start.base_pos) + np.array([0.0, 0.0, PIN_HEIGHT])
    be.reset(ResetState(base_pos=base, base_quat=np.array(start.base_quat), joint_q=np.array(start.joint_q),
                        joint_qd=np.array(start.joint_qd), ball_pos=np.array(PARKED_BALL)))
    servo = servo_params(ctrl.robot)
    for t, q_ref, n in source["_ticks"]:
        if t_step0 - 1e-9 <= t < t_c + 0.03:
            be.run_servo(q_ref, servo, n)
    ts, v = tip_speed_series(be.steps, su.side, 0.0)
    k = int(np.argmin(np.abs(ts - (t_c - t_step0))))
    legs = leg_joint_indices("left" if su.side == LEFT else "right")
    qd = be.steps[k + 1].obs.joint_qd[legs]
    acts = servo.names
    p = "l" if su.side == LEFT else "r"
    thd = {n: float(be.steps[k + 1].thd[acts.index(f"{p}_{n}")]) for n in ("thigh_pitch", "shank_pitch")}
    return dict(engine=engine, source=source["engine"], case=source["case"], trial=source["trial"],
                speed_at_contact_time=float(v[k]), peak=float(v[:k + 1].max()),
                leg_qd=dict(zip(LEG_JOINTS, qd.tolist())), thd=thd, series=_series(ts, v))


# -- the report -----------------------------------------------------------------------------
def _vel_elevation(v) -> float:
    return math.degrees(math.atan2(v[2], math.hypot(v[0], v[1])))


def _mean(xs):
    xs = [x for x in xs if x is not None and math.isfinite(x)]
    return float(np.mean(xs)) if xs else float("nan")


def plot(results, openl, air, path: Path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    colours = {"mujoco": "tab:blue", "pybullet": "tab:orange", "dart": "tab:green"}
    fig, axes = plt.subplots(2, 2, figsize=(13, 8.5))
    for col, case in enumerate(CASES):
        ax = axes[0, col]
        for e in ENGINES:
            rs = [r for r in results if r["engine"] == e and r["case"] == case and "series" in r]
            for k, r in enumerate(rs):
                ax.plot(r["series"]["t"], r["series"]["v"], color=colours[e], lw=1.0, alpha=0.8,
                        label=e if k == 0 else None)
                ax.plot(r["t_contact"] - r["t_step0"], r["contact"]["fd_speed"], "o", color=colours[e], ms=4)
            if rs:
                ax.axvline(rs[0]["t_single"] - rs[0]["t_step0"], color="0.6", ls=":", lw=0.8)
        ax.set_title(f"{case}: kicking-foot tip speed, in-walk trials (dots: first contact)")
        ax.set_xlabel("time from the kick step's start (s; dotted: single support starts)")
        ax.set_ylabel("foot-tip speed (m/s, world)")
        ax.grid(alpha=0.3)
        ax.legend()
        ax = axes[1, col]
        for e in ENGINES:
            for r in (x for x in openl if x["engine"] == e and x["case"] == case and x["source"] == "mujoco"
                      and "series" in x):
                ax.plot(r["series"]["t"], r["series"]["v"], color=colours[e], lw=1.2, label=f"{e}, on the floor")
            if e == "mujoco":
                for r in (x for x in openl if x["engine"] == "mujoco, stiff floor" and x["case"] == case
                          and x["source"] == "mujoco" and "series" in x):
                    ax.plot(r["series"]["t"], r["series"]["v"], color="tab:purple", lw=1.2,
                            label="mujoco with a stiff floor (prototype), on the floor")
            for r in (x for x in air if x["engine"] == e and x["case"] == case and x["source"] == "mujoco"):
                ax.plot(r["series"]["t"], r["series"]["v"], color=colours[e], lw={"mujoco": 3.5, "pybullet": 2.2}.get(e, 1.0),
                        ls="--", label=f"{e}, trunk pinned in the air (relative to the trunk)")
        ax.set_title(f"{case}: MuJoCo trial 0's q_ref played open loop on each engine")
        ax.set_xlabel("time from the kick step's start (s)")
        ax.set_ylabel("foot-tip speed (m/s)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_report(results, openl, air, out: Path, args, wall: float, findings: str, proto=(), commit=None):
    lines = ["# Why the kicking foot's speed differs between engines (issue 10)", "",
             f"- generated by `tools/foot_speed_decomposition.py --trials {args.trials} --proto-trials {args.proto_trials}` at commit `{commit or git_commit()}`",
             "- engines: " + ", ".join(f"{e} {backend_info(e).version}" for e in ENGINES),
             f"- scenario: `scenarios/paper_table1.toml`, cases {', '.join(CASES)}, trials 0-{args.trials - 1} "
             f"(the seeds of `kickbench run`: the same trials as reports/cross_engine/trials.csv), wall {wall:.0f} s", "",
             "Foot tip = `core.kick_metrics.leg_geoms(...)[3]`. At the first foot-ball contact (the row's "
             "`first_contact_time_s`, a physics step) its world velocity is decomposed exactly into the trunk's "
             "linear velocity, the trunk's angular velocity x (tip - trunk origin), and qd_j * d tip / d q_j for each "
             "kicking-leg joint (central differences of leg_geoms, base pose held). The tables give each part's "
             "component along the tip velocity, so the parts add up to the tip speed. `fd` is the row's own measure "
             "(the tip's displacement over the step into contact / dt).", "",
             "## Foot-tip speed at first contact, decomposed (m/s, component along the tip velocity; mean over trials)", ""]
    parts = ["trunk linear", "trunk angular x lever", *LEG_JOINTS]
    lines.append("| case | engine | N | distance (m) | launch elevation (deg) | tip z (mm) | tip velocity elevation (deg) | "
                 "fd speed (row) | sum of parts | " + " | ".join(parts) + " |")
    lines.append("|---" * (8 + len(parts)) + "|")
    for case in CASES:
        for e in ENGINES:
            rs = [r for r in results if r["engine"] == e and r["case"] == case and "contact" in r]
            if not rs:
                continue
            c = [r["contact"] for r in rs]
            lines.append(f"| {case} | {e} | {len(rs)} | {_mean([r['distance'] for r in rs]):.3f} | "
                         f"{_mean([r['elevation'] for r in rs]):.1f} | {_mean([x['tip_z'] for x in c]) * 1e3:.1f} | "
                         f"{_mean([_vel_elevation(x['vec']) for x in c]):+.1f} | {_mean([r['foot_speed_row'] for r in rs]):.3f} | "
                         f"{_mean([x['speed'] for x in c]):.3f} | "
                         + " | ".join(f"{_mean([x['along'][p] for x in c]):+.3f}" for p in parts) + " |")
    lines += ["", "The same, differences to MuJoCo (engine minus MuJoCo, m/s):", "",
              "| case | engine | fd speed | " + " | ".join(parts) + " |", "|---" * (3 + len(parts)) + "|"]
    for case in CASES:
        ref = [r["contact"] for r in results if r["engine"] == "mujoco" and r["case"] == case and "contact" in r]
        for e in ENGINES[1:]:
            c = [r["contact"] for r in results if r["engine"] == e and r["case"] == case and "contact" in r]
            if not c or not ref:
                continue
            lines.append(f"| {case} | {e} | {_mean([x['fd_speed'] for x in c]) - _mean([x['fd_speed'] for x in ref]):+.3f} | "
                         + " | ".join(f"{_mean([x['along'][p] for x in c]) - _mean([x['along'][p] for x in ref]):+.3f}"
                                      for p in parts) + " |")
    lines += ["", "The trunk's angular part split by the axis of the trunk's world angular velocity (m/s along the tip "
              "velocity; z = yaw):", "", "| case | engine | about x (roll) | about y (pitch) | about z (yaw) |", "|---" * 5 + "|"]
    for case in CASES:
        for e in ENGINES:
            c = [r["contact"] for r in results if r["engine"] == e and r["case"] == case and "contact" in r]
            if c:
                lines.append(f"| {case} | {e} | " + " | ".join(f"{_mean([x['trunk_angular_split'][a] for x in c]):+.3f}"
                                                             for a in "xyz") + " |")
    lines += ["", "Largest per-trial mismatch between the decomposition's speed and the row's: "
              + ", ".join(f"{e} {max(abs(r['contact']['speed'] / r['foot_speed_row'] - 1) for r in results if r['engine'] == e and 'contact' in r) * 100:.2f} %"
                          for e in ENGINES if any(r['engine'] == e and 'contact' in r for r in results))
              + " (the row differences positions over the step into contact; the decomposition is the velocity at its end).", ""]
    # joints and servos
    lines += ["## Kicking leg at first contact: joint speeds, servo torque against its envelope", "",
              "qd in rad/s (mean). Actuators (adult135_pk: thigh = hip pitch, shank = hip pitch + knee, foot = the "
              "linkage): actuator speed (rad/s; no-load 3.87), torque with the torque-speed envelope [lower, upper] (N m), and the fraction of the kick step "
              "up to contact spent on the envelope (saturated).", "",
              "| case | engine | " + " | ".join(f"qd {j}" for j in LEG_JOINTS) + " | thigh speed | thigh tau [envelope] | thigh sat. | "
              "shank speed | shank tau [envelope] | shank sat. |", "|---" * (2 + len(LEG_JOINTS) + 6) + "|"]
    for case in CASES:
        for e in ENGINES:
            rs = [r["contact"] for r in results if r["engine"] == e and r["case"] == case and "contact" in r]
            if not rs:
                continue
            cells = [f"{_mean([x['leg_qd'][j] for x in rs]):+.2f}" for j in LEG_JOINTS]
            for a in ("r_thigh_pitch", "r_shank_pitch"):
                xs = [x["actuators"][a] for x in rs]
                cells += [f"{_mean([x['thd'] for x in xs]):+.2f}",
                          f"{_mean([x['tau'] for x in xs]):+.1f} [{_mean([x['lo'] for x in xs]):+.1f}, "
                          f"{_mean([x['hi'] for x in xs]):+.1f}]",
                          f"{_mean([x['sat_fraction'] for x in xs]) * 100:.0f} %"]
            lines.append(f"| {case} | {e} | " + " | ".join(cells) + " |")
    lines += ["", "Every kicking-leg actuator at contact (mean torque [envelope lower, upper], N m; trials saturated at contact; foot_pitch is the rigid linkage):", "",
              "| case | engine | " + " | ".join(a for a in ("hip_yaw", "hip_roll", "thigh_pitch", "shank_pitch",
                                                               "foot_pitch", "ankle_roll")) + " |", "|---" * 8 + "|"]
    for case in CASES:
        for e in ENGINES:
            rs = [r["contact"] for r in results if r["engine"] == e and r["case"] == case and "contact" in r]
            if not rs:
                continue
            cells = []
            for a in ("hip_yaw", "hip_roll", "thigh_pitch", "shank_pitch", "foot_pitch", "ankle_roll"):
                xs = [x["actuators"]["r_" + a] for x in rs]
                cells.append(f"{_mean([x['tau'] for x in xs]):+.1f} [{_mean([x['lo'] for x in xs]):+.1f}, "
                             f"{_mean([x['hi'] for x in xs]):+.1f}] ({sum(x['saturated'] for x in xs)})")
            lines.append(f"| {case} | {e} | " + " | ".join(cells) + " |")
    lines += ["", "## Stance foot and trunk at first contact", "",
              "Stance foot at contact: its centre's horizontal speed (slip), vertical speed, its lowest corner's "
              "height (negative: sunk into the floor), its yaw rate; over the kick step up to contact: the largest "
              "|yaw rate|, tilt and sink of the stance foot, and the fraction of steps the stance leg's hip-yaw servo "
              "is on its envelope; its floor load (the engine's contact points and normal forces): the points and the "
              "largest point's share of the normal force at contact, and the fraction of the kick step up to contact "
              "in which one point carries more than 90 % (the foot stands on one corner). Trunk: height, pitch rate "
              "(trunk frame), world angular velocity and linear velocity.", "",
              "| case | engine | stance slip (mm/s) | stance vz (mm/s) | stance lowest corner z (mm) | stance yaw rate (rad/s) | "
              "max stance yaw rate | max stance tilt (deg) | deepest sink (mm) | stance hip-yaw saturated | "
              "stance points, largest share at contact | on one corner | trunk z (m) | "
              "trunk pitch rate (rad/s) | trunk omega x, y, z (rad/s, world) | trunk velocity x, y, z (m/s) | tip z (m) |",
              "|---" * 17 + "|"]
    for case in CASES:
        for e in ENGINES:
            rs = [r["contact"] for r in results if r["engine"] == e and r["case"] == case and "contact" in r]
            if not rs:
                continue
            tv = np.mean([x["trunk_vel"] for x in rs], axis=0)
            tw = np.mean([x["trunk_omega_world"] for x in rs], axis=0)
            sx = [x["stance"] for x in rs]
            lines.append(f"| {case} | {e} | {_mean([x['slip'] for x in sx]) * 1e3:.1f} | "
                         f"{_mean([x['vz'] for x in sx]) * 1e3:+.1f} | {_mean([x['low_z'] for x in sx]) * 1e3:+.2f} | "
                         f"{_mean([x['yaw_rate'] for x in sx]):+.3f} | {_mean([x['max_yaw_rate'] for x in sx]):.3f} | "
                         f"{_mean([x['max_tilt_deg'] for x in sx]):.2f} | {_mean([x['min_low_z'] for x in sx]) * 1e3:+.2f} | "
                         f"{_mean([x['hip_yaw_sat'] for x in sx]) * 100:.0f} % | "
                         f"{_mean([x.get('points_at_contact', float('nan')) for x in sx]):.1f}, "
                         f"{_mean([x.get('share_at_contact', float('nan')) for x in sx]):.2f} | "
                         f"{_mean([x.get('one_corner_fraction', float('nan')) for x in sx]) * 100:.0f} % | "
                         f"{_mean([x['trunk_z'] for x in rs]):.4f} | {_mean([x['trunk_pitch_rate'] for x in rs]):+.3f} | "
                         f"{tw[0]:+.3f}, {tw[1]:+.3f}, {tw[2]:+.3f} | "
                         f"{tv[0]:+.3f}, {tv[1]:+.3f}, {tv[2]:+.3f} | {_mean([x['tip_z'] for x in rs]):.4f} |")
    lines += ["", "## Time series", "", "![foot-tip speed over the kick step](foot_speed.png)", "",
              "Top: every trial's foot-tip speed over the kick step (world; first contact marked). Bottom: MuJoCo "
              "trial 0's references played open loop on each engine, on the floor (solid) and with the trunk pinned "
              "in the air (dashed; the three engines' dashed lines lie on top of each other). The 10 ms ripple is the "
              "servo reference stepping at every 100 Hz control tick.", ""]
    lines += ["## Controlled experiment 1: the same q_ref, open loop, on every engine", "",
              "Trial 0's per-tick references (the controller's output on the source engine) played on each engine "
              "from the same reset, the ball placed where and when the source trial placed it. Rows: source of "
              "q_ref; columns: the engine that integrates it. Foot-tip speed at first contact (m/s) and its "
              "decomposition on the integrating engine.", "",
              "| case | q_ref from | integrated on | foot at contact | trunk linear | trunk angular | hip_pitch | "
              "knee_pitch | ankle_pitch | others | stance lowest z (mm) | trunk z (m) |", "|---" * 12 + "|"]
    for case in CASES:
        for src in ENGINES:
            for e in (*ENGINES, "mujoco, stiff floor"):
                r = next((x for x in openl if x["case"] == case and x["source"] == src and x["engine"] == e), None)
                if r is None or "contact" not in r:
                    if r is not None:
                        lines.append(f"| {case} | {src} | {e} | {r.get('error')} |" + " |" * 8)
                    continue
                a = r["contact"]["along"]
                others = a["hip_yaw"] + a["hip_roll"] + a["ankle_roll"]
                lines.append(f"| {case} | {src} | {e} | {r['contact']['fd_speed']:.3f} | {a['trunk linear']:+.3f} | "
                             f"{a['trunk angular x lever']:+.3f} | {a['hip_pitch']:+.3f} | {a['knee_pitch']:+.3f} | "
                             f"{a['ankle_pitch']:+.3f} | {others:+.3f} | {r['contact']['stance']['low_z'] * 1e3:+.2f} | "
                             f"{r['contact']['trunk_z']:.4f} |")
    lines += ["", "## Controlled experiment 2: the leg swung in the air, trunk pinned", "",
              "The kick step's references of trial 0 (per source engine) from its joint state at the kick step's "
              "start, the trunk held 1 m higher (pose and velocity reset after every physics step: no floor, no "
              "stance foot, no trunk motion). Foot-tip speed at the source trial's contact time and its peak "
              "before it (m/s); hip pitch and knee speeds there (rad/s).", "",
              "| case | q_ref from | integrated on | tip speed at contact time | peak | qd hip_pitch | qd knee_pitch | "
              "thigh actuator speed | shank actuator speed |", "|---" * 9 + "|"]
    for case in CASES:
        for src in ENGINES:
            for e in ENGINES:
                r = next((x for x in air if x["case"] == case and x["source"] == src and x["engine"] == e), None)
                if r is None:
                    continue
                lines.append(f"| {case} | {src} | {e} | {r['speed_at_contact_time']:.4f} | {r['peak']:.4f} | "
                             f"{r['leg_qd']['hip_pitch']:+.3f} | {r['leg_qd']['knee_pitch']:+.3f} | "
                             f"{r['thd']['thigh_pitch']:+.3f} | {r['thd']['shank_pitch']:+.3f} |")
    if proto:
        n_proto = max(sum(1 for r in proto if r["engine"] == f"mujoco, {k}" and r["case"] == CASES[0]) for k in FLOORS)
        lines += ["", "## Prototype: MuJoCo's robot-floor contact made stiffer (not shipped)", "",
                  f"MuJoCo trials 0-{n_proto - 1} per case with the floor and robot geoms' contact set on the compiled "
                  "model (`floor_contact`): " + "; ".join(f"{k}: solref {v[0]}, solimp {v[1]}" for k, v in FLOORS.items())
                  + f"; shipped (`mujoco, default floor`): MuJoCo's defaults, solref {MUJOCO_DEFAULT_FLOOR[0]}, solimp "
                  f"{MUJOCO_DEFAULT_FLOOR[1]}, which core/mjcf.py leaves on the floor and robot geoms. Means over the "
                  "trials; the ratio is the mean max_impulse distance over the mean waveform distance. The last rows "
                  "are reports/cross_engine/trials.csv (100 trials per case and engine, shipped physics) for reference.", "",
                  "| engine | case | N | distance (m) | foot at contact (m/s) | launch elevation (deg) | tip z (mm) | "
                  "ball after contact (m/s) | "
                  "trunk linear | trunk angular | hip_pitch | knee_pitch | deepest stance sink (mm) | max stance yaw rate "
                  "(rad/s) | stance on one corner | falls | ratio max_impulse / waveform |", "|---" * 17 + "|"]
        for e in ["mujoco, default floor", *(f"mujoco, {k}" for k in FLOORS)]:
            dist = {}
            for case in CASES:
                rs = [r for r in proto if r["engine"] == e and r["case"] == case and "contact" in r]
                dist[case] = _mean([r["distance"] for r in rs])
            for case in CASES:
                rs = [r for r in proto if r["engine"] == e and r["case"] == case and "contact" in r]
                if not rs:
                    continue
                c = [r["contact"] for r in rs]
                ratio = dist["max_impulse"] / dist["waveform"] if case == "max_impulse" else float("nan")
                lines.append(f"| {e} | {case} | {len(rs)} | {dist[case]:.3f} | {_mean([r['foot_speed_row'] for r in rs]):.3f} | "
                             f"{_mean([r['elevation'] for r in rs]):.1f} | {_mean([x['tip_z'] for x in c]) * 1e3:.1f} | "
                             f"{_mean([r['ball_speed'] for r in rs]):.3f} | "
                             + " | ".join(f"{_mean([x['along'][p] for x in c]):+.3f}" for p in
                                          ("trunk linear", "trunk angular x lever", "hip_pitch", "knee_pitch"))
                             + f" | {_mean([x['stance']['min_low_z'] for x in c]) * 1e3:+.2f} | "
                             f"{_mean([x['stance']['max_yaw_rate'] for x in c]):.3f} | "
                             f"{_mean([x['stance'].get('one_corner_fraction', float('nan')) for x in c]) * 100:.0f} % | "
                             f"{sum(bool(r['fell']) for r in rs)} | "
                             + (f"{ratio:.3f}" if math.isfinite(ratio) else "") + " |")
        for e, rows in _csv_reference().items():
            for case in CASES:
                rs = rows.get(case, [])
                if not rs:
                    continue
                ratio = (_mean([r["d"] for r in rows["max_impulse"]]) / _mean([r["d"] for r in rows["waveform"]])
                         if case == "max_impulse" else float("nan"))
                lines.append(f"| {e} (trials.csv) | {case} | {len(rs)} | {_mean([r['d'] for r in rs]):.3f} | "
                             f"{_mean([r['v'] for r in rs]):.3f} | {_mean([r['el'] for r in rs]):.1f} | | "
                             f"{_mean([r['b'] for r in rs]):.3f} | | | | | | | | {sum(r['fell'] for r in rs)} | "
                             + (f"{ratio:.3f}" if math.isfinite(ratio) else "") + " |")
    lines += ["", "## Commands", "", "```", f"python tools/foot_speed_decomposition.py --trials {args.trials} "
              f"--proto-trials {args.proto_trials} --out reports/cross_engine --findings reports/cross_engine/foot_speed_findings.md",
              "python tools/foot_speed_decomposition.py --from-json --out reports/cross_engine --findings reports/cross_engine/foot_speed_findings.md  "
              "# the report again from foot_speed.json", "pytest tests/test_foot_speed_decomposition.py", "```", ""]
    if findings:
        lines += [findings.rstrip(), ""]
    (out / "foot_speed.md").write_text("\n".join(lines))


def _csv_reference() -> dict:
    """reports/cross_engine/trials.csv's kick rows (the 100-trial run), per engine and case."""
    import csv
    path = ROOT / "reports" / "cross_engine" / "trials.csv"
    out: dict = {}
    if not path.exists():
        return out
    with path.open() as fh:
        for r in csv.DictReader(fh):
            if r["case"] in CASES:
                out.setdefault(r["backend"], {}).setdefault(r["case"], []).append(dict(
                    d=float(r["ball_distance_m"]), v=float(r["foot_speed_at_contact_mps"]),
                    el=float(r["launch_elevation_deg"]), b=float(r["ball_speed_after_contact_mps"]),
                    fell=r["fell"] == "true"))
    return out


def _public(r):
    return {k: v for k, v in r.items() if not k.startswith("_")}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper_table1.toml"))
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--engines", default=",".join(ENGINES))
    ap.add_argument("--out", default=str(ROOT / "reports" / "cross_engine"))
    ap.add_argument("--findings", default=None, help="a markdown file appended to the report (the findings)")
    ap.add_argument("--proto-trials", type=int, default=20, help="MuJoCo trials per case and floor setting (prototype)")
    ap.add_argument("--no-experiments", action="store_true")
    ap.add_argument("--from-json", action="store_true",
                    help="rewrite foot_speed.md and .png from --out's foot_speed.json (e.g. with new --findings)")
    args = ap.parse_args(argv)
    if args.from_json:
        out = Path(args.out)
        d = json.loads((out / "foot_speed.json").read_text())
        args.trials, args.proto_trials = d["trials_per_case"], d.get("proto_trials", 0)
        findings = Path(args.findings).read_text() if args.findings else ""
        plot(d["trials"], d["open_loop"], d["in_air"], out / "foot_speed.png")
        write_report(d["trials"], d["open_loop"], d["in_air"], out, args, d["wall_s"], findings, d["floor_prototype"],
                     commit=d["commit"])
        print(f"rewrote {out / 'foot_speed.md'} from foot_speed.json")
        return 0
    engines = tuple(args.engines.split(","))
    sc = load(args.scenario)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results, openl, air = [], [], []
    for case in CASES:
        kick = next(k for k in sc.kicks if k.name == case)
        for e in engines:
            for trial in range(args.trials):
                r = run_trial(e, sc, kick, trial)
                results.append(r)
                c = r.get("contact", {})
                print(f"{case:12s} {e:9s} trial {trial}: distance {r['distance']:.3f} m, foot {r['foot_speed_row']:.3f} "
                      f"(sum {c.get('speed', float('nan')):.3f}), elev {r['elevation']:.1f} deg, {r['wall_s']:.1f} s",
                      flush=True)
    if not args.no_experiments:
        for case in CASES:
            for src in engines:
                source = next(r for r in results if r["engine"] == src and r["case"] == case and r["trial"] == 0)
                for e in engines:
                    o = open_loop(e, source, sc)
                    openl.append(o)
                    a = air_r = in_air(e, source, sc)
                    air.append(air_r)
                    print(f"{case:12s} q_ref {src:9s} on {e:9s}: open loop foot {o['foot_speed']:.3f}; "
                          f"in the air {a['speed_at_contact_time']:.4f} (peak {a['peak']:.4f})", flush=True)
                if "mujoco" in engines:
                    o = open_loop("mujoco", source, sc, prepare=stiff_floor, label="mujoco, stiff floor")
                    openl.append(o)
                    print(f"{case:12s} q_ref {src:9s} on mujoco, stiff floor: open loop foot {o['foot_speed']:.3f}",
                          flush=True)
    proto = []
    if not args.no_experiments and "mujoco" in engines:
        for case in CASES:
            kick = next(k for k in sc.kicks if k.name == case)
            for label, prepare in (("default floor", None), *((k, floor_contact(k)) for k in FLOORS)):
                for trial in range(args.proto_trials):
                    r = run_trial("mujoco", sc, kick, trial, prepare=prepare, label=f"mujoco, {label}")
                    r.pop("series", None)
                    proto.append(r)
                    print(f"{case:12s} mujoco, {label} trial {trial}: distance {r['distance']:.3f} m, "
                          f"foot {r['foot_speed_row']:.3f}, elev {r['elevation']:.1f} deg", flush=True)
    wall = time.perf_counter() - t0
    findings = Path(args.findings).read_text() if args.findings else ""
    plot(results, openl, air, out / "foot_speed.png")
    write_report(results, openl, air, out, args, wall, findings, proto)
    (out / "foot_speed.json").write_text(json.dumps(dict(
        trials_per_case=args.trials, proto_trials=args.proto_trials, wall_s=wall, trials=[_public(r) for r in results], open_loop=openl, in_air=air, floor_prototype=[_public(r) for r in proto], commit=git_commit(),
        engines={e: backend_info(e).version for e in engines}), default=float))
    print(f"wrote {out / 'foot_speed.md'} ({wall:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
