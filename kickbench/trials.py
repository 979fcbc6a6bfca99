"""One trial = one row: build the scene and controller from a scenario, run, measure."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from .core.controller import Controller, ControllerConfig, Feedback
from .core.gait import GaitConfig, plan_steps
from .core.robot import ADULT135, JOINT_NAMES, Ball, Robot, Scene, Turf, robot_by_name
from .core.servo import servo_params
from .results import TrialRow
from .scenario import Scenario, Walk
from .sim import simulate
from .trial_rows import walk_row


def scene_for(sc: Scenario) -> Scene:
    return Scene(robot=robot_by_name(sc.robot),
                 ball=Ball(radius=sc.ball.radius, mass=sc.ball.mass, restitution=sc.ball.restitution,
                           pressure=sc.ball.pressure),
                 turf=Turf(rolling_deceleration=sc.turf.rolling_deceleration, friction=sc.turf.friction),
                 timestep=sc.timestep)


def gait_for(sc: Scenario) -> GaitConfig:
    g = sc.gait
    return GaitConfig(step_hz=g.step_hz, double_support=g.double_support, lift=g.lift, foot_y=g.foot_y)


_FEEDBACK_JOINTS = {"hip_pitch": ("hip_pitch", "hip_pitch_rate"), "ankle_pitch": ("ankle_pitch", "ankle_pitch_rate"),
                    "hip_roll": ("hip_roll", "hip_roll_rate"), "ankle_roll": ("ankle_roll", "ankle_roll_rate")}


def reference_stiffness(robot: Robot, joint: str) -> float:
    """Joint torque per rad of that joint's reference, the other references held
    (N m/rad): sum over actuators a of A[a, j] kp_a ref_map[a, j]; kp of the joint for
    a serial robot."""
    sp = servo_params(robot)
    j = JOINT_NAMES.index(joint)
    if sp.A is None:
        return float(sp.kp[j])
    return float(np.sum(sp.A[:, j] * sp.kp * sp.ref_map[:, j]))


def feedback_for(robot: Robot, feedback: Feedback = Feedback()) -> Feedback:
    """The balance feedback (tuned on the serial adult135, docs/gait.md) with the same
    feedback torque per rad and per rad/s of trunk error on `robot`: each stance gain is
    scaled by adult135's reference stiffness of its joint over `robot`'s
    (`reference_stiffness`). adult135_pk: hip pitch x 1/4 (thigh + shank, 8 servos,
    against 2), ankle roll x 1/2; ankle pitch unscaled (the parallelogram holds the foot,
    the feedback there has no effect). Unscaled, the pitch-rate term shakes adult135_pk
    at 1.6 rad/s rms standing (the stiff legs carry it straight into the trunk).
    The serial robot gets `feedback` itself."""
    if not robot.actuators:
        return feedback
    changes = {}
    for joint, fields in _FEEDBACK_JOINTS.items():
        k_robot = reference_stiffness(robot, f"l_{joint}")
        if k_robot <= 0.0:
            continue
        ratio = reference_stiffness(ADULT135, f"l_{joint}") / k_robot
        changes.update({f: getattr(feedback, f) * ratio for f in fields})
    return replace(feedback, **changes)


def controller_for(sc: Scenario) -> Controller:
    # The controller's robot sets the servo model (kickbench.sim: servo_params(controller.robot)).
    robot = robot_by_name(sc.robot)
    return Controller(ControllerConfig(gait=gait_for(sc), feedback=feedback_for(robot)), robot=robot)


def walk_steps(walk: Walk, gait: GaitConfig) -> int:
    if walk.steps is not None:
        return walk.steps
    return max(1, int(math.ceil((walk.duration_s - gait.stand_time) * gait.step_hz)))


def run_walk(backend, sc: Scenario, walk: Walk, trial: int, seed: int, controller: Controller | None = None) -> TrialRow:
    controller = controller or controller_for(sc)
    gait = controller.config.gait
    plan = plan_steps(walk_steps(walk, gait), walk.velocity, gait)
    duration = walk.duration_s if walk.duration_s is not None else float(plan.t0[-1] + 0.5)
    # The ball is parked far away: walking trials do not touch it.
    res = simulate(backend, controller, plan, duration, ball_pos=(20.0, 20.0, sc.ball.radius))
    return walk_row(sc, backend.name, walk.name, trial, seed, res)
