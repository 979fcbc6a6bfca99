"""Typed results: one `TrialRow` per trial, appended to trials.csv as it ends."""
from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import platform
import subprocess
from dataclasses import dataclass, fields
from datetime import datetime, timezone
from pathlib import Path

NAN = float("nan")


class ResultsError(ValueError):
    """An --out directory that cannot be resumed into or appended to (one clear message, exit 2)."""


@dataclass(frozen=True)
class TrialRow:
    scenario: str
    backend: str
    case: str  # walk task or kick approach
    approach: str  # "walk", "max_impulse", "waveform"
    placement: int  # index of the ball placement in the scenario (0 for walks)
    trial: int
    seed: int
    ok: bool  # simulation finished without error
    error: str
    fell: bool
    fall_time_s: float
    sim_time_s: float
    wall_time_s: float
    real_time_factor: float
    walked_s: float  # time on its feet
    distance_travelled_m: float  # trunk, start to end, horizontal
    ball_x_b_m: float = NAN  # ball centre ahead of the kicking foot tip at the start
    ball_lateral_m: float = NAN
    ball_angle_rad: float = NAN
    contact: bool = False  # the kicking foot (or shank) touched the ball
    ball_distance_m: float = NAN  # ball travel, start to rest (or timeout)
    ball_at_rest: bool = False
    # Kick metrics (kickbench.core.kick_metrics, the same definition on CPU engines and MJX):
    # sampled every physics step from the ball's placement until WINDOW_AFTER (1 s)
    # after the kick step ends, or until all are measured and the ball is out of reach.
    # Contact is geometric: ball centre within radius + 2 mm of the kicking foot's box
    # or shank capsule, from FK of the measured base pose and joint angles.
    launch_speed_mps: float = NAN  # = ball_speed3d_after_contact_mps (3-D speed at the end of the first contact)
    launch_elevation_deg: float = NAN  # elevation of the ball velocity at the end of the first contact
    direction_error_deg: float = NAN  # direction of the ball's travel (start to rest) from the heading
    peak_foot_speed_mps: float = NAN  # largest foot-tip speed from placement up to the first contact
    planned_foot_speed_mps: float = NAN  # max impulse: omega_k (z_h - r_b); waveform: planned peak forward foot speed
    foot_speed_at_contact_mps: float = NAN  # foot-tip speed over the physics step into the first contact
    ball_speed_after_contact_mps: float = NAN  # horizontal ball speed at the end of the first contact
    ball_speed3d_after_contact_mps: float = NAN  # 3-D ball speed at the end of the first contact
    ball_spin_ratio_after_contact: float = NAN  # r (omega x z) . v_h / |v_h|^2 then: 1 rolls, 0 slides without spin
    ball_contacts: int = 0  # separate foot-ball contacts (out of contact >= 5 ms in between)
    rolling_speed_mps: float = NAN  # horizontal ball speed when it stops slipping (< 0.05 m/s) after the last contact
    first_contact_time_s: float = NAN  # sim time of the first foot-ball contact
    kick_duration_s: float = NAN  # t_k
    kick_step_hz: float = NAN  # 1 / duration of the kick step
    omega_k: float = NAN
    alpha_k: float = NAN
    theta_k: float = NAN
    theta_ext: float = NAN
    knee_gain: float = NAN
    # lateral and omnidirectional kicks (docs/kicks.md, "Lateral and omnidirectional"); rows
    # written before these columns read as nan / 0
    target_direction_deg: float = NAN  # target direction from the heading before any turn: 0 forward, 90 outwards
    time_to_contact_s: float = NAN  # kick command (the first step not walking as before) to the first foot-ball contact
    min_feet_gap_m: float = NAN  # smallest separation of the two foot boxes in the kick step (< 0: they overlap)
    heading_error_deg: float = NAN  # measured trunk yaw minus the planned heading when the kick step begins
    turn_steps: int = 0  # walk-turn steps before the kick ("turn then kick forward")
    engine_version: str = ""
    commit: str = ""
    scenario_hash: str = ""  # content_hash of the scenario the row ran (run.json's content_hash)

    @classmethod
    def columns(cls) -> list[str]:
        return [f.name for f in fields(cls)]

    @classmethod
    def required(cls) -> list[str]:
        """Columns without a default: in every trials.csv kickbench has written."""
        return [f.name for f in fields(cls) if f.default is dataclasses.MISSING]

    @classmethod
    def types(cls) -> dict[str, type]:
        return {f.name: f.type for f in fields(cls)}

    def key(self) -> tuple:
        return (self.backend, self.case, self.placement, self.trial)


def _fmt(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else repr(round(v, 9))
    return str(v)


def _check_header(path: Path, first: bytes) -> None:
    expected = TrialRow.columns()
    if first.endswith(b"\n"):
        try:
            header = next(csv.reader([first.decode("utf-8").rstrip("\r\n")]))
        except (UnicodeDecodeError, csv.Error, StopIteration):
            header = None
    else:  # only a torn header: a prefix of ours is cut below, anything else is foreign
        header = expected if ",".join(expected).encode().startswith(first.rstrip(b"\r")) else None
    if header == [c for c in expected if c != "scenario_hash"]:
        raise ResultsError(f"{path}: written by an older kickbench (no scenario_hash column: its rows do not say "
                           "which scenario content they are of): refusing to append to it; use --rerun to start "
                           "over or another --out (`kickbench report` still reads it)")
    if header != expected:
        shown = first[:80].decode("utf-8", "replace").rstrip("\r\n")
        raise ResultsError(f"{path}: not a kickbench trials.csv of this version (header {shown!r}..., expected "
                           f"'{','.join(expected[:4])},...' with {len(expected)} columns): refusing to append; "
                           "use --rerun to start over or another --out")


def check_csv(path: Path) -> None:
    """Refuse (ResultsError) a trials.csv that is not one: a directory, unreadable, or
    a foreign header. Reads only."""
    try:
        if path.is_dir():
            raise ResultsError(f"{path}: is a directory, not a trials.csv")
        if not path.exists() or path.stat().st_size == 0:
            return
        with open(path, "rb") as f:
            first = f.readline(1 << 16)
            f.seek(0)
            offset = 0
            while chunk := f.read(1 << 20):  # a NUL byte is never in a text CSV
                if (i := chunk.find(b"\x00")) >= 0:
                    raise ResultsError(f"{path}: binary data (a NUL byte at offset {offset + i}), not a trials.csv; "
                                       "use --rerun to start over or another --out")
                offset += len(chunk)
    except OSError as e:
        raise ResultsError(f"{path}: cannot read: {e.strerror or e}") from None
    _check_header(path, first)


def prepare_csv(path: Path) -> int:
    """Make `path` safe to append to: refuse a file whose header is not TrialRow's
    columns (ResultsError), and cut a torn last line (no final newline: a trial killed
    mid-write) back to the last complete line. Returns the bytes cut (0 when none)."""
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        return 0
    except OSError as e:
        raise ResultsError(f"{path}: cannot read: {e.strerror or e}") from None
    if path.is_dir():
        raise ResultsError(f"{path}: is a directory, not a trials.csv")
    if size == 0:
        return 0
    try:
        with open(path, "rb") as f:
            first = f.readline(1 << 16)
            f.seek(-1, os.SEEK_END)
            last = f.read(1)
    except OSError as e:
        raise ResultsError(f"{path}: cannot read: {e.strerror or e}") from None
    _check_header(path, first)
    if last == b"\n":
        return 0
    with open(path, "r+b") as f:  # torn last line: back to the end of the last complete one
        keep, pos, chunk = 0, size, 1 << 16
        while pos > 0:
            start = max(0, pos - chunk)
            f.seek(start)
            i = f.read(pos - start).rfind(b"\n")
            if i >= 0:
                keep = start + i + 1
                break
            pos = start
        f.truncate(keep)
        f.flush()
        os.fsync(f.fileno())
    return size - keep


def append_row(path: Path, row: TrialRow) -> None:
    """Append one row (header first if the file is new) and flush it to disk,
    so an interrupted run loses no finished trial. A torn last line is cut first
    and a foreign header refused (prepare_csv)."""
    prepare_csv(path)
    new = not path.exists() or path.stat().st_size == 0
    with open(path, "a", newline="") as f:
        w = csv.writer(f)
        if new:
            w.writerow(TrialRow.columns())
        w.writerow([_fmt(getattr(row, c)) for c in TrialRow.columns()])
        f.flush()
        os.fsync(f.fileno())


def _parse(value: str, typ):
    t = typ if isinstance(typ, type) else {"bool": bool, "int": int, "float": float, "str": str}[str(typ)]
    if t is bool:
        return value.strip().lower() == "true"
    if t is int:
        return int(value)
    if t is float:
        return float(value)
    return value


def read_rows(path: Path) -> list[TrialRow]:
    """Rows of a trials.csv; a half-written last line (killed mid-write: no final newline,
    however many of its fields made it) is dropped, as is a record that does not parse."""
    if not path.exists():
        return []
    types = TrialRow.types()
    rows = []
    with open(path, newline="") as f:
        records = _records(f)
        header = next(records, (None,))[0]
        if header is None:
            return []
        for rec, raw, _ in records:
            if not raw.endswith("\n") or len(rec) != len(header):
                continue
            try:
                rows.append(TrialRow(**{k: _parse(v, types[k]) for k, v in zip(header, rec) if k in types}))
            except (TypeError, ValueError):
                continue
    return rows


def _records(f):
    """(fields, raw text, first line number) of each CSV record of the open text file
    `f` (newline=""): the raw text is the record's bytes as written, quoted newlines
    included, so a rewrite can copy kept records unchanged."""
    buf: list[str] = []
    line = [0]

    def lines():
        for text in f:
            buf.append(text)
            line[0] += 1
            yield text

    start = 1
    for rec in csv.reader(lines()):
        raw = "".join(buf)
        buf.clear()
        yield rec, raw, start
        start = line[0] + 1


def read_rows_strict(path: Path) -> list[TrialRow]:
    """Rows of a trials.csv, or one ResultsError saying what is wrong with it: not a
    file, binary, not UTF-8, empty, a header that is not kickbench's (older versions'
    subsets of the columns are read, their missing columns at the defaults), a torn
    last line or a record that does not parse (naming its line). `kickbench report`
    reads with this; read_rows (resume) drops a torn last line silently."""
    if path.is_dir():
        raise ResultsError(f"{path}: is a directory, not a trials.csv")
    if not path.exists():
        raise ResultsError(f"{path}: no trials.csv")
    check_csv_bytes(path)
    types, required = TrialRow.types(), TrialRow.required()
    repair = ("a run killed while writing; `kickbench run SCENARIO --out DIR` with the same scenario repairs it "
              "and reruns that trial")
    try:
        with open(path, newline="", encoding="utf-8") as f:
            records = _records(f)
            try:
                header, raw, _ = next(records)
            except StopIteration:
                raise ResultsError(f"{path}: empty (no header, no rows)") from None
            if not raw.endswith("\n"):
                raise ResultsError(f"{path}: only a torn header line ({raw[:60]!r}...): {repair}")
            unknown = [c for c in header if c not in types]
            missing = [c for c in required if c not in header]
            if unknown or missing or len(set(header)) != len(header):
                raise ResultsError(f"{path}: not a kickbench trials.csv (header {','.join(header)[:80]!r}...: "
                                   + (f"unknown columns {unknown[:3]}" if unknown else
                                      f"missing columns {missing[:3]}" if missing else "a column twice") + ")")
            rows = []
            for rec, raw, line in records:
                if not raw.endswith("\n"):
                    raise ResultsError(f"{path}: line {line} is torn (no final newline: {repair})")
                if len(rec) != len(header):
                    raise ResultsError(f"{path}: line {line} has {len(rec)} fields, the header {len(header)}: "
                                       "not a row kickbench wrote (a glued or edited line)")
                try:
                    rows.append(TrialRow(**{k: _parse(v, types[k]) for k, v in zip(header, rec)}))
                except (TypeError, ValueError) as e:
                    raise ResultsError(f"{path}: line {line} does not parse as a row ({e})") from None
    except UnicodeDecodeError as e:
        raise ResultsError(f"{path}: not UTF-8 text (byte {e.object[e.start:e.start + 1]!r} at offset {e.start} "
                           "of a chunk): not a trials.csv") from None
    except csv.Error as e:
        raise ResultsError(f"{path}: not a readable CSV ({e})") from None
    except OSError as e:
        raise ResultsError(f"{path}: cannot read: {e.strerror or e}") from None
    if not rows:
        raise ResultsError(f"{path}: a header and no rows")
    return rows


def check_csv_bytes(path: Path) -> None:
    """Refuse (ResultsError) a file with a NUL byte: binary data, never a text CSV."""
    try:
        with open(path, "rb") as f:
            offset = 0
            while chunk := f.read(1 << 20):
                if (i := chunk.find(b"\x00")) >= 0:
                    raise ResultsError(f"{path}: binary data (a NUL byte at offset {offset + i}), not a trials.csv")
                offset += len(chunk)
    except OSError as e:
        raise ResultsError(f"{path}: cannot read: {e.strerror or e}") from None


def drop_rows(path: Path, keys: set[tuple]) -> int:
    """Rewrite trials.csv without the rows whose key() is in `keys`, atomically (a
    temporary file in the same directory, fsynced, renamed over it): the other
    records are copied byte for byte. Returns the rows dropped."""
    if not keys or not path.exists():
        return 0
    prepare_csv(path)
    dropped = 0
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(path, newline="", encoding="utf-8") as f, open(tmp, "w", newline="", encoding="utf-8") as out:
            records = _records(f)
            header, raw, _ = next(records)
            out.write(raw)
            for rec, raw, _ in records:
                if len(rec) == len(header):
                    r = dict(zip(header, rec))
                    try:
                        key = (r["backend"], r["case"], int(r["placement"]), int(r["trial"]))
                    except (KeyError, ValueError):
                        key = None
                    if key in keys:
                        dropped += 1
                        continue
                out.write(raw)
            out.flush()
            os.fsync(out.fileno())
        os.replace(tmp, path)
        dir_fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)
    except (OSError, UnicodeDecodeError, csv.Error, StopIteration) as e:
        tmp.unlink(missing_ok=True)
        raise ResultsError(f"{path}: cannot rewrite it without the failed rows: {e}") from None
    return dropped


# --- resume keyed on content -------------------------------------------------------
# Fields of the parsed scenario that select cells or describe the file, never change a
# row: where the file is, its free text, how many trials and which backends run (adding
# trials or a backend to a run resumes it).
RESUME_EXCLUDED = ("path", "description", "trials", "backends")
# Content that changes rows but is left out while empty, so scenarios without it keep the
# hash they had before the field existed ([backend.<name>] options).
OMITTED_WHEN_EMPTY = ("backend_options",)
# Kick fields left out at these defaults, for the same reason (added after scenarios had hashes).
KICK_OMITTED_AT_DEFAULT = {"arm_swing": False, "wait_s": None}


def scenario_content(scenario: dict) -> dict:
    """The parsed scenario (dataclasses.asdict, every default filled in) as canonical JSON
    values, less RESUME_EXCLUDED: what a row's numbers depend on."""
    plain = json.loads(json.dumps(scenario, default=_json_default))
    if isinstance(plain.get("kicks"), list):
        plain["kicks"] = [{k: v for k, v in kick.items() if not (k in KICK_OMITTED_AT_DEFAULT and
                                                                  v == KICK_OMITTED_AT_DEFAULT[k])}
                          if isinstance(kick, dict) else kick for kick in plain["kicks"]]
    return {k: v for k, v in plain.items() if k not in RESUME_EXCLUDED and not (k in OMITTED_WHEN_EMPTY and not v)}


def content_hash(scenario: dict) -> str:
    import hashlib
    text = json.dumps(scenario_content(scenario), sort_keys=True, separators=(",", ":"))
    return "sha256:" + hashlib.sha256(text.encode()).hexdigest()


def _flat(v, key: str = "") -> dict:
    if isinstance(v, dict):
        out = {}
        for k, x in v.items():
            out.update(_flat(x, f"{key}.{k}" if key else str(k)))
        return out
    if isinstance(v, list) and any(isinstance(x, (dict, list)) for x in v):
        out = {f"{key}[len]": len(v)}
        for i, x in enumerate(v):
            out.update(_flat(x, f"{key}[{i}]"))
        return out
    return {key: v}


def scenario_changes(old: dict, new: dict, limit: int = 6) -> list[str]:
    """'key: old -> new' for the content keys that differ between two parsed scenarios."""
    a, b = _flat(scenario_content(old)), _flat(scenario_content(new))
    out = [f"{k}: {a.get(k, '(none)')!r} -> {b.get(k, '(none)')!r}" for k in sorted(set(a) | set(b))
           if a.get(k, ...) != b.get(k, ...)]
    return out[:limit] + ([f"... {len(out) - limit} more"] if len(out) > limit else [])


def check_out_dir(out_dir: Path) -> None:
    """Refuse (ResultsError) an --out that cannot be a results directory: a file, or a
    path under a file (its parent cannot be created). Reads only."""
    if out_dir.exists() and not out_dir.is_dir():
        raise ResultsError(f"{out_dir}: --out is not a directory")
    for parent in out_dir.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ResultsError(f"{out_dir}: --out cannot be created: {parent} is a file, not a directory")
            if not out_dir.exists() and not os.access(parent, os.W_OK | os.X_OK):
                raise ResultsError(f"{out_dir}: --out cannot be created: {parent} is not writable")
            break


@dataclass
class ResumeInfo:
    """What check_resume found in an --out: the rows on disk, the content hashes run.json
    records (content_hashes, else its content_hash) of other scenario versions whose rows are
    kept, and the rows of each hash."""
    rows: int = 0
    other_hashes: list = dataclasses.field(default_factory=list)  # rows' content hashes other than this scenario's
    row_hashes: dict = dataclasses.field(default_factory=dict)
    previous_scenarios: dict = dataclasses.field(default_factory=dict)  # hash -> parsed scenario, for run.json

    def other_rows(self, current: str) -> int:
        """Rows of a scenario content other than `current`."""
        return sum(n for h, n in self.row_hashes.items() if h != current)


def _short(h: str) -> str:
    return h.split(":", 1)[-1][:12] if h else "(none)"


def check_resume(out_dir: Path, scenario: dict, version: str, engines: dict[str, str],
                 append_new: bool = False) -> ResumeInfo:
    """Refuse (ResultsError) to resume into `out_dir` unless its rows are of this run:
    run.json's content hash of the scenario, kickbench version and the engine versions of
    the backends both runs use must match, and every row's scenario_hash must be one run.json
    records. `append_new` accepts another scenario content (run.json's and the rows'); the
    versions must still match. Reads only; returns what it found (ResumeInfo)."""
    csv_path, meta_path = out_dir / "trials.csv", out_dir / "run.json"
    if out_dir.exists() and not out_dir.is_dir():
        raise ResultsError(f"{out_dir}: --out is not a directory")
    check_csv(csv_path)
    try:
        rows = read_rows(csv_path)
    except (UnicodeDecodeError, csv.Error, OSError) as e:
        raise ResultsError(f"{csv_path}: cannot be read as a trials.csv ({e}); use --rerun to start over") from None
    n = len(rows)
    if n == 0:
        return ResumeInfo()
    hint = "use --rerun to start over (its trials.csv is deleted) or another --out"
    try:
        meta = json.loads(meta_path.read_text())
    except FileNotFoundError:
        raise ResultsError(f"{out_dir}: trials.csv has {n} rows but there is no run.json to tell which scenario "
                           f"they are of; {hint}") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ResultsError(f"{meta_path}: not readable JSON ({e}); {hint}") from None
    if not isinstance(meta, dict) or "content_hash" not in meta:
        raise ResultsError(f"{meta_path}: no content hash (written by an older kickbench): cannot tell whether its "
                           f"{n} rows are of this scenario; {hint}")
    current = content_hash(scenario)
    changes, versions = [], []
    if meta["content_hash"] != current:
        old = meta.get("scenario")
        changes += scenario_changes(old, scenario) if isinstance(old, dict) else []
        changes = changes or [f"content hash {meta['content_hash']} -> {current}"]
    if meta.get("kickbench_version") != version:
        versions.append(f"kickbench version: {meta.get('kickbench_version')!r} -> {version!r}")
    old_engines = meta.get("engines") if isinstance(meta.get("engines"), dict) else {}
    for b in sorted(set(old_engines) & set(engines)):
        if old_engines[b] != engines[b]:
            versions.append(f"engine {b}: {old_engines[b]!r} -> {engines[b]!r}")
    if versions or (changes and not append_new):
        tail = "" if versions else (" (or --append-new: keep them and run only the trials not on disk, the file "
                                    "then mixing scenario versions)")
        raise ResultsError(f"{out_dir}: its {n} rows are of another run, refusing to resume into them; what changed: "
                           f"{'; '.join(changes + versions)}; {hint}{tail}"
                           + ("; --append-new accepts another scenario content, never another kickbench or "
                              "engine version" if versions and append_new else ""))
    recorded = meta.get("content_hashes")
    recorded = [h for h in recorded if isinstance(h, str)] if isinstance(recorded, list) else []
    recorded = recorded or [meta["content_hash"]]
    row_hashes: dict[str, int] = {}
    for r in rows:
        row_hashes[r.scenario_hash] = row_hashes.get(r.scenario_hash, 0) + 1
    foreign = {h: k for h, k in row_hashes.items() if h not in recorded}
    if foreign and not append_new:
        shown = ", ".join(f"{k} of {_short(h)}" for h, k in sorted(foreign.items(), key=lambda hk: -hk[1])[:3])
        raise ResultsError(f"{csv_path}: {sum(foreign.values())} of its {n} rows carry a scenario hash that run.json "
                           f"does not record ({shown}; run.json: {', '.join(map(_short, recorded))}): rows of another "
                           f"scenario content, refusing to resume into them; {hint}, or --append-new to keep them "
                           "(the file then mixes scenario versions)")
    previous = meta.get("previous_scenarios") if isinstance(meta.get("previous_scenarios"), dict) else {}
    if meta["content_hash"] != current and isinstance(meta.get("scenario"), dict):
        previous = dict(previous, **{meta["content_hash"]: meta["scenario"]})
    keep = [h for h in recorded + sorted(foreign) if h != current and h in row_hashes]
    return ResumeInfo(rows=n, other_hashes=keep, row_hashes=row_hashes,
                      previous_scenarios={h: v for h, v in previous.items() if h in keep})


def git_commit(root: Path | None = None) -> str:
    """HEAD of the checkout (with -dirty for uncommitted changes to tracked files). A copy
    without .git (e.g. the tree sent to a GPU machine) takes KICKBENCH_COMMIT from the caller."""
    import os
    root = root or Path(__file__).resolve().parents[1]
    if not (root / ".git").exists() and os.environ.get("KICKBENCH_COMMIT"):
        return os.environ["KICKBENCH_COMMIT"]
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=5)
        commit = out.stdout.strip() or "unknown"
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=5).stdout.strip()
        return commit + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def kickbench_version() -> str:
    """The version of this kickbench: pyproject.toml of the checkout, else the installed package's."""
    import tomllib
    pyproject = Path(__file__).resolve().parents[1] / "pyproject.toml"
    try:
        return str(tomllib.loads(pyproject.read_text())["project"]["version"])
    except (OSError, KeyError, tomllib.TOMLDecodeError):
        pass
    try:
        from importlib.metadata import version
        return version("kickbench")
    except Exception:  # noqa: BLE001 - not installed
        return "unknown"


def host_info() -> dict:
    return {"machine": platform.machine(), "node": platform.node(), "system": platform.system(),
            "python": platform.python_version(), "cpus": os.cpu_count()}


def write_run_json(path: Path, payload: dict) -> None:
    payload = dict(payload)
    payload.setdefault("written", datetime.now(timezone.utc).isoformat(timespec="seconds"))
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(payload, indent=2, default=_json_default) + "\n")
    tmp.replace(path)


def _json_default(o):
    if dataclasses.is_dataclass(o):
        return dataclasses.asdict(o)
    if isinstance(o, Path):
        return str(o)
    try:
        import numpy as np
        if isinstance(o, np.ndarray):
            return o.tolist()
        if isinstance(o, np.generic):
            return o.item()
    except ImportError:  # pragma: no cover
        pass
    raise TypeError(f"not JSON serialisable: {type(o)}")
