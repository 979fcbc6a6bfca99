"""The warp backend (backends/warp_backend.py: MuJoCo Warp through MJX's FFI, the MJX
closed loop) against the CPU MuJoCo reference (kickbench.sim.simulate, kick_trial.run_kick).

Two parts:

- On Warp's CPU device (CI, when warp-lang is installed; skipped with the reason
  otherwise): the three trials of tests/test_mjx_parity.py (walking in place with the ball
  at rest, with the ball pushed away, and a trunk shoved sideways that falls), cut to
  1.2 s and run as one call of three worlds. MuJoCo Warp on the CPU launches every kernel
  from Python (about 35 ms per physics step whatever the batch, plus ~25 s to build its
  kernels on a fresh cache), so this is the most CI can afford: about a minute.
- On a CUDA GPU (`-m gpu`; skipped without one): kick distributions over random ball
  placements (scenarios/placement_mjx.toml, both kicks, KICKBENCH_WARP_PARITY_N placements,
  default 64), the rows of kickbench.runner.run on "mujoco" and "warp" (the runner's
  batching path, kickbench.batch_kicks, unchanged). Single kicks are not compared trial by
  trial: on CPU MuJoCo alone 1 mm of ball placement moves a kick between 3.0 and 4.5 m
  (docs/mjx.md), so float32 vs float64 and another solver implementation decorrelate the
  trials. The distributions are compared instead: the same falls and misses (up to a few
  trials), ball-distance means within three standard errors of their difference (a 0.3 %
  false alarm rate for equal distributions), and a two-sample Kolmogorov-Smirnov test at
  the 1 % level. `python tests/test_warp_parity.py [N]` runs the same comparison without
  pytest (tools/gpu_run.sh warp).

Tolerances of the CPU part (float32 MuJoCo Warp, Newton, 4 iterations, Euler with explicit
damping, against float64 MuJoCo with 50 iterations): those of tests/test_mjx_parity.py,
whose loop this is: same falls (fall time within 0.1 s), trunk within 3 cm (10 cm fallen),
the pushed ball's distance within 5 % and its top speed within 2 % of the push.
"""
from __future__ import annotations

import math
import os
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
PARITY_N = int(os.environ.get("KICKBENCH_WARP_PARITY_N", "64"))


def warp_missing() -> str | None:
    """Why the warp backend cannot run here (None: it can)."""
    from kickbench.backends.registry import backend_info
    info = backend_info("warp")
    return None if info.available else info.version


def cuda_devices() -> int:
    try:
        import warp
        warp.config.quiet = True
        return int(warp.get_cuda_device_count())
    except Exception:
        return 0


# --------------------------------------------------------------------------- GPU: distributions
def placement_parity(n: int = PARITY_N, jobs: int | None = None) -> dict:
    """Rows of scenarios/placement_mjx.toml with `n` random placements per kick on CPU
    MuJoCo (`jobs` processes) and on the warp backend, and per kick: falls, misses,
    ball-distance mean / SD, the KS test and the checks (`ok`)."""
    from scipy import stats

    from kickbench.runner import run
    from kickbench.scenario import load
    sc = load(REPO / "scenarios" / "placement_mjx.toml")
    sc = replace(sc, placements=replace(sc.placements, count=n))
    jobs = jobs or max(1, min(16, (os.cpu_count() or 2) - 1))
    # CPU MuJoCo first: its worker processes fork before this process starts jax and CUDA
    rows = run(sc, ["mujoco"], 1, jobs, None, progress=False) + run(sc, ["warp"], 1, 1, None, progress=False)
    out = {}
    for k in sc.kicks:
        per = {b: [r for r in rows if r.backend == b and r.case == k.name] for b in ("mujoco", "warp")}
        s = {}
        for b, rs in per.items():
            d = np.array([r.ball_distance_m for r in rs if r.ok])
            s[b] = dict(n=len(rs), errors=sum(not r.ok for r in rs), falls=sum(r.fell for r in rs),
                        missed=sum(not r.contact for r in rs), mean=float(d.mean()), sd=float(d.std(ddof=1)), d=d)
        a, w = s["mujoco"], s["warp"]
        se = math.sqrt(a["sd"] ** 2 / len(a["d"]) + w["sd"] ** 2 / len(w["d"]))
        ks = stats.ks_2samp(a["d"], w["d"])
        slack = max(3, round(0.1 * n))
        checks = dict(no_errors=a["errors"] == 0 and w["errors"] == 0,
                      falls=abs(a["falls"] - w["falls"]) <= slack, missed=abs(a["missed"] - w["missed"]) <= slack,
                      mean=abs(a["mean"] - w["mean"]) <= 3 * se, ks=ks.pvalue >= 0.01)
        out[k.name] = dict(cpu={x: v for x, v in a.items() if x != "d"}, warp={x: v for x, v in w.items() if x != "d"},
                           mean_diff=w["mean"] - a["mean"], se=se, ks_stat=float(ks.statistic),
                           ks_p=float(ks.pvalue), checks=checks, ok=all(checks.values()))
    return out


def print_parity(res: dict) -> None:
    for name, r in res.items():
        c, w = r["cpu"], r["warp"]
        print(f"{name}: CPU MuJoCo {c['mean']:.2f} / {c['sd']:.2f} m (falls {c['falls']}, missed {c['missed']}, "
              f"errors {c['errors']}) | warp {w['mean']:.2f} / {w['sd']:.2f} m (falls {w['falls']}, missed "
              f"{w['missed']}, errors {w['errors']}) | mean diff {r['mean_diff']:+.3f} m (3 SE {3 * r['se']:.3f}), "
              f"KS {r['ks_stat']:.3f} p={r['ks_p']:.3f} | {'PASS' if r['ok'] else 'FAIL'} "
              f"{[k for k, v in r['checks'].items() if not v] or ''}")


if __name__ == "__main__":  # tools/gpu_run.sh warp: the GPU comparison without pytest
    why = warp_missing()
    if why:
        print(f"warp backend unavailable: {why}")
        sys.exit(2)
    res = placement_parity(int(sys.argv[1]) if len(sys.argv) > 1 else PARITY_N)
    print_parity(res)
    sys.exit(0 if all(r["ok"] for r in res.values()) else 1)


import pytest  # noqa: E402

pytestmark = pytest.mark.engine("warp")

DURATION = 1.2  # s
PAD = 10
# (walking steps, first swing, ball position, initial ball velocity, initial trunk velocity): test_mjx_parity's
TRIALS = [
    (4, 0, (1.0, 0.3, 0.11), (0.0, 0.0, 0.0), None),  # walk in place, ball at rest
    (5, 1, (1.0, -0.3, 0.11), (2.0, 0.5, 0.0), None),  # walk in place, ball pushed away
    (4, 0, (1.0, 0.0, 0.11), (0.0, 0.0, 0.0), (0.0, 2.5, 0.0)),  # trunk shoved sideways: falls
]


def test_registered_with_its_extra():
    """Listed whether or not warp is installed; unavailable, it names the extra to install."""
    from kickbench.backends.registry import BUILTIN, backend_info, list_backends
    assert "warp" in BUILTIN and "warp" in [b.name for b in list_backends()]
    info = backend_info("warp")
    assert info.extra == "warp"
    if not info.available:
        assert "kickbench[warp]" in info.version, info.version


def test_a_warp_lang_other_than_the_one_mjx_pins_is_refused(monkeypatch):
    """mujoco-mjx's MuJoCo Warp is built against one warp-lang (its [warp] extra's pin); another
    fails inside the loop (1.20.1 under mujoco-mjx 3.17), so the backend names both instead."""
    warp = pytest.importorskip("warp")
    pytest.importorskip("mujoco.mjx")
    from kickbench.backends.warp_backend import WarpBackend, mjx_warp_pin
    pin = mjx_warp_pin()
    assert pin is not None and warp.__version__ == pin  # what the test extra installs
    monkeypatch.setattr(warp, "__version__", "0.0.1")
    with pytest.raises(ImportError, match=rf"warp-lang 0\.0\.1 is installed.*warp-lang {pin}"):
        WarpBackend.engine_version()


@pytest.fixture(scope="module")
def runs():
    why = warp_missing()
    if why:
        pytest.skip(f"warp backend unavailable: {why}")
    import jax

    from kickbench import sim
    from kickbench.backends.mjx_backend import stack_plans
    from kickbench.backends.mujoco_backend import MujocoBackend
    from kickbench.backends.warp_backend import WarpBackend
    from kickbench.core.controller import Controller
    from kickbench.core.gait import plan_steps
    from kickbench.core.robot import Scene

    class Pushed(MujocoBackend):
        ball_vel = None
        base_linvel = None

        def reset(self, state):
            super().reset(replace(state, ball_vel=self.ball_vel, base_linvel=self.base_linvel))

    scene, ctrl = Scene(), Controller()
    plans = [plan_steps(n, first_swing=s, pad_to=PAD) for n, s, *_ in TRIALS]
    cpu = []
    for plan, (_, _, bpos, bvel, tvel) in zip(plans, TRIALS):
        be = Pushed()
        be.build(scene)
        be.ball_vel = np.asarray(bvel, float)
        be.base_linvel = None if tvel is None else np.asarray(tvel, float)
        cpu.append(sim.simulate(be, ctrl, plan, DURATION, ball_pos=bpos))
    wb = WarpBackend(device=jax.devices("cpu")[0])
    wb.build(scene)
    res = wb.simulate_batch(ctrl, stack_plans(plans), np.array([t[2] for t in TRIALS]), DURATION,
                            ball_vel=np.array([t[3] for t in TRIALS]),
                            base_linvel=np.array([t[4] or (0.0, 0.0, 0.0) for t in TRIALS]), record_every=10)
    print("\nwarp settings:", res.settings)
    print(f"warp compile {res.compile_time:.1f} s, run {res.run_time:.2f} s ({res.n_trials} trials, one call)")
    for i, c in enumerate(cpu):
        dc = np.linalg.norm(c.final.ball_pos[:2] - c.start.ball_pos[:2])
        print(f"trial {i}: fell cpu={c.fell} ({c.fall_time}) warp={bool(res.fell[i])} ({res.fall_time[i]:.3f}) | "
              f"trunk |d|={100 * np.linalg.norm(res.trunk_final[i] - c.final.base_pos):.2f} cm | "
              f"ball dist cpu={dc:.4f} warp={res.ball_distance[i]:.4f} m")
    return cpu, res


def test_runs_warp_on_the_cpu_in_float32(runs):
    _, res = runs
    s = res.settings
    assert s["impl"] == "warp" and s["dtype"] == "float32" and "warp-lang" in s["engine"]
    assert s["device"].startswith("cpu") or "Cpu" in s["device"]
    assert not res.diverged.any()
    assert res.n_ticks == round(DURATION / 0.01) and res.decimation == 10


def test_same_fall_outcome(runs):
    cpu, res = runs
    assert [c.error for c in cpu] == [None] * len(cpu)
    assert [bool(f) for f in res.fell] == [c.fell for c in cpu]
    assert cpu[2].fell, "the shoved trial is meant to fall"
    for i, c in enumerate(cpu):
        if c.fell:
            assert abs(res.fall_time[i] - c.fall_time) < 0.1
            assert abs(res.sim_time[i] - c.fall_time) < 0.1


def test_trunk_final_position(runs):
    cpu, res = runs
    for i, c in enumerate(cpu):
        np.testing.assert_allclose(res.trunk_start[i], c.start.base_pos, atol=1e-5)
        assert np.linalg.norm(res.trunk_final[i] - c.final.base_pos) < (0.03 if not c.fell else 0.10), i


def test_ball_roll_distance(runs):
    cpu, res = runs
    d_cpu = np.array([np.linalg.norm(c.final.ball_pos[:2] - c.start.ball_pos[:2]) for c in cpu])
    assert d_cpu[0] < 0.01 and res.ball_distance[0] < 0.01
    assert d_cpu[1] > 1.0
    assert abs(res.ball_distance[1] - d_cpu[1]) < 0.05 * d_cpu[1]
    assert res.ball_max_speed[1] == pytest.approx(np.hypot(2.0, 0.5), rel=0.02)
    assert not res.ball_touch.any() and not res.ball_placed.any()
    assert (res.kick["ball_contacts"] == 0).all()
    np.testing.assert_allclose(res.ball_traj[1, -1], res.ball_final[1], atol=1e-5)


@pytest.mark.gpu
def test_kick_distributions_match_cpu_on_a_gpu():
    why = warp_missing()
    if why:
        pytest.skip(f"warp backend unavailable: {why}")
    if not cuda_devices():
        pytest.skip("no CUDA GPU: the kick distributions need one (MuJoCo Warp on the CPU: ~35 ms a step)")
    res = placement_parity()
    print_parity(res)
    for name, r in res.items():
        assert r["ok"], (name, r["checks"])
