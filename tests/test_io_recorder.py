"""`assistdlo sim record`: a scripted trial as a real log, deterministic, replayable."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from assistdlo.cli import main
from assistdlo.io.readers import open_log
from assistdlo.replay.run import replay_trial
from assistdlo.sim.recorder import record_trial


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    d = tmp_path_factory.mktemp("rec")
    assert main(["sim", "record", "--out", str(d / "t.bag"), "--duration", "1.2", "--seed", "3"]) == 0
    return d


def test_cli_record_writes_log_and_prompts(recorded):
    doc = json.loads((recorded / "t.prompts.json").read_text())
    assert [e["camera"] for e in doc] == ["left", "right"]
    with open_log(recorded / "t.bag") as r:
        topics = r.topics()
        msgs = list(r.messages(["/vr/left/pose", "/left_camera/color/image_raw/compressed",
                                "/vr/left/gripper", "/trial/events"]))
    assert topics["/tf"] == "tf2_msgs/msg/TFMessage" and topics["/tf_static"] == "tf2_msgs/msg/TFMessage"
    assert topics["/left_camera/aligned_depth_to_color/image_raw/compressed"] == "sensor_msgs/msg/CompressedImage"
    poses = [m for m in msgs if m.topic == "/vr/left/pose"]
    frames = [m for m in msgs if m.topic.endswith("compressed")]
    dt = np.diff([m.log_time for m in poses])
    np.testing.assert_allclose(dt, 1 / 90, atol=1e-6)  # VR at 90 Hz
    np.testing.assert_allclose(np.diff([m.log_time for m in frames]), 0.1, atol=1e-6)  # 10 Hz
    z = [m.msg.pose.position.z for m in poses]
    assert z[-1] < z[0] - 0.1  # the operator reaches down towards the rope
    assert [m.msg.data for m in msgs if m.topic == "/trial/events"] == ["start", "success"]
    assert [m.msg.data for m in msgs if m.topic == "/vr/left/gripper"] == [False, True]


def test_same_seed_same_bytes(recorded, tmp_path):
    record_trial(tmp_path / "t.bag", "bag", seed=3, duration_s=1.2)
    for name in ("t.bag", "t.prompts.json", "t.prompt_left.png"):
        assert hashlib.sha256((tmp_path / name).read_bytes()).digest() == \
            hashlib.sha256((recorded / name).read_bytes()).digest()


def test_ros2_recording_replays(tmp_path):
    rec = record_trial(tmp_path / "t2", "ros2", seed=1, duration_s=1.0)
    assert (tmp_path / "t2" / "metadata.yaml").exists() and rec.prompts == tmp_path / "t2.prompts.json"
    s = replay_trial(rec.path, tmp_path / "out", mode="sa-cbf")
    # VR samples k = 0..90 (1 s at 90 Hz): left frames at k = 0, 9, ..., 90; right at 4, 13, ..., 85
    assert s["frames_processed"] == {"left": 11, "right": 10}
    assert s["outcome"] == "success" and s["rope_points_median"] > 10


def test_bad_duration(tmp_path):
    with pytest.raises(ValueError, match=r"duration_s must be a number > 0.5 s, got 0.1"):
        record_trial(tmp_path / "x.bag", duration_s=0.1)
    assert main(["sim", "record", "--out", str(tmp_path / "x.db")]) == 2


def test_a_failed_log_leaves_no_prompt_files(tmp_path):
    # a folder where the bag should go: the writer refuses it after rendering the frames
    (tmp_path / "trial.bag").mkdir()
    with pytest.raises(ValueError, match=r"trial\.bag"):
        record_trial(tmp_path / "trial.bag", "bag", duration_s=0.6)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["trial.bag"]
