"""Ball, turf and leg physics of every installed engine against the description,
and the CPU cost of the chosen timestep: the numbers behind the conformance suite
(tests/test_conformance.py, tests/test_strike.py) in one table.

    python tools/physics_study.py [--out reports/physics]
"""
from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from kickbench import physics_checks as pc  # noqa: E402
from kickbench.backends.registry import backend_info, get_backend  # noqa: E402
from kickbench.core.robot import Scene  # noqa: E402
from kickbench.results import git_commit  # noqa: E402


def engine_row(name: str, scene: Scene) -> dict:
    b = get_backend(name)
    b.build(scene)
    drops = pc.drop_phases(b, 1.0, 20)
    e = [d.restitution for d in drops]
    other = {h: [d.restitution for d in pc.drop_phases(b, h, 5, duration=2.0)] for h in (0.3, 0.5, 1.5)}
    mu, hop = pc.sliding_friction(b)
    inertia = {f"{j}@{p}": pc.effective_inertia(b, j, q) for j in ("r_hip_pitch", "r_knee_pitch")
               for p, q in pc.INERTIA_POSES.items()}
    return dict(engine=name, version=backend_info(name).version, e_min=min(e), e_max=max(e),
                e_by_height={str(h): [min(v), max(v)] for h, v in other.items()},
                contact_ms=1e3 * float(np.mean([d.contact_time for d in drops])), mu_eff=mu, hop_mm=1e3 * hop,
                inertia=inertia)


def timestep_choice(scene: Scene) -> list[dict]:
    """MuJoCo's rebound over 20 impact phases at candidate timesteps (the contact is
    recalibrated for each): the cheapest step that keeps e within +-0.03 is shipped."""
    out = []
    for dt in (0.002, 0.001, 0.0005):
        b = get_backend("mujoco")
        b.build(replace(scene, timestep=dt))
        e1 = [d.restitution for d in pc.drop_phases(b, 1.0, 20)]
        e_slow = [d.restitution for d in pc.drop_phases(b, 0.15, 20, duration=1.0)]
        out.append(dict(timestep=dt, e_1m=[min(e1), max(e1)], e_015m=[min(e_slow), max(e_slow)]))
    return out


class _TimedMujoco:
    """The mujoco module with mj_step timed: how much of a trial's wall time is physics."""

    def __init__(self, mj):
        self._mj, self.seconds, self.steps = mj, 0.0, 0

    def __getattr__(self, name):
        return getattr(self._mj, name)

    def mj_step(self, m, d):
        t0 = time.perf_counter()
        self._mj.mj_step(m, d)
        self.seconds += time.perf_counter() - t0
        self.steps += 1


def kick_cost(timestep: float, trials: int = 4) -> dict:
    """Simulated seconds per wall second of paper_table1 kick trials on MuJoCo, one core
    (`rtf`), and the share of that wall time spent inside mj_step (`physics_share`), the
    same-process baseline: 1 / physics_share is the speed-up that a free controller,
    servo and metrics loop would give at most."""
    from kickbench.kick_trial import run_kick
    from kickbench.runner import trial_seed
    from kickbench.scenario import load
    from kickbench.trials import controller_for, scene_for
    sc = replace(load(Path(__file__).resolve().parents[1] / "scenarios" / "paper_table1.toml"), timestep=timestep)
    b = get_backend("mujoco")
    b.build(scene_for(sc))
    ctrl = controller_for(sc)
    names = [w.name for w in sc.walks] + [k.name for k in sc.kicks]
    run_kick(b, sc, sc.kicks[0], 0, 0, trial_seed(sc, names.index(sc.kicks[0].name), 0, 0), controller=ctrl)  # warm-up
    timed = b._mj = _TimedMujoco(b._mj)
    sim = wall = 0.0
    failed = []
    for kick in sc.kicks:
        for t in range(trials):
            t0 = time.perf_counter()
            row = run_kick(b, sc, kick, 0, t, trial_seed(sc, names.index(kick.name), 0, t), controller=ctrl)
            wall += time.perf_counter() - t0
            sim += row.sim_time_s
            if not row.ok:
                failed.append(row.error)
    b._mj = timed._mj
    return dict(rtf=sim / wall, physics_share=timed.seconds / wall, trials=trials * len(sc.kicks),
                failed=len(failed), first_error=failed[0] if failed else "")


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default="reports/physics")
    args = ap.parse_args()
    scene = Scene()
    ref = {f"{j}@{p}": pc.reference_inertia(scene, j, q) for j in ("r_hip_pitch", "r_knee_pitch")
           for p, q in pc.INERTIA_POSES.items()}
    rows = [engine_row(n, scene) for n in ("mujoco", "pybullet", "dart") if backend_info(n).available]
    choice = timestep_choice(scene) if backend_info("mujoco").available else []
    cost = {str(dt): kick_cost(dt) for dt in (scene.timestep, 2 * scene.timestep)}
    lines = [f"# Engine physics against the description (ball e = {scene.ball.restitution}, mu = {scene.turf.friction}, "
             f"timestep {scene.timestep} s)", "",
             f"- commit `{git_commit()}`; engines: " + ", ".join(f"{r['engine']} {r['version']}" for r in rows), "",
             "| engine | e, 1 m drop, 20 impact phases | e at 0.3 / 0.5 / 1.5 m | contact (ms) | sliding mu_eff | hop (mm) |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        eh = " / ".join(f"{a:.3f}-{b:.3f}" for a, b in r["e_by_height"].values())
        lines.append(f"| {r['engine']} {r['version']} | {r['e_min']:.3f}-{r['e_max']:.3f} | {eh} | {r['contact_ms']:.1f} "
                     f"| {r['mu_eff']:.3f} | {r['hop_mm']:.2f} |")
    lines += ["", "Effective joint inertia (kg m^2; torque / acceleration from rest, free fall) against the "
              "description's 1 / (M^-1)_jj:", "", "| joint @ pose | description | " +
              " | ".join(r["engine"] for r in rows) + " |", "|---|---|" + "---|" * len(rows)]
    for k, v in ref.items():
        lines.append(f"| {k} | {v:.4f} | " + " | ".join(f"{r['inertia'][k]:.4f} ({100 * (r['inertia'][k] / v - 1):+.1f} %)"
                                                      for r in rows) + " |")
    lines += ["", "MuJoCo's rebound at candidate timesteps (contact recalibrated for each; target: within "
              f"{scene.ball.restitution} +- 0.03 at every impact phase):", "",
              "| timestep (s) | e, 1 m drop (4.2 m/s) | e, 0.15 m drop (1.3 m/s) |", "|---|---|---|"]
    lines += [f"| {c['timestep']} | {c['e_1m'][0]:.3f}-{c['e_1m'][1]:.3f} | {c['e_015m'][0]:.3f}-{c['e_015m'][1]:.3f} |"
              for c in choice]
    lines += ["", "MuJoCo kick trials (paper_table1, 4 trials per case, one core, same process):", ""]
    for dt, v in cost.items():
        if v["failed"]:  # a cost of trials that did not run is no cost
            lines.append(f"- timestep {dt} s: {v['failed']} of {v['trials']} trials failed ({v['first_error']}); "
                         "no cost to report")
        else:
            lines.append(f"- timestep {dt} s: {v['rtf']:.1f} x real time; {100 * v['physics_share']:.0f} % of the wall "
                         f"time inside mj_step (physics alone would run at {v['rtf'] / v['physics_share']:.1f} x)")
    text = "\n".join(lines) + "\n"
    print(text)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "physics.md").write_text(text)
    (out / "physics.json").write_text(json.dumps(dict(commit=git_commit(), engines=rows, reference_inertia=ref, timestep_choice=choice,
                                                        kick_rtf=cost), indent=1))


if __name__ == "__main__":
    main()
