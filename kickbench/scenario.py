"""Scenario files (TOML) parsed into frozen dataclasses, with validation.

Every error names the file, the key, the value and what is allowed, and
nothing is run or written when a scenario is invalid.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .kick_scenario import KickApproach, KickGait, Placements, parse_kicks
from .toml_table import ScenarioError, _Table, in_range  # noqa: F401  (ScenarioError: kickbench.scenario.ScenarioError)


@dataclass(frozen=True)
class Walk:
    name: str
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    duration_s: float | None = None  # walk for this long, or
    steps: int | None = None  # this many steps


@dataclass(frozen=True)
class GaitSettings:
    step_hz: float = 2.4
    double_support: float = 0.2
    lift: float = 0.045
    foot_y: float = 0.10


@dataclass(frozen=True)
class BallSettings:
    radius: float = 0.11
    mass: float = 0.43
    restitution: float = 0.6
    pressure: float = 0.8e5  # Pa, gauge: the soft engines' contact stiffness (core/calibration.py)


@dataclass(frozen=True)
class TurfSettings:
    rolling_deceleration: float = 0.30
    friction: float = 0.8


@dataclass(frozen=True)
class Scenario:
    path: str
    name: str
    description: str
    backends: tuple[str, ...] = ("mujoco",)
    trials: int = 1
    seed: int = 0
    timestep: float = 0.001  # s: core.robot.Scene().timestep
    robot: str = "adult135"  # core.robot.robot_by_name: the links' actuation (serial or as built)
    gait: GaitSettings = GaitSettings()
    ball: BallSettings = BallSettings()
    turf: TurfSettings = TurfSettings()
    walks: tuple[Walk, ...] = ()
    kicks: tuple[KickApproach, ...] = ()  # kick approaches, see kickbench.kick_scenario
    placements: Placements | None = None
    kick_gait: KickGait | None = None
    # [backend.<name>] tables: ((backend, ((option, value), ...)), ...), sorted, checked against
    # each backend's constructor options (registry.check_options); passed to its constructor
    backend_options: tuple[tuple[str, tuple[tuple[str, Any], ...]], ...] = ()

    def options_for(self, backend: str) -> dict[str, Any]:
        """The constructor options of `backend` ([backend.<name>], --backend-option)."""
        return dict(next((o for b, o in self.backend_options if b == backend), ()))


CONTROL_PERIOD = 0.01  # s: core.controller.ControllerConfig.dt, the period the physics steps must divide
TIMESTEP_MAX = 0.001  # s: the largest timestep shown to resolve the ball contact (reports/physics/physics.md:
#   at 0.002 s MuJoCo's rebound of a 1 m drop spreads over 0.506-0.687 with the impact's step phase)


def _divides_control_period(v: float) -> bool:
    n = round(CONTROL_PERIOD / v)
    return n >= 1 and abs(n * v - CONTROL_PERIOD) <= 1e-9 * CONTROL_PERIOD


def _reject_non_finite(path: str, value: Any, key: str = "") -> None:
    """tomllib reads inf and nan as floats: refuse them anywhere, naming the key."""
    if isinstance(value, float) and not math.isfinite(value):
        raise ScenarioError(f"{path}: key '{key}' = {value!r}: expected a finite number (inf and nan are not allowed)")
    if isinstance(value, dict):
        for k, v in value.items():
            _reject_non_finite(path, v, f"{key}.{k}" if key else str(k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _reject_non_finite(path, v, f"{key}[{i}]")


# --- parsing --------------------------------------------------------------------
SCENARIO_MAX_BYTES = 1 << 20  # a scenario is a page of TOML; anything larger is not one


def load(path: str | Path) -> Scenario:
    """Parse a scenario file. Whatever the path is (missing, a directory, a FIFO or device,
    unreadable, too large, not UTF-8, not TOML) is one ScenarioError naming it; a FIFO is
    never opened (stat first: opening one blocks until a writer comes)."""
    import stat as st
    path = Path(path)
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such scenario file") from None
    except OSError as e:
        raise ScenarioError(f"{path}: cannot read the scenario file: {e.strerror or e}") from None
    if st.S_ISDIR(mode):
        raise ScenarioError(f"{path}: is a directory, expected a scenario file (.toml)")
    if not st.S_ISREG(mode):
        kind = "a FIFO (named pipe)" if st.S_ISFIFO(mode) else "a socket" if st.S_ISSOCK(mode) else \
            "a device" if st.S_ISCHR(mode) or st.S_ISBLK(mode) else "not a regular file"
        raise ScenarioError(f"{path}: is {kind}, expected a regular scenario file (.toml)")
    try:
        with open(path, "rb") as f:
            raw = f.read(SCENARIO_MAX_BYTES + 1)
    except OSError as e:
        raise ScenarioError(f"{path}: cannot read the scenario file: {e.strerror or e}") from None
    if len(raw) > SCENARIO_MAX_BYTES:
        raise ScenarioError(f"{path}: larger than {SCENARIO_MAX_BYTES} bytes: not a scenario file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        line = raw[:e.start].count(b"\n") + 1
        raise ScenarioError(f"{path}: not UTF-8 text (byte {raw[e.start]:#04x} at offset {e.start}, line {line}): "
                            "a scenario is a UTF-8 TOML file") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{path}: not valid TOML: {e}") from None
    return parse(data, str(path))


def check_backend_cases(path: str, backends, walks, kicks) -> None:
    """Refuse a backend that cannot run a kind of case the scenario has (its `cases`:
    MJX runs [[kick]] cases only)."""
    from .backends.registry import backend_cases
    from .kick_scenario import check_backend_kicks

    check_backend_kicks(path, backends, kicks)  # lateral / omnidirectional kicks: CPU backends only
    for kind, cases in (("walk", walks), ("kick", kicks)):
        if not cases:
            continue
        for b in backends:
            runs = backend_cases(b)
            if runs is not None and kind not in runs:
                only = " and ".join(f"[[{k}]]" for k in sorted(runs)) or "no"
                raise ScenarioError(
                    f"{path}: key 'scenario.backends' = {b!r}: backend {b!r} runs {only} cases only, and the "
                    f"scenario has [[{kind}]] cases ({', '.join(c.name for c in cases)}): run those on one of "
                    f"{', '.join(n for n in sorted(_backend_names()) if kind in (backend_cases(n) or ()))}")


def _backend_names():
    from .backends.registry import _targets
    return _targets()


def parse(data: dict, path: str = "<scenario>") -> Scenario:
    from .backends.registry import _targets  # names only; engines are not imported

    root = _Table(path, "", data)
    _reject_non_finite(path, data)
    head = root.sub("scenario")
    name = head.get("name", str, check=lambda s: bool(s.strip()), allowed="a non-empty string")
    description = head.get("description", str, "")
    known = sorted(_targets())
    backends = head.get("backends", list, ["mujoco"], allowed=f"a list of backend names from {known}")
    if not backends:
        head.fail("scenario.backends", backends, f"a non-empty list of backend names from {known}")
    for b in backends:
        if b not in known:
            head.fail("scenario.backends", b, f"one of {known}")
        if backends.count(b) > 1:
            head.fail("scenario.backends", backends, f"each backend once ({b!r} is named {backends.count(b)} times)")
    trials = head.get("trials", int, 1, check=lambda v: 1 <= v <= 100000, allowed="an integer from 1 to 100000")
    seed = head.get("seed", int, 0, check=lambda v: v >= 0, allowed="an integer >= 0")
    head.done()

    phys = root.sub("physics")
    timestep = phys.get("timestep", float, 0.001,
                        check=lambda v: 1e-4 <= v <= TIMESTEP_MAX and _divides_control_period(v),
                        allowed=f"a timestep from 0.0001 to {TIMESTEP_MAX} s that divides the {CONTROL_PERIOD} s "
                                "control period (0.01 / n: 0.001, 0.0005, 0.0004, 0.00025, 0.0002, ...); 0.002 s "
                                "already makes the ball's restitution depend on the impact's step phase "
                                "(reports/physics/physics.md)")
    phys.done()

    from .core.robot import ROBOT_NAMES  # the registry of robot variants (core/robot.py)
    rb = root.sub("robot")
    robot = rb.get("name", str, "adult135", check=lambda v: v in ROBOT_NAMES,
                   allowed=f"a robot name, one of {list(ROBOT_NAMES)}")
    rb.done()

    g = root.sub("gait")
    gait = GaitSettings(
        step_hz=g.get("step_hz", float, 2.4, check=in_range(0.3, 5.0), allowed="a step frequency from 0.3 to 5 Hz"),
        double_support=g.get("double_support", float, 0.2, check=in_range(0.0, 0.6),
                             allowed="a fraction of the step from 0 to 0.6"),
        lift=g.get("lift", float, 0.045, check=in_range(0.0, 0.15), allowed="a swing height from 0 to 0.15 m"),
        foot_y=g.get("foot_y", float, 0.10, check=in_range(0.086, 0.2),
                     allowed="a half stance width from 0.086 m (feet touching) to 0.2 m"))
    g.done()

    b = root.sub("ball")
    ball = BallSettings(
        radius=b.get("radius", float, 0.11, check=in_range(0.03, 0.3), allowed="a ball radius from 0.03 to 0.3 m"),
        mass=b.get("mass", float, 0.43, check=in_range(0.05, 2.0), allowed="a ball mass from 0.05 to 2 kg"),
        restitution=b.get("restitution", float, 0.6, check=lambda v: 0.0 < v < 1.0,
                          allowed="a restitution strictly between 0 and 1"),
        pressure=b.get("pressure", float, 0.8e5, check=in_range(2e4, 2e5),
                       allowed="a gauge pressure from 20000 to 200000 Pa (FIFA: 60000-111000)"))
    b.done()

    t = root.sub("turf")
    turf = TurfSettings(
        rolling_deceleration=t.get("rolling_deceleration", float, 0.30, check=in_range(0.01, 5.0),
                                   allowed="a rolling deceleration from 0.01 to 5 m/s^2"),
        friction=t.get("friction", float, 0.8, check=in_range(0.05, 2.0), allowed="a friction from 0.05 to 2"))
    t.done()

    walks = []
    root.seen.add("walk")
    raw_walks = data.get("walk", [])
    if not isinstance(raw_walks, list):
        root.fail("walk", raw_walks, "an array of tables [[walk]]")
    for i, w in enumerate(raw_walks):
        tw = _Table(path, f"walk[{i}]", w)
        wname = tw.get("name", str, check=lambda v: bool(v.strip()), allowed="a non-empty case name")
        vel = tw.vector("velocity", 3, (0.0, 0.0, 0.0), allowed="[vx m/s, vy m/s, yaw rate rad/s]")
        if abs(vel[0]) > 0.4 or abs(vel[1]) > 0.2 or abs(vel[2]) > 1.0:
            tw.fail(f"walk[{i}].velocity", list(vel), "|vx| <= 0.4 m/s, |vy| <= 0.2 m/s, |yaw rate| <= 1 rad/s")
        duration = tw.get("duration_s", float, None, check=in_range(0.5, 600.0), allowed="a duration from 0.5 to 600 s")
        steps = tw.get("steps", int, None, check=in_range(1, 2000), allowed="a step count from 1 to 2000")
        tw.done()  # a misspelt key is named as unknown before the duration / steps check blames it
        if (duration is None) == (steps is None):
            tw.fail(f"walk[{i}]", w, "exactly one of 'duration_s' or 'steps'")
        walks.append(Walk(wname, vel, duration, steps))

    kicks, placements, kick_gait = parse_kicks(root, data, path, robot, ball.radius)  # kick approaches and placements (their own keys)
    backend_options = parse_backend_options(root.sub("backend"), known)
    root.done()
    for i, k in enumerate(kicks):  # kick_scenario reads the name; an empty one is refused here
        if not k.name.strip():
            raise ScenarioError(f"{path}: key 'kick[{i}].name' = {k.name!r}: expected a non-empty case name")
    if not walks and not kicks:
        raise ScenarioError(f"{path}: the scenario has no [[walk]] and no [[kick]] entries: nothing to run")
    names = [w.name for w in walks] + [k.name for k in kicks]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise ScenarioError(f"{path}: duplicate case name {sorted(dup)[0]!r} in [[walk]]/[[kick]]: names must be unique")
    check_backend_cases(path, backends, walks, kicks)
    return Scenario(path=path, name=name, description=description, backends=tuple(backends), trials=trials,
                    seed=seed, timestep=timestep, robot=robot, gait=gait, ball=ball, turf=turf, walks=tuple(walks),
                    kicks=tuple(kicks), placements=placements, kick_gait=kick_gait, backend_options=backend_options)


def _frozen(v):
    return tuple(_frozen(x) for x in v) if isinstance(v, list) else v


def backend_options_tuple(options: dict[str, dict[str, Any]]) -> tuple:
    """Scenario.backend_options from {backend: {option: value}}: sorted, empty ones left out."""
    return tuple((b, tuple(sorted((k, _frozen(v)) for k, v in o.items()))) for b, o in sorted(options.items()) if o)


def parse_backend_options(table: _Table, known: list[str]) -> tuple:
    """The [backend.<name>] tables: one per backend (any registered one, run or not), each
    key an option of that backend's constructor (registry.check_options: an unknown key or a
    value of the wrong type names the file, the key and the options the backend takes)."""
    from .backends.registry import BackendOptionError, check_options

    found = {}
    for name, options in table.data.items():
        table.seen.add(name)
        if name not in known:
            table.fail(f"backend.{name}", options, f"a table [backend.NAME] of a backend's options, NAME one of {known}")
        if not isinstance(options, dict):
            table.fail(f"backend.{name}", options, f"a table [backend.{name}] of {name!r}'s constructor options")
        try:
            found[name] = check_options(name, options, table.path)
        except BackendOptionError as e:
            raise ScenarioError(str(e)) from None
    return backend_options_tuple(found)

