"""Malformed scenarios get one clear message naming the file, the key, the value
and what is allowed; nothing is run or written."""
from pathlib import Path

import pytest

from kickbench.cli import main
from kickbench.scenario import ScenarioError, load

GOOD = """
[scenario]
name = "t"
trials = 2
[placement]
kind = "fixed"
x_b = 0.2
[[kick]]
name = "mi"
approach = "max_impulse"
"""


def _write(tmp_path, text):
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


def test_good_scenario_parses(tmp_path):
    sc = load(_write(tmp_path, GOOD))
    assert sc.trials == 2 and sc.kicks[0].approach == "max_impulse" and sc.placements.n == 1


@pytest.mark.parametrize("edit, key, allowed", [
    (("[scenario]", "[scenario]\ncolour = 'red'"), "colour", "allowed keys"),  # unknown key
    (('trials = 2', 'trials = "two"'), "scenario.trials", "an integer"),  # wrong type
    (('trials = 2', 'trials = 0'), "scenario.trials", "from 1"),  # out of range
    (('x_b = 0.2', 'x_b = 0.05'), "placement.x_b", "0.12 m"),  # ball inside the foot
    (('[placement]', '[ball]\nradius = 0.0\n[placement]'), "ball.radius", "0.03 to 0.3"),  # radius <= 0
    (('approach = "max_impulse"', 'approach = "max_impulse"\nomega_k = 5.0'), "kick[0].omega_k", "no-load speed"),
    (('approach = "max_impulse"', 'approach = "lob"'), "kick[0].approach", "max_impulse"),
    (('kind = "fixed"', 'kind = "spiral"'), "placement.kind", "grid"),
    (('[scenario]', '[scenario]\nbackends = ["havok"]'), "scenario.backends", "mujoco"),
])
def test_malformed_scenarios(tmp_path, edit, key, allowed):
    text = GOOD.replace(*edit, 1)
    assert text != GOOD
    p = _write(tmp_path, text)
    with pytest.raises(ScenarioError) as e:
        load(p)
    msg = str(e.value)
    assert str(p) in msg and key in msg and allowed in msg, msg


def test_swing_beyond_joint_limit_message_names_the_angle(tmp_path):
    p = _write(tmp_path, GOOD.replace('approach = "max_impulse"', 'approach = "max_impulse"\ntheta_ext = 0.6')
               .replace("x_b = 0.2", "x_b = 0.6"))
    with pytest.raises(ScenarioError, match=r"theta_post = \d\.\d\d rad") as e:
        load(p)
    assert str(p) in str(e.value) and "kick[0].theta_ext" in str(e.value) and "hip pitch" in str(e.value)


def test_not_toml_and_missing_file(tmp_path):
    p = _write(tmp_path, "[scenario\nname=")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load(p)
    with pytest.raises(ScenarioError, match="no such scenario file"):
        load(tmp_path / "missing.toml")


def test_cli_exits_nonzero_and_writes_nothing(tmp_path, capsys):
    p = _write(tmp_path, GOOD.replace("trials = 2", "trials = -1"))
    out = tmp_path / "out"
    assert main(["run", str(p), "--out", str(out)]) == 2
    assert "scenario.trials" in capsys.readouterr().err
    assert not out.exists()


def test_shipped_scenarios_are_valid():
    root = Path(__file__).resolve().parents[1] / "scenarios"
    files = sorted(root.glob("*.toml"))
    assert len(files) >= 5
    for f in files:
        load(f)
