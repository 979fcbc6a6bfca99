"""`kickbench render`: a recorded kick trial re-simulated from its run directory and written
as an MP4 (imageio-ffmpeg) and a GIF (Pillow), offscreen with EGL; `kickbench report --gifs`."""
import csv
import json
import os
import shutil
import subprocess
import sys
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import pytest

from kickbench.cli import main

pytest.importorskip("mujoco")

ROOT = Path(__file__).resolve().parents[1]
# One short kick trial: one step before the kick step, 0.3 s of walking after it, 4 s in all.
TINY = """
[scenario]
name = "tiny_kick"
trials = 1
seed = 7
[kick_gait]
steps_before = 1
walk_after_s = 0.3
timeout_s = 4.0
[placement]
kind = "fixed"
x_b = 0.2
noise = 0.01
[[kick]]
name = "mi"
approach = "max_impulse"
"""


def _run(tmp_path_factory, backend: str) -> Path:
    d = tmp_path_factory.mktemp(f"tiny_{backend}")
    sc = d / "tiny.toml"
    sc.write_text(TINY)
    assert main(["run", str(sc), "--backend", backend, "--jobs", "1", "--quiet", "--out", str(d / "run")]) == 0
    return d / "run"


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> Path:
    return _run(tmp_path_factory, "mujoco")


def _row(run_dir: Path) -> dict:
    return next(csv.DictReader(open(run_dir / "trials.csv")))


def _frames(path: Path) -> list[np.ndarray]:
    import imageio.v3 as iio
    return list(iio.imiter(path, plugin="FFMPEG"))


def test_render_mp4_has_duration_times_fps_frames(tiny_run, tmp_path, capsys):
    pytest.importorskip("imageio_ffmpeg")
    pytest.importorskip("imageio")
    out = tmp_path / "kick.mp4"
    assert main(["render", str(tiny_run), "--case", "mi", "--trial", "0", "--mp4", str(out), "--fps", "10",
                 "--size", "160x120"]) == 0
    cap = capsys.readouterr()
    row = _row(tiny_run)
    assert f"recorded {float(row['ball_distance_m']):.2f} m" in cap.out and f"wrote {out}" in cap.out
    assert "warning" not in cap.err, cap.err  # the re-simulated distance equals the recorded one
    frames = _frames(out)
    assert len(frames) == round(float(row["sim_time_s"]) * 10) == 40
    assert frames[0].shape == (120, 160, 3)
    assert np.std(frames[len(frames) // 2]) > 10  # a scene, not a blank frame
    # a window: --start / --end
    assert main(["render", str(tiny_run), "--case", "mi", "--trial", "0", "--mp4", str(out), "--fps", "10",
                 "--size", "160x120", "--start", "1.0", "--end", "2.5"]) == 0
    assert len(_frames(out)) == 15


def test_render_gif_is_small_and_captioned(tiny_run, tmp_path, capsys):
    from PIL import Image, ImageSequence
    out = tmp_path / "kick.gif"
    assert main(["render", str(tiny_run), "--case", "mi", "--trial", "0", "--gif", str(out)]) == 0
    with Image.open(out) as im:
        n = sum(1 for _ in ImageSequence.Iterator(im))
        assert im.size == (320, 240) and b"trial 0" in im.info["comment"]
    assert n == round(float(_row(tiny_run)["sim_time_s"]) * 15)
    assert out.stat().st_size < 2 * 1024 * 1024


def test_render_refuses_with_one_line(tiny_run, tmp_path, capsys):
    base = ["render", str(tiny_run), "--gif", str(tmp_path / "x.gif")]
    for args, match in [(["--case", "nope", "--trial", "0"], "no case 'nope' in trials.csv; its cases: mi"),
                        (["--case", "mi", "--trial", "5"], "no trial 5"),
                        (["--case", "mi", "--trial", "0", "--engine", "dart"], "has no rows on 'dart'"),
                        (["--case", "mi", "--trial", "0", "--placement", "3"], "no placement 3")]:
        assert main(base + args) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and match in err, err
    assert main(["render", str(tmp_path), "--case", "mi", "--trial", "0", "--gif", "x.gif"]) == 2
    assert "no trials.csv" in capsys.readouterr().err
    assert main(["render", str(tiny_run), "--case", "mi", "--trial", "0"]) == 2
    assert "give --mp4" in capsys.readouterr().err
    assert main(["render", str(tiny_run), "--case", "mi", "--trial", "0", "--mp4", "x.mp4", "--size", "161x120"]) == 2
    assert "even sizes" in capsys.readouterr().err
    assert not (tmp_path / "x.gif").exists()


def test_render_without_egl_says_so_in_one_line(tiny_run, tmp_path):
    """libEGL that does not load (a file that is no library first on the search path): one
    line, exit 2, no traceback; the same for the report's --gifs, which writes the report anyway."""
    fake = tmp_path / "noegl"
    fake.mkdir()
    for name in ("libEGL.so.1", "libEGL.so"):
        (fake / name).write_text("not a library\n")
    env = dict(os.environ, MUJOCO_GL="egl", LD_LIBRARY_PATH=str(fake))
    res = subprocess.run([sys.executable, "-m", "kickbench.cli", "render", str(tiny_run), "--case", "mi", "--trial",
                          "0", "--gif", str(tmp_path / "x.gif")], env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 2 and "Traceback" not in res.stderr, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and "offscreen rendering is unavailable" in res.stderr
    assert "EGL" in res.stderr and not (tmp_path / "x.gif").exists()
    d = tmp_path / "copy"
    shutil.copytree(tiny_run, d)
    res = subprocess.run([sys.executable, "-m", "kickbench.cli", "report", str(d), "--gifs"], env=env,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0 and "Traceback" not in res.stderr, res.stderr
    assert "warning: no GIFs: offscreen rendering is unavailable" in res.stderr
    assert (d / "report.md").exists() and not (d / "kick_mi.gif").exists()


def test_report_gifs_are_embedded(tiny_run, tmp_path, capsys):
    d = tmp_path / "copy"
    shutil.copytree(tiny_run, d)
    assert main(["report", str(d)]) == 0
    assert "Kick videos" not in (d / "report.md").read_text()  # no GIF, no section
    assert main(["report", str(d), "--gifs"]) == 0
    gif = d / "kick_mi.gif"
    assert gif.exists() and gif.stat().st_size < 2 * 1024 * 1024
    text = (d / "report.md").read_text()
    assert "## Kick videos" in text and "![kick_mi](kick_mi.gif)" in text
    assert "`mi`, trial 0 (placement 0" in text and "re-simulated on mujoco" in text


def test_an_mjx_trial_is_resimulated_on_cpu_mujoco(tiny_run, tmp_path, capsys):
    """An MJX row (here: the MuJoCo row relabelled) is re-simulated on CPU MuJoCo with the
    same placement and seed, and the output says so."""
    d = tmp_path / "mjx"
    shutil.copytree(tiny_run, d)
    text = (d / "trials.csv").read_text().splitlines()
    head = text[0].split(",")
    col = head.index("backend")
    rows = [line.split(",") for line in text[1:]]
    for r in rows:
        r[col] = "mjx"
    (d / "trials.csv").write_text("\n".join([text[0], *(",".join(r) for r in rows)]) + "\n")
    meta = json.loads((d / "run.json").read_text())
    meta["backends"], meta["engines"] = ["mjx"], {"mjx": "mujoco-mjx 0.0, jax 0.0"}
    (d / "run.json").write_text(json.dumps(meta))
    assert main(["render", str(d), "--case", "mi", "--trial", "0", "--gif", str(tmp_path / "m.gif"),
                 "--gif-fps", "5"]) == 0
    cap = capsys.readouterr()
    assert "an mjx trial re-simulated on CPU mujoco" in cap.out
    assert "re-simulated on CPU mujoco with the same placement and seed" in cap.err


@pytest.mark.parametrize("engine", [pytest.param(n, marks=pytest.mark.engine(n)) for n in ("pybullet", "dart")])
def test_pybullet_and_dart_trials_are_replayed_in_mujoco(engine, tmp_path_factory, tmp_path, capsys):
    from kickbench.backends.registry import backend_info
    info = backend_info(engine)
    if not info.available:
        pytest.skip(f"{engine}: {info.version}")
    run_dir = _run(tmp_path_factory, engine)
    capsys.readouterr()
    out = tmp_path / "k.gif"
    assert main(["render", str(run_dir), "--case", "mi", "--trial", "0", "--gif", str(out), "--gif-fps", "5"]) == 0
    cap = capsys.readouterr()
    assert f"re-simulated on {engine}, its states replayed in MuJoCo's renderer" in cap.out
    assert "warning" not in cap.err, cap.err  # the engine's own re-simulation: the same distance
    from PIL import Image, ImageSequence
    with Image.open(out) as im:
        frames = [np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(im)]
    assert len(frames) == round(float(_row(run_dir)["sim_time_s"]) * 5) and np.std(frames[-1]) > 10


def test_scenario_from_run_json_rebuilds_every_shipped_scenario():
    from kickbench.render import scenario_from_dict
    from kickbench.results import _json_default, content_hash
    from kickbench.scenario import load
    for path in sorted((ROOT / "scenarios").glob("*.toml")):
        sc = load(path)
        recorded = json.loads(json.dumps(asdict(sc), default=_json_default))  # as run.json holds it
        rebuilt = scenario_from_dict(recorded)
        assert rebuilt == sc, path.name
        assert content_hash(asdict(rebuilt)) == content_hash(asdict(sc))
    meta = json.loads((ROOT / "reports" / "paper_table1" / "run.json").read_text())
    assert content_hash(asdict(scenario_from_dict(meta["scenario"]))) == meta["content_hash"]
    with_options = replace(sc, backend_options=(("example", (("iterations", 9), ("solver", "CG"))),))
    assert scenario_from_dict(json.loads(json.dumps(asdict(with_options), default=_json_default))) == with_options
