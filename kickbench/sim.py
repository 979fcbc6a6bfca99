"""Closed-loop simulation of one trial on one backend (numpy controller)."""
from __future__ import annotations

import math
import operator
import time
from dataclasses import dataclass, field

import numpy as np

from .core.controller import Controller, Obs
from .core.gait import Plan
from .core.servo import ServoParams, servo_params
from .backends.base import Backend, Observation, ResetState

# The fall thresholds and the physical bounds of every trial, CPU and MJX alike (a trial
# whose state leaves them is a failed row whose error names what diverged and the sim
# time; the checks only observe, so valid trials are unchanged): core.sanity.
from .core import sanity
from .core.sanity import (BALL_SPEED_MAX, BODY_SPEED_MAX, DIVERGED_SPEED, FALL_HEIGHT, FALL_TILT,  # noqa: F401
                          JOINT_SPEED_MAX)


class SimulationDiverged(RuntimeError):
    pass


class EngineWarning(RuntimeError):
    """The engine reported a warning during the trial (MuJoCo's data.warning counters)."""


def trunk_tilt(quat: np.ndarray) -> float:
    """Angle between the trunk's z axis and the vertical."""
    w, x, y, z = quat.tolist() if type(quat) is np.ndarray else quat  # floats: the same arithmetic
    return math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x * x + y * y))))


def has_fallen(obs: Observation) -> bool:
    """core.sanity.fallen, the one fall rule of every loop."""
    return bool(sanity.fallen(np, obs.base_pos, obs.base_quat))


_STATE = ("joint_q", "joint_qd", "base_pos", "base_quat", "base_linvel", "gyro", "ball_pos", "ball_vel",
          "ball_angvel")
_state_fields = operator.attrgetter(*_STATE)


def _norm(v) -> float:
    """float(np.linalg.norm(v)) of a vector: numpy computes sqrt(v.dot(v)) for a contiguous
    float64 vector, and sqrt is correctly rounded, so math.sqrt gives the same float."""
    if type(v) is np.ndarray and v.dtype == np.float64 and v.ndim == 1 and v.flags.c_contiguous:
        return math.sqrt(v.dot(v))
    return float(np.linalg.norm(v))


def check_finite(obs: Observation, fastest_body: tuple[str, float] | None = None,
                 ball_radius: float | None = None) -> None:
    """Raise SimulationDiverged when `obs` is not physical: a non-finite value, a joint
    faster than JOINT_SPEED_MAX, the ball faster than BALL_SPEED_MAX (its spin surface
    speed too, given `ball_radius`), or a robot body faster than BODY_SPEED_MAX
    (`fastest_body`: the backend's (name, speed); the trunk's speed when None)."""
    t = obs.t
    finite = np.isfinite(np.concatenate(_state_fields(obs), axis=None))
    if np.count_nonzero(finite) != finite.size:  # finite.all()
        for name in _STATE:  # name the first non-finite field (only on the failure path)
            if not np.all(np.isfinite(getattr(obs, name))):
                raise SimulationDiverged(sanity.describe(sanity.NON_FINITE, t, name=name))
    # every value is finite here, so the largest |qd| is the larger of max(qd) and -min(qd)
    qd = np.ravel(obs.joint_qd).tolist()
    if qd and max(max(qd), -min(qd)) > JOINT_SPEED_MAX:
        qd = np.abs(obs.joint_qd)
        from .core.robot import JOINT_NAMES
        j = int(np.argmax(qd))
        name = JOINT_NAMES[j] if len(qd) == len(JOINT_NAMES) else f"joint {j}"
        raise SimulationDiverged(sanity.describe(sanity.JOINT_SPEED, t, float(qd[j]), name))
    ball = _norm(obs.ball_vel)
    if ball > BALL_SPEED_MAX:
        raise SimulationDiverged(sanity.describe(sanity.BALL_SPEED, t, ball))
    if ball_radius is not None:
        spin = _norm(obs.ball_angvel) * ball_radius
        if spin > BALL_SPEED_MAX:
            raise SimulationDiverged(sanity.describe(sanity.BALL_SPIN, t, spin))
    name, speed = fastest_body if fastest_body is not None else ("trunk", _norm(obs.base_linvel))
    if not math.isfinite(speed) or speed > BODY_SPEED_MAX:
        raise SimulationDiverged(sanity.describe(sanity.BODY_SPEED, t, speed, name))


def check_engine(backend: Backend, t_from: float) -> None:
    """Raise when the engine warned during the control tick that began at `t_from`:
    SimulationDiverged when it found (and, MuJoCo, reset) a non-finite state, else
    EngineWarning. The warnings count from the backend's last reset."""
    warned = backend.engine_warnings()
    if not warned:
        return
    names = ", ".join(f"{name} x{n}" for name, n, _ in warned)
    if any(bad for _, _, bad in warned):
        raise SimulationDiverged(f"{backend.name} reset a non-finite state ({names}) in the control tick from "
                                 f"t={t_from:.3f} s")
    raise EngineWarning(f"{backend.name} warned ({names}) in the control tick from t={t_from:.3f} s")


@dataclass
class Recording:
    """Per-tick arrays of a closed-loop run (for plots and tests)."""

    t: list = field(default_factory=list)
    base_pos: list = field(default_factory=list)
    base_quat: list = field(default_factory=list)
    gyro: list = field(default_factory=list)
    joint_q: list = field(default_factory=list)
    joint_qd: list = field(default_factory=list)
    q_ref: list = field(default_factory=list)
    ball_pos: list = field(default_factory=list)
    ball_vel: list = field(default_factory=list)
    zmp_ref: list = field(default_factory=list)
    zmp_model: list = field(default_factory=list)
    feet_ref: list = field(default_factory=list)
    contact: list = field(default_factory=list)

    def append(self, obs: Observation, q_ref, info) -> None:
        self.t.append(obs.t)
        self.base_pos.append(obs.base_pos)
        self.base_quat.append(obs.base_quat)
        self.gyro.append(obs.gyro)
        self.joint_q.append(obs.joint_q)
        self.joint_qd.append(obs.joint_qd)
        self.q_ref.append(np.asarray(q_ref))
        self.ball_pos.append(obs.ball_pos)
        self.ball_vel.append(obs.ball_vel)
        self.zmp_ref.append(np.asarray(info["zmp_ref"]))
        self.zmp_model.append(np.asarray(info["zmp_model"]))
        self.feet_ref.append(np.asarray(info["feet"]))
        self.contact.append(obs.foot_contact)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v) for k, v in self.__dict__.items()}


@dataclass
class SimResult:
    sim_time: float
    wall_time: float
    fell: bool
    fall_time: float | None
    error: str | None
    final: Observation | None
    start: Observation | None
    recording: Recording | None

    @property
    def real_time_factor(self) -> float:
        return self.sim_time / self.wall_time if self.wall_time > 0 else float("nan")


def initial_state(controller: Controller, plan: Plan, ball_pos) -> ResetState:
    return ResetState(base_pos=controller.initial_trunk_pose(plan), base_quat=np.array([1.0, 0.0, 0.0, 0.0]),
                      joint_q=controller.standing_pose(), ball_pos=np.asarray(ball_pos, float))


def simulate(backend: Backend, controller: Controller, plan: Plan, duration: float,
             ball_pos=(3.0, 0.0, 0.11), servo: ServoParams | None = None, record: bool = False,
             stop_on_fall: bool = True, on_tick=None, fine=None, on_sample=None) -> SimResult:
    """Walk `plan` for `duration` s of simulated time. A fall ends the run (when
    `stop_on_fall`); a diverging simulation is reported in `error`, never raised.
    `on_tick(obs, info)` may return True to stop early. `on_sample(obs)` is called
    after every physics step of a tick for which `fine(t)` is True at its start
    (that tick runs one step at a time: the same physics, observed each step), and
    once at the end of every other tick."""
    servo = servo or servo_params(controller.robot)
    backend.reset(initial_state(controller, plan, ball_pos))
    decimation = max(1, int(round(controller.config.dt / backend.timestep)))
    n_ticks = int(round(duration / controller.config.dt))
    state = controller.init_state(np, plan)
    rec = Recording() if record else None
    fell, fall_time, error = False, None, None
    obs = start = backend.observe()
    radius = backend.scene.ball.radius if backend.scene is not None else None
    t_wall = time.perf_counter()
    try:
        check_finite(obs, backend.fastest_body(), radius)
        for _ in range(n_ticks):
            t_from = obs.t
            state, q_ref, info = controller.step(np, plan, state, Obs(obs.base_quat, obs.gyro))
            if rec is not None:
                rec.append(obs, q_ref, info)
            if fine is not None and fine(obs.t):
                for _ in range(decimation):
                    backend.run_servo(q_ref, servo, 1)
                    obs = backend.observe()
                    on_sample(obs)
            else:
                backend.run_servo(q_ref, servo, decimation)
                obs = backend.observe()
                if on_sample is not None:
                    on_sample(obs)
            check_engine(backend, t_from)
            check_finite(obs, backend.fastest_body(), radius)
            if not fell and has_fallen(obs):
                fell, fall_time = True, obs.t
                if stop_on_fall:
                    break
            if on_tick is not None and on_tick(obs, dict(info, q_ref=q_ref)):
                break
    except SimulationDiverged as e:
        error = f"diverged: {e}"
    except EngineWarning as e:
        error = f"engine warning: {e}"
    except Exception as e:  # an engine error is recorded, never crashes a run
        error = f"{type(e).__name__}: {e}"
    wall = time.perf_counter() - t_wall
    return SimResult(sim_time=obs.t, wall_time=wall, fell=fell, fall_time=fall_time, error=error,
                     final=obs, start=start, recording=rec)
