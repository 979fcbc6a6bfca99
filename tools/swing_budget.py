"""Where the kicking leg's actuator torque goes during the swing (issue 10): for each
maximum-impulse case and the waveform of paper_table1, one trial per engine, every physics
step from the kick's single support to the first foot-ball contact is recorded, and for the
thigh and shank actuators (adult135_pk's hip pitch and hip pitch + knee) it reports:

- their rates at contact, against the no-load speed;
- the impulse they gave along the swing, int tau dt, against the impulse their torque-speed
  line offered at the speeds they ran (int tau_max(v) dt, forward), and the share of the
  swing they spent on the line (saturated);
- the net hip-pitch torque (thigh + shank: A^T), which swings the leg, and the knee's (the
  shank actuator's alone);
- optionally (--feedforward) the same trials with NimbRo's velocity feed-forward (the servo's
  D term on qd_ref - qd: core.servo's qd_ref, the reference's rate between control ticks).

    python tools/swing_budget.py [--engines mujoco] [--trials 1] [--feedforward 3] [--out reports/swing_budget]

Writes swing_budget.md and swing_budget.json in --out.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import foot_speed_decomposition as fsd  # noqa: E402

from kickbench.backends.registry import backend_info, get_backend  # noqa: E402
from kickbench.core.servo import servo_params  # noqa: E402
from kickbench.kick_trial import run_kick  # noqa: E402
from kickbench.results import git_commit  # noqa: E402
from kickbench.scenario import load  # noqa: E402
from kickbench.seeds import trial_seed  # noqa: E402
from kickbench.trials import controller_for, scene_for  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CASES = ("waveform", "max_impulse", "max_impulse_as_written", "max_impulse_tuned")
SAT_TOL = 1e-6  # N m


def _case(sc, name):
    index = [k.name for k in sc.kicks].index(name)
    return sc.kicks[index], len(sc.walks) + index


def budget(engine: str, sc, name: str, trial: int) -> dict:
    """One trial's swing (foot_speed_decomposition's recorded trial): actuator rates at
    contact, impulse given and offered, saturation."""
    kick, _ = _case(sc, name)
    r = fsd.run_trial(engine, sc, kick, trial, keep_steps=True)
    out = dict(engine=engine, case=name, trial=trial, distance=r["distance"], foot=r["foot_speed_row"],
               fell=bool(r["fell"]))
    if "error" in r:
        out["error"] = r["error"]
        return out
    su = r["_setup"][0]
    servo = servo_params(controller_for(sc).robot)
    names = list(servo.names)
    p = "l" if su.side == 0 else "r"
    swing = [s for s in r["_steps"] if r["t_single"] <= s.obs.t <= r["t_contact"] + 1e-9]
    dt = sc.timestep
    acts = {}
    for lab in ("thigh_pitch", "shank_pitch"):
        a = names.index(f"{p}_{lab}")
        tau = np.array([s.tau_a[a] for s in swing])
        # forward is negative: the line's most forward torque at each step's speed is `lo`
        fwd = np.array([s.lo[a] for s in swing])
        sat = np.mean([abs(s.tau_a[a] - s.lo[a]) < SAT_TOL for s in swing])
        acts[lab] = dict(rate=float(swing[-1].thd[a]), no_load=float(servo.no_load[a]), impulse=float(-tau.sum() * dt),
                         offered=float(-fwd.sum() * dt), saturated=float(sat), mean_tau=float(-tau.mean()))
    th, sh = (names.index(f"{p}_{lab}") for lab in ("thigh_pitch", "shank_pitch"))
    hip = np.array([s.tau_a[th] + s.tau_a[sh] for s in swing])  # A^T: both actuators turn with the hip pitch
    out.update(actuators=acts, swing_s=len(swing) * dt, hip_mean=float(-hip.mean()),
               hip_impulse=float(-hip.sum() * dt), knee_mean=float(-np.mean([s.tau_a[sh] for s in swing])))
    return out


def feedforward_backend(engine: str):
    """`engine`'s backend feeding the servo the reference's rate between control ticks (qd_ref)."""
    cls = type(get_backend(engine))

    class FeedForward(cls):
        def reset(self, state):
            super().reset(state)
            self._prev = None

        def run_servo(self, q_ref, servo, n_steps, qd_ref=None, tau_ff=None):
            q_ref = np.asarray(q_ref, float)
            if self._prev is not None:
                qd_ref = (q_ref - self._prev) / (n_steps * self.timestep)
            self._prev = q_ref.copy()
            super().run_servo(q_ref, servo, n_steps, qd_ref, tau_ff)

    return FeedForward()


def feedforward(engine: str, sc, name: str, trials: int) -> dict:
    kick, case_index = _case(sc, name)
    ctrl = controller_for(sc)
    res = {}
    for label, be in (("off", get_backend(engine)), ("on", feedforward_backend(engine))):
        be.build(scene_for(sc))
        rows = [run_kick(be, sc, kick, 0, t, trial_seed(sc, case_index, 0, t), controller=ctrl) for t in range(trials)]
        res[label] = dict(distance=float(np.mean([r.ball_distance_m for r in rows])),
                          foot=float(np.mean([r.foot_speed_at_contact_mps for r in rows])),
                          falls=int(sum(r.fell for r in rows)))
    return res


def write_report(results, ff, out: Path, args, wall: float, commit: str) -> None:
    lines = ["# Where the kicking leg's actuator torque goes during the swing", "",
             f"`tools/swing_budget.py`, scenario `{Path(args.scenario).name}`, commit {commit[:7]}, "
             f"{args.trials} trial(s) per case and engine, {wall:.0f} s. From the kick step's single support to "
             "the first foot-ball contact, every physics step. Forward torque and impulse are positive; "
             "`offered` is what the actuator's torque-speed line allowed at the speeds it ran.", "",
             "| engine | case | trial | distance (m) | foot at contact (m/s) | swing (s) | thigh rate / no-load | "
             "shank rate / no-load | thigh impulse given / offered (N m s) | shank given / offered | "
             "thigh / shank on the line | net hip torque (N m, mean) | knee torque (N m, mean) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        if "error" in r:
            lines.append(f"| {r['engine']} | {r['case']} | {r['trial']} | {r['distance']:.2f} | - | - | {r['error']} |"
                         " | | | | | |")
            continue
        a, b = r["actuators"]["thigh_pitch"], r["actuators"]["shank_pitch"]
        lines.append(
            f"| {r['engine']} | {r['case']} | {r['trial']} | {r['distance']:.2f} | {r['foot']:.2f} | {r['swing_s']:.3f} | "
            f"{abs(a['rate']) / a['no_load']:.2f} | {abs(b['rate']) / b['no_load']:.2f} | "
            f"{a['impulse']:.2f} / {a['offered']:.2f} | {b['impulse']:.2f} / {b['offered']:.2f} | "
            f"{a['saturated']:.2f} / {b['saturated']:.2f} | {r['hip_mean']:.1f} | {r['knee_mean']:.1f} |")
    if ff:
        lines += ["", "## NimbRo's velocity feed-forward", "",
                  f"The same cases with the servo's D term on qd_ref - qd (qd_ref the reference's rate between "
                  f"control ticks), {args.feedforward} trials each on the scenario's seeds, MuJoCo:", "",
                  "| case | distance off / on (m) | foot at contact off / on (m/s) | falls off / on |", "|---|---|---|---|"]
        for name, v in ff.items():
            lines.append(f"| {name} | {v['off']['distance']:.2f} / {v['on']['distance']:.2f} | "
                         f"{v['off']['foot']:.2f} / {v['on']['foot']:.2f} | {v['off']['falls']} / {v['on']['falls']} |")
    (out / "swing_budget.md").write_text("\n".join(lines) + "\n")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper_table1.toml"))
    ap.add_argument("--engines", default="mujoco")
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--trials", type=int, default=1)
    ap.add_argument("--feedforward", type=int, default=0, help="trials per case with and without feed-forward (MuJoCo)")
    ap.add_argument("--out", default=str(ROOT / "reports" / "swing_budget"))  # make run replaces reports/paper_table1
    args = ap.parse_args(argv)
    sc = load(args.scenario)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results = []
    for name in args.cases.split(","):
        for e in args.engines.split(","):
            for trial in range(args.trials):
                r = budget(e, sc, name, trial)
                results.append(r)
                print(f"{name:24s} {e:9s} trial {trial}: distance {r['distance']:.2f} m, foot {r['foot']:.2f} m/s",
                      flush=True)
    ff = {}
    if args.feedforward:
        for name in args.cases.split(","):
            ff[name] = feedforward("mujoco", sc, name, args.feedforward)
            print(f"{name:24s} feed-forward off / on: {ff[name]['off']['distance']:.2f} / {ff[name]['on']['distance']:.2f} m",
                  flush=True)
    wall = time.perf_counter() - t0
    commit = git_commit()
    write_report(results, ff, out, args, wall, commit)
    (out / "swing_budget.json").write_text(json.dumps(dict(
        results=results, feedforward=ff, wall_s=wall, commit=commit, scenario=args.scenario,
        engines={e: backend_info(e).version for e in args.engines.split(",")}), default=float, indent=1))
    print(f"wrote {out / 'swing_budget.md'} ({wall:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
