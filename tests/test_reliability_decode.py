"""Issue 16, frames and stamps: corrupt images, camera_info sizes, unusable stamps, missing streams."""

from __future__ import annotations

import warnings
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from assistdlo.errors import BagFormatError, InputError
from assistdlo.io.audit import DataWarning, StampAudit, audit_streams, raise_if_strict
from assistdlo.io.decode import (
    CorruptFrames,
    CorruptImageError,
    check_camera_info_size,
    decode_color,
    decode_depth,
)
from assistdlo.io.messages import MessageFactory
from assistdlo.io.readers import open_log

SAMPLES = Path(__file__).resolve().parents[1] / "data" / "samples"


def _frames(kind: str, n: int = 40) -> list[tuple[str, object]]:
    """The first ``n`` compressed frames of the sample bag whose topic has ``kind``: (msgtype, msg)."""
    out = []
    with open_log(SAMPLES / "sample_trial.bag") as r:
        for m in r.messages():
            if m.msgtype.endswith("CompressedImage") and kind in m.topic:
                out.append((m.msgtype, m.msg))
            if len(out) == n:
                break
    return out


@pytest.fixture(scope="module")
def jpegs() -> list[tuple[str, object]]:
    """Real JPEG colour frames of the sample bag."""
    return _frames("/color/")


def test_corrupt_depth_png_fails_its_crc(capfd):
    # libpng checks chunk CRCs; its "IDAT: CRC error" on stderr becomes the message
    msgtype, msg = _frames("depth", 1)[0]
    assert decode_depth(msg, msgtype, "t.bag").shape == (180, 320)
    b = bytearray(bytes(msg.data))
    b[len(b) // 2] ^= 0x10
    with pytest.raises(CorruptImageError, match=r"t.bag: CompressedImage \(format '16UC1; png"):
        decode_depth(_with_data(msg, bytes(b)), msgtype, "t.bag")
    assert "CRC" not in capfd.readouterr().err


def _with_data(msg: object, data: bytes) -> object:
    return SimpleNamespace(format=msg.format, data=np.frombuffer(data, np.uint8))


def test_corrupt_jpegs_are_refused_not_decoded_silently(jpegs, capfd):
    # case 1: a corrupt JPEG inside a bag changed the result silently (min h -0.00425 vs -0.00526)
    rng = np.random.default_rng(0)
    caught = 0
    for msgtype, msg in jpegs:
        good = bytes(msg.data)
        decode_color(msg, msgtype, "t.bag: topic '/c'")  # intact frames decode, no error
        b = bytearray(good)
        off = len(b) // 2
        b[off:off + 64] = rng.integers(0, 256, 64, dtype=np.uint8).tobytes()
        try:
            decode_color(_with_data(msg, bytes(b)), msgtype, "t.bag: topic '/c'")
        except CorruptImageError as err:
            assert str(err).startswith("t.bag: topic '/c': compressed") or \
                str(err).startswith("t.bag: topic '/c': CompressedImage (format 'rgb8; jpeg")
            caught += 1
        with pytest.raises(CorruptImageError, match="could not be decoded"):  # a cut JPEG
            decode_color(_with_data(msg, good[: len(good) * 2 // 3]), msgtype, "t.bag: topic '/c'")
    # JPEG has no checksum: libjpeg's warnings are the only signal. 27 of these 40 garbled frames
    # (measured with OpenCV 5.1's libjpeg-turbo); cv2.imdecode alone reported none of them
    assert caught >= 25, caught
    assert "Corrupt JPEG" not in capfd.readouterr().err  # the C warnings became our messages


def test_corrupt_frames_are_counted_and_skipped_or_strict(jpegs):
    msgtype, msg = jpegs[0]
    bad = _with_data(msg, bytes(msg.data)[:500])
    frames = CorruptFrames()
    with pytest.warns(DataWarning, match=r"could not be decoded.*frame skipped"):
        assert frames.decode("/c", decode_color, bad, msgtype, "t.bag") is None
    assert frames.decode("/c", decode_color, msg, msgtype, "t.bag").shape == (180, 320, 3)
    assert (frames.total, frames.by_topic) == (1, {"/c": 1})
    with pytest.raises(CorruptImageError, match=r"\(--strict\)"):
        CorruptFrames(strict=True).decode("/c", decode_color, bad, msgtype, "t.bag")


def test_short_raw_image_is_a_corrupt_frame():
    f = MessageFactory(1)
    img = f.image(0.0, "cam", np.zeros((4, 6), np.uint16), "16UC1")
    short = SimpleNamespace(**{k: getattr(img, k) for k in ("encoding", "height", "width", "step",
                                                             "is_bigendian")}, data=bytes(10))
    with pytest.raises(CorruptImageError, match="too short for 6x4 16UC1"):
        decode_depth(short, "sensor_msgs/msg/Image", "t.bag")


def test_depth_scale_out_of_float32_range_is_an_error_not_a_warning():
    # case 5: `--depth-scale 1e300` leaked a RuntimeWarning (float32 overflow)
    f = MessageFactory(1)
    img = f.image(0.0, "cam", np.full((2, 3), 1000, np.uint16), "16UC1")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(InputError, match=r"sim\.depth_scale_m.*got 1e\+300"):
            decode_depth(img, "sensor_msgs/msg/Image", "t.bag", 1e300)
        assert decode_depth(img, "sensor_msgs/msg/Image", "t.bag", 0.001)[0, 0] == np.float32(1.0)


def test_camera_info_must_match_the_image_size():
    # case 1: 640x360 images with a 320x180 camera_info doubled the rope point count
    with pytest.raises(BagFormatError, match=r"camera_info topic '/cam/info' is 320x180 but the images "
                                             r"on '/cam/image' are 640x360"):
        check_camera_info_size("/cam/info", (320, 180), "/cam/image", (360, 640, 3))
    check_camera_info_size("/cam/info", (640, 360), "/cam/image", (360, 640))


def test_zero_and_far_stamps_fall_back_to_receive_time():
    # case 1: VR header stamps all 0 (0 s engaged, yet 4 QP corrections); stamps at 2^31 s
    audit = StampAudit(log_range_s=(1000.0, 1010.0), max_offset_s=5.0)
    used_zero = [audit.stamp("/vr/left/pose", 0.0, 1000.0 + 0.01 * k) for k in range(100)]
    used_far = [audit.stamp("/vr/right/pose", 2.0**31, 1000.0 + 0.01 * k) for k in range(100)]
    good = [audit.stamp("/franka_left/ee_pose", 1000.0 + 0.01 * k - 0.002, 1000.0 + 0.01 * k)
            for k in range(100)]
    assert used_zero == used_far == [1000.0 + 0.01 * k for k in range(100)]  # the receive times
    assert good[0] == pytest.approx(999.998)  # usable stamps are kept
    rep = audit.report()
    assert rep["/vr/left/pose"] == {"messages": 100, "zero": 100, "non_finite": 0, "out_of_range": 0,
                                    "non_monotonic": 0, "fallback": 100}
    assert rep["/vr/right/pose"]["out_of_range"] == 100 and rep["/franka_left/ee_pose"]["fallback"] == 0
    problems = audit.problems()
    assert problems == ["topic '/vr/left/pose': 100 zero header stamps of 100; the receive time was "
                        "used for 100",
                        "topic '/vr/right/pose': 100 out-of-range header stamps of 100; the receive "
                        "time was used for 100"]
    back = StampAudit(max_offset_s=1.0)
    for t in (5.0, 5.1, 5.05, 5.2):
        back.stamp("/h", t, t)
    assert back.report()["/h"]["non_monotonic"] == 1 and back.report()["/h"]["fallback"] == 0
    assert StampAudit().stamp("/h", float("nan"), 3.0) == 3.0


def test_missing_or_empty_streams_warn_or_fail_strict():
    # case 1: no depth topic: 81 of 81 observations empty and SA-CBF never engaged, without a word
    issues = audit_streams({"left depth": "/l/depth", "left camera_info": "/l/info",
                            "left human pose": "/vr/left/pose"},
                           {"/l/info": 0, "/vr/left/pose": 400})
    assert [str(i) for i in issues] == ["expected left depth stream '/l/depth' is missing from the log",
                                        "expected left camera_info stream '/l/info' has no message"]
    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        raise_if_strict(issues, strict=False, where="t.bag")
    assert [(w.category, str(w.message)) for w in got] == [
        (DataWarning, "t.bag: expected left depth stream '/l/depth' is missing from the log"),
        (DataWarning, "t.bag: expected left camera_info stream '/l/info' has no message")]
    with pytest.raises(BagFormatError, match=r"t.bag: expected left depth .*; expected left camera_info"
                                             r".* \(--strict\)"):
        raise_if_strict(issues, strict=True, where="t.bag")
    assert raise_if_strict([], strict=True, where="t.bag") == []


def test_tiny_coarse_voxel_is_a_config_error(tmp_path, capsys):
    # case 5: `[perception] voxel_coarse_m = 1e-12` ended in an Open3D RuntimeError
    from assistdlo.cli import main

    toml = tmp_path / "p.toml"
    toml.write_text("[perception]\nvoxel_coarse_m = 1e-12\n")
    assert main(["replay", str(SAMPLES / "sample_trial.bag"), "--params", str(toml),
                 "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "voxel_coarse_m must be >= 0.001 m, got 1e-12" in err and err.count("\n") == 1
