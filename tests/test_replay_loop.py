"""AssistLoop: the deterministic core replay and the online runner drive."""

from __future__ import annotations

import numpy as np
import pytest

from assistdlo.loop import AssistLoop
from assistdlo.params import load_params
from assistdlo.perception.segment import ColourModelSegmenter
from assistdlo.sim.cameras import default_ee_poses, intrinsics, wrist_camera_pose
from assistdlo.sim.scene import make_scene, render
from assistdlo.types import ArmInput, Pose

W, H = 320, 180


@pytest.fixture(scope="module")
def world():
    params = load_params()
    scene = make_scene("Blue", "s_curve", seed=0)
    ee = default_ee_poses(scene)
    K = intrinsics(W, H)
    views = {a: render(scene, wrist_camera_pose(ee[a]), K, width=W, height=H, stamp=10.0, camera=a)
             for a in ("left", "right")}
    return params, scene, ee, views


def _loop(world, mode="sa-cbf"):
    params, _, _, views = world
    segs = {}
    for a, v in views.items():
        px = v.centreline_px[v.centreline_visible]
        px = px[(px[:, 0] >= 0) & (px[:, 0] <= W - 1) & (px[:, 1] >= 0) & (px[:, 1] <= H - 1)][::5]
        segs[a] = ColourModelSegmenter.from_rgb(v.frame.rgb, px, params=params.perception)
    return AssistLoop(params, mode, segmenters=segs)


def test_perceive_then_observe_equals_on_camera_frame(world):
    _, scene, _, views = world
    a, b = _loop(world), _loop(world)
    for cam in ("left", "right"):
        a.on_camera_frame(views[cam].frame)
        obs = b.perceive(views[cam].frame)
        assert b.rope_state(10.0).sources.get(cam) is None  # not fused until delivered
        b.on_observation(obs)
    sa, sb = a.rope_state(10.0), b.rope_state(10.0)
    np.testing.assert_array_equal(sa.coarse, sb.coarse)
    assert sa.sources == {"left": 10.0, "right": 10.0}
    # the fused rope lies on the true centreline (within a rope radius + voxel)
    from scipy.spatial import cKDTree

    d, _ = cKDTree(scene.centreline).query(sa.coarse)
    assert len(sa.coarse) > 20 and np.median(d) < scene.radius_m + load_params().perception.voxel_coarse_m


def test_modes_and_determinism(world):
    _, scene, ee, views = world
    target = scene.centreline[len(scene.centreline) // 3]
    human = Pose(target + np.array([0.0, 0.0, 0.05]), ee["left"].quaternion)
    robot = Pose(target + np.array([0.02, 0.0, 0.06]), ee["left"].quaternion)

    def run(mode):
        loop = _loop(world, mode)
        for cam in ("left", "right"):
            loop.on_camera_frame(views[cam].frame)
        return [loop.on_arm_input(ArmInput(10.0 + k / 90, "left", human, robot)) for k in range(20)]

    pt = run("pt")
    assert all(np.array_equal(c.pose.position, human.position) and not c.engaged for c in pt)
    cbf1, cbf2 = run("sa-cbf"), run("sa-cbf")
    assert any(c.engaged for c in cbf1)
    assert [c.pose.position.tolist() for c in cbf1] == [c.pose.position.tolist() for c in cbf2]
    assert all("h" in c.diagnostics for c in cbf1 if c.engaged)


def test_stale_rope_falls_back_to_the_human(world):
    params, scene, _ee, views = world
    loop = _loop(world, "sa-cbf")
    loop.on_camera_frame(views["left"].frame)
    t = 10.0 + params.control.rope_timeout_s + params.perception.point_cloud_timeout_s + 0.5
    p = Pose(scene.centreline[10] + np.array([0.0, 0.0, 0.05]))
    cmd = loop.on_arm_input(ArmInput(t, "left", p, p))
    assert "assist_unavailable" in cmd.flags
    np.testing.assert_allclose(cmd.pose.position, p.position)


def test_set_mode_and_bad_camera(world):
    _, _, _, views = world
    loop = _loop(world, "pt")
    loop.set_mode("SA-LB")
    assert loop.mode == "sa-lb"
    with pytest.raises(ValueError, match="mode must be"):
        loop.set_mode("autopilot")
    from dataclasses import replace

    with pytest.raises(ValueError, match=r"frame.camera must be 'left' or 'right', got 'main'"):
        loop.perceive(replace(views["left"].frame, camera="main"))
