"""How much of the cross-engine gap is the ball contact's duration? The shipped
compliant ball contact of PyBullet and DART (core.robot.stepped_ball_contact: a
~10 ms spring) against the rigid one-step contact PyBullet shipped before (a
restitution coefficient, contactStiffness 1 / contactDamping 1e6, only touching
contacts) and MuJoCo (the ball's soft ~9 ms contact), on the same paper_table1
trials.

    python tools/contact_compliance.py [--trials 10] [--engines pybullet dart mujoco] [--no-rigid] [--out DIR]

Each engine's drop test (1 m, 10 impact phases) is printed beside its distances.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from kickbench import physics_checks as pc  # noqa: E402
from kickbench.backends.registry import backend_info, get_backend  # noqa: E402
from kickbench.kick_trial import run_kick  # noqa: E402
from kickbench.results import git_commit  # noqa: E402
from kickbench.runner import trial_seed  # noqa: E402
from kickbench.scenario import load  # noqa: E402
from kickbench.trials import controller_for, scene_for  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def rigid_pybullet():
    """PyBullet with the ball contact it shipped before the compliant one: one impulse with the
    restitution coefficient (feet, shanks, ball floor and striker restitution 1, the ball's e, so
    the products are e), stiffness 1 / damping 1e6 (no ERP, no CFM) and touching contacts only."""
    import pybullet as p

    from kickbench.backends.pybullet_backend import PybulletBackend

    class RigidBall(PybulletBackend):
        def build(self, scene):
            super().build(scene)
            c = self._client
            p.changeDynamics(self.ball_id, -1, restitution=scene.ball.restitution, contactStiffness=1.0,
                             contactDamping=1e6, contactProcessingThreshold=0.0, physicsClientId=c)
            p.changeDynamics(self.ball_floor_id, -1, restitution=1.0, physicsClientId=c)
            for name in ("l_foot", "r_foot", "l_shank", "r_shank"):
                p.changeDynamics(self.robot_id, self._links[name], restitution=1.0, physicsClientId=c)
            if self.striker_id is not None:
                p.changeDynamics(self.striker_id, -1, restitution=1.0, physicsClientId=c)

    return RigidBall()


def distances(be, sc, ctrl, trials: int) -> dict:
    names = [w.name for w in sc.walks] + [k.name for k in sc.kicks]
    out = {}
    for kick in sc.kicks:
        t0 = time.process_time()
        rows = [run_kick(be, sc, kick, 0, t, trial_seed(sc, names.index(kick.name), 0, t), controller=ctrl)
                for t in range(trials)]
        d = [r.ball_distance_m for r in rows]
        out[kick.name] = dict(mean=float(np.mean(d)), sd=float(np.std(d, ddof=1)) if len(d) > 1 else 0.0,
                              falls=sum(r.fell for r in rows), errors=sum(not r.ok for r in rows),
                              foot=float(np.nanmean([r.foot_speed_at_contact_mps for r in rows])),
                              spin=float(np.nanmean([r.ball_spin_ratio_after_contact for r in rows])),
                              cpu_per_trial=(time.process_time() - t0) / trials)
    return out


def drop_summary(be) -> dict:
    drops = pc.drop_phases(be, 1.0, 10)
    return dict(e=[min(d.restitution for d in drops), max(d.restitution for d in drops)],
                contact_ms=1e3 * float(np.mean([d.contact_time for d in drops])))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper_table1.toml"))
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--engines", nargs="+", default=["pybullet", "dart", "mujoco"])
    ap.add_argument("--no-rigid", action="store_true", help="skip the rigid PyBullet contact")
    ap.add_argument("--out", default=None, help="write contact_compliance.md / .json here")
    args = ap.parse_args(argv)
    sc = load(args.scenario)
    scene, ctrl = scene_for(sc), controller_for(sc)
    backends = {}
    for name in args.engines:
        if backend_info(name).available:
            backends[name] = get_backend(name)
    if not args.no_rigid and backend_info("pybullet").available:
        backends["pybullet, rigid ball (before)"] = rigid_pybullet()
    engines, drops = {}, {}
    t0 = time.perf_counter()
    for name, b in backends.items():
        b.build(scene)
        drops[name] = drop_summary(b)
        engines[name] = distances(b, sc, ctrl, args.trials)
    cases = [k.name for k in sc.kicks]
    versions = ", ".join(f"{n} {backend_info(n).version}" for n in ("mujoco", "pybullet", "dart") if backend_info(n).available)
    lines = [f"# Ball-contact duration against the cross-engine gap (`{Path(args.scenario).name}`, "
             f"{args.trials} trials per case, the same seeds on every row)", "",
             f"- commit `{git_commit()}`; engines: {versions}", "",
             "PyBullet and DART: the shipped compliant ball contact (core.robot.stepped_ball_contact). "
             "The rigid row is the one-step contact PyBullet shipped before.", "",
             "| engine | " + " | ".join(cases) + " | paper's kick / waveform | drop e (1 m, 10 phases) | contact (ms) |",
             "|---|" + "---|" * (len(cases) + 3)]
    for name, res in engines.items():
        cells = [f"{res[c]['mean']:.2f} / {res[c]['sd']:.2f}" + (f" ({res[c]['falls']} falls)" if res[c]["falls"] else "")
                 for c in cases]
        ratio = res["max_impulse"]["mean"] / res["waveform"]["mean"] if {"max_impulse", "waveform"} <= set(res) else math.nan
        dr = drops[name]
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {ratio:.2f} | {dr['e'][0]:.3f}-{dr['e'][1]:.3f} | "
                     f"{dr['contact_ms']:.1f} |")
    compliant = [n for n in engines if n in ("mujoco", "pybullet", "dart")]
    if len(compliant) > 1:
        lines += ["", "Each compliant engine's mean against the mean of " + ", ".join(compliant) + ":", "",
                  "| case | mean (m) | " + " | ".join(compliant) + " |", "|---|---|" + "---|" * len(compliant)]
        for c in cases:
            mean = float(np.mean([engines[n][c]["mean"] for n in compliant]))
            lines.append(f"| {c} | {mean:.2f} | " + " | ".join(
                f"{100.0 * (engines[n][c]['mean'] / mean - 1.0):+.1f} %" for n in compliant) + " |")
    lines += ["", "Foot speed at contact (m/s) / spin ratio after the first contact:", "",
              "| engine | " + " | ".join(cases) + " |", "|---|" + "---|" * len(cases)]
    for name, res in engines.items():
        lines.append(f"| {name} | " + " | ".join(f"{res[c]['foot']:.2f} / {res[c]['spin']:+.2f}" for c in cases) + " |")
    lines += ["", "CPU time per trial (s, one process): " + ", ".join(
        f"{n} {np.mean([engines[n][c]['cpu_per_trial'] for c in cases]):.2f}" for n in engines)
        + f"; wall time of the whole run {time.perf_counter() - t0:.0f} s."]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "contact_compliance.md").write_text(text)
        (out / "contact_compliance.json").write_text(json.dumps(
            dict(commit=git_commit(), drops=drops, engines=engines, args=vars(args)), indent=1))


if __name__ == "__main__":
    main()
