"""MJX model building: the speed settings (`MjxOptions`), the model surgery they
imply on the compiled MJCF, and the device model with the indices the loop reads
(`MjxModel`, made by `build_model`).

The model is built from the same MJCF as the CPU MuJoCo backend (core.mjcf) and
put on the device with ``mujoco.mjx.put_model(impl="jax")`` (the MJX backend) or
``impl="warp"`` (MuJoCo Warp through MJX's jax FFI: the warp backend,
backends/warp_backend.py, docs/warp.md).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from ..core.mjcf import BALL_CONTACT_GEOMS, compile_scene
from ..core.robot import JOINT_NAMES, Scene

ROBOT_FLOOR_GEOMS_ALL = "all"
ROBOT_FLOOR_GEOMS_FEET = "feet"
FEET = ("l_foot_geom", "r_foot_geom")
AXIS = "trials"  # the mesh axis the batch is sharded over (one jax device per slice)
IMPLS = ("jax", "warp")  # mjx.put_model's implementations this module builds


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


@dataclass(frozen=True, eq=False)
class MjxModel:
    """A scene compiled for MJX: the host MuJoCo model, its device copy and blank
    data (replicated on every device of `mesh`), and the state and geometry indices
    the closed loop reads."""

    scene: Scene
    options: MjxOptions
    model: Any  # mujoco.MjModel, after the options' surgery
    xml: str
    mx: Any  # mjx.Model, replicated on the mesh's devices
    dx0: Any  # mjx.Data (mjx.make_data), replicated likewise
    mesh: Any  # jax.sharding.Mesh of the devices, one axis (AXIS) that the batch is sharded over
    device: Any  # the first of them (reports, single-trial use)
    float_dtype: np.dtype  # the device data's (float32 unless jax_enable_x64)
    qadr: np.ndarray  # (N_JOINTS,) qpos address of each joint, canonical order
    dadr: np.ndarray  # (N_JOINTS,) dof address of each joint
    root_q: int  # trunk free joint: qpos address (pos, quat) ...
    root_d: int  # ... and dof address (linvel world, angvel body)
    ball_q: int
    ball_d: int
    ball_body: int
    floor: int  # geom ids
    ball_geom: int
    feet: np.ndarray  # (2,) foot geoms, left / right
    touch_geoms: np.ndarray  # (4,) robot geoms whose ball contact counts, order BALL_CONTACT_GEOMS
    robot_bodies: np.ndarray  # body ids of the robot (all but the world and the ball)
    robot_roots: np.ndarray  # their root bodies (body_rootid)
    body_names: tuple[str, ...]  # names of robot_bodies
    impl: str = "jax"  # "jax" (MJX) or "warp" (MuJoCo Warp through MJX's FFI; dx0 is then one world's)
    warp_sizes: tuple[int, int] = (0, 0)  # warp: (contacts, constraint rows) allocated per world

    def batch_data(self, worlds: int):
        """Blank data for a batch program of `worlds` trials per device: dx0 for "jax"
        (vmap broadcasts it); for "warp" data whose contact arrays hold `worlds` x
        warp_sizes[0] contacts (MuJoCo Warp keeps one contact pool for all the worlds of
        a call), cached per size, replicated on the mesh's devices."""
        if self.impl != "warp":
            return self.dx0
        cache = self.__dict__.setdefault("_batch_data", {})
        if worlds not in cache:
            cache[worlds] = make_warp_data(self, worlds)
        return cache[worlds]

    def settings(self) -> dict[str, Any]:
        """Every MJX setting that differs from / matters versus the CPU reference."""
        import mujoco
        m = self.model
        s = self.options.settings()
        if self.impl == "warp":
            ncon, nefc = self.warp_sizes
        else:
            ncon, nefc = int(self.dx0._impl.contact.dist.shape[0]), int(self.dx0._impl.efc_J.shape[0])
        s.update(
            impl=self.impl,
            device=str(self.device),
            devices=int(self.mesh.size),
            dtype=str(self.float_dtype),
            timestep=float(m.opt.timestep),
            cone="pyramidal" if m.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL else "elliptic",
            tolerance=float(m.opt.tolerance),
            ls_tolerance=float(m.opt.ls_tolerance),
            disableflags=int(m.opt.disableflags),
            ncon=ncon,
            nefc=nefc,
            nv=int(m.nv),
        )
        return s


def compile_model(scene: Scene, options: MjxOptions):
    """(MjModel, xml) of `scene` with `options` applied: solver, iterations,
    integrator in the MJCF; line-search iterations, tolerance, Jacobian, Euler
    damping and the robot-floor contact pruning on the compiled model."""
    import mujoco

    o = options
    m, xml = compile_scene(scene, solver=o.solver, iterations=o.iterations, integrator=o.integrator)
    m.opt.ls_iterations = o.ls_iterations
    if o.tolerance is not None:
        m.opt.tolerance = o.tolerance
    m.opt.jacobian = mujoco.mjtJacobian.mjJAC_DENSE if o.jacobian == "dense" else mujoco.mjtJacobian.mjJAC_SPARSE
    if o.integrator == "Euler" and not o.eulerdamp:
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_EULERDAMP)
    if o.robot_floor_geoms == ROBOT_FLOOR_GEOMS_FEET:
        for g in range(m.ngeom):
            nm = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)
            if m.geom_contype[g] or m.geom_conaffinity[g]:
                if nm not in ("floor", "ball", *FEET):
                    m.geom_contype[g] = 0
                    m.geom_conaffinity[g] = 0
    return m, xml


def warp_sizes(m) -> tuple[int, int]:
    """(contacts, constraint rows) per world for MuJoCo Warp: the most this scene can
    have, as MJX (impl="jax") allocates them: one contact per colliding geom pair
    (pairs and filtered pairs, from the jax implementation's static collision list)
    and their elliptic-cone rows plus every joint limit and friction-loss row. With
    these bounds no world can overflow, so a trial never depends on its batch."""
    from mujoco import mjx
    d = mjx.make_data(m, impl="jax")
    return int(d._impl.contact.dist.shape[0]), int(d._impl.efc_J.shape[0])


def make_warp_data(mm: "MjxModel", worlds: int):
    """mjx.Data (impl="warp") for batch programs of `worlds` trials per device: the
    contact pool sized for all of them, replicated on mm.mesh."""
    import jax
    from jax.sharding import NamedSharding, PartitionSpec
    from mujoco import mjx
    ncon, nefc = mm.warp_sizes
    d = mjx.make_data(mm.model, device=mm.device, impl="warp", naconmax=max(1, int(worlds)) * ncon, njmax=nefc)
    return jax.device_put(d, NamedSharding(mm.mesh, PartitionSpec()))


def build_model(scene: Scene, options: MjxOptions, devices=None, impl: str = "jax", graph_mode=None) -> MjxModel:
    """Compile `scene` with `options` and put it on every device of `devices` (a
    sequence of jax devices; default: jax's first), whose mesh shards the batch, with
    mjx.put_model's implementation `impl` ("jax": MJX; "warp": MuJoCo Warp, whose
    dx0 is one world's data: MjxModel.batch_data gives a batch's). graph_mode (warp
    only): mjx.put_model's CUDA graph mode (a warp.JaxCallableGraphMode; None: MJX's
    default, WARP on a GPU, JAX on the CPU)."""
    if impl not in IMPLS:
        raise ValueError(f"impl must be one of {IMPLS}, got {impl!r}")
    import jax
    import mujoco
    from jax.sharding import Mesh, NamedSharding, PartitionSpec
    from mujoco import mjx

    m, xml = compile_model(scene, options)
    name2id = lambda t, n: mujoco.mj_name2id(m, t, n)  # noqa: E731
    G, J, B = mujoco.mjtObj.mjOBJ_GEOM, mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_BODY
    jid = [name2id(J, n) for n in JOINT_NAMES]
    root, ball = name2id(J, "root"), name2id(J, "ball_root")
    ball_body = name2id(B, "ball")
    robot = np.array([i for i in range(1, m.nbody) if i not in (ball_body, name2id(B, "striker"))])
    devices = tuple(devices) if devices is not None else (jax.devices()[0],)
    mesh = Mesh(np.array(devices), (AXIS,))
    replicated = NamedSharding(mesh, PartitionSpec())
    sizes = (0, 0)
    if impl == "warp":
        sizes = warp_sizes(m)
        mx = mjx.put_model(m, device=devices[0], impl="warp", graph_mode=graph_mode)
        dx0 = mjx.make_data(m, device=devices[0], impl="warp", naconmax=sizes[0], njmax=sizes[1])
    else:
        mx = mjx.put_model(m, device=devices[0], impl="jax")
        dx0 = mjx.make_data(mx)
    dx0 = jax.device_put(dx0, replicated)
    mx = jax.device_put(mx, replicated)
    return MjxModel(
        scene=scene, options=options, model=m, xml=xml, mx=mx, dx0=dx0, mesh=mesh, device=devices[0],
        float_dtype=np.dtype(dx0.qpos.dtype),
        qadr=np.array([m.jnt_qposadr[j] for j in jid]), dadr=np.array([m.jnt_dofadr[j] for j in jid]),
        root_q=int(m.jnt_qposadr[root]), root_d=int(m.jnt_dofadr[root]),
        ball_q=int(m.jnt_qposadr[ball]), ball_d=int(m.jnt_dofadr[ball]), ball_body=ball_body,
        floor=name2id(G, "floor"), ball_geom=name2id(G, "ball"),
        feet=np.array([name2id(G, n) for n in FEET]),
        touch_geoms=np.array([name2id(G, n) for n in BALL_CONTACT_GEOMS]),
        robot_bodies=robot, robot_roots=np.asarray(m.body_rootid[robot]),
        body_names=tuple(mujoco.mj_id2name(m, B, int(i)) for i in robot), impl=impl, warp_sizes=sizes)
