"""The paper's kick, planned from the robot model (docs/kicks.md, "The plan from the robot").

Eqs. 1-9 leave four choices free: omega_k, alpha_k (Eq. 4's tau_h), theta_ext and the
knee modifier. `derive_max_impulse` sets each from the robot description, the servo
model and the controller's own inverse kinematics, plus one number from the paper, the
kick step's f_g = 0.7 Hz, as the single-support time the robot may spend on one leg:

1. Knee modifier: Eq. 9's foot circle makes the knee flex as the leg swings forward
   (dq_knee / dtheta = kappa at theta_k, from the IK). knee_gain = -kappa holds the knee
   still at impact: the leg meets the ball rigid, and on parallel legs the thigh and shank
   actuators then turn at the same rate, so neither reaches its no-load speed first.
2. Kinematic ratio: the hip joint turns c = |dq_hip / dtheta| times as fast as Eq. 9's
   swing angle; every actuator's rate along the swing is A (dq / dtheta) theta_dot.
3. Eq. 4 at the kick speed: a constant acceleration up to omega_k needs I_l c alpha_k of
   hip torque at every speed up to c omega_k; the torque-speed line leaves least at the
   end, so tau_h = hip_swing_torque(c omega_k) less the leg's gravity torque at theta_k,
   and alpha_k = tau_h / (c I_l).
4. omega_k: the faster the kick, the smaller alpha_k (the line falls to zero at no-load
   speed) and the longer t_k (Eq. 10). omega_k is the fastest swing whose t_k fits 1 / f_g.
5. theta_ext: the Continue phase covers the ball position's uncertainty (the paper's
   reason for it): two standard deviations of the placement noise along the lever R.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from .kicks import MaxImpulseKick, leg_inertia

G = 9.81
PAPER_KICK_STEP_HZ = 0.7  # Ficht & Behnke 2024: "slowing down f_g from 2.4 Hz to 0.7 Hz"


@dataclass(frozen=True)
class PlanDerivation:
    """Every intermediate of the derivation, for the report."""

    kappa: float  # dq_knee / dtheta at theta_k from the IK (knee flex rate per swing angle)
    knee_gain: float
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


def swing_pose(side: str, theta: float, z_h: float, r_b: float, foot_y: float) -> np.ndarray:
    """Leg joint angles (6,) with the swing foot on Eq. 9's circle at swing angle theta,
    the foot flat, the trunk upright over the stance: the controller's own IK."""
    from .kinematics import leg_ik, standing_ankle
    radius = z_h - r_b
    ankle = standing_ankle(side, z_h, foot_y) + np.array([radius * math.sin(theta), 0.0, radius * (1.0 - math.cos(theta))])
    q, ok = leg_ik(np, ankle, np.eye(3))
    if not ok:
        raise ValueError(f"swing angle {theta:.3f} rad puts the foot beyond the straight leg (hip height {z_h} m)")
    return np.asarray(q, float)


def swing_rates(side: str, theta: float, z_h: float, r_b: float, foot_y: float, h: float = 1e-5) -> np.ndarray:
    """dq / dtheta (6 leg joints) along Eq. 9's circle, by central differences of the IK."""
    return (swing_pose(side, theta + h, z_h, r_b, foot_y) - swing_pose(side, theta - h, z_h, r_b, foot_y)) / (2 * h)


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
                       placement_sd: float, f_g: float = PAPER_KICK_STEP_HZ) -> tuple[MaxImpulseKick, PlanDerivation]:
    """The paper's kick for a ball x_b ahead of the foot tip, from the robot model."""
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
    return kick, PlanDerivation(kappa=kappa, knee_gain=-kappa, c_hip=c_hip, actuator_ratio=float(act_rate[motor].max()),
                                omega_ceiling=ceiling, leg_inertia=inertia, gravity_torque=tau_g, tau_h=tau_h,
                                omega_k=kick.omega_k, alpha_k=kick.alpha_k, theta_ext=theta_ext, t_k=kick.t_k,
                                f_g=1.0 / kick.t_k)
