"""MJX early stop (issue 15): a kick trial ends when its ball has rested after its walk, by
the rest rule the CPU trial uses (core.trial_rules.rest_since / ball_rested, called by
kickbench.kick_trial and by the scanned loop), and a device's batch stops when all its trials
are done. The same compiled program with early stop on and off (a runtime flag): the rows
differ only in what the stop changes (the state at the trial's end), and the frozen values
are the full run's values at the rest tick, bit for bit.

One compiled shape on jax's CPU device (the default solver budget, only the feet colliding
with the floor: a little less to compile) and a short walk, to keep it under a minute on 2
cores."""
from __future__ import annotations

from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import pytest

jax = pytest.importorskip("jax")
pytest.importorskip("mujoco.mjx")

from kickbench.backends.mjx_backend import MjxBackend, MjxOptions  # noqa: E402
from kickbench.core import trial_rules  # noqa: E402
from kickbench.runner import Cell, run_batched  # noqa: E402

pytestmark = pytest.mark.engine("mjx")
ROOT = Path(__file__).resolve().parents[1]
OPTIONS = MjxOptions(robot_floor_geoms="feet")
HORIZON = 4.0  # s; the trials end at rest at about 2.8 s
# The columns of the trial's final state (and its timing): what stopping at rest changes.
STOP_COLUMNS = {"sim_time_s", "walked_s", "distance_travelled_m", "ball_distance_m", "direction_error_deg",
                "ball_at_rest", "fell", "fall_time_s", "wall_time_s", "real_time_factor"}


@pytest.fixture(scope="module")
def stopped():
    """Two kick trials whose ball lies beside the robot (the kick misses, the ball rests),
    one batch, early stop on and off, the positions recorded every tick."""
    from kickbench.scenario import load
    from kickbench.trials import scene_for
    sc = load(ROOT / "scenarios" / "placement_mjx.toml")
    sc = replace(sc, kick_gait=replace(sc.kick_gait, steps_before=1, walk_after_s=0.2, timeout_s=HORIZON),
                 placements=replace(sc.placements, kind="fixed", x_b=(0.2,), lateral=(0.6,), angle=(0.0,)))
    be = MjxBackend(OPTIONS, device=jax.devices("cpu")[0])
    be.build(scene_for(sc))
    got = {}
    orig = be.simulate_batch

    def recorded(*a, **kw):  # every tick's positions, to compare the frozen state with the full run
        got["res"] = orig(*a, record_every=1, **kw)
        return got["res"]

    be.simulate_batch = recorded
    cells = [Cell("mjx", "waveform", 0, 0), Cell("mjx", "waveform", 0, 1)]
    out = {}
    for stop in (True, False):
        be.early_stop = stop
        rows = list(run_batched(be, sc, cells))
        out[stop] = rows, got["res"]
        r = got["res"]
        print(f"early_stop={stop}: run {r.run_time:.2f} s (compile {r.compile_time:.1f} s), ticks {r.ticks_run} "
              f"of {r.n_ticks}, sim {r.sim_time}, rested {r.ball_rested}")
    return out, sc


def test_batch_stops_when_every_ball_rests(stopped):
    out, sc = stopped
    rows, res = out[True]
    full_rows, full = out[False]
    assert res.compile_time > 0 and full.compile_time == 0.0  # one program: early stop is a runtime flag
    assert res.ball_rested.all() and not full.ball_rested.any()
    assert (full.ticks_run == full.n_ticks).all() and (full.sim_time == np.float32(HORIZON)).all()
    # every trial ends at its rest tick; the device stops at the end of the chunk of the last one
    K = res.settings["stop_check_ticks"]
    assert K == 25
    last = int(round(res.sim_time.max() / 0.01))
    assert (res.ticks_run == min(-(-last // K) * K, res.n_ticks)).all() and res.ticks_run[0] < res.n_ticks
    assert res.physics_steps == res.ticks_run.sum() * res.decimation < full.physics_steps
    assert res.sim_time[0] != res.sim_time[1]  # the start jitter: two stop times, one frozen while the other ran
    for r, fr in zip(rows, full_rows):
        assert r.ok and r.ball_at_rest and not r.contact and fr.ball_at_rest and r.sim_time_s < HORIZON
        a, b = asdict(r), asdict(fr)
        same = {c for c in a if c not in STOP_COLUMNS}
        assert {c: a[c] for c in same if repr(a[c]) != repr(b[c])} == {}, r.trial


def test_frozen_state_is_the_full_runs_state_at_the_rest_tick(stopped):
    out, _ = stopped
    _, res = out[True]
    _, full = out[False]
    for i in range(res.n_trials):
        k = int(round(float(res.sim_time[i]) / 0.01))  # ticks; record_every = 1: row k is after tick k
        assert full.ball_traj[i, k].tobytes() == res.ball_final[i].tobytes()
        assert full.trunk_traj[i, k].tobytes() == res.trunk_final[i].tobytes()
        # the early run recorded the same series up to its device's stop, nan after
        t = int(res.ticks_run[i])
        assert res.ball_traj[i, :t + 1].tobytes() == full.ball_traj[i, :t + 1].tobytes()
        assert np.isnan(res.ball_traj[i, t + 1:]).all()
        # rested: still since at least REST_TIME before the stop (float32 tick times), after the walk
        assert float(res.sim_time[i]) - float(res.ball_rest_since[i]) >= trial_rules.REST_TIME - 1e-6
    # everything the stop does not touch is bit-identical
    for k in ("ball_start", "trunk_start", "ball_place_time", "ball_first_touch_time", "ball_touch_geoms"):
        assert getattr(res, k).tobytes() == getattr(full, k).tobytes(), k
    for k, v in res.kick.items():
        assert v.tobytes() == full.kick[k].tobytes(), k
