"""A logged trial as a stream of typed events in log-time order.

:class:`TrialLog` opens one or several logs of one trial (e.g. a camera bag
and a robot bag), checks their topics against the :class:`TopicMap`, loads TF,
camera info and mode messages in a first pass (a replay from the perception
cache gives its :class:`Prepass` instead), then yields :class:`Event`
objects merged on ``(log time, bag index, sequence)``:

=====================  ============  ==============================================
kind                   source        value
=====================  ============  ==============================================
``frame``              camera        :class:`~assistdlo.types.CameraFrame` (colour +
                                     aligned depth of one stamp, K, T_world_camera)
``human``              arm           :class:`~assistdlo.types.Pose` (VR input)
``robot``              arm           :class:`~assistdlo.types.Pose` (end effector)
``gripper_cmd``        arm           bool
``gripper_state``      arm           bool
``mode``               ''            str, lower case (``pt``, ``sa-cbf``, ...)
``trial``              ''            str (``start``, ``success``, ``failure``, ``safety_stop``)
``perception_done``    camera        float, the stamp of the frame whose result became available
=====================  ============  ==============================================

Trial metadata (participant, expertise, rope, mode, trial, order, free extra
keys) comes from ``/trial/meta`` (``std_msgs/String``, a JSON object; later
messages update earlier ones), loaded in the first pass as :attr:`TrialLog.meta`,
and from a manifest CSV (:class:`Manifest`, one row per log), which wins.

Colour and depth topics may be image_transport's ``<topic>/compressed``
(``sensor_msgs/CompressedImage``: JPEG/PNG colour, 16-bit PNG depth in mm, as
``compressed_image_transport`` writes them) when ``<topic>`` itself is absent.
Header stamps on image and pose topics go through a
:class:`~assistdlo.io.audit.StampAudit`: zero, non-monotonic and far-off stamps
are counted per topic (:attr:`TrialLog.stamps`), and an unusable stamp is
replaced by the receive (log) time, with a warning. Corrupt image messages are
counted and skipped (:attr:`TrialLog.corrupt`); a ``camera_info`` whose size
differs from its images' is an error; ``strict`` makes every such finding an
error (docs/reliability.md).
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any, Protocol

import numpy as np

from assistdlo.errors import BagFormatError, InputError, MissingTopicError, format_choices
from assistdlo.io import decode as D
from assistdlo.io.audit import StampAudit, StreamIssue, audit_streams, raise_if_strict
from assistdlo.io.readers import LogMessage, LogReader, merge_messages, open_log
from assistdlo.io.tf import TFBuffer
from assistdlo.io.topics import TopicMap, default_topic_map
from assistdlo.replay.params import ReplayParams
from assistdlo.sim.params import SimParams
from assistdlo.types import CameraFrame, Pose

__all__ = ["META_TOPIC", "EncodedFrame", "EncodedMessage", "Event", "LogConfig", "Manifest", "ManifestRow", "Prepass",
           "TrialLog", "meta_topic"]

#: default topic of the trial metadata (a TopicMap without a ``meta`` entry uses it)
META_TOPIC = "/trial/meta"


def meta_topic(tm: TopicMap) -> str:
    """The trial-metadata topic of a topic map."""
    return getattr(tm, "meta", META_TOPIC)


@dataclass(frozen=True)
class Event:
    """One event of a trial: ``kind`` from ``source`` at log time ``t`` (seconds)."""

    t: float
    kind: str
    source: str
    stamp: float
    value: Any


@dataclass(frozen=True)
class Prepass:
    """What :class:`TrialLog`'s first pass found that a replay needs besides TF and camera info.

    The perception cache keeps it (:meth:`to_json`), so a replay from the cache
    reads no first pass: its frames' poses and intrinsics are cached, and TF is
    read only if a pose arrives in a frame other than the world frame.

    Attributes
    ----------
    modes : tuple of (float, str)
        ``(log time s, mode)`` of each ``/assistdlo/mode`` message.
    meta : dict
        The merged ``/trial/meta`` objects.
    messages : int
        Messages the first pass reads (TF, camera info, mode, metadata).
    """

    modes: tuple[tuple[float, str], ...]
    meta: dict[str, Any]
    messages: int

    def to_json(self) -> dict[str, Any]:
        return {"modes": [list(m) for m in self.modes], "meta": self.meta, "messages": self.messages}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> Prepass:
        return cls(tuple((float(t), str(m)) for t, m in d["modes"]), dict(d["meta"]), int(d["messages"]))


class LogConfig(Protocol):
    """The sections :class:`TrialLog` reads (the aggregate ``Params`` is one)."""

    @property
    def replay(self) -> ReplayParams: ...

    @property
    def sim(self) -> SimParams: ...


class TrialLog:
    """Read one trial from one or more log files (see the module docstring).

    Parameters
    ----------
    paths : path or sequence of paths
        The trial's logs; merged deterministically in the given order.
    params : LogConfig
        ``replay.tf_max_gap_s``, ``replay.stamp_max_offset_s`` and ``sim.depth_scale_m``
        are used (the aggregate ``Params`` has them).
    topic_map : TopicMap, optional
    verify : bool
        Check the logs' checksums (MCAP chunk CRCs; ``--no-verify`` turns it off).
    strict : bool
        A corrupt frame, an unusable stamp or a missing expected stream is an
        error instead of a warning (``--strict``).
    prepass : Prepass, optional
        The first pass's findings for these logs (from the perception cache, whose
        key holds the logs' content hashes): the first pass is not read; TF and
        camera info are read on first use.
    """

    def __init__(self, paths: str | Path | Sequence[str | Path], params: LogConfig,
                 topic_map: TopicMap | None = None, verify: bool = True, strict: bool = False,
                 prepass: Prepass | None = None) -> None:
        if isinstance(paths, (str, Path)):
            paths = [paths]
        self.paths = [Path(p) for p in paths]
        self.name = ",".join(str(p) for p in self.paths)
        self.params = params
        self.tm = topic_map or default_topic_map()
        self._stack = contextlib.ExitStack()
        self.readers: list[LogReader] = []
        self.messages_read = 0
        self.verify = bool(verify)
        self.strict = bool(strict)
        #: corrupt image messages, counted per topic (the summary's ``frames_corrupt``)
        self.corrupt = D.CorruptFrames(self.strict)
        self._given = prepass
        self._tf: TFBuffer | None = None
        self._camera_info: dict[str, list[tuple[float, np.ndarray]]] | None = None
        self._camera_info_size: dict[str, tuple[int, int]] = {}

    # ------------------------------------------------------------------ open / check
    def __enter__(self) -> TrialLog:
        try:
            for i, p in enumerate(self.paths):
                self.readers.append(self._stack.enter_context(open_log(p, bag_index=i, verify=self.verify)))
            self._check()
            self._audit_streams()
            if self._given is None:
                self._first_pass(("tf", "tf_static", "info", "mode", "meta"))
            else:
                self.modes, self.meta = list(self._given.modes), dict(self._given.meta)
                self.messages_read += self._given.messages
        except BaseException:
            self._stack.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self._stack.close()

    def _check(self) -> None:
        self.topics: dict[str, str] = {}
        for r in self.readers:
            self.topics.update(r.topics())
        if sum(max(r.message_count(), 0) for r in self.readers) == 0:
            raise BagFormatError(f"{self.name}: log contains no messages")
        have = self.topics
        listing = format_choices(sorted(have)) if have else "(no topics)"
        # image_transport's compressed plugin republishes <base> on <base>/compressed
        self.image_topics: dict[str, tuple[str, str]] = {}
        for c, ct in self.tm.cameras.items():
            color, depth = (t if t in have or f"{t}/compressed" not in have else f"{t}/compressed"
                            for t in (ct.color, ct.depth))
            if color in have:
                self.image_topics[c] = (color, depth)
        self.cameras = list(self.image_topics)
        if not self.cameras:
            wanted = [ct.color for ct in self.tm.cameras.values()]
            raise MissingTopicError(f"{self.name}: no camera colour topic ({format_choices(wanted)}); "
                                    f"the file has {listing}")
        for c in self.cameras:
            if self.tm.cameras[c].info not in have:
                raise MissingTopicError(f"{self.name}: camera {c!r} has colour but no camera_info "
                                        f"topic {self.tm.cameras[c].info!r}; the file has {listing}")
        if self.tm.tf not in have and self.tm.tf_static not in have:
            raise MissingTopicError(f"{self.name}: no TF topic ({self.tm.tf!r} or "
                                    f"{self.tm.tf_static!r}); the file has {listing}")
        self.arms = [a for a, at in self.tm.arms.items() if at.human_pose in have]
        if not self.arms:
            wanted = [at.human_pose for at in self.tm.arms.values()]
            raise MissingTopicError(f"{self.name}: no human input topic ({format_choices(wanted)}); "
                                    f"the file has {listing}")
        self._roles: dict[str, tuple[str, str, str]] = {}  # topic -> (kind, source, role)
        for c in self.cameras:
            color, depth = self.image_topics[c]
            self._roles[color] = ("color", c, "image")
            self._roles[depth] = ("depth", c, "image")
            self._roles[self.tm.cameras[c].info] = ("info", c, "camera_info")
        for a in self.arms:
            at = self.tm.arms[a]
            self._roles[at.human_pose] = ("human", a, "pose")
            self._roles[at.robot_pose] = ("robot", a, "pose")
            self._roles[at.gripper_cmd] = ("gripper_cmd", a, "bool")
            self._roles[at.gripper_state] = ("gripper_state", a, "bool")
        self._roles[self.tm.tf] = ("tf", "", "tf")
        self._roles[self.tm.tf_static] = ("tf_static", "", "tf")
        self._roles[self.tm.mode] = ("mode", "", "string")
        self._roles[self.tm.events] = ("trial", "", "string")
        self._roles[self.tm.perception_done] = ("perception_done", "", "header")
        self._roles[meta_topic(self.tm)] = ("meta", "", "string")
        self._roles = {t: r for t, r in self._roles.items() if t in have}
        for topic, (_, _, role) in self._roles.items():
            D.check_type(self.name, topic, have[topic], role)
        self.has_perception_done = self.tm.perception_done in have
        self.has_depth = {c: self.image_topics[c][1] in have for c in self.cameras}

    def _audit_streams(self) -> None:
        """Expected streams (depth, camera_info, poses) missing or empty: warnings, errors if strict."""
        counts: dict[str, int] = {}
        for r in self.readers:
            for t, n in r.topic_counts().items():
                counts[t] = counts.get(t, 0) + n
        expected = {}
        for c in self.cameras:
            expected[f"{c} depth"] = self.image_topics[c][1]
            expected[f"{c} camera_info"] = self.tm.cameras[c].info
        for a in self.arms:
            expected[f"{a} human pose"] = self.tm.arms[a].human_pose
            expected[f"{a} robot pose"] = self.tm.arms[a].robot_pose
        #: the expected streams that are missing or empty
        self.stream_issues: list[StreamIssue] = audit_streams(expected, counts)
        raise_if_strict(self.stream_issues, self.strict, self.name)
        ranges = [r.time_range_ns() for r in self.readers]
        ranges = [x for x in ranges if x is not None]
        log_range = (min(a for a, _ in ranges) * 1e-9, max(b for _, b in ranges) * 1e-9) if ranges else None
        #: header-stamp findings per topic (unusable stamps fall back to the receive time)
        self.stamps = StampAudit(log_range, self.params.replay.stamp_max_offset_s)

    def _first_pass(self, kinds: tuple[str, ...], count: bool = True) -> None:
        """Load ``kinds`` of TF, camera info, mode changes and metadata (needed before their log time).

        ``count``: add the messages to :attr:`messages_read` (not when the counts came with a
        :class:`Prepass` and TF or camera info are read on first use).
        """
        if "tf" in kinds:
            self._tf = TFBuffer(self.params.replay.tf_max_gap_s)
        if "info" in kinds:
            self._camera_info = {c: [] for c in self.cameras}
            self._camera_info_size = {}
        if "mode" in kinds:
            self.modes: list[tuple[float, str]] = []
            #: the merged /trial/meta objects (str keys)
            self.meta: dict[str, Any] = {}
        pre = [t for t, (k, _, _) in self._roles.items() if k in kinds]
        n = 0
        for m in merge_messages(self.readers, pre):
            n += 1
            kind, source, _ = self._roles[m.topic]
            if kind in ("tf", "tf_static"):
                for s in D.decode_tf(m.msg, m.msgtype):
                    self._tf.add(s, static=kind == "tf_static")
            elif kind == "info":
                K, w, h, _ = D.decode_camera_info(m.msg, m.msgtype)
                stamp, _ = D.decode_header(m.msg)
                self._camera_info[source].append((stamp, K))
                self._camera_info_size.setdefault(source, (int(w), int(h)))
            elif kind == "meta":
                self.meta.update(self._meta(m))
            else:
                self.modes.append((m.log_time, D.decode_string(m.msg).strip().lower()))
        if count:
            self.messages_read += n
            self._first_pass_messages = n
        for c, infos in (self._camera_info or {}).items():
            if not infos:
                raise MissingTopicError(f"{self.name}: camera info topic "
                                        f"{self.tm.cameras[c].info!r} has no messages")
            infos.sort(key=lambda x: x[0])

    @property
    def tf(self) -> TFBuffer:
        """Every transform of the logs (read on first use after a :class:`Prepass`)."""
        if self._tf is None:
            self._first_pass(("tf", "tf_static"), count=False)
        return self._tf

    @property
    def camera_info(self) -> dict[str, list[tuple[float, np.ndarray]]]:
        """Camera -> ``(stamp, K)`` in stamp order (read on first use after a :class:`Prepass`)."""
        if self._camera_info is None:
            self._first_pass(("info",), count=False)
        return self._camera_info

    @property
    def camera_info_size(self) -> dict[str, tuple[int, int]]:
        """Camera -> (width, height) of its first camera_info (read with :attr:`camera_info`)."""
        if self._camera_info is None:
            self._first_pass(("info",), count=False)
        return self._camera_info_size

    def prepass(self) -> Prepass:
        """The first pass's findings, for the perception cache (see :class:`Prepass`)."""
        if self._given is not None:
            return self._given
        return Prepass(tuple(self.modes), dict(self.meta), self._first_pass_messages)

    def _meta(self, m: LogMessage) -> dict[str, Any]:
        text = D.decode_string(m.msg)
        try:
            data = json.loads(text)
        except json.JSONDecodeError as err:
            raise BagFormatError(f"{self._where(m)}: trial metadata must be a JSON object "
                                 f"(e.g. {{\"participant\": \"P01\", \"rope\": \"Blue\"}}), got "
                                 f"{text[:80]!r}: {err}") from err
        if not isinstance(data, dict):
            raise BagFormatError(f"{self._where(m)}: trial metadata must be a JSON object, got "
                                 f"{type(data).__name__}")
        return {str(k): v for k, v in data.items()}

    @property
    def counts(self) -> int:
        """Messages in the logs (all topics; -1 when a reader cannot tell)."""
        n = [r.message_count() for r in self.readers]
        return -1 if any(c < 0 for c in n) else sum(n)

    @property
    def time_range(self) -> tuple[float, float]:
        """(first, last) log time in seconds over the logs' topics we read."""
        return self._t_first, self._t_last

    # ------------------------------------------------------------------ events
    def _K_at(self, camera: str, stamp: float) -> np.ndarray:
        infos = self.camera_info[camera]
        best = infos[0][1]
        for s, K in infos:
            if s <= stamp + 1e-9:
                best = K
        return best

    def _where(self, m: LogMessage) -> str:
        return f"{self.paths[m.bag_index]}: topic {m.topic!r} at log time {m.log_time:.6f} s"

    def _stamp(self, topic: str, stamp: float, t: float) -> float:
        """The time of one message (:class:`StampAudit`); stamp 0 at log time 0 is a real stamp."""
        if stamp == 0.0 and abs(t) < 1e-9:
            # a clock that starts at 0 (a simulated session's first tick): usable, not a zero stamp
            self.stamps.stamp(topic, math.nextafter(0.0, 1.0), t)
            return 0.0
        return self.stamps.stamp(topic, stamp, t)

    def _check_size(self, camera: str, topic: str, image: np.ndarray) -> None:
        """The first colour frame of each camera: its camera_info must have its size."""
        if camera in self._size_checked:
            return
        self._size_checked.add(camera)
        w, h = self.camera_info_size.get(camera, (0, 0))
        if w > 0 and h > 0:  # a camera_info without a size (0x0) cannot be checked
            try:
                D.check_camera_info_size(self.tm.cameras[camera].info, (w, h), topic, image.shape)
            except BagFormatError as err:
                raise BagFormatError(f"{self.name}: {err}") from err

    def _pose_in_world(self, frame_id: str, pose: Pose, stamp: float) -> Pose:
        if frame_id.lstrip("/") in ("", self.tm.world_frame):
            return pose
        T = self.tf.lookup(self.tm.world_frame, frame_id, stamp) @ pose.as_matrix()
        return Pose.from_matrix(T)

    def events(self, images: bool = True, decode: bool = True) -> Iterator[Event]:
        """Every event of the trial in log-time order (see the module docstring).

        Parameters
        ----------
        images : bool
            False: leave the colour and depth topics unread (connection filtering):
            no ``frame`` events (a replay from the perception cache).
        decode : bool
            False: a ``frame`` event's value is an :class:`EncodedFrame` (picklable,
            images still encoded) for decoding elsewhere (perception workers).
        """
        skip = ("tf", "tf_static", "info", "meta") + (() if images else ("color", "depth"))
        main = [t for t, (k, _, _) in self._roles.items() if k not in skip]
        self.image_messages = 0
        pending: dict[tuple[str, float], dict[str, Any]] = {}
        self._size_checked: set[str] = set()
        self.stamps = StampAudit(self.stamps.log_range_s, self.stamps.max_offset_s)  # per read
        self.corrupt.by_topic.clear()  # in place: a perception pool counts into it too
        depth_scale = self.params.sim.depth_scale_m
        self._t_first = self._t_last = None
        n_main = 0
        for m in merge_messages(self.readers, main):
            n_main += 1
            self.messages_read += 1
            t = m.log_time
            self._t_first = t if self._t_first is None else self._t_first
            self._t_last = t
            kind, source, _ = self._roles[m.topic]
            if kind in ("color", "depth"):
                self.image_messages += 1
                stamp, frame_id = D.decode_header(m.msg)
                stamp = self._stamp(m.topic, stamp, t)
                key = (source, round(stamp, 6))
                slot = pending.setdefault(key, {"frame_id": frame_id})
                if not decode:
                    value = _encoded(m, self._where(m))
                    if kind == "color" and source not in self._size_checked:  # decoded here once
                        rgb = self.corrupt.decode(m.topic, value.decode_color)
                        value = None if rgb is None else value
                        if rgb is not None:
                            self._check_size(source, m.topic, rgb)
                elif kind == "color":
                    value = self.corrupt.decode(m.topic, D.decode_color, m.msg, m.msgtype, self._where(m))
                    if value is not None:
                        self._check_size(source, m.topic, value)
                else:
                    value = self.corrupt.decode(m.topic, D.decode_depth, m.msg, m.msgtype, self._where(m),
                                                depth_scale)
                if value is None:  # corrupt: this stamp gives no frame (its partner is dropped)
                    slot["corrupt"] = True
                    continue
                slot["rgb" if kind == "color" else "depth"] = value
                if slot.get("corrupt"):
                    del pending[key]
                    continue
                if "rgb" in slot and ("depth" in slot or not self.has_depth[source]):
                    del pending[key]
                    for k in [k for k in pending if k[0] == source and k[1] < key[1]]:
                        del pending[k]  # colour or depth that never got its partner
                    frame_id = slot["frame_id"] or self.tm.cameras[source].frame
                    T = self.tf.lookup(self.tm.world_frame, frame_id, stamp)
                    cls = CameraFrame if decode else EncodedFrame
                    frame = cls(stamp, source, slot["rgb"], slot.get("depth"),
                                self._K_at(source, stamp), T)
                    yield Event(t, "frame", source, stamp, frame)
            elif kind in ("human", "robot"):
                stamp, frame_id, pose = D.decode_pose_stamped(m.msg, m.msgtype)
                stamp = self._stamp(m.topic, stamp, t)
                yield Event(t, kind, source, stamp, self._pose_in_world(frame_id, pose, stamp))
            elif kind in ("gripper_cmd", "gripper_state"):
                yield Event(t, kind, source, t, D.decode_bool(m.msg))
            elif kind in ("mode", "trial"):
                yield Event(t, kind, "", t, D.decode_string(m.msg).strip().lower())
            elif kind == "perception_done":
                stamp, camera = D.decode_header(m.msg)
                yield Event(t, kind, camera, stamp, stamp)
        if n_main == 0:
            raise BagFormatError(f"{self.name}: no messages on the topics replay reads "
                                 f"({format_choices(sorted(main))})")
        raise_if_strict(self.stamps.problems(), self.strict, self.name)


@dataclass(frozen=True)
class EncodedMessage:
    """The image fields of a colour or depth message, picklable (no generated message class)."""

    msgtype: str
    where: str
    fields: dict[str, Any]
    topic: str = ""

    def decode_color(self) -> np.ndarray:
        with self._topic_on_error():
            return D.decode_color(SimpleNamespace(**self.fields), self.msgtype, self.where)

    def decode_depth(self, depth_scale_m: float) -> np.ndarray:
        with self._topic_on_error():
            return D.decode_depth(SimpleNamespace(**self.fields), self.msgtype, self.where, depth_scale_m)

    @contextlib.contextmanager
    def _topic_on_error(self) -> Iterator[None]:
        """A corrupt image's error carries its topic (``err.topic``, kept when pickled)."""
        try:
            yield
        except D.CorruptImageError as err:
            err.topic = self.topic
            raise


_IMAGE_FIELDS = ("format", "data", "encoding", "height", "width", "step", "is_bigendian")


def _encoded(m: LogMessage, where: str) -> EncodedMessage:
    fields = {f: getattr(m.msg, f) for f in _IMAGE_FIELDS if hasattr(m.msg, f)}
    if "data" in fields:
        fields["data"] = np.array(D._bytes(fields["data"]))  # own the bytes (not a view into the reader)
    return EncodedMessage(m.msgtype, where, fields, m.topic)


@dataclass(frozen=True)
class EncodedFrame:
    """A camera frame with its images still encoded (``TrialLog.events(decode=False)``)."""

    stamp: float
    camera: str
    rgb: EncodedMessage
    depth: EncodedMessage | None
    K: np.ndarray
    T_world_camera: np.ndarray

    def decode(self, depth_scale_m: float) -> CameraFrame:
        """The :class:`~assistdlo.types.CameraFrame` (colour and depth decoded here)."""
        depth = None if self.depth is None else self.depth.decode_depth(depth_scale_m)
        return CameraFrame(self.stamp, self.camera, self.rgb.decode_color(), depth, self.K,
                           self.T_world_camera)


# ---------------------------------------------------------------------- manifest
@dataclass(frozen=True)
class ManifestRow:
    """One manifest row: its 1-based data row number and its non-empty values."""

    row: int
    values: dict[str, str] = field(default_factory=dict)

    @property
    def log(self) -> str:
        return self.values["log"]


#: manifest columns giving an outcome for a log without trial events
OUTCOME_COLUMNS = ("start_s", "end_s", "outcome")


class Manifest:
    """The trial manifest: a CSV with one row per log.

    Columns: ``log`` (required: the log's file name, its stem, or its path
    relative to a folder given to the command; a ROS 2 bag is its folder),
    ``participant``, ``expertise``, ``rope``, ``mode``, ``trial``/``order``, any
    free extra columns, and optionally ``start_s``, ``end_s``, ``outcome``
    (seconds from the log's first message; ``success``/``failure``) for logs
    without ``/trial/events``. The known column names are matched
    case-insensitively (``Log``, ``Participant`` ...); free columns keep their
    spelling. Every row has as many fields as the header.
    """

    def __init__(self, path: str | Path, rows: list[ManifestRow]) -> None:
        self.path = Path(path)
        self.rows = rows

    @classmethod
    def read(cls, path: str | Path) -> Manifest:
        """Parse ``path`` (UTF-8 CSV with a header row).

        Raises
        ------
        InputError
            Missing or unreadable file, no ``log`` column, a column named twice, a row
            with more or fewer fields than the header, an empty or repeated ``log``.
        """
        p = Path(path)
        try:
            with open(p, newline="", encoding="utf-8-sig") as fh:
                lines = [r for r in csv.reader(fh) if r]  # blank lines are no rows
        except FileNotFoundError as err:
            raise InputError(f"manifest {str(p)!r} does not exist") from err
        except (OSError, UnicodeDecodeError, csv.Error) as err:
            raise InputError(f"manifest {str(p)!r} could not be read as CSV: {err}") from err
        header = [_manifest_column(h) for h in (lines[0] if lines else [])]
        twice = sorted({h for h in header if h and header.count(h) > 1})
        if twice:
            raise InputError(f"manifest {str(p)!r}: column(s) {format_choices(twice)} named twice "
                             "in the header (names are case-insensitive)")
        if "log" not in header:
            raise InputError(f"manifest {str(p)!r} has no 'log' column (one row per log: log, "
                             f"participant, expertise, rope, mode, trial, ...); its columns are "
                             f"{format_choices(header) if header else '(none)'}"
                             + ("; the manifest is comma-separated, not ';'" if len(header) == 1
                                and ";" in header[0] else ""))
        raw = []
        for i, fields in enumerate(lines[1:], start=1):
            if len(fields) != len(header):
                raise InputError(f"manifest {str(p)!r} row {i} (line {i + 1}): {len(fields)} fields, "
                                 f"the header has {len(header)} ({format_choices(header)}); quote "
                                 "values that hold a comma")
            raw.append(dict(zip(header, fields, strict=True)))
        rows, seen = [], {}
        for i, r in enumerate(raw, start=1):
            vals = {str(k).strip(): str(v).strip() for k, v in r.items()
                    if k is not None and v is not None and str(v).strip()}
            if "log" not in vals:
                raise InputError(f"manifest {str(p)!r} row {i} (line {i + 1}): empty 'log'")
            if vals["log"] in seen:
                raise InputError(f"manifest {str(p)!r} row {i} (line {i + 1}): log {vals['log']!r} "
                                 f"is already in row {seen[vals['log']]}")
            seen[vals["log"]] = i
            _check_outcome(p, i, vals)
            rows.append(ManifestRow(i, vals))
        return cls(p, rows)

    def match(self, logs: Sequence[Path], roots: Sequence[str | Path] = ()
              ) -> tuple[dict[Path, ManifestRow], list[Path], list[ManifestRow]]:
        """Pair logs with rows: ``(row of each matched log, logs without a row, rows without a log)``.

        Raises
        ------
        InputError
            A row that names several logs, or a log named by several rows.
        """
        names: dict[str, set[Path]] = {}
        root_dirs = [Path(r).resolve() for r in roots if Path(r).is_dir()]
        for log in logs:
            res = Path(log).resolve()
            keys = {res.name, res.stem if res.is_file() else res.name}
            for root in root_dirs:
                if root in res.parents:
                    rel = res.relative_to(root)
                    keys |= {rel.as_posix(), rel.with_suffix("").as_posix() if res.is_file() else ""}
            for k in keys - {""}:
                names.setdefault(k, set()).add(Path(log))
        matched: dict[Path, ManifestRow] = {}
        unused = []
        for row in self.rows:
            hits = names.get(row.log.replace("\\", "/").strip("/"), set())
            if len(hits) > 1:
                raise InputError(f"manifest {str(self.path)!r} row {row.row}: log {row.log!r} matches "
                                 f"{len(hits)} logs ({format_choices(sorted(map(str, hits)))}); give "
                                 "its path relative to the folder")
            if not hits:
                unused.append(row)
                continue
            (log,) = hits
            if log in matched:
                raise InputError(f"manifest {str(self.path)!r} rows {matched[log].row} and {row.row} "
                                 f"both name {str(log)!r}")
            matched[log] = row
        return matched, [Path(p) for p in logs if Path(p) not in matched], unused


#: manifest columns whose names are matched case-insensitively (free columns keep their spelling)
_MANIFEST_KNOWN = ("log", "participant", "expertise", "rope", "mode", "trial", "order", *OUTCOME_COLUMNS)


def _manifest_column(name: str) -> str:
    """A header cell: stripped; a known column's name in lower case (``Log`` -> ``log``)."""
    h = name.strip()
    return h.lower() if h.lower() in _MANIFEST_KNOWN else h


def _check_outcome(path: Path, i: int, vals: dict[str, str]) -> None:
    given = [c for c in OUTCOME_COLUMNS if c in vals]
    if not given:
        return
    where = f"manifest {str(path)!r} row {i} (line {i + 1})"
    if "start_s" not in vals:
        raise InputError(f"{where}: {format_choices(given)} given without 'start_s'")
    if ("end_s" in vals) != ("outcome" in vals):
        raise InputError(f"{where}: give 'end_s' and 'outcome' together")
    for c in ("start_s", "end_s"):
        if c in vals:
            try:
                v = float(vals[c])
            except ValueError:
                v = float("nan")
            if not v >= 0:
                raise InputError(f"{where}, column {c!r}: got {vals[c]!r}; must be seconds >= 0 "
                                 "from the log's first message")
    if "outcome" in vals and vals["outcome"].lower() not in ("success", "failure"):
        raise InputError(f"{where}, column 'outcome': got {vals['outcome']!r}; valid are "
                         "'success', 'failure'")
    if "end_s" in vals and float(vals["end_s"]) < float(vals["start_s"]):
        raise InputError(f"{where}: end_s {vals['end_s']} is before start_s {vals['start_s']}")
    if ("end_s" in vals and vals["outcome"].lower() == "success"
            and not float(vals["end_s"]) > float(vals["start_s"])):
        raise InputError(f"{where}: a success needs end_s after start_s (got {vals['end_s']} and "
                         f"{vals['start_s']}: a completion time of 0 s)")
