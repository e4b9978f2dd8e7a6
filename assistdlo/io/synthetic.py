"""A small, seeded synthetic log with every message kind replay reads.

Used by the tests (each reader runs on it) and the docs; the realistic sample
trial with rendered rope images is :mod:`assistdlo.sim.recorder`. The log has
one wrist camera moving along x (TF at 30 Hz), a static ``world -> base``
transform, colour images in a chosen encoding, depth in ``16UC1`` or
``32FC1``, camera info, human and robot poses, gripper bools, mode and trial
events, and perception-done headers.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from assistdlo.io.messages import MessageFactory, to_ns
from assistdlo.io.topics import TopicMap, default_topic_map
from assistdlo.io.writers import open_writer, ros_version_of
from assistdlo.types import Pose

__all__ = ["SyntheticLog", "write_synthetic_log"]


@dataclass(frozen=True)
class SyntheticLog:
    """What was written, for the tests to compare against."""

    path: Path
    fmt: str
    n_messages: int
    topics: dict[str, str]  # topic -> msgtype
    color: dict[float, np.ndarray]  # image stamp -> rgb (H, W, 3)
    depth_mm: dict[float, np.ndarray]  # image stamp -> (H, W) uint16
    K: np.ndarray  # (3, 3)
    camera_x_m_per_s: float  # camera moves along world x at this speed from x = 0


def write_synthetic_log(path: str | Path, fmt: str = "bag", *, seconds: float = 1.0,
                        seed: int = 0, color_encoding: str = "rgb8", depth_encoding: str = "16UC1",
                        width: int = 32, height: int = 24, topic_map: TopicMap | None = None,
                        reverse_pose_stamps: bool = False, smooth: bool = False,
                        human_frame: str | None = None) -> SyntheticLog:
    """Write a seeded synthetic log to ``path`` in ``fmt`` (see ``WRITER_FORMATS``).

    Parameters
    ----------
    color_encoding : {'rgb8', 'bgr8', 'png', 'jpeg', 'mono8'}
        'png'/'jpeg' write ``CompressedImage``; 'mono8' is an unsupported
        encoding for the bad-input tests.
    depth_encoding : {'16UC1', '32FC1'}
    reverse_pose_stamps : bool
        Make the human pose header stamps run backwards (bad-input tests).
    smooth : bool
        Colour images are smooth ramps (for lossy JPEG) instead of noise.
    human_frame : str, optional
        Frame of the human poses (default the world frame; ``"base"`` sits 0.5 m above it).
    """
    rng = np.random.default_rng(seed)
    tm = topic_map or default_topic_map()
    mf = MessageFactory(ros_version_of(fmt))
    cam = tm.cameras["left"]
    arm = tm.arms["left"]
    K = np.array([[30.0, 0.0, width / 2], [0.0, 30.0, height / 2], [0.0, 0.0, 1.0]])
    speed = 0.1
    t0 = 100.0  # bag time of the first message, seconds
    rec: list[tuple[float, int, str, str, object]] = []  # (t, order, topic, type, msg)

    def add(t: float, topic: str, msgtype: str, msg: object) -> None:
        rec.append((t, len(rec), topic, msgtype, msg))

    T_base = np.eye(4)
    T_base[:3, 3] = [0.0, 0.0, 0.5]
    add(t0, tm.tf_static, "tf2_msgs/msg/TFMessage",
        mf.tf_message([mf.transform_stamped(t0, tm.world_frame, "base", T_base)]))
    add(t0, tm.mode, "std_msgs/msg/String", mf.string("pt"))
    add(t0, tm.events, "std_msgs/msg/String", mf.string("start"))
    n_tf = round(seconds * 30) + 1
    for i in range(n_tf):
        t = t0 + i / 30
        T = np.eye(4)
        T[:3, 3] = [speed * (t - t0), 0.0, 0.0]
        add(t, tm.tf, "tf2_msgs/msg/TFMessage",
            mf.tf_message([mf.transform_stamped(t, "base", cam.frame, T)]))
    color: dict[float, np.ndarray] = {}
    depth: dict[float, np.ndarray] = {}
    n_img = round(seconds * 10)
    for i in range(n_img):
        t = t0 + 0.05 + i / 10
        rgb = rng.integers(0, 256, size=(height, width, 3), dtype=np.uint8)
        if smooth:
            v, u = np.mgrid[0:height, 0:width]
            rgb = np.stack([u * 255 // max(width - 1, 1), v * 255 // max(height - 1, 1),
                            np.full_like(u, 40 + 20 * i)], axis=-1).astype(np.uint8)
        d_mm = rng.integers(300, 900, size=(height, width)).astype(np.uint16)
        d_mm[0, 0] = 0
        color[round(t, 6)] = rgb
        depth[round(t, 6)] = d_mm
        if color_encoding in ("png", "jpeg"):
            cmsg, ctype = mf.compressed_image(t, cam.frame, rgb, color_encoding), \
                "sensor_msgs/msg/CompressedImage"
        elif color_encoding == "bgr8":
            cmsg, ctype = mf.image(t, cam.frame, rgb[..., ::-1], "bgr8"), "sensor_msgs/msg/Image"
        elif color_encoding == "mono8":
            cmsg, ctype = mf.image(t, cam.frame, rgb[..., 0], "mono8"), "sensor_msgs/msg/Image"
        else:
            cmsg, ctype = mf.image(t, cam.frame, rgb, "rgb8"), "sensor_msgs/msg/Image"
        if depth_encoding == "32FC1":
            dmsg = mf.image(t, cam.frame, np.where(d_mm == 0, np.nan, d_mm * 1e-3), "32FC1")
        else:
            dmsg = mf.image(t, cam.frame, d_mm, "16UC1")
        add(t, cam.color, ctype, cmsg)
        add(t, cam.depth, "sensor_msgs/msg/Image", dmsg)
        add(t, cam.info, "sensor_msgs/msg/CameraInfo", mf.camera_info(t, cam.frame, K, width, height))
        add(t + 0.02, tm.perception_done, "std_msgs/msg/Header", mf.header_msg(t, "left"))
    n_pose = round(seconds * 90)
    for i in range(n_pose):
        t = t0 + i / 90
        stamp = t0 + (n_pose - i) / 90 if reverse_pose_stamps else t
        p = Pose(np.array([0.4 + 0.05 * (t - t0), 0.1, 0.3]))
        add(t, arm.human_pose, "geometry_msgs/msg/PoseStamped",
            mf.pose_stamped(stamp, human_frame or tm.world_frame, p))
        add(t, arm.robot_pose, "geometry_msgs/msg/PoseStamped", mf.pose_stamped(t, tm.world_frame, p))
    add(t0 + seconds / 2, arm.gripper_cmd, "std_msgs/msg/Bool", mf.bool(True))
    add(t0 + seconds / 2 + 0.1, arm.gripper_state, "std_msgs/msg/Bool", mf.bool(True))
    add(t0 + seconds, tm.events, "std_msgs/msg/String", mf.string("success"))
    rec.sort(key=lambda r: (r[0], r[1]))
    topics: dict[str, str] = {}
    with open_writer(path, fmt) as w:
        for t, _, topic, msgtype, msg in rec:
            w.write(topic, msgtype, to_ns(t), msg)
            topics[topic] = msgtype
    return SyntheticLog(Path(path), fmt, len(rec), topics, color, depth, K, speed)
