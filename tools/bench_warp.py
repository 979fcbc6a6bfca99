"""MJX and MuJoCo Warp side by side: the same closed loop, trials and batch sizes, one process.

    python tools/bench_warp.py --kicks scenarios/placement_mjx.toml --batch 256 1024 4096 --json out.json
    python tools/bench_warp.py --batch 3 --duration 0.2 --raw-steps 20      # a CPU smoke run (walking)

Per batch size B and engine ("mjx": MjxBackend, impl="jax"; "warp": WarpBackend, MuJoCo
Warp through MJX's impl="warp"; --engines picks and orders them), on one device:
- compile: tracing, lowering and XLA compile of the closed loop (backends/mjx_loop.py) in
  this process, against a fresh persistent compilation cache (or --cache DIR);
- warm-up (warp, once per process, before its first batch): a 5-tick run of the smallest
  batch, which builds (or loads from Warp's kernel cache, ~/.cache/warp) MuJoCo Warp's
  kernels for the device and captures the first CUDA graphs; its compile and run seconds
  are reported apart, so the timed runs below are steady state;
- run: B full trials as the runner runs them (kickbench.batch_kicks' placements and rest
  rule, early stop), trials/s, device steps/s (every lane, frozen ones included, up to the
  stop) and trial steps/s (each trial's own steps), best of --repeats;
- raw: jit(vmap(scan(mjx.step))) of the same engine from the same initial states with
  zero controls, --raw-steps steps, and closed loop / raw;
- (--mjwarp-raw) raw steps of the mujoco-warp release itself, one mujoco_warp.step captured as
  a CUDA graph and replayed (its testspeed method), beside MJX's copy through the FFI: what a
  host loop over the release could reach at best;
- the trials themselves: ball distance mean / SD, contacts, falls, and (two engines) a
  two-sample KS test between the engines' distances on the same placements.
Then the ratio warp / mjx of trials/s and steps/s at every B. `--json FILE` writes every
number, rewritten after each measurement. tools/bench_mjx.py has the rest (warm compile in
a second process, sharding, CPU MuJoCo).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bench_mjx as bm  # noqa: E402  (Work, compile and run helpers, the same trials)

ENGINES = ("mjx", "warp")


def _args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--batch", type=int, nargs="+", default=[256, 1024, 4096])
    p.add_argument("--engines", nargs="+", default=list(ENGINES), choices=ENGINES)
    p.add_argument("--duration", type=float, default=4.0, help="walking trial length, s (kicks: the scenario's timeout)")
    p.add_argument("--kicks", default=None, metavar="SCENARIO",
                   help="full kick trials of the scenario's first max_impulse case (as tools/bench_mjx.py)")
    p.add_argument("--raw-steps", type=int, default=2000, help="physics steps per raw mjx.step run (0: skip)")
    p.add_argument("--repeats", type=int, default=1, help="timed repetitions (best is reported)")
    p.add_argument("--no-warmup", action="store_true", help="skip warp's warm-up run")
    p.add_argument("--mjwarp-raw", action="store_true",
                   help="also time raw steps of the mujoco-warp release (mujoco_warp.step captured as a CUDA graph, "
                        "zero controls, the same model and initial states), when that package is installed")
    p.add_argument("--determinism", action="store_true",
                   help="at the first batch size, run each engine twice and say whether the trials came out "
                        "bit-identical (MuJoCo Warp assembles contacts and constraint rows with atomics on a GPU)")
    p.add_argument("--graph-mode", nargs="+", default=["auto"],
                   help="WarpBackend graph_mode; with several, the next is tried when warp's warm-up fails")
    p.add_argument("--cache", default=None, help="persistent compilation cache folder (default: a fresh temporary one)")
    p.add_argument("--json", default=None, help="also write the numbers to this file")
    for k in ("solver", "iterations", "ls_iterations", "integrator", "chunk_size"):
        p.add_argument("--" + k.replace("_", "-"), default=None, type=int if k in ("iterations", "ls_iterations",
                                                                                 "chunk_size") else str)
    p.set_defaults(feet_only=False, devices=None)
    a = p.parse_args(argv)
    from kickbench.backends.warp_backend import WarpBackend
    bad = [m for m in a.graph_mode if m.strip().lower() not in WarpBackend.GRAPH_MODES]
    if bad:
        p.error(f"--graph-mode {' '.join(bad)}: each must be one of {', '.join(WarpBackend.GRAPH_MODES)}")
    return a


def _backend(a, engine: str, graph_mode: str | None = None):
    from kickbench.backends.mjx_backend import MjxBackend
    if engine == "warp":
        from kickbench.backends.warp_backend import WarpBackend
        be = WarpBackend(bm._options(a), devices=1, graph_mode=graph_mode or a.graph_mode[0])
    else:
        be = MjxBackend(bm._options(a), devices=1)
    be.build(bm._scene(a))
    return be


def _raw(be, w, steps: int, repeats: int) -> dict:
    qpos, qvel = be.initial_batch_state(w.ctrl, w.plans, w.ball)
    dx0 = be.mjx_model.batch_data(w.n)  # MJX: dx0; warp: the contact pool for w.n worlds
    raw, _ = bm.time_raw(be.raw_step_fn(steps), (be.mx, dx0, qpos, qvel), w.n, steps, repeats, warmup=True)
    return raw


def _mjwarp_raw(be, w, steps: int) -> dict:
    """Raw steps/s of the mujoco-warp release itself (not MJX's copy): its put_model of the
    same compiled MjModel, make_data with the same per-world bounds, the same initial
    states, zero controls, one mujoco_warp.step captured as a CUDA graph (the release's
    testspeed method) and launched `steps` times; on the CPU the step itself."""
    from importlib.metadata import version

    import mujoco_warp as mjw
    import warp as wp
    ncon, nefc = be.mjx_model.warp_sizes
    qpos, qvel = be.initial_batch_state(w.ctrl, w.plans, w.ball)
    dev = "cuda:0" if wp.get_cuda_device_count() else "cpu"
    with wp.ScopedDevice(dev):
        m = mjw.put_model(be.model)
        m.opt.warn_overflow = int(m.opt.warn_overflow) & ~int(mjw.OverflowType.ITERATIONS) \
            & ~int(mjw.OverflowType.LS_ITERATIONS)
        d = mjw.make_data(be.model, nworld=w.n, nconmax=ncon, njmax=nefc)

        def reset():
            wp.copy(d.qpos, wp.array(np.asarray(qpos, np.float32)))
            wp.copy(d.qvel, wp.array(np.asarray(qvel, np.float32)))
            wp.synchronize()
        reset()
        t = time.perf_counter()
        mjw.step(m, d)
        wp.synchronize()
        first = time.perf_counter() - t
        capture = 0.0
        if dev != "cpu":
            t = time.perf_counter()
            with wp.ScopedCapture() as cap:
                mjw.step(m, d)
            graph = cap.graph
            capture = time.perf_counter() - t
            launch = lambda: wp.capture_launch(graph)  # noqa: E731
        else:
            launch = lambda: mjw.step(m, d)  # noqa: E731
        reset()
        t = time.perf_counter()
        for _ in range(steps):
            launch()
        wp.synchronize()
        run = time.perf_counter() - t
        overflow = int(np.bitwise_or.reduce(d.overflow.numpy())) if hasattr(d, "overflow") else None
    return dict(version=version("mujoco-warp"), device=dev, first_step_s=first, capture_s=capture, run_s=run,
                steps_per_s=w.n * steps / run, overflow=overflow)


def _error(ex: BaseException) -> str:
    msg = str(ex).strip()
    return f"{type(ex).__name__}: {msg.splitlines()[-1] if msg else ''}"


def _build(a, engine: str, out: dict, graph_mode: str | None = None):
    """The engine's backend, its settings and build time recorded in out["settings"]."""
    t = time.perf_counter()
    be = _backend(a, engine, graph_mode)
    out["settings"][engine] = dict(be.settings(), build_s=time.perf_counter() - t)
    return be


def _warm_up(a, bes: dict, out: dict, save) -> bool:
    """Warp's warm-up (kernels built or loaded, first graphs captured), trying the graph
    modes of --graph-mode in turn: the first GPU run of this loop is one shot, and a
    failed capture must not cost the call's other measurements. False: every mode failed."""
    w = bm.Work(a, min(a.batch))
    w.duration = 5 * w.ctrl.config.dt
    for i, mode in enumerate(a.graph_mode):
        try:
            if i:
                bes["warp"] = _build(a, "warp", out, mode)
            be = bes["warp"]
            t = time.perf_counter()
            res = be.simulate_batch(w.ctrl, w.plans, w.ball, w.duration, ball_place=w.place, chunk_size=w.n)
        except Exception as ex:  # noqa: BLE001 (recorded, and the next mode tried)
            out.setdefault("warp_failures", []).append(dict(stage="warm-up", graph_mode=mode, error=_error(ex)))
            print(f"warp warm-up with graph_mode={mode} FAILED: {_error(ex)}", flush=True)
            save()
            continue
        out["warmup"] = dict(batch=w.n, ticks=res.n_ticks, compile_s=res.compile_time, run_s=res.run_time,
                             wall_s=time.perf_counter() - t, graph_mode=mode)
        print(f"warp warm-up ({w.n} trials, {res.n_ticks} ticks, graph_mode={mode}): compile {res.compile_time:.1f} s, "
              f"first run {res.run_time:.1f} s (MuJoCo Warp's kernels built or loaded for {be.device}, first graphs "
              f"captured)", flush=True)
        save()
        return True
    return False


def _trials(res) -> dict:
    d = res.ball_distance
    return dict(distance_mean=float(d.mean()), distance_sd=float(d.std(ddof=1)) if len(d) > 1 else 0.0,
                contact=int(res.ball_touch.sum()), fell=int(res.fell.sum()), diverged=int(res.diverged.sum()))


def main(argv=None) -> int:
    a = _args(argv)
    tmp_cache = None
    if a.cache is None:
        tmp_cache = a.cache = tempfile.mkdtemp(prefix="kickbench_jax_")
    os.environ["KICKBENCH_JAX_CACHE"] = a.cache
    try:
        return _bench(a)
    finally:
        if tmp_cache:
            shutil.rmtree(tmp_cache, ignore_errors=True)


def _bench(a) -> int:
    import jax
    import mujoco
    from scipy import stats
    from kickbench.results import git_commit
    commit = git_commit(Path(__file__).resolve().parents[1])  # the GPU machine's copy: KICKBENCH_COMMIT
    out = dict(commit=commit, devices=[str(d) for d in jax.devices()], batches=a.batch, engines=a.engines,
               settings={}, warmup={}, runs=[], raw_steps=a.raw_steps, cache=a.cache)

    def save():
        if a.json:
            with open(a.json, "w") as f:
                json.dump(out, f, indent=2)

    if "warp" in a.engines:  # before MJX imports warp: no banner, no line per kernel module
        try:
            import warp

            from kickbench.backends.warp_backend import quiet_warp
            quiet_warp(warp)
        except ImportError:
            pass
    events = bm.CacheEvents()  # jax's persistent-cache requests and hits
    bes = {e: _build(a, e, out) for e in a.engines}
    dev = bes[a.engines[0]].device
    print(f"kickbench MJX vs MuJoCo Warp: mujoco {mujoco.__version__}, jax {jax.__version__}, kickbench commit "
          f"{commit}", flush=True)
    print(f"device: {dev} ({getattr(dev, 'device_kind', dev.platform)}), jax devices: {jax.devices()}")
    for e, be in bes.items():
        print(f"{e}: {be.engine_version()}; settings {json.dumps(out['settings'][e])}", flush=True)
    w0 = bm.Work(a, 1)
    print(f"trials: {'kicks of ' + a.kicks if a.kicks else 'walking in place'}, horizon {w0.duration:g} s = "
          f"{w0.n_ticks()} control ticks x {bes[a.engines[0]]._decimation(w0.ctrl)} physics steps; raw runs "
          f"{a.raw_steps} steps; compilation cache {a.cache}", flush=True)
    save()

    warmed = a.no_warmup
    for B in a.batch:
        w = bm.Work(a, B)
        chunk = bm._chunk(a, B, 1)
        per = {}
        for e in list(bes):
            if e == "warp" and not warmed:  # after MJX's first batch: a warp failure leaves MJX measured
                warmed = True
                if not _warm_up(a, bes, out, save):
                    print("warp: every graph mode failed its warm-up; MJX goes on alone", flush=True)
                    del bes["warp"]
                    continue
            be = bes[e]
            r = dict(batch=B, engine=e)
            out["runs"].append(r)
            print(f"\n== batch {B}, {e}", flush=True)
            try:
                per[e] = _measure(a, be, e, w, chunk, B, r, events, save)
            except Exception as ex:  # noqa: BLE001 (e.g. out of memory at this batch: recorded, the rest goes on)
                r["error"] = _error(ex)
                print(f"  FAILED: {r['error']}", flush=True)
                save()
        if len(per) == 2:
            x, y = (per[e] for e in a.engines)
            ks = stats.ks_2samp(x.ball_distance, y.ball_distance) if B > 1 else None
            cmp = dict(batch=B, engines=a.engines,
                       trials_per_s_ratio=(y.n_trials / y.run_time) / (x.n_trials / x.run_time),
                       device_steps_per_s_ratio=(y.physics_steps / y.run_time) / (x.physics_steps / x.run_time),
                       same_falls=int((x.fell == y.fell).sum()), ks_stat=None if ks is None else float(ks.statistic),
                       ks_p=None if ks is None else float(ks.pvalue))
            out.setdefault("compare", []).append(cmp)
            print(f"  {a.engines[1]} / {a.engines[0]}: trials/s x{cmp['trials_per_s_ratio']:.2f}, device steps/s "
                  f"x{cmp['device_steps_per_s_ratio']:.2f}; same fall outcome in {cmp['same_falls']}/{B} trials"
                  + ("" if ks is None else f"; ball distances KS {ks.statistic:.3f} (p={ks.pvalue:.3f})"), flush=True)
            save()
    _table(out)
    save()
    return 0


def _measure(a, be, e: str, w, chunk, B: int, r: dict, events, save):
    """One engine at one batch: compile, run (and the run-to-run check), raw steps; into r."""
    mark = events.mark()
    _, secs = be.compile_batch(w.ctrl, chunk, w.n_ticks(), int(w.plans.t0.shape[1]))
    r["compile_s"] = secs
    r["compile_cache"] = events.since(mark)
    print(f"  compile: {secs:.1f} s (persistent cache {'hit' if r['compile_cache']['hits'] else 'miss'})",
          flush=True)
    res = bm._run(be, w, chunk, True, a.repeats)
    if a.determinism and B == a.batch[0]:
        again = bm._run(be, w, chunk, True, 1)
        same, dd = bm._same_trials(res, again, B)
        r["run_to_run"] = dict(identical=same, max_distance_diff=dd)
        print(f"  run to run: {'bit-identical' if same else 'NOT bit-identical'} (max ball distance "
              f"difference {dd:.2e} m)", flush=True)
    s = bm._summary(res, 1)
    s.update(_trials(res))
    r["run"] = s
    print(f"  run: {s['run_s']:.2f} s, {s['trials_per_s']:.1f} trials/s, {bm._fmt(s['device_steps_per_s'])} "
          f"device steps/s, {bm._fmt(s['trial_steps_per_s'])} trial steps/s; ran {s['ticks_run_max']} of "
          f"{s['n_ticks']} ticks; rested {s['rested']}, fell {s['fell']}, diverged {s['diverged']}; "
          f"ball distance {s['distance_mean']:.2f} / {s['distance_sd']:.2f} m, contact {s['contact']}/{B}",
          flush=True)
    save()
    if a.raw_steps > 0:
        try:
            raw = _raw(be, w, a.raw_steps, a.repeats)
        except Exception as ex:  # noqa: BLE001 (the trials above stay measured)
            r["raw_error"] = _error(ex)
            print(f"  raw steps FAILED: {r['raw_error']}", flush=True)
            save()
            return res
        raw["ratio"] = s["device_steps_per_s"] / raw["steps_per_s"]
        r["raw"] = raw
        print(f"  raw mjx.step ({e}): {bm._fmt(raw['steps_per_s'])} steps/s (compile {raw['compile_s']:.1f} s, "
              f"first run {raw['first_run_s']:.2f} s, run {raw['run_s']:.2f} s); closed loop / raw "
              f"{raw['ratio']:.2f}", flush=True)
        save()
        if e == "warp" and a.mjwarp_raw:
            try:
                mr = _mjwarp_raw(be, w, a.raw_steps)
            except Exception as ex:  # the release may refuse what MJX's copy takes
                mr = dict(error=_error(ex))
            r["mjwarp_raw"] = mr
            if "error" in mr:
                print(f"  raw mujoco_warp.step (release): failed: {mr['error']}", flush=True)
            else:
                print(f"  raw mujoco_warp.step (mujoco-warp {mr['version']}, graph of one step x "
                      f"{a.raw_steps}): {bm._fmt(mr['steps_per_s'])} steps/s (first step {mr['first_step_s']:.1f} s, "
                      f"capture {mr['capture_s']:.2f} s, run {mr['run_s']:.2f} s; overflow flags "
                      f"{mr['overflow']}); MJX's copy through the FFI: {raw['steps_per_s'] / mr['steps_per_s']:.2f} "
                      f"of it", flush=True)
            save()
    return res


def _table(out: dict) -> None:
    hdr = (f"{'batch':>6} {'engine':>6} | {'compile s':>9} | {'run s':>7} {'trials/s':>9} {'device steps/s':>14} "
           f"{'trial steps/s':>13} {'ticks':>11} | {'raw steps/s':>12} {'loop/raw':>8} | {'dist m':>11} {'fell':>4}")
    print("\n" + hdr)
    print("-" * len(hdr))
    for r in out["runs"]:
        run = r.get("run")
        if run is None:
            print(f"{r['batch']:>6} {r['engine']:>6} | failed: {r.get('error', 'not measured')}")
            continue
        raw = r.get("raw", {})
        print(f"{r['batch']:>6} {r['engine']:>6} | {r['compile_s']:>9.1f} | {run['run_s']:>7.2f} "
              f"{run['trials_per_s']:>9.1f} {bm._fmt(run['device_steps_per_s']):>14} "
              f"{bm._fmt(run['trial_steps_per_s']):>13} {run['ticks_run_max']:>5}/{run['n_ticks']:<5} | "
              f"{bm._fmt(raw.get('steps_per_s')):>12} {'-' if 'ratio' not in raw else format(raw['ratio'], '.2f'):>8} | "
              f"{run['distance_mean']:>5.2f}/{run['distance_sd']:<5.2f} {run['fell']:>4}")
    for c in out.get("compare", []):
        print(f"batch {c['batch']:>6}: {c['engines'][1]} / {c['engines'][0]} trials/s x{c['trials_per_s_ratio']:.2f}, "
              f"device steps/s x{c['device_steps_per_s_ratio']:.2f}")
    for f in out.get("warp_failures", []):
        print(f"warp {f['stage']} failed with graph_mode={f['graph_mode']}: {f['error']}")
    if out.get("warmup"):
        wu = out["warmup"]
        print(f"warp warm-up: compile {wu['compile_s']:.1f} s + first run {wu['run_s']:.1f} s ({wu['batch']} trials, "
              f"{wu['ticks']} ticks)")


if __name__ == "__main__":
    sys.exit(main())
