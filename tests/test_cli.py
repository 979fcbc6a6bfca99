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


def test_timeout_override_is_recorded_and_checked(tmp_path, capsys):
    import json
    out = tmp_path / "o"
    # a kick scenario ended at 2 s: before the kick step, so every trial is a miss, ended at 2 s
    rc = main(["run", "paper_table1", "--backend", "mujoco", "--trials", "1", "--timeout", "2", "--jobs", "1",
               "--out", str(out), "--quiet"])
    assert rc == 0
    meta = json.loads((out / "run.json").read_text())
    assert meta["scenario"]["kick_gait"]["timeout_s"] == 2.0
    rows = list(csv.DictReader(open(out / "trials.csv")))
    assert rows and all(float(r["sim_time_s"]) <= 2.0 + 1e-6 and r["contact"] == "false" for r in rows)
    with pytest.raises(SystemExit):
        main(["run", "paper_table1", "--timeout", "1"])
    assert "--timeout must be from 2 to 300 s" in capsys.readouterr().err
    walk = tmp_path / "walk.toml"
    walk.write_text('[scenario]\nname = "w"\n[[walk]]\nname = "w"\nduration_s = 3.0\n')
    assert main(["run", str(walk), "--timeout", "5"]) == 2
    assert "has no kick trials" in capsys.readouterr().err


def test_shipped_scenarios_come_from_the_package_data():
    from importlib.resources import files

    from kickbench.cli import SCENARIO_DIR, _resolve
    names = {p.name for p in SCENARIO_DIR.glob("*.toml")}
    assert {"paper_table1.toml", "walk.toml"} <= names
    assert SCENARIO_DIR.samefile(str(files("kickbench.scenarios")))
    assert _resolve("paper_table1") == SCENARIO_DIR / "paper_table1.toml"


def test_commit_stamp_of_a_copy_without_git(tmp_path, monkeypatch):
    from kickbench.results import git_commit
    monkeypatch.setenv("KICKBENCH_COMMIT", "abc123")
    assert git_commit(tmp_path) == "abc123"  # a tree copied without .git (the GPU machine's)
    assert git_commit() != "abc123"  # the checkout's own HEAD wins


def test_walks_on_a_batched_backend_are_a_clear_error(tmp_path, capsys):
    pytest.importorskip("mujoco.mjx")
    walk = tmp_path / "walk.toml"
    walk.write_text('[scenario]\nname = "w"\n[[walk]]\nname = "in_place"\nduration_s = 3.0\n')
    out = tmp_path / "o"
    assert main(["run", str(walk), "--backend", "mjx", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "runs [[kick]] cases only" in err and "in_place" in err and str(walk) in err
    assert not out.exists()


def test_version_flag_prints_the_package_version(capsys):
    import tomllib
    from pathlib import Path

    from kickbench.cli import main
    want = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())["project"]["version"]
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out.strip() == f"kickbench {want}"
