"""Reading one TOML table with validation: every error names the file, the key,
the value and what is allowed (ScenarioError). The scenario modules
(kickbench.scenario, kickbench.kick_scenario) parse their sections with it."""
from __future__ import annotations

import math
from typing import Any, Callable


class ScenarioError(ValueError):
    pass


# --- validation helpers -----------------------------------------------------------
class _Table:
    """Reads keys from one TOML table and rejects anything it does not know."""

    def __init__(self, path: str, where: str, data: Any):
        self.path, self.where = path, where
        if not isinstance(data, dict):
            self.fail(where, data, "a table")
        self.data = dict(data)
        self.seen: set[str] = set()

    def fail(self, key: str, value: Any, allowed: str):
        raise ScenarioError(f"{self.path}: key '{key}' = {value!r}: expected {allowed}")

    def _key(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def get(self, key: str, kind: type | tuple, default: Any = ..., check: Callable[[Any], bool] | None = None,
            allowed: str = "") -> Any:
        self.seen.add(key)
        if key not in self.data:
            if default is ...:
                raise ScenarioError(f"{self.path}: missing key '{self._key(key)}' ({allowed or _type_name(kind)})")
            return default
        value = self.data[key]
        kinds = kind if isinstance(kind, tuple) else (kind,)
        ok_type = any(_is(value, k) for k in kinds)
        if not ok_type:
            self.fail(self._key(key), value, allowed or _type_name(kind))
        if float in kinds and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if isinstance(value, float) and not math.isfinite(value):
            self.fail(self._key(key), value, allowed or "a finite number")
        if check is not None and not check(value):
            self.fail(self._key(key), value, allowed)
        return value

    def vector(self, key: str, n: int, default: Any = ..., allowed: str = "") -> tuple[float, ...]:
        v = self.get(key, list, default, allowed=allowed or f"a list of {n} numbers")
        if v is default:
            return tuple(default)
        if len(v) != n or not all(_is(x, float) for x in v):
            self.fail(self._key(key), v, allowed or f"a list of {n} numbers")
        return tuple(float(x) for x in v)

    def sub(self, key: str) -> "_Table":
        self.seen.add(key)
        return _Table(self.path, self._key(key), self.data.get(key, {}))

    def done(self) -> None:
        unknown = sorted(set(self.data) - self.seen)
        if unknown:
            raise ScenarioError(f"{self.path}: unknown key '{self._key(unknown[0])}'; allowed keys here: "
                                f"{', '.join(sorted(self.seen))}")


def _is(value: Any, kind: type) -> bool:
    if kind is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if kind is int:
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, kind)


def _type_name(kind) -> str:
    kinds = kind if isinstance(kind, tuple) else (kind,)
    names = {float: "a number", int: "an integer", str: "a string", bool: "true or false", list: "a list",
             dict: "a table"}
    return " or ".join(names.get(k, k.__name__) for k in kinds)


def positive(v) -> bool:
    return v > 0


def in_range(lo: float, hi: float) -> Callable[[float], bool]:
    return lambda v: lo <= v <= hi
