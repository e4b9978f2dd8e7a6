"""Decode logged messages into AssistDLO's types.

Works on messages decoded by ``rosbags`` (ROS 1 and 2), by ``mcap-ros1``
(genpy-style ``secs``/``nsecs``) and ``mcap-ros2``, and on the Foxglove
protobuf schemas, so every reader feeds the same decoders. Image encodings
follow REP 118: colour ``rgb8``/``bgr8``; depth ``16UC1`` in millimetres
(0 = invalid) or ``32FC1`` in metres (NaN or 0 = invalid);
``CompressedImage`` PNG/JPEG via :func:`cv2.imdecode` (a 16-bit PNG is depth
in millimetres).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from assistdlo.errors import BagFormatError, format_choices
from assistdlo.types import Pose

__all__ = [
    "ROLE_TYPES",
    "TransformSample",
    "check_type",
    "decode_bool",
    "decode_camera_info",
    "decode_color",
    "decode_depth",
    "decode_header",
    "decode_pose_stamped",
    "decode_string",
    "decode_tf",
    "stamp_s",
]

COLOR_ENCODINGS = ("rgb8", "bgr8")
DEPTH_ENCODINGS = ("16UC1", "32FC1")

#: role -> message types accepted for it
ROLE_TYPES: dict[str, tuple[str, ...]] = {
    "image": ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage", "foxglove.RawImage",
              "foxglove.CompressedImage"),
    "camera_info": ("sensor_msgs/msg/CameraInfo", "foxglove.CameraCalibration"),
    "pose": ("geometry_msgs/msg/PoseStamped", "foxglove.PoseInFrame"),
    "bool": ("std_msgs/msg/Bool",),
    "string": ("std_msgs/msg/String",),
    "header": ("std_msgs/msg/Header",),
    "tf": ("tf2_msgs/msg/TFMessage", "foxglove.FrameTransforms"),
}


def check_type(where: str, topic: str, msgtype: str, role: str) -> None:
    """Raise :class:`BagFormatError` unless ``msgtype`` is valid for ``role``."""
    valid = ROLE_TYPES[role]
    if msgtype not in valid:
        raise BagFormatError(f"{where}: topic {topic!r} has unsupported message type "
                             f"{msgtype!r}; expected {format_choices(valid)}")


def _get(obj: Any, *names: str) -> Any:
    for name in names:
        if hasattr(obj, name):
            return getattr(obj, name)
    raise BagFormatError(f"message {type(obj).__name__} has none of the fields {names}")


def stamp_s(stamp: Any) -> float:
    """Seconds of a ROS 1/2 ``time`` or protobuf ``Timestamp``."""
    if hasattr(stamp, "nanosec"):
        return stamp.sec + stamp.nanosec * 1e-9
    if hasattr(stamp, "nsecs"):
        return stamp.secs + stamp.nsecs * 1e-9
    return stamp.seconds + stamp.nanos * 1e-9


def decode_header(msg: Any) -> tuple[float, str]:
    """(stamp seconds, frame_id) of a ``std_msgs/Header`` (or a message's header)."""
    h = getattr(msg, "header", msg)
    if hasattr(h, "stamp"):
        return stamp_s(h.stamp), str(h.frame_id)
    return stamp_s(h.timestamp), str(h.frame_id)


def _bytes(data: Any) -> np.ndarray:
    if isinstance(data, np.ndarray):
        return data.view(np.uint8).ravel()
    return np.frombuffer(bytes(data), dtype=np.uint8)


def _raw(msg: Any, where: str, valid: tuple[str, ...]) -> tuple[np.ndarray, str]:
    encoding = str(msg.encoding)
    if encoding not in valid:
        raise BagFormatError(f"{where}: unsupported image encoding {encoding!r}; valid "
                             f"encodings are {format_choices(valid)}")
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    dtype, ch = {"rgb8": (np.uint8, 3), "bgr8": (np.uint8, 3), "16UC1": (np.uint16, 1),
                 "32FC1": (np.float32, 1)}[encoding]
    big = bool(getattr(msg, "is_bigendian", 0))
    dt = np.dtype(dtype).newbyteorder(">" if big else "<")
    buf = _bytes(msg.data)
    row = w * ch * dt.itemsize
    if step < row or buf.size < step * h:
        raise BagFormatError(f"{where}: image data of {buf.size} bytes is too short for "
                             f"{w}x{h} {encoding} with step {step}")
    rows = buf[: step * h].reshape(h, step)[:, :row]
    arr = np.ascontiguousarray(rows).view(dt).reshape((h, w, ch) if ch > 1 else (h, w))
    return arr.astype(dtype, copy=False), encoding


def _imdecode(msg: Any, where: str) -> np.ndarray:
    img = cv2.imdecode(_bytes(msg.data), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise BagFormatError(f"{where}: CompressedImage (format {str(msg.format)!r}) could not "
                             f"be decoded; valid formats are 'png' and 'jpeg'")
    return img


def decode_color(msg: Any, msgtype: str, where: str) -> np.ndarray:
    """RGB image (H, W, 3) uint8 of an Image or CompressedImage message."""
    if msgtype.endswith("CompressedImage"):
        img = _imdecode(msg, where)
        if img.ndim == 2:
            img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        if img.dtype != np.uint8 or img.shape[2] not in (3, 4):
            raise BagFormatError(f"{where}: compressed colour image must be 8-bit, 3 channels; "
                                 f"got dtype {img.dtype} shape {img.shape}")
        code = cv2.COLOR_BGRA2RGB if img.shape[2] == 4 else cv2.COLOR_BGR2RGB
        return cv2.cvtColor(img, code)
    arr, encoding = _raw(msg, where, COLOR_ENCODINGS)
    return arr[..., ::-1].copy() if encoding == "bgr8" else arr


def decode_depth(msg: Any, msgtype: str, where: str, depth_scale_m: float = 0.001) -> np.ndarray:
    """Depth (H, W) float32 metres, NaN where invalid.

    ``16UC1`` (and 16-bit PNG) values are multiplied by ``depth_scale_m``
    (REP 118: millimetres); 0 means invalid.
    """
    if msgtype.endswith("CompressedImage"):
        img = _imdecode(msg, where)
        if img.dtype != np.uint16 or img.ndim != 2:
            raise BagFormatError(f"{where}: compressed depth must be a 16-bit single-channel "
                                 f"PNG (millimetres); got dtype {img.dtype} shape {img.shape}")
        arr, encoding = img, "16UC1"
    else:
        arr, encoding = _raw(msg, where, DEPTH_ENCODINGS)
    if encoding == "16UC1":
        depth = arr.astype(np.float32) * np.float32(depth_scale_m)
        depth[arr == 0] = np.nan
    else:
        depth = arr.astype(np.float32, copy=True)
        depth[~np.isfinite(depth) | (depth <= 0)] = np.nan
    return depth


def decode_camera_info(msg: Any, msgtype: str) -> tuple[np.ndarray, int, int, str]:
    """(K (3, 3), width, height, frame_id); ROS 1 names ``K``, ROS 2 ``k``."""
    K = np.asarray(list(_get(msg, "K", "k")), dtype=np.float64)
    if K.size != 9 or not np.all(np.isfinite(K)):
        raise BagFormatError(f"camera info K must have 9 finite values, got {K.tolist()}")
    _, frame = decode_header(msg)
    return K.reshape(3, 3), int(msg.width), int(msg.height), frame


def _vec(v: Any) -> np.ndarray:
    return np.array([v.x, v.y, v.z], dtype=np.float64)


def _quat(q: Any) -> np.ndarray:
    return np.array([q.x, q.y, q.z, q.w], dtype=np.float64)


def decode_pose_stamped(msg: Any, msgtype: str) -> tuple[float, str, Pose]:
    """(stamp seconds, frame_id, Pose) of a PoseStamped or foxglove PoseInFrame."""
    stamp, frame = decode_header(msg)
    return stamp, frame, Pose(_vec(msg.pose.position), _quat(msg.pose.orientation))


def decode_bool(msg: Any) -> bool:
    return bool(msg.data)


def decode_string(msg: Any) -> str:
    return str(msg.data)


@dataclass(frozen=True)
class TransformSample:
    """One transform ``T_parent_child`` at ``stamp``."""

    stamp: float
    parent: str
    child: str
    translation: np.ndarray  # (3,) metres
    quaternion: np.ndarray  # (4,) xyzw


def decode_tf(msg: Any, msgtype: str) -> list[TransformSample]:
    """Transforms of a ``tf2_msgs/TFMessage`` or ``foxglove.FrameTransforms``."""
    out = []
    for tr in msg.transforms:
        if msgtype == "foxglove.FrameTransforms":
            out.append(TransformSample(stamp_s(tr.timestamp), tr.parent_frame_id,
                                       tr.child_frame_id, _vec(tr.translation), _quat(tr.rotation)))
        else:
            stamp, parent = decode_header(tr)
            out.append(TransformSample(stamp, parent, str(tr.child_frame_id),
                                       _vec(tr.transform.translation), _quat(tr.transform.rotation)))
    return out
