"""Writers: atomic output, determinism, foxglove schemas decodable with mcap-protobuf."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from assistdlo.io.foxglove_out import ReplayMcapWriter
from assistdlo.io.messages import MessageFactory
from assistdlo.io.readers import open_log
from assistdlo.io.writers import WRITER_FORMATS, open_writer
from assistdlo.types import ArmCommand, Pose, RopeState

EXT = {"bag": ".bag", "mcap": ".mcap", "mcap-ros2": ".mcap", "ros2": "", "ros2-mcap": ""}


@pytest.mark.parametrize("fmt", sorted(WRITER_FORMATS))
def test_failed_write_leaves_nothing(tmp_path, fmt):
    path = tmp_path / f"x{EXT[fmt]}"
    mf = MessageFactory(2 if "ros2" in fmt else 1)
    with pytest.raises(RuntimeError, match="boom"), open_writer(path, fmt) as w:
        w.write("/flag", "std_msgs/msg/Bool", 1, mf.bool(True))
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("fmt", ["bag", "mcap", "mcap-ros2"])
def test_ros_writers_are_deterministic(tmp_path, fmt):
    digests = []
    for k in range(2):
        path = tmp_path / f"x{k}{EXT[fmt]}"
        mf = MessageFactory(2 if "ros2" in fmt else 1)
        with open_writer(path, fmt) as w:
            for i in range(5):
                w.write("/p", "geometry_msgs/msg/PoseStamped", 10**9 + i,
                        mf.pose_stamped(1.0 + i, "world", Pose(np.array([i, 0.0, 0.0]))))
        digests.append(hashlib.sha256(path.read_bytes()).hexdigest())
    assert digests[0] == digests[1]


def test_type_conflict_on_a_topic(tmp_path):
    mf = MessageFactory(1)
    with pytest.raises(ValueError, match=r"topic '/a' was opened with type 'std_msgs/msg/Bool'"), \
            open_writer(tmp_path / "a.bag", "bag") as w:
        w.write("/a", "std_msgs/msg/Bool", 1, mf.bool(True))
        w.write("/a", "std_msgs/msg/String", 2, mf.string("x"))


def test_unknown_format(tmp_path):
    with pytest.raises(ValueError, match=r"log format must be 'bag', 'mcap', 'mcap-ros2', 'ros2' or 'ros2-mcap'"):
        open_writer(tmp_path / "a.x", "hdf5")


def _write_replay_mcap(path):
    fine = np.arange(30, dtype=float).reshape(10, 3) * 0.01  # (10, 3)
    with ReplayMcapWriter(path) as w:
        w.rope(2_000_000_000, RopeState(2.0, fine[::2], fine))
        cmd = ArmCommand(2.5, "left", Pose(np.array([0.4, 0.1, 0.2])), target=Pose(np.array([0.4, 0.1, 0.0])))
        w.command(2_500_000_000, cmd, Pose(np.array([0.41, 0.1, 0.2])))
        verts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype=float)
        w.scene(2_500_000_000, {"left": cmd.target, "right": None}, (verts, np.array([[0, 1, 2]])))
        T = np.eye(4)
        T[:3, 3] = [1, 2, 3]
        w.transforms(3_000_000_000, [("world", "cam", T)])
    return fine


def test_replay_mcap_decodes_with_protobuf_and_is_deterministic(tmp_path):
    fine = _write_replay_mcap(tmp_path / "a.mcap")
    _write_replay_mcap(tmp_path / "b.mcap")
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "b.mcap").read_bytes()
    with open_log(tmp_path / "a.mcap") as r:
        msgs = {m.topic: m for m in r.messages()}
        assert r.topics()["/rope/fine"] == "foxglove.PointCloud"
    pc = msgs["/rope/fine"]
    assert pc.log_time_ns == 2_000_000_000 and pc.msg.timestamp.seconds == 2
    np.testing.assert_allclose(np.frombuffer(pc.msg.data, "<f4").reshape(-1, 3), fine, rtol=1e-6)
    assert [f.name for f in pc.msg.fields] == ["x", "y", "z"]
    pose = msgs["/assist/left/command"].msg.pose.position
    assert (pose.x, pose.y, pose.z) == pytest.approx((0.4, 0.1, 0.2))
    scene = msgs["/assist/scene"].msg
    assert {e.id for e in scene.entities} == {"ghost_left", "barrier"}
    assert [d.id for d in scene.deletions] == ["ghost_right"]
    tf = msgs["/tf"].msg.transforms[0]
    assert (tf.parent_frame_id, tf.child_frame_id, tf.translation.z) == ("world", "cam", 3.0)


def test_replay_mcap_is_atomic(tmp_path):
    with pytest.raises(RuntimeError, match="boom"), ReplayMcapWriter(tmp_path / "x.mcap") as w:
        w.rope(1, RopeState.empty(0.0))
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []
