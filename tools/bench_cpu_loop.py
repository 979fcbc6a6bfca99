"""The CPU closed loop against the raw engine, on MuJoCo, per paper_table1 kick case.

bench (default): for each kick case of scenarios/paper_table1.toml, in one process,
  - closed loop: kickbench.kick_trial.run_kick, physics steps per second of its simulate
    loop (the row's wall_time_s) and of the whole trial (setup and row included);
  - raw mj_step, replay: the same compiled scene reset to the trial's initial state and
    stepped with the trial's recorded qfrc_applied / xfrc_applied (and its ball placement
    at the same step), i.e. the same contacts and the same trajectory, bit for bit (checked),
    timed as a bare loop of array copies and mj_step;
  - raw mj_step, share: the wall time inside mj_step of the closed loop (mj_step wrapped
    as tools/physics_study.py's _TimedMujoco does), as steps per second of mj_step alone;
  and the ratio closed / raw of both. Repeats are interleaved so machine noise hits both.

identity: `--dump PATH` runs every paper_table1 case (2 trials each) and both walks of
scenarios/walk.toml and writes every TrialRow column but the timing ones, a SHA-256 of
every physics step's state (qpos, qvel, qfrc_applied, xfrc_applied, time) per trial, and
the per-tick recording (record=True) of the in-place walk; `--compare BASE` does the same
and compares against BASE exactly (floats with ==, NaN equal to NaN).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from kickbench.backends.registry import get_backend  # noqa: E402
from kickbench.kick_trial import run_kick  # noqa: E402
from kickbench.scenario import load  # noqa: E402
from kickbench.seeds import trial_seed  # noqa: E402
from kickbench.sim import simulate  # noqa: E402
from kickbench.trials import controller_for, gait_for, run_walk, scene_for, walk_steps  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TIMING = ("wall_time_s", "real_time_factor")


def _case_index(sc, name):
    return ([w.name for w in sc.walks] + [k.name for k in sc.kicks]).index(name)


class _Wrapped:
    """The mujoco module with mj_step wrapped by `hook(m, d)` after each step."""

    def __init__(self, mj, hook):
        self._mj, self._hook = mj, hook

    def __getattr__(self, name):
        return getattr(self._mj, name)

    def mj_step(self, m, d):
        self._mj.mj_step(m, d)
        self._hook(m, d)


sys.path.insert(0, str(Path(__file__).resolve().parent))
from physics_study import _TimedMujoco  # noqa: E402  (mj_step timed; one definition for both tools)


# --- identity ---------------------------------------------------------------------
def _row_dict(row) -> dict:
    d = {k: v for k, v in row.__dict__.items() if k not in TIMING}
    return {k: (float(v) if isinstance(v, (float, np.floating)) else v) for k, v in d.items()}


def _hashed(b, fn):
    h = hashlib.sha256()

    def hook(m, d):
        for a in (d.qpos, d.qvel, d.qfrc_applied, d.xfrc_applied):
            h.update(a.tobytes())
        h.update(np.float64(d.time).tobytes())
    b._mj = _Wrapped(b._mj, hook)
    try:
        out = fn()
    finally:
        b._mj = b._mj._mj
    return out, h.hexdigest()


def identity_dump(trials: int = 2) -> dict:
    out = {"trials": []}
    sc = load(ROOT / "scenarios" / "paper_table1.toml")
    b = get_backend("mujoco")
    b.build(scene_for(sc))
    ctrl = controller_for(sc)
    for kick in sc.kicks:
        for t in range(trials):
            seed = trial_seed(sc, _case_index(sc, kick.name), 0, t)
            row, digest = _hashed(b, lambda: run_kick(b, sc, kick, 0, t, seed, controller=ctrl))
            out["trials"].append(dict(row=_row_dict(row), steps_sha256=digest))
            print(f"  {kick.name} trial {t}: {row.sim_time_s:.3f} s, ball {row.ball_distance_m:.4f} m", flush=True)
    sw = load(ROOT / "scenarios" / "walk.toml")
    bw = get_backend("mujoco")
    bw.build(scene_for(sw))
    cw = controller_for(sw)
    for walk in sw.walks:
        seed = trial_seed(sw, _case_index(sw, walk.name), 0, 0)
        row, digest = _hashed(bw, lambda: run_walk(bw, sw, walk, 0, seed, controller=cw))
        out["trials"].append(dict(row=_row_dict(row), steps_sha256=digest))
        print(f"  {walk.name}: {row.sim_time_s:.3f} s, {row.distance_travelled_m:.4f} m", flush=True)
    # Per-tick recording of the in-place walk, every field exactly.
    from kickbench.core.gait import plan_steps
    walk = sw.walks[0]
    gait = gait_for(sw)
    plan = plan_steps(walk_steps(walk, gait), walk.velocity, gait)
    res = simulate(bw, cw, plan, walk.duration_s, ball_pos=(20.0, 20.0, sw.ball.radius), record=True)
    arr = res.recording.arrays()
    out["recording"] = {k: np.asarray(v, float).tolist() for k, v in arr.items()}
    return out


def _same(a, b, path, diffs):
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                diffs.append(f"{path}.{k}: missing on one side")
            else:
                _same(a[k], b[k], f"{path}.{k}", diffs)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            diffs.append(f"{path}: length {len(a)} != {len(b)}")
        for i, (x, y) in enumerate(zip(a, b)):
            _same(x, y, f"{path}[{i}]", diffs)
    elif isinstance(a, float) and isinstance(b, float):
        if not (a == b or (math.isnan(a) and math.isnan(b))):
            diffs.append(f"{path}: {a!r} != {b!r}")
    elif a != b:
        diffs.append(f"{path}: {a!r} != {b!r}")


# --- bench --------------------------------------------------------------------------
class _Recorder:
    """Records every physics step's applied forces and the ball placements of a trial."""

    def __init__(self, b):
        self.b, self.qfrc, self.xfrc, self.places, self.steps = b, [], [], [], 0
        self.final = None

    def hook(self, m, d):
        pass

    def run(self, fn):
        b = self.b
        rec = self
        place = b.place_ball
        mj = b._mj

        class M(_Wrapped):
            def mj_step(self_, m, d):
                rec.qfrc.append(d.qfrc_applied.copy())
                rec.xfrc.append(d.xfrc_applied.copy())
                rec.steps += 1
                mj.mj_step(m, d)

        def placing(pos, vel=None):
            rec.places.append((rec.steps, np.array(pos, float), None if vel is None else np.array(vel, float)))
            place(pos, vel)
        b._mj = M(mj, None)
        b.place_ball = placing
        try:
            out = fn()
        finally:
            b._mj = mj
            del b.place_ball
        self.final = (b.data.qpos.copy(), b.data.qvel.copy())
        self.qfrc, self.xfrc = np.asarray(self.qfrc), np.asarray(self.xfrc)
        return out


def replay(b, reset_state, rec: _Recorder) -> float:
    """Wall seconds of mj_step with the recorded forces from `reset_state` (the trial's
    initial state), ball placements included (untimed); checks the final state."""
    import mujoco
    m, d = b.model, b.data
    b.reset(reset_state)
    qfrc, xfrc = d.qfrc_applied, d.xfrc_applied
    places = list(rec.places)
    step = mujoco.mj_step
    wall = cpu = 0.0
    start = 0
    for stop, pos, vel in places + [(rec.steps, None, None)]:
        Q, X = rec.qfrc[start:stop], rec.xfrc[start:stop]
        t0, c0 = time.perf_counter(), time.process_time()
        for i in range(stop - start):
            qfrc[:] = Q[i]
            xfrc[:] = X[i]
            step(m, d)
        wall += time.perf_counter() - t0
        cpu += time.process_time() - c0
        if pos is not None:
            b.place_ball(pos, vel)
        start = stop
    if not (np.array_equal(d.qpos, rec.final[0]) and np.array_equal(d.qvel, rec.final[1])):
        raise AssertionError("replay diverged from the recorded trial")
    return wall, cpu


def bench(repeats: int, cases: list[str] | None) -> list[dict]:
    import mujoco
    from kickbench import kick_trial
    from kickbench.sim import initial_state
    sc = load(ROOT / "scenarios" / "paper_table1.toml")
    b = get_backend("mujoco")
    b.build(scene_for(sc))
    ctrl = controller_for(sc)
    kicks = [k for k in sc.kicks if cases is None or k.name in cases]
    seeds = {k.name: trial_seed(sc, _case_index(sc, k.name), 0, 0) for k in kicks}
    run_kick(b, sc, kicks[0], 0, 0, seeds[kicks[0].name], controller=ctrl)  # warm-up
    recs, resets = {}, {}
    for k in kicks:
        su = kick_trial.setup_kick(sc, k, ctrl, 0, seeds[k.name])
        resets[k.name] = initial_state(ctrl, su.plan, kick_trial.PARKED_BALL)
        rec = _Recorder(b)
        rec.run(lambda: run_kick(b, sc, k, 0, 0, seeds[k.name], controller=ctrl))
        recs[k.name] = rec
    out = []
    for k in kicks:
        loop, whole, raw, inside, cpu_trial, cpu_raw, sim = [], [], [], [], [], [], 0.0
        n = recs[k.name].steps
        for _ in range(repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            row = run_kick(b, sc, k, 0, 0, seeds[k.name], controller=ctrl)
            whole.append(time.perf_counter() - t0)
            cpu_trial.append(time.process_time() - c0)
            loop.append(row.wall_time_s)
            sim = row.sim_time_s
            w, c = replay(b, resets[k.name], recs[k.name])
            raw.append(w)
            cpu_raw.append(c)
            timed = b._mj = _TimedMujoco(b._mj)
            try:
                run_kick(b, sc, k, 0, 0, seeds[k.name], controller=ctrl)
            finally:
                b._mj = timed._mj
            assert timed.steps == n, (timed.steps, n)
            inside.append(timed.seconds)
        loop_s, whole_s, raw_s, in_s, ct_s, cr_s = (float(np.median(v)) for v in
                                                   (loop, whole, raw, inside, cpu_trial, cpu_raw))
        out.append(dict(case=k.name, steps=n, sim_time_s=sim, loop_steps_per_s=n / loop_s,
                        trial_steps_per_s=n / whole_s, raw_replay_steps_per_s=n / raw_s,
                        raw_share_steps_per_s=n / in_s, ratio_replay=raw_s / loop_s, ratio_share=in_s / loop_s,
                        ratio_replay_trial=raw_s / whole_s, ratio_cpu=cr_s / ct_s, rtf=sim / loop_s,
                        mujoco=mujoco.__version__))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3, help="interleaved repeats per case (median)")
    ap.add_argument("--case", action="append", help="only these kick cases (repeatable)")
    ap.add_argument("--json", help="also write the bench rows here")
    ap.add_argument("--dump", help="identity: write the trials' rows and step hashes here")
    ap.add_argument("--compare", help="identity: compare this run against a --dump file, exactly")
    args = ap.parse_args()
    if args.dump or args.compare:
        cur = identity_dump()
        if args.dump:
            Path(args.dump).write_text(json.dumps(cur))
            print(f"wrote {args.dump}: {len(cur['trials'])} trials")
        if args.compare:
            diffs: list[str] = []
            _same(json.loads(Path(args.compare).read_text()), json.loads(json.dumps(cur)), "", diffs)
            print(f"{len(cur['trials'])} trials + recording of {len(cur['recording']['t'])} ticks: "
                  + ("IDENTICAL" if not diffs else f"{len(diffs)} differences"))
            for d in diffs[:20]:
                print("  ", d)
            sys.exit(1 if diffs else 0)
        return
    rows = bench(args.repeats, args.case)
    print(f"mujoco {rows[0]['mujoco']}, paper_table1 trial 0 per case, {args.repeats} interleaved repeats (median)")
    print(f"{'case':<24} {'steps':>6} {'raw replay':>11} {'raw share':>10} {'loop':>8} {'trial':>8}"
          f" {'ratio replay':>12} {'ratio share':>11} {'ratio cpu':>9} {'rtf':>6}")
    for r in rows:
        print(f"{r['case']:<24} {r['steps']:>6} {r['raw_replay_steps_per_s']:>11.0f}"
              f" {r['raw_share_steps_per_s']:>10.0f}"
              f" {r['loop_steps_per_s']:>8.0f} {r['trial_steps_per_s']:>8.0f} {r['ratio_replay']:>12.3f}"
              f" {r['ratio_share']:>11.3f} {r['ratio_cpu']:>9.3f} {r['rtf']:>6.2f}")
    print("(steps/s of wall time; ratio = closed-loop steps/s over raw mj_step steps/s; loop = simulate's loop, "
          "trial = all of run_kick; ratio cpu: replay over whole trial in process CPU time, the measure least "
          "moved by other load)")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
