"""The MJX closed loop: one pure, jitted program per (batch size, horizon, plan
size, devices) shape over a typed carry::

    shard_map over the devices (mesh axis AXIS; each device its slice of the batch):
      lax.while_loop over chunks of `stop_ticks` control ticks, until the horizon or
      (early stop) until every trial of the slice is done:
        lax.scan over the chunk's control ticks (controller.config.dt), carry `Carry(d, cs, out)`,
        vmapped over the slice's trials:
          controller.step(jnp, plan, state, Obs(trunk quat, trunk gyro))
          lax.scan over `decimation` physics substeps (scene.timestep), carry `SubCarry`:
            servo_torque(jnp, ...) -> qfrc_applied       (core.servo)
            rolling_resistance(jnp, ...) -> xfrc_applied  (core.turf, ball body)
            mjx.step
          physical sanity (core.sanity), per-trial `Outcome` update
          the trial's rules (core.trial_rules.after_tick: fall, moved, rest, end), ball placement

which is exactly the loop of kickbench.sim.simulate, with the torques and the turf
wrench computed at every physics step. A fall (core.sanity.fallen, checked after
every tick like the CPU loop) is recorded with its time; with `stop_on_fall` (walking
benchmarks, as kickbench.sim.simulate's) it also ends the trial, without (kick trials,
as kickbench.kick_trial) the trial goes on until its ball rests. A trial that
leaves the physical bounds (core.sanity: a non-finite state, a joint faster than
JOINT_SPEED_MAX, the ball or its spin surface speed faster than BALL_SPEED_MAX, a
robot body's centre of mass faster than BODY_SPEED_MAX; checked on the initial
state and after every tick, in that order, like kickbench.sim.check_finite) keeps
simulating (vmap lanes cannot stop), but its outcome is frozen at that tick, as if
the CPU loop had stopped there (``stop_on_fall=True``); the failed check is
recorded as `Outcome.diverge_code` (a core.sanity code), `diverge_value` (the
offending speed) and `diverge_index` (the joint or body, see `Outcome`). A kick
trial whose ball has rested (core.trial_rules.ball_rested: below REST_SPEED on
the ground for REST_TIME) at a tick from `Placement.rest_after` on (the end of its
walk) ends there the same way, as kickbench.kick_trial's on_tick stops the CPU
trial: the same core.trial_rules.after_tick decides both. The while loop ends when every trial of the device's slice is done, so a
batch costs the ticks of its slowest trial, rounded up to a chunk.

The kick metrics (core.kick_metrics) are evaluated inside the physics sub-step scan
with the same functions and sampling rule as the CPU loop (every physics step of a
tick that `kick_metrics.fine` asks for, once per tick otherwise).
"""
from __future__ import annotations

from typing import Any, Callable, NamedTuple

import numpy as np

from ..core import kick_metrics as km
from ..core import sanity, trial_rules, turf
from ..core.controller import Controller, CtrlState, Obs
from ..core.gait import KICK_PARAMS, Plan
from ..core.kinematics import quat_to_mat
from ..core.robot import leg_joint_indices
from ..core.servo import ServoParams, actuator_torque, servo_torque
from .mjx_model import AXIS, MjxModel

LANES = "lanes"  # the vmap axis of one device's trials


class Placement(NamedTuple):
    """Mid-run ball placement, per trial (device arrays): after the tick that reaches
    `time`, the ball is put at rest at `offset` (forward, left in the heading frame of
    `yaw`) from the measured foot tip of leg `side`; the kick metrics sample until
    `window_end`. time = inf: never. The trial ends when its ball rests after
    `rest_after` (inf: it runs to the horizon unless it diverges, or falls with stop_on_fall)."""

    time: Any  # () s
    side: Any  # () int32, 0 left / 1 right
    offset: Any  # (2,) m
    yaw: Any  # () rad
    window_end: Any  # () s
    rest_after: Any  # () s: the trial ends at the first tick from this time on where its ball has
    #                  rested (trial_rules.ball_rested; kick trials: the end of the walk); inf: never


class Outcome(NamedTuple):
    """Per-trial outcomes (one trial; the batch function returns them with a leading
    batch dim, `kick` then holding kick_metrics.summary's dict). Frozen at the fall /
    divergence / rest tick: trunk_final, trunk_quat_final, ball_final, ball_final_speed,
    ball_max_speed(_time), ball_touch*, kick, rest_since, sim_time."""

    done: Any  # bool: diverged, rested, or fell with stop_on_fall (the outcome is frozen)
    fell: Any
    fall_time: Any  # nan if not fallen
    diverged: Any  # bool: a core.sanity check failed
    diverge_time: Any  # nan if not diverged
    diverge_code: Any  # int32 core.sanity code of the first failed check (sanity.OK: none)
    diverge_value: Any  # the offending speed (m/s, rad/s; nan for a non-finite state)
    diverge_index: Any  # int32: NON_FINITE 0 qpos / 1 qvel; JOINT_SPEED the joint (JOINT_NAMES);
    #                      BODY_SPEED the body (MjxModel.body_names); else 0
    sim_time: Any  # time of the outcome (fall / divergence / rest time, else the horizon)
    trunk_start: Any  # (3,)
    trunk_final: Any  # (3,)
    trunk_quat_final: Any  # (4,)
    ball_start: Any  # (3,)
    ball_final: Any  # (3,)
    ball_final_speed: Any
    ball_max_speed: Any  # max |v| over all physics steps (not a launch speed)
    ball_max_speed_time: Any
    ball_touch_geoms: Any  # (4,) bool, order MjxModel.touch_geoms
    ball_first_touch_time: Any  # nan if never
    ball_placed: Any  # bool
    ball_place_time: Any  # nan if not placed
    unreachable_ticks: Any  # int32: ticks where the leg IK target was out of reach
    kick: Any  # km.KickMetrics (the summary dict in the batch function's result)
    moved: Any  # bool: trial_rules.TrialTicks.moved (the placed ball was faster than TOUCH_SPEED at a tick)
    rest_since: Any  # trial_rules.rest_since at the last tick that counted (nan: the ball was moving)
    rested: Any  # bool: the trial ended because its ball rested after Placement.rest_after
    ball_traj: Any = None  # (R, 3), not frozen; None unless recording
    trunk_traj: Any = None  # (R, 3)


class Carry(NamedTuple):
    """The control-tick scan's carry."""

    d: Any  # mjx.Data
    cs: CtrlState
    out: Outcome


class SubCarry(NamedTuple):
    """The physics sub-step scan's carry (within one control tick)."""

    d: Any  # mjx.Data
    vmax: Any  # ball max speed so far
    vmax_t: Any
    touch: Any  # (4,) bool
    touch_t: Any
    kick: km.KickMetrics


def physics_step_fn(mm: MjxModel, servo: ServoParams) -> Callable:
    """(mx, d, q_ref, world=0) -> (d_next, ball speed after, ball-robot touch (4,) of the
    step's contacts). `world`: for a MuJoCo Warp model (mm.impl "warp"), the trial's world
    in the call (its lane: the contacts of all the worlds share one pool); ignored by MJX."""
    import jax.numpy as jnp
    from mujoco import mjx

    qadr, dadr = mm.qadr, mm.dadr
    bq, bd, bbody = mm.ball_q, mm.ball_d, mm.ball_body
    ball_geom, touch_geoms = mm.ball_geom, mm.touch_geoms
    b, t = mm.scene.ball, mm.scene.turf
    kp, kd, stall, no_load = (np.asarray(v, mm.float_dtype) for v in servo.as_tuple())
    # The actuator map (core.servo.joint_torque, the same servo model as the CPU
    # backends); None for a serial robot: servo_torque on the joints, as before.
    amap = None if servo.A is None else tuple(np.asarray(v, mm.float_dtype) for v in servo.map_tuple())
    nv, nbody = mm.model.nv, mm.model.nbody

    def touches(d, world):
        """(4,) bool: a penetrating contact of the ball with each touch geom in this step."""
        if mm.impl == "warp":  # one pool of contacts for every world of the call: this world's, the first nacon
            w = d._impl
            g1, g2 = w.contact__geom[:, 0], w.contact__geom[:, 1]
            pen = (jnp.arange(g1.shape[0]) < w.nacon[0]) & (w.contact__worldid == world) & (w.contact__dist < 0.0)
        else:
            c = d._impl.contact
            g1, g2 = c.geom[:, 0], c.geom[:, 1]
            pen = c.dist < 0.0
        other = jnp.where(g1 == ball_geom, g2, jnp.where(g2 == ball_geom, g1, -1))
        return jnp.stack([jnp.any(pen & (other == g)) for g in touch_geoms])

    def step(mx, d, q_ref, world=0):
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
        d = mjx.step(mx, d.replace(qfrc_applied=qfrc, xfrc_applied=xfrc))
        touch = touches(d, world)  # contacts of this step (computed from the pre-step positions)
        speed = jnp.sqrt(jnp.sum(d.qvel[bd:bd + 3] ** 2))
        return d, speed, touch

    return step


def sanity_check(mm: MjxModel, qpos, qvel, body_vel):
    """(code, value, index) of the first failed core.sanity check of one state (jnp):
    non-finite qpos / qvel, joint speed, ball speed, ball spin surface speed, robot
    body speed (`body_vel`: (n_bodies, 3) linear velocities of the bodies' centres of
    mass); code sanity.OK when all pass. Same checks, order and bounds as
    kickbench.sim.check_finite."""
    import jax.numpy as jnp

    fdt = qvel.dtype
    bd = mm.ball_d
    qpos_ok = jnp.all(jnp.isfinite(qpos))
    finite = qpos_ok & jnp.all(jnp.isfinite(qvel))
    aqd = jnp.abs(qvel[mm.dadr])
    j = jnp.argmax(aqd)
    ball = jnp.sqrt(jnp.sum(qvel[bd:bd + 3] ** 2))
    spin = jnp.sqrt(jnp.sum(qvel[bd + 3:bd + 6] ** 2)) * mm.scene.ball.radius  # |omega|: any frame
    s2 = jnp.sum(body_vel * body_vel, axis=-1)
    k = jnp.argmax(s2)
    body = jnp.sqrt(s2[k])
    failed = [~finite, aqd[j] > sanity.JOINT_SPEED_MAX, ball > sanity.BALL_SPEED_MAX,
              spin > sanity.BALL_SPEED_MAX, ~(body <= sanity.BODY_SPEED_MAX)]
    codes = [sanity.NON_FINITE, sanity.JOINT_SPEED, sanity.BALL_SPEED, sanity.BALL_SPIN, sanity.BODY_SPEED]
    nan = jnp.asarray(jnp.nan, fdt)
    code = jnp.select(failed, [jnp.int32(c) for c in codes], jnp.int32(sanity.OK))
    value = jnp.select(failed, [nan, aqd[j], ball, spin, body], nan).astype(fdt)
    index = jnp.select(failed, [jnp.where(qpos_ok, 1, 0).astype(jnp.int32), j.astype(jnp.int32), jnp.int32(0),
                                jnp.int32(0), k.astype(jnp.int32)], jnp.int32(0))
    return code, value, index


def body_velocities(mm: MjxModel, d):
    """(n_bodies, 3) world linear velocity of each robot body's centre of mass from
    d.cvel (the spatial velocity at the subtree centre of mass of the body's root), as
    MujocoBackend.fastest_body: of the state the last mjx.step integrated from."""
    import jax.numpy as jnp
    b = mm.robot_bodies
    cv = d.cvel[b]
    r = d.xipos[b] - d.subtree_com[mm.robot_roots]
    return cv[:, 3:] + jnp.cross(cv[:, :3], r)


def make_batch_fn(mm: MjxModel, controller: Controller, servo: ServoParams, n_ticks: int,
                  decimation: int, record_every: int, stop_ticks: int, stop_on_fall: bool = True) -> Callable:
    """One jitted program over the mesh of `mm` (mm.mesh: the devices, axis AXIS):
    (mx, dx0, plan, qpos0, qvel0, place: Placement, early_stop) -> (Outcome, ticks).

    Every per-trial argument and result has a leading batch dim sharded over AXIS
    (the batch a multiple of the device count); mx, dx0 and the scalar `early_stop`
    are replicated. Each device runs its shard (`shard_map`, no collectives): the
    control ticks in chunks of `stop_ticks` (a lax.scan) inside a lax.while_loop
    that ends after the horizon (`n_ticks`) or, when `early_stop`, as soon as every
    trial of the shard is done (diverged, its ball rested after place.rest_after:
    trial_rules.after_tick, or fell when `stop_on_fall`). `ticks` (one per device) is how
    many ticks that device ran. Outcome's `kick` is the kick_metrics.summary dict;
    `record_every` > 0 records ball and trunk positions every that many ticks
    (ball_traj, trunk_traj; nan after the shard stopped)."""
    import jax
    import jax.numpy as jnp
    from jax.sharding import PartitionSpec as P

    phys = physics_step_fn(mm, servo)
    dt = controller.config.dt
    h = mm.scene.timestep
    rq, rd, bq, bd = mm.root_q, mm.root_d, mm.ball_q, mm.ball_d
    qadr = mm.qadr
    radius = mm.scene.ball.radius
    n_rec = n_ticks // record_every + 1 if record_every > 0 else 0
    legs = [qadr[leg_joint_indices(side)] for side in ("left", "right")]  # core.gait LEFT, RIGHT
    K = max(1, min(int(stop_ticks), n_ticks))
    n_chunks = -(-n_ticks // K)

    def kick_sample(d, t, side):
        """kick_metrics.Sample of the state `d` for the leg `side` (0 left, 1 right)."""
        leg_q = jnp.where(side == 0, d.qpos[legs[0]], d.qpos[legs[1]])
        angvel = quat_to_mat(jnp, d.qpos[bq + 3:bq + 7]) @ d.qvel[bd + 3:bd + 6]  # body -> world
        return km.Sample(t, d.qpos[rq:rq + 3], d.qpos[rq + 3:rq + 7], leg_q, d.qpos[bq:bq + 3],
                         d.qvel[bd:bd + 3], angvel)

    def foot_tip(qpos, side):
        """World foot-tip point of leg `side` from the measured base pose and joint
        angles (kick_metrics.leg_geoms, as kickbench.kick_trial's placement)."""
        leg_q = jnp.where(side == 0, qpos[legs[0]], qpos[legs[1]])
        return km.leg_geoms(jnp, qpos[rq:rq + 3], qpos[rq + 3:rq + 7], leg_q, side)[3]

    def select(take, new, old):
        return type(old)(*(jnp.where(take, a, b) for a, b in zip(new, old)))

    def initial_outcome(qpos0, qvel0, place: Placement) -> Outcome:
        fdt = qpos0.dtype
        nan = jnp.asarray(jnp.nan, fdt)
        zero = jnp.asarray(0.0, fdt)
        # The initial state's sanity (kickbench.sim checks it before the first tick): the
        # robot starts with no angular or joint velocity, so every body moves with the trunk.
        code, value, index = sanity_check(mm, qpos0, qvel0, qvel0[rd:rd + 3][None])
        div0 = code != sanity.OK
        return Outcome(
            done=div0, fell=jnp.asarray(False), fall_time=nan,
            diverged=div0, diverge_time=jnp.where(div0, zero, nan), diverge_code=code, diverge_value=value,
            diverge_index=index, sim_time=zero,
            trunk_start=qpos0[rq:rq + 3], trunk_final=qpos0[rq:rq + 3], trunk_quat_final=qpos0[rq + 3:rq + 7],
            ball_start=qpos0[bq:bq + 3], ball_final=qpos0[bq:bq + 3],
            ball_final_speed=jnp.sqrt(jnp.sum(qvel0[bd:bd + 3] ** 2)),
            ball_max_speed=jnp.sqrt(jnp.sum(qvel0[bd:bd + 3] ** 2)), ball_max_speed_time=zero,
            ball_touch_geoms=jnp.zeros(4, bool), ball_first_touch_time=nan,
            ball_placed=jnp.asarray(False), ball_place_time=nan,
            unreachable_ticks=jnp.asarray(0, jnp.int32),
            kick=km.init(jnp, place.side, radius, -jnp.inf, qpos0[bq:bq + 3]),  # inactive until placed
            moved=jnp.asarray(False), rest_since=nan, rested=jnp.asarray(False),
            ball_traj=jnp.full((n_rec, 3), jnp.nan, fdt).at[0].set(qpos0[bq:bq + 3]) if n_rec else None,
            trunk_traj=jnp.full((n_rec, 3), jnp.nan, fdt).at[0].set(qpos0[rq:rq + 3]) if n_rec else None,
        )

    def init(dx0, plan, qpos0, qvel0, place: Placement) -> Carry:
        fdt = qpos0.dtype
        d = dx0.replace(qpos=qpos0, qvel=qvel0)
        cs = controller.init_state(jnp, plan)
        cs = CtrlState(*(jnp.asarray(x, fdt) for x in cs))
        return Carry(d, cs, initial_outcome(qpos0, qvel0, place))

    def tick(mx, plan, place: Placement, carry: Carry, i) -> Carry:
        """Control tick `i` (0-based; ticks at or past the horizon change no outcome) of one trial."""
        d, cs, out = carry
        fdt = d.qpos.dtype
        nan = jnp.asarray(jnp.nan, fdt)
        obs = Obs(d.qpos[rq + 3:rq + 7], d.qvel[rd + 3:rd + 6])
        cs, q_ref, info = controller.step(jnp, plan, cs, obs)
        # Times from the tick counter: one rounding each, no float32 drift of
        # an accumulated time (the CPU loop accumulates in float64).
        t0 = (i * dt).astype(fdt)
        t_now = ((i + 1) * dt).astype(fdt)
        cs = cs._replace(t=t_now)
        q_ref = q_ref.astype(fdt)
        alive = ~out.done & (i < n_ticks)

        # Kick metrics: every physics step of this tick if kick_metrics.fine
        # says so now, else its last step (kickbench.kick_trial's rule).
        fine = km.fine(jnp, out.kick)

        def sub(c: SubCarry, k) -> tuple[SubCarry, None]:
            if mm.impl == "warp":  # the trial's world in the call: its lane (contacts are pooled)
                d, speed, touch_now = phys(mx, c.d, q_ref, jax.lax.axis_index(LANES))
            else:
                d, speed, touch_now = phys(mx, c.d, q_ref)
            t_after = t0 + ((k + 1) * h).astype(fdt)
            sampled = km.update(jnp, c.kick, kick_sample(d, t_after, c.kick.side))
            kick = select(fine | (k == decimation - 1), sampled, c.kick)
            vmax_t = jnp.where(speed > c.vmax, t_after, c.vmax_t)
            vmax = jnp.maximum(c.vmax, speed)
            first = jnp.any(touch_now) & jnp.isnan(c.touch_t)
            touch_t = jnp.where(first, t0 + (k * h).astype(fdt), c.touch_t)
            return SubCarry(d, vmax, vmax_t, c.touch | touch_now, touch_t, kick), None

        c0 = SubCarry(d, out.ball_max_speed, out.ball_max_speed_time, out.ball_touch_geoms,
                      out.ball_first_touch_time, out.kick)
        sc, _ = jax.lax.scan(sub, c0, jnp.arange(decimation))
        d = sc.d

        base = d.qpos[rq:rq + 3]
        quat = d.qpos[rq + 3:rq + 7]
        code, value, index = sanity_check(mm, d.qpos, d.qvel, body_velocities(mm, d))
        div_now = alive & (code != sanity.OK)
        ok = alive & ~div_now  # this tick's state counts
        # The trial's rules on this tick's state (core.trial_rules, as kick_trial's on_tick):
        # the fall; from the tick after the placement, the ball's motion and rest window; the
        # end of the trial once its ball has rested after rest_after (frozen from the next tick).
        before = trial_rules.TrialTicks(out.fell, out.fall_time, out.moved, out.rest_since, out.rested)
        ticks = select(ok, trial_rules.after_tick(jnp, before, t_now, base, quat, d.qpos[bq:bq + 3], d.qvel[bd:bd + 3],
                                                  radius, place.rest_after, out.ball_placed), before)
        sel = lambda new, old: jnp.where(ok, new, old)  # noqa: E731
        new = out._replace(
            done=out.done | div_now | ticks.ended | (ticks.fell if stop_on_fall else False),
            fell=ticks.fell, fall_time=ticks.fall_time, moved=ticks.moved, rest_since=ticks.rest_since,
            rested=ticks.ended,
            diverged=out.diverged | div_now,
            diverge_time=jnp.where(div_now, t_now, out.diverge_time),
            diverge_code=jnp.where(div_now, code, out.diverge_code),
            diverge_value=jnp.where(div_now, value, out.diverge_value),
            diverge_index=jnp.where(div_now, index, out.diverge_index),
            sim_time=sel(t_now, out.sim_time),
            trunk_final=sel(base, out.trunk_final),
            trunk_quat_final=sel(quat, out.trunk_quat_final),
            ball_final=sel(d.qpos[bq:bq + 3], out.ball_final),
            ball_final_speed=sel(jnp.sqrt(jnp.sum(d.qvel[bd:bd + 3] ** 2)), out.ball_final_speed),
            ball_max_speed=sel(sc.vmax, out.ball_max_speed),
            ball_max_speed_time=sel(sc.vmax_t, out.ball_max_speed_time),
            ball_touch_geoms=sel(sc.touch, out.ball_touch_geoms),
            ball_first_touch_time=sel(sc.touch_t, out.ball_first_touch_time),
            unreachable_ticks=out.unreachable_ticks + (alive & info["unreachable"]).astype(jnp.int32),
            kick=select(ok, sc.kick, out.kick),
        )
        # Ball placement (kick trials): after this tick, like an on_tick hook
        # calling place_ball, at rest, offset (forward, left) in the heading
        # frame from the measured foot tip; the ball's outcomes restart there.
        now = ok & trial_rules.places_now(jnp, out.ball_placed, t_now, place.time)
        tip = foot_tip(d.qpos, place.side)
        fwd = jnp.stack([jnp.cos(place.yaw), jnp.sin(place.yaw)])
        left = jnp.stack([-fwd[1], fwd[0]])
        # the heading-frame offset in the world (exactly the offset itself at yaw 0, as
        # kickbench.batch_kicks passes trial_rules.placement_offset), added as the CPU loop adds it
        bpos = trial_rules.place_ball(jnp, tip, fwd * place.offset[0] + left * place.offset[1], radius)
        qpos = d.qpos.at[bq:bq + 3].set(jnp.where(now, bpos, d.qpos[bq:bq + 3]))
        qpos = qpos.at[bq + 3:bq + 7].set(jnp.where(now, jnp.asarray([1.0, 0.0, 0.0, 0.0], fdt),
                                                    d.qpos[bq + 3:bq + 7]))
        qvel = d.qvel.at[bd:bd + 6].set(jnp.where(now, 0.0, d.qvel[bd:bd + 6]))
        new = new._replace(
            ball_placed=out.ball_placed | now,
            ball_place_time=jnp.where(now, t_now, out.ball_place_time),
            ball_start=jnp.where(now, bpos, new.ball_start),
            ball_final=jnp.where(now, bpos, new.ball_final),
            ball_final_speed=jnp.where(now, 0.0, new.ball_final_speed),
            ball_max_speed=jnp.where(now, 0.0, new.ball_max_speed),
            ball_max_speed_time=jnp.where(now, t_now, new.ball_max_speed_time),
            ball_touch_geoms=new.ball_touch_geoms & ~now,
            ball_first_touch_time=jnp.where(now, nan, new.ball_first_touch_time),
            kick=select(now, km.init(jnp, place.side, radius, place.window_end, bpos), new.kick),
        )
        d = d.replace(qpos=qpos, qvel=qvel)
        if n_rec:
            j = jnp.minimum((i + 1) // record_every, n_rec - 1)
            w = (((i + 1) % record_every) == 0) & (i < n_ticks)
            new = new._replace(
                ball_traj=out.ball_traj.at[j].set(jnp.where(w, d.qpos[bq:bq + 3], out.ball_traj[j])),
                trunk_traj=out.trunk_traj.at[j].set(jnp.where(w, base, out.trunk_traj[j])))
        return Carry(d, cs, new)

    def one(mx, dx0, plan, qpos0, qvel0, place: Placement, early_stop):
        """One trial (vmapped over the device's trials, axis LANES): chunks of K ticks
        until the horizon or, when `early_stop`, until every trial of the device is done
        (the while loop's predicate is a psum over LANES, the same for every trial, so
        the loop runs as one and every trial's state evolves exactly as in one long scan)."""
        def chunk(state):
            carry, c = state
            carry, _ = jax.lax.scan(lambda cr, j: (tick(mx, plan, place, cr, c * K + j), None), carry,
                                    jnp.arange(K, dtype=jnp.int32))
            return carry, c + 1

        def more(state):
            carry, c = state
            running = jax.lax.psum((~carry.out.done).astype(jnp.int32), LANES)
            return (c < n_chunks) & ~(early_stop & (running == 0))

        carry, c = jax.lax.while_loop(more, chunk, (init(dx0, plan, qpos0, qvel0, place), jnp.int32(0)))
        out = carry.out
        return out._replace(kick=km.summary(jnp, out.kick)), jnp.minimum(c * K, n_ticks)

    vone = jax.vmap(one, in_axes=(None, None, 0, 0, 0, 0, None), axis_name=LANES)

    def shard(mx, dx0, plan, qpos0, qvel0, place: Placement, early_stop):
        """This device's slice of the batch; `ticks` (1,): the ticks it ran."""
        out, ticks = vone(mx, dx0, plan, qpos0, qvel0, place, early_stop)
        return out, ticks[:1]

    b, rep = P(AXIS), P()
    return jax.jit(jax.shard_map(shard, mesh=mm.mesh, in_specs=(rep, rep, b, b, b, b, rep), out_specs=(b, b),
                                 check_vma=False))


def plan_spec(batch: int, plan_size: int, fd, sharding=None) -> Plan:
    """jax.ShapeDtypeStruct of a stacked Plan (batch, plan_size) in float dtype `fd`
    (with `sharding`, e.g. the batch axis over a mesh)."""
    import functools

    import jax
    S = functools.partial(jax.ShapeDtypeStruct, sharding=sharding)
    return Plan(
        t0=S((batch, plan_size), fd), dur=S((batch, plan_size), fd), ds=S((batch, plan_size), fd),
        swing=S((batch, plan_size), np.int32), foot_from=S((batch, plan_size, 2, 3), fd),
        foot_to=S((batch, plan_size, 2, 3), fd), zmp_from=S((batch, plan_size, 2), fd),
        zmp_to=S((batch, plan_size, 2), fd), lift=S((batch, plan_size), fd),
        kick_kind=S((batch, plan_size), np.int32),
        kick_param=S((batch, plan_size, KICK_PARAMS), fd))


def placement_spec(batch: int, fd, sharding=None) -> Placement:
    import functools

    import jax
    S = functools.partial(jax.ShapeDtypeStruct, sharding=sharding)
    return Placement(S((batch,), fd), S((batch,), np.int32), S((batch, 2), fd), S((batch,), fd), S((batch,), fd),
                     S((batch,), fd))


def initial_qpos_qvel(mm: MjxModel, controller: Controller, plans: Plan, ball_pos, ball_vel=None,
                      base_linvel=None) -> tuple[np.ndarray, np.ndarray]:
    """(B, nq), (B, nv) host arrays of the loop's initial state, as the CPU backend's
    reset(initial_state(...)): ball_pos (B, 3); ball_vel, base_linvel (B, 3) or None."""
    m = mm.model
    n = plans.t0.shape[0]
    qpos = np.repeat(np.asarray(m.qpos0, float)[None], n, axis=0)
    qvel = np.zeros((n, m.nv))
    rq, bq = mm.root_q, mm.ball_q
    z0 = np.asarray(plans.zmp_from)[:, 0, :]  # initial ZMP, as Controller.initial_trunk_pose
    qpos[:, rq] = z0[:, 0] - controller.com_offset[0]
    qpos[:, rq + 1] = z0[:, 1] - controller.com_offset[1]
    qpos[:, rq + 2] = controller.initial_trunk_pose(Plan(*(np.asarray(x)[0] for x in plans)))[2]
    qpos[:, rq + 3:rq + 7] = (1.0, 0.0, 0.0, 0.0)
    qpos[:, mm.qadr] = controller.standing_pose()[None]
    qpos[:, bq:bq + 3] = np.broadcast_to(np.asarray(ball_pos, float), (n, 3))
    qpos[:, bq + 3:bq + 7] = (1.0, 0.0, 0.0, 0.0)
    if ball_vel is not None:
        qvel[:, mm.ball_d:mm.ball_d + 3] = np.broadcast_to(np.asarray(ball_vel, float), (n, 3))
    if base_linvel is not None:
        qvel[:, mm.root_d:mm.root_d + 3] = np.broadcast_to(np.asarray(base_linvel, float), (n, 3))
    return qpos.astype(mm.float_dtype), qvel.astype(mm.float_dtype)


def plan_to_device_dtype(plans: Plan, fd) -> Plan:
    return Plan(*(np.asarray(x).astype(fd) if np.issubdtype(np.asarray(x).dtype, np.floating)
                  else np.asarray(x).astype(np.int32) for x in plans))


__all__ = ["AXIS", "Carry", "Outcome", "Placement", "SubCarry", "body_velocities", "initial_qpos_qvel", "make_batch_fn",
           "physics_step_fn", "placement_spec", "plan_spec", "plan_to_device_dtype", "sanity_check"]
