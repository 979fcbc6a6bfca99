"""MJX throughput: raw mjx.step, the closed loop, and CPU MuJoCo for the speed-up.

    python tools/bench_mjx.py                       # batches 256 1024 4096, 4 s trials
    python tools/bench_mjx.py --batch 8 --duration 1   # quick CPU smoke check

Prints, per batch size: raw `mjx.step` throughput of the same scene with zero
controls (jit(vmap(scan(mjx.step)))), the closed-loop throughput of
`MjxBackend.simulate_batch` (physics steps/s and trials/s), their ratio, and
the compile times (ahead of time, separate from the timed runs). With zero
torques the robot collapses onto the floor, so the raw runs solve more contact
than a standing or walking robot (and the solver's early exit, taken only when
every trial of the batch has converged, fires less): the closed loop can come
out faster than the "raw" stepping. Then CPU MuJoCo
on one core (this thread pinned to one CPU): raw `mj_step` and the closed loop
of `kickbench.sim.simulate`, and the MJX speed-ups against them.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np


def _args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--batch", type=int, nargs="+", default=[256, 1024, 4096])
    p.add_argument("--duration", type=float, default=4.0, help="closed-loop trial length, s")
    p.add_argument("--raw-steps", type=int, default=None,
                   help="physics steps per raw mjx.step run (default: as many as a closed-loop trial)")
    p.add_argument("--chunk-size", type=int, default=None, help="trials per device call (default: whole batch)")
    p.add_argument("--repeats", type=int, default=1, help="timed repetitions (best is reported)")
    p.add_argument("--solver", default=None, choices=["Newton", "CG"])
    p.add_argument("--iterations", type=int, default=None)
    p.add_argument("--ls-iterations", type=int, default=None)
    p.add_argument("--integrator", default=None, choices=["implicitfast", "Euler"])
    p.add_argument("--no-eulerdamp", action="store_true", help="Euler only: explicit joint damping")
    p.add_argument("--feet-only", action="store_true", help="only the feet collide with the floor")
    p.add_argument("--cpu-trials", type=int, default=3, help="sequential CPU closed-loop trials")
    p.add_argument("--no-cpu", action="store_true", help="skip the CPU MuJoCo reference")
    p.add_argument("--json", default=None, help="also write the numbers to this file")
    p.add_argument("--kicks", default=None, metavar="SCENARIO",
                   help="time full kick trials (walk, kick, roll: the scenario's first max_impulse case, "
                        "random placements, its timeout as horizon) instead of walking plans")
    return p.parse_args(argv)


def _plans(n: int, pad_to: int = 12):
    """Walking in place, varied step counts / first swing (all the same shape)."""
    from kickbench.backends.mjx_backend import stack_plans
    from kickbench.core.gait import plan_steps
    base = [plan_steps(k, first_swing=k % 2, pad_to=pad_to) for k in (4, 5, 6, 7)]
    return stack_plans([base[i % len(base)] for i in range(n)])


def _kick_batch(path: str, n: int):
    """(scenario, controller, plans, ball_place, duration) for n random placements of
    the scenario's first maximum-impulse case, exactly as kickbench.batch_kicks sets them up."""
    import dataclasses
    from kickbench.batch_kicks import ball_offset
    from kickbench.core.gait import Plan
    from kickbench.kick_trial import setup_kick
    from kickbench.runner import trial_seed
    from kickbench.scenario import load
    from kickbench.trials import controller_for
    sc = load(path)
    sc = dataclasses.replace(sc, placements=dataclasses.replace(sc.placements, kind="random", count=n))
    ctrl = controller_for(sc)
    k = next(k for k in sc.kicks if k.approach == "max_impulse")
    ci = [w.name for w in sc.walks].__len__() + [x.name for x in sc.kicks].index(k.name)
    sus = [setup_kick(sc, k, ctrl, p, trial_seed(sc, ci, p, 0)) for p in range(n)]
    pad = max(len(s.plan.t0) for s in sus)
    sus = [setup_kick(sc, k, ctrl, p, trial_seed(sc, ci, p, 0), pad_to=pad) for p in range(n)]
    plans = Plan(*(np.stack(x) for x in zip(*[s.plan for s in sus])))
    from kickbench.backends.mjx_backend import BallPlacement
    place = BallPlacement(time=np.array([float(s.plan.t0[s.kick_step]) for s in sus]),
                          side=np.array([s.side for s in sus], np.int32),
                          offset=np.stack([ball_offset(s)[:2] for s in sus]), yaw=np.zeros(n))
    return sc, ctrl, plans, place, sc.kick_gait.timeout_s, k


def _fmt(x: float) -> str:
    return f"{x:,.0f}"


def main(argv=None) -> int:
    a = _args(argv)
    import jax
    import mujoco
    from kickbench.backends.mjx_backend import MjxBackend, MjxOptions
    if a.integrator == "implicitfast" and jax.devices()[0].platform == "cpu":
        print("warning: implicitfast on jax's CPU device can deadlock in the batched LAPACK Cholesky "
              "(see MjxOptions.eulerdamp)", file=sys.stderr)
    from kickbench.core.controller import Controller
    from kickbench.core.robot import Scene

    kw = {}
    for k in ("solver", "iterations", "ls_iterations", "integrator"):
        if getattr(a, k) is not None:
            kw[k] = getattr(a, k)
    if a.no_eulerdamp:
        kw["eulerdamp"] = False
    if a.feet_only:
        kw["robot_floor_geoms"] = "feet"
    opts = MjxOptions(**kw)
    scene, ctrl = Scene(), Controller()
    if a.kicks:
        from kickbench.trials import scene_for
        sc0, ctrl, _, _, a.duration, _ = _kick_batch(a.kicks, 1)
        scene = scene_for(sc0)
    be = MjxBackend(opts)
    be.build(scene)
    dev = be.device
    n_ticks = int(round(a.duration / ctrl.config.dt))
    decim = max(1, int(round(ctrl.config.dt / scene.timestep)))
    raw_steps = a.raw_steps or n_ticks * decim
    print(f"kickbench MJX benchmark: {MjxBackend.engine_version()}, mujoco {mujoco.__version__}")
    print(f"device: {dev} ({getattr(dev, 'device_kind', dev.platform)}), jax devices: {jax.devices()}")
    print("MJX settings: " + json.dumps(be.settings()))
    print(f"trial: {a.duration:g} s = {n_ticks} control ticks x {decim} physics steps of {scene.timestep:g} s; "
          f"raw runs: {raw_steps} steps; chunk size: {a.chunk_size or 'batch'}")
    out = dict(settings=be.settings(), device=str(dev), duration=a.duration, raw_steps=raw_steps, mjx=[], cpu={})

    hdr = (f"{'batch':>6} | {'raw compile s':>13} {'raw run s':>9} {'raw steps/s':>13} | "
           f"{'loop compile s':>14} {'loop run s':>10} {'loop steps/s':>13} {'trials/s':>9} | {'loop/raw':>8} | fell")
    print(hdr)
    print("-" * len(hdr))
    for B in a.batch:
        place = None
        if a.kicks:
            _, ctrl, plans, place, _, _ = _kick_batch(a.kicks, B)
        else:
            plans = _plans(B)
        qpos, qvel = be.initial_batch_state(ctrl, plans, (3.0, 0.0, 0.11))
        # raw mjx.step, zero controls, from the same initial state
        raw = be.raw_step_fn(raw_steps)
        qp, qv = jax.device_put(qpos, dev), jax.device_put(qvel, dev)
        t = time.perf_counter()
        raw_exe = raw.lower(be.mx, be.dx0, qp, qv).compile()
        raw_compile = time.perf_counter() - t
        best_raw = float("inf")
        for _ in range(a.repeats):
            t = time.perf_counter()
            jax.block_until_ready(raw_exe(be.mx, be.dx0, qp, qv))
            best_raw = min(best_raw, time.perf_counter() - t)
        raw_sps = B * raw_steps / best_raw
        # closed loop (compile once, then timed runs)
        chunk = min(a.chunk_size or B, B)
        _, loop_compile = be.compile_batch(ctrl, chunk, n_ticks, int(plans.t0.shape[1]))
        best_loop, res = float("inf"), None
        for _ in range(a.repeats):
            res = be.simulate_batch(ctrl, plans, (30.0, 30.0, 0.11) if a.kicks else (3.0, 0.0, 0.11), a.duration,
                                    chunk_size=a.chunk_size, ball_place=place)
            best_loop = min(best_loop, res.run_time)
        loop_sps = res.physics_steps / best_loop
        print(f"{B:>6} | {raw_compile:>13.1f} {best_raw:>9.2f} {_fmt(raw_sps):>13} | "
              f"{loop_compile:>14.1f} {best_loop:>10.2f} {_fmt(loop_sps):>13} {B / best_loop:>9.1f} | "
              f"{loop_sps / raw_sps:>8.2f} | {int(res.fell.sum())}/{B}", flush=True)
        if a.kicks:
            d = res.ball_distance
            print(f"        kicks: contact {int(res.ball_touch.sum())}/{B}, ball distance mean {d.mean():.2f} m "
                  f"(min {d.min():.2f}, max {d.max():.2f})", flush=True)
        out["mjx"].append(dict(batch=B, raw_compile_s=raw_compile, raw_run_s=best_raw, raw_steps_per_s=raw_sps,
                               loop_compile_s=loop_compile, loop_run_s=best_loop, loop_steps_per_s=loop_sps,
                               trials_per_s=B / best_loop, ratio=loop_sps / raw_sps, fell=int(res.fell.sum())))

    if not a.no_cpu:
        out["cpu"] = _cpu_kick_reference(a, raw_steps) if a.kicks else _cpu_reference(a, scene, ctrl, raw_steps)
        c = out["cpu"]
        print(f"CPU MuJoCo {mujoco.__version__}, one core (cpu {c['core']}), sequential:")
        print(f"  mj_step raw (zero torques): {_fmt(c['raw_steps_per_s'])} steps/s")
        print(f"  closed loop ({'kick_trial.run_kick' if a.kicks else 'kickbench.sim.simulate'}): {_fmt(c['loop_steps_per_s'])} steps/s, "
              f"{c['trials_per_s']:.2f} trials/s ({c['loop_realtime']:.1f}x real time)")
        print("speed-up of MJX over one CPU core:")
        for r in out["mjx"]:
            print(f"  batch {r['batch']:>6}: raw {r['raw_steps_per_s'] / c['raw_steps_per_s']:8.2f}x   "
                  f"closed loop {r['loop_steps_per_s'] / c['loop_steps_per_s']:8.2f}x")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=2)
    return 0


def _on_one_core(build, trials, raw_steps: int) -> dict:
    """CPU MuJoCo on one core (this thread pinned): raw mj_step from the first trial's
    initial state, then `trials` closed-loop runs. build() -> (backend, reset_state);
    trials(backend) yields (simulated s, wall s) per trial."""
    import mujoco
    old = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    core = min(old) if old else -1
    if old:
        os.sched_setaffinity(0, {core})
    try:
        be, state = build()
        be.reset(state)
        n = min(raw_steps, 20000)
        t = time.perf_counter()
        for _ in range(n):
            mujoco.mj_step(be.model, be.data)
        raw = n / (time.perf_counter() - t)
        runs = list(trials(be))
    finally:
        if old:
            os.sched_setaffinity(0, old)
    simt = sum(r[0] for r in runs)
    wall = sum(r[1] for r in runs)
    return dict(core=core, raw_steps_per_s=raw, loop_steps_per_s=simt / be.timestep / wall,
                trials_per_s=len(runs) / wall, loop_realtime=simt / wall)


def _cpu_kick_reference(a, raw_steps: int) -> dict:
    """The same kick trials with kickbench.kick_trial.run_kick on CPU MuJoCo, one core."""
    from kickbench.backends.mujoco_backend import MujocoBackend
    from kickbench.kick_trial import run_kick
    from kickbench.runner import trial_seed
    from kickbench.sim import initial_state
    from kickbench.trials import scene_for
    sc, ctrl, plans, _, _, k = _kick_batch(a.kicks, max(1, a.cpu_trials))
    ci = len(sc.walks) + [x.name for x in sc.kicks].index(k.name)

    def build():
        be = MujocoBackend()
        be.build(scene_for(sc))
        return be, initial_state(ctrl, type(plans)(*(np.asarray(x)[0] for x in plans)), (3.0, 0.0, 0.11))

    def trials(be):
        for p in range(max(1, a.cpu_trials)):
            r = run_kick(be, sc, k, p, 0, trial_seed(sc, ci, p, 0), controller=ctrl)
            yield r.sim_time_s, r.wall_time_s
    return _on_one_core(build, trials, raw_steps)


def _cpu_reference(a, scene, ctrl, raw_steps: int) -> dict:
    """mj_step and the numpy closed loop of kickbench.sim.simulate on one core."""
    from kickbench.backends.mujoco_backend import MujocoBackend
    from kickbench.sim import initial_state, simulate
    plans = _plans(max(1, a.cpu_trials))
    one = lambda i: type(plans)(*(np.asarray(x)[i] for x in plans))  # noqa: E731

    def build():
        be = MujocoBackend()
        be.build(scene)
        return be, initial_state(ctrl, one(0), (3.0, 0.0, 0.11))

    def trials(be):
        for i in range(max(1, a.cpu_trials)):
            r = simulate(be, ctrl, one(i), a.duration, ball_pos=(3.0, 0.0, 0.11))
            yield r.sim_time, r.wall_time
    return _on_one_core(build, trials, raw_steps)


if __name__ == "__main__":
    sys.exit(main())
