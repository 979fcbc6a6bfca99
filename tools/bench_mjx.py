"""MJX throughput: full kick trials (or walks), compile cold and warm, raw mjx.step, memory,
several devices, and CPU MuJoCo for the speed-up.

    python tools/bench_mjx.py --kicks scenarios/placement_mjx.toml --batch 4096      # one device
    python tools/bench_mjx.py --kicks scenarios/placement_mjx.toml --batch 16384 --devices 4
    python tools/bench_mjx.py --batch 256 1024 4096                                 # walking plans, 4 s
    python tools/bench_mjx.py --kicks scenarios/placement_mjx.toml --batch 8 --no-cpu   # a CPU smoke run

Per batch size B, on one device (`MjxBackend(devices=1)`):
- compile cold: tracing, lowering and XLA compile of the closed loop in this process, with an
  empty persistent compilation cache (default: a fresh temporary folder; `--cache DIR` names
  one, then "cold" is only cold if DIR is empty: the line says whether it was a cache hit);
- compile warm: the same program compiled by a second process reading that cache (tracing and
  lowering still run: that is what a second `kickbench run` of the same shapes pays);
- run: B full trials as the runner runs them (kickbench.batch_kicks' placements and rest
  rule; with early stop: a trial ends when its ball rests after its walk, the device when
  all its trials are done), trials/s, physics steps/s (steps the device computed: every
  lane, frozen ones included, up to the device's stop) and trial steps/s (each trial's own
  steps, up to its end), the ticks the device ran of the horizon; `--compare-no-stop`
  times the same batch with early stop off;
- closed loop / raw: the device steps/s against jit(vmap(scan(mjx.step))) of the same scene
  with zero controls, from the same initial states, `--raw-steps` steps (default 2000: the
  rate, not the trial). With zero torques the robot collapses onto the floor, so the raw
  runs solve more contact than a standing or walking robot: the ratio can exceed 1;
- memory per trial: the compiled program's argument + output + temporary bytes over its
  lanes (XLA's memory analysis, any device), and the device's peak bytes in use over B
  (`device.memory_stats()`, GPUs; the process's peak so far).

`--devices N` (N > 1 or "all"): B trials sharded over N devices against B / N trials on
one device (the same trials per device), and the scaling throughput(N) / (N x
throughput(1)); 1.0 is perfect. The first B / N trials land on the first device of the
sharded run: the line says whether they came out bit-identical to the one-device run's and
their largest ball-distance difference (XLA compiles an N-device program's per-device code
apart from a one-device program's, so float32 rounding may differ: docs/mjx.md, "Devices"). Then, unless --no-cpu, CPU MuJoCo on
one core (this thread pinned to one CPU): raw `mj_step` and the closed loop
(kick_trial.run_kick or kickbench.sim.simulate), and MJX's speed-ups against them.
`--json FILE` writes every number, rewritten after each measurement.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--batch", type=int, nargs="+", default=[256, 1024, 4096])
    p.add_argument("--duration", type=float, default=4.0, help="walking trial length, s (kicks: the scenario's timeout)")
    p.add_argument("--kicks", default=None, metavar="SCENARIO",
                   help="time full kick trials (walk, kick, roll: the scenario's first max_impulse case, "
                        "random placements, its timeout as horizon) instead of walking plans")
    p.add_argument("--devices", default=None, help="also run sharded over N devices ('all': every jax device)")
    p.add_argument("--raw-steps", type=int, default=2000, help="physics steps per raw mjx.step run (0: skip)")
    p.add_argument("--chunk-size", type=int, default=None, help="trials per device and call (default: the batch)")
    p.add_argument("--compare-no-stop", action="store_true", help="also time the batch with early stop off")
    p.add_argument("--no-warm", action="store_true", help="skip the warm compile (a second process)")
    p.add_argument("--cache", default=None, help="persistent compilation cache folder (default: a fresh temporary one)")
    p.add_argument("--repeats", type=int, default=1, help="timed repetitions (best is reported)")
    p.add_argument("--solver", default=None, choices=["Newton", "CG"])
    p.add_argument("--iterations", type=int, default=None)
    p.add_argument("--ls-iterations", type=int, default=None)
    p.add_argument("--integrator", default=None, choices=["implicitfast", "Euler"])
    p.add_argument("--feet-only", action="store_true", help="only the feet collide with the floor")
    p.add_argument("--cpu-trials", type=int, default=3, help="sequential CPU closed-loop trials")
    p.add_argument("--no-cpu", action="store_true", help="skip the CPU MuJoCo reference")
    p.add_argument("--json", default=None, help="also write the numbers to this file")
    p.add_argument("--compile-only", type=int, default=None, metavar="DEVICES", help=argparse.SUPPRESS)
    return p.parse_args(argv)


def _options(a):
    from kickbench.backends.mjx_backend import MjxOptions
    kw = {k: getattr(a, k) for k in ("solver", "iterations", "ls_iterations", "integrator") if getattr(a, k) is not None}
    if a.feet_only:
        kw["robot_floor_geoms"] = "feet"
    return MjxOptions(**kw)


def _walk_plans(n: int, pad_to: int = 12):
    """Walking in place, varied step counts / first swing (all the same shape)."""
    from kickbench.backends.mjx_backend import stack_plans
    from kickbench.core.gait import plan_steps
    base = [plan_steps(k, first_swing=k % 2, pad_to=pad_to) for k in (4, 5, 6, 7)]
    return stack_plans([base[i % len(base)] for i in range(n)])


def _kick_setups(path: str, n: int):
    """(scenario, kick case, case index, setups) of n random placements of the scenario's
    first maximum-impulse case, as kickbench.batch_kicks sets them up."""
    import dataclasses
    from kickbench.kick_trial import setup_kick
    from kickbench.runner import trial_seed
    from kickbench.scenario import load
    from kickbench.trials import controller_for
    sc = load(path)
    sc = dataclasses.replace(sc, placements=dataclasses.replace(sc.placements, kind="random", count=n))
    ctrl = controller_for(sc)
    k = next(k for k in sc.kicks if k.approach == "max_impulse")
    ci = len(sc.walks) + [x.name for x in sc.kicks].index(k.name)
    sus = [setup_kick(sc, k, ctrl, p, trial_seed(sc, ci, p, 0)) for p in range(n)]
    pad = max(len(s.plan.t0) for s in sus)
    return sc, k, ci, [setup_kick(sc, k, ctrl, p, trial_seed(sc, ci, p, 0), pad_to=pad) for p in range(n)]


class Work:
    """What one batch size runs: controller, plans, ball, placement, horizon."""

    def __init__(self, a, n: int):
        from kickbench.core.controller import Controller
        self.n = n
        if a.kicks:
            from kickbench.backends.mjx_backend import BallPlacement
            from kickbench.core.gait import Plan
            from kickbench.kick_trial import PARKED_BALL, ball_offset, kick_window_end, walk_end_time
            from kickbench.trials import controller_for
            sc, _, _, sus = _kick_setups(a.kicks, n)
            self.ctrl = controller_for(sc)
            self.plans = Plan(*(np.stack(x) for x in zip(*[s.plan for s in sus])))
            self.ball = np.asarray(PARKED_BALL)
            self.place = BallPlacement(time=np.array([float(s.plan.t0[s.kick_step]) for s in sus]),
                                       side=np.array([s.side for s in sus], np.int32),
                                       offset=np.stack([ball_offset(s) for s in sus]), yaw=np.zeros(n),
                                       window_end=np.array([kick_window_end(s) for s in sus]),
                                       rest_after=np.array([walk_end_time(sc, s) for s in sus]))
            self.duration = sc.kick_gait.timeout_s
            self.stop_on_fall = False  # kick trials go on after a fall (core.trial_rules), as kickbench runs them
        else:
            self.stop_on_fall = True
            self.ctrl = Controller()
            self.plans = _walk_plans(n)
            self.ball = np.array([3.0, 0.0, 0.11])
            self.place = None
            self.duration = a.duration

    def n_ticks(self) -> int:
        return int(round(self.duration / self.ctrl.config.dt))

    def first(self, k: int) -> "Work":
        """The first k trials (the same plan size)."""
        import copy
        from kickbench.core.gait import Plan
        w = copy.copy(self)
        w.n = k
        w.plans = Plan(*(np.asarray(x)[:k] for x in self.plans))
        if self.place is not None:
            import dataclasses
            w.place = dataclasses.replace(self.place, **{f.name: np.asarray(getattr(self.place, f.name))[:k]
                                                          for f in dataclasses.fields(self.place)})
        return w


def _scene(a):
    from kickbench.core.robot import Scene
    if not a.kicks:
        return Scene()
    from kickbench.scenario import load
    from kickbench.trials import scene_for
    return scene_for(load(a.kicks))


def _backend(a, devices):
    from kickbench.backends.mjx_backend import MjxBackend
    be = MjxBackend(_options(a), devices=devices)
    be.build(_scene(a))
    return be


class CacheEvents:
    """Counts jax's persistent-cache requests and hits (jax.monitoring events)."""

    def __init__(self):
        from jax import monitoring
        self.events: list[str] = []
        monitoring.register_event_listener(lambda name, **kw: self.events.append(name))

    def mark(self) -> int:
        return len(self.events)

    def since(self, mark: int) -> dict:
        ev = self.events[mark:]
        return dict(requests=ev.count("/jax/compilation_cache/compile_requests_use_cache"),
                    hits=ev.count("/jax/compilation_cache/cache_hits"))


def _compile(be, w: Work, chunk: int, events: CacheEvents) -> dict:
    m = events.mark()
    exe, secs = be.compile_batch(w.ctrl, chunk, w.n_ticks(), int(w.plans.t0.shape[1]), stop_on_fall=w.stop_on_fall)
    out = dict(compile_s=secs, **events.since(m))
    try:
        ma = exe.memory_analysis()
        lanes = chunk // len(be.devices)
        b = ma.argument_size_in_bytes + ma.output_size_in_bytes + ma.temp_size_in_bytes - ma.alias_size_in_bytes
        out.update(program_bytes_per_device=int(b), program_bytes_per_trial=b / lanes)
    except Exception as e:  # not every backend reports it
        out.update(program_bytes_per_trial=None, memory_analysis_error=f"{type(e).__name__}: {e}")
    return out


def _peak_bytes(be) -> int | None:
    stats = [d.memory_stats() for d in be.devices]
    if any(s is None or "peak_bytes_in_use" not in s for s in stats):
        return None
    return max(int(s["peak_bytes_in_use"]) for s in stats)


def _run(be, w: Work, chunk: int, early_stop: bool = True, repeats: int = 1):
    best = None
    for _ in range(max(1, repeats)):
        res = be.simulate_batch(w.ctrl, w.plans, w.ball, w.duration, ball_place=w.place, chunk_size=chunk,
                                early_stop=early_stop, stop_on_fall=w.stop_on_fall)
        if best is None or res.run_time < best.run_time:
            best = res
    return best


def _summary(res, n_dev: int) -> dict:
    return dict(run_s=res.run_time, trials=res.n_trials, devices=n_dev, trials_per_s=res.n_trials / res.run_time,
                device_steps_per_s=res.physics_steps / res.run_time, trial_steps_per_s=res.trial_steps / res.run_time,
                ticks_run_max=int(res.ticks_run.max()), n_ticks=res.n_ticks, fell=int(res.fell.sum()),
                diverged=int(res.diverged.sum()), rested=int(res.ball_rested.sum()),
                sim_time_mean=float(res.sim_time.mean()), sim_time_max=float(res.sim_time.max()))


def _warm_compile(a, n: int, devices: int) -> dict:
    """Compile the same program in a new process reading the cache (--compile-only)."""
    argv = [sys.executable, os.path.abspath(__file__), "--compile-only", str(devices), "--batch", str(n),
            "--duration", str(a.duration)]
    if a.kicks:
        argv += ["--kicks", a.kicks]
    if a.chunk_size:
        argv += ["--chunk-size", str(a.chunk_size)]
    for k in ("solver", "iterations", "ls_iterations", "integrator"):
        if getattr(a, k) is not None:
            argv += [f"--{k.replace('_', '-')}", str(getattr(a, k))]
    if a.feet_only:
        argv.append("--feet-only")
    t = time.perf_counter()
    # the parent holds jax's preallocated share of the GPU's memory: the child allocates as it goes
    env = dict(os.environ, XLA_PYTHON_CLIENT_PREALLOCATE="false")
    p = subprocess.run(argv, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t
    line = [x for x in p.stdout.splitlines() if x.startswith("COMPILE ")]
    if p.returncode != 0 or not line:
        return dict(error=(p.stderr or p.stdout)[-2000:], process_s=wall)
    return dict(json.loads(line[-1][len("COMPILE "):]), process_s=wall)


def _compile_only(a) -> int:
    """The warm-compile child: build, compile, print the seconds and the cache hits."""
    events = CacheEvents()
    n = a.batch[0]
    be = _backend(a, a.compile_only)
    w = Work(a, n)
    out = _compile(be, w, _chunk(a, n, len(be.devices)), events)
    print("COMPILE " + json.dumps(out))
    return 0


def time_raw(fn, args: tuple, worlds: int, steps: int, repeats: int, warmup: bool = False):
    """({compile_s, first_run_s, run_s, steps_per_s}, the last output) of the raw step program
    `fn` (MjxBackend.raw_step_fn) on `args`: compiled first, then best of `repeats` runs, after
    one untimed-for-best warm-up run if `warmup` (first_run_s; None without)."""
    import jax
    t = time.perf_counter()
    exe = fn.lower(*args).compile()
    out = dict(compile_s=time.perf_counter() - t, first_run_s=None)
    if warmup:  # warp: its graphs are captured for these buffers on the first run
        t = time.perf_counter()
        jax.block_until_ready(exe(*args))
        out["first_run_s"] = time.perf_counter() - t
    best, res = float("inf"), None
    for _ in range(max(1, repeats)):
        t = time.perf_counter()
        res = jax.block_until_ready(exe(*args))
        best = min(best, time.perf_counter() - t)
    out.update(run_s=best, steps_per_s=worlds * steps / best)
    return out, res


def _chunk(a, n: int, n_dev: int) -> int:
    per_dev = a.chunk_size or -(-n // n_dev)
    return min(per_dev * n_dev, -(-n // n_dev) * n_dev)


def _fmt(x) -> str:
    return "-" if x is None else f"{x:,.0f}"


def _mb(x) -> str:
    return "-" if x is None else f"{x / 2**20:.2f}"


def _same_trials(a_res, b_res, k: int) -> tuple[bool, float]:
    """(every per-trial array of the first k trials bit-identical, max |ball distance difference|)."""
    same = True
    for f, v in a_res.__dict__.items():
        if isinstance(v, np.ndarray) and v.ndim >= 1 and v.shape[0] == a_res.n_trials and f != "ticks_run":
            same &= v[:k].tobytes() == getattr(b_res, f)[:k].tobytes()
    for f, v in a_res.kick.items():
        same &= v[:k].tobytes() == b_res.kick[f][:k].tobytes()
    return bool(same), float(np.nanmax(np.abs(a_res.ball_distance[:k] - b_res.ball_distance[:k])))


def main(argv=None) -> int:
    a = _args(argv)
    if a.compile_only is not None:
        return _compile_only(a)
    tmp_cache = None
    if a.cache is None:
        tmp_cache = a.cache = tempfile.mkdtemp(prefix="kickbench_jax_")
    os.environ["KICKBENCH_JAX_CACHE"] = a.cache  # also for the warm-compile child
    try:
        return _bench(a)
    finally:
        if tmp_cache:
            shutil.rmtree(tmp_cache, ignore_errors=True)


def _bench(a) -> int:
    import jax
    import mujoco
    from kickbench.backends.mjx_backend import MjxBackend, resolve_devices
    if a.integrator == "implicitfast" and jax.devices()[0].platform == "cpu":
        print("warning: implicitfast on jax's CPU device can deadlock in the batched LAPACK Cholesky "
              "(see MjxOptions.eulerdamp)", file=sys.stderr)
    events = CacheEvents()
    n_shard = len(resolve_devices(devices=a.devices)) if a.devices else 1
    be1 = _backend(a, 1)
    ben = _backend(a, n_shard) if n_shard > 1 else None
    w0 = Work(a, 1)
    dev = be1.device
    from kickbench.results import git_commit
    commit = git_commit(Path(__file__).resolve().parents[1])  # the GPU machine's copy: KICKBENCH_COMMIT
    print(f"kickbench MJX benchmark: {MjxBackend.engine_version()}, mujoco {mujoco.__version__}, "
          f"kickbench commit {commit}", flush=True)
    print(f"device: {dev} ({getattr(dev, 'device_kind', dev.platform)}), jax devices: {jax.devices()}")
    if ben is not None:
        print(f"sharded runs: {len(ben.devices)} devices {list(ben.devices)}")
    print("MJX settings: " + json.dumps(be1.settings()))
    print(f"trials: {'kicks of ' + a.kicks if a.kicks else 'walking in place'}, horizon {w0.duration:g} s = "
          f"{w0.n_ticks()} control ticks x {be1._decimation(w0.ctrl)} physics steps of {be1.timestep:g} s; "
          f"early stop every {be1.stop_check_ticks} ticks; raw runs {a.raw_steps} steps; compilation cache {a.cache}",
          flush=True)
    out = dict(commit=commit, settings=be1.settings(), device=str(dev), devices=[str(d) for d in jax.devices()],
               horizon_s=w0.duration, raw_steps=a.raw_steps, cache=a.cache, mjx=[], shard=[], cpu={})

    def save():
        if a.json:
            with open(a.json, "w") as f:
                json.dump(out, f, indent=2)

    for B in a.batch:
        n1 = B // n_shard if ben is not None else B
        if ben is not None and B % n_shard:
            print(f"batch {B}: not a multiple of {n_shard} devices, skipped")
            continue
        wn = Work(a, B) if ben is not None else None
        w = wn.first(n1) if wn is not None else Work(a, B)
        chunk = _chunk(a, n1, 1)
        r = dict(batch=n1)
        out["mjx"].append(r)
        print(f"\n== batch {n1}, one device", flush=True)
        c = _compile(be1, w, chunk, events)
        r["compile_cold"] = c
        print(f"  compile cold: {c['compile_s']:.1f} s (cache {'hit' if c['hits'] else 'miss'}); program memory "
              f"{_mb(c.get('program_bytes_per_trial'))} MiB per trial", flush=True)
        save()
        if not a.no_warm:
            wc = _warm_compile(a, n1, 1)
            r["compile_warm"] = wc
            if "error" in wc:
                print(f"  compile warm: failed: {wc['error']}", flush=True)
            else:
                print(f"  compile warm (a second process): {wc['compile_s']:.1f} s (cache hits {wc['hits']} of "
                      f"{wc['requests']}; the process took {wc['process_s']:.1f} s)", flush=True)
            save()
        res = _run(be1, w, chunk, True, a.repeats)
        s = _summary(res, 1)
        peak = _peak_bytes(be1)
        s.update(peak_bytes=peak, peak_bytes_per_trial=None if peak is None else peak / n1)
        r["run"] = s
        print(f"  run: {s['run_s']:.2f} s, {s['trials_per_s']:.1f} trials/s, {_fmt(s['device_steps_per_s'])} device "
              f"steps/s, {_fmt(s['trial_steps_per_s'])} trial steps/s; the device ran {s['ticks_run_max']} of "
              f"{s['n_ticks']} ticks (trials end at {s['sim_time_mean']:.2f} s on average, the last at "
              f"{s['sim_time_max']:.2f} s); rested {s['rested']}, fell {s['fell']}, diverged {s['diverged']}; "
              f"peak device memory {_mb(s['peak_bytes_per_trial'])} MiB per trial", flush=True)
        if a.kicks:
            d = res.ball_distance
            print(f"  kicks: contact {int(res.ball_touch.sum())}/{n1}, ball distance mean {d.mean():.2f} m "
                  f"(min {d.min():.2f}, max {d.max():.2f})", flush=True)
        save()
        if a.raw_steps > 0:
            qpos, qvel = be1.initial_batch_state(w.ctrl, w.plans, w.ball)
            raw, _ = time_raw(be1.raw_step_fn(a.raw_steps), (be1.mx, be1.dx0, qpos, qvel), n1, a.raw_steps,
                              a.repeats)
            raw["ratio"] = s["device_steps_per_s"] / raw["steps_per_s"]
            r["raw"] = raw
            print(f"  raw mjx.step: {_fmt(raw['steps_per_s'])} steps/s (compile {raw['compile_s']:.1f} s, run "
                  f"{raw['run_s']:.2f} s); closed loop / raw {raw['ratio']:.2f}", flush=True)
            save()
        if a.compare_no_stop:
            full = _run(be1, w, chunk, False, 1)
            r["run_no_stop"] = _summary(full, 1)
            print(f"  run without early stop: {full.run_time:.2f} s ({full.run_time / res.run_time:.2f} x the early "
                  f"stop's), {full.n_trials / full.run_time:.1f} trials/s", flush=True)
            save()
        if ben is not None:
            chunk_n = _chunk(a, B, n_shard)
            rn = dict(batch=B, devices=n_shard, one_device_batch=n1)
            out["shard"].append(rn)
            print(f"\n== batch {B}, {n_shard} devices ({chunk_n // n_shard} trials per device and call)", flush=True)
            c = _compile(ben, wn, chunk_n, events)
            rn["compile_cold"] = c
            print(f"  compile: {c['compile_s']:.1f} s (cache {'hit' if c['hits'] else 'miss'}); program memory "
                  f"{_mb(c.get('program_bytes_per_trial'))} MiB per trial", flush=True)
            save()
            resn = _run(ben, wn, chunk_n, True, a.repeats)
            sn = _summary(resn, n_shard)
            peak = _peak_bytes(ben)
            sn.update(peak_bytes=peak, peak_bytes_per_trial=None if peak is None else peak / (B // n_shard))
            same, dd = _same_trials(resn, res, n1)
            sn.update(scaling=sn["trials_per_s"] / (n_shard * s["trials_per_s"]), first_device_identical=same,
                      first_device_max_distance_diff=dd)
            rn["run"] = sn
            print(f"  run: {sn['run_s']:.2f} s, {sn['trials_per_s']:.1f} trials/s, {_fmt(sn['device_steps_per_s'])} "
                  f"device steps/s; the slowest device ran {sn['ticks_run_max']} of {sn['n_ticks']} ticks; "
                  f"scaling {sn['scaling']:.2f} (throughput on {n_shard} / {n_shard} x one device's at {n1}); "
                  f"the first {n1} trials {'bit-identical to' if same else 'not bit-identical to'} the one-device "
                  f"run's (max ball distance difference {dd:.2e} m)", flush=True)
            save()

    _table(out)
    if not a.no_cpu:
        out["cpu"] = _cpu_kick_reference(a) if a.kicks else _cpu_reference(a, _scene(a))
        c = out["cpu"]
        print(f"CPU MuJoCo {mujoco.__version__}, one core (cpu {c['core']}), sequential:")
        print(f"  mj_step raw (zero torques): {_fmt(c['raw_steps_per_s'])} steps/s")
        print(f"  closed loop ({'kick_trial.run_kick' if a.kicks else 'kickbench.sim.simulate'}): "
              f"{_fmt(c['loop_steps_per_s'])} steps/s, {c['trials_per_s']:.2f} trials/s "
              f"({c['loop_realtime']:.1f}x real time)")
        print("speed-up of MJX (one device) over one CPU core:")
        for r in out["mjx"]:
            if "run" in r:
                print(f"  batch {r['batch']:>6}: trials/s {r['run']['trials_per_s'] / c['trials_per_s']:8.1f}x   "
                      f"trial steps/s {r['run']['trial_steps_per_s'] / c['loop_steps_per_s']:8.1f}x")
        save()
    save()
    return 0


def _table(out: dict) -> None:
    hdr = (f"{'batch':>6} {'dev':>3} | {'cold s':>6} {'warm s':>6} | {'run s':>7} {'trials/s':>9} "
           f"{'device steps/s':>14} {'trial steps/s':>13} {'ticks':>11} | {'loop/raw':>8} | {'MiB/trial':>9} "
           f"{'peak MiB/trial':>14} | {'scaling':>7}")
    print("\n" + hdr)
    print("-" * len(hdr))
    for r in out["mjx"] + out["shard"]:
        run = r.get("run")
        if run is None:
            continue
        warm = r.get("compile_warm", {}).get("compile_s")
        raw = r.get("raw", {}).get("ratio")
        print(f"{r['batch']:>6} {run['devices']:>3} | {r['compile_cold']['compile_s']:>6.1f} "
              f"{'-' if warm is None else f'{warm:.1f}':>6} | {run['run_s']:>7.2f} {run['trials_per_s']:>9.1f} "
              f"{_fmt(run['device_steps_per_s']):>14} {_fmt(run['trial_steps_per_s']):>13} "
              f"{run['ticks_run_max']:>5}/{run['n_ticks']:<5} | {'-' if raw is None else f'{raw:.2f}':>8} | "
              f"{_mb(r['compile_cold'].get('program_bytes_per_trial')):>9} {_mb(run.get('peak_bytes_per_trial')):>14} | "
              f"{'-' if run.get('scaling') is None else format(run['scaling'], '.2f'):>7}")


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
        n = max(1000, min(raw_steps, 20000))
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


def _cpu_kick_reference(a) -> dict:
    """The same kick trials with kickbench.kick_trial.run_kick on CPU MuJoCo, one core."""
    from kickbench.backends.mujoco_backend import MujocoBackend
    from kickbench.kick_trial import run_kick
    from kickbench.runner import trial_seed
    from kickbench.sim import initial_state
    from kickbench.trials import controller_for, scene_for
    sc, k, ci, sus = _kick_setups(a.kicks, max(1, a.cpu_trials))
    ctrl = controller_for(sc)

    def build():
        be = MujocoBackend()
        be.build(scene_for(sc))
        return be, initial_state(ctrl, sus[0].plan, (3.0, 0.0, 0.11))

    def trials(be):
        for p in range(max(1, a.cpu_trials)):
            r = run_kick(be, sc, k, p, 0, trial_seed(sc, ci, p, 0), controller=ctrl)
            yield r.sim_time_s, r.wall_time_s
    return _on_one_core(build, trials, a.raw_steps)


def _cpu_reference(a, scene) -> dict:
    """mj_step and the numpy closed loop of kickbench.sim.simulate on one core."""
    from kickbench.backends.mujoco_backend import MujocoBackend
    from kickbench.core.controller import Controller
    from kickbench.sim import initial_state, simulate
    ctrl = Controller()
    plans = _walk_plans(max(1, a.cpu_trials))
    one = lambda i: type(plans)(*(np.asarray(x)[i] for x in plans))  # noqa: E731

    def build():
        be = MujocoBackend()
        be.build(scene)
        return be, initial_state(ctrl, one(0), (3.0, 0.0, 0.11))

    def trials(be):
        for i in range(max(1, a.cpu_trials)):
            r = simulate(be, ctrl, one(i), a.duration, ball_pos=(3.0, 0.0, 0.11))
            yield r.sim_time, r.wall_time
    return _on_one_core(build, trials, a.raw_steps)


if __name__ == "__main__":
    sys.exit(main())
