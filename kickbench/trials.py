"""One trial = one row: build the scene and controller from a scenario, run, measure."""
from __future__ import annotations

import math

import numpy as np

from .core.controller import Controller, ControllerConfig
from .core.gait import GaitConfig, plan_steps
from .core.robot import Ball, Scene, Turf
from .results import NAN, TrialRow
from .scenario import Scenario, Walk
from .sim import simulate


def scene_for(sc: Scenario) -> Scene:
    return Scene(ball=Ball(radius=sc.ball.radius, mass=sc.ball.mass, restitution=sc.ball.restitution,
                           pressure=sc.ball.pressure),
                 turf=Turf(rolling_deceleration=sc.turf.rolling_deceleration, friction=sc.turf.friction),
                 timestep=sc.timestep)


def gait_for(sc: Scenario) -> GaitConfig:
    g = sc.gait
    return GaitConfig(step_hz=g.step_hz, double_support=g.double_support, lift=g.lift, foot_y=g.foot_y)


def controller_for(sc: Scenario) -> Controller:
    return Controller(ControllerConfig(gait=gait_for(sc)))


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
    start = res.start.base_pos if res.start is not None else np.zeros(3)
    end = res.final.base_pos if res.final is not None else start
    walked = res.fall_time if res.fell else res.sim_time
    return TrialRow(
        scenario=sc.name, backend=backend.name, case=walk.name, approach="walk", placement=0, trial=trial,
        seed=seed, ok=res.error is None, error=res.error or "", fell=res.fell,
        fall_time_s=res.fall_time if res.fell else NAN, sim_time_s=res.sim_time, wall_time_s=res.wall_time,
        real_time_factor=res.real_time_factor, walked_s=float(walked),
        distance_travelled_m=float(np.hypot(*(end[:2] - start[:2]))))
