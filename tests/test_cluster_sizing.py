"""tools/cluster_sizing.py: trials x measured seconds per trial, from a committed run."""
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def cs(load_tool):
    return load_tool("cluster_sizing")


def test_sizing_is_cells_times_measured_seconds(cs):
    per_case, per_backend = cs.seconds_per_trial(REPO / "reports" / "cross_engine")
    assert set(per_backend) == {"mujoco", "pybullet", "dart"}
    s = cs.sizing(REPO / "scenarios" / "paper_table1.toml", ["mujoco"], 3, per_case, per_backend)
    cases = ["waveform", "max_impulse", "max_impulse_as_written", "max_impulse_tuned"]
    assert s["trials_per_engine"] == 3 * len(cases)
    assert s["cpu_s"]["mujoco"] == pytest.approx(3 * sum(per_case[("mujoco", c)] for c in cases))


def test_cli_prints_one_row_per_scenario(cs, capsys):
    assert cs.main(["--measured", str(REPO / "reports" / "cross_engine"), "--trials", "2",
                    str(REPO / "scenarios" / "paper_table1.toml"), str(REPO / "scenarios" / "walking_kick.toml")]) == 0
    rows = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("| paper") or ln.startswith("| walking")]
    assert len(rows) == 2
