"""The study's simulation fidelity: grasps along the capsule axis, fingertips that stop above the rope."""

from __future__ import annotations

import os

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

from assistdlo.params import load_params
from assistdlo.types import Pose

pytest.importorskip("mujoco")

PARAMS = load_params(overrides={"online": {"sim_rope_segments": 36, "sim_rope_length_m": 1.2}})
DOWN = np.array([0.0, 0.0, 0.0, 1.0])


def _sim(**kw):
    from assistdlo.online.sim import MujocoSim

    return MujocoSim(PARAMS, "Green", "straight", render=False, finger_contact=True, **kw)


@pytest.mark.parametrize(("on_axis", "grasped"), [(True, True), (False, False)])
def test_closing_over_a_joint_grasps_the_rope_only_by_its_axis(on_axis, grasped):
    sim = _sim(grasp_on_axis=on_axis)
    joint = sim.rope_polyline()[18]
    # 20 mm above a joint: 20 mm from the axis, sqrt(16.7^2 + 20^2) = 26 mm from either capsule
    # centre (33.3 mm capsules), against a 25 mm grasp radius
    tcp = joint + np.array([0.0, 0.0, 0.020])
    sim.set_command("left", Pose(tcp, DOWN), False)
    sim.step_to(0.05)
    sim.set_command("left", Pose(tcp, DOWN), True)
    assert (sim.grasped_segment("left") is not None) == grasped


def test_a_too_deep_aim_stops_a_rope_diameter_above_the_table():
    sim = _sim(grasp_on_axis=True)
    table = sim.spec.table_height_m
    target = sim.rope_polyline()[10] + np.array([0.05, 0.0, 0.0])
    target[2] = table - 0.03  # 3 cm into the table
    sim.set_command("left", Pose(target, DOWN), False)
    z = sim.ee_pose("left").position[2]
    assert z == pytest.approx(table + 2.0 * sim.rope_radius_m(), abs=1e-12)
