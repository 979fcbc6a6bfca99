"""Measurements of an engine's ball, turf and leg physics against the description.

Each function takes a built backend and returns numbers; the conformance suite
(tests/test_conformance.py) asserts on them and tools/physics_study.py prints
them for every engine.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .backends.base import Backend, ResetState
from .core.calibration import phase_heights
from .core.robot import JOINT_NAMES, N_JOINTS

G = 9.81
INERTIA_POSES = {  # (hip pitch, knee) of the right leg; everything else at zero
    "straight": (0.0, 0.05),  # the knee off its limit (0), which would lock it
    "wound_up": (-0.6, 1.0),  # the max-impulse kick's pre-swing
    "extended": (0.5, 0.2),  # just past the ball
}


def park_robot(ball_pos, ball_vel=None) -> ResetState:
    """Robot out of the way (it collapses there, far from the ball)."""
    return ResetState(base_pos=np.array([-5.0, 0.0, 0.8]), base_quat=np.array([1.0, 0.0, 0.0, 0.0]),
                      joint_q=np.zeros(N_JOINTS), ball_pos=np.asarray(ball_pos, float),
                      ball_vel=None if ball_vel is None else np.asarray(ball_vel, float))


def idle(b: Backend, n: int, turf: bool = True) -> list:
    """n physics steps with zero joint torque; the ball state after each."""
    zero = np.zeros(N_JOINTS)
    out = []
    for _ in range(n):
        f, m = b.turf_wrench() if turf else (np.zeros(3), np.zeros(3))
        b.step(zero, f, m)
        out.append(b.ball_state())
    return out


@dataclass(frozen=True)
class Drop:
    t_touch: float  # s, end of the first step with a contact impulse
    restitution: float  # sqrt(rebound apex / drop height), centre heights above r
    velocity_ratio: float  # -vz after / before the first contact step
    contact_time: float  # s, first contact: from the first to the last step with a contact impulse


def drop(b: Backend, height: float = 1.0, duration: float = 1.4) -> Drop:
    scene = b.scene
    dt, r = scene.timestep, scene.ball.radius
    b.reset(park_robot((0.0, 0.0, height)))
    states = idle(b, int(round(duration / dt)), turf=False)
    z = np.array([s[0][2] for s in states])
    vz = np.array([s[1][2] for s in states])
    dv = np.diff(np.concatenate([[0.0], vz]))
    pushed = dv > -0.5 * G * dt  # a step in which the floor pushed
    if not pushed.any():
        raise AssertionError(f"{b.name}: the ball never touched the floor")
    k = int(np.argmax(pushed))
    end = k + int(np.argmax(~pushed[k:]))  # first step after the contact
    return Drop(t_touch=(k + 1) * dt, restitution=math.sqrt(max(z[k:].max() - r, 0.0) / (height - r)),
                velocity_ratio=-vz[k] / vz[k - 1], contact_time=(end - k) * dt)


def drop_phases(b: Backend, height: float = 1.0, n: int = 20, duration: float = 1.4) -> list[Drop]:
    """Drops near `height` whose impacts begin at n evenly spread phases of a step."""
    return [drop(b, h, duration) for h in phase_heights(b.scene.ball.radius, height, b.scene.timestep, n)]


def sliding_friction(b: Backend, speed: float = 3.0) -> tuple[float, float]:
    """(effective mu, hop in m) of a ball launched sliding without spin: its
    deceleration over g while it slips, and its largest rise above its lowest point."""
    scene = b.scene
    dt, r = scene.timestep, scene.ball.radius
    b.reset(park_robot((0.0, 0.0, r), (speed, 0.0, 0.0)))
    idle(b, int(round(0.05 / dt)), turf=False)  # let a soft contact settle its depth
    states = idle(b, int(round(0.3 / dt)), turf=False)
    t = dt * np.arange(len(states))
    v = np.array([s[1][0] for s in states])
    slip = v - np.array([s[2][1] for s in states]) * r
    z = np.array([s[0][2] for s in states])
    sliding = slip > 0.2 * slip[0]
    if sliding.sum() < 20:
        raise AssertionError(f"{b.name}: the ball stopped slipping at once")
    mu = -np.polyfit(t[sliding], v[sliding], 1)[0] / G
    return float(mu), float(np.max(z - np.minimum.accumulate(z)))


def effective_inertia(b: Backend, joint: str, pose: tuple[float, float]) -> float:
    """Torque over the acceleration it gives from rest, robot in free fall (gravity
    acts on no joint). Two torques, so friction loss (constant while slipping) cancels."""
    q = np.zeros(N_JOINTS)
    q[JOINT_NAMES.index("r_hip_pitch")], q[JOINT_NAMES.index("r_knee_pitch")] = pose
    k = JOINT_NAMES.index(joint)
    acc = []
    for torque in (10.0, 20.0):  # well above friction loss, so other joints slip freely too
        b.reset(ResetState(base_pos=np.array([0.0, 0.0, 5.0]), base_quat=np.array([1.0, 0, 0, 0]), joint_q=q,
                           ball_pos=np.array([5.0, 5.0, 0.11])))
        tau = np.zeros(N_JOINTS)
        tau[k] = torque
        b.step(tau, np.zeros(3), np.zeros(3))
        acc.append(b.joint_state()[1][k] / b.timestep)
    return 10.0 / (acc[1] - acc[0])


def reference_inertia(scene, joint: str, pose) -> float:
    """1 / (M^-1)_jj of the description, compiled by MuJoCo (armature as link inertia)."""
    import mujoco

    from .core.mjcf import compile_scene
    m, _ = compile_scene(scene)
    d = mujoco.MjData(m)
    q0 = m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "r_hip_pitch")]
    d.qpos[q0], d.qpos[q0 + 1] = pose
    mujoco.mj_forward(m, d)
    j = m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, joint)]
    e = np.zeros((1, m.nv))
    e[0, j] = 1.0
    out = np.zeros((1, m.nv))
    mujoco.mj_solveM(m, d, out, e)
    return float(1.0 / out[0, j])
