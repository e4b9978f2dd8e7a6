"""Decode logged messages into AssistDLO's types.

Works on messages decoded by ``rosbags`` (ROS 1 and 2), by ``mcap-ros1``
(genpy-style ``secs``/``nsecs``) and ``mcap-ros2``, and on the Foxglove
protobuf schemas, so every reader feeds the same decoders. Image encodings
follow REP 118: colour ``rgb8``/``bgr8``; depth ``16UC1`` in millimetres
(0 = invalid) or ``32FC1`` in metres (NaN or 0 = invalid);
``CompressedImage`` PNG/JPEG via :func:`cv2.imdecode` (a 16-bit PNG is depth
in millimetres).

Corrupt frames (docs/reliability.md) raise :class:`CorruptImageError`: raw
data shorter than its size, a PNG that fails its CRC, a truncated JPEG, and a
JPEG whose entropy data libjpeg reports as corrupt (its C warnings on stderr
are captured around the decode and become the message; JPEG has no checksum,
so a flip that decodes without a warning cannot be seen). :class:`CorruptFrames`
counts and skips them per topic (the summary's ``frames_corrupt``), or makes
them an error with ``strict``. :func:`check_camera_info_size` refuses a
``camera_info`` whose size differs from its images'.
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from assistdlo.errors import BagFormatError, InputError, format_choices
from assistdlo.types import Pose

__all__ = [
    "ROLE_TYPES",
    "CorruptFrames",
    "CorruptImageError",
    "TransformSample",
    "check_camera_info_size",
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
_F32_MAX = float(np.finfo(np.float32).max)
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


class CorruptImageError(BagFormatError):
    """One image message that cannot be decoded faithfully (skipped and counted by replay)."""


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
        raise CorruptImageError(f"{where}: image data of {buf.size} bytes is too short for "
                             f"{w}x{h} {encoding} with step {step}")
    rows = buf[: step * h].reshape(h, step)[:, :row]
    arr = np.ascontiguousarray(rows).view(dt).reshape((h, w, ch) if ch > 1 else (h, w))
    return arr.astype(dtype, copy=False), encoding


_STDERR_LOCK = threading.Lock()
_STDERR_SINK: list[int] = []


@contextlib.contextmanager
def _c_stderr() -> Iterator[list[str]]:
    """Capture what C code writes to file descriptor 2 (libjpeg/libpng warnings) meanwhile."""
    out: list[str] = []
    with _STDERR_LOCK:
        try:
            if not _STDERR_SINK:  # one unlinked temporary file per process, as a bare fd
                fd, name = tempfile.mkstemp(prefix="assistdlo-stderr-")
                os.unlink(name)
                _STDERR_SINK.append(fd)
            sink = _STDERR_SINK[0]
            sys.stderr.flush()
            saved = os.dup(2)
        except (OSError, ValueError, AttributeError):  # no usable fd 2: decode uncaptured
            yield out
            return
        os.dup2(sink, 2)
        try:
            yield out
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            n = os.lseek(sink, 0, os.SEEK_CUR)
            if n:
                os.lseek(sink, 0, os.SEEK_SET)
                out.append(os.read(sink, n).decode("utf-8", "replace").strip())
                os.ftruncate(sink, 0)
                os.lseek(sink, 0, os.SEEK_SET)


def _imdecode(msg: Any, where: str) -> np.ndarray:
    fmt = str(msg.format)
    with _c_stderr() as warned:
        img = cv2.imdecode(_bytes(msg.data), cv2.IMREAD_UNCHANGED)
    detail = " ".join(" ".join(warned).split())
    if img is None:
        raise CorruptImageError(f"{where}: CompressedImage (format {fmt!r}) could not be decoded"
                                + (f" ({detail})" if detail else "")
                                + "; valid formats are 'png' and 'jpeg'")
    if detail:
        raise CorruptImageError(f"{where}: CompressedImage (format {fmt!r}) is corrupt: the decoder "
                                f"reported {detail!r}")
    return img


class CorruptFrames:
    """Count and skip corrupt image messages per topic, or refuse them (``strict``).

    >>> frames = CorruptFrames()
    >>> def bad():
    ...     raise CorruptImageError("t.bag: topic '/c' at log time 1.0 s: data too short")
    >>> import warnings
    >>> with warnings.catch_warnings(record=True):
    ...     warnings.simplefilter("always")
    ...     frames.decode("/c", bad) is None
    True
    >>> frames.total, frames.by_topic
    (1, {'/c': 1})
    """

    def __init__(self, strict: bool = False) -> None:
        self.strict = bool(strict)
        self.by_topic: dict[str, int] = {}

    @property
    def total(self) -> int:
        """``frames_corrupt`` of the summary."""
        return sum(self.by_topic.values())

    def decode(self, topic: str, fn: Callable[..., Any], *args: Any) -> Any:
        """``fn(*args)``, or None (counted, with a DataWarning) when the image is corrupt."""
        try:
            return fn(*args)
        except CorruptImageError as err:
            if self.strict:
                raise CorruptImageError(f"{err} (--strict)") from err
            from assistdlo.io.audit import warn

            self.by_topic[topic] = self.by_topic.get(topic, 0) + 1
            warn(f"{err}; frame skipped")
            return None


def check_camera_info_size(info_topic: str, info_wh: tuple[int, int], image_topic: str,
                           image_hw: tuple[int, ...]) -> None:
    """Refuse a ``camera_info`` whose width x height differs from its images' (K would be off).

    Raises
    ------
    BagFormatError
        Naming both topics and sizes.
    """
    w, h = int(info_wh[0]), int(info_wh[1])
    H, W = int(image_hw[0]), int(image_hw[1])
    if (w, h) != (W, H):
        raise BagFormatError(
            f"camera_info topic {info_topic!r} is {w}x{h} but the images on {image_topic!r} are "
            f"{W}x{H}: its intrinsics K are for another resolution (rope points would be "
            "projected at the wrong scale); record the camera_info of this image stream")


def decode_color(msg: Any, msgtype: str, where: str) -> np.ndarray:
    """RGB image (H, W, 3) uint8 of an Image or CompressedImage message."""
    if msgtype.endswith("CompressedImage"):
        img = _imdecode(msg, where)
        if img.ndim == 2:
            img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        if img.dtype != np.uint8 or img.shape[2] not in (3, 4):
            raise CorruptImageError(f"{where}: compressed colour image must be 8-bit, 3 channels; "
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
            raise CorruptImageError(f"{where}: compressed depth must be a 16-bit single-channel "
                                 f"PNG (millimetres); got dtype {img.dtype} shape {img.shape}")
        arr, encoding = img, "16UC1"
    else:
        arr, encoding = _raw(msg, where, DEPTH_ENCODINGS)
    if encoding == "16UC1":
        if not 0.0 < depth_scale_m <= _F32_MAX / 65535.0:  # else float32 overflows (a RuntimeWarning)
            raise InputError(f"depth scale (sim.depth_scale_m) must be in (0, {_F32_MAX / 65535.0:.3g}] "
                             f"m per 16UC1 unit, got {depth_scale_m!r}")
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
    p, q = msg.pose.position, msg.pose.orientation
    # Pose makes its own float64 copies (and checks them): hand it the fields, not arrays
    return stamp, frame, Pose((p.x, p.y, p.z), (q.x, q.y, q.z, q.w))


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
