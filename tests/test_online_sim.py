"""The closed loop against the MuJoCo simulator, in simulated time, in every mode.

One session per mode (module fixture, 320x180 renders, wrist cameras only) with
the scripted expert operator performing a grasp-and-pull; the SA-CBF session
uses the naive operator, whose depth misestimate aims 1.5 cm below the rope.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from assistdlo.assist.barrier import HeightFieldBarrier
from assistdlo.assist.modes import MODES
from assistdlo.online.operator import ScriptedOperator, profile
from assistdlo.online.render import camera_intrinsics
from assistdlo.online.session import run_sim_session
from assistdlo.online.sim import MujocoSim
from assistdlo.params import load_params
from assistdlo.types import Pose

DURATION_S = 4.5
OVERRIDES = {"online": {"sim_width_px": 320, "sim_height_px": 180,
                        "sim_gripper_start_height_m": 0.25, "operator_speed_m_per_s": 0.15}}


@pytest.fixture(scope="module")
def params():
    return load_params(overrides=OVERRIDES)


@pytest.fixture(scope="module")
def sessions(params):
    out = {}
    for mode in MODES:
        log: list[dict] = []

        def on_tick(runner, t, cmds, log=log):
            rope = runner.core.rope_state(t)
            log.append({"t": t, "rope": rope, "cmds": cmds,
                        "gt": runner.robot.sim.rope_centres()})

        operator = "naive" if mode == "sa-cbf" else "expert"
        res = run_sim_session(params, mode=mode, duration_s=DURATION_S, operator=operator, seed=3,
                              cameras=("left", "right"), on_tick=on_tick, handle_signals=False)
        out[mode] = (res, log)
    return out


@pytest.mark.slow
@pytest.mark.parametrize("mode", MODES)
def test_loop_holds_100_hz_of_simulated_time(sessions, mode):
    res, log = sessions[mode]
    t = np.array(res.stats.tick_times)
    assert len(t) == round(DURATION_S * 100)
    # every tick exactly 10 ms of simulated time after the previous one
    np.testing.assert_allclose(np.diff(t), 0.01, atol=1e-12)
    # both arms commanded at every tick
    assert all(set(e["cmds"]) == {"left", "right"} for e in log)
    assert not res.stats.errors


@pytest.mark.slow
@pytest.mark.parametrize("mode", MODES)
def test_rope_state_comes_from_rendered_frames(sessions, mode):
    res, log = sessions[mode]
    # 10 Hz per wrist camera for 4.5 s: 45 frames each, every one perceived
    assert res.stats.frames == {"left": 45, "right": 45}
    assert res.stats.perceived["left"] >= 44 and res.stats.perceived["right"] >= 44
    # before the first perception result there is no rope; afterwards the fused
    # coarse cloud lies on the true rope (distance to the capsule chain's axis)
    assert log[0]["rope"].is_empty
    checked = 0
    for entry in log[100:250:25]:  # 1.0-2.5 s: the rope lies still on the table
        pts = entry["rope"].coarse
        assert len(pts) > 5
        d = _distance_to_polyline(pts, entry["gt"])
        # perceived points are on the visible surface, one radius (6.35 mm) above the
        # axis, quantised to 1 cm voxels (centroids): most within a centimetre
        assert np.median(d) < 0.01, (entry["t"], np.median(d))
        assert np.percentile(d, 90) < 0.02
        checked += 1
    assert checked == 6


def _distance_to_polyline(points: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """Distance (N,) of each point (N, 3) to the polyline through vertices (M, 3)."""
    a, b = vertices[:-1], vertices[1:]  # (M-1, 3) segment ends
    ab = b - a
    s = np.einsum("nmk,mk->nm", points[:, None, :] - a[None], ab) / np.einsum("mk,mk->m", ab, ab)
    s = np.clip(s, 0.0, 1.0)  # (N, M-1)
    foot = a[None] + s[..., None] * ab[None]  # (N, M-1, 3)
    return np.linalg.norm(points[:, None, :] - foot, axis=2).min(axis=1)


@pytest.mark.slow
def test_sa_cbf_never_commands_through_the_barrier(sessions, params):
    _res, log = sessions["sa-cbf"]
    checked = 0
    for entry in log:
        rope = entry["rope"]
        for cmd in entry["cmds"].values():
            if "h" not in cmd.diagnostics or cmd.target is None or cmd.gripper_closed:
                continue
            barrier = HeightFieldBarrier.from_params(rope.coarse, params, target=cmd.target.position)
            # h of the robot before the step (reported) and of the commanded pose
            h_before = cmd.diagnostics["h"]
            h_cmd = float(barrier.compute_barrier(cmd.pose.position))
            if h_before >= 0:
                # the discrete CBF step keeps the gripper on the safe side
                assert h_cmd >= -1e-3, (entry["t"], cmd.arm, h_before, h_cmd)
            else:
                # inside (the rope moved or was re-perceived): never deeper
                assert h_cmd >= h_before - 1e-3
            checked += 1
    assert checked > 100
    # the naive operator aimed into the table; the commands never went below it
    z = np.array([c.pose.position[2] for e in log for c in e["cmds"].values()])
    assert z.min() >= params.workspace.table_height_m - 1e-12


@pytest.mark.slow
@pytest.mark.parametrize("mode", MODES)
def test_grasp_closes_on_the_rope_and_lifts_it(sessions, mode):
    res, _log = sessions[mode]
    for arm in ("left", "right"):
        assert res.grasped.get(arm) is not None, f"{mode}: {arm} gripper never caught the rope"
        # the welded segment rose with the gripper (lift is 15 cm at full extent)
        assert res.rope_lift_m[arm] > 0.03, (mode, arm, res.rope_lift_m)


def test_camera_intrinsics_match_rendered_projection(params):
    """Project the true rope axis with K and T_world_camera; the rendered depth there
    is one rope radius in front of the axis (the visible surface)."""
    sim = MujocoSim(params, render=True)
    try:
        f = sim.render("left", 0.0)
        K = camera_intrinsics(params.online.sim_fovy_deg, 320, 180)
        np.testing.assert_allclose(f.K, K)
        assert np.allclose(f.T_world_camera[:3, :3].T @ f.T_world_camera[:3, :3], np.eye(3))
        # the wrist camera looks down at the TCP: its optical axis passes through it
        tcp = sim.ee_pose("left").position
        ray = tcp - f.T_world_camera[:3, 3]
        np.testing.assert_allclose(f.T_world_camera[:3, 2], ray / np.linalg.norm(ray), atol=1e-9)
        assert f.T_world_camera[2, 2] < -0.8
        f = sim.render("main", 0.0)  # nothing occludes the rope from the main camera
        pts = sim.rope_centres()
        T_cw = np.linalg.inv(f.T_world_camera)
        pc = pts @ T_cw[:3, :3].T + T_cw[:3, 3]
        uv = (pc @ K.T)[:, :2] / pc[:, 2:]
        ok = (uv[:, 0] > 2) & (uv[:, 0] < 317) & (uv[:, 1] > 2) & (uv[:, 1] < 177)
        assert ok.sum() >= 20
        ok[[0, -1]] = False  # need both neighbours for the tangent
        idx = np.flatnonzero(ok)
        u, v = np.rint(uv[idx]).astype(int).T
        # along the viewing ray through the axis point, the visible surface is
        # r / sin(theta) nearer (theta: angle between ray and rope axis)
        ray = pc[idx] / np.linalg.norm(pc[idx], axis=1, keepdims=True)
        tangent = pc[idx + 1] - pc[idx - 1]
        tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
        sin_theta = np.linalg.norm(np.cross(ray, tangent), axis=1)
        pix = np.column_stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones(len(u))])
        surface_range = f.depth_m[v, u] * np.linalg.norm(pix, axis=1)
        gap = np.linalg.norm(pc[idx], axis=1) - surface_range
        # +-0.5 mm depth quantisation; rounding to the pixel moves the ray up to half a
        # pixel (~2.4 mm at 0.8 m, a third of the rope's 2.7 px width) off the axis,
        # where the surface is nearer the axis depth: check the median tightly
        expected = sim.rope_radius_m() / sin_theta
        assert abs(np.median(gap - expected)) < 1e-3
        assert np.all(np.abs(gap - expected) < 3e-3)
        # the rope colour of ropes.toml is what the camera sees there (lit, so brighter/darker)
        rgb = f.rgb[v, u].astype(float)
        assert np.all(rgb[:, 2] > rgb[:, 0] + 60)  # Blue rope: blue dominates red
    finally:
        sim.close()


def test_grasp_requires_the_rope_between_the_fingers(params):
    sim = MujocoSim(params, render=False)
    centres = sim.rope_centres()
    above = Pose(centres[5] + np.array([0.0, 0.0, 0.06]))
    sim.set_command("left", above, True)  # closing 6 cm above the rope catches nothing
    assert sim.grasped_segment("left") is None
    sim.set_command("left", above, False)
    sim.set_command("left", Pose(centres[5]), True)
    assert sim.grasped_segment("left") == 5
    sim.step_to(0.5)
    sim.set_command("left", Pose(centres[5] + np.array([0.0, 0.0, 0.1])), True)
    sim.step_to(1.5)
    assert sim.rope_centres()[5, 2] > centres[5, 2] + 0.08
    sim.set_command("left", Pose(centres[5] + np.array([0.0, 0.0, 0.1])), False)
    sim.step_to(3.0)
    assert sim.grasped_segment("left") is None
    assert sim.rope_centres()[5, 2] < centres[5, 2] + 0.01  # released: it fell back


def test_scripted_operator_is_seeded_at_90_hz_and_profiles_differ(params):
    start, g = np.array([0.45, 0.2, 0.3]), np.array([0.45, 0.2, 0.00635])
    runs = {}
    for name, seed in (("expert", 1), ("expert", 1), ("naive", 1)):
        op = ScriptedOperator("left", start, g, np.array([0, 1.0, 0]), np.array([-1.0, 0, 0]),
                              params.online, params.control.vr_rate_hz, profile(name, params.online), seed=seed)
        samples = [op.sample(None) for _ in range(900)]
        runs.setdefault(name, []).append(samples)
    a, b = runs["expert"]
    assert [s.pose.position.tolist() for s in a] == [s.pose.position.tolist() for s in b]
    stamps = np.array([s.stamp for s in a])
    np.testing.assert_allclose(np.diff(stamps), 1 / 90, atol=1e-9)
    naive = runs["naive"][0]
    low_expert = min(s.pose.position[2] for s in a)
    low_naive = min(s.pose.position[2] for s in naive)
    # the naive operator aims 1.5 cm deeper (tremor std 1-4 mm on top)
    assert low_naive < low_expert - 0.008
    first_close = {k: next(s.stamp for s in v[0] if s.gripper) for k, v in runs.items()}
    assert first_close["naive"] > first_close["expert"] + 0.5  # hesitation


def test_bad_arguments_raise_input_errors(params):
    from assistdlo.errors import InputError

    with pytest.raises(InputError, match="operator profile must be"):
        profile("pro", params.online)
    with pytest.raises(InputError, match="shape must be"):
        MujocoSim(params, shape="knot", render=False)
    with pytest.raises(InputError, match="mode must be"):
        run_sim_session(params, mode="autopilot", duration_s=0.1)


def test_render_process_delivers_the_in_process_quantised_frame(params):
    """The real-time camera driver (child process, shared-memory ring) returns exactly the
    frame the in-process renderer + 16UC1 quantisation gives for the same state."""
    from assistdlo.online.render import RenderProcess, quantise_frame
    from assistdlo.online.sim import CAMERA_NAMES

    sim = MujocoSim(params, render=True)
    on = params.online
    proc = RenderProcess(sim.xml, on.sim_width_px, on.sim_height_px, params.sim.depth_scale_m,
                         {"left": CAMERA_NAMES["left"]}, max_pending=2, policy="idle")
    try:
        proc.wait_ready()
        # the driver yields the CPU to the control loop: SCHED_IDLE, set by the child itself
        assert os.sched_getscheduler(proc._proc.pid) == os.SCHED_IDLE
        frames = []
        for k in range(4):  # more requests than ring slots (3): slots are reused
            sim.step_to(0.05 * (k + 1))
            want = quantise_frame(sim.render("left", 0.05 * k), params.sim.depth_scale_m)
            proc.request("left", 0.05 * k, sim.data)
            while len(frames) <= k:
                frames.extend(proc.poll())
            got = frames[k]
            assert got.stamp == want.stamp and got.camera == "left"
            np.testing.assert_array_equal(got.rgb, want.rgb)
            np.testing.assert_array_equal(got.depth_m, want.depth_m)  # NaN background equal too
            np.testing.assert_array_equal(got.T_world_camera, want.T_world_camera)
            np.testing.assert_array_equal(got.K, want.K)
            assert np.isfinite(got.depth_m).mean() > 0.5 and got.rgb.std() > 1.0  # a real image
        assert proc.pending == 0
    finally:
        proc.close()
        sim.close()


@pytest.mark.slow
def test_a_recorded_session_carries_its_trial_into_the_table(params, tmp_path):
    """Metadata on /trial/meta, `start` at the first tick, the operator's judged success."""
    from assistdlo.analysis.trialtable import build_trial_table
    from assistdlo.online.trial import TrialEvents
    from assistdlo.replay.run import replay_trial

    trial = TrialEvents({"participant": "P09", "expertise": "expert", "rope": "Blue", "mode": "pt",
                         "trial": 2})
    path = tmp_path / "s.mcap"
    res = run_sim_session(params, mode="pt", duration_s=4.0, record=path, seed=3, trial=trial,
                          cameras=("left", "right"), handle_signals=False)
    (t0, e0), (t1, e1) = res.stats.trial_events
    assert (t0, e0) == (0.0, "start") and e1 == "success"
    # judged once the rope was held >= judge_lift_m for judge_hold_s, stamped when that began
    assert 0.5 < t1 < 4.0 - params.online.judge_hold_s
    s = replay_trial(path, tmp_path / "out", mode="recorded", params=params)
    assert s["outcome"] == "success" and s["completion_time_s"] == pytest.approx(t1 - t0, abs=1e-9)
    assert s["meta"] == {"participant": "P09", "expertise": "expert", "rope": "Blue", "mode": "pt",
                         "trial": 2}
    assert set(s["meta_sources"].values()) == {"topic /trial/meta"} and s["counterfactual"] is False
    row = build_trial_table([("s", s)], params.study).table.iloc[0]
    assert (row["participant"], row["mode"], row["rope"], row["trial"]) == ("P09", "PT", "Blue", 2)
    assert row["completion_time_s"] == pytest.approx(t1, abs=1e-9) and row["success"]


def test_cli_session_records_the_trial_metadata(tmp_path, capsys):
    import json

    from assistdlo.cli import main
    from assistdlo.io.readers import open_log

    path = tmp_path / "s.bag"
    (tmp_path / "p.toml").write_text("[online]\nsim_width_px = 160\nsim_height_px = 90\n")
    assert main(["online", "--sim", "--clock", "sim", "--duration", "0.3", "--record", str(path),
                 "--participant", "P04", "--trial", "7", "--operator", "naive", "--rope", "Red",
                 "--mode", "pt", "--params", str(tmp_path / "p.toml"), "--no-keys"]) == 0
    assert "trial events: start 0.00 s" in capsys.readouterr().out
    with open_log(path) as r:
        meta = [json.loads(m.msg.data) for m in r.messages(["/trial/meta"])]
    # in the simulator the expertise defaults to the scripted operator's profile
    assert meta == [{"expertise": "naive", "mode": "pt", "participant": "P04", "rope": "Red",
                     "trial": "7"}]
