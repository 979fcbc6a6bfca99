"""What one raw mjx.step of the kick scene costs under each setting that could make the GPU
batch faster, measured in one process against the shipped settings (docs/mjx.md, "Why the
15 s target is missed").

    python tools/mjx_step_cost.py --batch 64 --steps 200            # jax's CPU: ratios only
    python tools/mjx_step_cost.py --batch 4096 --steps 1000 --json out.json   # on the GPU

Every variant is the shipped model (core.mjcf.compile_scene through mjx_model.compile_model,
scenarios/placement_mjx.toml's scene) with one change: the pyramidal cone, fewer Newton
iterations, fewer line-search iterations, the CG solver, feet-only floor contacts, and the
2 ms physics step (the same step cost, half the steps per simulated second). Each is timed
as jit(vmap(scan(mjx.step))) from the same initial states, with zero controls (as
bench_mjx.py's raw rate), `--repeats` times, the best kept. Printed per variant: contacts
and constraint rows per world, steps/s, the cost of a simulated second relative to the
shipped setting, and what each setting gives up (the issue that chose the shipped one).
The variants are speed probes: none is a kickbench setting, and their kick results are not
computed here.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bench_mjx as bm  # noqa: E402  (the walking plans of its raw rate)

# (name, what changes, MjxOptions overrides, MjModel.opt edits, physics steps per simulated second
#  relative to the shipped 1 ms step, what it gives up)
VARIANTS = (
    ("shipped", "elliptic cone, Newton 4 + 8 line search, 1 ms, all robot-floor contacts", {}, {}, 1.0, "-"),
    ("pyramidal", "pyramidal cone", {}, {"cone": "pyramidal"}, 1.0,
     "sliding friction 0.5-0.8 mu g instead of Coulomb's ~1.0 (docs/mjx.md, the cone row)"),
    ("newton_2", "Newton 2 iterations", {"iterations": 2}, {}, 1.0, "solver convergence on impact steps"),
    ("newton_1", "Newton 1 iteration", {"iterations": 1}, {}, 1.0, "solver convergence on impact steps"),
    ("ls_4", "4 line-search iterations", {"ls_iterations": 4}, {}, 1.0, "line-search accuracy"),
    ("cg_4", "CG solver, 4 iterations", {"solver": "CG"}, {}, 1.0, "convergence (CG needs more iterations)"),
    ("feet_only", "only the feet touch the floor", {"robot_floor_geoms": "feet"}, {}, 1.0,
     "falls: a falling trunk passes through the floor"),
    ("step_2ms", "2 ms physics step", {}, {"timestep": 0.002}, 0.5,
     "the ball contact's dependence on the impact's step phase (the contact issue's 1 ms fix)"),
    ("2ms_newton_1", "2 ms step and Newton 1 iteration", {"iterations": 1}, {"timestep": 0.002}, 0.5,
     "both of the above: the contact-phase error and convergence on impact steps"),
)


def _args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default=str(ROOT / "scenarios/placement_mjx.toml"), help="its scene is stepped")
    p.add_argument("--batch", type=int, default=64, help="worlds stepped together")
    p.add_argument("--steps", type=int, default=200, help="physics steps per timed run")
    p.add_argument("--repeats", type=int, default=2, help="timed runs per variant (the best is kept)")
    p.add_argument("--variants", nargs="+", default=[v[0] for v in VARIANTS], choices=[v[0] for v in VARIANTS])
    p.add_argument("--json", default=None, help="also write the numbers to this file")
    return p.parse_args(argv)


def variant_model(scene, overrides: dict, opt_edits: dict):
    """The MjModel of `scene` under the shipped MjxOptions with `overrides`, then `opt_edits`
    on its options (cone by name, timestep)."""
    import dataclasses

    import mujoco

    from kickbench.backends.mjx_model import MjxOptions, compile_model
    m, _ = compile_model(scene, dataclasses.replace(MjxOptions(), **overrides))
    for k, v in opt_edits.items():
        if k == "cone":
            v = {"pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL, "elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC}[v]
        setattr(m.opt, k, v)
    return m


def time_raw_steps(m, qpos: np.ndarray, qvel: np.ndarray, steps: int, repeats: int) -> dict:
    """Best-of-`repeats` wall time of `steps` mjx.step of the batch (qpos, qvel), compiled first."""
    import jax
    from mujoco import mjx
    mx = mjx.put_model(m)
    dx0 = mjx.make_data(mx)

    def one(qp, qv):
        d = dx0.replace(qpos=qp, qvel=qv)
        d, _ = jax.lax.scan(lambda d, _: (mjx.step(mx, d), None), d, None, length=steps)
        return d.qpos

    fn = jax.jit(jax.vmap(one))
    t = time.perf_counter()
    exe = fn.lower(qpos, qvel).compile()
    compile_s = time.perf_counter() - t
    best = float("inf")
    for _ in range(max(1, repeats)):
        t = time.perf_counter()
        out = jax.block_until_ready(exe(qpos, qvel))
        best = min(best, time.perf_counter() - t)
    return dict(compile_s=compile_s, run_s=best, steps_per_s=qpos.shape[0] * steps / best,
                finite=bool(np.isfinite(np.asarray(out)).all()),
                ncon=int(dx0._impl.contact.dist.shape[0]), nefc=int(dx0._impl.efc_J.shape[0]))


def main(argv=None) -> int:
    a = _args(argv)
    import jax
    import mujoco

    from kickbench.backends.mjx_backend import MjxBackend
    from kickbench.results import git_commit
    from kickbench.scenario import load
    from kickbench.trials import controller_for, scene_for
    sc = load(a.scenario)
    scene = scene_for(sc)
    be = MjxBackend()
    be.build(scene)
    plans = bm._walk_plans(a.batch)
    qpos, qvel = be.initial_batch_state(controller_for(sc), plans, np.array([3.0, 0.0, 0.11]))
    dtype = np.dtype(be.mjx_model.float_dtype)
    qpos, qvel = np.asarray(qpos, dtype), np.asarray(qvel, dtype)
    dev = jax.devices()[0]
    out = dict(commit=git_commit(ROOT), device=f"{dev} ({getattr(dev, 'device_kind', dev.platform)})",
               jax=jax.__version__, mujoco=mujoco.__version__, batch=a.batch, steps=a.steps, repeats=a.repeats,
               scenario=a.scenario, variants=[])
    print(f"raw mjx.step cost by setting: kickbench {out['commit']}, {out['device']}, jax {jax.__version__}, "
          f"mujoco {mujoco.__version__}; batch {a.batch}, {a.steps} steps, best of {a.repeats}", flush=True)
    base = None
    for name, what, overrides, edits, steps_factor, gives_up in VARIANTS:
        if name not in a.variants:
            continue
        r = time_raw_steps(variant_model(scene, overrides, edits), qpos, qvel, a.steps, a.repeats)
        r.update(name=name, what=what, steps_per_sim_s=steps_factor, gives_up=gives_up)
        if base is None and name == "shipped":
            base = r
        if base is not None:
            r["speed_vs_shipped"] = r["steps_per_s"] / base["steps_per_s"]
            # the cost of a simulated second: fewer steps (2 ms) or cheaper steps
            r["sim_s_cost_vs_shipped"] = steps_factor * base["steps_per_s"] / r["steps_per_s"]
        out["variants"].append(r)
        print(f"  {name:<12} ncon {r['ncon']:>3} nefc {r['nefc']:>4} | {r['steps_per_s']:>12,.0f} steps/s "
              f"(compile {r['compile_s']:.1f} s, run {r['run_s']:.2f} s)"
              + (f" | step x{r['speed_vs_shipped']:.2f}, simulated second costs {r['sim_s_cost_vs_shipped']:.2f}"
                 if base is not None else "") + ("" if r["finite"] else " | NOT FINITE"), flush=True)
        if a.json:
            with open(a.json, "w") as f:
                json.dump(out, f, indent=2)
    print("\nwhat each gives up:")
    for r in out["variants"][1:]:
        print(f"  {r['name']:<12} {r['gives_up']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
