"""Replay of the bundled sample trial: determinism, outputs, log times, counterfactual modes."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from assistdlo.io.readers import open_log
from assistdlo.io.typestore import ros_typestore
from assistdlo.params import load_params
from assistdlo.replay.run import replay_trial

SAMPLES = Path(__file__).resolve().parents[1] / "data" / "samples"
BAG = SAMPLES / "sample_trial.bag"
MCAP = SAMPLES / "sample_trial.mcap"


def sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def cbf(tmp_path_factory):
    out = tmp_path_factory.mktemp("cbf")
    return out, replay_trial(BAG, out, mode="sa-cbf")


@pytest.fixture(scope="module")
def bag_truth():
    """Independent read of the sample bag with rosbags (not our reader)."""
    stamps: dict[str, list[float]] = {}
    events, grips = [], []
    with AnyReader([BAG], default_typestore=ros_typestore(1)) as r:
        for conn, t, raw in r.messages():
            msg = r.deserialize(raw, conn.msgtype)
            if conn.topic in ("/vr/left/pose", "/vr/right/pose"):
                stamps.setdefault(conn.topic, []).append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
            elif conn.topic.endswith("color/image_raw/compressed"):
                stamps.setdefault(conn.topic, []).append(t * 1e-9)
            elif conn.topic == "/trial/events":
                events.append((t * 1e-9, msg.data))
            elif conn.topic == "/vr/left/gripper":
                grips.append((t * 1e-9, msg.data))
    return stamps, events, grips


def test_sample_files_are_small_and_complete():
    for p in (BAG, MCAP):
        assert p.stat().st_size < 5e6
    doc = json.loads((SAMPLES / "sample_trial.prompts.json").read_text())
    assert {e["camera"] for e in doc} == {"left", "right"}
    assert all(len(e["points"]) >= 10 and (SAMPLES / e["image"]).exists() for e in doc)


def test_summary_matches_the_log(cbf, bag_truth):
    _, s = cbf
    stamps, events, grips = bag_truth
    assert s["frames_processed"] == {
        "left": len(stamps["/left_camera/color/image_raw/compressed"]),
        "right": len(stamps["/right_camera/color/image_raw/compressed"])}
    assert s["commands"] == {"left": len(stamps["/vr/left/pose"]), "right": len(stamps["/vr/right/pose"])}
    start = next(t for t, e in events if e == "start")
    success = next(t for t, e in events if e == "success")
    assert s["outcome"] == "success"
    assert s["completion_time_s"] == pytest.approx(success - start, abs=1e-9)
    close = next(t for t, v in grips if v)
    assert {"arm": "left", "source": "command", "stamp_s": pytest.approx(close), "event": "close"} \
        in s["grasp_events"]
    # perception rate: frames / duration; 41 and 40 frames over the 4 s trial at 10 Hz
    assert s["perception_rate_hz"]["left"] == pytest.approx(41 / s["duration_s"], rel=1e-6)
    assert s["observations"] == sum(s["frames_processed"].values())
    assert s["rope_points_median"] > 20  # perception found the rope in the sample
    # SA-CBF engages as the operator approaches; time engaged < trial duration
    for arm in ("left", "right"):
        assert 0.5 < s["time_engaged_s"][arm] < s["duration_s"]
    assert s["min_barrier_h_m"] is not None and np.isfinite(s["min_barrier_h_m"])


def test_mcap_topics_log_times_and_safety(cbf, bag_truth):
    out, _ = cbf
    stamps, _, _ = bag_truth
    by_topic: dict[str, list] = {}
    with open_log(out / "sample_trial.mcap") as r:
        assert r.profile == ""  # foxglove protobuf schemas
        for m in r.messages():
            by_topic.setdefault(m.topic, []).append(m)
    assert {"/rope/fine", "/rope/coarse", "/assist/scene", "/tf", "/assist/left/command",
            "/assist/left/human", "/assist/right/command"} <= set(by_topic)
    # log time of every command is the stamp of the human input it answers
    cmd_t = [m.log_time_ns * 1e-9 for m in by_topic["/assist/left/command"]]
    np.testing.assert_allclose(cmd_t, stamps["/vr/left/pose"], atol=1e-9)
    for m in by_topic["/assist/left/command"]:
        p = m.msg.pose.position
        assert np.isfinite([p.x, p.y, p.z]).all() and p.z >= 0.0  # never below the table
    fine = by_topic["/rope/fine"][-1].msg
    pts = np.frombuffer(fine.data, dtype="<f4").reshape(-1, 3)
    assert len(pts) > 20 and fine.point_stride == 12 and fine.frame_id == "world"
    meshes = [e.triangles[0] for m in by_topic["/assist/scene"] for e in m.msg.entities
              if e.id == "barrier"]
    assert meshes, "the SA-CBF barrier surface is published"
    tri = meshes[-1]
    assert len(tri.indices) % 3 == 0 and max(tri.indices) < len(tri.points)
    params = load_params()
    z = np.array([p.z for p in tri.points])
    # h = 0 surface: z = z0 - zeta exp(-d^2 / 2 sigma^2) + eps, inside [z0 - zeta + eps, z0 + eps]
    c, z0 = params.sa_cbf, params.workspace.table_height_m + params.sa_cbf.z0_above_table_m
    assert z.min() >= z0 - c.zeta_m + c.epsilon_m - 1e-9 and z.max() <= z0 + c.epsilon_m + 1e-9
    assert z.min() < z0 + c.epsilon_m - 0.5 * c.zeta_m  # funnels are there
    ghosts = {e.id for m in by_topic["/assist/scene"] for e in m.msg.entities}
    assert {"ghost_left", "ghost_right"} <= ghosts


def test_pt_passes_the_human_through_and_recorded_equals_pt(tmp_path):
    s_pt = replay_trial(BAG, tmp_path / "pt", mode="pt")
    s_rec = replay_trial(BAG, tmp_path / "rec", mode="recorded")
    assert s_rec["modes_recorded"] == [{"t_s": 1000.0, "mode": "pt"}]
    # the sample was recorded in PT: replaying 'recorded' gives the same MCAP as counterfactual PT
    assert sha(tmp_path / "pt" / "sample_trial.mcap") == sha(tmp_path / "rec" / "sample_trial.mcap")
    assert s_pt["time_engaged_s"] == {"left": 0.0, "right": 0.0}
    with open_log(tmp_path / "pt" / "sample_trial.mcap") as r:
        cmd = [m.msg.pose.position for m in r.messages(["/assist/right/command"])]
        hum = [m.msg.pose.position for m in r.messages(["/assist/right/human"])]
    np.testing.assert_allclose([[p.x, p.y, p.z] for p in cmd], [[p.x, p.y, p.z] for p in hum], atol=0)


def test_byte_identical_outputs_from_bag_and_mcap(cbf, tmp_path):
    """Two replays of the same trial (as ROS 1 bag, and as MCAP) give byte-identical outputs."""
    out, s_bag = cbf
    s_mcap = replay_trial(MCAP, tmp_path, mode="sa-cbf")
    for name in ("sample_trial.mcap",):
        assert sha(out / name) == sha(tmp_path / name)
    assert dict(s_mcap, inputs=None) == dict(s_bag, inputs=None)
    assert s_mcap["inputs"] == ["sample_trial.mcap"]
    # the wall-clock timings are kept out of the hashed files
    timing = json.loads((tmp_path / "sample_trial.timing.json").read_text())
    assert timing["wall_s"] > 0 and "perception.total" in timing["stages"]
    assert "wall_s" not in (out / "sample_trial.summary.json").read_text()


def test_demo_step_writes_the_cbf_replay(cbf, tmp_path):
    from assistdlo.commands.replay import demo

    out, _ = cbf
    lines = demo(tmp_path, load_params())
    assert len(lines) == 3 and "SA-CBF" in lines[0] and "outcome success" in lines[1]
    assert sha(tmp_path / "replay" / "sample_trial.mcap") == sha(out / "sample_trial.mcap")


@pytest.mark.slow
@pytest.mark.parametrize("name", ["sample_trial.bag", "sample_trial.mcap"])
def test_the_documented_command_regenerates_the_sample_byte_for_byte(name, tmp_path):
    # data/samples/README.md: `assistdlo sim record --out data/samples/<name>` (seed 0, 4 s), under
    # the versions of requirements.lock (JPEG encoding follows the OpenCV release)
    import subprocess
    import sys

    from tests.test_packaging import LOCK, UNLOCKED
    from tests.test_packaging import locked_versions as _locked

    cli = Path(sys.executable).with_name("assistdlo")
    res = subprocess.run([str(cli), "sim", "record", "--out", str(tmp_path / name)],
                         capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    same = (tmp_path / name).read_bytes() == (SAMPLES / name).read_bytes()
    if not same and UNLOCKED:
        import cv2
        pytest.xfail(f"outside the lock: opencv {cv2.__version__} (locked "
                     f"{_locked(LOCK).get('opencv-python-headless')}) encodes other JPEG bytes")
    assert same, f"{name}: regenerate the sample with the documented command under the lock"
    for side in ("left", "right"):
        png = f"sample_trial.prompt_{side}.png"
        assert (tmp_path / png).read_bytes() == (SAMPLES / png).read_bytes()
