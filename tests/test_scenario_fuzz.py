"""Issue 12, property-based: mutations of the shipped scenarios' parsed TOML (unknown
and misspelt keys at every level, wrong types, non-finite and out-of-range numbers,
deleted keys, infeasible geometry) are either a valid Scenario or a ScenarioError that
names a key, never another exception. Parse only (no simulation), so it runs in
seconds; plus a few valid mutations run as real 1-trial MuJoCo trials whose rows are
physically sane or failed with an error."""
import copy
import math
import tomllib
from dataclasses import fields

import pytest

pytest.importorskip("hypothesis", reason="hypothesis is in kickbench's test extra: pip install -e '.[test]'")
from hypothesis import HealthCheck, given, reject, settings  # noqa: E402
from hypothesis import strategies as st

from kickbench.cli import SCENARIO_DIR
from kickbench.scenario import ScenarioError, parse

BASES = {name: tomllib.loads((SCENARIO_DIR / f"{name}.toml").read_text())
         for name in ("paper_table1", "walk", "placement_random", "walking_kick")}

WEIRD = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**20, 10**20), st.booleans(),
    st.text(max_size=8), st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=4),
    st.builds(list), st.builds(dict), st.dictionaries(st.text(max_size=5), st.integers(), max_size=2),
    st.sampled_from([0, -1, 0.0, -0.0, 1e-300, 1e300, -1e300, 0.11, 0.3, 1e-9, 3.87, 100.0]))


def _tables(d, path=()):
    """(path, table) of every table in the document, arrays of tables included."""
    yield path, d
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _tables(v, path + (k,))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for i, x in enumerate(v):
                yield from _tables(x, path + (k, i))


def _misspell(data, key: str) -> str:
    i = data.draw(st.integers(0, max(0, len(key) - 1)))
    how = data.draw(st.sampled_from(["drop", "double", "upper", "swap"]))
    if how == "drop" and len(key) > 1:
        return key[:i] + key[i + 1:]
    if how == "upper":
        return key[:i] + key[i:].capitalize()
    if how == "swap" and i + 1 < len(key):
        return key[:i] + key[i + 1] + key[i] + key[i + 2:]
    return key[:i] + key[i] * 2 + key[i + 1:]


def _mutate(data, doc: dict) -> list[str]:
    """Apply one mutation in place; returns the key names it touched."""
    tables = list(_tables(doc))
    path, table = data.draw(st.sampled_from(tables))
    op = data.draw(st.sampled_from(["unknown", "misspell", "value", "number", "delete", "table"]))
    keys = sorted(table)
    if op == "unknown" or not keys:
        k = data.draw(st.text(min_size=1, max_size=10))
        table[k] = data.draw(WEIRD)
        return [k]
    k = data.draw(st.sampled_from(keys))
    if op == "misspell":
        new = _misspell(data, k)
        table[new] = table.pop(k)
        return [k, new]
    if op == "value":
        table[k] = data.draw(WEIRD)
    elif op == "number":  # a number near, far from or beyond what is allowed
        v = table[k]
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            f = data.draw(st.sampled_from([-1.0, 0.0, 0.5, 0.99, 1.01, 2.0, 10.0, 1e6, math.inf, math.nan]))
            table[k] = type(v)(v * f) if isinstance(v, int) and math.isfinite(v * f) else float(v) * f
        elif isinstance(v, list) and v and all(isinstance(x, (int, float)) for x in v):
            j = data.draw(st.integers(0, len(v) - 1))
            v[j] = data.draw(st.floats(allow_nan=True, allow_infinity=True))
        else:
            table[k] = data.draw(WEIRD)
    elif op == "delete":
        del table[k]
    else:  # a table where a value was, or a value where a table was
        table[k] = {} if not isinstance(table[k], dict) else data.draw(WEIRD)
    return [k]


def _names_a_key(msg: str, touched: list[str]) -> bool:
    return "key '" in msg or any(str(k) in msg for k in touched if str(k))


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
@given(st.data())
def test_every_mutation_is_a_scenario_or_a_refusal_naming_a_key(data):
    name = data.draw(st.sampled_from(sorted(BASES)))
    doc = copy.deepcopy(BASES[name])
    touched = []
    for _ in range(data.draw(st.integers(1, 3))):
        touched += _mutate(data, doc)
    try:
        sc = parse(doc, f"{name}.toml")
    except ScenarioError as e:
        msg = str(e)
        assert msg.startswith(f"{name}.toml: ") and _names_a_key(msg, touched), msg
        return
    # valid: every number in the result is finite
    def finite(v):
        if isinstance(v, float):
            assert math.isfinite(v), (sc, v)
        elif isinstance(v, (tuple, list)):
            for x in v:
                finite(x)
        elif hasattr(v, "__dataclass_fields__"):
            for f in fields(v):
                finite(getattr(v, f.name))
    finite(sc)


# --- a few valid mutations, run --------------------------------------------------------
MINI = tomllib.loads("""
[scenario]
name = "fuzz_run"
seed = 4
[kick_gait]
steps_before = 1
walk_after_s = 0.3
timeout_s = 3.0
[placement]
kind = "fixed"
x_b = 0.2
[[walk]]
name = "walk"
velocity = [0.1, 0.0, 0.0]
duration_s = 0.6
[[kick]]
name = "mi"
approach = "max_impulse"
[[kick]]
name = "wf"
approach = "waveform"
""")
NUMERIC = [("ball", "radius"), ("ball", "mass"), ("ball", "restitution"), ("turf", "friction"),
           ("gait", "step_hz"), ("placement", "x_b"), ("kick", 0, "omega_k"), ("kick", 0, "theta_ext"),
           ("kick", 0, "alpha_scale"), ("kick", 1, "forward"), ("kick", 1, "lift"), ("walk", 0, "duration_s")]
DEFAULTS = {"radius": 0.11, "mass": 0.43, "restitution": 0.6, "friction": 0.8, "step_hz": 2.4, "omega_k": 3.87,
            "theta_ext": 0.15, "alpha_scale": 1.0, "forward": 0.2, "lift": 0.03}
SANE_FLOATS = ("ball_distance_m", "launch_speed_mps", "ball_speed_after_contact_mps", "ball_speed3d_after_contact_mps",
               "peak_foot_speed_mps", "foot_speed_at_contact_mps", "rolling_speed_mps", "distance_travelled_m")


@pytest.mark.skipif(pytest.importorskip("mujoco") is None, reason="mujoco")
@settings(max_examples=3, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(st.data())
def test_valid_mutations_run_physically_sane(data):
    from kickbench import runner
    doc = copy.deepcopy(MINI)
    for _ in range(2):
        path = data.draw(st.sampled_from(NUMERIC))
        t = doc
        for p in path[:-1]:
            t = t.setdefault(p, {}) if isinstance(p, str) else t[p]
        old = t.get(path[-1], DEFAULTS.get(path[-1], 0.2))
        t[path[-1]] = float(old) * data.draw(st.floats(0.4, 2.5))
    try:
        sc = parse(doc, "fuzz.toml")
    except ScenarioError:
        reject()
    runner._BACKENDS.clear()
    for cell in runner.cells_for(sc, ["mujoco"], 1):
        row = runner.run_cell(sc, cell)
        if not row.ok:
            assert row.error, row
            continue
        for name in SANE_FLOATS:
            v = getattr(row, name)
            assert math.isnan(v) or (math.isfinite(v) and abs(v) < 1e3), (name, v, row)
        for name in ("launch_speed_mps", "ball_speed3d_after_contact_mps", "rolling_speed_mps"):
            v = getattr(row, name)
            assert math.isnan(v) or v < 40.0, (name, v, row)
        assert math.isfinite(row.sim_time_s) and row.sim_time_s > 0


@settings(max_examples=100, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(raw=st.one_of(st.binary(max_size=200),
                     st.text(max_size=200).map(lambda t: t.encode("utf-16")),
                     st.sampled_from(sorted(BASES)).flatmap(
                         lambda n: st.integers(0, 2000).map(
                             lambda i, n=n: (SCENARIO_DIR / f"{n}.toml").read_bytes()[:i] + b"\xff\x00"))))
def test_any_bytes_are_a_scenario_or_one_refusal(tmp_path_factory, raw):
    """A scenario file of any bytes (binary, UTF-16, a shipped file cut and followed by
    junk) is read by load(): a Scenario or a ScenarioError naming the file."""
    from kickbench.scenario import load
    p = tmp_path_factory.mktemp("bytes") / "s.toml"
    p.write_bytes(raw)
    try:
        load(p)
    except ScenarioError as e:
        assert str(e).startswith(f"{p}: "), e
