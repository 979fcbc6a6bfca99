"""tools/swing_budget.py (issue 10): where the kicking leg's actuator torque goes during the
swing. On MuJoCo, the paper's kick with the knee drive arrives with the shank actuator at its
no-load speed and uses a small share of the impulse its torque-speed line offers; the literal
plan spends most of its short swing on the line."""
from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("mujoco")
pytestmark = pytest.mark.engine("mujoco")
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def budget(load_tool):
    mod = load_tool("swing_budget")
    from kickbench.scenario import load
    sc = load(ROOT / "scenarios" / "paper_table1.toml")
    return {name: mod.budget("mujoco", sc, name, 0) for name in ("max_impulse", "max_impulse_as_written")}


def test_the_line_bounds_what_the_actuators_give(budget):
    for r in budget.values():
        assert not r["fell"] and "error" not in r
        for a in r["actuators"].values():
            assert a["offered"] > 0 and a["impulse"] <= a["offered"] + 1e-9
            assert 0.0 <= a["saturated"] <= 1.0


def test_the_papers_kick_reaches_the_shank_ceiling_without_saturating(budget):
    r = budget["max_impulse"]
    shank, thigh = r["actuators"]["shank_pitch"], r["actuators"]["thigh_pitch"]
    assert 0.9 < abs(shank["rate"]) / shank["no_load"] < 1.1  # the knee drive's target at impact
    assert abs(thigh["rate"]) < abs(shank["rate"])
    assert thigh["impulse"] < 0.2 * thigh["offered"] and thigh["saturated"] < 0.3 and shank["saturated"] < 0.3
    literal = budget["max_impulse_as_written"]
    assert literal["actuators"]["thigh_pitch"]["saturated"] > 0.5 and literal["swing_s"] < 0.5 * r["swing_s"]
    assert literal["foot"] < r["foot"]
