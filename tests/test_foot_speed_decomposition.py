"""tools/foot_speed_decomposition.py: the foot-tip velocity at the first foot-ball contact,
decomposed into the trunk's linear and angular motion and each kicking-leg joint's
qd_j * dtip/dq_j, adds up to the measured tip velocity (one MuJoCo trial of paper_table1)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def fsd(load_tool):
    return load_tool("foot_speed_decomposition")


def test_decomposition_sums_to_the_measured_tip_velocity(fsd):
    pytest.importorskip("mujoco")
    from kickbench.scenario import load
    sc = load(ROOT / "scenarios" / "paper_table1.toml")
    kick = next(k for k in sc.kicks if k.name == "waveform")
    r = fsd.run_trial("mujoco", sc, kick, 0)
    assert r["fell"] is False and "contact" in r
    c = r["contact"]
    parts = np.sum([np.asarray(v) for v in c["parts"].values()], axis=0)
    np.testing.assert_allclose(parts, c["vec"], rtol=0, atol=1e-12)  # the parts are the decomposition
    # the measured tip velocity: the tip's displacement over the physics step into the contact
    # (the row's foot_speed_at_contact) and its vector, against the parts' sum (the velocity at its end)
    fd = np.asarray(c["fd_vec"])
    assert abs(np.linalg.norm(parts) / r["foot_speed_row"] - 1.0) < 0.01
    assert np.linalg.norm(parts - fd) < 0.01 * np.linalg.norm(fd)
    assert abs(sum(c["along"].values()) - c["speed"]) < 1e-9  # the components along the velocity add up to the speed
    assert abs(c["speed"] - r["foot_speed_row"]) < 0.01 * r["foot_speed_row"]
    # the trunk and the hip pitch carry most of it; the numbers are physical
    assert c["along"]["hip_pitch"] > 0.5 * c["speed"]
    assert 1.0 < c["speed"] < 3.0
