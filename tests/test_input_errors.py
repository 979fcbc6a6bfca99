"""Issue 12: every input error of `kickbench run` is one message and exit 2, with no
traceback and nothing written: scenario paths that are a directory, a FIFO (must not
hang: stat before opening) or not UTF-8; an --out that cannot be created; a trials.csv
that is a directory, binary, or has a field over the csv field-size limit."""
import os

import pytest

from kickbench.cli import main
from kickbench.results import TrialRow

SCENARIO = """
[scenario]
name = "input_errors"
[[walk]]
name = "stand"
duration_s = 0.5
"""


def _run(capsys, *argv):
    rc = main(["run", *map(str, argv), "--quiet", "--jobs", "1"])
    cap = capsys.readouterr()
    return rc, cap.err.strip()


def _snapshot(root):
    return sorted((str(p.relative_to(root)), p.stat().st_size if p.is_file() else -1) for p in root.rglob("*"))


@pytest.mark.parametrize("kind", ["directory", "fifo", "latin1", "binary"])
def test_a_scenario_path_that_is_not_a_scenario_file(tmp_path, capsys, kind):
    p = tmp_path / "s.toml"
    if kind == "directory":
        p.mkdir()
        needle = "is a directory"
    elif kind == "fifo":
        os.mkfifo(p)
        needle = "is a FIFO"
    elif kind == "latin1":
        p.write_bytes(SCENARIO.replace("input_errors", "caf\u00e9").encode("latin-1"))
        needle = "not UTF-8 text (byte 0xe9"
    else:
        p.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR")
        needle = "not UTF-8 text"
    before = _snapshot(tmp_path)
    rc, err = _run(capsys, p, "--out", tmp_path / "out")
    assert rc == 2 and err.startswith(f"error: {p}: ") and needle in err and len(err.splitlines()) == 1, err
    assert _snapshot(tmp_path) == before  # nothing written


def test_an_out_that_cannot_be_created(tmp_path, capsys):
    sc = tmp_path / "s.toml"
    sc.write_text(SCENARIO)
    (tmp_path / "afile").write_text("x")
    before = _snapshot(tmp_path)
    rc, err = _run(capsys, sc, "--out", tmp_path / "afile" / "out")
    assert rc == 2 and "--out cannot be created" in err and f"{tmp_path / 'afile'} is a file" in err, err
    rc, err = _run(capsys, sc, "--out", tmp_path / "afile")
    assert rc == 2 and "--out is not a directory" in err, err
    assert _snapshot(tmp_path) == before


@pytest.mark.parametrize("kind,needle", [("directory", "is a directory"), ("binary", "binary data (a NUL byte"),
                                         ("big_field", "field larger than field limit"),
                                         ("not_utf8", "cannot be read as a trials.csv")])
def test_a_trials_csv_that_is_not_one(tmp_path, capsys, kind, needle):
    sc = tmp_path / "s.toml"
    sc.write_text(SCENARIO)
    out = tmp_path / "out"
    out.mkdir()
    csv_path = out / "trials.csv"
    header = (",".join(TrialRow.columns()) + "\r\n").encode()
    if kind == "directory":
        csv_path.mkdir()
    elif kind == "binary":
        csv_path.write_bytes(header + b"\x00\x01\x02\xff" * 100 + b"\n")
    elif kind == "big_field":
        csv_path.write_bytes(header + b'"' + b"x" * 200_000 + b'"\r\n')
    else:
        csv_path.write_bytes(header + b"input_errors,mujoco,stand,\xff\xfe\r\n")
    before = _snapshot(tmp_path)
    rc, err = _run(capsys, sc, "--out", out)
    assert rc == 2 and err.startswith(f"error: {csv_path}: ") and needle in err and len(err.splitlines()) == 1, err
    assert _snapshot(tmp_path) == before
