"""`kickbench run` end to end on MuJoCo, and scenario errors."""
import csv

import pytest

from kickbench.cli import main


def test_run_walk_scenario_writes_rows(tmp_path, capsys):
    sc = tmp_path / "walk.toml"
    sc.write_text("""
[scenario]
name = "walk_short"
description = "short walk"
[[walk]]
name = "in_place"
duration_s = 3.0
[[walk]]
name = "forward"
velocity = [0.2, 0.0, 0.0]
steps = 4
""")
    out = tmp_path / "out"
    assert main(["run", str(sc), "--backend", "mujoco", "--jobs", "1", "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "in_place" in printed and "forward" in printed and "RTF" in printed
    rows = list(csv.DictReader(open(out / "trials.csv")))
    assert [r["case"] for r in rows] == ["in_place", "forward"]
    assert all(r["backend"] == "mujoco" and r["fell"] == "false" for r in rows)
    assert float(rows[0]["walked_s"]) == pytest.approx(3.0, abs=0.02)
    assert float(rows[1]["distance_travelled_m"]) > 0.15
    assert (out / "run.json").exists()


def test_bad_scenario_is_a_clear_error(tmp_path, capsys):
    sc = tmp_path / "bad.toml"
    sc.write_text('[scenario]\nname = "x"\n[[walk]]\nname = "w"\nduration_s = 3.0\nspeed = 2\n')
    assert main(["run", str(sc), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert str(sc) in err and "walk[0].speed" in err
    assert not (tmp_path / "o").exists()
