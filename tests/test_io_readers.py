"""Every reader test runs against every log format we write (real files, no mocks)."""

from __future__ import annotations

import numpy as np
import pytest

from assistdlo.io.readers import (
    McapReader,
    Rosbag1Reader,
    Rosbag2Reader,
    detect_format,
    merge_messages,
    open_log,
)
from assistdlo.io.synthetic import write_synthetic_log
from assistdlo.io.trial import TrialLog
from assistdlo.io.writers import WRITER_FORMATS
from assistdlo.params import load_params

EXT = {"bag": ".bag", "mcap": ".mcap", "mcap-ros2": ".mcap", "ros2": "", "ros2-mcap": ""}
READER = {"bag": Rosbag1Reader, "mcap": McapReader, "mcap-ros2": McapReader,
          "ros2": Rosbag2Reader, "ros2-mcap": Rosbag2Reader}
FORMATS = sorted(WRITER_FORMATS)


@pytest.fixture(scope="module", params=FORMATS)
def log(request, tmp_path_factory):
    fmt = request.param
    path = tmp_path_factory.mktemp(fmt) / f"trial{EXT[fmt]}"
    return write_synthetic_log(path, fmt, seconds=1.0, seed=3)


def test_factory_picks_reader_by_content(log):
    with open_log(log.path) as reader:
        assert type(reader) is READER[log.fmt]
    assert detect_format(log.path) == ("mcap" if log.fmt.startswith("mcap") else
                                       "rosbag1" if log.fmt == "bag" else "rosbag2")


def test_topics_and_counts_match_what_was_written(log):
    with open_log(log.path) as reader:
        assert reader.topics() == log.topics
        assert reader.message_count() == log.n_messages
        msgs = list(reader.messages())
    assert len(msgs) == log.n_messages
    times = [m.log_time_ns for m in msgs]
    assert times == sorted(times)
    assert [m.sequence for m in msgs] == list(range(len(msgs)))


def test_time_range_is_known_before_reading(log):
    with open_log(log.path) as reader:
        first_last = reader.time_range_ns()
        times = [m.log_time_ns for m in reader.messages()]
    assert first_last == (min(times), max(times))


def test_topic_counts_match_the_messages(log, tmp_path):
    from collections import Counter

    with open_log(log.path) as reader:
        counts = reader.topic_counts()
        seen = Counter(m.topic for m in reader.messages())
    assert counts == dict(seen) and set(counts) == set(log.topics)
    if log.path.suffix == ".mcap":  # the same counts from a summary-less copy (linear read)
        import warnings

        from assistdlo.io.mcap_stream import scan

        cut = tmp_path / "cut.mcap"
        data = log.path.read_bytes()
        cut.write_bytes(data[: len(data) - 8])  # the closing magic lost: no usable summary
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with open_log(cut) as reader:
                assert reader.topic_counts() == dict(seen) and scan(cut).end is not None


def test_topic_filter(log):
    with open_log(log.path) as reader:
        msgs = list(reader.messages(["/vr/left/pose"]))
    assert len(msgs) == 90
    assert {m.msgtype for m in msgs} == {"geometry_msgs/msg/PoseStamped"}


@pytest.mark.parametrize("color,depth", [("rgb8", "16UC1"), ("bgr8", "32FC1"), ("png", "16UC1")])
def test_frames_decode_exactly_with_tf_interpolated(log, tmp_path, color, depth):
    path = tmp_path / f"t{EXT[log.fmt]}"
    lg = write_synthetic_log(path, log.fmt, seconds=0.5, seed=1, color_encoding=color,
                             depth_encoding=depth)
    with TrialLog(path, load_params()) as trial:
        frames = [e.value for e in trial.events() if e.kind == "frame"]
    assert len(frames) == 5
    for f in frames:
        key = round(f.stamp, 6)
        np.testing.assert_array_equal(f.rgb, lg.color[key])
        mm = lg.depth_mm[key]
        assert np.isnan(f.depth_m[0, 0]) and mm[0, 0] == 0  # 0 mm = invalid = NaN
        np.testing.assert_allclose(f.depth_m[mm > 0], mm[mm > 0] * 1e-3, rtol=1e-6)
        np.testing.assert_allclose(f.K, lg.K)
        # camera moves along x at 0.1 m/s from t0 = 100 s; world->base lifts it 0.5 m
        np.testing.assert_allclose(f.T_world_camera[:3, 3],
                                   [lg.camera_x_m_per_s * (f.stamp - 100.0), 0.0, 0.5], atol=1e-9)


def test_jpeg_colour_is_close(log, tmp_path):
    path = tmp_path / f"j{EXT[log.fmt]}"
    lg = write_synthetic_log(path, log.fmt, seconds=0.3, color_encoding="jpeg", width=64, height=48,
                              smooth=True)
    with TrialLog(path, load_params()) as trial:
        f = next(e.value for e in trial.events() if e.kind == "frame")
    # smooth ramps survive JPEG within a few grey levels; swapped R/B channels would be off by
    # |u*255/63 - b| ~ 80 on average
    err = np.abs(f.rgb.astype(int) - lg.color[round(f.stamp, 6)]).mean()
    swapped = np.abs(f.rgb[..., ::-1].astype(int) - lg.color[round(f.stamp, 6)]).mean()
    assert err < 5 and swapped > 40


def test_merge_is_deterministic_on_ties(log, tmp_path):
    other = write_synthetic_log(tmp_path / f"b{EXT[log.fmt]}", log.fmt, seconds=1.0, seed=4)
    with open_log(log.path, 0) as a, open_log(other.path, 1) as b:
        merged = [(m.log_time_ns, m.bag_index, m.sequence) for m in merge_messages([a, b])]
    with open_log(other.path, 1) as b, open_log(log.path, 0) as a:
        again = [(m.log_time_ns, m.bag_index, m.sequence) for m in merge_messages([b, a])]
    assert merged == sorted(merged) == again
    assert len(merged) == 2 * log.n_messages
    # both logs have identical log times: within each tie, all of bag 0 comes before bag 1
    first_t = merged[0][0]
    tie = [b for t, b, _ in merged if t == first_t]
    assert len(tie) >= 4 and tie == sorted(tie) and tie.count(0) == tie.count(1)


def test_human_pose_in_another_frame_is_transformed_to_world(tmp_path):
    ref = write_synthetic_log(tmp_path / "w.bag", "bag", seconds=0.3)
    log = write_synthetic_log(tmp_path / "b.bag", "bag", seconds=0.3, human_frame="base")
    with TrialLog(ref.path, load_params()) as a, TrialLog(log.path, load_params()) as b:
        pa = [e.value.position for e in a.events() if e.kind == "human"]
        pb = [e.value.position for e in b.events() if e.kind == "human"]
    # world -> base is a static lift of 0.5 m
    np.testing.assert_allclose(np.array(pb) - np.array(pa), [[0.0, 0.0, 0.5]] * len(pa), atol=1e-12)


def test_rosbags_type_store_is_reused_and_decodes_as_rosbags_does(tmp_path):
    # the second log with the same message definitions reuses the first one's type store
    # (no re-parsing, no new deserializers); every message equals what rosbags' own
    # AnyReader.deserialize gives for the same bytes
    from rosbags.highlevel import AnyReader

    from assistdlo.io.typestore import ros_typestore

    a = write_synthetic_log(tmp_path / "a.bag", "bag", seconds=0.5, seed=1)
    b = write_synthetic_log(tmp_path / "b.bag", "bag", seconds=0.5, seed=2)
    with open_log(a.path) as ra, open_log(b.path) as rb:
        assert ra.typestore is rb.typestore
        got = [m.msg for m in rb.messages()]
    with AnyReader([b.path], default_typestore=ros_typestore(1)) as ref:
        want = [ref.deserialize(raw, c.msgtype) for c, _, raw in ref.messages()]
    assert len(got) == len(want) == b.n_messages
    for g, w in zip(got, want, strict=True):
        assert _same(g, w)


def _same(g, w) -> bool:
    """Field-by-field equality of two rosbags messages (arrays compared in full)."""
    import dataclasses

    if type(g).__name__ != type(w).__name__:
        return False
    if dataclasses.is_dataclass(g):
        return all(_same(getattr(g, f.name), getattr(w, f.name)) for f in dataclasses.fields(g))
    if isinstance(g, np.ndarray):
        return g.dtype == w.dtype and g.shape == w.shape and g.tobytes() == w.tobytes()
    if isinstance(g, list | tuple):
        return len(g) == len(w) and all(_same(x, y) for x, y in zip(g, w, strict=True))
    return g == w


def test_a_prepass_replaces_the_first_pass(log):
    """Given the first pass's findings (as the perception cache keeps them), a TrialLog reads no
    first pass and yields the same events and message count; TF loads when a frame needs it."""
    import json

    from assistdlo.io.trial import Prepass

    params = load_params()
    with TrialLog(log.path, params) as full:
        found = full.prepass()
        want = [(e.kind, e.source, e.t, e.stamp) for e in full.events()]
        want_n, want_T = full.messages_read, full.tf.lookup("world", "base", 100.2)
    assert found.messages > 0
    back = Prepass.from_json(json.loads(json.dumps(found.to_json())))
    assert back == found
    with TrialLog(log.path, params, prepass=back) as fast:
        assert fast.messages_read == found.messages and fast._tf is None  # nothing read yet
        assert (fast.modes, fast.meta) == (list(found.modes), found.meta)
        got = [(e.kind, e.source, e.t, e.stamp) for e in fast.events()]
        np.testing.assert_array_equal(fast.tf.lookup("world", "base", 100.2), want_T)
        assert (got, fast.messages_read) == (want, want_n)
