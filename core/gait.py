"""ZMP gait: footstep plans, ZMP reference, preview control, swing-foot trajectories.

The planner (`plan_steps`) runs once per trial in numpy and emits a `Plan` of
fixed-size arrays. Everything that runs every control tick (`zmp_reference`,
`foot_poses`, `preview_update`) is a pure function of the plan, the time and an
explicit state, written against an array namespace `xp` so the same code runs in
numpy and under jax.jit / jax.vmap.

Preview control: Kajita et al. 2003 cart-table model with the integral-action
form (Katayama 1985): state (x, x_dot, x_ddot), input jerk, output ZMP
p = x - z_c / g x_ddot; gains from the discrete algebraic Riccati equation.
"""
from __future__ import annotations

import bisect
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np

from .xputil import clip, fclip, fmax
from .kicks import N_PARAM

GRAVITY = 9.81
NO_SWING = -1
LEFT, RIGHT = 0, 1
KICK_PARAMS = N_PARAM  # length of the per-step kick parameter vector (core/kicks.py)


class Plan(NamedTuple):
    """Footsteps as fixed-size arrays; step k starts at t0[k]. Foot poses are the
    foot centre (x, y, yaw) on the ground; index 0 is the left foot."""

    t0: np.ndarray  # (N,)
    dur: np.ndarray  # (N,)
    ds: np.ndarray  # (N,) double-support time at the step's start
    swing: np.ndarray  # (N,) NO_SWING, LEFT or RIGHT
    foot_from: np.ndarray  # (N, 2, 3)
    foot_to: np.ndarray  # (N, 2, 3)
    zmp_from: np.ndarray  # (N, 2)
    zmp_to: np.ndarray  # (N, 2)
    lift: np.ndarray  # (N,) swing height
    kick_kind: np.ndarray  # (N,) 0: none, see core/kicks.py
    kick_param: np.ndarray  # (N, KICK_PARAMS)


@dataclass(frozen=True)
class GaitConfig:
    step_hz: float = 2.4  # steps per second (NimbRo's gait frequency)
    double_support: float = 0.2  # fraction of a nominal step
    foot_y: float = 0.10  # foot centres at y = +-foot_y (feet 0.17 m wide: 3 cm gap)
    lift: float = 0.045  # swing height, m
    stand_time: float = 1.6  # standing before the first step, s (>= the preview horizon, so the CoM starts at rest)
    settle_time: float = 2.0  # standing after the last step, s

    @property
    def step_time(self) -> float:
        return 1.0 / self.step_hz


def _pose_offset(c: np.ndarray, dx: float, dy: float) -> np.ndarray:
    cy, sy = np.cos(c[2]), np.sin(c[2])
    return np.array([c[0] + cy * dx - sy * dy, c[1] + sy * dx + cy * dy, c[2]])


def plan_steps(n_steps: int, velocity: Sequence[float] = (0.0, 0.0, 0.0),
               cfg: GaitConfig = GaitConfig(), first_swing: int = LEFT,
               durations: dict[int, float] | None = None, kicks: dict[int, tuple[int, np.ndarray]] | None = None,
               start: Sequence[float] = (0.0, 0.0, 0.0), pad_to: int | None = None,
               hold: Sequence[int] = (), lifts: dict[int, float] | None = None,
               velocities: dict[int, Sequence[float]] | None = None) -> Plan:
    """Plan `n_steps` walking steps at `velocity` = (vx, vy, yaw rate) in the
    robot frame, then a closing step and a stand.

    `durations` overrides single steps' durations (1-based walking step index);
    `kicks` maps a walking step index to (kick kind, kick parameter vector) and
    that step then swings the kick (core/kicks.py). Steps in `hold` do not advance:
    their swing foot lands beside the support foot (the kick step); `lifts` overrides
    single steps' swing height; `velocities` overrides single steps' (vx, vy, yaw rate)
    (a walk-turn before a kick: kickbench.kick_trial). Lateral and turning motion
    happen on steps whose swing foot leads the motion, so the feet never cross.
    """
    if n_steps < 0:
        raise ValueError(f"n_steps must be >= 0, got {n_steps}")
    durations = durations or {}
    kicks = kicks or {}
    lifts = lifts or {}
    velocities = velocities or {}
    t_nom = cfg.step_time
    ds_nom = cfg.double_support * t_nom
    centre = np.asarray(start, float)
    feet = np.stack([_pose_offset(centre, 0.0, cfg.foot_y), _pose_offset(centre, 0.0, -cfg.foot_y)])
    rows = []
    mid = feet[:, :2].mean(axis=0)
    rows.append(dict(dur=cfg.stand_time, ds=0.0, swing=NO_SWING, f0=feet.copy(), f1=feet.copy(),
                     z0=mid, z1=mid, lift=0.0, kind=0, kp=np.zeros(KICK_PARAMS)))
    zmp = mid
    side = first_swing
    for k in range(1, n_steps + 2 if n_steps > 0 else 1):  # no steps: stand, no closing step
        closing = k == n_steps + 1 or k in hold
        dur = float(durations.get(k, t_nom))
        if dur <= ds_nom:
            raise ValueError(f"step {k}: duration {dur:.3f} s must exceed the double support {ds_nom:.3f} s")
        # Advance of the body centre for this step; lateral/turn only when leading.
        vx, vy, wz = (float(v) for v in velocities.get(k, velocity))
        lead = 1.0 if side == LEFT else -1.0
        adv_x = 0.0 if closing else vx * t_nom
        adv_y = 0.0 if closing else (2.0 * vy * t_nom if vy * lead > 0 else 0.0)
        adv_yaw = 0.0 if closing else (2.0 * wz * t_nom if wz * lead > 0 else 0.0)
        centre = _pose_offset(centre, adv_x, adv_y)
        centre[2] += adv_yaw
        support = 1 - side
        f0 = feet.copy()
        feet[side] = _pose_offset(centre, 0.0, cfg.foot_y * (1.0 if side == LEFT else -1.0))
        z_to = feet[support, :2].copy()
        kind, kp = kicks.get(k, (0, np.zeros(KICK_PARAMS)))
        rows.append(dict(dur=dur, ds=ds_nom, swing=side, f0=f0, f1=feet.copy(), z0=zmp, z1=z_to,
                         lift=float(lifts.get(k, cfg.lift)), kind=int(kind), kp=np.asarray(kp, float)))
        zmp = z_to
        side = support
    mid = feet[:, :2].mean(axis=0)
    rows.append(dict(dur=cfg.settle_time, ds=ds_nom, swing=NO_SWING, f0=feet.copy(), f1=feet.copy(),
                     z0=zmp, z1=mid, lift=0.0, kind=0, kp=np.zeros(KICK_PARAMS)))
    n = len(rows) if pad_to is None else pad_to
    if n < len(rows):
        raise ValueError(f"plan has {len(rows)} steps, more than pad_to={pad_to}")
    while len(rows) < n:  # padding: an endless stand
        last = rows[-1]
        rows.append(dict(last, dur=1e6, ds=0.0, z0=last["z1"], f0=last["f1"]))
    t0 = np.concatenate([[0.0], np.cumsum([r["dur"] for r in rows])[:-1]])
    return Plan(
        t0=t0, dur=np.array([r["dur"] for r in rows]), ds=np.array([r["ds"] for r in rows]),
        swing=np.array([r["swing"] for r in rows], dtype=np.int32),
        foot_from=np.stack([r["f0"] for r in rows]), foot_to=np.stack([r["f1"] for r in rows]),
        zmp_from=np.stack([r["z0"] for r in rows]), zmp_to=np.stack([r["z1"] for r in rows]),
        lift=np.array([r["lift"] for r in rows]), kick_kind=np.array([r["kind"] for r in rows], dtype=np.int32),
        kick_param=np.stack([r["kp"] for r in rows]))


# --- Per-tick evaluation (xp) ---------------------------------------------------
# CPU fast paths (`xp is np`, a scalar time): the same floating-point operations on Python
# floats and ints, results built with one np.array call (see core/kinematics.py).
_STEP_LISTS = None  # (plan content, (t0, dur, ds) as lists of floats); replaced whole, so thread-safe


def _step_lists(plan: Plan):
    """plan.t0, dur, ds as Python lists, kept while the plan's content is the same (checked by
    its bytes, like _zmp_table)."""
    global _STEP_LISTS
    key = (plan.t0.tobytes(), plan.dur.tobytes(), plan.ds.tobytes())
    entry = _STEP_LISTS
    if entry is None or entry[0] != key:
        entry = _STEP_LISTS = (key, (np.asarray(plan.t0, float).tolist(), np.asarray(plan.dur, float).tolist(),
                                     np.asarray(plan.ds, float).tolist()))
    return entry[1]


def step_index(xp, plan: Plan, t):
    if xp is np:
        if isinstance(t, float):  # a Python int, as clip's value (bisect_right is searchsorted "right", NaN last)
            t0 = _step_lists(plan)[0]
            return min(max(bisect.bisect_right(t0, t) - 1, 0), len(t0) - 1)
        return clip(xp, plan.t0.searchsorted(t, side="right") - 1, 0, plan.t0.shape[0] - 1)
    return clip(xp, xp.searchsorted(plan.t0, t, side="right") - 1, 0, plan.t0.shape[0] - 1)


def zmp_reference(xp, plan: Plan, ts):
    """ZMP reference (len(ts), 2) at times ts: linear shift during double
    support, then the support foot's centre."""
    if xp is np:
        return _zmp_reference_np(plan, ts)
    k = step_index(xp, plan, ts)
    a = clip(xp, (ts - plan.t0[k]) / xp.maximum(plan.ds[k], 1e-6), 0.0, 1.0)
    return plan.zmp_from[k] + (plan.zmp_to[k] - plan.zmp_from[k]) * a[:, None]


_ZMP_TABLE = None  # (plan content it was built from, tables); replaced whole, so thread-safe


def _zmp_table(plan: Plan):
    """zmp_reference's per-step arrays of `plan`: t0 (for searchsorted), and t0, max(ds, 1e-6),
    zmp_from, zmp_to - zmp_from by row `searchsorted(t0, t, "right")`, i.e. of step
    clip(that - 1, 0, N - 1) (row 0 repeats step 0), so the step index needs no arithmetic.
    Kept while the plan's content is the same (checked by its bytes: a plan changed in place
    gets new ones)."""
    global _ZMP_TABLE
    key = (plan.t0.tobytes(), plan.ds.tobytes(), plan.zmp_from.tobytes(), plan.zmp_to.tobytes())
    entry = _ZMP_TABLE
    if entry is None or entry[0] != key:
        t0, ds, zf, zt = (np.asarray(a, float) for a in (plan.t0, plan.ds, plan.zmp_from, plan.zmp_to))
        rows = np.concatenate([[0], np.arange(t0.shape[0])])  # row j: step max(j - 1, 0)
        entry = _ZMP_TABLE = (key, (np.ascontiguousarray(t0), t0[rows], np.maximum(ds, 1e-6)[rows],
                                    np.ascontiguousarray(zf[rows]), np.ascontiguousarray((zt - zf)[rows])))
    return entry[1]


def _zmp_reference_np(plan: Plan, ts):
    """zmp_reference on numpy: the same elementwise operations on rows gathered with take."""
    t0, t0_k, ds_k, zf_k, dz_k = _zmp_table(plan)
    k = t0.searchsorted(ts, side="right")  # a row of the table (step clip(k - 1, 0, N - 1))
    a = np.subtract(ts, t0_k.take(k))
    np.divide(a, ds_k.take(k), out=a)
    np.maximum(a, 0.0, out=a)
    np.minimum(a, 1.0, out=a)
    out = dz_k.take(k, axis=0)
    np.multiply(out, a[:, None], out=out)
    return np.add(zf_k.take(k, axis=0), out, out=out)


def smoothstep5(s):
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


def swing_phase(xp, plan: Plan, t):
    """(step index k, time since step start, single-support phase in [0, 1])."""
    k = step_index(xp, plan, t)
    if xp is np and isinstance(t, float):
        t0s, durs, dss = _step_lists(plan)
        t0, dur, ds = t0s[k], durs[k], dss[k]
        tau = t - t0
        return k, tau, fclip((tau - ds) / fmax(dur - ds, 1e-6), 0.0, 1.0)
    tau = t - plan.t0[k]
    ss = xp.maximum(plan.dur[k] - plan.ds[k], 1e-6)
    return k, tau, clip(xp, (tau - plan.ds[k]) / ss, 0.0, 1.0)


def foot_poses(xp, plan: Plan, t, phase=None):
    """Planned foot centres (2, 4) = (x, y, z, yaw) at time t, for [left, right].
    The swing foot moves with a quintic smoothstep and lifts on a raised cosine.
    `phase` is swing_phase(xp, plan, t) when the caller already has it."""
    k, _, s = swing_phase(xp, plan, t) if phase is None else phase
    if xp is np and isinstance(s, float):
        return _foot_poses_np(plan, k, s)
    f0, f1 = plan.foot_from[k], plan.foot_to[k]
    h = smoothstep5(s)
    xy_yaw = f0 + (f1 - f0) * h
    z = plan.lift[k] * 0.5 * (1.0 - xp.cos(2.0 * np.pi * s))
    is_swing = xp.asarray([plan.swing[k] == LEFT, plan.swing[k] == RIGHT])
    moving = xp.concatenate([xy_yaw[:, :2], z * xp.ones((2, 1)), xy_yaw[:, 2:]], axis=1)
    still = xp.concatenate([f1[:, :2], xp.zeros((2, 1)), f1[:, 2:]], axis=1)
    return xp.where(is_swing[:, None], moving, still)


def _foot_poses_np(plan: Plan, k: int, s: float) -> np.ndarray:
    return np.array(_foot_rows_np(plan, k, s))


def _foot_rows_np(plan: Plan, k: int, s: float) -> list:
    """foot_poses' two rows as tuples of Python floats (the same operations)."""
    (a0, a1), (b0, b1) = plan.foot_from[k].tolist(), plan.foot_to[k].tolist()
    h = smoothstep5(s)
    z = plan.lift[k].item() * 0.5 * (1.0 - float(np.cos(2.0 * np.pi * s)))
    sw = plan.swing[k]
    rows = []
    for side, f0, f1 in ((LEFT, a0, b0), (RIGHT, a1, b1)):
        if sw == side:  # moving: f0 + (f1 - f0) h, lifted by z
            rows.append((f0[0] + (f1[0] - f0[0]) * h, f0[1] + (f1[1] - f0[1]) * h, z, f0[2] + (f1[2] - f0[2]) * h))
        else:
            rows.append((f1[0], f1[1], 0.0, f1[2]))
    return rows


# --- Preview control --------------------------------------------------------------
class PreviewGains(NamedTuple):
    A: np.ndarray  # (3, 3)
    B: np.ndarray  # (3,)
    C: np.ndarray  # (3,)
    Gi: float
    Gx: np.ndarray  # (3,)
    Gd: np.ndarray  # (H,) gains on the future ZMP reference


def preview_gains(dt: float, z_c: float, horizon: float = 1.6, q: float = 1.0, r: float = 1e-7) -> PreviewGains:
    """Gains for control period dt. R = 1e-7 (rather than the 1e-6 usual at 5 ms)
    keeps the model ZMP within 5 mm of the plan at our 10 ms period."""
    from scipy.linalg import solve_discrete_are

    A = np.array([[1.0, dt, dt * dt / 2], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    B = np.array([[dt**3 / 6], [dt * dt / 2], [dt]])
    C = np.array([[1.0, 0.0, -z_c / GRAVITY]])
    # Integral-action (incremental) form: state [e; dx].
    At = np.block([[np.eye(1), C @ A], [np.zeros((3, 1)), A]])
    Bt = np.vstack([C @ B, B])
    Qt = np.zeros((4, 4))
    Qt[0, 0] = q
    P = solve_discrete_are(At, Bt, Qt, np.array([[r]]))
    S = float((r + Bt.T @ P @ Bt)[0, 0])
    K = (Bt.T @ P @ At) / S
    Gi, Gx = float(K[0, 0]), K[0, 1:]
    Ac = At - Bt @ K
    It = np.array([[1.0], [0.0], [0.0], [0.0]])
    n = int(round(horizon / dt))
    Gd = np.zeros(n)
    X = -Ac.T @ P @ It
    Gd[0] = -Gi
    for j in range(1, n):
        Gd[j] = float((Bt.T @ X)[0, 0]) / S
        X = Ac.T @ X
    return PreviewGains(A, B[:, 0], C[0], Gi, Gx, Gd)


def preview_update(xp, gains: PreviewGains, x, esum, z_now, z_future):
    """One preview-control tick for one axis. x: (3,) cart state, esum: integral
    of ZMP error, z_now: reference now, z_future: (H,) reference at t + dt ... t + H dt.
    Returns (x_next, esum_next, zmp_model_now)."""
    if xp is np:  # a.dot(b): a @ b, the same BLAS call for these float64 vectors (core/kinematics.py)
        p = gains.C.dot(x)
        esum = esum + (p - z_now)
        u = -gains.Gi * esum - gains.Gx.dot(x) - gains.Gd.dot(z_future)
        return gains.A.dot(x) + gains.B * u, esum, p
    p = gains.C @ x
    esum = esum + (p - z_now)
    u = -gains.Gi * esum - gains.Gx @ x - gains.Gd @ z_future
    return gains.A @ x + gains.B * u, esum, p
