"""Issue 12, the results files: every row carries its scenario's content hash and a
resume checks it per row; --rerun-failed replaces failed rows (one row per trial);
--append-new keeps rows of an earlier scenario content and runs only the trials not on
disk; `kickbench report` on a corrupt results directory is one error line and exit 2."""
import csv
import io
import json

import pytest

from kickbench.cli import main
from kickbench.report import write_report
from kickbench.results import ResultsError, TrialRow, append_row, drop_rows, read_rows, read_rows_strict

WALK = """
[scenario]
name = "integrity"
trials = 2
seed = 5
[[walk]]
name = "stand"
duration_s = 0.5
"""
SECOND_CASE = WALK + "[[walk]]\nname = \"stand2\"\nduration_s = 0.5\n"


def _run(tmp_path, text, out, *extra):
    p = tmp_path / "s.toml"
    p.write_text(text)
    return main(["run", str(p), "--jobs", "1", "--out", str(out), "--quiet", *extra])


def _lines(path):
    """Data lines of a trials.csv by (case, trial): the bytes as written."""
    text = path.read_text()
    header, *lines = text.splitlines(keepends=True)
    out = {}
    for line in lines:
        rec = next(csv.reader([line]))
        out[(rec[2], int(rec[5]))] = line
    return header, out


def _edit(path, trial, **changes):
    """Rewrite one row's fields (by trial) in place."""
    rows = list(csv.reader(io.StringIO(path.read_text())))
    header = rows[0]
    for rec in rows[1:]:
        if int(rec[header.index("trial")]) == trial:
            for k, v in changes.items():
                rec[header.index(k)] = v
    buf = io.StringIO()
    csv.writer(buf).writerows(rows)
    path.write_text(buf.getvalue())


def _no_numbers(row, skip=("wall_time_s", "real_time_factor")):
    from kickbench.results import _fmt
    return tuple(_fmt(getattr(row, c)) for c in TrialRow.columns() if c not in skip)


@pytest.fixture(scope="module")
def done(tmp_path_factory):
    """One finished 2-trial run, copied by each test that changes it."""
    tmp = tmp_path_factory.mktemp("done")
    assert _run(tmp, WALK, tmp / "o") == 0
    return tmp / "o"


def _copy(done, tmp_path):
    import shutil
    return shutil.copytree(done, tmp_path / "o")


def test_every_row_carries_the_scenario_hash(done):
    meta = json.loads((done / "run.json").read_text())
    header = (done / "trials.csv").read_text().splitlines()[0].split(",")
    assert header[-1] == "scenario_hash" and len(header) == len(TrialRow.columns())
    rows = read_rows(done / "trials.csv")
    assert len(rows) == 2 and {r.scenario_hash for r in rows} == {meta["content_hash"]}
    assert "content_hashes" not in meta  # one scenario version


def test_rows_of_another_content_are_refused_per_row(done, tmp_path, capsys):
    out = _copy(done, tmp_path)
    _edit(out / "trials.csv", 1, scenario_hash="sha256:" + "ab" * 32)
    before = (out / "trials.csv").read_bytes()
    assert _run(tmp_path, WALK, out) == 2
    err = capsys.readouterr().err
    assert "1 of its 2 rows carry a scenario hash that run.json does not record (1 of abababababab" in err, err
    assert "--rerun" in err and "--append-new" in err
    assert (out / "trials.csv").read_bytes() == before


def test_an_older_header_is_refused_on_resume_and_read_by_the_report(done, tmp_path, capsys):
    out = _copy(done, tmp_path)
    rows = list(csv.reader(io.StringIO((out / "trials.csv").read_text())))
    buf = io.StringIO()
    csv.writer(buf).writerows([r[:-1] for r in rows])  # the column this version added, removed
    (out / "trials.csv").write_text(buf.getvalue())
    assert _run(tmp_path, WALK, out) == 2
    assert "written by an older kickbench (no scenario_hash column" in capsys.readouterr().err
    assert [r.scenario_hash for r in read_rows_strict(out / "trials.csv")] == ["", ""]
    assert main(["report", str(out)]) == 0
    assert "(run.json; the rows predate the scenario_hash column)" in (out / "report.md").read_text()


def test_rerun_failed_replaces_the_failed_rows(done, tmp_path, capsys):
    out = _copy(done, tmp_path)
    original = read_rows(out / "trials.csv")
    _edit(out / "trials.csv", 0, ok="false", error="WorkerDied: worker process 1 died (killed by SIGKILL)")
    header, lines = _lines(out / "trials.csv")
    assert _run(tmp_path, WALK, out) == 1  # a plain resume keeps the failed row
    assert _lines(out / "trials.csv") == (header, lines)
    assert _run(tmp_path, WALK, out, "--rerun-failed") == 0
    header2, lines2 = _lines(out / "trials.csv")
    assert header2 == header and lines2[("stand", 1)] == lines[("stand", 1)]  # kept byte for byte
    rows = read_rows(out / "trials.csv")
    assert len(rows) == 2 and all(r.ok for r in rows)  # one row per trial
    assert sorted(map(_no_numbers, rows)) == sorted(map(_no_numbers, original))  # the same numbers again
    meta = json.loads((out / "run.json").read_text())
    assert meta["rerun_failed"] == 1 and meta["status"] == "complete" and meta["rows"] == 2


def test_drop_rows_is_atomic_and_keeps_the_other_records(tmp_path):
    p = tmp_path / "trials.csv"
    base = dict(scenario="s", backend="mujoco", case="c", approach="walk", placement=0, seed=1, ok=False,
                fell=False, fall_time_s=1.0, sim_time_s=1.0, wall_time_s=0.1, real_time_factor=1.0, walked_s=1.0,
                distance_travelled_m=0.0)
    for t, error in enumerate(["", "quoted, with\na newline", ""]):
        append_row(p, TrialRow(trial=t, error=error, **base))
    assert drop_rows(p, {("mujoco", "c", 0, 0), ("mujoco", "c", 0, 9)}) == 1
    assert [(r.trial, r.error) for r in read_rows(p)] == [(1, "quoted, with\na newline"), (2, "")]
    assert sorted(x.name for x in tmp_path.iterdir()) == ["trials.csv"]


def test_append_new_keeps_the_old_rows_and_runs_only_the_new_cells(done, tmp_path, capsys):
    out = _copy(done, tmp_path)
    old_hash = json.loads((out / "run.json").read_text())["content_hash"]
    header, lines = _lines(out / "trials.csv")
    capsys.readouterr()
    assert _run(tmp_path, SECOND_CASE, out) == 2  # a case added: another scenario content
    err = capsys.readouterr().err
    assert "walks[len]: 1 -> 2" in err and "--append-new" in err, err
    assert _run(tmp_path, SECOND_CASE, out, "--append-new") == 0
    err = capsys.readouterr().err
    assert "warning: " in err and "mixes scenario versions: 2 rows of " + old_hash[7:19] in err, err
    header2, lines2 = _lines(out / "trials.csv")
    assert header2 == header and all(lines2[k] == v for k, v in lines.items()) and len(lines2) == 4
    meta = json.loads((out / "run.json").read_text())
    new_hash = meta["content_hash"]
    assert new_hash != old_hash and meta["content_hashes"] == [old_hash, new_hash]
    assert meta["previous_scenarios"][old_hash]["walks"][0]["name"] == "stand"
    assert {r.case: r.scenario_hash for r in read_rows(out / "trials.csv")} == {"stand": old_hash, "stand2": new_hash}
    assert meta["resumed"] == 2 and meta["status"] == "complete"
    # the mix is recorded: a plain resume of the new content accepts it, and warns again
    assert _run(tmp_path, SECOND_CASE, out) == 0
    assert "mixes scenario versions" in capsys.readouterr().err
    assert json.loads((out / "run.json").read_text())["content_hashes"] == [old_hash, new_hash]
    # ... the old content is refused (run.json holds the new one)
    assert _run(tmp_path, WALK, out) == 2
    capsys.readouterr()
    # the report says so at its top
    assert main(["report", str(out)]) == 0
    top = (out / "report.md").read_text().split("## ", 1)[0]
    assert "Warning: this trials.csv mixes 2 scenario versions" in top and "--append-new" in top


def test_append_new_never_accepts_another_version(done, tmp_path, capsys):
    out = _copy(done, tmp_path)
    meta = json.loads((out / "run.json").read_text())
    (out / "run.json").write_text(json.dumps(dict(meta, kickbench_version="0.0.9")))
    assert _run(tmp_path, SECOND_CASE, out, "--append-new") == 2
    err = capsys.readouterr().err
    assert "kickbench version: '0.0.9' -> " in err and "never another kickbench or engine version" in err


@pytest.mark.parametrize("flags, needle", [(["--rerun", "--append-new"], "--rerun starts over"),
                                           (["--rerun", "--rerun-failed"], "--rerun starts over")])
def test_conflicting_flags(tmp_path, capsys, flags, needle):
    assert _run(tmp_path, WALK, tmp_path / "o", *flags) == 2
    assert needle in capsys.readouterr().err and not (tmp_path / "o").exists()
    p = tmp_path / "s.toml"
    assert main(["run", str(p), "--append-new", "--quiet"]) == 2
    assert "--append-new needs --out" in capsys.readouterr().err


# --- kickbench report on what is not a results directory ---------------------------------
def _bad(d, what):
    csv_path, meta = d / "trials.csv", d / "run.json"
    good = csv_path.read_bytes()
    header, *rest = good.split(b"\n", 1)
    if what == "binary":
        csv_path.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR")
    elif what == "not utf-8":
        csv_path.write_bytes(good.replace(b"integrity", b"integr\xffty", 1))
    elif what == "torn header":
        csv_path.write_bytes(header[:30])
    elif what == "torn last line":
        csv_path.write_bytes(good[:-30])
    elif what == "foreign header":
        csv_path.write_text("a,b,c\n1,2,3\n")
    elif what == "glued line":
        csv_path.write_bytes(good[:-2] + good.split(b"\r\n")[1] + b"\r\n")
    elif what == "garbled value":
        csv_path.write_bytes(good.replace(b",mujoco,stand,walk,0,", b",mujoco,stand,walk,zero,", 1))
    elif what == "empty csv":
        csv_path.write_bytes(b"")
    elif what == "header only":
        csv_path.write_bytes(header + b"\n")
    elif what == "csv is a directory":
        csv_path.unlink()
        csv_path.mkdir()
    elif what == "corrupt run.json":
        meta.write_text('{"scenario": {"turf": ')
    elif what == "run.json a list":
        meta.write_text("[1, 2]")
    elif what == "run.json binary":
        meta.write_bytes(b"\xff\xfe\x00{")
    elif what == "missing run.json":
        meta.unlink()
    elif what == "empty folder":
        csv_path.unlink()
        meta.unlink()


@pytest.mark.parametrize("what, needle", [
    ("binary", "binary data (a NUL byte at offset 8)"), ("not utf-8", "not UTF-8"),
    ("torn header", "only a torn header line"), ("torn last line", "line 3 is torn"),
    ("foreign header", "not a kickbench trials.csv"), ("glued line", f"line 3 has {2 * len(TrialRow.columns()) - 1} fields, the header {len(TrialRow.columns())}"),
    ("garbled value", "line 2 does not parse"), ("empty csv", "empty (no header, no rows)"),
    ("header only", "a header and no rows"), ("csv is a directory", "is a directory"),
    ("corrupt run.json", "not readable JSON"), ("run.json a list", "a JSON list"), ("run.json binary", "not UTF-8"),
    ("missing run.json", "run.json: missing"), ("empty folder", "no trials.csv")])
def test_report_on_a_corrupt_results_directory(done, tmp_path, capsys, what, needle):
    out = _copy(done, tmp_path)
    _bad(out, what)
    capsys.readouterr()
    assert main(["report", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and needle in err, err
    assert "Traceback" not in err and not (out / "report.md").exists()


def test_report_on_paths_that_are_not_results_directories(tmp_path, capsys):
    assert main(["report", str(tmp_path / "nowhere")]) == 2
    assert "no such directory" in capsys.readouterr().err
    (tmp_path / "f").write_text("x")
    assert main(["report", str(tmp_path / "f")]) == 2
    assert "not a directory" in capsys.readouterr().err


def test_the_library_report_needs_no_run_json(done, tmp_path):
    out = _copy(done, tmp_path)
    (out / "run.json").unlink()
    assert "Engine fidelity" in write_report(out).read_text()
    with pytest.raises(ResultsError, match="run.json: missing"):
        write_report(out, require_run_json=True)
