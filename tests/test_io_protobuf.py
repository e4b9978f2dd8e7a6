"""A trial logged with the Foxglove SDK (protobuf MCAP) reads through the same decoders."""

from __future__ import annotations

import numpy as np

from assistdlo.io.trial import TrialLog
from assistdlo.params import load_params
from assistdlo.replay.run import replay_trial


def _write(path, rgb, depth_mm, K):
    import foxglove
    from foxglove import channels
    from foxglove.messages import (
        CameraCalibration,
        FrameTransform,
        FrameTransforms,
        Pose,
        PoseInFrame,
        Quaternion,
        RawImage,
        Timestamp,
        Vector3,
    )

    ctx = foxglove.Context()
    writer = foxglove.open_mcap(path, context=ctx)
    color = channels.RawImageChannel("/left_camera/color/image_raw", context=ctx)
    depth = channels.RawImageChannel("/left_camera/aligned_depth_to_color/image_raw", context=ctx)
    info = channels.CameraCalibrationChannel("/left_camera/color/camera_info", context=ctx)
    tf = channels.FrameTransformsChannel("/tf", context=ctx)
    human = channels.PoseInFrameChannel("/vr/left/pose", context=ctx)
    frame = "left_camera_color_optical_frame"
    h, w = depth_mm.shape
    for i in range(11):  # TF at 10 Hz from t = 5 s, camera moving along y at 0.2 m/s
        t = 5.0 + i * 0.1
        ts = Timestamp(int(t), round((t % 1) * 1e9))
        tf.log(FrameTransforms(transforms=[FrameTransform(
            timestamp=ts, parent_frame_id="world", child_frame_id=frame,
            translation=Vector3(x=0.0, y=0.2 * (t - 5.0), z=0.4), rotation=Quaternion(x=1.0, y=0.0, z=0.0, w=0.0))]),
            log_time=round(t * 1e9))
        human.log(PoseInFrame(timestamp=ts, frame_id="world", pose=Pose(
            position=Vector3(x=0.4, y=0.0, z=0.3), orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))),
            log_time=round(t * 1e9))
    t = 5.25
    ts = Timestamp(5, 250_000_000)
    color.log(RawImage(timestamp=ts, frame_id=frame, width=w, height=h, encoding="bgr8", step=3 * w,
                       data=rgb[..., ::-1].tobytes()), log_time=round(t * 1e9))
    depth.log(RawImage(timestamp=ts, frame_id=frame, width=w, height=h, encoding="16UC1", step=2 * w,
                       data=depth_mm.astype("<u2").tobytes()), log_time=round(t * 1e9))
    info.log(CameraCalibration(timestamp=ts, frame_id=frame, width=w, height=h, K=K.ravel().tolist()),
             log_time=round(t * 1e9))
    writer.close()


def test_foxglove_protobuf_trial(tmp_path):
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (12, 16, 3), dtype=np.uint8)
    depth_mm = rng.integers(200, 800, (12, 16)).astype(np.uint16)
    K = np.array([[20.0, 0, 8], [0, 20.0, 6], [0, 0, 1]])
    path = tmp_path / "fox.mcap"
    _write(path, rgb, depth_mm, K)
    with TrialLog(path, load_params()) as log:
        assert log.topics["/left_camera/color/image_raw"] == "foxglove.RawImage"
        events = list(log.events())
    frame = next(e.value for e in events if e.kind == "frame")
    np.testing.assert_array_equal(frame.rgb, rgb)
    np.testing.assert_allclose(frame.depth_m, depth_mm * 1e-3, rtol=1e-6)
    np.testing.assert_allclose(frame.K, K)
    # halfway between the TF samples at 5.2 and 5.3 s: y = 0.2 * 0.25 = 0.05 m
    np.testing.assert_allclose(frame.T_world_camera[:3, 3], [0.0, 0.05, 0.4], atol=1e-9)
    np.testing.assert_allclose(frame.T_world_camera[:3, :3], np.diag([1.0, -1.0, -1.0]), atol=1e-12)
    assert sum(e.kind == "human" for e in events) == 11
    s = replay_trial(path, tmp_path / "out", mode="pt")
    assert s["commands"] == {"left": 11} and s["outcome"] == "no_start"
