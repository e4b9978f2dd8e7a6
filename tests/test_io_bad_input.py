"""Bad logs, as real files: each gives a one-line error naming the file."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from rosbags.typesys import get_types_from_msg

from assistdlo.cli import main
from assistdlo.errors import BagFormatError, MissingTopicError
from assistdlo.io.audit import DataWarning
from assistdlo.io.messages import MessageFactory
from assistdlo.io.synthetic import write_synthetic_log
from assistdlo.io.trial import TrialLog
from assistdlo.io.typestore import ros_typestore
from assistdlo.io.writers import open_writer
from assistdlo.params import load_params
from assistdlo.replay.run import replay_trial

SAMPLES = Path(__file__).resolve().parents[1] / "data" / "samples"


def _events(path):
    with TrialLog(path, load_params()) as log:
        return sum(1 for _ in log.events())


def _garble(data: bytes, seed: int) -> bytes:
    b = bytearray(data)
    rng = np.random.default_rng(seed)
    for off in (4096, len(b) // 3, len(b) // 2):
        b[off : off + 64] = rng.integers(0, 256, 64, dtype=np.uint8).tobytes()
    return bytes(b)


@pytest.mark.parametrize("src,kind", [("sample_trial.bag", "truncated"), ("sample_trial.mcap", "truncated"),
                                      ("sample_trial.bag", "corrupt"), ("sample_trial.mcap", "corrupt")])
def test_truncated_and_corrupt(tmp_path, src, kind):
    data = (SAMPLES / src).read_bytes()
    bad = tmp_path / f"{kind}{Path(src).suffix}"
    bad.write_bytes(data[: len(data) // 2] if kind == "truncated" else _garble(data, 1))
    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        with pytest.raises(BagFormatError, match=str(bad)) as info:
            _events(bad)
    assert "\n" not in str(info.value)
    if src.endswith(".mcap") and kind == "truncated":
        # no summary: read linearly up to the last complete chunk, said in a DataWarning (issue 16);
        # half of the sample holds no complete chunk, so the trial then has no messages
        assert [w.category for w in got] == [DataWarning]
        assert "read linearly: 0 complete messages" in str(got[0].message)


def test_not_a_log_and_empty_file(tmp_path):
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"hello, this is not a bag at all")
    with pytest.raises(BagFormatError, match=r"junk.bag: not a ROS 1 bag, ROS 2 bag folder or MCAP"):
        _events(junk)
    empty = tmp_path / "empty.bag"
    empty.write_bytes(b"")
    with pytest.raises(BagFormatError, match=r"empty.bag: log file is empty \(0 bytes\)"):
        _events(empty)
    with pytest.raises(BagFormatError, match="does not exist"):
        _events(tmp_path / "missing.bag")


@pytest.mark.parametrize("fmt,ext", [("bag", ".bag"), ("mcap", ".mcap"), ("ros2", "")])
def test_empty_log(tmp_path, fmt, ext):
    path = tmp_path / f"empty{ext}"
    with open_writer(path, fmt):
        pass
    with pytest.raises(BagFormatError, match=r"(contains no messages|no camera colour topic)"):
        _events(path)


def test_missing_topic_lists_what_the_file_has(tmp_path):
    path = tmp_path / "nohuman.bag"
    mf = MessageFactory(1)
    with open_writer(path, "bag") as w:
        w.write("/left_camera/color/image_raw", "sensor_msgs/msg/Image", 10**9,
                mf.image(1.0, "cam", np.zeros((4, 4, 3), np.uint8), "rgb8"))
        w.write("/left_camera/color/camera_info", "sensor_msgs/msg/CameraInfo", 10**9,
                mf.camera_info(1.0, "cam", np.eye(3), 4, 4))
        w.write("/tf", "tf2_msgs/msg/TFMessage", 10**9, mf.tf_message([]))
        w.write("/joy", "std_msgs/msg/Bool", 10**9, mf.bool(True))
    with pytest.raises(MissingTopicError, match=r"nohuman.bag: no human input topic \('/vr/left/pose' or "
                       r"'/vr/right/pose'\); the file has '/joy', '/left_camera/color/camera_info'"):
        _events(path)


def test_unknown_message_type_on_a_mapped_topic(tmp_path):
    store = ros_typestore(1)
    if "my_msgs/msg/Hand" not in store.types:
        store.register(get_types_from_msg("float64 x\nfloat64 y", "my_msgs/msg/Hand"))
    path = tmp_path / "custom.bag"
    write_synthetic_log(path, "bag", seconds=0.3)
    bad = tmp_path / "custom2.bag"
    # the synthetic log with /vr/left/pose replaced by a custom type
    from assistdlo.io.readers import open_log

    with open_log(path) as r, open_writer(bad, "bag") as w:
        for m in r.messages():
            if m.topic == "/vr/left/pose":
                w.write(m.topic, "my_msgs/msg/Hand", m.log_time_ns, store.types["my_msgs/msg/Hand"](x=1.0, y=2.0))
            else:
                w.write(m.topic, m.msgtype, m.log_time_ns, m.msg)
    with pytest.raises(BagFormatError, match=r"custom2.bag: topic '/vr/left/pose' has unsupported message "
                       r"type 'my_msgs/msg/Hand'; expected 'geometry_msgs/msg/PoseStamped'"):
        _events(bad)


def test_unsupported_encoding(tmp_path):
    path = tmp_path / "mono.bag"
    write_synthetic_log(path, "bag", seconds=0.3, color_encoding="mono8")
    with pytest.raises(BagFormatError, match=r"mono.bag: topic '/left_camera/color/image_raw' at log time "
                       r".*unsupported image encoding 'mono8'; valid encodings are 'rgb8' or 'bgr8'"):
        _events(path)


def test_non_monotonic_stamps(tmp_path):
    # issue 16: stamps that run backwards are counted per topic with a warning; --strict refuses them
    from assistdlo.io.audit import DataWarning

    path = tmp_path / "backwards.mcap"
    write_synthetic_log(path, "mcap", seconds=0.3, reverse_pose_stamps=True)
    with pytest.warns(DataWarning, match=r"topic '/vr/left/pose': \d+ non-monotonic header stamps"):
        with TrialLog(path, load_params()) as log:
            n = sum(1 for _ in log.events())
    assert n > 0 and log.stamps.report()["/vr/left/pose"]["non_monotonic"] > 0
    with pytest.raises(BagFormatError, match=r"backwards.mcap: topic '/vr/left/pose': \d+ non-monotonic "
                       r"header stamps.*\(--strict\)"):
        with TrialLog(path, load_params(), strict=True) as log:
            sum(1 for _ in log.events())


def test_missing_transform_names_frames_and_time(tmp_path):
    path = tmp_path / "notf.bag"
    src = tmp_path / "src.bag"
    write_synthetic_log(src, "bag", seconds=0.3)
    from assistdlo.io.readers import open_log

    with open_log(src) as r, open_writer(path, "bag") as w:
        for m in r.messages():
            if m.topic != "/tf" or m.log_time_ns < 100_100_000_000:  # TF stops after 0.1 s
                w.write(m.topic, m.msgtype, m.log_time_ns, m.msg)
    from assistdlo.errors import MissingTransformError

    with pytest.raises(MissingTransformError, match=r"'left_camera_color_optical_frame' to 'world' at "
                       r"t=100.150000 s: edge 'base' -> 'left_camera_color_optical_frame' is available "
                       r"from 100.000000 to 100.066667 s"):
        _events(path)


def test_recorded_mode_needs_the_mode_topic(tmp_path):
    path = tmp_path / "t.bag"
    write_synthetic_log(path, "bag", seconds=0.3)
    with pytest.raises(ValueError, match="mode must be 'pt', 'va', 'sa-lb', 'sa-cbf' or 'recorded'"):
        replay_trial(path, tmp_path / "out", mode="autopilot")


def test_cli_prints_one_line_and_exits_2(tmp_path, capsys):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 40)
    assert main(["replay", str(junk), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("assistdlo replay: error: ") and str(junk) in err and "\n" not in err
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())
