"""The omnidirectional study tools run against the current trial (issue 16):
tools/omni_decompose.py (the strike point's velocity split into the joints' and the
trunk's share) and tools/omni_stance.py (the kick against the stance width)."""
from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("mujoco")
pytestmark = pytest.mark.engine("mujoco")
SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "omnidirectional.toml"


def test_decompose_splits_the_strike_velocity_into_joints_and_trunk(load_tool):
    rows = load_tool("omni_decompose").run("omni@90", 1, False, str(SCENARIO))
    (r,) = rows
    assert not r["fell"] and r["contact"] == 1.0 and r["dist"] > 0.3
    assert r["joints"] + r["trunk"] == pytest.approx(r["total"], abs=1e-9)
    assert 0.5 < r["joints"] < 2.0  # the leg's own share along the target (m/s), about the planned 1.16
    assert abs(r["err"]) < 10.0


def test_a_wider_stance_gives_the_sideways_swing_room(load_tool):
    st = load_tool("omni_stance")
    narrow, wide = st.plan_at(0.10, 90, SCENARIO), st.plan_at(0.13, 90, SCENARIO)
    assert narrow["limited_by"] == "clearance" and narrow["theta_pre"] == pytest.approx(-0.020, abs=2e-3)
    assert wide["theta_pre"] < 3 * narrow["theta_pre"] and wide["omega_k"] > narrow["omega_k"] * 1.05
    assert st.plan_at(0.13, 0, SCENARIO)["omega_k"] == pytest.approx(st.plan_at(0.10, 0, SCENARIO)["omega_k"], rel=0.01)


def test_stance_summary_ratios(load_tool):
    st = load_tool("omni_stance")
    rows = [dict(foot_y=fy, direction=d, trial=i, ok=True, error="", fell=False, dist=dist, err=2.0, gap=0.01,
                 foot_contact=1.0, ball=1.0, contact=True)
            for fy, d, dist in ((0.10, 0, 4.0), (0.10, 90, 1.0), (0.13, 0, 5.0), (0.13, 90, 2.0)) for i in range(2)]
    plans = {(fy, d): dict(omega_k=2.0, alpha_k=10.0, t_k=1.0, theta_pre=-0.1, limited_by="clearance", planned_foot=1.0)
             for fy in (0.10, 0.13) for d in (0, 90)}
    s = {(x["foot_y"], x["direction"]): x for x in st.summarise(rows, plans, 0.10)}
    assert s[(0.13, 90)]["of_forward"] == pytest.approx(0.4) and s[(0.13, 90)]["of_scenario_forward"] == pytest.approx(0.5)
    assert s[(0.10, 90)]["of_forward"] == pytest.approx(0.25) and s[(0.10, 90)]["dist_sd"] == 0.0


def test_balance_variants_keep_the_scenarios_cases_and_seeds(load_tool):
    """tools/omni_balance.py varies the parsed scenario: the shipped variant (arms on, 0.075 s at
    90 deg) is the shipped scenario, and every variant keeps its case order (the seeds)."""
    import dataclasses

    from kickbench.results import content_hash
    from kickbench.scenario import load
    bal = load_tool("omni_balance")
    sc = load(SCENARIO)
    assert content_hash(dataclasses.asdict(bal.variant(sc, 90, True, "0.075"))) == \
        content_hash(dataclasses.asdict(sc))
    v = bal.variant(sc, 90, False, "centre")
    assert [k.name for k in v.kicks] == [k.name for k in sc.kicks]
    by = {k.name: k for k in v.kicks}
    assert not any(k.arm_swing for k in v.kicks) and by["omni@90"].wait_s is None
    w = {k.name: k for k in bal.variant(sc, 90, True, "0.1").kicks}
    assert w["omni@90"].wait_s == 0.1 and w["omni@60"].wait_s is None and w["omni@60"].arm_swing
    assert not w["turn@90"].arm_swing and w["turn@90"] == {k.name: k for k in sc.kicks}["turn@90"]
