"""Issue 12: kick_scenario.py refuses what cannot be physical, blaming the right key:
x_b against the scenario's own ball radius, a random range with min > max, an omega_k
too slow for a kick step (the bound derived from the plan), and a swing beyond the hip
limit that alpha_scale (not theta_ext) makes."""
import tomllib

import pytest

from kickbench.kick_scenario import KICK_STEP_HZ_MIN
from kickbench.scenario import ScenarioError, parse

BASE = """
[scenario]
name = "checks"
[ball]
radius = {radius}
[placement]
kind = "{kind}"
x_b = {x_b}
[[kick]]
name = "k"
approach = "{approach}"
{extra}
"""


def _parse(radius=0.11, kind="fixed", x_b="0.2", approach="max_impulse", extra=""):
    return parse(tomllib.loads(BASE.format(radius=radius, kind=kind, x_b=x_b, approach=approach, extra=extra)), "s.toml")


def _refused(**kw) -> str:
    with pytest.raises(ScenarioError) as e:
        _parse(**kw)
    return str(e.value)


@pytest.mark.parametrize("approach", ["max_impulse", "waveform"])
def test_x_b_must_exceed_the_scenarios_ball_radius(approach):
    msg = _refused(radius=0.3, approach=approach)  # the 1660 m waveform kick
    assert "key 'placement.x_b' = 0.2" in msg and "from 0.31 m (ball.radius 0.3 m" in msg, msg
    assert _parse(radius=0.3, x_b="0.35", approach=approach).ball.radius == 0.3
    assert _parse(radius=0.05, x_b="0.1", approach=approach).placements.x_b == (0.1,)  # a small ball sits closer
    assert "placement.x_b" in _refused(radius=0.2, kind="random", x_b="[0.15, 0.4]", approach=approach)


def test_a_random_range_with_min_above_max():
    msg = _refused(kind="random", x_b="[0.3, 0.15]")
    assert "key 'placement.x_b' = [0.3, 0.15]" in msg and "min <= max" in msg, msg
    msg = _refused(kind="random", extra="", x_b="0.2\nlateral = [0.1, -0.1]")
    assert "key 'placement.lateral'" in msg
    assert _parse(kind="random", x_b="[0.15, 0.15]").placements.x_b == (0.15, 0.15)  # min = max is a fixed draw
    assert _parse(kind="grid", x_b="[0.3, 0.15]").placements.n == 2  # a grid lists values, in any order


def test_an_omega_k_too_slow_for_a_kick_step():
    msg = _refused(extra="omega_k = 1e-9")  # the kick that never reaches the ball
    assert "key 'kick[0].omega_k' = 1e-09" in msg and f"kick_step_hz >= {KICK_STEP_HZ_MIN:g}" in msg, msg
    assert "t_k = 6.63e+08 s" in msg and "the slowest omega_k that fits is about 0.067 rad/s" in msg, msg
    assert "omega_k" in _refused(extra="omega_k = 0.066")
    assert _parse(extra="omega_k = 0.068").kicks[0].omega_k == 0.068
    assert _parse(extra="omega_k = 0.5").kicks[0].omega_k == 0.5


def test_the_swing_limit_blames_the_key_that_makes_theta_post_too_large():
    msg = _refused(extra="alpha_scale = 0.1")  # in range, but theta_sw = omega_k^2 / (2 alpha_k) swings 3.85 rad
    assert "key 'kick[0].alpha_scale' = 0.1" in msg and "theta_ext 0.15" in msg and "theta_sw 3.85" in msg, msg
    assert "kick[0]: omega_k = 3.87, alpha_scale = 0.1, theta_ext = 0.15" in msg and "hip pitch" in msg
    msg = _refused(x_b="0.6", extra="theta_ext = 0.6")  # theta_ext = 0 would fit: theta_ext is to blame
    assert "key 'kick[0].theta_ext' = 0.6" in msg and "alpha_scale = 1" in msg, msg
    assert _parse(extra="alpha_scale = 0.35").kicks[0].alpha_scale == 0.35
