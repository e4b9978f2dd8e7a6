"""Log readers: one interface over ROS 1 bags, ROS 2 bag folders and MCAP files.

* ROS 1 ``.bag`` and ROS 2 bag folders (sqlite3 or mcap storage) are read with
  ``rosbags``' public ``rosbag1.Reader`` / ``rosbag2.Reader`` (connection
  filtering) and decoded by a cached ``Typestore`` built from the bag's message
  definitions (:func:`log_typestore`; ROS 1 Noetic with ``tf2_msgs`` or ROS 2
  Humble for bags without definitions) through ``deserialize_ros1`` /
  ``deserialize_cdr``.
* Plain MCAP files (profiles ``ros1``, ``ros2`` or protobuf, e.g. our own
  Foxglove outputs) are read with ``mcap`` and its decoder plug-ins.

The format is detected from the file's magic bytes, not its name
(:func:`detect_format`). Each reader yields :class:`LogMessage` in log-time
order; :func:`merge_messages` merges several readers deterministically on
``(log time, bag index, sequence)``, so ties never depend on a heap's mood.

Every failure of the underlying library is re-raised as
:class:`~assistdlo.errors.BagFormatError` with the file name in one line.

Integrity (docs/reliability.md): MCAP chunk CRCs are checked by default
(``verify=False`` is the ``--no-verify`` escape hatch; rosbags checks the
chunk CRCs of ROS 2 mcap storage itself, always); an MCAP without a
summary (a killed recording, a ``.partial``) is read linearly up to its last
complete chunk with a :class:`~assistdlo.io.audit.DataWarning`; FIFOs, devices
and unreadable files are :class:`~assistdlo.errors.BagFormatError` naming the
file instead of a hang or a raw ``PermissionError``.
"""

from __future__ import annotations

import heapq
import os
import stat
import warnings
from abc import ABC, abstractmethod
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from assistdlo.errors import AssistDLOError, BagFormatError, format_choices
from assistdlo.io.typestore import normalise_msgtype, ros_typestore

__all__ = ["READERS", "LogMessage", "LogReader", "McapReader", "Rosbag1Reader", "Rosbag2Reader",
           "RosbagsReader", "detect_format", "log_typestore", "merge_messages", "open_log"]

_ROSBAG1_MAGIC = b"#ROSBAG V2.0\n"
_MCAP_MAGIC = b"\x89MCAP0\r\n"


@dataclass(frozen=True, slots=True)
class LogMessage:
    """One decoded message of a log.

    Attributes
    ----------
    topic : str
    log_time_ns : int
        Receive/record time in nanoseconds (bag time).
    msgtype : str
        ROS 2-style type name (``sensor_msgs/msg/Image``) or protobuf schema name.
    msg : object
        The decoded message (rosbags dataclass, genpy-like or protobuf object).
    bag_index : int
        Index of the log among the logs being merged.
    sequence : int
        Position of the message in its log's time-ordered stream.
    """

    topic: str
    log_time_ns: int
    msgtype: str
    msg: Any
    bag_index: int = 0
    sequence: int = 0

    @property
    def log_time(self) -> float:
        """Log time in seconds."""
        return self.log_time_ns * 1e-9


def _fail(path: Path, what: str, err: BaseException) -> BagFormatError:
    detail = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
    return BagFormatError(f"{path}: {what}: {detail}")


class LogReader(ABC):
    """Base class of the log readers; use as a context manager.

    Parameters
    ----------
    path : str or Path
        The log file or ROS 2 bag folder.
    bag_index : int
        Its index when several logs are merged (tie-breaker after log time).
    """

    format_name: str = ""

    def __init__(self, path: str | Path, bag_index: int = 0, verify: bool = True) -> None:
        self.path = Path(path)
        self.bag_index = int(bag_index)
        #: check checksums (MCAP chunk CRCs) while reading
        self.verify = bool(verify)
        #: why the log ended early (a cut tail read up to its last complete chunk), or None
        self.truncated: str | None = None

    def __enter__(self) -> LogReader:
        try:
            self.open()
        except AssistDLOError:
            raise
        except Exception as err:
            raise _fail(self.path, f"cannot open {self.format_name} log", err) from err
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @abstractmethod
    def open(self) -> None: ...

    @abstractmethod
    def close(self) -> None: ...

    @abstractmethod
    def topics(self) -> dict[str, str]:
        """Topic -> message type of every topic in the log."""

    @abstractmethod
    def message_count(self) -> int:
        """Number of messages in the log."""

    @abstractmethod
    def topic_counts(self) -> dict[str, int]:
        """Topic -> number of messages (for :func:`assistdlo.io.audit.audit_streams`)."""

    @abstractmethod
    def time_range_ns(self) -> tuple[int, int] | None:
        """(first, last) log time of the messages, ns; None for an empty log.

        Known before any message is read (the ``log_range_s`` of
        :class:`assistdlo.io.audit.StampAudit`).
        """

    @abstractmethod
    def _iter(self, topics: set[str] | None) -> Iterator[tuple[str, int, str, Any]]:
        """(topic, log_time_ns, msgtype, decoded msg) in log-time order."""

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[LogMessage]:
        """Decoded messages of ``topics`` (all when None) in log-time order."""
        wanted = None if topics is None else set(topics)
        it = self._iter(wanted)
        seq = 0
        while True:
            try:
                topic, t_ns, msgtype, msg = next(it)
            except StopIteration:
                return
            except AssistDLOError:
                raise
            except Exception as err:
                if type(err).__name__ == "CRCValidationError" or "checksum mismatch" in str(err):
                    raise _fail(self.path, f"checksum (CRC) mismatch after {seq} messages, the file "
                                "is corrupt (--no-verify reads it anyway)", err) from err
                raise _fail(self.path, f"corrupt or truncated after {seq} messages", err) from err
            yield LogMessage(topic, int(t_ns), msgtype, msg, self.bag_index, seq)
            seq += 1


#: type stores built from the message definitions of the logs opened so far, keyed by
#: (ROS 2?, every connection's (type, definition format, definition, digest)); parsing the
#: definitions and generating the deserializers costs more than reading the sample trial, and
#: every log of a study carries the same definitions (least recently built dropped first)
_TYPESTORES: dict[tuple, Any] = {}
_TYPESTORE_CACHE_SIZE = 16
_IDL_SEP = "=" * 80 + "\n"


def log_typestore(connections: Sequence[Any], ros2: bool) -> Any:
    """The :class:`rosbags.typesys.store.Typestore` for a bag's connections, built once per definitions.

    As rosbags' ``AnyReader`` builds it: the types of the embedded message
    definitions (``.msg`` text or IDL) registered in an empty store, each
    connection's digest checked (ROS 1 md5, ROS 2 RIHS01); a bag without
    definitions uses :func:`~assistdlo.io.typestore.ros_typestore` (Noetic with
    ``tf2_msgs``, or Humble).

    Raises
    ------
    ValueError
        A digest that does not match its definition (the reader names the file).
    """
    from rosbags.interfaces import MessageDefinitionFormat
    from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore

    defined = [c for c in connections if c.msgdef.format != MessageDefinitionFormat.NONE]
    if not defined:
        return ros_typestore(2 if ros2 else 1)
    key = (ros2, tuple((c.msgtype, c.msgdef.format.name, c.msgdef.data, c.digest) for c in defined))
    store = _TYPESTORES.get(key)
    if store is not None:
        return store
    types: dict[str, Any] = {}
    digests: dict[str, str] = {}
    for c in defined:
        data = c.msgdef.data
        if c.msgdef.format == MessageDefinitionFormat.MSG:
            types.update(get_types_from_msg(data, c.msgtype))
        elif data.startswith(f"{_IDL_SEP}IDL: "):  # several IDL files, one per type
            for part in data.split(_IDL_SEP)[1:]:
                types.update(get_types_from_idl(part.split("\n", 1)[1]))
        else:
            types.update(get_types_from_idl(data))
        if c.digest:
            digests[c.msgtype] = c.digest
    store = get_typestore(Stores.EMPTY)
    store.register(types)
    for msgtype, want in digests.items():
        have = store.hash_rihs01(msgtype) if ros2 else store.generate_msgdef(msgtype)[1]
        if have != want:
            raise ValueError(f"Message type {msgtype!r} hash mismatch {have} != {want}")
    if len(_TYPESTORES) >= _TYPESTORE_CACHE_SIZE:
        _TYPESTORES.pop(next(iter(_TYPESTORES)))
    _TYPESTORES[key] = store
    return store


class RosbagsReader(LogReader):
    """ROS 1 bags and ROS 2 bag folders through rosbags' public ``Reader`` classes.

    ``rosbags.rosbag1.Reader`` or ``rosbags.rosbag2.Reader`` reads the raw
    messages (connection filtering skips the topics not asked for) and the
    log's cached :func:`log_typestore` decodes them (``deserialize_ros1`` /
    ``deserialize_cdr``).
    """

    format_name = "rosbag"
    #: ROS 2 bag (folder, or a bare rosbag2 ``.mcap``)
    ros2 = False

    def open(self) -> None:
        if self.ros2:
            from rosbags.rosbag2 import Reader
        else:
            from rosbags.rosbag1 import Reader
        self._reader = Reader(self.path)
        self._reader.open()
        self._is_open = True
        #: the rosbags type store that decodes this log's messages
        self.typestore = log_typestore(self._reader.connections, self.ros2)

    def close(self) -> None:
        if getattr(self, "_is_open", False):
            self._is_open = False
            self._reader.close()

    def topics(self) -> dict[str, str]:
        return {c.topic: normalise_msgtype(c.msgtype) for c in self._reader.connections}

    def message_count(self) -> int:
        return int(self._reader.message_count)

    def topic_counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for c in self._reader.connections:
            out[c.topic] = out.get(c.topic, 0) + int(c.msgcount)
        return out

    def time_range_ns(self) -> tuple[int, int] | None:
        if not self.message_count():
            return None
        return int(self._reader.start_time), int(self._reader.end_time) - 1  # rosbags: end + 1 ns

    def _iter(self, topics: set[str] | None) -> Iterator[tuple[str, int, str, Any]]:
        conns = [c for c in self._reader.connections if topics is None or c.topic in topics]
        if not conns:
            return
        decode = self.typestore.deserialize_cdr if self.ros2 else self.typestore.deserialize_ros1
        for conn, t_ns, raw in self._reader.messages(connections=conns):
            try:
                msg = decode(raw, conn.msgtype)
            except Exception as err:
                raise _fail(self.path, f"cannot decode {conn.msgtype} on topic {conn.topic!r} at "
                            f"log time {t_ns * 1e-9:.6f} s", err) from err
            yield conn.topic, t_ns, conn.msgtype, msg


class Rosbag1Reader(RosbagsReader):
    """ROS 1 bags through ``rosbags.rosbag1.Reader``."""


class Rosbag2Reader(RosbagsReader):
    """ROS 2 bag folders (sqlite3 or mcap storage) through ``rosbags.rosbag2.Reader``."""

    ros2 = True


class McapReader(LogReader):
    """Plain MCAP files via ``mcap`` with ros1, ros2 and protobuf decoders."""

    format_name = "MCAP"

    def open(self) -> None:
        from mcap.reader import make_reader

        self._fh = open(self.path, "rb")
        self._reader = make_reader(self._fh, decoder_factories=_decoder_factories(),
                                   validate_crcs=self.verify)
        self._linear = None
        try:
            self._summary = self._reader.get_summary()
        except Exception:  # a cut tail where the footer should be
            self._summary = None
        if self._summary is None:
            self._open_linear()
        else:
            self.profile = self._reader.get_header().profile

    def _open_linear(self) -> None:
        """No summary: scan the file linearly (killed recording, ``.partial``)."""
        from assistdlo.io.audit import DataWarning
        from assistdlo.io.mcap_stream import scan

        self._linear = scan(self.path, verify=self.verify)
        self.profile = self._linear.header.profile
        self.truncated = self._linear.end
        warnings.warn(f"{self.path}: MCAP has no summary ({self._linear.end}); read linearly: "
                      f"{self._linear.n_messages} complete messages, "
                      f"{self._linear.duration_s:.3f} s (`assistdlo recover` writes a complete file)",
                      DataWarning, stacklevel=2)

    def close(self) -> None:
        fh = getattr(self, "_fh", None)
        if fh is not None:
            fh.close()

    def _type_of(self, schema: Any) -> str:
        if schema is None:
            return ""
        return normalise_msgtype(schema.name) if schema.encoding.startswith("ros") else schema.name

    def topics(self) -> dict[str, str]:
        if self._linear is not None:
            schemas, channels = self._linear.schemas, self._linear.channels
        else:
            schemas, channels = self._summary.schemas, self._summary.channels
        return {c.topic: self._type_of(schemas.get(c.schema_id)) for c in channels.values()}

    def message_count(self) -> int:
        if self._linear is not None:
            return self._linear.n_messages
        stats = self._summary.statistics
        return int(stats.message_count) if stats is not None else -1

    def time_range_ns(self) -> tuple[int, int] | None:
        if self._linear is not None:
            times = self._linear.log_times_ns
            return (min(times), max(times)) if times else None
        stats = self._summary.statistics
        if stats is not None:
            return (int(stats.message_start_time), int(stats.message_end_time)) \
                if stats.message_count else None
        starts = [c.message_start_time for c in self._summary.chunk_indexes]
        ends = [c.message_end_time for c in self._summary.chunk_indexes]
        return (min(starts), max(ends)) if starts else None

    def topic_counts(self) -> dict[str, int]:
        """Per topic; a file whose summary has no statistics is counted by one linear pass."""
        if self._linear is None and self._summary.statistics is None:
            from assistdlo.io.mcap_stream import scan

            self._linear_counts = getattr(self, "_linear_counts", None) or scan(self.path, self.verify)
            found = self._linear_counts
        elif self._linear is not None:
            found = self._linear
        else:
            per_channel = self._summary.statistics.channel_message_counts
            out: dict[str, int] = {}
            for cid, c in self._summary.channels.items():
                out[c.topic] = out.get(c.topic, 0) + int(per_channel.get(cid, 0))
            return out
        out = {c.topic: 0 for c in found.channels.values()}
        for cid, n in found.channel_counts.items():
            out[found.channels[cid].topic] += n
        return out

    def _iter(self, topics: set[str] | None) -> Iterator[tuple[str, int, str, Any]]:
        if topics is not None and not topics:
            return
        if self._linear is not None:
            yield from self._iter_linear(topics)
            return
        for schema, channel, message, decoded in self._reader.iter_decoded_messages(
                topics=None if topics is None else sorted(topics), log_time_order=True):
            yield channel.topic, message.log_time, self._type_of(schema), decoded

    def _iter_linear(self, topics: set[str] | None) -> Iterator[tuple[str, int, str, Any]]:
        from mcap.exceptions import DecoderNotFoundError

        from assistdlo.io.mcap_stream import iter_records

        found = self._linear
        ids = None if topics is None else {i for i, c in found.channels.items() if c.topic in topics}
        decoders: dict[int, Any] = {}
        for schema, channel, message in iter_records(self.path, found, self.verify, ids):
            decode = decoders.get(channel.id)
            if decode is None:
                for factory in _decoder_factories():
                    decode = factory.decoder_for(channel.message_encoding, schema)
                    if decode is not None:
                        break
                else:
                    raise DecoderNotFoundError(f"no decoder for message encoding "
                                               f"{channel.message_encoding!r} on {channel.topic!r}")
                decoders[channel.id] = decode
            yield channel.topic, message.log_time, self._type_of(schema), decode(message.data)


def _decoder_factories() -> list[Any]:
    from mcap_protobuf.decoder import DecoderFactory as PbDecoder
    from mcap_ros1.decoder import DecoderFactory as Ros1Decoder
    from mcap_ros2.decoder import DecoderFactory as Ros2Decoder

    return [Ros1Decoder(), Ros2Decoder(), PbDecoder()]


#: detected format -> reader class
READERS: dict[str, type[LogReader]] = {
    "rosbag1": Rosbag1Reader,
    "rosbag2": Rosbag2Reader,
    "mcap": McapReader,
}


def _check_readable(path: Path, what: str) -> None:
    """A regular file we may read (a FIFO would block ``open`` forever)."""
    try:
        mode = path.stat().st_mode
    except PermissionError as err:
        raise BagFormatError(f"{path}: permission denied: cannot inspect the {what}") from err
    except OSError as err:
        raise BagFormatError(f"{path}: cannot inspect the {what}: {err.strerror or err}") from err
    if not stat.S_ISREG(mode):
        kind = ("a FIFO (named pipe)" if stat.S_ISFIFO(mode) else "a socket" if stat.S_ISSOCK(mode)
                else "a device" if stat.S_ISCHR(mode) or stat.S_ISBLK(mode) else "not a regular file")
        raise BagFormatError(f"{path}: the {what} is {kind}; a log must be a regular file or a "
                             "ROS 2 bag folder")
    if not os.access(path, os.R_OK):
        raise BagFormatError(f"{path}: permission denied: the {what} is not readable by this user "
                             f"(mode {stat.filemode(mode)})")


def detect_format(path: str | Path) -> str:
    """``'rosbag1'``, ``'rosbag2'`` or ``'mcap'`` from the magic bytes (or folder layout).

    Raises
    ------
    BagFormatError
        Missing, empty, unreadable (permissions), not a regular file (FIFO,
        device, socket) or of an unknown format; the message names ``path``.
    """
    path = Path(path)
    try:
        path.stat()
    except FileNotFoundError:
        pass
    except PermissionError as err:
        raise BagFormatError(f"{path}: permission denied: a folder on the way to the log is not "
                             "accessible to this user") from err
    except OSError as err:
        raise BagFormatError(f"{path}: cannot inspect the log: {err.strerror or err}") from err
    if path.is_dir():
        if not os.access(path, os.R_OK | os.X_OK):
            raise BagFormatError(f"{path}: permission denied: cannot list the bag folder")
        meta = path / "metadata.yaml"
        if meta.exists() or meta.is_symlink():
            for part in [meta, *sorted(p for p in path.iterdir() if p.suffix in (".db3", ".mcap"))]:
                _check_readable(part, "ROS 2 bag file")
            return "rosbag2"
        raise BagFormatError(f"{path}: folder is not a ROS 2 bag (no metadata.yaml)")
    if not path.exists() and not path.is_symlink():
        raise BagFormatError(f"{path}: log file does not exist")
    _check_readable(path, "log file")
    try:
        with open(path, "rb") as fh:
            head = fh.read(16)
    except OSError as err:  # a race with chmod, an I/O error
        raise BagFormatError(f"{path}: cannot read the log file: {err.strerror or err}") from err
    if not head:
        raise BagFormatError(f"{path}: log file is empty (0 bytes)")
    if head.startswith(_ROSBAG1_MAGIC):
        return "rosbag1"
    if head.startswith(_MCAP_MAGIC):
        return "mcap"
    raise BagFormatError(
        f"{path}: not a ROS 1 bag, ROS 2 bag folder or MCAP file (starts with {head[:8]!r}); "
        f"valid formats are {format_choices(READERS)}")


def open_log(path: str | Path, bag_index: int = 0, verify: bool = True) -> LogReader:
    """The right :class:`LogReader` for ``path``; use it in a ``with`` block.

    ``verify=False`` skips checksum validation (``--no-verify``).
    """
    return READERS[detect_format(path)](path, bag_index, verify)


def merge_messages(readers: Iterable[LogReader],
                   topics: Iterable[str] | None = None) -> Iterator[LogMessage]:
    """Merge open readers on ``(log_time_ns, bag_index, sequence)``."""
    wanted = None if topics is None else set(topics)
    streams = [r.messages(wanted) for r in readers]
    if len(streams) == 1:  # one log is in order already: no heap, no key per message
        yield from streams[0]
        return
    yield from heapq.merge(*streams, key=lambda m: (m.log_time_ns, m.bag_index, m.sequence))
