"""One trial definition (issue 11 item 1): core.trial_rules decides placement, fall,
motion, rest and the trial's end for the CPU loop and the MJX scan alike, and
kickbench.trial_rows makes every row.

The replay tests run one recorded state sequence (a real MuJoCo kick trial, observed at
every physics step, with a fall forged into it after the kick) through both loops: the
CPU loop (kickbench.kick_trial.run_kick on a backend that plays the sequence back) and
the MJX scan (kickbench.batch_kicks.run_kick_cells on MjxBackend, its physics step
replaced by the same playback, in float64). The two rows agree: every event column
exactly (fell, contact, contacts, ball_at_rest, ok), every number to float64 rounding
(the loops compute the same functions with numpy and with XLA, and time a tick as
MuJoCo's accumulated time and as the tick counter times dt)."""
from __future__ import annotations

import math
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

from kickbench.backends.base import Backend, Observation
from kickbench.core import sanity, trial_rules
from kickbench.results import TrialRow

ROOT = Path(__file__).resolve().parents[1]
CASE, PLACEMENT, TRIAL = "max_impulse", 0, 0
# what a row may differ in between two loops: how long the computer took, and what
# only the CPU loop measures (the feet's separation needs the other foot's pose)
UNCOMPARED = {"wall_time_s", "real_time_factor", "min_feet_gap_m", "backend", "engine_version", "commit"}
EVENTS = {"ok", "error", "fell", "contact", "ball_contacts", "ball_at_rest", "case", "approach", "placement", "trial",
          "seed", "turn_steps", "scenario"}


# --------------------------------------------------------------------------- the rules themselves
def test_rest_rule():
    r = 0.11
    on, still, moving, up = np.array([0, 0, r]), np.zeros(3), np.array([0.03, 0.0, 0.0]), np.array([0, 0, r + 0.01])
    s = trial_rules.rest_since(np, math.nan, 1.00, on, still, r)
    assert s == 1.00
    s = trial_rules.rest_since(np, s, 1.01, on, still, r)
    assert s == 1.00 and not trial_rules.ball_rested(np, s, 1.24) and trial_rules.ball_rested(np, s, 1.25)
    assert math.isnan(trial_rules.rest_since(np, s, 1.02, on, moving, r))  # moving: the window restarts
    assert math.isnan(trial_rules.rest_since(np, s, 1.02, up, still, r))  # in the air
    assert not trial_rules.ball_rested(np, math.nan, 9.0)
    assert trial_rules.ball_at_rest(np, 5.0, 4.0, 3.0) and not trial_rules.ball_at_rest(np, 3.9, 4.0, 3.0)
    assert not trial_rules.ball_at_rest(np, 5.0, 4.0, math.nan)


def test_fall_rule_thresholds():
    up = np.array([1.0, 0.0, 0.0, 0.0])
    assert not sanity.fallen(np, np.array([0, 0, 0.51]), up) and sanity.fallen(np, np.array([0, 0, 0.49]), up)
    for deg, fell in ((44.9, False), (45.1, True), (90.0, True)):
        h = math.radians(deg) / 2
        for q in ((math.cos(h), math.sin(h), 0.0, 0.0), (math.cos(h), 0.0, math.sin(h), 0.0)):
            assert bool(sanity.fallen(np, np.array([0, 0, 1.0]), np.array(q))) is fell, (deg, q)
    yawed = np.array([math.cos(1.0), 0.0, 0.0, math.sin(1.0)])  # turning about the vertical is no fall
    assert not sanity.fallen(np, np.array([0, 0, 1.0]), yawed)


def _tick(s, t, z=1.0, ball_v=0.0, counts=True, rest_after=0.5):
    up = np.array([1.0, 0.0, 0.0, 0.0])
    return trial_rules.after_tick(np, s, t, np.array([0.0, 0.0, z]), up, np.array([0.0, 0.0, 0.11]),
                                  np.array([ball_v, 0.0, 0.0]), 0.11, rest_after, counts)


def test_after_tick_records_the_first_fall_and_goes_on():
    s = trial_rules.init_ticks(np, np.float64(0.0))
    s = _tick(s, 0.01, ball_v=1.0, counts=False)  # before the ball counts: neither moved nor resting
    assert not s.moved and math.isnan(s.rest_since) and not s.fell
    s = _tick(s, 0.02, ball_v=1.0)
    assert s.moved and math.isnan(s.rest_since)
    s = _tick(s, 0.03, z=0.3)
    s = _tick(s, 0.04, z=0.3)
    assert s.fell and s.fall_time == 0.03 and not s.ended  # the first fallen tick; the trial goes on
    t = 0.04
    while not s.ended:
        t = round(t + 0.01, 2)
        s = _tick(s, t, z=0.3)
    # still from 0.03 on; ends at the first tick from rest_after where it has rested REST_TIME
    assert s.rest_since == 0.03 and t == 0.5 and s.fall_time == 0.03
    assert not _tick(trial_rules.init_ticks(np, np.float64(0.0)), 0.9, counts=False).ended  # not placed: no end


def test_kicked_needs_a_touch_and_motion():
    assert trial_rules.kicked(np, True, 1) and not trial_rules.kicked(np, True, 0)
    assert not trial_rules.kicked(np, False, 2)


def test_placement_offset_geometry():
    off = trial_rules.placement_offset(math.pi / 2, 0.2, 0.0, 0.05, np.array([0.01, -0.02]))
    np.testing.assert_allclose(off, [-0.05 + 0.01, 0.2 - 0.02], atol=1e-15)  # heading +y: lateral is -x
    ball = trial_rules.place_ball(np, np.array([1.0, 2.0, 0.3]), off, 0.11)
    np.testing.assert_allclose(ball, [0.96, 2.18, 0.11], atol=1e-15)


# --------------------------------------------------------------------------- replaying one sequence
def _copy(obs: Observation) -> Observation:
    return Observation(*(np.array(v, copy=True) if isinstance(v, np.ndarray) else v for v in obs))


def _recording_mujoco():
    """MujocoBackend that steps one physics step at a time (the same physics) and keeps
    the observation after the reset and after every step."""
    from kickbench.backends.mujoco_backend import MujocoBackend

    class Recording(MujocoBackend):
        def reset(self, state):
            super().reset(state)
            self.recorded = [_copy(self.observe())]
            self.placed = []

        def place_ball(self, pos, vel=None):
            super().place_ball(pos, vel)
            self.placed.append((len(self.recorded) - 1, np.array(pos, float)))

        def run_servo(self, q_ref, servo, n_steps, *args, **kwargs):
            for _ in range(n_steps):
                super().run_servo(q_ref, servo, 1, *args, **kwargs)
                self.recorded.append(_copy(self.observe()))

    return Recording()


class Replay(Backend):
    """Plays a recorded sequence back: every physics step shows the next recorded
    observation, whatever the torques (the loop's own arithmetic is what is tested)."""

    name = "replay"
    extra = ""

    def __init__(self, recorded: list[Observation]):
        super().__init__()
        self.recorded, self.i, self.placed = recorded, 0, []

    @classmethod
    def engine_version(cls) -> str:
        return "replay"

    def build(self, scene) -> None:
        self.scene = scene

    def reset(self, state) -> None:
        self.i = 0

    def place_ball(self, pos, vel=None) -> None:
        self.placed.append((self.i, np.array(pos, float)))

    def joint_state(self):
        o = self.recorded[self.i]
        return o.joint_q, o.joint_qd

    def ball_state(self):
        o = self.recorded[self.i]
        return o.ball_pos, o.ball_vel, o.ball_angvel

    def total_mass(self) -> float:
        return float("nan")

    def ball_mass(self) -> float:
        return self.scene.ball.mass

    def step(self, torques, ball_force, ball_torque) -> None:
        self.i = min(self.i + 1, len(self.recorded) - 1)

    def run_servo(self, q_ref, servo, n_steps, *args, **kwargs) -> None:
        self.i = min(self.i + n_steps, len(self.recorded) - 1)

    def observe(self) -> Observation:
        return self.recorded[self.i]


@pytest.fixture(scope="module")
def recorded():
    """(scenario, the real trial's row, its every-step observations, where the ball was
    placed, and the same sequence with a fall forged into it after the kick)."""
    from kickbench.kick_trial import kick_window_end, run_kick
    from kickbench.scenario import load
    from kickbench.seeds import trial_seed
    from kickbench.trials import controller_for, scene_for

    sc = load(ROOT / "scenarios" / "paper_table1.toml")
    kick = next(k for k in sc.kicks if k.name == CASE)
    seed = trial_seed(sc, len(sc.walks) + [k.name for k in sc.kicks].index(CASE), PLACEMENT, TRIAL)
    be = _recording_mujoco()
    be.build(scene_for(sc))
    row, _, su = run_kick(be, sc, kick, PLACEMENT, TRIAL, seed, controller=controller_for(sc), trace=True)
    assert row.ok and row.contact and not row.fell and row.ball_at_rest  # a real kick, to the ball's rest
    # the fall: from 0.2 s after the kick window the trunk lies tilted 60 deg (the replay
    # needs no physical consistency: both loops read the same states)
    t_fall = kick_window_end(su) + 0.2
    tilt = np.array([math.cos(math.radians(30)), 0.0, math.sin(math.radians(30)), 0.0])
    forged = [o._replace(base_quat=tilt) if o.t >= t_fall else o for o in be.recorded]
    return sc, kick, seed, row, be.recorded, be.placed, forged, t_fall


def _cpu_replay(sc, kick, seed, sequence):
    from kickbench.kick_trial import run_kick
    from kickbench.trials import controller_for, scene_for
    rb = Replay(sequence)
    rb.build(scene_for(sc))
    return run_kick(rb, sc, kick, PLACEMENT, TRIAL, seed, controller=controller_for(sc)), rb


def test_replay_reproduces_the_real_trial(recorded):
    """The playback is faithful: the CPU loop on it gives the recorded trial's row (every
    column but the timing) and places the ball at the same tick and point."""
    sc, kick, seed, row, seq, placed, _, _ = recorded
    again, rb = _cpu_replay(sc, kick, seed, seq)
    a, b = asdict(row), asdict(again)
    assert {k for k in a if a[k] != b[k] and not (a[k] != a[k] and b[k] != b[k])} <= {"wall_time_s", "real_time_factor",
                                                                                        "backend"}
    assert [i for i, _ in rb.placed] == [i for i, _ in placed]
    np.testing.assert_array_equal(rb.placed[0][1], placed[0][1])


def test_cpu_loop_goes_on_after_a_fall(recorded):
    sc, kick, seed, row, _, _, forged, t_fall = recorded
    fell, _ = _cpu_replay(sc, kick, seed, forged)
    assert fell.fell and fell.fall_time_s == pytest.approx(t_fall, abs=0.0105)
    # the ball the robot kicked before it fell still counts, rolling to rest as before
    assert fell.contact and fell.ball_at_rest and fell.sim_time_s == row.sim_time_s
    assert fell.ball_distance_m == row.ball_distance_m


_REPLAY_CHILD = r"""
import pickle, sys
import importlib.util
import pytest
spec = importlib.util.spec_from_file_location("trial_definition", sys.argv[1])
mod = importlib.util.module_from_spec(spec)
spec.loader.exec_module(mod)
with open(sys.argv[2], "rb") as f:
    sc, sequence = pickle.load(f)
with pytest.MonkeyPatch.context() as mp:
    row = mod._mjx_replay_here(sc, sequence, mp)
with open(sys.argv[3], "wb") as f:
    pickle.dump(row, f)
"""


def _mjx_replay(sc, sequence, tmp_path):
    """_mjx_replay_here in a fresh process. In the full suite, this float64 program once
    failed to trace in-process, after float32 MJX programs of earlier tests (a float32
    operand in core.kick_metrics.foot_ball_gap); alone, and in either half of the suite,
    it traces. jax's x64 mode is a thread-local switch over process-wide state, so the
    replay runs where no float32 program ran before it."""
    import pickle
    import subprocess
    import sys
    pytest.importorskip("jax")
    pytest.importorskip("mujoco.mjx")
    src, out = tmp_path / "replay_in.pkl", tmp_path / "replay_out.pkl"
    with open(src, "wb") as f:
        pickle.dump((sc, sequence), f)
    p = subprocess.run([sys.executable, "-c", _REPLAY_CHILD, __file__, str(src), str(out)], capture_output=True,
                       text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    with open(out, "rb") as f:
        return pickle.load(f)


def _mjx_replay_here(sc, sequence, monkeypatch):
    """The MJX scan over `sequence` (float64, jax's CPU device): run_kick_cells on an
    MjxBackend whose physics step shows the recorded state instead of stepping."""
    jax = pytest.importorskip("jax")
    pytest.importorskip("mujoco.mjx")
    import jax.numpy as jnp

    from kickbench.backends import mjx_loop
    from kickbench.backends.mjx_backend import MjxBackend
    from kickbench.batch_kicks import run_kick_cells
    from kickbench.runner import Cell
    from kickbench.trials import scene_for

    def replay_step_fn(mm, servo):
        m = mm.model
        n = len(sequence)
        qpos = np.repeat(np.asarray(m.qpos0, float)[None], n, axis=0)
        qvel = np.zeros((n, m.nv))
        rq, rd, bq, bd = mm.root_q, mm.root_d, mm.ball_q, mm.ball_d
        for i, o in enumerate(sequence):
            qpos[i, rq:rq + 3], qpos[i, rq + 3:rq + 7] = o.base_pos, o.base_quat
            qpos[i, mm.qadr] = o.joint_q
            qpos[i, bq:bq + 3], qpos[i, bq + 3:bq + 7] = o.ball_pos, (1.0, 0.0, 0.0, 0.0)
            qvel[i, rd:rd + 3], qvel[i, rd + 3:rd + 6] = o.base_linvel, o.gyro
            qvel[i, mm.dadr] = o.joint_qd
            qvel[i, bd:bd + 3], qvel[i, bd + 3:bd + 6] = o.ball_vel, o.ball_angvel  # identity quat: world = body
        qpos, qvel = jnp.asarray(qpos), jnp.asarray(qvel)
        h = mm.scene.timestep

        def step(mx, d, q_ref):
            i = jnp.minimum(jnp.round(d.time / h).astype(jnp.int32) + 1, n - 1)
            d = d.replace(qpos=qpos[i], qvel=qvel[i], time=d.time + h)
            return d, jnp.sqrt(jnp.sum(qvel[i, bd:bd + 3] ** 2)), jnp.zeros(len(mm.touch_geoms), bool)

        return step

    monkeypatch.setattr(mjx_loop, "physics_step_fn", replay_step_fn)
    monkeypatch.setenv("KICKBENCH_MJX_EXPORT", "0")  # a patched loop: no stored program in or out (docs/mjx.md)
    with jax.enable_x64(True):
        be = MjxBackend(device=jax.devices("cpu")[0])
        be.build(scene_for(sc))
        assert be.float_dtype == np.float64
        return list(run_kick_cells(be, sc, [Cell("mjx", CASE, PLACEMENT, TRIAL)]))[0]


def _assert_same_trial(cpu: TrialRow, mjx: TrialRow):
    a, b = asdict(cpu), asdict(mjx)
    for k in a:
        if k in UNCOMPARED:
            continue
        x, y = a[k], b[k]
        if k in EVENTS or not isinstance(x, float):
            assert x == y, (k, x, y)
        elif math.isnan(x) or math.isnan(y):
            assert math.isnan(x) and math.isnan(y), (k, x, y)
        else:
            assert y == pytest.approx(x, rel=1e-9, abs=1e-9), (k, x, y)


@pytest.mark.slow
def test_one_recorded_sequence_gives_the_same_row_on_both_loops(recorded, tmp_path):
    """The forged fall after a real kick, through the CPU loop and the MJX scan: the same
    row, the fall at the same tick, and both trials go on to the ball's rest."""
    sc, kick, seed, _, _, _, forged, t_fall = recorded
    cpu, _ = _cpu_replay(sc, kick, seed, forged)
    mjx = _mjx_replay(sc, forged, tmp_path)
    assert cpu.fell and cpu.contact and cpu.ball_at_rest and cpu.ball_contacts >= 1
    assert cpu.sim_time_s > cpu.fall_time_s + 1.0  # it went on well past the fall
    _assert_same_trial(cpu, mjx)
