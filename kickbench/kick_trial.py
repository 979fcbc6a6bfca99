"""One in-walk kick trial: walk, kick on a step of the kicking leg, keep walking,
follow the ball until it rests, measure."""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, replace

import numpy as np

from .core import kick_metrics as km
from .core import kicks, trial_rules
from .core.controller import Controller
from .core.kick_plan import (derive_directional, derive_max_impulse, foot_yaw_for, foot_yaw_turn_time, inward_room,
                              kick_beta, outward, strike_point)
from .core.gait import LEFT, RIGHT, Plan, plan_steps, smoothstep5
from .core.kinematics import hip_point, leg_fk, quat_to_mat
from .core.robot import ANKLE_TO_SOLE, FOOT_HEIGHT, FOOT_LENGTH, FOOT_WIDTH, FOOT_X_OFFSET, leg_joint_indices
from .core.xputil import clip
from .kick_scenario import KickApproach, KickGait, Placements
from .results import NAN
from .scenario import Scenario
from .sim import simulate
from .trial_rows import KickOutcome, kick_row
from .trials import controller_for


def placement_values(sc: Scenario, index: int) -> tuple[float, float, float]:
    """(x_b, lateral, angle) of placement `index`; random placements depend only on
    the scenario's seed and the index."""
    pl: Placements = sc.placements
    if pl.kind == "fixed":
        return pl.x_b[0], pl.lateral[0], pl.angle[0]
    if pl.kind == "grid":
        return tuple(itertools.product(pl.x_b, pl.lateral, pl.angle))[index]
    rng = np.random.default_rng(np.random.SeedSequence([sc.seed, 7919, index]))

    def draw(v):
        return float(v[0]) if len(v) == 1 else float(rng.uniform(v[0], v[1]))
    return draw(pl.x_b), draw(pl.lateral), draw(pl.angle)


def plan_kick(sc: Scenario, kick: KickApproach, controller: Controller, x_b: float) -> kicks.MaxImpulseKick:
    """The maximum-impulse kick for a ball x_b ahead of the foot tip: derived from the
    controller's robot (plan = "robot", core/kick_plan.py) or from the kick's own keys."""
    cfg = controller.config
    if kick.plan == "robot":
        return derive_max_impulse(controller.robot, kick.leg, controller.standing_pose(), sc.ball.radius, x_b,
                                  cfg.hip_height, cfg.gait.foot_y, sc.placements.noise, kick.kick_step_hz,
                                  sc.kick_gait.kick_lift)[0]
    return kicks.plan_max_impulse(kick.leg, controller.standing_pose(), sc.ball.radius, x_b, cfg.hip_height,
                                  kick.omega_k, kick.theta_ext, kick.knee_gain, kick.alpha_scale,
                                  robot=controller.robot)


def plan_directional(sc: Scenario, kick: KickApproach, controller: Controller, x_b: float, foot_yaw: bool = False):
    """The maximum-impulse kick swung towards kick.direction_deg (plan = "robot" only: the
    parser refuses an explicit plan with a direction), x_b from the foot's strike point:
    (kick, core.kick_plan.DirectionalDerivation). Without `foot_yaw` (the shipped plan) the
    swing plane alone turns; with it the kicking foot turns outwards by
    phi = core.kick_plan.foot_yaw_for(direction) for the kick (docs/kicks.md, "The kicking
    foot yawed": measured, it does not pay)."""
    cfg = controller.config
    direction = math.radians(kick.direction_deg)
    phi = foot_yaw_for(controller.robot, kick.leg, direction) if foot_yaw else 0.0
    return derive_directional(controller.robot, kick.leg, controller.standing_pose(), sc.ball.radius, x_b,
                              cfg.hip_height, cfg.gait.foot_y, sc.placements.noise, kick.kick_step_hz,
                              direction, foot_yaw=phi, lift=sc.kick_gait.kick_lift)


FOOT_YAW = False  # the shipped directional plan turns the swing plane alone; True yaws the kicking foot (measured, docs/kicks.md: it does not pay)


@dataclass
class KickSetup:
    plan: Plan
    kick_step: int
    side: int  # LEFT / RIGHT
    ball_pos: np.ndarray
    heading: float
    t_kick_start: float  # start of the kick step's single support
    step_duration: float
    t_k: float
    mi: kicks.MaxImpulseKick | None
    x_b: float
    lateral: float
    angle: float
    noise: np.ndarray
    # lateral and omnidirectional kicks (KickApproach.omni; the defaults are the sagittal kick's)
    omni: bool = False
    target_direction: float = 0.0  # rad, 0 forward, pi/2 outwards, from the heading before any turn
    target_yaw: float = 0.0  # the target direction in the world, rad
    beta: float = 0.0  # the kick's direction in the kicking foot's frame, rad (+ = left)
    strike: np.ndarray | None = None  # (x, y) of the foot's strike point from the ankle point, foot frame
    t_command: float = NAN  # when the kick was commanded: the first step that is not walking as before
    turn_steps: int = 0
    backswing: float = NAN  # the waveform's backswing after the stance foot's clearance (m)
    foot_yaw: float = 0.0  # the kicking foot's yaw for the kick, rad, foot frame (+ = left; core.kicks.kick_yaw)
    yaw_time: float = 0.0  # the time it takes to turn there (and back), s
    t_place: float = NAN  # when the ball is placed (NaN: when the kick step begins)


def setup_kick(sc: Scenario, kick: KickApproach, controller: Controller, placement: int, seed: int,
               pad_to: int | None = None) -> KickSetup:
    kg: KickGait = sc.kick_gait
    rng = np.random.default_rng(seed)
    x_b, lateral, angle = placement_values(sc, placement)
    noise = rng.normal(0.0, sc.placements.noise, 2) if sc.placements.noise > 0 else np.zeros(2)
    jitter = float(rng.uniform(0.0, kg.start_jitter_s)) if kg.start_jitter_s > 0 else 0.0
    gait = replace(controller.config.gait, stand_time=controller.config.gait.stand_time + jitter)
    side = RIGHT if kick.leg == "right" else LEFT
    if kick.omni:
        return _setup_omni(sc, kick, controller, gait, side, x_b, lateral, angle, noise, pad_to)
    kk = kg.steps_before + 1
    first = side if kk % 2 == 1 else 1 - side
    ds = gait.double_support * gait.step_time
    mi = None
    if kick.approach == "max_impulse":
        mi = plan_kick(sc, kick, controller, x_b)
        dur = ds + mi.t_k
        kind, param = kicks.MAX_IMPULSE, mi.param(ds)
        t_k = mi.t_k
    else:
        dur = gait.step_time
        wf = kicks.WaveformKick(kick.forward, kick.backswing, kick.peak, kick.width, kick.lift)
        kind, param = kicks.WAVEFORM, wf.param(ds, dur - ds)
        t_k = dur - ds
    n_after = int(math.ceil(kg.walk_after_s * gait.step_hz))
    plan = plan_steps(kg.steps_before + 1 + n_after, kg.velocity, gait, first_swing=first,
                      durations={kk: dur}, kicks={kk: (kind, param)}, hold=(kk,), lifts={kk: kg.kick_lift},
                      pad_to=pad_to)
    foot = plan.foot_to[kk, side]  # where the kicking foot stands at the kick
    yaw = float(foot[2])
    tip = foot[:2] + np.array([math.cos(yaw), math.sin(yaw)]) * (FOOT_LENGTH / 2)
    # planned; the trial places the ball from the measured tip when the kick step begins
    ball_xy = tip + trial_rules.placement_offset(yaw, x_b, angle, lateral, noise)
    return KickSetup(plan=plan, kick_step=kk, side=side, ball_pos=np.array([*ball_xy, sc.ball.radius]),
                     heading=yaw, t_kick_start=float(plan.t0[kk] + ds), step_duration=dur, t_k=t_k, mi=mi,
                     x_b=x_b, lateral=lateral, angle=angle, noise=noise, t_command=float(plan.t0[kk]))


def turn_plan(direction: float, turn_rate: float, step_time: float, side: str) -> tuple[int, float]:
    """(leading steps, yaw rate) of a walk-turn by `direction` (rad) towards the kicking leg's
    side at no more than `turn_rate`: the gait turns only on steps whose swing foot leads
    (core.gait.plan_steps), 2 turn_rate step_time per leading step, so the turn takes the
    fewest leading steps that stay within the rate, each turning direction / n."""
    if direction <= 0.0:
        return 0, 0.0
    n = int(math.ceil(direction / (2.0 * turn_rate * step_time) - 1e-9))
    return n, outward(side) * direction / (n * 2.0 * step_time)


def _setup_omni(sc: Scenario, kick: KickApproach, controller: Controller, gait, side: int, x_b: float,
                lateral: float, angle: float, noise: np.ndarray, pad_to: int | None) -> KickSetup:
    """A kick towards kick.direction_deg (docs/kicks.md, "Lateral and omnidirectional"):
    aim "swing" swings it there from the same stance (the maximum-impulse kick planned for
    the direction, the waveform's offset turned to it with its backswing kept off the stance
    foot); aim "turn" walk-turns to face the target first (leading steps of the kicking leg,
    each followed by the other foot) and kicks forward. The ball lies x_b from the foot's
    strike point along the target direction."""
    kg: KickGait = sc.kick_gait
    direction = math.radians(kick.direction_deg)
    turn = kick.aim == "turn"
    n_lead, wz = turn_plan(direction, kick.turn_rate, gait.step_time, kick.leg) if turn else (0, 0.0)
    kick_dir = 0.0 if turn else direction  # the kick's own direction, from the heading it kicks with
    beta = kick_beta(kick.leg, kick_dir)
    kk = kg.steps_before + 2 * n_lead + 1
    first = side if kk % 2 == 1 else 1 - side
    ds = gait.double_support * gait.step_time
    mi = None
    back = NAN
    phi, turn = 0.0, 0.0  # the kicking foot's yaw (signed, foot frame) and its turning time
    if kick.approach == "max_impulse":
        if kick_dir > 0.0:
            mi, der = plan_directional(sc, kick, controller, x_b, FOOT_YAW)
            phi = outward(kick.leg) * der.foot_yaw
            cfg = controller.config
            turn = foot_yaw_turn_time(controller.robot, kick.leg, controller.standing_pose(), der.foot_yaw,
                                      cfg.hip_height, sc.ball.radius, cfg.gait.foot_y)
        else:
            mi = plan_kick(sc, kick, controller, x_b)
        if kick.wait_s is not None:
            wait = kick.wait_s
        else:
            wait = impact_centring_wait(mi, kick.kick_step_hz) if kick.plan == "robot" else 0.0
        # the foot turns in the `turn` before the kick and back in the `turn` after it (none without a yaw)
        dur = ds + wait + turn + mi.t_k + turn
        kind, param = kicks.MAX_IMPULSE, mi.param(ds + wait + turn)
        if phi != 0.0:
            param[kicks.FOOT_YAW], param[kicks.FOOT_YAW_TIME] = phi, turn
        if kick.arm_swing:
            param[kicks.ARM_SWING] = arm_swing_amplitude(kick.leg, kick_dir)
        t_k = mi.t_k
    else:
        dur = gait.step_time
        # the backswing moves the foot back along the kick line, towards the stance foot by
        # backswing sin(direction): no further than the clearance allows (core.kick_plan.inward_room)
        towards = math.sin(kick_dir)
        back = kick.backswing if towards < 1e-9 else min(kick.backswing, inward_room(gait.foot_y) / towards)
        wf = kicks.WaveformKick(kick.forward, back, kick.peak, kick.width, kick.lift)
        kind, param = kicks.WAVEFORM, kicks.with_direction(wf.param(ds, dur - ds), beta)
        t_k = dur - ds
    n_after = int(math.ceil(kg.walk_after_s * gait.step_hz))
    velocities = {kg.steps_before + i: (kg.velocity[0], 0.0, wz) for i in range(1, 2 * n_lead + 1)}
    plan = plan_steps(kk + n_after, kg.velocity, gait, first_swing=first, durations={kk: dur},
                      kicks={kk: (kind, param)}, hold=(kk,), lifts={kk: kg.kick_lift}, pad_to=pad_to,
                      velocities=velocities)
    foot = plan.foot_to[kk, side]
    yaw = float(foot[2])
    start_yaw = float(plan.foot_to[0, side, 2])
    target_yaw = start_yaw + outward(kick.leg) * direction
    # the strike point in the (yawed) kicking foot's frame: the swing runs at kick_dir - |phi| there
    strike = strike_point(kick.leg, kick_dir - abs(phi))
    c, s_ = math.cos(yaw), math.sin(yaw)
    ankle = foot[:2] - np.array([c, s_]) * FOOT_X_OFFSET
    if phi != 0.0:  # turned about the ankle, shifted out (core.kicks.yaw_widening)
        w = float(kicks.yaw_widening(np, phi))
        ankle = ankle + np.array([-s_, c]) * w
        c, s_ = math.cos(yaw + phi), math.sin(yaw + phi)
    strike_w = ankle + np.array([c * strike[0] - s_ * strike[1], s_ * strike[0] + c * strike[1]])
    su = KickSetup(plan=plan, kick_step=kk, side=side, ball_pos=np.zeros(3), heading=yaw,
                   t_kick_start=float(plan.t0[kk] + ds), step_duration=dur, t_k=t_k, mi=mi, x_b=x_b, lateral=lateral,
                   angle=angle, noise=noise, omni=True, target_direction=direction, target_yaw=target_yaw, beta=beta,
                   strike=strike, t_command=float(plan.t0[kg.steps_before + 1]), turn_steps=2 * n_lead, backswing=back,
                   foot_yaw=phi, yaw_time=turn,
                   # a yawed foot: the ball placed once it has turned (when the kick starts), from its measured strike point
                   t_place=float(plan.t0[kk] + ds + wait + turn) if phi != 0.0 else NAN)
    su.ball_pos = ball_towards_target(strike_w, su, sc.ball.radius)
    return su


def arm_swing_amplitude(leg: str, direction: float) -> float:
    """The arms' counter-swing for a kick swung towards `direction` (rad from forward): a
    quarter turn about the trunk's forward axis, against the kicking leg's outward roll,
    scaled by the swing's sideways share |sin direction| (core.kicks.arm_swing; each arm
    stops 0.05 rad inside its range, core.controller.ARM_RANGE_MARGIN: at 90 deg the arm on
    the stance side rises 1.4 rad and the kicking side's turns in 0.4)."""
    return -outward(leg) * 0.5 * math.pi * abs(math.sin(direction))


def impact_centring_wait(mi: kicks.MaxImpulseKick, kick_step_hz: float) -> float:
    """How long the kick waits in the single support before its Prepare so that the planned
    impact falls in the middle of the single support, within the kick step's budget
    1 / kick_step_hz (the paper: the support lasts at least t_k). Mid single support the
    gait's lateral shift onto the stance foot has come to rest (early in it the trunk still
    carries the swing foot towards the stance side at up to 0.3 m/s, which turns a diagonal
    kick's path by 10-18 deg) and the step's raised-cosine lift is at its height, so the foot
    box spans the ball's centre. A kick that fills its budget (the sagittal plan at 0.7 Hz)
    does not wait."""
    wait = min(mi.t_k - 2.0 * mi.t_impact, 1.0 / kick_step_hz - mi.t_k)
    return wait if wait > 1e-9 else 0.0  # a budget filled to rounding (t_k = 1 / f_g by bisection) waits not at all


def ball_towards_target(strike_w: np.ndarray, su: KickSetup, radius: float) -> np.ndarray:
    """Ball centre x_b from the foot's strike point along the target direction (turned by
    the approach angle), `lateral` beside that line, plus the trial's placement noise: the
    omnidirectional kicks' ball_in_front (core.trial_rules.placement_offset)."""
    off = trial_rules.placement_offset(su.target_yaw, su.x_b, su.angle, su.lateral, su.noise)
    return trial_rules.place_ball(np, np.asarray(strike_w, float), off, radius)


PARKED_BALL = (30.0, 30.0, 0.11)  # where the ball waits until the kick step begins


def ball_offset(su: "KickSetup") -> np.ndarray:
    """World (x, y) of the ball from the kicking foot's measured tip: x_b ahead along the
    planned heading turned by the approach angle, `lateral` beside it, plus the trial's
    placement noise (core.trial_rules.placement_offset; the batching loop adds the same
    offset to its measured tip)."""
    return trial_rules.placement_offset(su.heading, su.x_b, su.angle, su.lateral, su.noise)


def ball_in_front(tip_w: np.ndarray, su: "KickSetup", radius: float) -> np.ndarray:
    """Ball centre ball_offset from the measured foot tip `tip_w`, on the ground."""
    return trial_rules.place_ball(np, np.asarray(tip_w, float), ball_offset(su), radius)


def _leg(side: int) -> np.ndarray:
    return leg_joint_indices("left" if side == LEFT else "right")




def measured_strike(obs, side: int, strike: np.ndarray) -> np.ndarray:
    """World position of the kicking foot's strike point (foot frame (x, y) from the ankle,
    at the foot box's mid-height), from the measured base pose and joints (for the sagittal
    strike point, kick_metrics.leg_geoms' tip)."""
    r_base = quat_to_mat(np, obs.base_quat)
    ankle, r_foot = leg_fk(np, obs.joint_q[_leg(side)])
    ankle_w = obs.base_pos + r_base @ (hip_point("left" if side == LEFT else "right") + ankle)
    return ankle_w + r_base @ r_foot @ np.array([strike[0], strike[1], -ANKLE_TO_SOLE + FOOT_HEIGHT / 2])


_BOX = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)]) * \
    np.array([FOOT_LENGTH, FOOT_WIDTH, FOOT_HEIGHT])
_FOOT_CENTRE = np.array([FOOT_X_OFFSET, 0.0, -ANKLE_TO_SOLE + FOOT_HEIGHT / 2])


def feet_gap(obs) -> float:
    """Separation of the two foot boxes (m; negative: they overlap by that much), from the
    measured base pose and joints: the largest gap between their projections over the 15
    separating axes of two boxes (each box's 3 axes and their cross products), which is
    the boxes' distance where they face each other and a lower bound of it elsewhere. The
    engines do not collide the robot with itself, so this is how a kick that swings one
    foot through the other would be seen."""
    r_base = quat_to_mat(np, obs.base_quat)
    boxes, rots = [], []
    for side in (LEFT, RIGHT):
        ankle, r_foot = leg_fk(np, obs.joint_q[_leg(side)])
        rot = r_base @ r_foot
        centre = obs.base_pos + r_base @ (hip_point("left" if side == LEFT else "right") + ankle) + rot @ _FOOT_CENTRE
        boxes.append(centre + _BOX @ rot.T)
        rots.append(rot)
    axes = [*rots[0].T, *rots[1].T] + [np.cross(a, b) for a in rots[0].T for b in rots[1].T]
    axes = np.array([a / np.linalg.norm(a) for a in axes if np.linalg.norm(a) > 1e-6])
    pa, pb = boxes[0] @ axes.T, boxes[1] @ axes.T
    gaps = np.maximum(pb.min(axis=0) - pa.max(axis=0), pa.min(axis=0) - pb.max(axis=0))
    return float(gaps.max())


def planned_foot_path(su: KickSetup, ts: np.ndarray) -> np.ndarray:
    """Planned centre (T, 3) of the kicking foot at times `ts` inside the kick step:
    core.gait.foot_poses' swing plus the kick offset along the foot's heading, as
    the controller builds it (vectorised over time)."""
    k, p = su.kick_step, su.plan
    tau = ts - p.t0[k]
    s = clip(np, (tau - p.ds[k]) / max(float(p.dur[k] - p.ds[k]), 1e-6), 0.0, 1.0)
    f0, f1 = p.foot_from[k, su.side], p.foot_to[k, su.side]
    xy_yaw = f0 + (f1 - f0) * smoothstep5(s)[:, None]
    z = p.lift[k] * 0.5 * (1.0 - np.cos(2.0 * np.pi * s))
    dx, dy, dz, _ = kicks.kick_offset(np, p.kick_kind[k], p.kick_param[k], tau)
    yaw = xy_yaw[:, 2]
    return np.stack([xy_yaw[:, 0] + np.cos(yaw) * dx - np.sin(yaw) * dy, xy_yaw[:, 1] + np.sin(yaw) * dx + np.cos(yaw) * dy,
                     z + dz], axis=1)


def planned_foot_speed(su: KickSetup) -> float:
    """Planned foot speed of the kick: omega_k (z_h - r_b) for the maximum-impulse
    kick (the lever of Eq. 9); for the waveform, the planned foot's peak speed while
    it moves forward (1 ms differences of planned_foot_path over the kick step)."""
    if su.mi is not None:
        return su.mi.omega_k * su.mi.radius
    t0 = float(su.plan.t0[su.kick_step])
    v = np.diff(planned_foot_path(su, np.arange(t0, t0 + su.step_duration, 1e-3)), axis=0) / 1e-3
    forward = v[:, :2] @ np.array([math.cos(su.heading + su.beta), math.sin(su.heading + su.beta)]) > 0.0
    return float(np.linalg.norm(v[forward], axis=1).max()) if forward.any() else NAN


def placement_time(su: KickSetup) -> float:
    """When the ball is placed: the kick step's start (a yawed directional kick: once the
    foot has turned, KickSetup.t_place)."""
    return su.t_place if math.isfinite(su.t_place) else float(su.plan.t0[su.kick_step])


def kick_window_end(su: KickSetup) -> float:
    """Last time the kick metrics sample: WINDOW_AFTER after the kick step ends."""
    return float(su.plan.t0[su.kick_step] + su.step_duration) + km.WINDOW_AFTER


def walk_end_time(sc: Scenario, su: KickSetup) -> float:
    """End of the walk after the kick step: from then on the trial ends when its ball
    rests (core.trial_rules.after_tick's rest_after), on every engine."""
    return float(su.plan.t0[su.kick_step] + su.step_duration) + sc.kick_gait.walk_after_s


@dataclass
class KickTrace:
    """Per-tick series of a kick trial (the ball's rest position, the leg-angle plot, ball
    trajectories); the kick metrics come from kick_metrics, sampled per physics step."""

    t: list
    ball: list
    ball_vel: list
    tip: list
    theta_plan: list
    theta_meas: list


def run_kick(backend, sc: Scenario, kick: KickApproach, placement: int, trial: int, seed: int,
             controller: Controller | None = None, trace: bool = False):
    """Run one kick trial; returns its TrialRow (and the KickTrace when `trace`). The trial's
    rules (placement, fall, moved, rest, end) are core.trial_rules', the metrics
    core.kick_metrics', as in the batching loop (backends/mjx_loop.py)."""
    controller = controller or controller_for(sc)
    su = setup_kick(sc, kick, controller, placement, seed)
    kick_end = float(su.plan.t0[su.kick_step] + su.step_duration)
    walk_end = walk_end_time(sc, su)
    tr = KickTrace([], [], [], [], [], [])
    lever = controller.config.hip_height - sc.ball.radius
    radius = sc.ball.radius
    state = {"ticks": trial_rules.init_ticks(np, np.float64(0.0)), "placed": False, "metrics": None,
             "feet_gap": math.inf, "yaw_at_kick": NAN}
    t_step = float(su.plan.t0[su.kick_step])
    t_place = placement_time(su)
    legs = _leg(su.side)

    def fine(t):  # physics-step sampling where kick_metrics asks for it, inside the window
        m = state["metrics"]
        return m is not None and t < float(m.t_end) and bool(km.fine(np, m))

    def on_sample(obs):
        if state["metrics"] is not None:
            state["metrics"] = km.update(np, state["metrics"], km.Sample(
                obs.t, obs.base_pos, obs.base_quat, obs.joint_q[legs], obs.ball_pos, obs.ball_vel, obs.ball_angvel))

    def on_tick(obs, info):
        t = obs.t
        placing = bool(trial_rules.places_now(np, state["placed"], t, t_place))
        # the trial's rules on this tick's state; the ball counts from the tick after its placement
        state["ticks"] = ticks = trial_rules.after_tick(np, state["ticks"], t, obs.base_pos, obs.base_quat, obs.ball_pos,
                                                        obs.ball_vel, radius, walk_end, state["placed"])
        # the measured foot tip (kick_metrics.leg_geoms, the batching loop's too)
        tip_w = km.leg_geoms(np, obs.base_pos, obs.base_quat, obs.joint_q[legs], su.side)[3]
        if placing:
            # The ball is put x_b ahead of the kicking foot's measured tip when the
            # kick step begins (gait drift would otherwise change x_b trial to trial);
            # a lateral or omnidirectional kick's x_b from its strike point along the target.
            if su.omni:
                su.ball_pos = ball_towards_target(measured_strike(obs, su.side, su.strike), su, radius)
                qb = obs.base_quat
                state["yaw_at_kick"] = math.atan2(2 * (qb[0] * qb[3] + qb[1] * qb[2]), 1 - 2 * (qb[2] ** 2 + qb[3] ** 2))
            else:
                su.ball_pos = ball_in_front(tip_w, su, radius)
            backend.place_ball(su.ball_pos)
            state["placed"] = True
            state["metrics"] = km.init(np, su.side, radius, kick_window_end(su), su.ball_pos)
            return False
        if t >= t_step and t <= kick_end:  # the whole kick step (a yawed foot turns before the ball is placed)
            state["feet_gap"] = min(state["feet_gap"], feet_gap(obs))
        tr.t.append(t)
        tr.ball.append(obs.ball_pos.copy())
        tr.ball_vel.append(obs.ball_vel.copy())
        tr.tip.append(tip_w)
        # Swing angle: planned from the kick; measured by inverting Eq. 9 on the
        # measured ankle offset, i.e. the planned offset plus the tracking error
        # FK(q) - FK(q_ref) of the kicking leg, in the trunk frame.
        tau = t - float(su.plan.t0[su.kick_step])
        in_step = 0.0 <= tau <= su.step_duration
        th_plan, th_meas = NAN, NAN
        if in_step:
            p = su.plan.kick_param[su.kick_step]
            if su.mi is not None:
                th_plan = float(kicks.max_impulse_angle(np, p, tau - p[0])[0])
            a_meas, _ = leg_fk(np, obs.joint_q[legs])
            a_ref, _ = leg_fk(np, np.asarray(info["q_ref"])[legs])
            dx, dz = (float(v) for v in info["kick_offset"])
            err = a_meas - a_ref
            if su.beta != 0.0:  # the offset and the error along the kick's direction
                dx = float(kicks.swing_offset(np, su.plan.kick_kind[su.kick_step], p, tau)[0])
                err = np.array([err[0] * math.cos(su.beta) + err[1] * math.sin(su.beta), 0.0, err[2]])
            th_meas = math.atan2(dx + err[0], lever - (dz + err[2]))
        tr.theta_plan.append(th_plan)
        tr.theta_meas.append(th_meas)
        return bool(ticks.ended)

    res = simulate(backend, controller, su.plan, sc.kick_gait.timeout_s, ball_pos=PARKED_BALL, stop_on_fall=False,
                   on_tick=on_tick, fine=fine, on_sample=on_sample)
    ticks = state["ticks"]
    start_base = res.start.base_pos if res.start is not None else np.zeros(3)
    outcome = KickOutcome(
        error=res.error or "", fell=bool(ticks.fell), fall_time=float(ticks.fall_time), sim_time=res.sim_time,
        wall_time=res.wall_time, trunk_start=start_base,
        trunk_final=res.final.base_pos if res.final is not None else start_base,
        ball_start=su.ball_pos, ball_final=tr.ball[-1] if tr.ball else np.zeros(3), moved=bool(ticks.moved),
        rest_since=float(ticks.rest_since),
        kick=km.summary(np, state["metrics"]) if state["metrics"] is not None else None,
        min_feet_gap=state["feet_gap"], yaw_at_kick=state["yaw_at_kick"])
    row = kick_row(sc, backend.name, kick, placement, trial, seed, su, walk_end, planned_foot_speed(su), outcome)
    return (row, tr, su) if trace else row
