"""Build ROS messages (rosbags dataclasses) for either ROS version.

The recorder and the tests create messages through these helpers so the same
code writes ROS 1 bags (``seq`` in headers, ``K`` in CameraInfo) and ROS 2
bags (``k``). Times are float seconds, converted to ``sec``/``nanosec``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import cv2
import numpy as np

from assistdlo.errors import InputError, format_choices
from assistdlo.io.typestore import ros_typestore
from assistdlo.types import Pose

__all__ = ["MessageFactory"]

_IMAGE_ENCODINGS = {"rgb8": (np.uint8, 3), "bgr8": (np.uint8, 3), "16UC1": (np.uint16, 1),
                    "32FC1": (np.float32, 1), "mono8": (np.uint8, 1)}


def to_ns(t_s: float) -> int:
    """Float seconds -> integer nanoseconds (rounded)."""
    return round(t_s * 1e9)


class MessageFactory:
    """Creates messages of one ROS version's type store.

    Parameters
    ----------
    ros_version : {1, 2}
    """

    def __init__(self, ros_version: int = 1) -> None:
        if ros_version not in (1, 2):
            raise InputError(f"ros_version must be 1 or 2, got {ros_version!r}")
        self.ros_version = ros_version
        self.store = ros_typestore(ros_version)
        self.T = self.store.types
        self._seq = 0
        # the classes of the messages a recorder builds at the control rate (looked up once)
        T = self.T
        self._Time, self._Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
        self._Point, self._Quaternion = T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"]
        self._Pose, self._PoseStamped = T["geometry_msgs/msg/Pose"], T["geometry_msgs/msg/PoseStamped"]

    # ---------------------------------------------------------------- primitives
    def time(self, t_s: float) -> Any:
        sec, nsec = divmod(to_ns(t_s), 1_000_000_000)
        return self._Time(sec=sec, nanosec=nsec)

    def header(self, t_s: float, frame_id: str) -> Any:
        if self.ros_version == 1:
            self._seq += 1
            return self._Header(seq=self._seq, stamp=self.time(t_s), frame_id=frame_id)
        return self._Header(stamp=self.time(t_s), frame_id=frame_id)

    def _field(self, msgtype: str, name: str) -> str:
        names = {f.name for f in dataclasses.fields(self.T[msgtype])}
        return name.upper() if name.upper() in names else name

    # ---------------------------------------------------------------- messages
    def image(self, t_s: float, frame_id: str, array: np.ndarray, encoding: str) -> Any:
        """``sensor_msgs/Image`` from an (H, W[, C]) array in ``encoding``."""
        if encoding not in _IMAGE_ENCODINGS:
            raise InputError(f"encoding must be {format_choices(_IMAGE_ENCODINGS)}, got {encoding!r}")
        dtype, channels = _IMAGE_ENCODINGS[encoding]
        arr = np.ascontiguousarray(array, dtype=dtype)
        h, w = arr.shape[:2]
        data = np.frombuffer(arr.tobytes(), dtype=np.uint8)
        return self.T["sensor_msgs/msg/Image"](
            header=self.header(t_s, frame_id), height=h, width=w, encoding=encoding,
            is_bigendian=0, step=w * channels * arr.itemsize, data=data,
        )

    def compressed_image(self, t_s: float, frame_id: str, rgb: np.ndarray, fmt: str = "png",
                         jpeg_quality: int = 90) -> Any:
        """``sensor_msgs/CompressedImage`` of an RGB image, PNG (lossless) or JPEG."""
        if fmt not in ("png", "jpeg"):
            raise InputError(f"fmt must be 'png' or 'jpeg', got {fmt!r}")
        bgr = cv2.cvtColor(np.ascontiguousarray(rgb, dtype=np.uint8), cv2.COLOR_RGB2BGR)
        ext, opts = (".png", [cv2.IMWRITE_PNG_COMPRESSION, 3]) if fmt == "png" else (
            ".jpg", [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
        ok, buf = cv2.imencode(ext, bgr, opts)
        if not ok:  # pragma: no cover - OpenCV failure
            raise InputError(f"cv2.imencode failed for format {fmt!r}")
        return self.T["sensor_msgs/msg/CompressedImage"](
            header=self.header(t_s, frame_id), format=f"rgb8; {fmt} compressed bgr8",
            data=np.asarray(buf, dtype=np.uint8).ravel(),
        )

    def compressed_depth(self, t_s: float, frame_id: str, depth_mm: np.ndarray) -> Any:
        """``sensor_msgs/CompressedImage`` of 16UC1 millimetre depth as a 16-bit PNG.

        This is what ``compressed_image_transport`` publishes for 16-bit images
        (format ``"16UC1; png compressed"``) on ``<topic>/compressed``.
        """
        ok, buf = cv2.imencode(".png", np.ascontiguousarray(depth_mm, dtype=np.uint16),
                               [cv2.IMWRITE_PNG_COMPRESSION, 3])
        if not ok:  # pragma: no cover - OpenCV failure
            raise InputError("cv2.imencode failed for 16-bit PNG depth")
        return self.T["sensor_msgs/msg/CompressedImage"](
            header=self.header(t_s, frame_id), format="16UC1; png compressed",
            data=np.asarray(buf, dtype=np.uint8).ravel(),
        )

    def camera_info(self, t_s: float, frame_id: str, K: np.ndarray, width: int, height: int) -> Any:
        """``sensor_msgs/CameraInfo`` of an undistorted pinhole camera."""
        K = np.asarray(K, dtype=np.float64)
        P = np.zeros((3, 4))
        P[:, :3] = K
        mt = "sensor_msgs/msg/CameraInfo"
        roi = self.T["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        kw = {
            "header": self.header(t_s, frame_id), "height": int(height), "width": int(width),
            "distortion_model": "plumb_bob", self._field(mt, "d"): np.zeros(5),
            self._field(mt, "k"): K.ravel().copy(), self._field(mt, "r"): np.eye(3).ravel(),
            self._field(mt, "p"): P.ravel(), "binning_x": 0, "binning_y": 0, "roi": roi,
        }
        return self.T[mt](**kw)

    def _point(self, p: np.ndarray, kind: str = "Point") -> Any:
        return self.T[f"geometry_msgs/msg/{kind}"](x=float(p[0]), y=float(p[1]), z=float(p[2]))

    def _quat(self, q: np.ndarray) -> Any:
        return self.T["geometry_msgs/msg/Quaternion"](
            x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))

    def pose_stamped(self, t_s: float, frame_id: str, pose: Pose) -> Any:
        """``geometry_msgs/PoseStamped``."""
        # Python floats from tolist(), as float(v) per element (recorded at the control rate, per arm)
        x, y, z = pose.position.tolist()
        qx, qy, qz, qw = pose.quaternion.tolist()
        return self._PoseStamped(
            header=self.header(t_s, frame_id),
            pose=self._Pose(position=self._Point(x=x, y=y, z=z),
                            orientation=self._Quaternion(x=qx, y=qy, z=qz, w=qw)),
        )

    def transform_stamped(self, t_s: float, parent: str, child: str, T: np.ndarray) -> Any:
        """``geometry_msgs/TransformStamped`` of the 4x4 ``T_parent_child``."""
        pose = Pose.from_matrix(T)
        return self.T["geometry_msgs/msg/TransformStamped"](
            header=self.header(t_s, parent), child_frame_id=child,
            transform=self.T["geometry_msgs/msg/Transform"](
                translation=self._point(pose.position, "Vector3"),
                rotation=self._quat(pose.quaternion)),
        )

    def tf_message(self, transforms: list[Any]) -> Any:
        """``tf2_msgs/TFMessage`` of TransformStamped messages."""
        return self.T["tf2_msgs/msg/TFMessage"](transforms=list(transforms))

    def bool(self, value: bool) -> Any:
        return self.T["std_msgs/msg/Bool"](data=bool(value))

    def string(self, value: str) -> Any:
        return self.T["std_msgs/msg/String"](data=str(value))

    def header_msg(self, t_s: float, frame_id: str) -> Any:
        """A bare ``std_msgs/Header`` (e.g. ``/assistdlo/perception_done``)."""
        return self.header(t_s, frame_id)
