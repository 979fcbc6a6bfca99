"""The paper's kick, planned from the robot model (docs/kicks.md, "The plan from the robot").

Eqs. 1-9 leave four choices free: omega_k, alpha_k (Eq. 4's tau_h), theta_ext and the
knee modifier. `derive_max_impulse` sets each from the robot description, the servo
model and the controller's own inverse kinematics, plus one number from the paper, the
kick step's f_g = 0.7 Hz, as the single-support time the robot may spend on one leg:

1. Kinematic ratio: Eq. 9's foot circle makes the knee flex as the leg swings forward
   (dq_knee / dtheta = kappa at theta_k, from the IK); with the knee held, the hip joint
   turns c = |dq_hip / dtheta| times as fast as the swing angle, and every actuator's
   rate along the swing is A (dq / dtheta) theta_dot.
2. Eq. 4 at the kick speed, for the hip (it carries the whole leg: the paper's
   constraint): a constant acceleration up to omega_k needs I_l c alpha_k of hip torque
   at every speed up to c omega_k; the torque-speed line leaves least at the end, so
   tau_h = hip_swing_torque(c omega_k) less the leg's gravity torque at theta_k, and
   alpha_k = tau_h / (c I_l).
3. omega_k: the faster the kick, the smaller alpha_k (the line falls to zero at no-load
   speed) and the longer t_k (Eq. 10). omega_k is the fastest swing whose t_k fits 1 / f_g.
4. Knee modifier: the knee's constraints are relaxed (it moves only the shank and foot),
   and the paper asks for peak hip and knee velocities at impact, synchronised through
   the modifier. knee_gain = -kappa - e: the knee extends at e per unit swing angle, e
   the smallest that brings an actuator moving the knee to its no-load speed when the
   swing reaches omega_k (`knee_drive`; on parallel legs the shank actuator, hip pitch +
   knee), within the knee's range over the whole swing. e = 0 would hold the knee.
5. theta_ext: the Continue phase covers the ball position's uncertainty (the paper's
   reason for it): two standard deviations of the placement noise along the lever R.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np

from .kicks import MaxImpulseKick, leg_inertia
from .robot import ANKLE_TO_SOLE, FOOT_LENGTH, FOOT_WIDTH, FOOT_X_OFFSET

G = 9.81
PAPER_KICK_STEP_HZ = 0.7  # Ficht & Behnke 2024: "slowing down f_g from 2.4 Hz to 0.7 Hz"


@dataclass(frozen=True)
class PlanDerivation:
    """Every intermediate of the derivation, for the report."""

    kappa: float  # dq_knee / dtheta at theta_k from the IK (knee flex rate per swing angle)
    knee_gain: float
    knee_extension: float  # e: the knee's extension rate per unit swing angle at impact (knee_drive)
    knee_limited: bool  # e cut by the knee's range (else an actuator moving the knee is at no-load at omega_k)
    c_hip: float  # |dq_hip / dtheta| at theta_k
    actuator_ratio: float  # largest |actuator rate| / theta_dot along the swing, knee held
    omega_ceiling: float  # swing rate at which the fastest actuator reaches its no-load speed, rad/s
    leg_inertia: float  # I_l, kg m^2
    gravity_torque: float  # the leg's weight about the hip at theta_k, N m
    tau_h: float  # hip torque left for the acceleration at omega_k, N m
    omega_k: float
    alpha_k: float
    theta_ext: float
    t_k: float
    f_g: float

    def as_dict(self) -> dict:
        return asdict(self)


def swing_pose(side: str, theta: float, z_h: float, r_b: float, foot_y: float, beta: float = 0.0,
               yaw: float = 0.0) -> np.ndarray:
    """Leg joint angles (6,) with the swing foot on Eq. 9's circle at swing angle theta,
    the foot flat, the trunk upright over the stance: the controller's own IK. `beta`
    turns the circle's plane about the vertical through the hip (rad, + = left; 0 is the
    sagittal kick): the foot moves R sin theta along (cos beta, sin beta) and rises
    R (1 - cos theta). `yaw` (rad, + = left) turns the foot about its ankle, shifted
    outwards by core.kicks.yaw_widening(yaw) as the kick does (the hip yaw joint takes it)."""
    from .kinematics import leg_ik, rot_z, standing_ankle
    from .kicks import yaw_widening
    radius = z_h - r_b
    along = radius * math.sin(theta)
    ankle = standing_ankle(side, z_h, foot_y) + np.array([along * math.cos(beta), along * math.sin(beta),
                                                           radius * (1.0 - math.cos(theta))])
    if yaw != 0.0:
        ankle = ankle + np.array([0.0, float(yaw_widening(np, yaw)), 0.0])
    q, ok = leg_ik(np, ankle, np.eye(3) if yaw == 0.0 else rot_z(np, float(yaw)))
    if not ok:
        raise ValueError(f"swing angle {theta:.3f} rad puts the foot beyond the straight leg (hip height {z_h} m)")
    return np.asarray(q, float)


def swing_rates(side: str, theta: float, z_h: float, r_b: float, foot_y: float, h: float = 1e-5,
                beta: float = 0.0, yaw: float = 0.0) -> np.ndarray:
    """dq / dtheta (6 leg joints) along Eq. 9's circle (turned by beta, the foot yawed by
    yaw), by central differences of the IK."""
    return (swing_pose(side, theta + h, z_h, r_b, foot_y, beta, yaw)
            - swing_pose(side, theta - h, z_h, r_b, foot_y, beta, yaw)) / (2 * h)


def leg_gravity_torque(robot, side: str, q_full: np.ndarray) -> float:
    """The weight of the leg below the hip pitch joint about the hip point (N m),
    positive when it resists a forward swing (centre of mass ahead of the hip)."""
    from .kinematics import hip_point, link_frames
    from .robot import JOINT_NAMES
    p = side[0]
    frames = link_frames(dict(zip(JOINT_NAMES, q_full)), robot=robot)
    moment = 0.0
    for name in (f"{p}_thigh", f"{p}_shank", f"{p}_ankle_link", f"{p}_foot"):
        link = robot.link(name)
        pos, rot = frames[name]
        moment += link.mass * G * float((pos + rot @ np.asarray(link.com))[0] - hip_point(side)[0])
    return moment


def derive_max_impulse(robot, side: str, q_pose: np.ndarray, r_b: float, x_b: float, z_h: float, foot_y: float,
                       placement_sd: float, f_g: float = PAPER_KICK_STEP_HZ,
                       lift: float = 0.0) -> tuple[MaxImpulseKick, PlanDerivation]:
    """The paper's kick for a ball x_b ahead of the foot tip, from the robot model.
    `lift`: the kick step's own swing height (kick_gait.kick_lift), for the knee drive's
    floor clearance."""
    from .robot import JOINT_NAMES, leg_joint_indices
    from .servo import hip_swing_torque, servo_params
    if x_b <= r_b:
        raise ValueError(f"x_b ({x_b} m) must exceed the ball radius ({r_b} m): the ball would overlap the foot")
    if not 0.05 <= f_g <= 2.4:
        raise ValueError(f"kick_step_hz must be in [0.05, 2.4] Hz (a kick step no faster than the gait), got {f_g}")
    radius = z_h - r_b
    theta_k = math.atan2(x_b - r_b, radius)
    rates = swing_rates(side, theta_k, z_h, r_b, foot_y)
    kappa = float(rates[3])
    rates[3] = 0.0  # the knee modifier holds the knee at impact
    c_hip = abs(float(rates[2]))

    servo = servo_params(robot)
    legs = leg_joint_indices(side)
    q_rate = np.zeros(len(JOINT_NAMES))
    q_rate[legs] = rates
    A = np.eye(len(JOINT_NAMES)) if servo.A is None else np.asarray(servo.A)
    act_rate = np.abs(A @ q_rate)
    motor = np.isfinite(np.asarray(servo.no_load)) & (act_rate > 1e-9)
    ceiling = float(np.min(np.asarray(servo.no_load)[motor] / act_rate[motor]))

    inertia = leg_inertia(side, q_pose, robot)
    q_k = np.array(q_pose, float)
    q_k[legs] = swing_pose(side, theta_k, z_h, r_b, foot_y)
    tau_g = max(leg_gravity_torque(robot, side, q_k), 0.0)
    theta_ext = 2.0 * placement_sd / radius

    def plan(omega):
        tau_h = float(hip_swing_torque(robot, c_hip * omega, side, servo)) - tau_g
        return tau_h, MaxImpulseKick(r_b=r_b, x_b=x_b, z_h=z_h, omega_k=omega, alpha_k=tau_h / (c_hip * inertia),
                                     theta_ext=theta_ext, knee_gain=-kappa)

    def fits(omega):
        tau, k = plan(omega)
        return tau > 0.0 and k.t_k <= 1.0 / f_g

    # t_k is not monotone at slow kicks (no Prepare: the leg cruises up to theta_k), so
    # scan for the fastest fitting swing, then refine it on the step above.
    grid = np.linspace(0.02, 1.0, 500) * ceiling
    ok = [w for w in grid if fits(w)]
    if not ok:
        raise ValueError(f"robot {robot.name!r}: no maximum-impulse kick fits a {f_g} Hz kick step")
    lo = float(max(ok))
    hi = min(lo + float(grid[1] - grid[0]), ceiling)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if fits(mid) else (lo, mid)
    tau_h, kick = plan(lo)
    extension, limited = knee_drive(robot, side, A, q_rate, np.asarray(servo.no_load, float), kick, kappa, foot_y,
                                    lift)
    kick = replace(kick, knee_gain=-kappa - extension)
    return kick, PlanDerivation(kappa=kappa, knee_gain=kick.knee_gain, knee_extension=extension, knee_limited=limited,
                                c_hip=c_hip, actuator_ratio=float(act_rate[motor].max()),
                                omega_ceiling=ceiling, leg_inertia=inertia, gravity_torque=tau_g, tau_h=tau_h,
                                omega_k=kick.omega_k, alpha_k=kick.alpha_k, theta_ext=theta_ext, t_k=kick.t_k,
                                f_g=1.0 / kick.t_k)


KNEE_MARGIN = 0.05  # rad the driven knee keeps from its straight stop over the swing


def knee_drive(robot, side: str, A: np.ndarray, q_rate: np.ndarray, no_load: np.ndarray, kick: MaxImpulseKick,
               kappa: float, foot_y: float, lift: float = 0.0) -> tuple[float, bool]:
    """(e, limited): the knee extension per unit swing angle at impact that brings the first
    actuator moving the knee to its no-load speed when the swing reaches kick.omega_k.

    q_rate: joint rates per unit swing rate with the knee held (the hip's share only);
    kappa: the IK's knee rate per unit swing angle at theta_k, which the modifier cancels. An
    actuator a turns at (A q_rate)_a - A[a, knee] e per unit swing rate; extension (e > 0)
    speeds up the ones whose knee share adds to their hip share (adult135_pk's shank, hip
    pitch + knee) and, on a serial leg, the knee's own servos from rest. e is the smallest
    that puts one of them at its no-load speed, cut so that the knee, IK plus modifier,
    stays KNEE_MARGIN inside its range from the kick's start to theta_post and the foot's
    sole does not dip below the floor the stance stands on (`limited`): an extending knee
    lowers the foot, and on a serial leg also pitches its toe down (adult135_pk's linkage
    keeps the foot flat), checked from the impact to theta_post with the kick step's own
    swing height `lift` (m, the gait's raised cosine over a single support of t_k)."""
    from .robot import JOINT_NAMES
    knee = JOINT_NAMES.index(f"{side[0]}_knee_pitch")
    base = A @ q_rate
    share = A[:, knee]
    candidates = []
    for a in np.flatnonzero(np.isfinite(no_load) & (np.abs(share) > 1e-9)):
        # |base_a - share_a e| omega_k = no_load_a with e >= 0 on the branch that grows |rate|
        if abs(base[a]) > 1e-12 and -share[a] * np.sign(base[a]) <= 0.0:
            continue  # extension slows this actuator down
        e = (no_load[a] / kick.omega_k - abs(base[a])) / abs(share[a])
        if e >= 0.0:
            candidates.append(e)
    e = min(candidates) if candidates else 0.0
    # the knee's range: q_knee(theta) + (knee_gain) theta over [theta_pre or 0, theta_post], knee_gain = -kappa(theta_k) - e
    joint = robot.joint(f"{side[0]}_knee_pitch")
    lo_knee, hi_knee = joint.lower, joint.upper
    ends = (kick.theta_pre, kick.theta_post) if kick.prepare else (0.0, kick.theta_post)
    limited = False
    for th in ends:
        if th == 0.0:
            continue
        q_knee = float(swing_pose(side, th, kick.z_h, kick.r_b, foot_y)[3])
        # extension lowers the knee for th > 0 (towards its straight stop) and raises it for th < 0
        room = (q_knee - kappa * th - lo_knee - KNEE_MARGIN) / th if th > 0 else \
            (hi_knee - KNEE_MARGIN - q_knee + kappa * th) / -th
        if room < e:
            e, limited = max(room, 0.0), True
    # From the impact to theta_post, where the extension is largest, the sole must clear the
    # floor: Eq. 9 and the kick step's own lift (a raised cosine over the single support,
    # which lasts t_k) carry it; before the impact the extension is small (even the held
    # knee's foot dips below the standing sole plane by a millimetre early in the swing).
    from .kicks import max_impulse_angle
    from .kinematics import standing_ankle
    p = kick.param(0.0)
    t_post = kick.t_impact + kick.t_ext + kick.omega_k / kick.alpha_k
    times = np.linspace(kick.t_impact, min(t_post, kick.t_k), 21)
    thetas = [float(max_impulse_angle(np, p, float(t))[0]) for t in times]
    carry = [lift * 0.5 * (1.0 - math.cos(2.0 * math.pi * t / kick.t_k)) for t in times]
    poses = [swing_pose(side, th, kick.z_h, kick.r_b, foot_y) for th in thetas]  # the IK once, not per bisection step
    sole = standing_ankle(side, kick.z_h, foot_y)[2] - ANKLE_TO_SOLE  # the standing sole plane, hip frame
    flat = any(a.linkage and any(j == knee for j, _ in a.row) for a in robot.actuators)

    def clears(ext):
        return min(_lowest_sole(q, (-kappa - ext) * th, flat) - sole + up
                   for q, th, up in zip(poses, thetas, carry)) >= 0.0

    if not clears(e):
        lo, hi = 0.0, e
        for _ in range(40):
            lo, hi = ((lo + hi) / 2, hi) if clears((lo + hi) / 2) else (lo, (lo + hi) / 2)
        e, limited = lo, True
    return float(e), limited


_SOLE_CORNERS = np.array([[FOOT_X_OFFSET + sx * FOOT_LENGTH / 2, sy * FOOT_WIDTH / 2, -ANKLE_TO_SOLE]
                          for sx in (-1, 1) for sy in (-1, 1)])  # the foot box's bottom corners, ankle frame


def _lowest_sole(q_leg: np.ndarray, dknee: float, flat: bool) -> float:
    """Height (m, hip frame) of the foot box's lowest bottom corner for leg joints q_leg with
    dknee added to the knee (the ankle pitch following it when a linkage keeps the foot flat)."""
    from .kinematics import leg_fk
    q = np.array(q_leg, float)
    q[3] += dknee
    if flat:
        q[4] -= dknee
    ankle, rot = leg_fk(np, q)
    return float(ankle[2] + np.min(_SOLE_CORNERS @ rot.T[:, 2]))



# --- Lateral and omnidirectional (docs/kicks.md, "Lateral and omnidirectional") -----------
FOOT_CLEARANCE = 0.02  # m: the smallest planned gap between the kicking foot and the stance foot (the Prepare overshoots its plan by about 1 cm on MuJoCo)


def outward(side: str) -> float:
    """+1 where the foot frame's left (+y) points away from the other leg (left leg), -1 (right)."""
    return 1.0 if side == "left" else -1.0


def kick_beta(side: str, direction: float) -> float:
    """The kick direction in the foot frame (rad, + = left) for a target `direction` (rad,
    0 = forward, pi/2 = sideways outwards, on the kicking foot's side)."""
    return outward(side) * float(direction)


def strike_point(side: str, direction: float) -> np.ndarray:
    """(x, y) in the foot frame, from the ankle point, of the foot's point that meets a
    ball kicked towards `direction` (rad, 0 .. pi/2 outwards), i.e. the point of the foot
    box's outline that leads in that direction: the tip's centre at 0 (the sagittal x_b's
    reference), the outer side's centre at pi/2, and the front-outer vertical edge in
    between (every box point with an outward normal between forward and outwards: the ball
    placed along the direction from that edge is struck along the direction, where a face
    would push it along its own normal)."""
    from .robot import FOOT_TIP_X, FOOT_WIDTH, FOOT_X_OFFSET
    lateral = outward(side) * FOOT_WIDTH / 2
    if direction <= 1e-9:
        return np.array([FOOT_TIP_X, 0.0])
    if direction >= math.pi / 2 - 1e-9:
        return np.array([FOOT_X_OFFSET, lateral])
    return np.array([FOOT_TIP_X, lateral])


def inward_room(foot_y: float, clearance: float = FOOT_CLEARANCE) -> float:
    """How far (m) the kicking foot may move towards the stance foot from its place beside
    it (feet at +-foot_y) and keep `clearance` between the two foot boxes. No engine here
    collides the robot with itself (MuJoCo's robot geoms share one contact type; the
    URDF engines' self-collision is off), so a swing that crossed the stance foot would
    pass through it unseen: the plan keeps out."""
    from .robot import FOOT_WIDTH
    return 2.0 * foot_y - FOOT_WIDTH - clearance


@dataclass(frozen=True)
class DirectionalDerivation(PlanDerivation):
    """PlanDerivation of a kick swung in the plane turned to `direction`. c_hip is the
    thigh's rotation rate per unit swing rate (|omega_l|), leg_inertia the leg's inertia
    about that rotation's axis (`swing_axis`), gravity_torque and tau_h the weight and the
    torque left about it for the acceleration (tau_h = alpha_k c_hip I_l, as in the
    sagittal plan, whose numbers these are at direction 0)."""

    direction: float  # target, rad: 0 forward, pi/2 outwards
    beta: float  # the same in the foot frame (+ = left)
    swing_axis: tuple  # unit axis of the thigh's rotation (trunk frame)
    hip_rates: tuple  # (hip yaw, hip roll, hip pitch) dq / dtheta at theta_k
    joint_alpha: dict  # hip joint -> the acceleration its own actuators allow at omega_k, rad/s^2 (Eq. 4 per joint)
    theta_pre_min: float  # the Prepare's deepest swing angle the stance foot's clearance allows, rad (-inf: none)
    inward_travel: float  # the planned foot's travel towards the stance foot in the Prepare, m
    joint_extremes: dict  # leg joint -> (min, max) over theta_pre .. theta_post, knee modifier included
    limited_by: str  # what stops a faster omega_k: "kick step", "clearance", "joint <name>", "torque", "ceiling"
    foot_yaw: float = 0.0  # phi: the kicking foot turned outwards about its ankle for the kick, rad (0: none)
    swing_in_foot: float = 0.0  # the swing's direction in the yawed foot's frame, direction - phi, rad (outwards)


def joint_swing_torque(robot, joint: str, omega, servo=None) -> float:
    """Torque the motors give joint `joint` turning at `omega` (rad/s, magnitude), every
    other joint held: sum over motors a of |A[a, j]| envelope_a(|A[a, j]| omega), the
    actuators' torque-speed lines mapped by A^T (core.servo.hip_swing_torque for any
    joint; a linkage does no work). Hip pitch on adult135_pk: thigh + shank (8 servos);
    hip roll: its 2 servos."""
    from .robot import JOINT_NAMES
    from .servo import servo_params
    servo = servo or servo_params(robot)
    j = JOINT_NAMES.index(joint)
    A = np.eye(len(JOINT_NAMES)) if servo.A is None else np.asarray(servo.A)
    stall, no_load = np.asarray(servo.stall, float), np.asarray(servo.no_load, float)
    c = np.abs(A[:, j])
    motor = np.isfinite(stall) & (c > 0)
    return float(np.sum(c[motor] * stall[motor] * np.clip(1.0 - c[motor] * abs(float(omega)) / no_load[motor], 0.0, 1.0)))


def _inertia_tensor(robot, names, q: dict, point) -> np.ndarray:
    """Composite inertia tensor (3, 3, trunk frame) of the links `names` about `point`,
    each with its joint's armature held as link inertia (kinematics.composite_inertia)."""
    from .kinematics import link_frames
    from .urdf import inertia_with_armature
    frames = link_frames(q, robot=robot)
    total = np.zeros((3, 3))
    for name in names:
        link = robot.link(name)
        pos, rot = frames[name]
        d = pos + rot @ np.asarray(link.com) - np.asarray(point, float)
        total += rot @ np.diag(inertia_with_armature(link)) @ rot.T + link.mass * (float(d @ d) * np.eye(3) - np.outer(d, d))
    return total


def derive_directional(robot, side: str, q_pose: np.ndarray, r_b: float, x_b: float, z_h: float, foot_y: float,
                       placement_sd: float, f_g: float = PAPER_KICK_STEP_HZ, direction: float = 0.0,
                       clearance: float = FOOT_CLEARANCE, foot_yaw: float = 0.0,
                       hold_knee: bool | None = None, lift: float = 0.0) -> tuple[MaxImpulseKick, DirectionalDerivation]:
    """The paper's kick towards `direction` (rad: 0 forward, pi/2 sideways outwards), the
    ball x_b from the foot's strike point (`strike_point`) along it, from the robot model.

    Eqs. 1-9 with one swing angle theta in the vertical plane through the hip turned to
    the direction (Eq. 9's circle laid along it, the foot flat, the controller's IK):
    - Eq. 1: theta_k = atan2(x_b - r_b, z_h - r_b), x_b measured from the strike point;
    - Eq. 4, joint by joint: the hip joints turn at v_j = dq_j / dtheta (roll and pitch,
      from the IK, the knee held by the modifier; the ankle keeping the foot flat is left
      out as in the sagittal plan), so the leg turns at omega_l = sum_j v_j a_j per unit
      swing rate. A constant swing acceleration alpha needs, about joint axis a_j,
      |a_j . I omega_l| alpha plus the leg's weight about it, where I is the leg's
      composite inertia about the hip point (the hip roll link's own for the roll and yaw
      shares); each joint's actuators give joint_swing_torque(j, |v_j| omega) there. The
      kick's alpha_k is the smallest joint's (tau_j - tau_g,j) / |a_j . I omega_l|: the
      hip pitch's on a forward kick (exactly derive_max_impulse's (tau_h - tau_g) / (c I_l)
      at direction 0), the hip roll's (2 servos against the pitch's 8) sideways.
    - omega_k: the fastest swing below the actuators' ceiling whose t_k fits 1 / f_g, whose
      Prepare keeps `clearance` to the stance foot (the foot moves R sin|theta_pre|
      sin(direction) towards it), and whose swing from theta_pre to theta_post keeps every
      leg joint (knee modifier included) inside the robot's limits, hip roll above all.
    - theta_ext as in derive_max_impulse; the knee modifier too for a forward kick
      (direction 0, the foot straight: the knee drive, `knee_drive`). A turned swing holds
      the knee at impact: the knee extends the foot in the leg's own sagittal plane, off a
      turned target (not measured there).
    `foot_yaw` (phi, rad, outwards, 0 .. direction) turns the kicking foot about its ankle
    for the kick (the hip yaw, the leg chain's first joint, takes it; the foot shifted out by
    core.kicks.yaw_widening so its inner edge stays where the straight foot's was): the
    derivation then runs in the yawed leg, the swing still along the target, i.e. at
    direction - phi in the foot's own frame, and hip pitch turns the foot along phi."""
    from .kinematics import hip_point, link_frames
    from .robot import JOINT_NAMES, LEG_JOINTS, leg_joint_indices
    from .servo import servo_params
    if x_b <= r_b:
        raise ValueError(f"x_b ({x_b} m) must exceed the ball radius ({r_b} m): the ball would overlap the foot")
    if not 0.05 <= f_g <= 2.4:
        raise ValueError(f"kick_step_hz must be in [0.05, 2.4] Hz (a kick step no faster than the gait), got {f_g}")
    if not -1e-12 <= direction <= math.pi / 2 + 1e-12:
        raise ValueError(f"direction must be in [0, pi/2] rad (forward to sideways outwards), got {direction}")
    if not -1e-12 <= foot_yaw <= direction + 1e-12:
        raise ValueError(f"foot_yaw must be in [0, direction] rad, got {foot_yaw}")
    beta = kick_beta(side, direction)
    yaw = outward(side) * float(foot_yaw)  # signed, foot frame (+ = left)
    radius = z_h - r_b
    theta_k = math.atan2(x_b - r_b, radius)
    rates = swing_rates(side, theta_k, z_h, r_b, foot_y, beta=beta, yaw=yaw)
    kappa = float(rates[3])
    # The knee modifier holds the knee at impact (the leg rigid). Its path stays Eq. 9's only in
    # the leg's sagittal plane: in a yawed leg swung partly sideways (direction > phi) the rigid
    # leg's path turns off the target (11 deg and 0.81 of the speed at 90 deg with phi = 0.8 rad,
    # docs/kicks.md), so there the knee follows the IK (knee_gain 0, its rate counted).
    if hold_knee is None:  # `hold_knee` given: a diagnostic (tools/omni_decompose.py --diagnostic held-knee)
        hold_knee = yaw == 0.0 or direction - foot_yaw <= 1e-9
    if hold_knee:
        rates[3] = 0.0

    servo = servo_params(robot)
    legs = leg_joint_indices(side)
    A = np.eye(len(JOINT_NAMES)) if servo.A is None else np.asarray(servo.A)
    no_load = np.asarray(servo.no_load, float)
    q_rate = np.zeros(len(JOINT_NAMES))
    q_rate[legs] = rates
    act_rate = np.abs(A @ q_rate)
    motor = np.isfinite(no_load) & (act_rate > 1e-9)
    ceiling = float(np.min(no_load[motor] / act_rate[motor]))

    p = side[0]
    if yaw != 0.0:  # the pose the swing starts from: the kicking foot yawed (and shifted) beside the stance
        q_pose = np.array(q_pose, float)
        q_pose[legs] = swing_pose(side, 0.0, z_h, r_b, foot_y, 0.0, yaw)
    q = dict(zip(JOINT_NAMES, q_pose))
    frames = link_frames(q, robot=robot)
    axes = [frames["trunk"][1] @ np.array([0.0, 0.0, 1.0]),  # hip yaw, roll, pitch axes in the pose
            frames[f"{p}_hip_yaw_link"][1] @ np.array([1.0, 0.0, 0.0]),
            frames[f"{p}_hip_roll_link"][1] @ np.array([0.0, 1.0, 0.0])]
    hip = hip_point(side)
    below = [f"{p}_thigh", f"{p}_shank", f"{p}_ankle_link", f"{p}_foot"]
    w_leg = sum(rates[j] * axes[j] for j in range(3))  # the thigh's rotation per unit swing rate
    w_roll_link = rates[0] * axes[0] + rates[1] * axes[1]
    momentum = _inertia_tensor(robot, below, q, hip) @ w_leg  # angular momentum about the hip per unit swing rate
    momentum_roll = momentum + _inertia_tensor(robot, [f"{p}_hip_roll_link"], q, hip) @ w_roll_link
    momentum_yaw = momentum_roll + _inertia_tensor(robot, [f"{p}_hip_yaw_link"], q, hip) @ (rates[0] * axes[0])
    lever = [float(axes[0] @ momentum_yaw), float(axes[1] @ momentum_roll), float(axes[2] @ momentum)]
    c_swing = float(np.linalg.norm(w_leg))
    inertia_path = float(w_leg @ momentum)  # omega_l^T I omega_l, the swing's own inertia (for the report)
    q_k = np.array(q_pose, float)
    q_k[legs] = swing_pose(side, theta_k, z_h, r_b, foot_y, beta, yaw)
    frames_k = link_frames(dict(zip(JOINT_NAMES, q_k)), robot=robot)
    hold = np.zeros(3)  # torque about the hip holding the leg's weight at theta_k (sum m g (r x z))
    for name in below:
        link = robot.link(name)
        pos, rot = frames_k[name]
        hold += link.mass * G * np.cross(pos + rot @ np.asarray(link.com) - hip, np.array([0.0, 0.0, 1.0]))
    names = [f"{p}_hip_yaw", f"{p}_hip_roll", f"{p}_hip_pitch"]
    # the weight each moving joint's actuators must hold along its motion (>= 0, as derive_max_impulse)
    weight = [max(float(np.sign(rates[j]) * (axes[j] @ hold)), 0.0) for j in range(3)]
    driven = [j for j in range(3) if abs(lever[j]) > 1e-9 and abs(rates[j]) > 1e-6]
    theta_ext = 2.0 * placement_sd / radius
    room = inward_room(foot_y, clearance)
    towards = math.sin(direction)  # share of the swing line pointing at the stance foot (Prepare: backwards)
    theta_pre_min = -math.asin(room / (radius * towards)) if towards > 1e-9 and room < radius * towards else -math.inf
    limits = {j: (robot.joint(f"{p}_{j}").lower, robot.joint(f"{p}_{j}").upper) for j in LEG_JOINTS}

    def joint_alpha(omega):
        return {names[j]: (joint_swing_torque(robot, names[j], abs(rates[j]) * omega, servo) - weight[j]) / abs(lever[j])
                for j in driven}

    def plan(omega):
        alpha = min(joint_alpha(omega).values())
        return alpha, MaxImpulseKick(r_b=r_b, x_b=x_b, z_h=z_h, omega_k=omega, alpha_k=alpha, theta_ext=theta_ext,
                                     knee_gain=-kappa if hold_knee else 0.0, direction=beta)

    def extremes(k):
        out = {}
        for th in ((k.theta_pre, k.theta_post) if k.prepare else (0.0, k.theta_post)):
            ql = swing_pose(side, th, z_h, r_b, foot_y, beta, yaw)
            ql[3] += k.knee_gain * th
            for j, v in zip(LEG_JOINTS, ql):
                lo, hi = out.get(j, (math.inf, -math.inf))
                out[j] = (min(lo, float(v)), max(hi, float(v)))
        return out

    def failure(omega):  # what keeps omega from being the kick's speed ("" when it fits)
        if omega > ceiling * (1.0 + 1e-12):
            return "ceiling"
        alpha, k = plan(omega)
        if alpha <= 0.0:
            return "torque"
        if k.t_k > 1.0 / f_g:
            return "kick step"
        if k.prepare and k.theta_pre < theta_pre_min:
            return "clearance"
        try:
            ext = extremes(k)
        except ValueError:
            return "joint reach"
        for j, (lo, hi) in ext.items():
            if lo < limits[j][0] or hi > limits[j][1]:
                return f"joint {p}_{j}"
        return ""

    grid = np.linspace(0.02, 1.0, 500) * ceiling
    ok = next((w for w in grid[::-1] if not failure(w)), None)  # the fastest fitting swing on the grid
    if ok is None:
        raise ValueError(f"robot {robot.name!r}: no maximum-impulse kick towards {math.degrees(direction):.1f} deg "
                         f"fits a {f_g} Hz kick step ({failure(grid[0])} at the slowest swing)")
    lo = float(ok)
    hi = min(lo + float(grid[1] - grid[0]), ceiling)
    limited = failure(hi) or "ceiling"
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if not failure(mid) else (lo, mid)
    alpha, kick = plan(lo)
    extension, knee_limited = 0.0, False
    if hold_knee and beta == 0.0 and yaw == 0.0:  # forward: the sagittal plan's knee drive
        extension, knee_limited = knee_drive(robot, side, A, q_rate, no_load, kick, kappa, foot_y, lift)
        kick = replace(kick, knee_gain=-kappa - extension)
    i_l = inertia_path / (c_swing * c_swing)
    return kick, DirectionalDerivation(
        kappa=kappa, knee_gain=kick.knee_gain, knee_extension=extension, knee_limited=knee_limited, c_hip=c_swing, actuator_ratio=float(act_rate[motor].max()),
        omega_ceiling=ceiling, leg_inertia=i_l, gravity_torque=float(sum(weight[j] * abs(rates[j]) for j in range(3))) / c_swing,
        tau_h=alpha * c_swing * i_l, omega_k=kick.omega_k, alpha_k=kick.alpha_k, theta_ext=theta_ext, t_k=kick.t_k,
        f_g=1.0 / kick.t_k, direction=float(direction), beta=beta, swing_axis=tuple(float(v) for v in w_leg / c_swing),
        hip_rates=tuple(float(v) for v in rates[:3]), joint_alpha=joint_alpha(kick.omega_k), theta_pre_min=theta_pre_min,
        inward_travel=radius * math.sin(-kick.theta_pre) * towards if kick.prepare else 0.0,
        joint_extremes=extremes(kick), limited_by=limited, foot_yaw=float(foot_yaw),
        swing_in_foot=float(direction - foot_yaw))


def foot_yaw_range(robot, side: str) -> float:
    """How far (rad) the kicking foot may turn outwards: the hip yaw's limit on the outward
    side (the leg chain's first joint turns the whole leg; a flat foot's yaw is the hip
    yaw's angle), less 1e-6 rad so the planned pose's IK stays inside it."""
    j = robot.joint(f"{side[0]}_hip_yaw")
    return (j.upper if side == "left" else -j.lower) - 1e-6


def foot_yaw_for(robot, side: str, direction: float) -> float:
    """phi = min(direction, foot_yaw_range): the yaw that puts the hip pitch's swing plane
    on the target (docs/kicks.md, "The kicking foot yawed")."""
    return min(float(direction), foot_yaw_range(robot, side))


def foot_yaw_turn_time(robot, side: str, q_pose: np.ndarray, phi: float, z_h: float, r_b: float,
                       foot_y: float) -> float:
    """Time (s) the hip yaw takes to turn the lifted leg by phi (rad, magnitude), planned as
    the Prepare is: two halves of constant +-acceleration alpha (t = 2 sqrt(phi / alpha),
    peak rate sqrt(phi alpha)), alpha the hip yaw actuators' torque left at the peak rate
    (joint_swing_torque) over the leg's inertia about the hip yaw axis (the links below
    the hip yaw joint, armature included, about the hip point), i.e. Eq. 4 for the yaw:
    the largest alpha with alpha I = tau_yaw(sqrt(phi alpha)) (bisection; the torque falls
    as the peak rate rises, so that equation has one root below the no-load speed)."""
    from .kinematics import hip_point
    from .robot import JOINT_NAMES, leg_joint_indices
    from .servo import servo_params
    if phi <= 0.0:
        return 0.0
    p = side[0]
    q = np.array(q_pose, float)
    q[leg_joint_indices(side)] = swing_pose(side, 0.0, z_h, r_b, foot_y, 0.0, outward(side) * phi / 2)
    names = [f"{p}_hip_yaw_link", f"{p}_hip_roll_link", f"{p}_thigh", f"{p}_shank", f"{p}_ankle_link", f"{p}_foot"]
    inertia = float(_inertia_tensor(robot, names, dict(zip(JOINT_NAMES, q)), hip_point(side))[2, 2])
    servo = servo_params(robot)

    def excess(alpha):  # torque left at the peak rate less what the acceleration needs
        return joint_swing_torque(robot, f"{p}_hip_yaw", math.sqrt(phi * alpha), servo) - alpha * inertia
    lo, hi = 0.0, 1.0
    while excess(hi) > 0.0:
        hi *= 2.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if excess(mid) > 0.0 else (lo, mid)
    return 2.0 * math.sqrt(phi / lo)
