"""ZMP plan and preview control, on the plan (no physics)."""
import numpy as np
import pytest

from kickbench.core.controller import Controller
from kickbench.core.gait import LEFT, NO_SWING, RIGHT, GaitConfig, foot_poses, plan_steps, zmp_reference
from kickbench.core.robot import FOOT_LENGTH, FOOT_WIDTH


def _foot_corners(x, y, yaw):
    c, s = np.cos(yaw), np.sin(yaw)
    hx, hy = FOOT_LENGTH / 2, FOOT_WIDTH / 2
    pts = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    return pts @ np.array([[c, s], [-s, c]]) + [x, y]


def _hull(points):
    pts = sorted(map(tuple, points))
    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    lower, upper = [], []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def _margin_inside(poly, p):
    """Signed distance of p inside a counter-clockwise convex polygon (>0 inside)."""
    d = np.inf
    for a, b in zip(poly, np.roll(poly, -1, axis=0)):
        e = b - a
        n = np.array([-e[1], e[0]]) / np.linalg.norm(e)
        d = min(d, float((p - a) @ n))
    return d


@pytest.mark.parametrize("velocity", [(0.0, 0.0, 0.0), (0.2, 0.0, 0.0), (0.0, 0.06, 0.0), (0.1, 0.0, 0.4),
                                      (-0.1, 0.0, 0.0)])
def test_zmp_stays_inside_support_polygon(velocity):
    plan = plan_steps(12, velocity, durations={5: 1.2})
    ts = np.arange(0.0, float(plan.t0[-1] + 1.0), 0.005)
    zmp = zmp_reference(np, plan, ts)
    worst = np.inf
    for t, z in zip(ts, zmp):
        k = int(np.clip(np.sum(plan.t0 <= t) - 1, 0, len(plan.t0) - 1))
        feet = foot_poses(np, plan, t)
        in_ds = t - plan.t0[k] < plan.ds[k] or plan.swing[k] == NO_SWING
        on_ground = [0, 1] if in_ds else [1 - int(plan.swing[k])]
        corners = np.vstack([_foot_corners(feet[i, 0], feet[i, 1], feet[i, 3]) for i in on_ground])
        worst = min(worst, _margin_inside(_hull(corners), z))
    assert worst >= 0.02 - 1e-9  # at least the 2 cm ZMP margin from the sole edge


def test_preview_control_tracks_the_plan_within_1cm():
    ctrl = Controller()
    plan = plan_steps(20, (0.15, 0.0, 0.0), durations={8: 1.4})
    state = ctrl.init_state(np, plan)
    from kickbench.core.controller import Obs
    obs = Obs(np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3))
    errs = []
    for _ in range(int(plan.t0[-1] / ctrl.config.dt)):
        state, _, info = ctrl.step(np, plan, state, obs)
        errs.append(np.linalg.norm(info["zmp_model"] - info["zmp_ref"]))
    assert max(errs) < 0.01


def test_plan_alternates_and_honours_step_durations():
    cfg = GaitConfig()
    plan = plan_steps(6, (0.1, 0.0, 0.0), cfg, first_swing=RIGHT, durations={3: 1.43})
    assert plan.swing[0] == NO_SWING
    assert list(plan.swing[1:7]) == [RIGHT, LEFT, RIGHT, LEFT, RIGHT, LEFT]
    assert plan.dur[3] == pytest.approx(1.43)
    assert plan.dur[1] == pytest.approx(1 / 2.4)
    assert np.all(np.diff(plan.t0) > 0)
    # Forward walking advances both feet by about vx per step time.
    assert plan.foot_to[-1, :, 0].mean() == pytest.approx(6 * 0.1 / 2.4, abs=1e-9)


def test_padding_and_bad_durations():
    plan = plan_steps(4, pad_to=20)
    assert plan.t0.shape == (20,)
    with pytest.raises(ValueError, match="duration"):
        plan_steps(4, durations={2: 0.01})
    with pytest.raises(ValueError, match="pad_to"):
        plan_steps(30, pad_to=10)
