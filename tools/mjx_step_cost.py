"""What one raw mjx.step of the kick scene costs under each setting that could make the GPU
batch faster, measured in one process against the shipped settings (docs/mjx.md, "Why the
15 s target is missed").

    python tools/mjx_step_cost.py --batch 64 --steps 200            # jax's CPU: ratios only
    python tools/mjx_step_cost.py --batch 4096 --steps 1000 --json out.json   # on the GPU

Every variant is the shipped model (core.mjcf.compile_scene through mjx_model.compile_model,
scenarios/placement_mjx.toml's scene) with one change: the pyramidal cone, fewer Newton
iterations, fewer line-search iterations, the CG solver, feet-only floor contacts, the 2 ms
physics step (the same step cost, half the steps per simulated second), and last the 2 ms
step with one Newton iteration together. Each is timed as bench_mjx.py's raw rate is
(MjxBackend.raw_step_fn, bench_mjx.time_raw: zero controls, the same initial states),
`--repeats` times, the best kept. Printed per variant: contacts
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
from pathlib import Path
from typing import NamedTuple

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bench_mjx as bm  # noqa: E402  (the walking plans and the timing of its raw rate)

class Probe(NamedTuple):
    name: str
    what: str  # what changes
    options: dict  # MjxOptions overrides
    opt: dict  # MjModel.opt edits (cone by name, timestep)
    steps_per_sim_s: float  # physics steps per simulated second, relative to the shipped 1 ms step
    gives_up: str  # and the issue that chose the shipped setting


PROBES = (
    Probe("shipped", "elliptic cone, Newton 4 + 8 line search, 1 ms, all robot-floor contacts", {}, {}, 1.0, "-"),
    Probe("pyramidal", "pyramidal cone", {}, {"cone": "pyramidal"}, 1.0,
          "sliding friction 0.5-0.8 mu g instead of Coulomb's ~1.0 (docs/mjx.md, the cone row)"),
    Probe("newton_2", "Newton 2 iterations", {"iterations": 2}, {}, 1.0, "solver convergence on impact steps"),
    Probe("newton_1", "Newton 1 iteration", {"iterations": 1}, {}, 1.0, "solver convergence on impact steps"),
    Probe("ls_4", "4 line-search iterations", {"ls_iterations": 4}, {}, 1.0, "line-search accuracy"),
    Probe("cg_4", "CG solver, 4 iterations", {"solver": "CG"}, {}, 1.0, "convergence (CG needs more iterations)"),
    Probe("feet_only", "only the feet touch the floor", {"robot_floor_geoms": "feet"}, {}, 1.0,
          "falls: a falling trunk passes through the floor"),
    Probe("step_2ms", "2 ms physics step", {}, {"timestep": 0.002}, 0.5,
          "the ball contact's dependence on the impact's step phase (the contact issue's 1 ms fix)"),
    Probe("2ms_newton_1", "2 ms step and Newton 1 iteration", {"iterations": 1}, {"timestep": 0.002}, 0.5,
          "both of the above: the contact-phase error and convergence on impact steps"),
    Probe("feet_ls_4", "feet-only floor contacts and 4 line-search iterations",
          {"robot_floor_geoms": "feet", "ls_iterations": 4}, {}, 1.0,
          "the two that kept the kicks within a few % (tools/mjx_accuracy_cost.py): falls and line-search accuracy"),
)


def _args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default=str(ROOT / "scenarios/placement_mjx.toml"), help="its scene is stepped")
    p.add_argument("--batch", type=int, default=64, help="worlds stepped together")
    p.add_argument("--steps", type=int, default=200, help="physics steps per timed run")
    p.add_argument("--repeats", type=int, default=2, help="timed runs per variant (the best is kept)")
    p.add_argument("--variants", nargs="+", default=[v.name for v in PROBES], choices=[v.name for v in PROBES],
                   help="the probes to time (the shipped settings always run first: the ratios' base)")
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


def time_raw_steps(raw_step_fn, m, qpos: np.ndarray, qvel: np.ndarray, steps: int, repeats: int) -> dict:
    """bench_mjx.time_raw of `raw_step_fn` (MjxBackend.raw_step_fn(steps)) on the model m put for
    MJX, from (qpos, qvel), with its contacts and constraint rows per world."""
    from mujoco import mjx
    mx = mjx.put_model(m)
    dx0 = mjx.make_data(mx)
    r, out = bm.time_raw(raw_step_fn, (mx, dx0, qpos, qvel), qpos.shape[0], steps, repeats)
    return dict(r, finite=bool(np.isfinite(np.asarray(out)).all()),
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
    raw_step_fn = be.raw_step_fn(a.steps)  # one jitted program; each probe's model is its argument
    base = None
    for p in (v for v in PROBES if v.name == "shipped" or v.name in a.variants):
        r = time_raw_steps(raw_step_fn, variant_model(scene, p.options, p.opt), qpos, qvel, a.steps, a.repeats)
        r.update(p._asdict())
        base = base or r
        r["speed_vs_shipped"] = r["steps_per_s"] / base["steps_per_s"]
        # the cost of a simulated second: fewer steps (2 ms) or cheaper steps
        r["sim_s_cost_vs_shipped"] = p.steps_per_sim_s * base["steps_per_s"] / r["steps_per_s"]
        out["variants"].append(r)
        print(f"  {p.name:<12} ncon {r['ncon']:>3} nefc {r['nefc']:>4} | {r['steps_per_s']:>12,.0f} steps/s "
              f"(compile {r['compile_s']:.1f} s, run {r['run_s']:.2f} s) | step x{r['speed_vs_shipped']:.2f}, "
              f"simulated second costs {r['sim_s_cost_vs_shipped']:.2f}" + ("" if r["finite"] else " | NOT FINITE"),
              flush=True)
        if a.json:
            with open(a.json, "w") as f:
                json.dump(out, f, indent=2)
    print("\nwhat each gives up:")
    for r in out["variants"][1:]:
        print(f"  {r['name']:<12} {r['gives_up']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
