"""PyBullet and DART backends: the same description, ball/turf physics and controller as MuJoCo.

Every test runs on each engine that imports; a missing engine is skipped with
the extra that installs it. The backend checks live in kickbench.testing (the
conformance suite any plug-in runs by name, `conformance_tests`); this module runs
them on the built-in CPU engines through its `backend` and `name` fixtures.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from kickbench.backends.base import Backend
from kickbench.core.robot import ADULT135, JOINT_NAMES
from kickbench.core.urdf import geom_frame, robot_urdf
from kickbench.testing import built_backend as _backend
from kickbench.testing import (test_backend_class, test_ball_touches_only_feet_and_shanks,  # noqa: F401  (collected here)
                               test_drop_first_touch, test_drop_restitution, test_drop_restitution_other_heights,
                               test_effective_joint_inertia, test_free_flight_matches_mujoco,
                               test_knee_step_response_in_free_fall, test_reset_pose_contacts, test_reset_round_trip,
                               test_rolling_deceleration, test_same_seed_same_trajectory, test_sliding_friction,
                               test_stand_still, test_total_mass, test_walk_in_place)

ENGINES = ("mujoco", "pybullet", "dart")


@pytest.fixture(params=[pytest.param(n, marks=pytest.mark.engine(n)) for n in ENGINES])
def backend(request) -> Backend:
    return _backend(request.param)


@pytest.fixture(params=[pytest.param(n, marks=pytest.mark.engine(n)) for n in ENGINES])
def name(request) -> str:
    return request.param


# -- description ------------------------------------------------------------------
def test_urdf_from_description():
    import xml.etree.ElementTree as ET
    root = ET.fromstring(robot_urdf(ADULT135))
    links = root.findall("link")
    joints = root.findall("joint")
    assert [l.get("name") for l in links] == [l.name for l in ADULT135.links]
    assert tuple(j.get("name") for j in joints) == JOINT_NAMES
    assert all(j.get("type") == "revolute" for j in joints)
    assert math.isclose(sum(float(l.find("inertial/mass").get("value")) for l in links), ADULT135.total_mass)
    n_collision = sum(len(l.findall("collision")) for l in links)
    assert n_collision == sum(g.contact for l in ADULT135.links for g in l.geoms) == 5
    # A capsule's cylinder spans its fromto.
    g = ADULT135.link("l_shank").geoms[0]
    gf = geom_frame(g)
    a, bpt = np.asarray(g.fromto[:3]), np.asarray(g.fromto[3:])
    ends = [gf.pos + gf.rot @ np.array([0, 0, s * gf.dims[1] / 2]) for s in (-1, 1)]
    assert min(np.linalg.norm(ends[0] - a) + np.linalg.norm(ends[1] - bpt),
               np.linalg.norm(ends[0] - bpt) + np.linalg.norm(ends[1] - a)) < 1e-12

