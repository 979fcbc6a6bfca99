"""The sideways kick's balance (docs/kicks.md, "The arms against the roll reaction"): the arms'
counter-swing profile, the controller's arm targets, the scenario keys and the content hash,
and on MuJoCo the measured effect of the arms and the side strike's early start."""
from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import numpy as np
import pytest

from kickbench.core import kicks
from kickbench.core.controller import ARM_RANGE_MARGIN, Obs
from kickbench.core.robot import ADULT135, JOINT_NAMES
from kickbench.kick_trial import arm_swing_amplitude, setup_kick
from kickbench.results import content_hash
from kickbench.scenario import ScenarioError, load, parse
from kickbench.trials import controller_for

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "omnidirectional.toml"
BASE = {"scenario": {"name": "s"}, "robot": {"name": "adult135_pk"}, "placement": {"kind": "fixed", "x_b": 0.2}}
MI = {"name": "k", "approach": "max_impulse", "plan": "robot"}
L_ROLL, R_ROLL = JOINT_NAMES.index("l_shoulder_roll"), JOINT_NAMES.index("r_shoulder_roll")


def _sc(*kick_tables):
    return parse({**BASE, "kick": list(kick_tables)}, "s.toml")


def _plan(name: str, sc=None):
    sc = sc or load(SCENARIO)
    kick = next(k for k in sc.kicks if k.name == name)
    ctrl = controller_for(sc)
    su = setup_kick(sc, kick, ctrl, 0, 7)
    return sc, kick, ctrl, su


def test_the_profile_rises_over_the_prepare_holds_and_returns_to_zero():
    _, _, _, su = _plan("omni@90")
    p = su.plan.kick_param[su.kick_step]
    amp = p[kicks.ARM_SWING]
    assert amp == pytest.approx(0.5 * math.pi)  # right leg, 90 deg: a quarter turn towards the left
    start, rise = p[0], p[1] + p[2]
    hold_end = start + rise + p[3] + p[4] + p[5]
    t_k = float(sum(p[1:10]))
    assert kicks.arm_swing(np, p, float(start) - 1e-3) == 0.0
    assert kicks.arm_swing(np, p, float(start + 0.5 * rise)) == pytest.approx(0.5 * amp)
    for tau in np.linspace(start + rise, hold_end, 5):
        assert kicks.arm_swing(np, p, float(tau)) == pytest.approx(amp)
    assert kicks.arm_swing(np, p, float(start + t_k) + 1e-9) == pytest.approx(0.0, abs=1e-12)
    # the planned impact falls inside the hold: the arms are up while the leg accelerates
    assert start + rise <= start + su.mi.t_impact <= hold_end
    flat = np.array(p)
    flat[kicks.ARM_SWING] = 0.0
    assert all(kicks.arm_swing(np, flat, float(t)) == 0.0 for t in np.linspace(0.0, su.step_duration, 50))


def test_the_amplitude_goes_with_the_sideways_share_and_turns_against_the_leg():
    assert arm_swing_amplitude("right", 0.0) == 0.0
    assert arm_swing_amplitude("right", math.radians(90)) == pytest.approx(0.5 * math.pi)
    assert arm_swing_amplitude("left", math.radians(90)) == pytest.approx(-0.5 * math.pi)
    assert arm_swing_amplitude("right", math.radians(30)) == pytest.approx(0.25 * math.pi)


def test_the_controller_turns_both_arms_within_their_range_and_only_in_the_kick():
    sc, kick, ctrl, su = _plan("omni@90")
    plan = su.plan
    st = ctrl.init_state(np, plan)
    obs = Obs(np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3))
    pose = ctrl.arm_q
    lo = {i: ADULT135.joint(JOINT_NAMES[i]).lower + ARM_RANGE_MARGIN for i in (L_ROLL, R_ROLL)}
    hi = {i: ADULT135.joint(JOINT_NAMES[i]).upper - ARM_RANGE_MARGIN for i in (L_ROLL, R_ROLL)}
    most = {L_ROLL: 0.0, R_ROLL: 0.0}
    outside_kick = 0.0
    for _ in range(int(plan.t0[-1] / ctrl.config.dt)):
        st, q, info = ctrl.step(np, plan, st, obs)
        for i in (L_ROLL, R_ROLL):
            assert lo[i] - 1e-12 <= q[i] <= hi[i] + 1e-12
            most[i] = max(most[i], q[i] - pose[i])
        if int(info["step"]) != su.kick_step:
            outside_kick = max(outside_kick, abs(q[L_ROLL] - pose[L_ROLL]), abs(q[R_ROLL] - pose[R_ROLL]))
    assert outside_kick == 0.0
    # the stance side's arm rises to its range (1.4 rad), the kicking side's turns in to its own (0.4)
    assert most[L_ROLL] == pytest.approx(hi[L_ROLL] - pose[L_ROLL]) and most[L_ROLL] > 1.3
    assert most[R_ROLL] == pytest.approx(hi[R_ROLL] - pose[R_ROLL]) and 0.3 < most[R_ROLL] < 0.5


def test_jax_gives_the_numpy_arm_targets():
    jax = pytest.importorskip("jax")
    jnp = jax.numpy
    _, _, ctrl, su = _plan("omni@90")
    plan = su.plan
    rng = np.random.default_rng(5)
    with jax.enable_x64(True):
        step = jax.jit(lambda p, s, o: ctrl.step(jnp, p, s, o)[:2])
        jplan = jax.tree.map(jnp.asarray, plan)
        s_np = ctrl.init_state(np, plan)
        s_jx = jax.tree.map(jnp.asarray, s_np)
        worst, moved = 0.0, 0.0
        for _ in range(int(plan.t0[su.kick_step + 1] / ctrl.config.dt)):
            quat = np.array([1.0, *rng.normal(0.0, 0.02, 3)])
            obs = Obs(quat / np.linalg.norm(quat), rng.normal(0.0, 0.2, 3))
            s_np, q_np, _ = ctrl.step(np, plan, s_np, obs)
            s_jx, q_jx = step(jplan, s_jx, Obs(jnp.asarray(obs.quat), jnp.asarray(obs.gyro)))
            worst = max(worst, float(np.abs(np.asarray(q_jx) - q_np).max()))
            moved = max(moved, abs(q_np[L_ROLL] - ctrl.arm_q[L_ROLL]))
    assert moved > 1.3 and worst < 1e-9


def test_the_keys_are_validated():
    assert _sc(dict(MI, direction_deg=[0, 90], arm_swing=True)).kicks[1].arm_swing
    assert _sc(dict(MI, direction_deg=90, wait_s=0.05)).kicks[0].wait_s == 0.05
    assert _sc(dict(MI, direction_deg=90)).kicks[0].wait_s is None
    for bad, key, says in [
        (dict(MI, arm_swing=True), "arm_swing", "a direction_deg > 0"),
        (dict(MI, direction_deg=[0, 90], wait_s=0.05), "wait_s", "every direction_deg > 0"),
        (dict(MI, direction_deg=90, wait_s=1.5), "wait_s", "a wait from 0 to 1 s"),
        (dict(MI, direction_deg=90, arm_swing="yes"), "arm_swing", "true or false"),
        ({"name": "k", "approach": "waveform", "direction_deg": 90, "arm_swing": True}, "arm_swing",
         "approach = 'max_impulse', plan = 'robot', aim = 'swing'"),
        (dict(MI, direction_deg=90, aim="turn", arm_swing=True), "arm_swing", "aim = 'swing'"),
    ]:
        with pytest.raises(ScenarioError, match=rf"s.toml: key 'kick\[0\].{key}'.*{re.escape(says)}"):
            _sc(bad)


def test_the_new_keys_at_their_defaults_keep_a_scenario_hash():
    sc = _sc(dict(MI, direction_deg=90))
    h = content_hash(dataclasses.asdict(sc))
    plain = dataclasses.asdict(sc)
    plain["kicks"] = [{f: v for f, v in kick.items() if f not in ("arm_swing", "wait_s")} for kick in plain["kicks"]]
    assert content_hash(plain) == h  # the hash a scenario had before the two fields existed
    k = sc.kicks[0]
    assert content_hash(dataclasses.asdict(dataclasses.replace(sc, kicks=(dataclasses.replace(k, arm_swing=True),)))) != h
    assert content_hash(dataclasses.asdict(dataclasses.replace(sc, kicks=(dataclasses.replace(k, wait_s=0.0),)))) != h


def test_on_mujoco_the_arms_and_the_early_start_lengthen_the_sideways_kick():
    """Two trials of omni@90 as shipped (the arms, the Prepare 0.075 s into the single support)
    and with neither (the impact-centring wait, the arms still): measured 2.04 against 1.11 m
    over 10 trials (docs/kicks.md); here at least 1.3 times as far, no fall, the feet apart."""
    pytest.importorskip("mujoco")
    from kickbench.backends.mujoco_backend import MujocoBackend
    from kickbench.kick_trial import run_kick
    from kickbench.trials import scene_for
    sc = load(SCENARIO)
    shipped = next(k for k in sc.kicks if k.name == "omni@90")
    assert shipped.arm_swing and shipped.wait_s == 0.075
    plain = dataclasses.replace(shipped, arm_swing=False, wait_s=None)
    be = MujocoBackend()
    be.build(scene_for(sc))
    dist = {}
    for kick in (shipped, plain):
        rows = [run_kick(be, sc, kick, 0, i, 4000 + i) for i in range(2)]
        assert all(r.ok and r.contact and not r.fell and r.min_feet_gap_m > 0.0 for r in rows)
        dist[kick.arm_swing] = float(np.mean([r.ball_distance_m for r in rows]))
    assert dist[True] > 1.3 * dist[False], dist
