"""Kick sections of a scenario: [[kick]] approaches, [placement], [kick_gait]."""
from __future__ import annotations

import math
from dataclasses import dataclass

from .core.robot import NO_LOAD_SPEED
from .toml_table import _Table, in_range

APPROACHES = ("max_impulse", "waveform")
PLANS = ("explicit", "robot")
DERIVED_KEYS = ("omega_k", "theta_ext", "knee_gain", "alpha_scale")
PLACEMENT_KINDS = ("fixed", "grid", "random")
HIP_PITCH_RANGE = (-2.0, 1.0)  # core/robot.py; swing angles must stay inside it
X_B_GAP = 0.01  # m: x_b is at least the ball radius plus this gap (the ball must not overlap the foot tip)
AIMS = ("swing", "turn")  # how a kick reaches its target direction: swung towards it, or walk-turn then forward
TURN_RATE_RANGE = (0.1, 0.8)  # rad/s: the walk-turn's yaw rate (0.8: 0.67 rad per leading step at 2.4 Hz)
KICK_STEP_HZ_MIN = 0.1  # Hz: the slowest kick step, plan = "robot"'s kick_step_hz range and an explicit plan's t_k


@dataclass(frozen=True)
class KickApproach:
    name: str
    approach: str  # "max_impulse" | "waveform"
    leg: str = "right"
    # maximum impulse: plan "robot" derives omega_k, alpha_k, theta_ext and knee_gain from
    # the robot model within a kick step of kick_step_hz (core/kick_plan.py); "explicit" takes them
    plan: str = "explicit"
    kick_step_hz: float = 0.7
    omega_k: float = NO_LOAD_SPEED
    theta_ext: float = 0.15
    knee_gain: float = 0.0
    alpha_scale: float = 1.0
    # waveform
    forward: float = 0.20
    backswing: float = 0.06
    peak: float = 0.5
    width: float = 0.3
    lift: float = 0.03
    # target direction (docs/kicks.md, "Lateral and omnidirectional"): 0 = forward, 90 = sideways
    # outwards on the kicking leg's side; aim "swing" swings the kick towards it (the maximum-
    # impulse kick's foot circle, the waveform's offset, turned to it), "turn" walk-turns to
    # face it at turn_rate and kicks forward
    direction_deg: float = 0.0
    aim: str = "swing"
    turn_rate: float = 0.5
    # a swung kick's balance (docs/kicks.md, "The arms against the roll reaction"): arm_swing turns
    # the arms against the leg's roll (core.kicks.arm_swing); wait_s replaces the impact-centring
    # wait before the Prepare (kickbench.kick_trial.impact_centring_wait) with a fixed one
    arm_swing: bool = False
    wait_s: float | None = None

    @property
    def omni(self) -> bool:
        """A lateral or omnidirectional case: a target direction, or a walk-turn before the kick."""
        return self.direction_deg > 0.0 or self.aim == "turn"


@dataclass(frozen=True)
class Placements:
    """Ball placements. fixed: one; grid: the product of the value lists; random:
    `count` draws from uniform ranges. `noise` (m, standard deviation) is added per
    trial to the ball's x and y, seeded by the trial only."""

    kind: str = "fixed"
    x_b: tuple[float, ...] = (0.20,)  # ball centre ahead of the kicking foot tip, m
    lateral: tuple[float, ...] = (0.0,)  # ball centre beside the kicking foot's centre line, m (+ = left)
    angle: tuple[float, ...] = (0.0,)  # approach angle: robot heading vs the kick direction (+x), rad
    count: int = 1  # random only
    noise: float = 0.0

    @property
    def n(self) -> int:
        if self.kind == "fixed":
            return 1
        if self.kind == "grid":
            return len(self.x_b) * len(self.lateral) * len(self.angle)
        return self.count



@dataclass(frozen=True)
class KickGait:
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)  # walking velocity before/after the kick
    steps_before: int = 4  # walking steps before the kick step (the kick step's leg is the kicking leg)
    walk_after_s: float = 3.0  # walking after the kick step, s
    start_jitter_s: float = 0.0  # uniform jitter of the stand before walking (start phase), s
    timeout_s: float = 30.0  # the trial ends when the ball rests or at this time
    kick_lift: float = 0.045  # swing height of the kick step's own gait trajectory (the kick adds Eq. 9's z_o)


def _range_list(t, key, default, lo, hi, allowed):
    v = t.get(key, (float, list), default, allowed=allowed)
    vals = [v] if not isinstance(v, list) else v
    if not vals or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in vals):
        t.fail(t._key(key), v, allowed)
    for x in vals:
        if not lo <= float(x) <= hi or not math.isfinite(float(x)):
            t.fail(t._key(key), x, allowed)
    return tuple(float(x) for x in vals)


def parse_kicks(root, data, path, robot: str = "adult135", ball_radius: float = 0.11):
    kicks = []
    root.seen.add("kick")
    raw = data.get("kick", [])
    if not isinstance(raw, list):
        root.fail("kick", raw, "an array of tables [[kick]]")
    for i, k in enumerate(raw):
        t = _Table(path, f"kick[{i}]", k)
        name = t.get("name", str)
        approach = t.get("approach", str, check=lambda v: v in APPROACHES, allowed=f"one of {list(APPROACHES)}")
        leg = t.get("leg", str, "right", check=lambda v: v in ("left", "right"), allowed="'left' or 'right'")
        kw = dict(name=name, approach=approach, leg=leg)
        if approach == "max_impulse":
            kw["plan"] = t.get("plan", str, "explicit", check=lambda v: v in PLANS, allowed=f"one of {list(PLANS)}")
        if approach == "max_impulse" and kw["plan"] == "robot":
            for key in DERIVED_KEYS:
                if key in k:
                    t.fail(t._key(key), k[key], f"no {key}: plan = 'robot' derives it from the robot model "
                                                 "(use plan = 'explicit' to set it)")
            kw["kick_step_hz"] = t.get("kick_step_hz", float, 0.7, check=in_range(0.1, 2.4),
                                       allowed="a kick-step frequency from 0.1 to 2.4 Hz")
        elif approach == "max_impulse":
            kw["omega_k"] = t.get("omega_k", float, NO_LOAD_SPEED, check=lambda v: 0.0 < v <= NO_LOAD_SPEED,
                                  allowed=f"a kick speed in (0, {NO_LOAD_SPEED}] rad/s (the hip servo's no-load speed)")
            kw["theta_ext"] = t.get("theta_ext", float, 0.15, check=in_range(0.0, 0.6),
                                    allowed="an extension angle from 0 to 0.6 rad")
            kw["knee_gain"] = t.get("knee_gain", float, 0.0, check=in_range(-1.0, 1.0),
                                    allowed="a knee modifier gain from -1 to 1")
            kw["alpha_scale"] = t.get("alpha_scale", float, 1.0, check=lambda v: 0.05 <= v <= 1.0,
                                      allowed="a share of Eq. 4's acceleration from 0.05 to 1")
        else:
            kw["forward"] = t.get("forward", float, 0.20, check=in_range(0.0, 0.4), allowed="a forward swing from 0 to 0.4 m")
            kw["backswing"] = t.get("backswing", float, 0.06, check=in_range(0.0, 0.2), allowed="a backswing from 0 to 0.2 m")
            kw["peak"] = t.get("peak", float, 0.5, check=in_range(0.2, 0.9), allowed="a peak phase from 0.2 to 0.9")
            kw["width"] = t.get("width", float, 0.3, check=in_range(0.05, 0.5), allowed="a bump half-width from 0.05 to 0.5")
            kw["lift"] = t.get("lift", float, 0.03, check=in_range(0.0, 0.15), allowed="an extra lift from 0 to 0.15 m")
            if kw["peak"] - 2 * kw["width"] < -0.5:
                t.fail(f"kick[{i}].width", kw["width"], "a width with peak - 2 width >= -0.5 (the backswing must start in the step)")
        directions = _range_list(t, "direction_deg", 0.0, 0.0, 90.0,
                                 "a target direction from 0 (forward) to 90 deg (sideways outwards, on the kicking "
                                 "leg's side), or a list of them (one case per direction, named NAME@DEG)")
        if len(set(directions)) != len(directions):
            t.fail(t._key("direction_deg"), list(directions), "each direction once")
        kw["aim"] = t.get("aim", str, "swing", check=lambda v: v in AIMS,
                          allowed=f"one of {list(AIMS)} (swing the kick towards the direction, or walk-turn to face it "
                                  "and kick forward)")
        if kw["aim"] == "turn":
            kw["turn_rate"] = t.get("turn_rate", float, 0.5, check=in_range(*TURN_RATE_RANGE),
                                    allowed=f"a walk-turn yaw rate from {TURN_RATE_RANGE[0]} to {TURN_RATE_RANGE[1]} rad/s")
        elif "turn_rate" in k:
            t.fail(t._key("turn_rate"), k["turn_rate"], "no turn_rate unless aim = 'turn'")
        if (approach == "max_impulse" and kw["plan"] == "explicit" and kw["aim"] == "swing"
                and any(d > 0.0 for d in directions)):
            t.fail(t._key("direction_deg"), k["direction_deg"],
                   "direction 0 for plan = 'explicit' (its tau_h and I_l are the sagittal swing's); plan = 'robot' "
                   "derives the kick for any direction from the robot model (core.kick_plan.derive_directional), "
                   "or aim = 'turn' turns to face the target and kicks forward")
        swung = approach == "max_impulse" and kw.get("plan") == "robot" and kw["aim"] == "swing"
        # arm_swing is zero at 0 deg (its amplitude goes with |sin direction|); wait_s acts on a swung kick's setup
        for key, which, sideways in (("arm_swing", "a", max(directions) > 0.0),
                                     ("wait_s", "every", min(directions) > 0.0)):
            if key in k and not (swung and sideways):
                t.fail(t._key(key), k[key], f"no {key} unless approach = 'max_impulse', plan = 'robot', aim = 'swing' "
                                            f"and {which} direction_deg > 0 (it acts on a kick swung sideways)")
        kw["arm_swing"] = t.get("arm_swing", bool, False, allowed="true or false")
        if "wait_s" in k:
            kw["wait_s"] = t.get("wait_s", float, check=in_range(0.0, 1.0),
                                 allowed="a wait from 0 to 1 s before the Prepare (absent: the impact-centring wait)")
        t.done()
        if isinstance(k.get("direction_deg"), list):  # one case per direction
            kicks += [KickApproach(**dict(kw, name=f"{name}@{d:g}", direction_deg=d)) for d in directions]
        else:
            kicks.append(KickApproach(**kw, direction_deg=directions[0]))

    placements = None
    if "placement" in data or kicks:
        p = root.sub("placement")
        kind = p.get("kind", str, "fixed", check=lambda v: v in PLACEMENT_KINDS, allowed=f"one of {list(PLACEMENT_KINDS)}")
        x_min = round(ball_radius + X_B_GAP, 9)
        x_b = _range_list(p, "x_b", 0.20, x_min, 0.6,
                          f"ball distances x_b from {x_min:g} m (ball.radius {ball_radius:g} m + a {X_B_GAP:g} m gap: "
                          "the ball must not overlap the foot tip) to 0.6 m")
        lateral = _range_list(p, "lateral", 0.0, -0.15, 0.15, "lateral offsets from -0.15 to 0.15 m")
        angle = _range_list(p, "angle", 0.0, -0.6, 0.6, "approach angles from -0.6 to 0.6 rad")
        count = p.get("count", int, 1, check=in_range(1, 1_000_000), allowed="a placement count from 1 to 1000000")
        noise = p.get("noise", float, 0.0, check=in_range(0.0, 0.05), allowed="a placement noise SD from 0 to 0.05 m")
        p.done()
        if kind == "fixed" and (len(x_b) > 1 or len(lateral) > 1 or len(angle) > 1):
            p.fail("placement.kind", kind, "'grid' or 'random' when x_b, lateral or angle list several values")
        if kind == "random" and any(len(v) != 2 for v in (x_b, lateral, angle) if len(v) > 1):
            p.fail("placement", {"x_b": x_b, "lateral": lateral, "angle": angle},
                   "for kind = 'random', each of x_b, lateral, angle is a number or a [min, max] pair")
        if kind == "random":
            for key, v in (("x_b", x_b), ("lateral", lateral), ("angle", angle)):
                if len(v) == 2 and v[0] > v[1]:
                    p.fail(f"placement.{key}", list(v), "a [min, max] range with min <= max (kind = 'random' draws "
                                                        "uniformly from min to max)")
        placements = Placements(kind, x_b, lateral, angle, count, noise)

    g = root.sub("kick_gait")
    vel = g.vector("velocity", 3, (0.0, 0.0, 0.0), allowed="[vx m/s, vy m/s, yaw rate rad/s]")
    if abs(vel[0]) > 0.3 or vel[1] != 0.0 or vel[2] != 0.0:
        g.fail("kick_gait.velocity", list(vel), "forward walking only: [vx, 0, 0] with |vx| <= 0.3 m/s")
    kick_gait = KickGait(
        velocity=vel,
        steps_before=g.get("steps_before", int, 4, check=in_range(1, 100), allowed="1 to 100 walking steps"),
        walk_after_s=g.get("walk_after_s", float, 3.0, check=in_range(0.0, 60.0), allowed="0 to 60 s"),
        start_jitter_s=g.get("start_jitter_s", float, 0.0, check=in_range(0.0, 2.0), allowed="0 to 2 s"),
        timeout_s=g.get("timeout_s", float, 30.0, check=in_range(2.0, 300.0), allowed="2 to 300 s"),
        kick_lift=g.get("kick_lift", float, 0.045, check=in_range(0.0, 0.1), allowed="a kick-step swing height from 0 to 0.1 m"))
    g.done()
    for i, k in enumerate(kicks):
        if k.approach == "max_impulse" and k.plan == "explicit" and placements is not None:
            _check_swing_within_limits(root, i, k, placements, robot, ball_radius)
    return kicks, placements, kick_gait


def _check_swing_within_limits(root, i, k: KickApproach, placements: Placements, robot: str,
                               ball_radius: float = 0.11) -> None:
    """An explicit maximum-impulse plan, for the nearest and the farthest ball of the
    placements (with the scenario's ball radius):
    - theta_post (the swing's peak) added to the standing hip pitch must stay inside the
      hip pitch joint limit. theta_post = theta_k + theta_ext + theta_sw, where theta_sw =
      omega_k^2 / (2 alpha_k) and alpha_k = alpha_scale tau_h / I_l: a small alpha_scale
      or a large omega_k swings as far as a large theta_ext, so the message blames the key
      that makes theta_post too large (theta_ext only when theta_ext = 0 would fit) and
      names all three;
    - the kick must last at most 1 / KICK_STEP_HZ_MIN (10 s: plan = "robot"'s slowest kick
      step). The kick step is as long as the plan (t_k), and a slow omega_k stretches it
      as theta / omega_k: at omega_k = 1e-9 rad/s the foot would reach the ball after
      1e8 s and the trial time out as a miss. The slowest omega_k allowed is derived."""
    from .core.controller import Controller
    from .core.kicks import plan_max_impulse
    from .core.robot import robot_by_name
    ctrl = Controller(robot=robot_by_name(robot))
    q = ctrl.standing_pose()
    hip = q[ctrl.robot.joint_names.index(f"{k.leg[0]}_hip_pitch")]
    z_h = ctrl.config.hip_height

    def plan(x_b, omega_k=k.omega_k, theta_ext=k.theta_ext):
        return plan_max_impulse(k.leg, q, ball_radius, x_b, z_h, omega_k, theta_ext, alpha_scale=k.alpha_scale,
                                robot=ctrl.robot)

    keys = f"omega_k = {k.omega_k:g}, alpha_scale = {k.alpha_scale:g}, theta_ext = {k.theta_ext:g}"
    for x_b in (min(placements.x_b), max(placements.x_b)):
        p = plan(x_b)
        if hip - p.theta_post < HIP_PITCH_RANGE[0] or hip - p.theta_pre > HIP_PITCH_RANGE[1]:
            p0 = plan(x_b, theta_ext=0.0)
            fits_without_ext = not (hip - p0.theta_post < HIP_PITCH_RANGE[0] or hip - p0.theta_pre > HIP_PITCH_RANGE[1])
            key, value = ("theta_ext", k.theta_ext) if fits_without_ext else \
                ("alpha_scale", k.alpha_scale) if k.alpha_scale < 1.0 else ("omega_k", k.omega_k)
            root.fail(f"kick[{i}].{key}", value,
                      f"a swing that keeps the hip pitch inside {HIP_PITCH_RANGE} rad; with x_b = {x_b} m "
                      f"theta_post = {p.theta_post:.2f} rad reaches {hip - p.theta_post:.2f} rad (theta_post = "
                      f"theta_k {p.theta_k:.2f} + theta_ext {k.theta_ext:.2f} + theta_sw {p.theta_sw:.2f}, "
                      f"theta_sw = omega_k^2 / (2 alpha_k), alpha_k = alpha_scale tau_h / I_l = {p.alpha_k:.1f} "
                      f"rad/s^2; kick[{i}]: {keys})")
        t_max = 1.0 / KICK_STEP_HZ_MIN
        if p.t_k > t_max:
            lo, hi = k.omega_k, NO_LOAD_SPEED  # the slowest omega_k whose kick fits: t_k falls with omega_k here
            if plan(x_b, hi).t_k <= t_max:
                for _ in range(40):
                    mid = 0.5 * (lo + hi)
                    lo, hi = (mid, hi) if plan(x_b, mid).t_k > t_max else (lo, mid)
                hint = f"; the slowest omega_k that fits is about {math.ceil(hi * 1000) / 1000:g} rad/s"
            else:
                hint = ""
            root.fail(f"kick[{i}].omega_k", k.omega_k,
                      f"a kick speed that brings the foot to the ball and back within a kick step of at most "
                      f"{t_max:g} s (kick_step_hz >= {KICK_STEP_HZ_MIN:g}, the slowest kick step of plan = 'robot'): with x_b = {x_b} m "
                      f"the kick lasts t_k = {p.t_k:.3g} s and reaches the ball after {p.t_impact:.3g} s "
                      f"(kick[{i}]: {keys}){hint}")


def check_backend_kicks(path: str, backends, kicks) -> None:
    """Refuse a batching backend (MJX) for lateral and omnidirectional kick cases (a target
    direction or a walk-turn, KickApproach.omni): its batch setup (kickbench.batch_kicks)
    places the ball and builds the plans of the sagittal kicks only. Imports the backends'
    modules, not their engines."""
    from .backends.registry import _load, _targets
    from .toml_table import ScenarioError
    omni = [k.name for k in kicks if k.omni]
    if not omni:
        return
    targets = _targets()

    def batched(name):
        try:
            return bool(getattr(_load(targets[name][0]), "batched", False))
        except Exception:  # an unavailable plug-in: refused, with its reason, when a run needs it
            return False
    for b in backends:
        if b in targets and batched(b):
            shown = ", ".join(omni[:4]) + (f", ... ({len(omni)} cases)" if len(omni) > 4 else "")
            raise ScenarioError(
                f"{path}: key 'scenario.backends' = {b!r}: backend {b!r} batches sagittal kicks only and the scenario "
                f"has lateral / omnidirectional kick cases (direction_deg > 0 or aim = 'turn': {shown}): run those on "
                f"one of {', '.join(n for n in sorted(targets) if not batched(n))}")
