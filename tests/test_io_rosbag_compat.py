"""The sample bag is a real ROS 1 bag: Debian's rosbag (the reference reader) reads it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from conftest import require_or_skip

from assistdlo.io.trial import TrialLog
from assistdlo.params import load_params

BAG = Path(__file__).resolve().parents[1] / "data" / "samples" / "sample_trial.bag"


def test_debian_rosbag_reads_the_sample():
    rosbag = require_or_skip("rosbag", "ASSISTDLO_REQUIRE_ROS", "Debian python3-rosbag reads ROS 1 bags")
    import cv2

    with rosbag.Bag(str(BAG)) as bag:
        info = bag.get_type_and_topic_info().topics
        assert info["/tf"].msg_type == "tf2_msgs/TFMessage"
        assert info["/left_camera/aligned_depth_to_color/image_raw/compressed"].msg_type == \
            "sensor_msgs/CompressedImage"
        assert info["/vr/left/pose"].frequency is None or info["/vr/left/pose"].frequency > 80
        n = sum(1 for _ in bag.read_messages())
        assert n == bag.get_message_count()
        _, depth, _ = next(bag.read_messages(topics=["/left_camera/aligned_depth_to_color/image_raw/compressed"]))
        _, info_msg, _ = next(bag.read_messages(topics=["/left_camera/color/camera_info"]))
    mm = cv2.imdecode(np.frombuffer(depth.data, np.uint8), cv2.IMREAD_UNCHANGED)
    with TrialLog(BAG, load_params()) as log:
        frame = next(e.value for e in log.events() if e.kind == "frame" and e.source == "left")
    stamp = depth.header.stamp.to_sec()
    assert abs(stamp - frame.stamp) < 1e-6
    assert mm.dtype == np.uint16
    np.testing.assert_allclose(np.nan_to_num(frame.depth_m), mm * 1e-3, rtol=1e-6)
    np.testing.assert_allclose(np.reshape(info_msg.K, (3, 3)), frame.K)
