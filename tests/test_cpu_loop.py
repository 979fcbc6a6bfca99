"""The CPU closed loop's numpy fast paths (`xp is np`) against the generic xp code, bit for bit.

The generic code runs on numpy under another name (`GENERIC`), which takes no fast path;
every output is compared by its bytes (sign of zero and NaN included)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from kickbench import kick_trial
from kickbench.core import gait, kick_metrics as km, kinematics as kin
from kickbench.core.controller import Controller, Obs
from kickbench.core.gait import plan_steps
from kickbench.scenario import load
from kickbench.trials import controller_for

ROOT = Path(__file__).resolve().parents[1]


class _Generic:
    """numpy, but not `np`: the xp-generic branch of every function."""

    def __getattr__(self, name):
        return getattr(np, name)


GENERIC = _Generic()


def same(a, b) -> bool:
    """Equal values, dtypes and bits (bools and ints by value)."""
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, tuple) and not hasattr(a, "_fields") or isinstance(a, list):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if hasattr(a, "_fields"):
        return type(a) is type(b) and all(same(x, y) for x, y in zip(a, b))
    a, b = np.asarray(a), np.asarray(b)
    if a.dtype.kind in "biu" or b.dtype.kind in "biu":
        return a.shape == b.shape and np.array_equal(a, b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def _random_obs(rng, n, tilt=0.05):
    out = []
    for _ in range(n):
        q = np.array([1.0, *rng.normal(0.0, tilt, 3)])
        out.append(Obs(q / np.linalg.norm(q), rng.normal(0.0, 0.3, 3)))
    return out


def _kick_plans():
    sc = load(ROOT / "scenarios" / "paper_table1.toml")
    ctrl = controller_for(sc)
    return ctrl, [kick_trial.setup_kick(sc, k, ctrl, 0, 1000 + i).plan for i, k in enumerate(sc.kicks)]


def test_controller_step_fast_path_is_the_generic_code():
    ctrl, plans = _kick_plans()
    plans.append(plan_steps(6, (0.2, 0.05, 0.3), ctrl.config.gait))
    rng = np.random.default_rng(1)
    for plan in plans:
        n = int((plan.t0[-1] + 0.5) / ctrl.config.dt)
        st = ctrl.init_state(np, plan)
        for o in _random_obs(rng, n):
            fast = ctrl.step(np, plan, st, o)
            slow = ctrl.step(GENERIC, plan, st, o)
            assert same(fast, slow), float(st.t)
            st = fast[0]


def test_controller_step_fast_path_serial_robot_and_lean():
    from dataclasses import replace
    ctrl = Controller()
    ctrl = Controller(replace(ctrl.config, lean=0.05))
    plan = plan_steps(4, (0.1, 0.0, 0.0), ctrl.config.gait)
    st = ctrl.init_state(np, plan)
    for o in _random_obs(np.random.default_rng(2), 300, tilt=0.2):
        fast = ctrl.step(np, plan, st, o)
        assert same(fast, ctrl.step(GENERIC, plan, st, o))
        st = fast[0]


def test_zmp_reference_fast_path():
    _, plans = _kick_plans()
    rng = np.random.default_rng(3)
    for plan in plans:
        for ts in (rng.uniform(-1.0, plan.t0[-1] + 3.0, 200), np.sort(rng.uniform(0.0, 20.0, 161)),
                   np.array([0.0, -0.0, plan.t0[3], plan.t0[3] + plan.ds[3]])):
            assert same(gait.zmp_reference(np, plan, ts), gait.zmp_reference(GENERIC, plan, ts))
    # a plan changed in place gets a new table
    plan = plans[0]._replace(zmp_to=plans[0].zmp_to.copy())
    ts = np.linspace(0.0, 10.0, 50)
    gait.zmp_reference(np, plan, ts)
    plan.zmp_to[:] += 0.01
    assert same(gait.zmp_reference(np, plan, ts), gait.zmp_reference(GENERIC, plan, ts))


def test_kinematics_fast_paths():
    rng = np.random.default_rng(4)
    for _ in range(2000):
        a = float(rng.normal(0.0, 2.0))
        for f in (kin.rot_x, kin.rot_y, kin.rot_z):
            assert same(f(np, a), f(GENERIC, a))
            assert same(f(np, np.float64(a)), f(GENERIC, np.float64(a)))
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        assert same(kin.quat_to_mat(np, q), kin.quat_to_mat(GENERIC, q))
        leg = rng.normal(0.0, 0.6, 6)
        ankle, r_foot = kin.leg_fk(np, leg)
        assert same((ankle, r_foot), kin.leg_fk(GENERIC, leg))
        target = ankle * rng.uniform(0.5, 1.3)  # some beyond the straight leg
        assert same(kin.leg_ik(np, target, r_foot), kin.leg_ik(GENERIC, target, r_foot))
    for ankle in (np.zeros(3), np.array([0.0, 0.0, -0.0]), np.array([np.nan, 0.0, -0.5])):
        with np.errstate(all="ignore"):
            assert same(kin.leg_ik(np, ankle, np.eye(3)), kin.leg_ik(GENERIC, ankle, np.eye(3)))


def test_kick_offsets_fast_path():
    from kickbench.core import kicks
    _, plans = _kick_plans()
    rng = np.random.default_rng(7)
    for plan in plans:
        k = int(np.flatnonzero(plan.kick_kind)[0])
        param, kind = plan.kick_param[k], plan.kick_kind[k]
        for tau in np.concatenate([rng.uniform(-0.2, plan.dur[k] + 0.2, 400), [0.0, -0.0, plan.ds[k]]]):
            tau = np.float64(tau)
            assert same(kicks.swing_offset(np, kind, param, tau), kicks.swing_offset(GENERIC, kind, param, tau))
            assert same(kicks.max_impulse_angle(np, param, tau - param[0]),
                        kicks.max_impulse_angle(GENERIC, param, tau - param[0]))
            assert same(kicks.waveform_offset(np, param, float(tau)), kicks.waveform_offset(GENERIC, param, float(tau)))


@pytest.mark.parametrize("robot", ["adult135", "adult135_pk"])
def test_servo_torque_fn_is_torque(robot):
    """MuJoCo's inner loop writes ServoHold.torque_fn into qfrc_applied: the bits of torque()."""
    from kickbench.core.robot import robot_by_name
    from kickbench.core.servo import ServoHold, servo_params
    sp = servo_params(robot_by_name(robot))
    rng = np.random.default_rng(8)
    q, qd, out = np.empty(20), np.empty(20), np.empty(20)
    for i in range(300):
        hold = ServoHold(sp, rng.normal(0.0, 0.5, 20), None if i % 3 else rng.normal(0.0, 1.0, 20),
                         None if i % 5 else rng.normal(0.0, 2.0, 20))
        f = hold.torque_fn(q, qd, out)
        for _ in range(3):
            q[:], qd[:] = rng.normal(0.0, 0.5, 20), rng.normal(0.0, 6.0, 20)
            f()
            assert same(out, hold.torque(q, qd))


def test_dot_is_matmul():
    """The fast paths write a @ b as a.dot(b): the same BLAS call for these float64 shapes and
    layouts (vector.vector, matrix.vector, vector.matrix, matrix.matrix, transposed views)."""
    rng = np.random.default_rng(6)
    for _ in range(3000):
        A, q = rng.normal(size=(20, 20)), rng.normal(size=20)
        M, N, v = rng.normal(size=(3, 3)), rng.normal(size=(3, 3)), rng.normal(size=3)
        E, z, g = rng.normal(size=(2, 3)), rng.normal(size=(161, 2)), rng.normal(size=160)
        for a, b in ((A, q), (A.T, q), (M, N), (M.T, N), (M, N.T), (M, v), (M.T, v), (v, M), (v, v),
                     (g, z[1:, 0]), (g, z[1:, 1]), (M, E.T)):
            assert same(a @ b, a.dot(b))
        out = np.empty(20)
        assert same(A @ q, A.dot(q, out=out)) and same(out, A @ q)


def test_scalar_clip_twins():
    from kickbench.core.xputil import clip, fclip, fmax, fmin
    vals = [0.0, -0.0, 1.0, -1.0, math.nan, math.inf, -math.inf, 0.5, 1e-300]
    for a in vals:
        for b in vals:
            assert same(fmax(a, b), np.maximum(a, b)) and same(fmin(a, b), np.minimum(a, b))
        for lo in (0.0, -0.0, -1.0, -math.inf):
            for hi in (0.0, -0.0, 1.0, math.inf):
                assert same(fclip(a, lo, hi), clip(np, a, lo, hi))


def test_kick_metrics_update_fast_path_on_a_kick(monkeypatch):
    """Every sample of a real kick trial (contacts, launch, rolling): the numpy path of
    km.update against the generic code."""
    from kickbench.backends.registry import get_backend
    from kickbench.trials import scene_for
    sc = load(ROOT / "scenarios" / "paper_table1.toml")
    b = get_backend("mujoco")
    b.build(scene_for(sc))
    update, seen = km.update, []

    def both(xp, s, x):
        fast, slow = update(np, s, x), update(GENERIC, s, x)
        assert same(fast, slow), float(x.t)
        seen.append(fast)
        return fast
    monkeypatch.setattr(km, "update", both)
    row = kick_trial.run_kick(b, sc, sc.kicks[0], 0, 0, 2024)
    assert row.ok and row.ball_contacts >= 1 and np.isfinite(row.rolling_speed_mps), row
    assert any(bool(m.touching) for m in seen) and any(bool(m.done) for m in seen)


@pytest.mark.parametrize("side", [0, 1])
def test_kick_metrics_update_fast_path(side):
    rng = np.random.default_rng(5 + side)
    ctrl = Controller()
    q0 = ctrl.standing_pose()[[0, 1, 2, 3, 4, 5]] if side == 0 else ctrl.standing_pose()[[6, 7, 8, 9, 10, 11]]
    base = np.array([0.0, 0.0, 0.68])
    s_fast = s_slow = km.init(np, side, 0.11, 2.0, np.zeros(3))
    ball = np.array([0.2, 0.1 if side == 0 else -0.1, 0.11])
    for i in range(600):
        t = 0.002 * i
        quat = np.array([1.0, *rng.normal(0.0, 0.02, 3)])
        quat /= np.linalg.norm(quat)
        leg = q0 + np.array([0.0, 0.0, -0.8 * math.sin(3.0 * t), 0.3 * math.sin(3.0 * t), 0.0, 0.0])
        vel = rng.normal(0.0, 1.0, 3) if i % 7 else np.zeros(3)
        ball = ball + 0.002 * np.abs(vel) * (i > 300)
        ball[2] = 0.11 + (0.004 if i % 11 else 0.0)
        x = km.Sample(np.float64(t), base, quat, leg, ball.copy(), vel, rng.normal(0.0, 5.0, 3))
        s_fast = km.update(np, s_fast, x)
        s_slow = km.update(GENERIC, s_slow, x)
        assert same(s_fast, s_slow), i
    assert same(km.summary(np, s_fast), km.summary(GENERIC, s_slow))


def test_step_index_fast_path():
    _, plans = _kick_plans()
    rng = np.random.default_rng(9)
    for plan in plans:
        for t in [*rng.uniform(-1.0, plan.t0[-1] + 2.0, 300), *plan.t0, *(plan.t0 + plan.ds), math.nan, -0.0, 1e9]:
            t = np.float64(t)
            assert same(gait.step_index(np, plan, t), gait.step_index(GENERIC, plan, t))
            assert same(gait.swing_phase(np, plan, t), gait.swing_phase(GENERIC, plan, t))


def test_controller_step_fast_path_on_directional_kicks():
    """The lateral foot offset (core.kicks.kick_offset's dy) takes the same path on numpy:
    bit for bit against the generic code over 45 and 90 degree kicks, whose dy is not zero."""
    from kickbench.core import kicks
    sc = load(ROOT / "scenarios" / "omnidirectional.toml")
    ctrl = controller_for(sc)
    cases = [k for k in sc.kicks if k.name.endswith(("@45", "@90"))]
    assert cases, [k.name for k in sc.kicks]
    rng = np.random.default_rng(3)
    largest_dy = 0.0
    for i, k in enumerate(cases):
        plan = kick_trial.setup_kick(sc, k, ctrl, 0, 2000 + i).plan
        st = ctrl.init_state(np, plan)
        for o in _random_obs(rng, int((plan.t0[-1] + 0.5) / ctrl.config.dt)):
            fast = ctrl.step(np, plan, st, o)
            assert same(fast, ctrl.step(GENERIC, plan, st, o)), (k.name, float(st.t))
            j = int(fast[2]["step"])
            _, dy, _, _ = kicks.kick_offset(np, plan.kick_kind[j], plan.kick_param[j], float(st.t) + ctrl.config.dt - plan.t0[j])
            largest_dy = max(largest_dy, abs(float(dy)))
            st = fast[0]
    assert largest_dy > 0.01
