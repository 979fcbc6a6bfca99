"""MJX backend: the MuJoCo scene on JAX, the same controller jitted and vmapped.

The model is built from the same MJCF as the CPU MuJoCo backend (core.mjcf) and
put on the device with ``mujoco.mjx.put_model(impl="jax")``. The closed loop is
one jitted function per (batch size, horizon, plan size) shape::

    vmap over trials:
      lax.scan over control ticks (controller.config.dt):
        controller.step(jnp, plan, state, Obs(trunk quat, trunk gyro))
        lax.scan over `decimation` physics substeps (scene.timestep):
          servo_torque(jnp, ...) -> qfrc_applied       (core.servo)
          rolling_resistance(jnp, ...) -> xfrc_applied  (core.turf, ball body)
          mjx.step
        fall / divergence check, per-trial outcome update

which is exactly the loop of kickbench.sim.simulate, with the torques and the
turf wrench computed at every physics step. A trial that falls (trunk origin
z < FALL_HEIGHT or tilt > FALL_TILT, checked after every tick like the CPU loop)
or diverges keeps simulating (vmap lanes cannot stop), but its outcome is frozen
at that tick, as if the CPU loop had stopped there (``stop_on_fall=True``).

Speed settings (solver, iterations, line-search iterations, Jacobian, integrator,
Euler damping, optional pruning of floor contacts that can only happen after a
fall) are in `MjxOptions`; `MjxOptions.settings()` / `MjxBackend.settings()` give
the dict a report prints. MJX runs in float32 unless ``jax_enable_x64`` is set.

Per-trial outputs (`BatchResult`) are computed on the device and are enough for a
kick: ball distance (final minus start, horizontal), ball-robot contact (which
geoms, first time), fall and divergence, and the kick metrics of
core.kick_metrics, evaluated inside the physics sub-step scan with the same
functions and sampling rule as the CPU loop (every physics step of a tick that
`kick_metrics.fine` asks for, once per tick otherwise), so CPU and MJX rows mean
the same.

The backend takes arrays (a stacked core.gait.Plan, ball positions, a
BallPlacement) and a core Controller, and returns arrays (BatchResult); it never
sees a scenario. The runner turns scenario cells into those arrays and the
results into rows (kickbench.batch_kicks).
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from typing import Any, Callable

import numpy as np

from ..core import kick_metrics as km
from ..core import turf
from ..core.controller import Controller, CtrlState, Obs
from ..core.gait import KICK_PARAMS, Plan
from ..core.kinematics import quat_to_mat
from ..core.mjcf import BALL_CONTACT_GEOMS, compile_scene
from ..core.robot import JOINT_NAMES, LEG_JOINTS, Scene
from ..core.servo import ServoParams, actuator_torque, servo_params, servo_torque
from .base import Backend, Observation, ResetState

# Same thresholds as kickbench.sim, which a backend does not import (layering:
# docs/backends.md); test_mjx_parity checks they agree.
FALL_HEIGHT = 0.5
FALL_TILT = math.radians(45.0)
DIVERGED_SPEED = 100.0

FIDELITY: dict[str, str] = {
    "armature": "as MuJoCo: child-link inertia about the joint axis (core.mjcf.compile_scene)",
    "joint damping": "native; explicit by default (Euler, eulerdamp off), implicit with implicitfast or eulerdamp",
    "joint friction loss": "native frictionloss constraint",
    "joint limits": "native soft limit constraints",
    "restitution": "as MuJoCo: the ball's soft contact from its pressure and a drop test (core.calibration)",
    "friction combination": "explicit ball <pair>s (turf friction); robot-floor uses the geoms' friction",
    "rolling friction": "off (condim 3); rolling resistance is the core turf model's force and torque",
    "contact model": "soft, elliptic cone, impratio 10, Newton (or CG) with a fixed small iteration budget, float32",
    "contact duration": "as MuJoCo: soft, about 9 ms, so a driven foot keeps pushing the ball during it "
                        "(PyBullet, DART: one impulse)",
    "impact friction": "as MuJoCo (the same compiled pairs): the ball-robot tangential constraint settles in 2 ms, "
                       "so an impact stops the slip like rigid-body friction",
}

ROBOT_FLOOR_GEOMS_ALL = "all"
ROBOT_FLOOR_GEOMS_FEET = "feet"
_FEET = ("l_foot_geom", "r_foot_geom")


# --------------------------------------------------------------------------- options
@dataclass(frozen=True)
class MjxOptions:
    """MJX speed settings. Defaults keep the physics that matters for walking and
    kicking (see `settings()` for what each one does).

    solver: "Newton" or "CG" (MJX has no PGS). Newton converges in a few
        iterations for this 32-DOF model; CG needs more but each is cheaper.
    iterations: maximum constraint-solver iterations (CPU reference: 50, with
        early exit at tolerance 1e-8; in float32 under vmap the loop practically
        always runs to this cap, so it is the main cost knob).
    ls_iterations: maximum line-search iterations per solver iteration.
    tolerance: solver tolerance (None: the MJCF default, 1e-8).
    jacobian: "dense" (nv = 32: dense is what AUTO picks off TPU) or "sparse".
    integrator: "Euler" (default) or "implicitfast" (the CPU reference's). With
        no actuators and no fluid forces, MJX's implicitfast is exactly Euler with
        implicit joint damping: both factorise M + h D once more per step.
    eulerdamp: for "Euler" only: integrate the joint damping implicitly. Off by
        default: the joint damping (0.05-0.1 N m s/rad) is tiny next to the servo's
        kd, which every engine applies explicitly anyway (core.servo; 12 N m s/rad
        on the legs), so explicit damping is just as stable, and it skips one
        dense Cholesky factorisation per step. It also avoids a deadlock of jax's
        CPU LAPACK kernels: implicitfast's (and eulerdamp's) Cholesky of M + h D
        does not depend on the constraint solver, so XLA may run it concurrently
        with the solver's batched Cholesky; on a 2-thread CPU pool both kernels
        then wait forever for helper tasks in the same pool (seen with gdb:
        both intra-op threads in CholeskyFactorization -> ParallelBatchMap ->
        BlockingCounter::Wait, block_until_ready never returns).
    robot_floor_geoms: "all" (as in the MJCF) or "feet": the trunk box and the
        shank capsules stop colliding with the floor. They can only touch it
        after the trunk origin dropped below FALL_HEIGHT (kneeling, lying), where
        the outcome is already frozen; ball-shank pairs are kept. Removes 8 of
        the 21 contact slots (32 of 124 constraint rows).
    """

    solver: str = "Newton"
    iterations: int = 4
    ls_iterations: int = 8
    tolerance: float | None = None
    jacobian: str = "dense"
    integrator: str = "Euler"
    eulerdamp: bool = False
    robot_floor_geoms: str = ROBOT_FLOOR_GEOMS_ALL

    def __post_init__(self):
        if self.solver not in ("Newton", "CG"):
            raise ValueError(f"MJX solver must be 'Newton' or 'CG', got {self.solver!r}")
        if self.integrator not in ("implicitfast", "Euler"):
            raise ValueError(f"MJX integrator must be 'implicitfast' or 'Euler', got {self.integrator!r}")
        if self.jacobian not in ("dense", "sparse"):
            raise ValueError(f"jacobian must be 'dense' or 'sparse', got {self.jacobian!r}")
        if self.robot_floor_geoms not in (ROBOT_FLOOR_GEOMS_ALL, ROBOT_FLOOR_GEOMS_FEET):
            raise ValueError(f"robot_floor_geoms must be 'all' or 'feet', got {self.robot_floor_geoms!r}")
        if self.iterations < 1 or self.ls_iterations < 1:
            raise ValueError("iterations and ls_iterations must be >= 1")

    def settings(self) -> dict[str, Any]:
        return asdict(self)


FAST = MjxOptions()  # the default set
# The CPU reference's integrator and solver budget (slow; for checks).
REFERENCE_LIKE = MjxOptions(iterations=50, ls_iterations=50, integrator="implicitfast")




# --------------------------------------------------------------------------- results
@dataclass
class BatchResult:
    """Per-trial outcomes (numpy, leading dim = trials). Positions are world frame.

    Frozen at the fall / divergence tick: trunk_final, trunk_quat_final, ball_final,
    ball_max_speed(_time), ball_touch*, kick, sim_time.
    """

    fell: np.ndarray  # (B,) bool
    fall_time: np.ndarray  # (B,) s, nan if not fallen
    diverged: np.ndarray  # (B,) bool: non-finite state or |qd| / |v| > DIVERGED_SPEED
    diverge_time: np.ndarray  # (B,) s, nan if not diverged
    sim_time: np.ndarray  # (B,) time of the outcome (fall / divergence time, else the horizon)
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
    record_t: np.ndarray | None = None  # (R,) times of the decimated series
    ball_traj: np.ndarray | None = None  # (B, R, 3), not frozen
    trunk_traj: np.ndarray | None = None  # (B, R, 3), not frozen
    touch_geom_names: tuple[str, ...] = BALL_CONTACT_GEOMS
    compile_time: float = 0.0  # s, ahead-of-time compile(s) done by this call
    run_time: float = 0.0  # s, device execution of all chunks (blocked until ready)
    n_ticks: int = 0
    decimation: int = 0
    chunk_size: int = 0
    settings: dict = field(default_factory=dict)

    @property
    def n_trials(self) -> int:
        return int(self.fell.shape[0])

    @property
    def physics_steps(self) -> int:
        return self.n_trials * self.n_ticks * self.decimation

    @property
    def ball_distance(self) -> np.ndarray:
        """Horizontal ball travel, final minus start (m)."""
        d = self.ball_final[:, :2] - self.ball_start[:, :2]
        return np.sqrt((d * d).sum(axis=1))

    @property
    def ball_displacement(self) -> np.ndarray:
        return self.ball_final - self.ball_start

    @property
    def launch_speed(self) -> np.ndarray:
        """3-D ball speed at the end of the first foot-ball contact (kick_metrics)."""
        return self.kick.get("ball_speed3d_after_contact", np.full(self.n_trials, np.nan))

    @property
    def trunk_displacement(self) -> np.ndarray:
        return self.trunk_final - self.trunk_start

    def trial(self, i: int) -> dict[str, Any]:
        out = {}
        for k, v in self.__dict__.items():
            if isinstance(v, np.ndarray) and v.ndim >= 1 and v.shape[0] == self.n_trials and k != "record_t":
                out[k] = v[i]
        out.update({f"kick_{k}": v[i] for k, v in self.kick.items()})
        out["ball_distance"] = float(self.ball_distance[i])
        return out


@dataclass(frozen=True)
class BallPlacement:
    """Mid-run ball placement relative to the measured kicking foot (per trial, or
    broadcast): see MjxBackend.simulate_batch."""

    time: Any  # (B,) s
    side: Any  # (B,) 0 left / 1 right (core.gait.LEFT / RIGHT)
    offset: Any  # (B, 2) m, (forward, left) of the foot tip in the heading frame
    yaw: Any  # (B,) rad, heading
    window_end: Any = math.inf  # (B,) s: last kick-metrics sample (kick_trial.kick_window_end); leg = side


def stack_plans(plans: list[Plan]) -> Plan:
    """Stack equally padded plans (core.gait.plan_steps(..., pad_to=N)) for vmap."""
    sizes = {p.t0.shape[0] for p in plans}
    if len(sizes) != 1:
        raise ValueError(f"plans have different sizes {sorted(sizes)}: pass the same pad_to to plan_steps")
    return Plan(*(np.stack(leaves) for leaves in zip(*plans)))


# --------------------------------------------------------------------------- backend
class MjxBackend(Backend):
    name = "mjx"
    batched = True  # the runner batches its kick cells through simulate_batch (kickbench.batch_kicks)
    extra = "mjx"

    def __init__(self, options: MjxOptions | None = None, device=None) -> None:
        super().__init__()
        self.options = options or MjxOptions()
        self.device = device
        self._compiled: dict[tuple, Any] = {}
        self.compile_times: dict[tuple, float] = {}
        # Trials per device call when the runner batches kick cells (kickbench.batch_kicks);
        # KICKBENCH_MJX_CHUNK overrides (GPU memory).
        import os
        self.chunk_size = int(os.environ.get("KICKBENCH_MJX_CHUNK", "4096"))

    @classmethod
    def engine_version(cls) -> str:
        import jax
        from importlib.metadata import version
        import mujoco.mjx  # noqa: F401  (ImportError when not installed)
        return f"mujoco-mjx {version('mujoco-mjx')}, jax {jax.__version__}"

    # -- model ---------------------------------------------------------------
    def build(self, scene: Scene, options: MjxOptions | None = None, **mjcf_options) -> None:
        import jax
        import mujoco
        from mujoco import mjx

        if options is not None:
            self.options = options
        o = self.options
        self._mj, self._mjx, self._jax = mujoco, mjx, jax
        self.scene = scene
        m, self.xml = compile_scene(scene, solver=o.solver, iterations=o.iterations, integrator=o.integrator,
                                    **mjcf_options)
        m.opt.ls_iterations = o.ls_iterations
        if o.tolerance is not None:
            m.opt.tolerance = o.tolerance
        m.opt.jacobian = mujoco.mjtJacobian.mjJAC_DENSE if o.jacobian == "dense" else mujoco.mjtJacobian.mjJAC_SPARSE
        if o.integrator == "Euler" and not o.eulerdamp:
            m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_EULERDAMP)
        name2id = lambda t, n: mujoco.mj_name2id(m, t, n)  # noqa: E731
        G, J, B = mujoco.mjtObj.mjOBJ_GEOM, mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_BODY
        if o.robot_floor_geoms == ROBOT_FLOOR_GEOMS_FEET:
            for g in range(m.ngeom):
                nm = mujoco.mj_id2name(m, G, g)
                if m.geom_contype[g] or m.geom_conaffinity[g]:
                    if nm not in ("floor", "ball", *_FEET):
                        m.geom_contype[g] = 0
                        m.geom_conaffinity[g] = 0
        self.model = m
        jid = [name2id(J, n) for n in JOINT_NAMES]
        self._qadr = np.array([m.jnt_qposadr[j] for j in jid])
        self._dadr = np.array([m.jnt_dofadr[j] for j in jid])
        root, ball = name2id(J, "root"), name2id(J, "ball_root")
        self._root_q, self._root_d = int(m.jnt_qposadr[root]), int(m.jnt_dofadr[root])
        self._ball_q, self._ball_d = int(m.jnt_qposadr[ball]), int(m.jnt_dofadr[ball])
        self._ball_body = name2id(B, "ball")
        self._floor = name2id(G, "floor")
        self._ball_geom = name2id(G, "ball")
        self._feet = np.array([name2id(G, n) for n in _FEET])
        self._touch_geoms = np.array([name2id(G, n) for n in BALL_CONTACT_GEOMS])
        dev = self.device if self.device is not None else jax.devices()[0]
        self.device = dev
        self.mx = mjx.put_model(m, device=dev, impl="jax")
        self.dx0 = jax.device_put(mjx.make_data(self.mx), dev)
        self.float_dtype = np.dtype(self.dx0.qpos.dtype)
        self._compiled.clear()
        self.compile_times.clear()
        self._d = None  # single-trial data (reset / step / observe)
        self._single = {}

    def settings(self) -> dict[str, Any]:
        """Every MJX setting that differs from / matters versus the CPU reference."""
        m = self.model
        s = self.options.settings()
        s.update(
            impl="jax",
            device=str(self.device),
            dtype=str(self.float_dtype),
            timestep=float(m.opt.timestep),
            cone="pyramidal" if m.opt.cone == self._mj.mjtCone.mjCONE_PYRAMIDAL else "elliptic",
            tolerance=float(m.opt.tolerance),
            ls_tolerance=float(m.opt.ls_tolerance),
            disableflags=int(m.opt.disableflags),
            ncon=int(self.dx0._impl.contact.dist.shape[0]),
            nefc=int(self.dx0._impl.efc_J.shape[0]),
            nv=int(m.nv),
        )
        return s

    # -- per-step helpers (jnp, one trial) -------------------------------------
    def _physics_step_fn(self, servo: ServoParams):
        """(d, q_ref) -> (d_next, ball speed after, ball-robot touch (4,) before, time before)."""
        import jax.numpy as jnp
        mjx = self._mjx
        qadr, dadr = self._qadr, self._dadr
        bq, bd, bbody = self._ball_q, self._ball_d, self._ball_body
        ball_geom, touch_geoms = self._ball_geom, self._touch_geoms
        b, t = self.scene.ball, self.scene.turf
        kp, kd, stall, no_load = (np.asarray(v, self.float_dtype) for v in servo.as_tuple())
        # The actuator map (core.servo.joint_torque, the same servo model as the CPU
        # backends); None for a serial robot: servo_torque on the joints, as before.
        amap = None if servo.A is None else tuple(np.asarray(v, self.float_dtype) for v in servo.map_tuple())
        nv, nbody = self.model.nv, self.model.nbody

        def step(mx, d, q_ref):
            q = d.qpos[qadr]
            qd = d.qvel[dadr]
            if amap is None:
                tau = servo_torque(jnp, q_ref, q, qd, kp, kd, stall, no_load)
            else:
                A, ref_map, ref_offset = amap
                tau = jnp.matmul(A.T, actuator_torque(jnp, q_ref, q, qd, kp, kd, stall, no_load, A, ref_map,
                                                      ref_offset))
            bpos = d.qpos[bq:bq + 3]
            bvel = d.qvel[bd:bd + 3]
            bw = quat_to_mat(jnp, d.qpos[bq + 3:bq + 7]) @ d.qvel[bd + 3:bd + 6]
            f, m = turf.rolling_resistance(jnp, bpos, bvel, bw, b.radius, b.mass, b.inertia,
                                           t.rolling_deceleration)
            qfrc = jnp.zeros(nv, d.qvel.dtype).at[dadr].set(tau)
            xfrc = jnp.zeros((nbody, 6), d.qvel.dtype).at[bbody].set(jnp.concatenate([f, m]))
            t_before = d.time
            d = mjx.step(mx, d.replace(qfrc_applied=qfrc, xfrc_applied=xfrc))
            # contacts of this step (computed from the pre-step positions)
            c = d._impl.contact
            g1, g2 = c.geom[:, 0], c.geom[:, 1]
            other = jnp.where(g1 == ball_geom, g2, jnp.where(g2 == ball_geom, g1, -1))
            pen = c.dist < 0.0
            touch = jnp.stack([jnp.any(pen & (other == g)) for g in touch_geoms])
            speed = jnp.sqrt(jnp.sum(d.qvel[bd:bd + 3] ** 2))
            return d, speed, touch, t_before

        return step

    def _initial_qpos_qvel(self, controller: Controller, plans: Plan, ball_pos, ball_vel, base_linvel=None):
        """(B, nq), (B, nv) as the CPU backend's reset(initial_state(...))."""
        m = self.model
        n = plans.t0.shape[0]
        qpos = np.repeat(np.asarray(m.qpos0, float)[None], n, axis=0)
        qvel = np.zeros((n, m.nv))
        rq, bq = self._root_q, self._ball_q
        z0 = np.asarray(plans.zmp_from)[:, 0, :]  # initial ZMP, as Controller.initial_trunk_pose
        qpos[:, rq] = z0[:, 0] - controller.com_offset[0]
        qpos[:, rq + 1] = z0[:, 1] - controller.com_offset[1]
        qpos[:, rq + 2] = controller.initial_trunk_pose(Plan(*(np.asarray(x)[0] for x in plans)))[2]
        qpos[:, rq + 3:rq + 7] = (1.0, 0.0, 0.0, 0.0)
        qpos[:, self._qadr] = controller.standing_pose()[None]
        qpos[:, bq:bq + 3] = np.broadcast_to(np.asarray(ball_pos, float), (n, 3))
        qpos[:, bq + 3:bq + 7] = (1.0, 0.0, 0.0, 0.0)
        if ball_vel is not None:
            qvel[:, self._ball_d:self._ball_d + 3] = np.broadcast_to(np.asarray(ball_vel, float), (n, 3))
        if base_linvel is not None:
            qvel[:, self._root_d:self._root_d + 3] = np.broadcast_to(np.asarray(base_linvel, float), (n, 3))
        return qpos.astype(self.float_dtype), qvel.astype(self.float_dtype)

    def _plan_to_device_dtype(self, plans: Plan) -> Plan:
        fd = self.float_dtype
        return Plan(*(np.asarray(x).astype(fd) if np.issubdtype(np.asarray(x).dtype, np.floating)
                      else np.asarray(x).astype(np.int32) for x in plans))

    # -- the batched closed loop -------------------------------------------------
    def _make_batch_fn(self, controller: Controller, servo: ServoParams, n_ticks: int,
                       decimation: int, record_every: int) -> Callable:
        import jax
        import jax.numpy as jnp

        phys = self._physics_step_fn(servo)
        dt = controller.config.dt
        h = self.timestep
        rq, rd, bq, bd = self._root_q, self._root_d, self._ball_q, self._ball_d
        dadr, qadr = self._dadr, self._qadr
        radius = self.scene.ball.radius
        cos_tilt = math.cos(FALL_TILT)
        n_rec = n_ticks // record_every + 1 if record_every > 0 else 0
        legs = [np.array([qadr[JOINT_NAMES.index(f"{p}_{j}")] for j in LEG_JOINTS]) for p in "lr"]

        def kick_sample(d, t, side):
            """kick_metrics.Sample of the state `d` for the leg `side` (0 left, 1 right)."""
            leg_q = jnp.where(side == 0, d.qpos[legs[0]], d.qpos[legs[1]])
            angvel = quat_to_mat(jnp, d.qpos[bq + 3:bq + 7]) @ d.qvel[bd + 3:bd + 6]  # body -> world
            return km.Sample(t, d.qpos[rq:rq + 3], d.qpos[rq + 3:rq + 7], leg_q, d.qpos[bq:bq + 3],
                             d.qvel[bd:bd + 3], angvel)

        def foot_tip(qpos, side):
            """World foot-tip point of leg `side` from the measured base pose and joint
            angles (as kickbench.kick_trial.measured_foot)."""
            leg_q = jnp.where(side == 0, qpos[legs[0]], qpos[legs[1]])
            return km.leg_geoms(jnp, qpos[rq:rq + 3], qpos[rq + 3:rq + 7], leg_q, side)[3]

        def select(take, new, old):
            return type(old)(*(jnp.where(take, a, b) for a, b in zip(new, old)))

        def one(mx, dx0, plan, qpos0, qvel0, place):
            fdt = qpos0.dtype
            place_t, place_side, place_off, place_yaw, window_end = place
            d = dx0.replace(qpos=qpos0, qvel=qvel0)
            cs = controller.init_state(jnp, plan)
            cs = CtrlState(*(jnp.asarray(x, fdt) for x in cs))
            nan = jnp.asarray(jnp.nan, fdt)
            zero = jnp.asarray(0.0, fdt)
            out = dict(
                done=jnp.asarray(False), fell=jnp.asarray(False), fall_time=nan,
                diverged=jnp.asarray(False), diverge_time=nan, sim_time=zero,
                trunk_start=qpos0[rq:rq + 3],
                trunk_final=qpos0[rq:rq + 3], trunk_quat_final=qpos0[rq + 3:rq + 7],
                ball_start=qpos0[bq:bq + 3], ball_final=qpos0[bq:bq + 3],
                ball_final_speed=jnp.sqrt(jnp.sum(qvel0[bd:bd + 3] ** 2)),
                ball_max_speed=jnp.sqrt(jnp.sum(qvel0[bd:bd + 3] ** 2)), ball_max_speed_time=zero,
                ball_touch_geoms=jnp.zeros(4, bool), ball_first_touch_time=nan,
                ball_placed=jnp.asarray(False), ball_place_time=nan,
                unreachable_ticks=jnp.asarray(0, jnp.int32),
                kick=km.init(jnp, place_side, radius, -jnp.inf, qpos0[bq:bq + 3]),  # inactive until placed
            )
            if n_rec:
                out["ball_traj"] = jnp.zeros((n_rec, 3), fdt).at[0].set(qpos0[bq:bq + 3])
                out["trunk_traj"] = jnp.zeros((n_rec, 3), fdt).at[0].set(qpos0[rq:rq + 3])

            def tick(carry, i):
                d, cs, out = carry
                obs = Obs(d.qpos[rq + 3:rq + 7], d.qvel[rd + 3:rd + 6])
                cs, q_ref, info = controller.step(jnp, plan, cs, obs)
                # Times from the tick counter: one rounding each, no float32 drift of
                # an accumulated time (the CPU loop accumulates in float64).
                t0 = (i * dt).astype(fdt)
                t_now = ((i + 1) * dt).astype(fdt)
                cs = cs._replace(t=t_now)
                q_ref = q_ref.astype(fdt)
                alive = ~out["done"]

                # Kick metrics: every physics step of this tick if kick_metrics.fine
                # says so now, else its last step (kickbench.kick_trial's rule).
                fine = km.fine(jnp, out["kick"])

                def sub(c, k):
                    d, vmax, vmax_t, touch, touch_t, kick = c
                    d, speed, touch_now, _ = phys(mx, d, q_ref)
                    t_after = t0 + ((k + 1) * h).astype(fdt)
                    sampled = km.update(jnp, kick, kick_sample(d, t_after, kick.side))
                    kick = select(fine | (k == decimation - 1), sampled, kick)
                    vmax_t = jnp.where(speed > vmax, t_after, vmax_t)
                    vmax = jnp.maximum(vmax, speed)
                    first = jnp.any(touch_now) & jnp.isnan(touch_t)
                    touch_t = jnp.where(first, t0 + (k * h).astype(fdt), touch_t)
                    return (d, vmax, vmax_t, touch | touch_now, touch_t, kick), None

                c0 = (d, out["ball_max_speed"], out["ball_max_speed_time"], out["ball_touch_geoms"],
                      out["ball_first_touch_time"], out["kick"])
                (d, vmax, vmax_t, touch, touch_t, kick), _ = jax.lax.scan(sub, c0, jnp.arange(decimation))

                base = d.qpos[rq:rq + 3]
                quat = d.qpos[rq + 3:rq + 7]
                cz = 1.0 - 2.0 * (quat[1] ** 2 + quat[2] ** 2)  # cos(tilt), as sim.trunk_tilt
                finite = jnp.all(jnp.isfinite(d.qpos)) & jnp.all(jnp.isfinite(d.qvel))
                fast = (jnp.max(jnp.abs(d.qvel[dadr])) > DIVERGED_SPEED) | \
                       (jnp.max(jnp.abs(d.qvel[rd:rd + 3])) > DIVERGED_SPEED)
                div_now = alive & (~finite | fast)
                ok = alive & ~div_now  # this tick's state counts
                fall_now = ok & ((base[2] < FALL_HEIGHT) | (cz < cos_tilt))
                sel = lambda new, old: jnp.where(ok, new, old)  # noqa: E731
                new = dict(
                    done=out["done"] | div_now | fall_now,
                    fell=out["fell"] | fall_now,
                    fall_time=jnp.where(fall_now, t_now, out["fall_time"]),
                    diverged=out["diverged"] | div_now,
                    diverge_time=jnp.where(div_now, t_now, out["diverge_time"]),
                    sim_time=sel(t_now, out["sim_time"]),
                    trunk_start=out["trunk_start"],
                    trunk_final=sel(base, out["trunk_final"]),
                    trunk_quat_final=sel(quat, out["trunk_quat_final"]),
                    ball_start=out["ball_start"],
                    ball_final=sel(d.qpos[bq:bq + 3], out["ball_final"]),
                    ball_final_speed=sel(jnp.sqrt(jnp.sum(d.qvel[bd:bd + 3] ** 2)), out["ball_final_speed"]),
                    ball_max_speed=sel(vmax, out["ball_max_speed"]),
                    ball_max_speed_time=sel(vmax_t, out["ball_max_speed_time"]),
                    ball_touch_geoms=sel(touch, out["ball_touch_geoms"]),
                    ball_first_touch_time=sel(touch_t, out["ball_first_touch_time"]),
                    ball_placed=out["ball_placed"], ball_place_time=out["ball_place_time"],
                    unreachable_ticks=out["unreachable_ticks"] + (alive & info["unreachable"]).astype(jnp.int32),
                    kick=select(ok, kick, out["kick"]),
                )
                # Ball placement (kick trials): after this tick, like an on_tick hook
                # calling place_ball, at rest, offset (forward, left) in the heading
                # frame from the measured foot tip; the ball's outcomes restart there.
                now = ok & ~out["ball_placed"] & (t_now >= place_t)
                tip = foot_tip(d.qpos, place_side)
                fwd = jnp.stack([jnp.cos(place_yaw), jnp.sin(place_yaw)])
                left = jnp.stack([-fwd[1], fwd[0]])
                xy = tip[:2] + fwd * place_off[0] + left * place_off[1]
                bpos = jnp.stack([xy[0], xy[1], jnp.asarray(radius, fdt)])
                qpos = d.qpos.at[bq:bq + 3].set(jnp.where(now, bpos, d.qpos[bq:bq + 3]))
                qpos = qpos.at[bq + 3:bq + 7].set(jnp.where(now, jnp.asarray([1.0, 0.0, 0.0, 0.0], fdt),
                                                            d.qpos[bq + 3:bq + 7]))
                qvel = d.qvel.at[bd:bd + 6].set(jnp.where(now, 0.0, d.qvel[bd:bd + 6]))
                d = d.replace(qpos=qpos, qvel=qvel)
                new["ball_placed"] = out["ball_placed"] | now
                new["ball_place_time"] = jnp.where(now, t_now, out["ball_place_time"])
                new["ball_start"] = jnp.where(now, bpos, new["ball_start"])
                new["ball_final"] = jnp.where(now, bpos, new["ball_final"])
                new["ball_final_speed"] = jnp.where(now, 0.0, new["ball_final_speed"])
                new["ball_max_speed"] = jnp.where(now, 0.0, new["ball_max_speed"])
                new["ball_max_speed_time"] = jnp.where(now, t_now, new["ball_max_speed_time"])
                new["ball_touch_geoms"] = new["ball_touch_geoms"] & ~now
                new["ball_first_touch_time"] = jnp.where(now, nan, new["ball_first_touch_time"])
                new["kick"] = select(now, km.init(jnp, place_side, radius, window_end, bpos), new["kick"])
                if n_rec:
                    j = (i + 1) // record_every
                    w = ((i + 1) % record_every) == 0
                    new["ball_traj"] = out["ball_traj"].at[j].set(
                        jnp.where(w, d.qpos[bq:bq + 3], out["ball_traj"][jnp.minimum(j, n_rec - 1)]))
                    new["trunk_traj"] = out["trunk_traj"].at[j].set(
                        jnp.where(w, base, out["trunk_traj"][jnp.minimum(j, n_rec - 1)]))
                return (d, cs, new), None

            (d, cs, out), _ = jax.lax.scan(tick, (d, cs, out), jnp.arange(n_ticks))
            del out["done"]
            out.update({f"kick_{k}": v for k, v in km.summary(jnp, out.pop("kick")).items()})
            return out

        batched = jax.vmap(one, in_axes=(None, None, 0, 0, 0, 0))
        return jax.jit(batched)

    def compile_batch(self, controller: Controller, batch: int, n_ticks: int, plan_size: int,
                      servo: ServoParams | None = None, record_every: int = 0) -> tuple[Any, float]:
        """Ahead-of-time compile for one (batch, horizon, plan size) shape; cached.
        Returns (executable, compile seconds spent now: 0 when cached)."""
        import jax
        servo = servo or servo_params(controller.robot)
        decimation = max(1, int(round(controller.config.dt / self.timestep)))
        key = (id(controller), _servo_key(servo), batch, n_ticks, plan_size, decimation, record_every)
        if key in self._compiled:
            return self._compiled[key][0], 0.0
        fn = self._make_batch_fn(controller, servo, n_ticks, decimation, record_every)
        fd = self.float_dtype
        S = jax.ShapeDtypeStruct
        plan_spec = Plan(
            t0=S((batch, plan_size), fd), dur=S((batch, plan_size), fd), ds=S((batch, plan_size), fd),
            swing=S((batch, plan_size), np.int32), foot_from=S((batch, plan_size, 2, 3), fd),
            foot_to=S((batch, plan_size, 2, 3), fd), zmp_from=S((batch, plan_size, 2), fd),
            zmp_to=S((batch, plan_size, 2), fd), lift=S((batch, plan_size), fd),
            kick_kind=S((batch, plan_size), np.int32),
            kick_param=S((batch, plan_size, KICK_PARAMS), fd))
        t = time.perf_counter()
        place_spec = (S((batch,), fd), S((batch,), np.int32), S((batch, 2), fd), S((batch,), fd), S((batch,), fd))
        exe = fn.lower(self.mx, self.dx0, plan_spec, S((batch, self.model.nq), fd),
                       S((batch, self.model.nv), fd), place_spec).compile()
        dt = time.perf_counter() - t
        self._compiled[key] = (exe, controller)  # keep the controller alive (id key)
        self.compile_times[key[2:]] = dt
        return exe, dt

    def simulate_batch(self, controller: Controller, plans: Plan, ball_pos, duration: float,
                       ball_vel=None, servo: ServoParams | None = None, chunk_size: int | None = None,
                       record_every: int = 0, base_linvel=None, ball_place=None) -> BatchResult:
        """Run every trial of `plans` (a Plan whose leaves have a leading batch dim)
        for `duration` s in the closed loop, `chunk_size` trials at a time (the
        last chunk is padded, so one compiled shape serves all chunks).

        ball_pos: (B, 3) or (3,); ball_vel: initial ball linear velocity (B, 3),
        (3,) or None. record_every: > 0 records ball and trunk positions every
        that many control ticks (BatchResult.ball_traj / trunk_traj). ball_place:
        a BallPlacement (or a (time, side, offset[, yaw[, window_end]]) tuple);
        the kick metrics (BatchResult.kick) start with it."""
        import jax
        if self.scene is None:
            raise RuntimeError("MjxBackend.simulate_batch: call build(scene) first")
        servo = servo or servo_params(controller.robot)
        plans = Plan(*(np.asarray(x) for x in plans))
        n = int(plans.t0.shape[0])
        if plans.t0.ndim != 2 or any(np.asarray(x).shape[0] != n for x in plans):
            raise ValueError("plans must be a stacked Plan with a leading batch dimension (see stack_plans)")
        plan_size = int(plans.t0.shape[1])
        n_ticks = int(round(duration / controller.config.dt))
        decimation = max(1, int(round(controller.config.dt / self.timestep)))
        chunk = min(n, chunk_size) if chunk_size else n
        ball_pos = np.broadcast_to(np.asarray(ball_pos, float), (n, 3))
        ball_vel = None if ball_vel is None else np.broadcast_to(np.asarray(ball_vel, float), (n, 3))
        qpos, qvel = self._initial_qpos_qvel(controller, plans, ball_pos, ball_vel, base_linvel)
        plans = self._plan_to_device_dtype(plans)
        fd = self.float_dtype
        if ball_place is None:
            place = (np.full(n, np.inf, fd), np.zeros(n, np.int32), np.zeros((n, 2), fd), np.zeros(n, fd),
                     np.full(n, np.inf, fd))
        else:
            bp = ball_place
            if isinstance(bp, (tuple, list)):
                if len(bp) == 3:
                    off = np.asarray(bp[2], float)
                    bp = BallPlacement(time=bp[0], side=bp[1], offset=off[..., :2], yaw=np.zeros(n))
                elif len(bp) in (4, 5):
                    bp = BallPlacement(*bp)
                else:
                    raise ValueError("ball_place tuple must be (time, side, offset[, yaw[, window_end]])")
            place = (np.broadcast_to(np.asarray(bp.time, float), (n,)).astype(fd),
                     np.broadcast_to(np.asarray(bp.side), (n,)).astype(np.int32),
                     np.broadcast_to(np.asarray(bp.offset, float), (n, 2)).astype(fd),
                     np.broadcast_to(np.asarray(bp.yaw, float), (n,)).astype(fd),
                     np.broadcast_to(np.asarray(bp.window_end, float), (n,)).astype(fd))
        exe, compile_s = self.compile_batch(controller, chunk, n_ticks, plan_size, servo, record_every)
        outs = []
        run_s = 0.0
        for lo in range(0, n, chunk):
            idx = np.minimum(np.arange(lo, lo + chunk), n - 1)  # pad the last chunk by repetition
            args = [jax.device_put(a, self.device) for a in
                    (Plan(*(x[idx] for x in plans)), qpos[idx], qvel[idx], tuple(p[idx] for p in place))]
            jax.block_until_ready(args)
            t = time.perf_counter()
            res = jax.block_until_ready(exe(self.mx, self.dx0, *args))
            run_s += time.perf_counter() - t
            k = min(chunk, n - lo)
            outs.append({key: np.asarray(v)[:k] for key, v in res.items()})
        res = {key: np.concatenate([o[key] for o in outs]) for key in outs[0]}
        rec_t = None
        if record_every > 0:
            rec_t = np.arange(n_ticks // record_every + 1) * record_every * controller.config.dt
        return BatchResult(
            fell=res["fell"], fall_time=res["fall_time"], diverged=res["diverged"],
            diverge_time=res["diverge_time"], sim_time=res["sim_time"], trunk_start=res["trunk_start"],
            trunk_final=res["trunk_final"], trunk_quat_final=res["trunk_quat_final"],
            ball_start=res["ball_start"], ball_final=res["ball_final"], ball_final_speed=res["ball_final_speed"],
            ball_max_speed=res["ball_max_speed"],
            ball_max_speed_time=res["ball_max_speed_time"], ball_touch=res["ball_touch_geoms"].any(axis=1),
            ball_touch_geoms=res["ball_touch_geoms"], ball_first_touch_time=res["ball_first_touch_time"],
            unreachable_ticks=res["unreachable_ticks"], ball_placed=res["ball_placed"],
            ball_place_time=res["ball_place_time"], record_t=rec_t, ball_traj=res.get("ball_traj"),
            kick={key[5:]: v for key, v in res.items() if key.startswith("kick_")},
            trunk_traj=res.get("trunk_traj"), compile_time=compile_s, run_time=run_s, n_ticks=n_ticks,
            decimation=decimation, chunk_size=chunk, settings=self.settings())

    # -- raw stepping (benchmarks) ------------------------------------------------
    def raw_step_fn(self, n_steps: int):
        """jit(vmap(n_steps x mjx.step)) with zero controls: (mx, qpos (B,nq), qvel (B,nv)) -> qpos."""
        import jax
        mjx = self._mjx

        def one(mx, dx0, qpos, qvel):
            d = dx0.replace(qpos=qpos, qvel=qvel)
            d, _ = jax.lax.scan(lambda d, _: (mjx.step(mx, d), None), d, None, length=n_steps)
            return d.qpos

        return jax.jit(jax.vmap(one, in_axes=(None, None, 0, 0)))

    def initial_batch_state(self, controller: Controller, plans: Plan, ball_pos, ball_vel=None):
        """Host (qpos, qvel) arrays of the closed loop's initial state, for benchmarks."""
        plans = Plan(*(np.asarray(x) for x in plans))
        n = plans.t0.shape[0]
        return self._initial_qpos_qvel(controller, plans, np.broadcast_to(np.asarray(ball_pos, float), (n, 3)),
                                       None if ball_vel is None else np.broadcast_to(np.asarray(ball_vel, float), (n, 3)))

    # -- single-trial Backend interface (a batch of one, jitted per step) ---------
    def reset(self, state: ResetState) -> None:
        import jax.numpy as jnp
        m = self.model
        qpos = np.asarray(m.qpos0, float).copy()
        qvel = np.zeros(m.nv)
        rq, bq = self._root_q, self._ball_q
        qpos[rq:rq + 3] = state.base_pos
        qpos[rq + 3:rq + 7] = state.base_quat
        qpos[self._qadr] = state.joint_q
        qpos[bq:bq + 3] = state.ball_pos
        qpos[bq + 3:bq + 7] = (1.0, 0.0, 0.0, 0.0)
        if state.ball_vel is not None:
            qvel[self._ball_d:self._ball_d + 3] = state.ball_vel
        if state.joint_qd is not None:
            qvel[self._dadr] = state.joint_qd
        if state.base_linvel is not None:
            qvel[self._root_d:self._root_d + 3] = state.base_linvel
        fd = self.float_dtype
        d = self.dx0.replace(qpos=jnp.asarray(qpos, fd), qvel=jnp.asarray(qvel, fd))
        self._d = self._single_fn("forward")(self.mx, d)

    def total_mass(self) -> float:
        """Robot mass as compiled (all bodies but the world and the ball), for tests."""
        return float(sum(self.model.body_mass[i] for i in range(1, self.model.nbody) if i != self._ball_body))

    def ball_mass(self) -> float:
        return float(self.model.body_mass[self._ball_body])

    def place_ball(self, pos, vel=None) -> None:
        """Put the ball at `pos`, not spinning, with velocity `vel` (default at rest),
        leaving the robot's state untouched (as MujocoBackend.place_ball)."""
        self._need_reset()
        fd = self.float_dtype
        bq, bd = self._ball_q, self._ball_d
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
        mjx, nv, nbody = self._mjx, self.model.nv, self.model.nbody
        dadr, bbody = self._dadr, self._ball_body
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
            phys = self._physics_step_fn(self._servo_by_key[servo_key])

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
        self._need_reset()
        return (np.asarray(self._d.qpos, float)[self._qadr], np.asarray(self._d.qvel, float)[self._dadr])

    def ball_state(self):
        self._need_reset()
        qpos, qvel = np.asarray(self._d.qpos, float), np.asarray(self._d.qvel, float)
        bq, bd = self._ball_q, self._ball_d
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
        if not hasattr(self, "_servo_by_key"):
            self._servo_by_key = {}
        k = _servo_key(servo)
        self._servo_by_key[k] = servo
        fn = self._single_fn("servo", k, int(n_steps))
        self._d = fn(self.mx, self._d, np.asarray(q_ref, self.float_dtype))

    def observe(self) -> Observation:
        self._need_reset()
        d = self._d
        qpos, qvel = np.asarray(d.qpos, float), np.asarray(d.qvel, float)
        rq, rd = self._root_q, self._root_d
        c = d._impl.contact
        geom = np.asarray(c.geom)
        pen = np.asarray(c.dist) < 0.0
        contact = np.zeros(2, bool)
        for k, g in enumerate(self._feet):
            hit = ((geom[:, 0] == g) & (geom[:, 1] == self._floor)) | ((geom[:, 1] == g) & (geom[:, 0] == self._floor))
            contact[k] = bool(np.any(hit & pen))
        bp, bv, bw = self.ball_state()
        return Observation(
            t=float(d.time), joint_q=qpos[self._qadr], joint_qd=qvel[self._dadr],
            base_pos=qpos[rq:rq + 3].copy(), base_quat=qpos[rq + 3:rq + 7].copy(),
            base_linvel=qvel[rd:rd + 3].copy(), gyro=qvel[rd + 3:rd + 6].copy(),
            ball_pos=bp, ball_vel=bv, ball_angvel=bw, foot_contact=contact)


def _servo_key(servo: ServoParams) -> tuple:
    key = tuple(tuple(np.asarray(v, float).round(12).tolist()) for v in servo.as_tuple())
    if servo.A is None:
        return key
    return key + tuple(tuple(np.asarray(v, float).ravel().round(12).tolist()) for v in servo.map_tuple())


__all__ = ["BallPlacement", "BatchResult", "MjxBackend", "MjxOptions", "FAST", "REFERENCE_LIKE", "stack_plans"]
