"""MJX batch (backends/mjx_backend.py) against the CPU MuJoCo reference (kickbench.sim.simulate).

Runs on jax's CPU device. MJX runs in float32 (jax's default; the CPU reference is
float64) with the backend's default speed settings (MjxOptions(): Newton, 4
iterations, 8 line-search iterations, Euler with explicit joint damping); the
tolerances below hold for that. One compiled shape (3 trials in chunks of 2: the last chunk
is padded, which the test covers as well) for the walks, and one for the three kicks of the
paper scenario (the kick metrics, kickbench.core.kick_metrics, against the CPU rows), keep this
under ~2 min on 2 cores.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

jax = pytest.importorskip("jax")
pytest.importorskip("mujoco.mjx")
pytest.importorskip("mujoco")

from kickbench import sim  # noqa: E402
from kickbench.backends.mjx_backend import FALL_HEIGHT, FALL_TILT, MjxBackend, MjxOptions, stack_plans  # noqa: E402
from kickbench.backends.mujoco_backend import MujocoBackend  # noqa: E402
from kickbench.core.controller import Controller  # noqa: E402
from kickbench.core.gait import LEFT, RIGHT, plan_steps  # noqa: E402
from kickbench.core.robot import Scene  # noqa: E402
from kickbench.runner import Cell, run_batched, trial_seed  # noqa: E402

pytestmark = pytest.mark.engine("mjx")

DURATION = 3.5  # s
PAD = 10
# (walking steps, first swing, ball position, initial ball velocity, initial trunk velocity)
TRIALS = [
    (4, LEFT, (1.0, 0.3, 0.11), (0.0, 0.0, 0.0), None),  # walk in place, ball at rest
    (5, RIGHT, (1.0, -0.3, 0.11), (2.0, 0.5, 0.0), None),  # walk in place, ball pushed away
    (4, LEFT, (1.0, 0.0, 0.11), (0.0, 0.0, 0.0), (0.0, 2.5, 0.0)),  # trunk shoved sideways: falls
]


class _Pushed(MujocoBackend):
    """CPU reference with an initial ball / trunk velocity (ResetState.ball_vel,
    base_linvel), which kickbench.sim.simulate's initial_state leaves at rest."""

    ball_vel = None
    base_linvel = None

    def reset(self, state):
        super().reset(replace(state, ball_vel=self.ball_vel, base_linvel=self.base_linvel))


def _plans():
    return [plan_steps(n, first_swing=s, pad_to=PAD) for n, s, *_ in TRIALS]


@pytest.fixture(scope="module")
def runs():
    scene, ctrl = Scene(), Controller()
    cpu = []
    for plan, (_, _, bpos, bvel, tvel) in zip(_plans(), TRIALS):
        be = _Pushed()
        be.build(scene)
        be.ball_vel = np.asarray(bvel, float)
        be.base_linvel = None if tvel is None else np.asarray(tvel, float)
        cpu.append(sim.simulate(be, ctrl, plan, DURATION, ball_pos=bpos))
    mjx_be = MjxBackend(MjxOptions(), device=jax.devices("cpu")[0])
    mjx_be.build(scene)
    res = mjx_be.simulate_batch(
        ctrl, stack_plans(_plans()), np.array([t[2] for t in TRIALS]), DURATION,
        ball_vel=np.array([t[3] for t in TRIALS]),
        base_linvel=np.array([t[4] or (0.0, 0.0, 0.0) for t in TRIALS]),
        chunk_size=2, record_every=10)
    print("\nMJX settings:", res.settings)
    print(f"MJX compile {res.compile_time:.1f} s, run {res.run_time:.2f} s ({res.n_trials} trials, chunks of {res.chunk_size})")
    for i, c in enumerate(cpu):
        dc = np.linalg.norm(c.final.ball_pos[:2] - c.start.ball_pos[:2])
        print(f"trial {i}: fell cpu={c.fell} ({c.fall_time}) mjx={bool(res.fell[i])} ({res.fall_time[i]:.3f}) | "
              f"trunk cpu={np.round(c.final.base_pos, 4)} mjx={np.round(res.trunk_final[i], 4)} "
              f"|d|={100 * np.linalg.norm(res.trunk_final[i] - c.final.base_pos):.2f} cm | "
              f"ball dist cpu={dc:.4f} mjx={res.ball_distance[i]:.4f} m")
    return cpu, res


def test_thresholds_match_cpu_loop():
    assert FALL_HEIGHT == sim.FALL_HEIGHT
    assert math.isclose(FALL_TILT, sim.FALL_TILT)


def test_runs_in_float32_on_cpu(runs):
    _, res = runs
    assert res.settings["dtype"] == "float32"  # jax default; the CPU reference is float64
    assert res.settings["device"].startswith("cpu") or "Cpu" in res.settings["device"]
    assert not res.diverged.any()
    assert res.n_ticks == round(DURATION / 0.01) and res.decimation == round(0.01 / Scene().timestep)


def test_same_fall_outcome(runs):
    cpu, res = runs
    assert [c.error for c in cpu] == [None] * len(cpu)
    assert [bool(f) for f in res.fell] == [c.fell for c in cpu]
    assert cpu[2].fell, "the shoved trial is meant to fall"
    for i, c in enumerate(cpu):
        if c.fell:  # falls are frozen at the fall tick, like simulate(stop_on_fall=True)
            assert abs(res.fall_time[i] - c.fall_time) < 0.1
            assert abs(res.sim_time[i] - c.fall_time) < 0.1


def test_trunk_final_position(runs):
    cpu, res = runs
    for i, c in enumerate(cpu):
        tol = 0.03 if not c.fell else 0.10
        np.testing.assert_allclose(res.trunk_start[i], c.start.base_pos, atol=1e-5)
        assert np.linalg.norm(res.trunk_final[i] - c.final.base_pos) < tol, i


def test_ball_roll_distance(runs):
    cpu, res = runs
    np.testing.assert_allclose(res.ball_start, [t[2] for t in TRIALS], atol=1e-6)
    d_cpu = np.array([np.linalg.norm(c.final.ball_pos[:2] - c.start.ball_pos[:2]) for c in cpu])
    # the ball at rest stays put
    assert d_cpu[0] < 0.01 and res.ball_distance[0] < 0.01
    # the pushed ball: within 5 % of the CPU distance
    assert d_cpu[1] > 1.0
    assert abs(res.ball_distance[1] - d_cpu[1]) < 0.05 * d_cpu[1]
    assert res.ball_max_speed[1] == pytest.approx(np.hypot(2.0, 0.5), rel=0.02)  # launch speed = initial push
    assert not res.ball_touch.any()  # nobody kicked
    assert not res.ball_placed.any() and np.isnan(res.kick["foot_speed_at_contact"]).all()  # no kick window
    assert (res.kick["ball_contacts"] == 0).all()
    # decimated trajectory ends where the final position is (no fall in trial 1)
    np.testing.assert_allclose(res.ball_traj[1, -1], res.ball_final[1], atol=1e-5)
    np.testing.assert_allclose(res.ball_traj[:, 0], res.ball_start, atol=1e-6)


# --- kick metrics: CPU MuJoCo rows (kick_trial) against MJX rows (batch_kicks) ------------
KICK_COLUMNS = {  # column: (relative, absolute) tolerance; the integrators differ (float32 Euler vs float64)
    "foot_speed_at_contact_mps": (0.10, 0.0), "peak_foot_speed_mps": (0.10, 0.0),
    "ball_speed_after_contact_mps": (0.15, 0.0), "ball_speed3d_after_contact_mps": (0.15, 0.0),
    "rolling_speed_mps": (0.20, 0.0), "planned_foot_speed_mps": (1e-6, 0.0),
    "ball_spin_ratio_after_contact": (0.0, 0.15), "first_contact_time_s": (0.0, 0.02),
}


@pytest.fixture(scope="module")
def kick_rows():
    """The paper scenario's three kicks (trial 0), cut off at the end of the last kick
    window (the metrics are complete by then): CPU MuJoCo, then one MJX batch."""
    from pathlib import Path

    from kickbench.kick_trial import kick_window_end, run_kick, setup_kick
    from kickbench.scenario import load
    from kickbench.trials import controller_for, scene_for

    sc = load(Path(__file__).resolve().parents[1] / "scenarios" / "paper_table1.toml")
    ctrl, scene = controller_for(sc), scene_for(sc)
    names = [w.name for w in sc.walks] + [k.name for k in sc.kicks]
    seeds = {k.name: trial_seed(sc, names.index(k.name), 0, 0) for k in sc.kicks}
    end = max(kick_window_end(setup_kick(sc, k, ctrl, 0, seeds[k.name])) for k in sc.kicks)
    sc = replace(sc, kick_gait=replace(sc.kick_gait, timeout_s=round(end + 0.1, 2)))
    be = MujocoBackend()
    be.build(scene)
    cpu = {k.name: run_kick(be, sc, k, 0, 0, seeds[k.name], controller=ctrl) for k in sc.kicks}
    mb = MjxBackend(MjxOptions(), device=jax.devices("cpu")[0])
    mb.build(scene)
    mjx = {r.case: r for r in run_batched(mb, sc, [Cell("mjx", k.name, 0, 0) for k in sc.kicks])}
    for name in cpu:
        print(name, {c: (round(getattr(cpu[name], c), 3), round(getattr(mjx[name], c), 3))
                     for c in (*KICK_COLUMNS, "ball_contacts", "ball_distance_m")})
    return cpu, mjx


def test_kick_metrics_match_cpu(kick_rows):
    cpu, mjx = kick_rows
    for name, c in cpu.items():
        m = mjx[name]
        assert c.ok and m.ok and not c.fell and not m.fell, name
        assert c.ball_contacts >= 1 and m.ball_contacts >= 1, name
        assert abs(c.ball_contacts - m.ball_contacts) <= 1, name
        for col, (rel, tol) in KICK_COLUMNS.items():
            a, b = getattr(c, col), getattr(m, col)
            assert np.isfinite(a) and np.isfinite(b), (name, col)
            assert abs(a - b) <= rel * abs(a) + tol, (name, col, a, b)
        assert c.launch_speed_mps == c.ball_speed3d_after_contact_mps
        assert m.launch_speed_mps == m.ball_speed3d_after_contact_mps


@pytest.mark.slow
def test_longer_walks_reference_solver_budget():
    """8 s of walking (in place, forward, sideways, turning) with the CPU
    reference's solver budget (50 iterations, 50 line-search iterations; the
    default Euler integrator, see MjxOptions.eulerdamp): same outcomes, trunk
    within 5 cm."""
    scene, ctrl = Scene(), Controller()
    vels = [(0.0, 0.0, 0.0), (0.2, 0.0, 0.0), (0.0, 0.2, 0.0), (0.0, 0.0, 0.5)]
    plans = [plan_steps(12, v, pad_to=16) for v in vels]
    cpu = []
    for p in plans:
        be = MujocoBackend()
        be.build(scene)
        cpu.append(sim.simulate(be, ctrl, p, 8.0))
    mb = MjxBackend(MjxOptions(iterations=50, ls_iterations=50), device=jax.devices("cpu")[0])
    mb.build(scene)
    res = mb.simulate_batch(ctrl, stack_plans(plans), (3.0, 0.0, 0.11), 8.0)
    for i, c in enumerate(cpu):
        assert bool(res.fell[i]) == c.fell, i
        if not c.fell:
            assert np.linalg.norm(res.trunk_final[i] - c.final.base_pos) < 0.05, i


@pytest.mark.slow
def test_single_trial_interface_through_sim_simulate():
    """MjxBackend's per-step Backend methods (a batch of one) run kickbench.sim.simulate."""
    scene, ctrl = Scene(), Controller()
    plan = plan_steps(2, pad_to=PAD)
    be = MjxBackend(device=jax.devices("cpu")[0])
    be.build(scene)
    r = sim.simulate(be, ctrl, plan, 1.0, ball_pos=(1.0, 0.0, 0.11))
    ref = MujocoBackend()
    ref.build(scene)
    rc = sim.simulate(ref, ctrl, plan, 1.0, ball_pos=(1.0, 0.0, 0.11))
    assert r.error is None and not r.fell
    assert np.linalg.norm(r.final.base_pos - rc.final.base_pos) < 0.02
    assert r.final.foot_contact.any()


@pytest.mark.slow
def test_batched_kick_reproduces_kick_trial_on_the_same_engine():
    """A kick plugs in through the plan (kick_kind / kick_param) and a BallPlacement
    (the ball put x_b ahead of the measured foot tip when the kick step begins):
    the batch places the ball where kickbench.kick_trial.run_kick does through
    MjxBackend's single-trial interface, at the same time, and the kick touches
    and sends the ball without a fall. Distances are not compared trial by trial:
    the impact is resolved in one 2 ms step, so 1 mm of ball placement moves the
    tuned kick's distance between 3.0 and 4.5 m on CPU MuJoCo alone (and float32
    rounding differences between the fused batch and the per-step path act the
    same way); compare distributions over placements instead."""
    from pathlib import Path

    from kickbench.backends.mjx_backend import BallPlacement
    from kickbench.kick_trial import PARKED_BALL, ball_offset, run_kick, setup_kick
    from kickbench.scenario import load
    from kickbench.trials import controller_for, scene_for

    sc = load(Path(__file__).resolve().parents[1] / "scenarios" / "paper_table1.toml")
    ctrl, scene = controller_for(sc), scene_for(sc)
    k = next(k for k in sc.kicks if k.approach == "max_impulse")
    be = MjxBackend(device=jax.devices("cpu")[0])
    be.build(scene)
    row, _, su_run = run_kick(be, sc, k, 0, 0, 9000, controller=ctrl, trace=True)
    su = setup_kick(sc, k, ctrl, 0, 9000, pad_to=24)
    # the world offset from the measured tip (core.trial_rules.placement_offset), as kickbench.batch_kicks
    place = BallPlacement(time=[float(su.plan.t0[su.kick_step])], side=[su.side], offset=[ball_offset(su)], yaw=[0.0])
    res = be.simulate_batch(ctrl, stack_plans([su.plan]), PARKED_BALL, row.sim_time_s, ball_place=place,
                            stop_on_fall=False)
    assert bool(res.ball_placed[0]) and res.ball_place_time[0] == pytest.approx(place.time[0], abs=0.011)
    np.testing.assert_allclose(res.ball_start[0], su_run.ball_pos, atol=0.002)
    assert row.contact and bool(res.ball_touch[0])
    assert not row.fell and not res.fell[0]
    assert row.ball_distance_m > 0.8 and res.ball_distance[0] > 0.8
    assert res.ball_max_speed[0] > 1.0 and row.launch_speed_mps > 1.0
