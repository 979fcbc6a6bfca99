"""How much of the cross-engine gap is the ball contact's duration? PyBullet's
ball contact made compliant (a spring-damper of a chosen contact time, through
Bullet's per-body contactStiffness / contactDamping, restitution 0 so that the
damper sets the bounce) against shipped PyBullet (a hard, one-step impact) and
MuJoCo (the ball's soft ~9 ms contact), on the same paper_table1 trials.

An experiment, not a shipped model: the shipped PyBullet ball stays rigid.

    python tools/contact_compliance.py [--trials 10] [--contact-ms 9] [--damping-scale 0.15] [--out DIR]

The spring-damper is k = m (pi / T)^2 (1 + (ln e / pi)^2), c = s 2 zeta sqrt(k m) with
zeta from e = 0.6; Bullet maps (k, c) to ERP / CFM, which dissipates more than the
ideal damper, so the damping scale s is chosen from the printed drop test (s = 0.15
gives e 0.55-0.61 at an 8 ms contact).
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


def compliant_pybullet(contact_s: float, damping_scale: float, restitution: float):
    """A PyBullet backend whose ball contact is a spring-damper of duration `contact_s`."""
    import pybullet as p

    from kickbench.backends.pybullet_backend import PybulletBackend

    class CompliantBall(PybulletBackend):
        def build(self, scene):
            super().build(scene)
            m = scene.ball.mass
            ln_e = math.log(restitution)
            self.k = m * (math.pi / contact_s) ** 2 * (1.0 + (ln_e / math.pi) ** 2)
            zeta = -ln_e / math.sqrt(math.pi ** 2 + ln_e ** 2)
            self.c = damping_scale * 2.0 * zeta * math.sqrt(self.k * m)
            p.changeDynamics(self.ball_id, -1, restitution=0.0, contactStiffness=self.k, contactDamping=self.c,
                             physicsClientId=self._client)

    return CompliantBall()


def distances(be, sc, ctrl, trials: int) -> dict:
    names = [w.name for w in sc.walks] + [k.name for k in sc.kicks]
    out = {}
    for kick in sc.kicks:
        rows = [run_kick(be, sc, kick, 0, t, trial_seed(sc, names.index(kick.name), 0, t), controller=ctrl)
                for t in range(trials)]
        d = [r.ball_distance_m for r in rows]
        out[kick.name] = dict(mean=float(np.mean(d)), sd=float(np.std(d, ddof=1)) if len(d) > 1 else 0.0,
                              falls=sum(r.fell for r in rows), errors=sum(not r.ok for r in rows),
                              foot=float(np.nanmean([r.foot_speed_at_contact_mps for r in rows])),
                              spin=float(np.nanmean([r.ball_spin_ratio_after_contact for r in rows])))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper_table1.toml"))
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--contact-ms", type=float, default=9.0)
    ap.add_argument("--damping-scale", type=float, default=0.15)
    ap.add_argument("--out", default=None, help="write contact_compliance.md / .json here")
    args = ap.parse_args(argv)
    sc = load(args.scenario)
    scene, ctrl = scene_for(sc), controller_for(sc)
    engines = {}
    soft = compliant_pybullet(args.contact_ms / 1e3, args.damping_scale, scene.ball.restitution)
    soft.build(scene)
    drops = pc.drop_phases(soft, 1.0, 10)
    drop = dict(e=[min(d.restitution for d in drops), max(d.restitution for d in drops)],
                contact_ms=1e3 * float(np.mean([d.contact_time for d in drops])), k=soft.k, c=soft.c)
    t0 = time.perf_counter()
    engines["pybullet, compliant ball"] = distances(soft, sc, ctrl, args.trials)
    for name in ("pybullet", "mujoco"):
        if backend_info(name).available:
            b = get_backend(name)
            b.build(scene)
            engines[name] = distances(b, sc, ctrl, args.trials)
    cases = [k.name for k in sc.kicks]
    lines = [f"# Ball-contact duration against the cross-engine gap (`{Path(args.scenario).name}`, "
             f"{args.trials} trials per case, the same seeds on every row)", "",
             f"- commit `{git_commit()}`; engines: " + ", ".join(f"{n} {backend_info(n).version}" for n in ("pybullet", "mujoco")
                                                          if backend_info(n).available), "",
             f"PyBullet's ball made compliant: k = {drop['k']:.0f} N/m, c = {drop['c']:.1f} N s/m (target "
             f"{args.contact_ms:g} ms, damping scale {args.damping_scale:g}); a 1 m drop over 10 impact phases gives "
             f"e = {drop['e'][0]:.3f}-{drop['e'][1]:.3f} and a {drop['contact_ms']:.1f} ms contact (shipped PyBullet: "
             "e = 0.599-0.603 in one step; MuJoCo: 0.584-0.609 over ~9 ms).", "",
             "| engine | " + " | ".join(cases) + " | paper's kick / waveform |", "|---|" + "---|" * (len(cases) + 1)]
    for name, res in engines.items():
        cells = [f"{res[c]['mean']:.2f} / {res[c]['sd']:.2f}" + (f" ({res[c]['falls']} falls)" if res[c]["falls"] else "")
                 for c in cases]
        ratio = res["max_impulse"]["mean"] / res["waveform"]["mean"] if {"max_impulse", "waveform"} <= set(res) else math.nan
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {ratio:.2f} |")
    lines += ["", "Foot speed at contact (m/s) / spin ratio after the first contact:", "",
              "| engine | " + " | ".join(cases) + " |", "|---|" + "---|" * len(cases)]
    for name, res in engines.items():
        lines.append(f"| {name} | " + " | ".join(f"{res[c]['foot']:.2f} / {res[c]['spin']:+.2f}" for c in cases) + " |")
    lines += ["", f"Wall time of the trials: {time.perf_counter() - t0:.0f} s."]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "contact_compliance.md").write_text(text)
        (out / "contact_compliance.json").write_text(json.dumps(dict(commit=git_commit(), drop=drop, engines=engines, args=vars(args)), indent=1))


if __name__ == "__main__":
    main()
