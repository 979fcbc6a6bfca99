"""The kick trial's definition, written once for every engine: where the ball is
placed, when the robot has fallen, when the ball counts as kicked, when it rests,
and when the trial ends.

The CPU loop (kickbench.kick_trial, once per control tick, numpy) and the MJX scan
(backends/mjx_loop.py, once per tick per trial, jax) call these same functions on
the same engine-neutral quantities, so a row's columns mean the same on every
engine (tests/test_trial_definition.py replays one recorded state sequence through
both loops). The kick metrics (launch, contacts, foot speeds) are core.kick_metrics,
sampled by its own rule; divergence is core.sanity.

Every function takes the array namespace `xp` first and has no Python control flow
on values, except `placement_offset`, which runs on the host before a trial.

The trial, tick by tick (`TrialTicks`, updated by `after_tick`):
- a fall (`core.sanity.fallen`) is recorded once, with its time, and the trial goes
  on: the ball a falling robot kicked still rolls (on every engine);
- from the tick after the ball is placed, the ball has been *moved* once it is
  faster than TOUCH_SPEED at a tick's end, and its rest window (`rest_since`) runs;
- the trial ends at the first tick at or after the end of its walk (`rest_after`)
  where the ball has rested (`ball_rested`), or at its horizon;
- the row's `contact` is `kicked`: the kicking leg touched the ball (kick_metrics'
  geometric contacts) and the ball moved. Speed alone would also count a ball that
  settles where it was put; a touch alone, a graze that left it still.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .sanity import fallen
from .turf import CONTACT_SLACK

TOUCH_SPEED = 0.05  # m/s: a placed ball only moves this fast when the robot touches it
REST_SPEED = 0.02  # m/s: the ball is at rest below this ...
REST_TIME = 0.25  # s ... for this long, on the ground (rest_since, ball_rested)
# Slack of every comparison between two instants. Engines accumulate their clock step by
# step (MuJoCo's 25 ticks of 10 x 1 ms come to 0.25 s - 1.4e-13 s about half the time), the
# MJX scan counts ticks (i + 1) dt, in float32 on a GPU (ulp 1e-6 s at 10 s): without a slack
# the same rest window would take 25 ticks on one clock and 26 on the other. A tenth of a
# 1 ms physics step is far above the clocks' rounding and far below any step.
TIME_EPS = 1e-4  # s


def reached(xp, t, when):
    """Time `t` is at or past the instant `when` (to TIME_EPS)."""
    return t >= when - TIME_EPS


# --------------------------------------------------------------------------- placement
def places_now(xp, placed, t, place_time):
    """The ball is placed after this tick: not yet placed, and the tick reached its time
    (kick trials: the kick step's start)."""
    return ~placed & reached(xp, t, place_time)


def placement_offset(yaw: float, x_b: float, angle: float, lateral: float, noise) -> np.ndarray:
    """World (x, y) of the ball centre from the foot's reference point (its tip, or for a
    directional kick its strike point): x_b along the heading `yaw` turned by the approach
    `angle`, `lateral` beside that line, plus the trial's placement noise (world x, y).
    Host-side (numpy), before the trial: both loops add it to the measured point."""
    fwd = np.array([math.cos(yaw), math.sin(yaw)])
    left = np.array([-fwd[1], fwd[0]])
    return fwd * (x_b * math.cos(angle)) + left * (x_b * math.sin(angle) + lateral) + np.asarray(noise, float)


def place_ball(xp, point_xy, offset_xy, radius):
    """The placed ball's centre: `offset_xy` (placement_offset) from the measured point,
    resting on the ground."""
    xy = point_xy[:2] + offset_xy
    return xp.stack([xy[0], xy[1], xp.asarray(radius, dtype=xy.dtype)])


# --------------------------------------------------------------------------- rest
def rest_since(xp, since, t, ball_pos, ball_vel, radius):
    """The time since which the ball has been still, after the observation at time `t`
    (ball centre `ball_pos`, velocity `ball_vel`): `since` if it was still already, `t` if
    it has just become still, nan if it is moving or off the ground. `since` is nan when
    the ball was not still at the previous tick."""
    still = (xp.sqrt(ball_vel @ ball_vel) < REST_SPEED) & (ball_pos[2] <= radius + CONTACT_SLACK)
    return xp.where(still, xp.where(xp.isnan(since), t, since), np.nan)


def ball_rested(xp, since, t):
    """The ball has been still (rest_since) for REST_TIME at time `t` (False for nan)."""
    return t - since >= REST_TIME - TIME_EPS


def ball_at_rest(xp, t, walk_end, since):
    """A row's ball_at_rest: the trial ran past its walk (`walk_end`) and the ball was still
    at its last observation (`since` = rest_since then, not nan)."""
    return reached(xp, t, walk_end) & ~xp.isnan(since)


# --------------------------------------------------------------------------- the tick
class TrialTicks(NamedTuple):
    """What the trial knows after a tick (arrays, so that it is a jax scan carry)."""

    fell: object  # bool: fallen at some tick (sticky)
    fall_time: object  # the first fallen tick's time; nan if never
    moved: object  # bool: the placed ball was faster than TOUCH_SPEED at a counted tick's end
    rest_since: object  # rest_since at the last counted tick (nan: moving, or not counted yet)
    ended: object  # bool: the ball rested at a tick from rest_after on (the trial is over)


def init_ticks(xp, like) -> TrialTicks:
    """Before the first tick; dtypes follow the scalar array `like`."""
    z = xp.zeros_like(like)
    no = z > 1.0
    return TrialTicks(fell=no, fall_time=z + np.nan, moved=no, rest_since=z + np.nan, ended=no)


def after_tick(xp, s: TrialTicks, t, base_pos, base_quat, ball_pos, ball_vel, radius, rest_after,
               ball_counts) -> TrialTicks:
    """The trial after the tick that ends at time `t` with this state. `ball_counts`: the
    ball has been placed at an earlier tick (the placing tick itself and the ticks before
    it leave `moved` and the rest window alone)."""
    fall = fallen(xp, base_pos, base_quat)
    new_fall = fall & ~s.fell
    since = rest_since(xp, s.rest_since, t, ball_pos, ball_vel, radius)
    speed = xp.sqrt(ball_vel @ ball_vel)
    return TrialTicks(
        fell=s.fell | fall, fall_time=xp.where(new_fall, t, s.fall_time),
        moved=s.moved | (ball_counts & (speed > TOUCH_SPEED)),
        rest_since=xp.where(ball_counts, since, s.rest_since),
        ended=s.ended | (ball_counts & reached(xp, t, rest_after) & ball_rested(xp, since, t)))


def kicked(xp, moved, contacts):
    """The row's `contact`: the kicking leg touched the ball (kick_metrics' contacts) and
    the ball moved (TrialTicks.moved)."""
    return moved & (contacts > 0)


__all__ = ["REST_SPEED", "REST_TIME", "TIME_EPS", "TOUCH_SPEED", "TrialTicks", "after_tick", "ball_at_rest",
           "ball_rested", "fallen", "init_ticks", "kicked", "place_ball", "placement_offset", "places_now", "reached",
           "rest_since"]
