"""MJX backend: the MuJoCo scene on JAX, the same controller jitted and vmapped.

Split by concern:
- backends/mjx_model.py: the speed settings (`MjxOptions`), the model surgery they
  imply, the device model and its indices (`MjxModel`);
- backends/mjx_loop.py: the closed loop, one pure jitted program per (batch size,
  horizon, plan size, devices) shape over a typed carry (`Carry`, `Outcome`), with
  the physical sanity checks of core.sanity and the rest rule of core.kick_metrics,
  the batch sharded over the devices, stopping when every trial is done;
- this module: the Backend interface (`MjxBackend`), the batch entry
  (`simulate_batch`, compiled once per `CompileKey`, and through jax's persistent
  compilation cache, `enable_compile_cache`) and its arrays in and out
  (`BallPlacement`, `BatchResult`).

Devices: the batch is sharded over `KICKBENCH_MJX_DEVICES` of jax's devices (default
all; `MjxBackend(devices=N)`), padded to a multiple of their count; one compiled
program (jax.shard_map over a one-axis Mesh) runs every device's slice, and a trial's
result does not depend on the device count (tests/test_mjx_shard.py).

`MjxOptions.settings()` / `MjxBackend.settings()` give the dict a report prints.
MJX runs in float32 unless ``jax_enable_x64`` is set.

Per-trial outputs (`BatchResult`) are computed on the device and are enough for a
kick: ball distance (final minus start, horizontal), ball-robot contact (which
geoms, first time), fall and divergence (what diverged and when), and the kick
metrics of core.kick_metrics, with the same functions and sampling rule as the CPU
loop, so CPU and MJX rows mean the same.

The backend takes arrays (a stacked core.gait.Plan, ball positions, a
BallPlacement) and a core Controller, and returns arrays (BatchResult); it never
sees a scenario. The runner turns scenario cells into those arrays and the
results into rows (kickbench.batch_kicks).
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from ..core import sanity
from ..core.controller import Controller, ControllerConfig
from ..core.gait import Plan
from ..core.kinematics import quat_to_mat
from ..core.mjcf import BALL_CONTACT_GEOMS, ROBOT_FLOOR_FIDELITY
from ..core.robot import JOINT_NAMES, Robot, Scene
from ..core.sanity import FALL_HEIGHT, FALL_TILT  # noqa: F401  (re-exported)
from ..core.servo import ServoParams, servo_params
from .base import Backend, Observation, ResetState
from .mjx_loop import (AXIS, Placement, body_velocities, initial_qpos_qvel, make_batch_fn, physics_step_fn,
                       placement_spec, plan_spec, plan_to_device_dtype)
from .mjx_export import FOLDER as EXPORT_FOLDER
from .mjx_export import ProgramStore, program_digest
from .mjx_export import available as export_available
from .mjx_model import MjxModel, MjxOptions, build_model

FIDELITY: dict[str, str] = {
    "armature": "as MuJoCo: child-link inertia about the joint axis (core.mjcf.compile_scene)",
    "joint damping": "native; explicit by default (Euler, eulerdamp off), implicit with implicitfast or eulerdamp",
    "joint friction loss": "native frictionloss constraint",
    "joint limits": "native soft limit constraints",
    "restitution": "as MuJoCo: the ball's soft contact from its pressure and a drop test (core.calibration)",
    "friction combination": "explicit ball <pair>s (turf friction); robot-floor uses the geoms' friction",
    "rolling friction": "off (condim 3); rolling resistance is the core turf model's force and torque",
    "robot-floor contact": ROBOT_FLOOR_FIDELITY,
    "contact model": "soft, elliptic cone, impratio 10, Newton (or CG) with a fixed small iteration budget, float32",
    "contact duration": "as MuJoCo: soft, about 9 ms, so a driven foot keeps pushing the ball during it "
                        "(PyBullet, DART: the stepped spring, 9.8 ms: core.robot.stepped_ball_contact)",
    "impact friction": "as MuJoCo (the same compiled pairs): the ball-robot tangential constraint settles in 2 ms, "
                       "so an impact stops the slip like rigid-body friction",
}

# --------------------------------------------------------------------------- arrays in and out
@dataclass
class BatchResult:
    """Per-trial outcomes (numpy, leading dim = trials). Positions are world frame.

    Frozen at the divergence / rest tick (and the fall's, with stop_on_fall): trunk_final,
    trunk_quat_final, ball_final, ball_max_speed(_time), ball_touch*, kick, ball_rest_since,
    sim_time.
    """

    fell: np.ndarray  # (B,) bool
    fall_time: np.ndarray  # (B,) s, nan if not fallen
    diverged: np.ndarray  # (B,) bool: a physical-sanity check failed (core.sanity; see mjx_loop)
    diverge_time: np.ndarray  # (B,) s, nan if not diverged
    diverge_code: np.ndarray  # (B,) int32 core.sanity code of the failed check (sanity.OK: none)
    diverge_value: np.ndarray  # (B,) the offending speed (nan for a non-finite state)
    diverge_index: np.ndarray  # (B,) int32: the joint (JOINT_NAMES) / body (body_names) / 0 qpos, 1 qvel
    sim_time: np.ndarray  # (B,) time of the outcome (fall / divergence / rest time, else the horizon)
    trunk_start: np.ndarray  # (B, 3)
    trunk_final: np.ndarray  # (B, 3)
    trunk_quat_final: np.ndarray  # (B, 4)
    ball_start: np.ndarray  # (B, 3)
    ball_final: np.ndarray  # (B, 3)
    ball_final_speed: np.ndarray  # (B,) |v| of the ball at the end (or the frozen tick), m/s
    ball_max_speed: np.ndarray  # (B,) max |v| of the ball over all physics steps, m/s (not a launch speed)
    ball_max_speed_time: np.ndarray  # (B,) s
    ball_touch: np.ndarray  # (B,) bool: the ball touched a robot geom (penetrating contact)
    ball_touch_geoms: np.ndarray  # (B, 4) bool, order `touch_geom_names`
    ball_first_touch_time: np.ndarray  # (B,) s, nan if never
    unreachable_ticks: np.ndarray  # (B,) ticks where the leg IK target was out of reach
    ball_placed: np.ndarray | None = None  # (B,) bool: a BallPlacement happened
    ball_place_time: np.ndarray | None = None  # (B,) s, nan if not placed
    kick: dict = field(default_factory=dict)  # kick_metrics.summary keys -> (B,) arrays (nan: not measured)
    ball_moved: np.ndarray | None = None  # (B,) bool: core.trial_rules.TrialTicks.moved (the placed ball moved)
    ball_rest_since: np.ndarray | None = None  # (B,) trial_rules.rest_since at the end (nan: the ball moved)
    ball_rested: np.ndarray | None = None  # (B,) bool: the trial ended because its ball rested (rest_after)
    ticks_run: np.ndarray | None = None  # (B,) control ticks the trial's device ran (the batch's early stop)
    record_t: np.ndarray | None = None  # (R,) times of the decimated series
    ball_traj: np.ndarray | None = None  # (B, R, 3), not frozen; nan after the trial's device stopped
    trunk_traj: np.ndarray | None = None  # (B, R, 3), not frozen
    touch_geom_names: tuple[str, ...] = BALL_CONTACT_GEOMS
    body_names: tuple[str, ...] = ()  # the robot bodies diverge_index names (BODY_SPEED)
    compile_time: float = 0.0  # s, ahead-of-time compile(s) done by this call
    run_time: float = 0.0  # s, device execution of all chunks (blocked until ready)
    n_ticks: int = 0  # the horizon, control ticks
    decimation: int = 0
    chunk_size: int = 0  # trials per device call, all devices together (a multiple of n_devices)
    n_devices: int = 1
    settings: dict = field(default_factory=dict)

    @property
    def n_trials(self) -> int:
        return int(self.fell.shape[0])

    @property
    def physics_steps(self) -> int:
        """Physics steps computed for the trials (their devices' ticks, frozen trials
        included, padding not): the device's work."""
        ticks = self.ticks_run if self.ticks_run is not None else np.full(self.n_trials, self.n_ticks)
        return int(np.sum(ticks, dtype=np.int64)) * self.decimation

    @property
    def trial_steps(self) -> int:
        """Physics steps of the trials themselves (each up to its outcome: sim_time)."""
        h = self.settings.get("timestep", 0.0)
        return int(np.sum(np.round(self.sim_time / h))) if h else 0

    @property
    def ball_distance(self) -> np.ndarray:
        """Horizontal ball travel, final minus start (m)."""
        d = self.ball_final[:, :2] - self.ball_start[:, :2]
        return np.sqrt((d * d).sum(axis=1))

    def diverge_error(self, i: int) -> str:
        """What diverged in trial `i` and when (core.sanity.describe); "" if nothing did."""
        code = int(self.diverge_code[i])
        if not self.diverged[i]:
            return ""
        j = int(self.diverge_index[i])
        name = {sanity.NON_FINITE: ("qpos", "qvel")[j] if j in (0, 1) else "state",
                sanity.JOINT_SPEED: JOINT_NAMES[j] if j < len(JOINT_NAMES) else f"joint {j}",
                sanity.BODY_SPEED: self.body_names[j] if j < len(self.body_names) else f"body {j}"}.get(code, "")
        return sanity.describe(code, float(self.diverge_time[i]), float(self.diverge_value[i]), name)


@dataclass(frozen=True)
class BallPlacement:
    """Mid-run ball placement relative to the measured kicking foot (per trial, or
    broadcast): after the tick that reaches `time`, the ball is put at rest `offset`
    (forward, left) in the heading frame of `yaw` from the measured foot tip of leg
    `side`; the kick metrics (BatchResult.kick) start with it and sample until
    `window_end`. The trial ends at the first tick at or after `rest_after` where its
    ball has rested (core.trial_rules.ball_rested; kick trials: the end of the walk,
    as kickbench.kick_trial); inf: at the horizon (or a fall / divergence)."""

    time: Any  # (B,) s
    side: Any  # (B,) 0 left / 1 right (core.gait.LEFT / RIGHT)
    offset: Any  # (B, 2) m, (forward, left) of the foot tip in the heading frame
    yaw: Any  # (B,) rad, heading
    window_end: Any = math.inf  # (B,) s: last kick-metrics sample (kick_trial.kick_window_end); leg = side
    rest_after: Any = math.inf  # (B,) s: the trial may end on a resting ball from this time on

    def arrays(self, n: int, fd) -> Placement:
        """The placement as (n,) host arrays in float dtype `fd` (the loop's Placement)."""
        return Placement(np.broadcast_to(np.asarray(self.time, float), (n,)).astype(fd),
                         np.broadcast_to(np.asarray(self.side), (n,)).astype(np.int32),
                         np.broadcast_to(np.asarray(self.offset, float), (n, 2)).astype(fd),
                         np.broadcast_to(np.asarray(self.yaw, float), (n,)).astype(fd),
                         np.broadcast_to(np.asarray(self.window_end, float), (n,)).astype(fd),
                         np.broadcast_to(np.asarray(self.rest_after, float), (n,)).astype(fd))

    @staticmethod
    def never(n: int, fd) -> Placement:
        """No placement: the ball stays where it starts; the kick metrics stay off; the
        trial runs to the horizon (or a fall / divergence)."""
        return Placement(np.full(n, np.inf, fd), np.zeros(n, np.int32), np.zeros((n, 2), fd), np.zeros(n, fd),
                         np.full(n, np.inf, fd), np.full(n, np.inf, fd))


def stack_plans(plans: list[Plan]) -> Plan:
    """Stack equally padded plans (core.gait.plan_steps(..., pad_to=N)) for vmap."""
    sizes = {p.t0.shape[0] for p in plans}
    if len(sizes) != 1:
        raise ValueError(f"plans have different sizes {sorted(sizes)}: pass the same pad_to to plan_steps")
    return Plan(*(np.stack(leaves) for leaves in zip(*plans)))


class CompileKey(NamedTuple):
    """What determines a compiled batch program (besides the built model, whose
    programs are dropped by every build)."""

    controller: ControllerConfig  # the controller's step is a function of its config ...
    robot: Robot  # ... and robot (frozen, hashable: compared by value)
    servo: bytes  # servo_key(ServoParams): the servo constants
    batch: int  # trials per call, all devices together
    n_ticks: int
    plan_size: int
    decimation: int
    record_every: int
    options: MjxOptions
    timestep: float
    dtype: str
    devices: tuple  # the mesh's device ids
    stop_ticks: int  # control ticks per early-stop check
    stop_on_fall: bool  # a fall ends the trial (else it goes on until its ball rests)


def enable_compile_cache() -> str | None:
    """Turn on jax's persistent compilation cache, so that a second process compiling
    the same program (same shapes, options, devices, jax and XLA versions) reads it
    from disk instead of compiling it (tracing and lowering still run). The folder:
    KICKBENCH_JAX_CACHE, default ~/.cache/kickbench/jax ("off" or "": no cache); a
    folder set for jax by other means (JAX_COMPILATION_CACHE_DIR, jax.config) is kept
    unless KICKBENCH_JAX_CACHE names one. Programs that compile in more than
    JAX_CACHE_MIN_COMPILE_S are written. Returns the folder (None: no cache). Takes
    effect for a process only before its first compile that used the cache."""
    import jax
    env = os.environ.get("KICKBENCH_JAX_CACHE")
    if env is not None and env.strip().lower() in ("", "0", "off", "none"):
        return None
    current = jax.config.jax_compilation_cache_dir
    if env is None and current:
        return current
    path = os.path.abspath(os.path.expanduser(env or DEFAULT_JAX_CACHE))
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as e:
        import warnings
        warnings.warn(f"kickbench: no jax compilation cache ({path}: {e})", stacklevel=2)
        return None
    if current != path:
        jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", JAX_CACHE_MIN_COMPILE_S)
    return path


def program_store(cache: str | None) -> ProgramStore | None:
    """Exported batch programs in the persistent cache's folder (backends/mjx_export.py):
    none without a cache, with KICKBENCH_MJX_EXPORT=0, or without flatbuffers (jax's
    serialization needs it; one warning)."""
    if cache is None or os.environ.get("KICKBENCH_MJX_EXPORT", "1").strip().lower() in ("0", "off", "false"):
        return None
    if not export_available():
        import warnings
        warnings.warn("kickbench: flatbuffers is not installed, so MJX programs are traced on every run "
                      "(pip install flatbuffers keeps them on disk: docs/mjx.md)", stacklevel=2)
        return None
    return ProgramStore(os.path.join(cache, EXPORT_FOLDER))


DEFAULT_JAX_CACHE = "~/.cache/kickbench/jax"
JAX_CACHE_MIN_COMPILE_S = 0.5


def resolve_devices(device=None, devices=None) -> tuple:
    """The jax devices a batch is sharded over: `device` alone if given; else `devices`
    (a count of jax.devices()' first, "all", or a sequence of devices); else
    KICKBENCH_MJX_DEVICES (a count or "all"); else all of jax.devices()."""
    import jax
    if device is not None:
        return (device,)
    if devices is None:
        devices = os.environ.get("KICKBENCH_MJX_DEVICES", "all").strip() or "all"
    avail = jax.devices()
    if isinstance(devices, str):
        if devices.lower() == "all":
            return tuple(avail)
        try:
            devices = int(devices)
        except ValueError:
            raise ValueError(f"KICKBENCH_MJX_DEVICES / devices must be a count or 'all', got {devices!r}") from None
    if isinstance(devices, (int, np.integer)):
        if not 1 <= devices <= len(avail):
            raise ValueError(f"MJX devices: asked for {devices}, jax has {len(avail)} ({avail})")
        return tuple(avail[:int(devices)])
    devices = tuple(devices)
    if not devices:
        raise ValueError("MJX devices: an empty sequence")
    return devices


# --------------------------------------------------------------------------- backend
class MjxBackend(Backend):
    name = "mjx"
    batched = True  # the runner batches its kick cells through simulate_batch (kickbench.batch_kicks)
    cases = frozenset({"kick"})  # walks: the batch loop has no walk outcome (distance, drift); CPU backends
    extra = "mjx"
    impl = "jax"  # mjx.put_model's implementation (backends/warp_backend.py: "warp")
    exports_programs = True  # batch programs kept on disk by jax.export (backends/mjx_export.py)

    def __init__(self, options: MjxOptions | None = None, device=None, devices=None,
                 stop_check_ticks: int | None = None, early_stop: bool | None = None) -> None:
        """device: one jax device to run on; devices: a count of jax.devices()' first,
        "all" or a sequence of devices to shard each batch over (default
        KICKBENCH_MJX_DEVICES, else all; resolve_devices). stop_check_ticks: control
        ticks between two checks whether every trial is done (KICKBENCH_MJX_STOP_TICKS,
        default 25 = 0.25 s). early_stop: end kick trials when their ball rests and a
        device's batch when all its trials are done (KICKBENCH_MJX_EARLY_STOP=0: off,
        every trial runs to the horizon unless it falls or diverges)."""
        super().__init__()
        self.options = options or MjxOptions()
        self.device = device
        self._devices_arg = devices
        self.devices: tuple = ()
        self.stop_check_ticks = int(stop_check_ticks or os.environ.get("KICKBENCH_MJX_STOP_TICKS", "25"))
        if self.stop_check_ticks < 1:
            raise ValueError(f"stop_check_ticks must be >= 1, got {self.stop_check_ticks}")
        self.early_stop = (os.environ.get("KICKBENCH_MJX_EARLY_STOP", "1").strip() not in ("0", "off", "false")
                           if early_stop is None else bool(early_stop))
        self.mjx_model: MjxModel | None = None
        self._compiled: dict[CompileKey, Any] = {}
        self.compile_times: dict[CompileKey, float] = {}
        self.compile_cache: str | None = None  # the persistent cache's folder (enable_compile_cache)
        self.program_store: ProgramStore | None = None  # exported programs beside it (backends/mjx_export.py)
        self._d = None  # single-trial data (reset / step / observe)
        self._single: dict[tuple, Any] = {}
        self._servo_by_key: dict[bytes, ServoParams] = {}
        # Trials per device and call when the runner batches kick cells (kickbench.batch_kicks);
        # KICKBENCH_MJX_CHUNK overrides (GPU memory). chunk_size is that times the device count.
        self.chunk_per_device = int(os.environ.get("KICKBENCH_MJX_CHUNK", "4096"))
        self.chunk_size = self.chunk_per_device

    @classmethod
    def engine_version(cls) -> str:
        import jax
        from importlib.metadata import version
        import mujoco.mjx  # noqa: F401  (ImportError when not installed)
        return f"mujoco-mjx {version('mujoco-mjx')}, jax {jax.__version__}"

    # -- model ---------------------------------------------------------------
    def build(self, scene: Scene, options: MjxOptions | None = None) -> None:
        """Compile `scene` for MJX with `options` (default: the constructor's) on the
        backend's devices (resolve_devices). Drops every compiled program."""
        if options is not None:
            self.options = options
        self.compile_cache = enable_compile_cache()
        self.program_store = program_store(self.compile_cache) if self.exports_programs else None
        self.scene = scene
        if not self.devices:  # resolved once (a rebuild keeps them)
            self.devices = resolve_devices(self.device, self._devices_arg)
        self.mjx_model = build_model(scene, self.options, self.devices, **self._build_kwargs())
        self.device = self.mjx_model.device
        self.chunk_size = self.chunk_per_device * len(self.devices)
        self._compiled.clear()
        self.compile_times.clear()
        self._d = None
        self._single = {}

    def _build_kwargs(self) -> dict[str, Any]:
        """mjx_model.build_model's implementation arguments (WarpBackend: impl, graph mode)."""
        return dict(impl=self.impl)

    @property
    def model(self):
        """The host mujoco.MjModel, as compiled for MJX."""
        return self.mjx_model.model

    @property
    def xml(self) -> str:
        return self.mjx_model.xml

    @property
    def mx(self):
        return self.mjx_model.mx

    @property
    def dx0(self):
        return self.mjx_model.dx0

    @property
    def float_dtype(self) -> np.dtype:
        return self.mjx_model.float_dtype

    def settings(self) -> dict[str, Any]:
        """Every MJX setting that differs from / matters versus the CPU reference, and
        how the batch runs (devices, early stop)."""
        return dict(self.mjx_model.settings(), early_stop=self.early_stop, stop_check_ticks=self.stop_check_ticks)

    def _physics_step_fn(self, servo: ServoParams):
        """mjx_loop.physics_step_fn of the built model (tests)."""
        return physics_step_fn(self.mjx_model, servo)

    # -- the batched closed loop -------------------------------------------------
    def _decimation(self, controller: Controller) -> int:
        return max(1, int(round(controller.config.dt / self.timestep)))

    def compile_key(self, controller: Controller, servo: ServoParams, batch: int, n_ticks: int, plan_size: int,
                    record_every: int, stop_on_fall: bool = True) -> CompileKey:
        return CompileKey(controller.config, controller.robot, servo_key(servo), int(batch), int(n_ticks),
                          int(plan_size), self._decimation(controller), int(record_every), self.options,
                          float(self.timestep), str(self.float_dtype), tuple(d.id for d in self.devices),
                          int(self.stop_check_ticks), bool(stop_on_fall))

    def _shardings(self):
        """(batch-sharded, replicated) NamedShardings of the backend's mesh."""
        from jax.sharding import NamedSharding, PartitionSpec
        mesh = self.mjx_model.mesh
        return NamedSharding(mesh, PartitionSpec(AXIS)), NamedSharding(mesh, PartitionSpec())

    def compile_batch(self, controller: Controller, batch: int, n_ticks: int, plan_size: int,
                      servo: ServoParams | None = None, record_every: int = 0,
                      stop_on_fall: bool = True) -> tuple[Any, float]:
        """Ahead-of-time compile for one (batch, horizon, plan size) shape, `batch` (all
        devices together) a multiple of the device count; cached by `compile_key` (and
        on disk: enable_compile_cache). Returns (executable, seconds spent now: tracing,
        lowering and compiling or reading the persistent cache; 0 when in memory)."""
        if self.mjx_model is None:
            raise RuntimeError("MjxBackend.compile_batch: call build(scene) first")
        if batch % len(self.devices):
            raise ValueError(f"batch {batch} is not a multiple of the {len(self.devices)} devices")
        import jax
        servo = servo or servo_params(controller.robot)
        key = self.compile_key(controller, servo, batch, n_ticks, plan_size, record_every, stop_on_fall)
        if key in self._compiled:
            return self._compiled[key], 0.0
        mm, fd = self.mjx_model, self.float_dtype
        fn = make_batch_fn(mm, controller, servo, n_ticks, key.decimation, record_every, self.stop_check_ticks,
                           key.stop_on_fall)
        bs, rs = self._shardings()
        S = jax.ShapeDtypeStruct
        args = (mm.mx, mm.batch_data(batch // len(self.devices)), plan_spec(batch, plan_size, fd, bs),
                S((batch, self.model.nq), fd, sharding=bs), S((batch, self.model.nv), fd, sharding=bs),
                placement_spec(batch, fd, bs), S((), np.bool_, sharding=rs))
        t = time.perf_counter()
        # the exported program (no tracing when it is on disk) for float32 programs, what every
        # run uses; a float64 one (jax's x64 mode: tests only) is traced, as before (docs/mjx.md)
        if self.program_store is not None and np.dtype(fd) == np.float32:
            exe, _ = self.program_store.compile(fn, args, program_digest(key, self.scene, self.devices))
        else:
            exe = fn.lower(*args).compile()
        dt = time.perf_counter() - t
        self._compiled[key] = exe
        self.compile_times[key] = dt
        return exe, dt

    def simulate_batch(self, controller: Controller, plans: Plan, ball_pos, duration: float, *,
                       ball_vel=None, base_linvel=None, ball_place: BallPlacement | None = None,
                       servo: ServoParams | None = None, chunk_size: int | None = None,
                       record_every: int = 0, early_stop: bool | None = None,
                       stop_on_fall: bool = True) -> BatchResult:
        """Run every trial of `plans` (a Plan whose leaves have a leading batch dim,
        see stack_plans) for `duration` s in the closed loop, `chunk_size` trials per
        device call (all devices together; default: all), rounded up to a multiple of
        the device count. Each call's trials are sharded over the devices; a call with
        fewer trials (the last, or a batch smaller than chunk_size) is padded
        (repeating the last trial; the padding is dropped), so one compiled shape serves
        all calls, and a trial's result does not depend on where it falls in the batch
        (it does depend on the trials per device and call: XLA compiles the batch's
        float32 arithmetic for its shape).

        ball_pos: (B, 3) or (3,) initial ball position; ball_vel, base_linvel: initial
        ball / trunk linear velocity, (B, 3), (3,) or None (at rest). ball_place: a
        BallPlacement, or None (no placement, no kick metrics). servo: default
        servo_params(controller.robot). record_every: > 0 records ball and trunk
        positions every that many control ticks (BatchResult.ball_traj / trunk_traj).
        early_stop (default: the backend's): a trial ends when its ball rests after
        ball_place.rest_after, and a device stops when all its trials are done (the
        results do not change: finished trials are frozen); off: every trial and device
        runs the horizon, as if every rest_after were inf. stop_on_fall: a fall ends the
        trial (kickbench.sim.simulate's default, the walking benchmarks); off (kick trials,
        as kickbench.kick_trial), the fall is recorded and the trial goes on until its ball
        rests or the horizon."""
        import jax
        if self.mjx_model is None:
            raise RuntimeError("MjxBackend.simulate_batch: call build(scene) first")
        if ball_place is not None and not isinstance(ball_place, BallPlacement):
            raise TypeError(f"ball_place must be a BallPlacement or None, got {type(ball_place).__name__}")
        mm = self.mjx_model
        servo = servo or servo_params(controller.robot)
        plans = Plan(*(np.asarray(x) for x in plans))
        n = int(plans.t0.shape[0])
        if plans.t0.ndim != 2 or any(np.asarray(x).shape[0] != n for x in plans):
            raise ValueError("plans must be a stacked Plan with a leading batch dimension (see stack_plans)")
        plan_size = int(plans.t0.shape[1])
        n_ticks = int(round(duration / controller.config.dt))
        nd = len(self.devices)
        chunk = int(chunk_size) if chunk_size else n
        chunk = -(-chunk // nd) * nd  # a multiple of the device count
        early_stop = self.early_stop if early_stop is None else bool(early_stop)
        ball_pos = np.broadcast_to(np.asarray(ball_pos, float), (n, 3))
        ball_vel = None if ball_vel is None else np.broadcast_to(np.asarray(ball_vel, float), (n, 3))
        qpos, qvel = initial_qpos_qvel(mm, controller, plans, ball_pos, ball_vel, base_linvel)
        fd = self.float_dtype
        plans = plan_to_device_dtype(plans, fd)
        place = BallPlacement.never(n, fd) if ball_place is None else ball_place.arrays(n, fd)
        if not early_stop:
            place = place._replace(rest_after=np.full(n, np.inf, fd))
        exe, compile_s = self.compile_batch(controller, chunk, n_ticks, plan_size, servo, record_every, stop_on_fall)
        bs, rs = self._shardings()
        stop = jax.device_put(np.bool_(early_stop), rs)
        dx0 = mm.batch_data(chunk // nd)
        outs, ticks = [], []
        run_s = 0.0
        for lo in range(0, n, chunk):
            idx = np.minimum(np.arange(lo, lo + chunk), n - 1)  # pad the last call by repetition
            args = [jax.device_put(a, bs) for a in
                    (Plan(*(x[idx] for x in plans)), qpos[idx], qvel[idx], Placement(*(p[idx] for p in place)))]
            jax.block_until_ready(args)
            t = time.perf_counter()
            res, dev_ticks = jax.block_until_ready(exe(mm.mx, dx0, *args, stop))
            run_s += time.perf_counter() - t
            k = min(chunk, n - lo)
            outs.append(jax.tree_util.tree_map(lambda v: np.asarray(v)[:k], res))
            ticks.append(np.repeat(np.asarray(dev_ticks), chunk // nd)[:k])
        res = jax.tree_util.tree_map(lambda *v: np.concatenate(v), *outs)
        rec_t = None
        if record_every > 0:
            rec_t = np.arange(n_ticks // record_every + 1) * record_every * controller.config.dt
        return BatchResult(
            fell=res.fell, fall_time=res.fall_time, diverged=res.diverged, diverge_time=res.diverge_time,
            diverge_code=res.diverge_code, diverge_value=res.diverge_value, diverge_index=res.diverge_index,
            sim_time=res.sim_time, trunk_start=res.trunk_start,
            trunk_final=res.trunk_final, trunk_quat_final=res.trunk_quat_final,
            ball_start=res.ball_start, ball_final=res.ball_final, ball_final_speed=res.ball_final_speed,
            ball_max_speed=res.ball_max_speed,
            ball_max_speed_time=res.ball_max_speed_time, ball_touch=res.ball_touch_geoms.any(axis=1),
            ball_touch_geoms=res.ball_touch_geoms, ball_first_touch_time=res.ball_first_touch_time,
            unreachable_ticks=res.unreachable_ticks, ball_placed=res.ball_placed,
            ball_place_time=res.ball_place_time, record_t=rec_t, ball_traj=res.ball_traj,
            kick=dict(res.kick), trunk_traj=res.trunk_traj, body_names=mm.body_names,
            ball_moved=res.moved, ball_rest_since=res.rest_since, ball_rested=res.rested, ticks_run=np.concatenate(ticks),
            compile_time=compile_s, run_time=run_s, n_ticks=n_ticks,
            decimation=self._decimation(controller), chunk_size=chunk, n_devices=nd, settings=self.settings())

    # -- raw stepping (benchmarks) ------------------------------------------------
    def raw_step_fn(self, n_steps: int):
        """jit(vmap(n_steps x mjx.step)) with zero controls: (mx, dx0, qpos (B,nq), qvel (B,nv))
        -> qpos, the batch sharded over the backend's devices (B a multiple of their count)."""
        import jax
        from mujoco import mjx
        bs, rs = self._shardings()

        def one(mx, dx0, qpos, qvel):
            d = dx0.replace(qpos=qpos, qvel=qvel)
            d, _ = jax.lax.scan(lambda d, _: (mjx.step(mx, d), None), d, None, length=n_steps)
            return d.qpos

        return jax.jit(jax.vmap(one, in_axes=(None, None, 0, 0)), in_shardings=(rs, rs, bs, bs), out_shardings=bs)

    def initial_batch_state(self, controller: Controller, plans: Plan, ball_pos, ball_vel=None):
        """Host (qpos, qvel) arrays of the closed loop's initial state, for benchmarks."""
        plans = Plan(*(np.asarray(x) for x in plans))
        n = plans.t0.shape[0]
        return initial_qpos_qvel(self.mjx_model, controller, plans,
                                 np.broadcast_to(np.asarray(ball_pos, float), (n, 3)),
                                 None if ball_vel is None else np.broadcast_to(np.asarray(ball_vel, float), (n, 3)))

    # -- single-trial Backend interface (a batch of one, jitted per step) ---------
    def reset(self, state: ResetState) -> None:
        mm = self.mjx_model
        import jax.numpy as jnp
        m = self.model
        qpos = np.asarray(m.qpos0, float).copy()
        qvel = np.zeros(m.nv)
        rq, bq = mm.root_q, mm.ball_q
        qpos[rq:rq + 3] = state.base_pos
        qpos[rq + 3:rq + 7] = state.base_quat
        qpos[mm.qadr] = state.joint_q
        qpos[bq:bq + 3] = state.ball_pos
        qpos[bq + 3:bq + 7] = (1.0, 0.0, 0.0, 0.0)
        if state.ball_vel is not None:
            qvel[mm.ball_d:mm.ball_d + 3] = state.ball_vel
        if state.joint_qd is not None:
            qvel[mm.dadr] = state.joint_qd
        if state.base_linvel is not None:
            qvel[mm.root_d:mm.root_d + 3] = state.base_linvel
        fd = self.float_dtype
        d = self.dx0.replace(qpos=jnp.asarray(qpos, fd), qvel=jnp.asarray(qvel, fd))
        self._d = self._single_fn("forward")(self.mx, d)

    def total_mass(self) -> float:
        """Robot mass as compiled (all bodies but the world and the ball), for tests."""
        mm = self.mjx_model
        return float(sum(self.model.body_mass[i] for i in range(1, self.model.nbody) if i != mm.ball_body))

    def ball_mass(self) -> float:
        mm = self.mjx_model
        return float(self.model.body_mass[mm.ball_body])

    def place_ball(self, pos, vel=None) -> None:
        """Put the ball at `pos`, not spinning, with velocity `vel` (default at rest),
        leaving the robot's state untouched (as MujocoBackend.place_ball)."""
        mm = self.mjx_model
        self._need_reset()
        fd = self.float_dtype
        bq, bd = mm.ball_q, mm.ball_d
        qpos = np.asarray(self._d.qpos, float).copy()
        qvel = np.asarray(self._d.qvel, float).copy()
        qpos[bq:bq + 3] = pos
        qpos[bq + 3:bq + 7] = (1.0, 0.0, 0.0, 0.0)
        qvel[bd:bd + 6] = 0.0
        if vel is not None:
            qvel[bd:bd + 3] = vel
        import jax.numpy as jnp
        d = self._d.replace(qpos=jnp.asarray(qpos, fd), qvel=jnp.asarray(qvel, fd))
        self._d = self._single_fn("forward")(self.mx, d)

    def _single_fn(self, kind: str, *args):
        import jax
        import jax.numpy as jnp
        key = (kind, *args)
        if key in self._single:
            return self._single[key]
        from mujoco import mjx
        mm = self.mjx_model
        nv, nbody = self.model.nv, self.model.nbody
        dadr, bbody = mm.dadr, mm.ball_body
        if kind == "forward":
            fn = jax.jit(mjx.forward)
        elif kind == "step":
            def fn(mx, d, tau, f, m):
                qfrc = jnp.zeros(nv, d.qvel.dtype).at[dadr].set(tau)
                xfrc = jnp.zeros((nbody, 6), d.qvel.dtype).at[bbody].set(jnp.concatenate([f, m]))
                return mjx.step(mx, d.replace(qfrc_applied=qfrc, xfrc_applied=xfrc))
            fn = jax.jit(fn)
        elif kind == "servo":
            servo_key, n_steps = args
            phys = physics_step_fn(mm, self._servo_by_key[servo_key])

            def fn(mx, d, q_ref):
                d, _ = jax.lax.scan(lambda d, _: (phys(mx, d, q_ref)[0], None), d, None, length=n_steps)
                return d
            fn = jax.jit(fn)
        else:
            raise KeyError(kind)
        self._single[key] = fn
        return fn

    def _need_reset(self):
        if self._d is None:
            raise RuntimeError("MjxBackend: call reset() before stepping or observing")

    def joint_state(self):
        mm = self.mjx_model
        self._need_reset()
        return (np.asarray(self._d.qpos, float)[mm.qadr], np.asarray(self._d.qvel, float)[mm.dadr])

    def ball_state(self):
        mm = self.mjx_model
        self._need_reset()
        qpos, qvel = np.asarray(self._d.qpos, float), np.asarray(self._d.qvel, float)
        bq, bd = mm.ball_q, mm.ball_d
        return qpos[bq:bq + 3].copy(), qvel[bd:bd + 3].copy(), \
            quat_to_mat(np, qpos[bq + 3:bq + 7]) @ qvel[bd + 3:bd + 6]

    def step(self, torques, ball_force, ball_torque) -> None:
        """One physics step (one jitted call: slow, for checks; use simulate_batch)."""
        self._need_reset()
        fd = self.float_dtype
        self._d = self._single_fn("step")(self.mx, self._d, np.asarray(torques, fd),
                                          np.asarray(ball_force, fd), np.asarray(ball_torque, fd))

    def run_servo(self, q_ref: np.ndarray, servo: ServoParams, n_steps: int) -> None:
        """Same computation as Backend.run_servo, as one jitted scan of n_steps."""
        self._need_reset()
        k = servo_key(servo)
        self._servo_by_key[k] = servo
        fn = self._single_fn("servo", k, int(n_steps))
        self._d = fn(self.mx, self._d, np.asarray(q_ref, self.float_dtype))

    def fastest_body(self) -> tuple[str, float]:
        """(name, speed) of the robot body whose centre of mass moves fastest (d.cvel, as
        MujocoBackend.fastest_body and the batch loop's sanity check)."""
        self._need_reset()
        mm = self.mjx_model
        v = np.asarray(body_velocities(mm, self._d), float)
        s = np.einsum("ij,ij->i", v, v)
        k = int(np.argmax(s))
        return mm.body_names[k], float(np.sqrt(s[k]))

    def _contacts(self) -> tuple[np.ndarray, np.ndarray]:
        """(geom pairs (n, 2), penetrating (n,)) of the single-trial state's contacts."""
        c = self._d._impl.contact
        return np.asarray(c.geom), np.asarray(c.dist) < 0.0

    def observe(self) -> Observation:
        mm = self.mjx_model
        self._need_reset()
        d = self._d
        qpos, qvel = np.asarray(d.qpos, float), np.asarray(d.qvel, float)
        rq, rd = mm.root_q, mm.root_d
        geom, pen = self._contacts()
        contact = np.zeros(2, bool)
        for k, g in enumerate(mm.feet):
            hit = ((geom[:, 0] == g) & (geom[:, 1] == mm.floor)) | ((geom[:, 1] == g) & (geom[:, 0] == mm.floor))
            contact[k] = bool(np.any(hit & pen))
        bp, bv, bw = self.ball_state()
        return Observation(
            t=float(d.time), joint_q=qpos[mm.qadr], joint_qd=qvel[mm.dadr],
            base_pos=qpos[rq:rq + 3].copy(), base_quat=qpos[rq + 3:rq + 7].copy(),
            base_linvel=qvel[rd:rd + 3].copy(), gyro=qvel[rd + 3:rd + 6].copy(),
            ball_pos=bp, ball_vel=bv, ball_angvel=bw, foot_contact=contact)


def servo_key(servo: ServoParams) -> bytes:
    """The servo parameters as bytes (float64 values, shapes and the map's presence):
    part of the compile key, as they are constants of the compiled program."""
    parts = [servo.A is None]
    for v in (*servo.as_tuple(), *(() if servo.A is None else servo.map_tuple())):
        a = np.ascontiguousarray(np.asarray(v, np.float64))
        parts.append((a.shape, a.tobytes()))
    return repr(parts).encode()


__all__ = ["BallPlacement", "BatchResult", "CompileKey", "MjxBackend", "MjxOptions", "enable_compile_cache",
           "resolve_devices", "stack_plans"]
