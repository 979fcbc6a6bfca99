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
    engine_version: str = ""
    commit: str = ""

    @classmethod
    def columns(cls) -> list[str]:
        return [f.name for f in fields(cls)]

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


def append_row(path: Path, row: TrialRow) -> None:
    """Append one row (header first if the file is new) and flush it to disk,
    so an interrupted run loses no finished trial."""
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
    """Rows of a trials.csv; a half-written last line (killed mid-write) is dropped."""
    if not path.exists():
        return []
    types = TrialRow.types()
    rows = []
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        for rec in reader:
            if any(v is None for v in rec.values()) or None in rec:
                continue
            try:
                rows.append(TrialRow(**{k: _parse(v, types[k]) for k, v in rec.items() if k in types}))
            except (TypeError, ValueError):
                continue
    return rows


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
