"""What the speed relaxations of tools/mjx_step_cost.py do to the kicks themselves: the same
kick trials (same seeds, same placements) on MJX under the shipped settings and under each
relaxation, and per kick case the distances and falls against the shipped ones (docs/mjx.md,
"Why the 15 s target is missed").

    python tools/mjx_accuracy_cost.py --trials 16 --json reports/mjx_accuracy_cost/cpu.json

mjx_step_cost.py says what each setting saves per simulated second; this says what it costs
in the result a user reads, so the two together price the 15 s target. Each probe is the
shipped MjxOptions with one change (Newton 1 or 2 iterations, CG, 4 line-search iterations,
feet-only floor contacts, feet-only with 4 line-search iterations; and Newton 8 iterations, the
check that the shipped 4 have converged), or the 2 ms physics step (the scenario's timestep, so
the controller's decimation follows: 5 physics steps per tick), or both. The scenario loader
refuses a step above 1 ms (kickbench.scenario.TIMESTEP_MAX): here it is set on the loaded
scenario on purpose, as a probe, never as a kickbench setting. The pyramidal cone is left out:
its cost is already measured (sliding friction, docs/mjx.md's cone row).

Per probe and case: N, mean / SD of the ball distance, falls, misses (no ball contact), the
difference of means against the shipped setting with its standard error (Welch), and the
paired differences (same trial, same placement) as median absolute and largest. Trials end
when their ball rests after the walk, or at --timeout s, as Table I on MJX does.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from mjx_step_cost import PROBES as SPEED_PROBES  # noqa: E402  (one list of probes for both tools)
from mjx_step_cost import Probe  # noqa: E402

# the speed probes whose change a kick trial can carry: MjxOptions, or the physics step (the
# scenario's timestep, so the controller's decimation follows); the cone edit is left out.
# newton_8 is no speed probe but the check on the shipped budget: if doubling the iterations
# moves the kicks, 4 has not converged either.
PROBES = tuple(p for p in SPEED_PROBES if set(p.opt) <= {"timestep"}) + (
    Probe("newton_8", "Newton 8 iterations", {"iterations": 8}, {}, 1.0,
          "nothing (it costs more): whether the shipped 4 iterations have converged"),)


def probe_timestep(probe, sc) -> float:
    return float(probe.opt.get("timestep", sc.timestep))


def _args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default=str(ROOT / "scenarios/paper_table1.toml"), help="its kick cases are run")
    p.add_argument("--trials", type=int, default=16, help="trials per kick case (the same seeds for every probe)")
    p.add_argument("--placements", type=int, default=None,
                   help="only the scenario's first N ball placements (placement_mjx has 1024)")
    p.add_argument("--timeout", type=float, default=16.0, help="a trial ends at rest after the walk, or here (s)")
    p.add_argument("--variants", nargs="+", default=[v.name for v in PROBES[1:]], choices=[v.name for v in PROBES[1:]],
                   help="the probes to run (the shipped settings always run first: the comparisons' base)")
    p.add_argument("--json", default=None,
                   help="also write every number and every trial here, and the text beside it (.txt)")
    p.add_argument("--render", default=None, metavar="JSON", help="print the text of an earlier run's JSON, and stop")
    return p.parse_args(argv)


def probe_scenario(sc, probe, timeout: float):
    """`sc` with the probe's physics step and the kick trials' end time."""
    return dataclasses.replace(sc, timestep=probe_timestep(probe, sc),
                               kick_gait=dataclasses.replace(sc.kick_gait, timeout_s=timeout))


def run_probe(sc, probe, trials: int, timeout: float, placements: int | None = None) -> tuple[dict, float]:
    """{case: [(distance, fell, touched, error)] in cell order} of the scenario's kick cells on MJX
    under the probe, and the wall time."""
    from kickbench.backends.mjx_backend import MjxBackend
    from kickbench.backends.mjx_model import MjxOptions
    from kickbench.batch_kicks import run_kick_cells
    from kickbench.runner import cells_for
    from kickbench.trials import scene_for
    psc = probe_scenario(sc, probe, timeout)
    be = MjxBackend(dataclasses.replace(MjxOptions(), **probe.options))
    be.build(scene_for(psc))
    cells = [c for c in cells_for(psc, ["mjx"], trials) if c.case in {k.name for k in psc.kicks}
             and (placements is None or c.placement < placements)]
    t0 = time.perf_counter()
    out: dict[str, list] = {}
    for row in run_kick_cells(be, psc, cells):
        # a trial that errs (diverged) has no distance: it drops out of the means, counted in errors
        out.setdefault(row.case, []).append(
            (math.nan if row.error else float(row.ball_distance_m), bool(row.fell), bool(row.contact), row.error))
    return out, time.perf_counter() - t0


def compare(base: list, probe: list) -> dict:
    """The probe's trials of one case against the shipped ones (the same cells, in order)."""
    d0 = np.array([r[0] for r in base])
    d1 = np.array([r[0] for r in probe])
    ok = np.isfinite(d0) & np.isfinite(d1)
    n = int(ok.sum())
    se = math.sqrt((np.var(d0[ok], ddof=1) + np.var(d1[ok], ddof=1)) / n) if n > 1 else math.nan
    paired = np.abs(d1[ok] - d0[ok])
    diff = float(d1[ok].mean() - d0[ok].mean()) if ok.any() else math.nan
    m0 = float(d0[ok].mean()) if ok.any() else math.nan
    fin = d1[np.isfinite(d1)]
    return dict(n=len(probe), mean=float(fin.mean()) if fin.size else math.nan,
                sd=float(fin.std(ddof=1)) if fin.size > 1 else math.nan,
                falls=sum(r[1] for r in probe), misses=sum(not r[2] for r in probe if not r[3]),
                errors=sum(bool(r[3]) for r in probe), first_error=next((r[3] for r in probe if r[3]), ""),
                diff_of_means=diff, se=se,
                z=diff / se if se and se > 0 else math.nan,
                rel_diff=diff / m0 if m0 else math.nan,
                paired_median_abs=float(np.median(paired)) if ok.any() else math.nan,
                paired_max_abs=float(paired.max()) if ok.any() else math.nan)


def header(out: dict) -> str:
    n = out.get("placements")
    return (f"kick results by MJX setting: kickbench {out['commit']}, {out['device']}, jax {out['jax']}, "
            f"mujoco {out['mujoco']}; {out['scenario']}, {out['trials']} trials per kick case and placement"
            f"{'' if n is None else f' (the first {n} placements)'}, trials end at rest or {out['timeout_s']:g} s")


def probe_lines(rec: dict) -> list[str]:
    """The printed lines of one probe's record."""
    if "error" in rec:
        return [f"  {rec['name']:<12} FAILED: {rec['error'].splitlines()[0][:200]}"]
    lines = [f"  {rec['name']:<12} ({rec['wall_s']:.0f} s)"]
    for c, r in rec["cases"].items():
        line = (f"    {c:<24} {r['mean']:.2f} / {r['sd']:.2f} m, falls {r['falls']}/{r['n']}, "
                f"misses {r['misses']}, errors {r['errors']}")
        if rec["name"] != "shipped" and r["errors"] < r["n"]:
            line += (f" | vs shipped {r['diff_of_means']:+.3f} m ({100 * r['rel_diff']:+.1f} %, "
                     f"{r['z']:+.1f} SE); paired |d| median {r['paired_median_abs']:.3f}, max "
                     f"{r['paired_max_abs']:.3f} m")
        lines.append(line)
        if r["first_error"]:
            lines.append(f"      first error: {r['first_error'][:200]}")
    return lines


def render(out: dict) -> str:
    """The whole text of a run's JSON, its comparisons recomputed from the stored trials."""
    base = None
    lines = [header(out)]
    for rec in out["probes"]:
        if "trials" in rec:
            base = base or rec["trials"]
            rec = dict(rec, cases={c: compare(base[c], t) for c, t in rec["trials"].items()})
        lines += probe_lines(rec)
    lines += ["", "what each gives up:"]
    lines += [f"  {rec['name']:<12} {rec['gives_up']}" for rec in out["probes"] if rec["name"] != "shipped"]
    return "\n".join(lines)


def main(argv=None) -> int:
    a = _args(argv)
    if a.render:
        print(render(json.loads(Path(a.render).read_text())))
        return 0
    import jax
    import mujoco

    from kickbench.results import git_commit
    from kickbench.scenario import load
    sc = load(a.scenario)
    dev = jax.devices()[0]
    out = dict(commit=git_commit(ROOT),
               device=f"{dev} ({getattr(dev, 'device_kind', dev.platform)})", jax=jax.__version__,
               mujoco=mujoco.__version__, scenario=os.path.relpath(a.scenario, ROOT), trials=a.trials,
               placements=a.placements, timeout_s=a.timeout, probes=[])
    print(header(out), flush=True)
    base = None
    for p in (v for v in PROBES if v.name == "shipped" or v.name in a.variants):
        try:
            rows, wall = run_probe(sc, p, a.trials, a.timeout, a.placements)
        except Exception as e:  # a probe that fails is recorded; the others still run
            rec = dict(p._asdict(), error=f"{type(e).__name__}: {e}")
        else:
            base = base or rows
            rec = dict(p._asdict(), timestep=probe_timestep(p, sc), wall_s=wall, trials=rows,
                       cases={c: compare(base[c], rows[c]) for c in rows})
        out["probes"].append(rec)
        print("\n".join(probe_lines(rec)), flush=True)
        if a.json:  # after every probe: a run cut short keeps what it measured
            Path(a.json).parent.mkdir(parents=True, exist_ok=True)
            Path(a.json).write_text(json.dumps(out, indent=2))
            Path(a.json).with_suffix(".txt").write_text(render(out) + "\n")
        if base is None:  # the shipped settings failed: nothing to compare the probes with
            break
    print("\n" + render(out).split("\n\n", 1)[1])  # what each gives up
    return 0 if base is not None else 1


if __name__ == "__main__":
    raise SystemExit(main())
