"""Per-trial MCAP output for Foxglove, written with the ``foxglove-sdk`` schemas.

Topics (all in the task frame ``world``; log time = the source stamp, so two
replays of one log give byte-identical files):

========================  ======================  ===========================================
topic                     schema                  content
========================  ======================  ===========================================
``/rope/fine``            foxglove.PointCloud     fine rope cloud (display), float32 x y z
``/rope/coarse``          foxglove.PointCloud     coarse rope cloud (control)
``/rope/remembered``      foxglove.PointCloud     rope memory: out-of-view points, x y z age_s and
                                                  red green blue alpha (grey, fading with age)
``/assist/scene``         foxglove.SceneUpdate    ghost target per arm; SA-CBF barrier mesh
``/assist/<arm>/command`` foxglove.PoseInFrame    commanded end-effector pose
``/assist/<arm>/human``   foxglove.PoseInFrame    the operator's input pose
``/tf``                   foxglove.FrameTransforms camera poses at each image stamp
``/camera/<c>/image``     foxglove.CompressedImage the perceived colour frames (``--images``)
========================  ======================  ===========================================

The file is written to a temporary sibling and renamed on a clean exit. The
SDK writes through a Python file object here (:class:`_Sink`), so the first
failed write (a full disk) stops the replay at once with one
:class:`~assistdlo.errors.InputError` naming the file, and the partial output
is removed; the SDK itself would only log each failure and raise at close.

``/rope/remembered`` carries the :class:`~assistdlo.types.RopeState`'s
remembered points (rope memory, ``perception.memory_max_age_s > 0``): rope
seen earlier and now out of both views, used by the barrier only. They are
drawn apart from the seen ``/rope/fine`` cloud: each point has its age in
seconds (``age_s``, for Foxglove's colour-map mode) and its own colour
fields, a light grey whose alpha falls from 1 (just left the view) to
``_REMEMBERED_ALPHA_MIN`` (the oldest point of the message); Foxglove's 3D
panel draws them with "Color mode: RGBA (separate fields)". The topic is
written from the first state that holds remembered points on (an empty cloud
then clears the display), so a run without memory writes exactly the topics
and bytes it wrote before.
"""

from __future__ import annotations

import contextlib
import functools
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from assistdlo.errors import InputError
from assistdlo.files import atomic_path, disk_error
from assistdlo.types import ArmCommand, Pose, RopeState

__all__ = ["ReplayMcapWriter"]

_GHOST_RGBA = {"left": (0.2, 0.6, 1.0, 0.5), "right": (1.0, 0.5, 0.1, 0.5)}
_BARRIER_RGBA = (0.6, 0.2, 0.8, 0.35)
_GHOST_SIZE_M = (0.06, 0.02, 0.02)  # a flat box along the gripper's x axis
_REMEMBERED_RGB = (200, 200, 210)  # remembered rope: light grey (seen rope keeps the panel's colour)
_REMEMBERED_ALPHA_MIN = 0.25  # alpha of the oldest remembered point in a message (the newest: 1)


@functools.cache
def _fm():
    """``foxglove.messages``, imported on first use (once: this runs per logged message)."""
    import foxglove.messages

    return foxglove.messages


def _ts(t_ns: int):
    return _fm().Timestamp(int(t_ns // 1_000_000_000), int(t_ns % 1_000_000_000))


def _pose(p: Pose):
    fm = _fm()
    x, y, z = p.position.tolist()  # Python floats, as float(v) per element
    qx, qy, qz, qw = p.quaternion.tolist()
    return fm.Pose(position=fm.Vector3(x=x, y=y, z=z),
                   orientation=fm.Quaternion(x=qx, y=qy, z=qz, w=qw))


@functools.cache
def _origin():
    """The identity ``foxglove.Pose`` (made once; a message copies what it is given)."""
    return _pose(Pose.identity())


def _varint(n: int) -> bytes:
    """``n >= 0`` as a protobuf base-128 varint."""
    out = bytearray()
    while n > 0x7F:
        out.append((n & 0x7F) | 0x80)
        n >>= 7
    out.append(n)
    return bytes(out)


def _length_delimited(tag: int, payload: bytes) -> bytes:
    """One protobuf field of wire type 2 (``tag`` is its key byte): key, varint length, payload."""
    return bytes((tag,)) + _varint(len(payload)) + payload


# protobuf keys (field number << 3 | wire type) of the foxglove.SceneUpdate fields written in bytes
# here (foxglove/SceneUpdate.proto and its imports; tests/test_io_scene_bytes.py checks them
# against the SDK's own encoding)
_KEY_ENTITY = 0x12  # SceneUpdate.entities = 2, length-delimited
_KEY_TRIANGLES = 0x62  # SceneEntity.triangles = 12, length-delimited
_KEY_POINTS = 0x12  # TriangleListPrimitive.points = 2, length-delimited (one per vertex)
_KEY_INDICES = 0x2A  # TriangleListPrimitive.indices = 5, packed fixed32
_POINT3_KEYS = (0x09, 0x11, 0x19)  # Point3.x, .y, .z = 1, 2, 3, fixed64 (double)
_POINT3_ROW = 2 + 3 * 9  # bytes of one vertex at most: key, length, 3 x (key + 8-byte double)


def _point3_list(vertices: np.ndarray) -> bytes:
    """``TriangleListPrimitive.points`` in protobuf wire format, every vertex at once.

    Byte for byte what the SDK writes for ``[Point3(x=x, y=y, z=z) ...]``: each
    vertex is one length-delimited ``Point3`` whose zero coordinates (0.0 and
    -0.0, proto3 defaults) are left out. The SDK would build one Python
    ``Point3`` per vertex (about 0.5 us each, 1,750 per barrier mesh).

    Parameters
    ----------
    vertices : ndarray, shape (V, 3)
        Metres, float64.
    """
    v = np.ascontiguousarray(vertices, dtype="<f8").reshape(-1, 3)
    present = v != 0.0  # (V, 3): proto3 leaves out a field at its default
    rows = np.zeros((len(v), _POINT3_ROW), dtype=np.uint8)
    keep = np.zeros((len(v), _POINT3_ROW), dtype=bool)
    rows[:, 0] = _KEY_POINTS
    rows[:, 1] = 9 * present.sum(axis=1)  # the Point3's length (at most 27: a one-byte varint)
    keep[:, :2] = True
    raw = v.view(np.uint8).reshape(-1, 3, 8)  # (V, 3, 8) little-endian doubles
    for j, key in enumerate(_POINT3_KEYS):
        at = 2 + 9 * j
        rows[:, at] = key
        rows[:, at + 1:at + 9] = raw[:, j]
        keep[:, at:at + 9] = present[:, j:j + 1]
    return rows[keep].tobytes()  # row-major: the vertices in order, each without its zero fields


def _barrier_entity(stamp, frame_id: str, vertices: np.ndarray, triangles: np.ndarray) -> bytes:
    """The barrier's ``SceneEntity`` as one ``SceneUpdate.entities`` field, in protobuf bytes.

    The SDK encodes every part (the entity's stamp, frame and id; the
    primitive's pose and colour) except the vertex list (:func:`_point3_list`)
    and the packed ``fixed32`` indices, which go from numpy straight to bytes.
    Fields are in field-number order, as the SDK writes them.
    """
    fm = _fm()
    r, g, b, a = _BARRIER_RGBA
    indices = np.ascontiguousarray(triangles, dtype="<u4").ravel().tobytes()
    primitive = b"".join((
        fm.TriangleListPrimitive(pose=_origin()).encode(),  # field 1
        _point3_list(vertices),  # field 2
        fm.TriangleListPrimitive(color=fm.Color(r=r, g=g, b=b, a=a)).encode(),  # field 3
        _length_delimited(_KEY_INDICES, indices) if indices else b"",  # field 5
    ))
    entity = fm.SceneEntity(timestamp=stamp, frame_id=frame_id, id="barrier").encode()  # fields 1-3
    return _length_delimited(_KEY_ENTITY, entity + _length_delimited(_KEY_TRIANGLES, primitive))


@functools.cache
def _scene_schema():
    """The ``foxglove.SceneUpdate`` schema, for a channel that logs encoded scenes."""
    import foxglove

    schema = _fm().SceneUpdate.get_schema()
    return foxglove.Schema(name=schema.name, encoding=schema.encoding, data=schema.data)


@functools.cache
def _xyz_fields() -> list:
    """The ``x y z`` float32 fields of a rope ``PointCloud`` (made once)."""
    fm = _fm()
    f32 = fm.PackedElementFieldNumericType.Float32
    return [fm.PackedElementField(name=n, offset=4 * i, type=f32) for i, n in enumerate("xyz")]


class _Sink:
    """The file the SDK writes to; remembers the first ``OSError`` (the SDK only logs it)."""

    def __init__(self, path: Path) -> None:
        self._fh = open(path, "wb")
        self.error: OSError | None = None

    def write(self, data: bytes) -> int:
        try:
            return self._fh.write(data)
        except OSError as err:
            self.error = self.error or err
            raise

    def seek(self, offset: int, whence: int = 0) -> int:
        return self._fh.seek(offset, whence)

    def tell(self) -> int:
        return self._fh.tell()

    def flush(self) -> None:
        try:
            self._fh.flush()
        except OSError as err:
            self.error = self.error or err
            raise

    def close(self) -> None:
        try:
            self._fh.close()
        except OSError as err:
            self.error = self.error or err


class ReplayMcapWriter:
    """Write one trial's replay outputs to an MCAP file atomically.

    Parameters
    ----------
    path : str or Path
        Final ``.mcap`` path.
    world_frame : str
        Frame id of every message (the task frame).
    atomic : bool
        Write to a temporary sibling and rename on success (default). False
        writes ``path`` directly, for callers that manage a temporary path.
    reason_names : sequence of str
        The names of a command's ``alpha_reason`` codes (the adaptive mode's
        ``assistdlo.assist.arbitration.REASONS``; this format adapter knows no
        modes). Needed only for commands that carry an authority.
    """

    _remembered_on = False  # /rope/remembered is written from the first remembered point on

    def __init__(self, path: str | Path, world_frame: str = "world", atomic: bool = True,
                 reason_names: Sequence[str] = ()) -> None:
        self.path = Path(path)
        self.atomic = atomic
        self.world_frame = world_frame
        self.reason_names = tuple(reason_names)
        self._stack = contextlib.ExitStack()
        self._channels: dict[str, object] = {}
        self._arm_channels: dict[str, tuple[Any, Any]] = {}
        self._sink: _Sink | None = None  # (the live server logs to its context, not to a file)
        self.messages_written = 0

    def __enter__(self) -> ReplayMcapWriter:
        import foxglove

        tmp = self._stack.enter_context(atomic_path(self.path)) if self.atomic else self.path
        self._ctx = foxglove.Context()
        try:
            self._sink = _Sink(tmp)
        except OSError as err:
            self._stack.__exit__(type(err), err, None)
            raise disk_error(self.path, err) from err
        self._writer = foxglove.open_mcap(self._sink, context=self._ctx)
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        failure: BaseException | None = None
        try:
            self._writer.close()
        except Exception as err:  # FoxgloveError (a RuntimeError) after a failed write
            failure = err
        self._sink.close()
        if failure is None and self._sink.error is None:
            self._stack.__exit__(exc_type, exc, tb)
            return
        error = self._sink.error
        clean = disk_error(self.path, error) if error is not None else InputError(
            f"cannot write {str(self.path)!r}: {failure}; the partial output was removed")
        self._stack.__exit__(InputError, clean, None)  # removes the temporary file
        if exc is not None:
            return  # the body's own error propagates
        raise clean from (error or failure)


    def _channel(self, topic: str, kind: str):
        if topic not in self._channels:
            from foxglove import channels

            self._channels[topic] = getattr(channels, f"{kind}Channel")(topic, context=self._ctx)
        return self._channels[topic]

    def _pose_channels(self, arm: str) -> tuple[Any, Any]:
        """The ``/assist/<arm>/command`` and ``/assist/<arm>/human`` channels (made on first use)."""
        pair = self._arm_channels.get(arm)
        if pair is None:
            pair = self._arm_channels[arm] = tuple(self._channel(f"/assist/{arm}/{name}", "PoseInFrame")
                                                   for name in ("command", "human"))
        return pair

    def _scene_channel(self, topic: str):
        """A ``foxglove.SceneUpdate`` channel that logs encoded scenes (protobuf bytes; made on first use).

        The same schema and records as the SDK's ``SceneUpdateChannel``, so the file's bytes are too.
        """
        channel = self._channels.get(topic)
        if channel is None:
            import foxglove

            channel = self._channels[topic] = foxglove.Channel(
                topic, schema=_scene_schema(), message_encoding="protobuf", context=self._ctx)
        return channel

    def _log(self, topic: str, kind: str, msg: object, t_ns: int) -> None:
        if kind == "SceneUpdate":  # scenes are logged encoded (:meth:`scene` appends the barrier in bytes)
            self._write(self._scene_channel(topic), msg.encode(), t_ns)
            return
        self._write(self._channel(topic, kind), msg, t_ns)

    def _write(self, channel: Any, msg: object, t_ns: int) -> None:
        """Log ``msg`` on ``channel`` at ``t_ns``; a failed write (full disk) is one clear error."""
        channel.log(msg, log_time=int(t_ns))
        self.messages_written += 1
        if self._sink is not None and self._sink.error is not None:  # the SDK logged it and went on
            raise disk_error(self.path, self._sink.error)

    # ------------------------------------------------------------------ content
    def rope(self, t_ns: int, state: RopeState) -> None:
        """Fine and coarse rope clouds as ``foxglove.PointCloud``, and the remembered points apart."""
        PointCloud = _fm().PointCloud
        fields, origin, ts = _xyz_fields(), _origin(), _ts(t_ns)  # the messages copy them
        for name, pts in (("fine", state.fine), ("coarse", state.coarse)):
            data = np.ascontiguousarray(pts, dtype="<f4").tobytes()  # (N, 3) float32
            msg = PointCloud(timestamp=ts, frame_id=self.world_frame, pose=origin,
                             point_stride=12, fields=fields, data=data)
            self._log(f"/rope/{name}", "PointCloud", msg, t_ns)
        if len(state.remembered) or self._remembered_on:
            self._remembered_on = True
            self._log("/rope/remembered", "PointCloud", self._remembered_cloud(t_ns, state), t_ns)

    def _remembered_cloud(self, t_ns: int, state: RopeState):
        """``state.remembered`` (R, 3) as a PointCloud: x y z age_s (float32), red green blue alpha (uint8)."""
        from foxglove.messages import PackedElementField, PackedElementFieldNumericType, PointCloud

        f32, u8 = PackedElementFieldNumericType.Float32, PackedElementFieldNumericType.Uint8
        fields = [PackedElementField(name=n, offset=4 * i, type=f32) for i, n in enumerate(("x", "y", "z", "age_s"))]
        fields += [PackedElementField(name=n, offset=16 + i, type=u8)
                   for i, n in enumerate(("red", "green", "blue", "alpha"))]
        pts = np.asarray(state.remembered, dtype=np.float64).reshape(-1, 3)
        age = np.asarray(state.remembered_age_s, dtype=np.float64).reshape(-1)
        rec = np.zeros(len(pts), dtype=[("xyza", "<f4", 4), ("rgba", "u1", 4)])  # 20 bytes per point
        rec["xyza"][:, :3] = pts
        rec["xyza"][:, 3] = age
        if len(pts):
            span = max(float(age.max() - age.min()), 1e-9)
            alpha = 1.0 - (1.0 - _REMEMBERED_ALPHA_MIN) * (age - age.min()) / span
            rec["rgba"][:, :3] = _REMEMBERED_RGB
            rec["rgba"][:, 3] = np.rint(255 * alpha).astype(np.uint8)
        return PointCloud(timestamp=_ts(t_ns), frame_id=self.world_frame, pose=_origin(),
                          point_stride=rec.itemsize, fields=fields, data=rec.tobytes())

    def command(self, t_ns: int, cmd: ArmCommand, human: Pose) -> None:
        """Commanded and human poses of one arm as ``foxglove.PoseInFrame``.

        A command of the adaptive mode (its diagnostics carry ``alpha_reason``) also logs its
        authority on ``/assist/<arm>/authority`` (JSON: ``alpha``, ``reason``, ``alpha_target``,
        ``proficiency``, ``confidence``, ``phase``), to plot in Foxglove.
        """
        PoseInFrame = _fm().PoseInFrame
        ts, frame = _ts(t_ns), self.world_frame  # one stamp for both (the messages copy it)
        for channel, pose in zip(self._pose_channels(cmd.arm), (cmd.pose, human), strict=True):
            self._write(channel, PoseInFrame(timestamp=ts, frame_id=frame, pose=_pose(pose)), t_ns)
        if "alpha_reason" in cmd.diagnostics:
            self._authority(t_ns, cmd)

    def _reason(self, code: float) -> str:
        """The name of an ``alpha_reason`` code (its index in :attr:`reason_names`)."""
        names = self.reason_names
        i = int(code)
        if not names:
            raise InputError(f"{self.path}: a command carries an authority (alpha_reason {code!r}) but the "
                             "writer was given no reason_names (pass the adaptive mode's REASONS)")
        if i != code or not 0 <= i < len(names):
            raise InputError(f"alpha_reason must be an index 0-{len(names) - 1} into {names}, got {code!r}")
        return names[i]

    def _authority(self, t_ns: int, cmd: ArmCommand) -> None:
        d = cmd.diagnostics
        doc = {"alpha": float(d["alpha"]), "reason": self._reason(d["alpha_reason"]),
               **{k: float(d[k]) for k in ("alpha_target", "proficiency", "confidence", "phase")
                  if k in d}}
        topic = f"/assist/{cmd.arm}/authority"
        if topic not in self._channels:
            import foxglove

            self._channels[topic] = foxglove.Channel(topic, message_encoding="json", context=self._ctx)
        self._write(self._channels[topic], json.dumps(doc, sort_keys=True).encode(), t_ns)

    def scene(self, t_ns: int, targets: dict[str, Pose | None],
              mesh: tuple[np.ndarray, np.ndarray] | None = None, clear_mesh: bool = False) -> None:
        """Ghost target per arm (a translucent box) and the barrier surface mesh.

        Parameters
        ----------
        targets : dict
            Arm -> target pose, or None to remove that arm's ghost.
        mesh : (vertices (V, 3), triangles (F, 3) int) or None
            The SA-CBF barrier surface ``h = 0``; None leaves the last one shown.
        clear_mesh : bool
            Remove the barrier surface.
        """
        self._write(self._scene_channel("/assist/scene"), self.scene_bytes(t_ns, targets, mesh, clear_mesh), t_ns)

    def scene_bytes(self, t_ns: int, targets: dict[str, Pose | None],
                    mesh: tuple[np.ndarray, np.ndarray] | None = None, clear_mesh: bool = False) -> bytes:
        """The ``foxglove.SceneUpdate`` that :meth:`scene` logs, encoded (protobuf bytes).

        The SDK encodes the ghosts and deletions; the barrier entity, the last of
        the entities, is appended in bytes as the repeated field's next element
        (:func:`_barrier_entity`): the SDK's own encoding of the whole message,
        byte for byte (``tests/test_io_scene_bytes.py``), without a Python object
        per vertex.
        """
        from foxglove.messages import (
            Color,
            CubePrimitive,
            SceneEntity,
            SceneEntityDeletion,
            SceneEntityDeletionType,
            SceneUpdate,
            Vector3,
        )

        entities, deletions = [], []
        for arm in sorted(targets):
            target = targets[arm]
            if target is None:
                deletions.append(SceneEntityDeletion(timestamp=_ts(t_ns), id=f"ghost_{arm}",
                                                     type=SceneEntityDeletionType.MatchingId))
                continue
            r, g, b, a = _GHOST_RGBA.get(arm, (0.5, 0.5, 0.5, 0.5))
            cube = CubePrimitive(pose=_pose(target), size=Vector3(x=_GHOST_SIZE_M[0], y=_GHOST_SIZE_M[1],
                                                                  z=_GHOST_SIZE_M[2]),
                                 color=Color(r=r, g=g, b=b, a=a))
            entities.append(SceneEntity(timestamp=_ts(t_ns), frame_id=self.world_frame,
                                        id=f"ghost_{arm}", cubes=[cube]))
        if clear_mesh:
            deletions.append(SceneEntityDeletion(timestamp=_ts(t_ns), id="barrier",
                                                 type=SceneEntityDeletionType.MatchingId))
        data = SceneUpdate(deletions=deletions, entities=entities).encode()
        if mesh is not None and not clear_mesh:
            data += _barrier_entity(_ts(t_ns), self.world_frame, *mesh)
        return data

    def compressed_image(self, t_ns: int, topic: str, frame_id: str, data: bytes, fmt: str = "jpeg") -> None:
        """An encoded image (``data`` in ``fmt``: ``jpeg``, ``png``) as ``foxglove.CompressedImage``."""
        msg = _fm().CompressedImage(timestamp=_ts(t_ns), frame_id=frame_id, data=data, format=fmt)
        self._log(topic, "CompressedImage", msg, t_ns)

    def transforms(self, t_ns: int, transforms: list[tuple[str, str, np.ndarray | Pose]]) -> None:
        """``(parent, child, T_parent_child)`` list as ``foxglove.FrameTransforms``.

        ``T_parent_child`` is a (4, 4) transform or its :class:`~assistdlo.types.Pose`.
        """
        from foxglove.messages import FrameTransform, FrameTransforms, Quaternion, Vector3

        out = []
        for parent, child, T in transforms:
            p = T if isinstance(T, Pose) else Pose.from_matrix(T)
            x, y, z = p.position.tolist()  # Python floats, as float(v) per element
            qx, qy, qz, qw = p.quaternion.tolist()
            out.append(FrameTransform(timestamp=_ts(t_ns), parent_frame_id=parent, child_frame_id=child,
                                      translation=Vector3(x=x, y=y, z=z),
                                      rotation=Quaternion(x=qx, y=qy, z=qz, w=qw)))
        self._log("/tf", "FrameTransforms", FrameTransforms(transforms=out), t_ns)
