"""Backends by name: the built-in ones and third-party ones registered through
the entry-point group `kickbench.backends`. An engine that is not installed is
listed as unavailable with the extra that installs it; it never crashes an import."""
from __future__ import annotations

import importlib
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Any

from .base import Backend, BackendOption

ENTRY_POINT_GROUP = "kickbench.backends"
BUILTIN = {
    "mujoco": ("kickbench.backends.mujoco_backend:MujocoBackend", "mujoco"),
    "pybullet": ("kickbench.backends.pybullet_backend:PybulletBackend", "pybullet"),
    "dart": ("kickbench.backends.dart_backend:DartBackend", "dart"),
    "mjx": ("kickbench.backends.mjx_backend:MjxBackend", "mjx"),
    "warp": ("kickbench.backends.warp_backend:WarpBackend", "warp"),  # MuJoCo Warp through MJX (docs/warp.md)
}


class BackendUnavailable(RuntimeError):
    pass


@dataclass(frozen=True)
class BackendInfo:
    name: str
    target: str  # "module:Class"
    extra: str
    available: bool
    version: str  # engine version, or why it is unavailable


def _targets() -> dict[str, tuple[str, str]]:
    found = dict(BUILTIN)
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name not in found:
            found[ep.name] = (ep.value, ep.name)
    return found


def distribution(name: str) -> str | None:
    """The distribution (pip package) whose entry point registers plug-in `name`, from
    importlib.metadata; None for a built-in or an unknown name."""
    if name in BUILTIN:
        return None
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name == name:
            dist = getattr(ep, "dist", None)
            return dist.metadata["Name"] if dist is not None and dist.metadata["Name"] else None
    return None


def _load(target: str) -> type[Backend]:
    module, _, cls = target.partition(":")
    return getattr(importlib.import_module(module), cls)


def backend_info(name: str) -> BackendInfo:
    targets = _targets()
    if name not in targets:
        raise BackendUnavailable(f"unknown backend {name!r}; known: {', '.join(sorted(targets))}")
    target, extra = targets[name]
    # a built-in engine comes with kickbench's extra; a plug-in with the distribution that registered it
    if name in BUILTIN:
        hint = f"pip install 'kickbench[{extra}]'"
    else:
        dist = distribution(name)
        where = f"the '{ENTRY_POINT_GROUP}' entry point {name!r} = {target}"
        hint = (f"reinstall {dist} (pip install --force-reinstall {dist}), the distribution that registers {where}"
                if dist else f"reinstall the distribution that registers {where}")
    try:
        cls = _load(target)
        version = cls.engine_version()
        return BackendInfo(name, target, getattr(cls, "extra", extra), True, version)
    except ModuleNotFoundError as e:
        if e.name and e.name.startswith("kickbench.backends.") and e.name.split(".")[-1] == target.split(":")[0].split(".")[-1]:
            return BackendInfo(name, target, extra, False, "not implemented in this version")
        return BackendInfo(name, target, extra, False, f"not installed ({e.name}): {hint}")
    except ImportError as e:
        return BackendInfo(name, target, extra, False, f"import failed ({e}): {hint}")


def fidelity(name: str) -> dict[str, str]:
    """What the backend cannot represent and what it does instead: its module's
    FIDELITY dict (empty when the module has none)."""
    target, _ = _targets()[name]
    module = importlib.import_module(target.partition(":")[0])
    return dict(getattr(module, "FIDELITY", {}))


def backend_cases(name: str) -> frozenset[str] | None:
    """The case kinds ("walk", "kick") backend `name` runs (its class's `cases`), or None
    when it is unknown or cannot be imported (running it then fails with the reason).
    Imports the backend's module, not its engine (engines are imported lazily)."""
    targets = _targets()
    if name not in targets:
        return None
    try:
        cls = _load(targets[name][0])
    except Exception:  # an unavailable plug-in: refused, with its reason, when a run needs it
        return None
    return frozenset(getattr(cls, "cases", frozenset({"walk", "kick"})))


def backend_option_spec(name: str) -> dict[str, BackendOption] | None:
    """The options backend `name`'s constructor takes (Backend.option_spec), or None when
    it is unknown or cannot be imported (running it then fails with the reason). Imports
    the backend's module, not its engine."""
    targets = _targets()
    if name not in targets:
        return None
    try:
        cls = _load(targets[name][0])
    except Exception:
        return None
    spec = getattr(cls, "option_spec", None)
    return dict(spec()) if callable(spec) else {}


class BackendOptionError(ValueError):
    """An option a backend does not take, or a value of the wrong type."""


def check_options(name: str, options: dict[str, Any], source: str = "backend options") -> dict[str, Any]:
    """`options` checked against backend `name`'s option_spec: an unknown key or a value of
    the wrong type is a BackendOptionError naming `source`, the key and what is allowed.
    Ints are accepted for float options (and become floats). Unchecked (returned as given)
    when the backend cannot be imported."""
    spec = backend_option_spec(name)
    if spec is None:
        return dict(options)
    allowed = ", ".join(o.describe() for o in spec.values()) or "none"
    out = {}
    for key, value in options.items():
        opt = spec.get(key)
        if opt is None:
            raise BackendOptionError(f"{source}: unknown key 'backend.{name}.{key}': backend {name!r} takes "
                                     + (f"the options {allowed}" if spec else "no options"))
        if not opt.accepts(value):
            raise BackendOptionError(f"{source}: key 'backend.{name}.{key}' = {value!r}: expected "
                                     f"{opt.kind} (backend {name!r} takes the options "
                                     f"{allowed})")
        out[key] = float(value) if opt.type is float else value
    return out


def list_backends() -> list[BackendInfo]:
    return [backend_info(n) for n in _targets()]


def get_backend(name: str, options: dict[str, Any] | None = None) -> Backend:
    """An instance of backend `name`, its constructor given `options` (checked:
    check_options; BackendOptionError)."""
    info = backend_info(name)
    if not info.available:
        raise BackendUnavailable(f"backend {name!r} is unavailable: {info.version}")
    return _load(info.target)(**check_options(name, options or {}))
