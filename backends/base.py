"""The backend interface: build the scene, reset, apply joint torques and step, observe.

A backend sees only core's engine-neutral description (`Scene`) and exchanges
engine-neutral arrays in the canonical joint order `core.robot.JOINT_NAMES`.
The controller never sees engine indices.

The contract, in full (docs/backends.md, "Adding one"):

- `Backend` (the ABC): what every engine implements and what the conformance suite
  (`kickbench.testing`) calls: `engine_version`, `build`, `reset`, `place_ball`,
  `joint_state`, `ball_state`, `step`, `observe`, `total_mass`, `ball_mass`; with
  shared defaults for `run_servo`, `turf_wrench`, `timestep`, `fastest_body`,
  `engine_warnings`, `striker_state` (raises: no striker) and `close`. Class
  attributes: `name`, `extra`, `cases`.
- Options: the constructor's keyword parameters whose default is a bool, int, float or
  str (`Backend.option_spec`) are the backend's options, set from a scenario's
  `[backend.<name>]` table or `kickbench run --backend-option`.
- Optional capabilities, as runtime-checkable protocols: `BatchedBackend` (runs many
  kick trials in one call; the runner gives it every kick cell) and `SettingsBackend`
  (speed/accuracy settings the run records in run.json and every report prints).
  `capabilities(backend)` names those a backend has.
"""
from __future__ import annotations

import inspect
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, NamedTuple, Protocol, runtime_checkable

import numpy as np

from ..core import turf
from ..core.robot import N_JOINTS, Scene
from ..core.servo import ServoHold, ServoParams

if TYPE_CHECKING:
    from ..core.controller import Controller
    from ..core.gait import Plan


@dataclass(frozen=True)
class ResetState:
    base_pos: np.ndarray  # (3,) trunk origin, world
    base_quat: np.ndarray  # (4,) w, x, y, z
    joint_q: np.ndarray  # (N_JOINTS,)
    ball_pos: np.ndarray  # (3,)
    ball_vel: np.ndarray | None = None
    joint_qd: np.ndarray | None = None
    base_linvel: np.ndarray | None = None
    striker_pos: np.ndarray | None = None  # (3,) world, centre of scene.striker; None: parked at STRIKER_PARK
    striker_vel: np.ndarray | None = None  # (3,) world; None: at rest


class Observation(NamedTuple):
    t: float
    joint_q: np.ndarray  # (N_JOINTS,)
    joint_qd: np.ndarray
    base_pos: np.ndarray  # (3,) trunk origin
    base_quat: np.ndarray  # (4,) w, x, y, z
    base_linvel: np.ndarray  # (3,) world
    gyro: np.ndarray  # (3,) trunk angular velocity, trunk frame
    ball_pos: np.ndarray
    ball_vel: np.ndarray  # (3,) world
    ball_angvel: np.ndarray  # (3,) world
    foot_contact: np.ndarray  # (2,) bool, left/right foot touches the floor


@dataclass(frozen=True)
class BackendOption:
    """One constructor option of a backend: its keyword, type and default."""

    name: str
    type: type  # bool, int, float or str
    default: Any

    def accepts(self, value: Any) -> bool:
        if self.type is float:
            return isinstance(value, (int, float)) and not isinstance(value, bool)
        if self.type is int:
            return isinstance(value, int) and not isinstance(value, bool)
        return isinstance(value, self.type)

    @property
    def kind(self) -> str:
        return {bool: "true or false", int: "an integer", float: "a number", str: "a string"}[self.type]

    def describe(self) -> str:
        return f"{self.name} ({self.kind}, default {self.default!r})"


OPTION_TYPES = (bool, int, float, str)  # what a TOML scalar holds


class Backend(ABC):
    """One physics engine. Subclasses set `name`, `extra` (the pip extra that
    installs the engine) and implement the abstract methods. Options are keyword
    parameters of the subclass's constructor (`option_spec`)."""

    name: ClassVar[str]
    extra: ClassVar[str]
    # The case kinds of a scenario ([[walk]], [[kick]]) the backend runs; a scenario naming
    # the backend with a case of another kind is refused when it is validated
    # (kickbench.scenario, through registry.backend_cases).
    cases: ClassVar[frozenset[str]] = frozenset({"walk", "kick"})

    def __init__(self) -> None:
        self.scene: Scene | None = None

    @classmethod
    def option_spec(cls) -> dict[str, BackendOption]:
        """The options a scenario's `[backend.<name>]` table (or `--backend-option`) may
        set: the constructor's keyword parameters whose default is a bool, int, float or
        str, typed by that default. A subclass may override this to declare others."""
        try:
            params = inspect.signature(cls.__init__).parameters.values()
        except (TypeError, ValueError):  # pragma: no cover - a C-level __init__
            return {}
        out = {}
        for p in params:
            if p.name == "self" or p.kind not in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY):
                continue
            if type(p.default) in OPTION_TYPES:
                out[p.name] = BackendOption(p.name, type(p.default), p.default)
        return out

    @classmethod
    @abstractmethod
    def engine_version(cls) -> str:
        """Version of the engine; raises ImportError when it is not installed."""

    @abstractmethod
    def build(self, scene: Scene) -> None:
        """Make the engine's model of `scene` (robot, ball, turf, timestep)."""

    @abstractmethod
    def reset(self, state: ResetState) -> None:
        """Put the robot and ball in `state`, at rest unless velocities are given; t = 0."""

    @abstractmethod
    def place_ball(self, pos: np.ndarray, vel: np.ndarray | None = None) -> None:
        """Put the ball at `pos` (world), not spinning, with velocity `vel` (default
        at rest), leaving the robot's state untouched."""

    @abstractmethod
    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        """(q, qd) of the joints, canonical order."""

    @abstractmethod
    def ball_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position, linear velocity, angular velocity), world frame."""

    @abstractmethod
    def total_mass(self) -> float:
        """The robot's mass as the engine integrates it, kg (the conformance suite checks it
        against the description)."""

    @abstractmethod
    def ball_mass(self) -> float:
        """The ball's mass as the engine integrates it, kg."""

    def striker_state(self) -> tuple[np.ndarray, np.ndarray]:
        """(position, linear velocity) of the striker's centre, world frame."""
        raise NotImplementedError(f"{self.name}: no striker support")

    def _require_striker(self) -> None:
        if self.scene is None or self.scene.striker is None:
            raise ValueError(f"{self.name}: the scene has no striker (build it with Scene(striker=Striker(...)))")

    @abstractmethod
    def step(self, torques: np.ndarray, ball_force: np.ndarray, ball_torque: np.ndarray) -> None:
        """Apply joint torques (canonical order) and a world-frame force/torque on
        the ball centre for one physics step, then advance one step."""

    @abstractmethod
    def observe(self) -> Observation:
        """Full engine-neutral observation."""

    def close(self) -> None:  # pragma: no cover - engines without resources
        pass

    # -- physical sanity (kickbench.sim checks these every control tick) ----------
    def fastest_body(self) -> tuple[str, float] | None:
        """(name, speed m/s) of the robot body whose origin moves fastest, or None
        where the engine gives no per-body velocities (the trial layer then bounds the
        trunk's). Observes only."""
        return None

    def engine_warnings(self) -> list[tuple[str, int, bool]]:
        """The engine's warnings since the last reset: (name, count, non_finite),
        non_finite when the engine found a non-finite state. None by default."""
        return []

    # -- shared behaviour, the same on every engine --------------------------
    @property
    def timestep(self) -> float:
        return self.scene.timestep

    def turf_wrench(self) -> tuple[np.ndarray, np.ndarray]:
        pos, vel, angvel = self.ball_state()
        b = self.scene.ball
        f, m = turf.rolling_resistance_floats(pos, vel, angvel, b.radius, b.mass, b.inertia,
                                              self.scene.turf.rolling_deceleration)
        return np.array(f), np.array(m)

    def run_servo(self, q_ref: np.ndarray, servo: ServoParams, n_steps: int,
                  qd_ref: np.ndarray | None = None, tau_ff: np.ndarray | None = None) -> None:
        """Hold joint targets `q_ref` for `n_steps` physics steps, computing the
        servo torques (core.servo.joint_torque: in actuator space where the robot has an
        actuator map) and the turf wrench at every step. `qd_ref` / `tau_ff`: optional
        feed-forward (joint velocity reference, joint torques), off by default."""
        hold = ServoHold(servo, q_ref, qd_ref, tau_ff)  # joint_torque, its constant part once
        for _ in range(n_steps):
            q, qd = self.joint_state()
            tau = hold.torque(q, qd)
            f, m = self.turf_wrench()
            self.step(tau, f, m)


# -- optional capabilities ---------------------------------------------------------
@runtime_checkable
class BatchedBackend(Protocol):
    """A backend that runs many kick trials in one call (MJX). The runner hands it all of
    a scenario's kick cells at once (kickbench.batch_kicks turns them into stacked plans
    and ball placements) instead of one worker process per trial; it runs no walk cases
    (its `cases`). `batched` is True; `chunk_size` trials go to the device per call."""

    batched: bool
    chunk_size: int

    def simulate_batch(self, controller: "Controller", plans: "Plan", ball_pos, duration: float, *,
                       ball_place: Any = None, chunk_size: int | None = None) -> Any:
        """Every trial of the stacked `plans` for `duration` s; arrays per trial (MJX: BatchResult)."""
        ...


@runtime_checkable
class SettingsBackend(Protocol):
    """A backend with speed/accuracy settings worth recording: the runner writes
    `settings()` to run.json's backend_settings and every report prints them."""

    def settings(self) -> dict[str, Any]:
        ...


def is_batched(backend: Any) -> bool:
    """Whether a backend class or instance batches trials: `batched` set True and a
    `simulate_batch` method (a class cannot be checked against BatchedBackend, whose
    chunk_size is an instance attribute)."""
    return getattr(backend, "batched", False) is True and callable(getattr(backend, "simulate_batch", None))


def capabilities(backend: Any) -> frozenset[str]:
    """The optional capabilities of a backend instance: "batched", "settings"."""
    found = set()
    if is_batched(backend) and isinstance(backend, BatchedBackend):
        found.add("batched")
    if isinstance(backend, SettingsBackend):
        found.add("settings")
    return frozenset(found)


assert N_JOINTS == 20
