"""Log writers: ROS 1 bag, ROS 2 bag folders and MCAP with the ROS profiles.

All writers share one interface (:class:`LogWriter`): a context manager with
``write(topic, msgtype, t_ns, msg)``. Every file is written to a temporary
sibling and renamed into place when the ``with`` block exits cleanly, so an
error or an interrupt never leaves a half-written log. A write that fails for
lack of space (or quota, or a read-only disk) is one
:class:`~assistdlo.errors.InputError` naming the file, and the partial output
is removed.

:class:`McapRosWriter` can also write in place (``in_place=True``) with
:meth:`McapRosWriter.flush`: the session recorder's kill-safe ``.partial`` file.

ROS 1 bags are written uncompressed: Debian's ``rosbag`` 1.15 cannot read the
LZ4 chunks ``rosbags`` writes (see shared/NOTES.md).

>>> import tempfile, pathlib
>>> from assistdlo.io.messages import MessageFactory
>>> path = pathlib.Path(tempfile.mkdtemp()) / "a.bag"
>>> with open_writer(path, "bag") as w:
...     w.write("/flag", "std_msgs/msg/Bool", 10**9, MessageFactory(1).bool(True))
>>> path.exists()
True
"""

from __future__ import annotations

import contextlib
import os
from abc import ABC, abstractmethod
from collections.abc import Callable
from pathlib import Path
from typing import Any

from assistdlo.errors import InputError, format_choices
from assistdlo.files import atomic_path, disk_error
from assistdlo.io.typestore import msgdef, ros_typestore

__all__ = ["WRITER_FORMATS", "LogWriter", "McapRosWriter", "Ros1BagWriter", "Ros2BagWriter",
           "open_writer", "ros_version_of"]

#: Topics written as latched (ROS 1) so late subscribers get them.
LATCHED_TOPICS = ("/tf_static",)


class LogWriter(ABC):
    """Base class: write ROS messages (rosbags dataclasses) to one log file atomically.

    Parameters
    ----------
    path : str or Path
        Final path. The file appears there only after a clean ``__exit__``.
    """

    ros_version: int = 1
    is_dir: bool = False

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._stack = contextlib.ExitStack()
        self._tmp: Path | None = None
        self._connections: dict[str, Any] = {}
        self.store = ros_typestore(self.ros_version)

    #: write ``path`` itself instead of a temporary sibling (the caller names and renames it)
    in_place: bool = False

    def __enter__(self) -> LogWriter:
        if self.in_place:
            self._tmp = self.path
        else:
            self._tmp = self._stack.enter_context(atomic_path(self.path, is_dir=self.is_dir))
        try:
            self._open(self._tmp)
        except OSError as err:
            self._stack.__exit__(type(err), err, None)
            raise disk_error(self.path, err, self.path if self.in_place else None) from err
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            self._close()
        except OSError as err:  # a full disk while the end of the file is written
            self._stack.__exit__(type(err), err, None)
            raise disk_error(self.path, err, self.path if self.in_place else None) from err
        except BaseException as err:
            self._stack.__exit__(type(err), err, None)
            raise
        self._stack.__exit__(exc_type, exc, tb)

    def write(self, topic: str, msgtype: str, t_ns: int, msg: Any) -> None:
        """Write ``msg`` of ROS 2-style ``msgtype`` on ``topic`` at log time ``t_ns``.

        Raises
        ------
        InputError
            A type that differs from the topic's first one, or a failed write
            (full disk) naming the file.
        """
        if topic not in self._connections:
            self._connections[topic] = (msgtype, self._add_connection(topic, msgtype))
        known, conn = self._connections[topic]
        if known != msgtype:
            raise InputError(f"topic {topic!r} was opened with type {known!r}, got {msgtype!r}")
        try:
            self._write(conn, int(t_ns), msgtype, msg)
        except OSError as err:
            raise disk_error(self.path, err, self.path if self.in_place else None) from err

    @abstractmethod
    def _open(self, tmp: Path) -> None: ...

    @abstractmethod
    def _close(self) -> None: ...

    @abstractmethod
    def _add_connection(self, topic: str, msgtype: str) -> Any: ...

    @abstractmethod
    def _write(self, conn: Any, t_ns: int, msgtype: str, msg: Any) -> None: ...


class Ros1BagWriter(LogWriter):
    """A ROS 1 bag (format 2.0, uncompressed) via ``rosbags.rosbag1.Writer``."""

    ros_version = 1

    def _open(self, tmp: Path) -> None:
        from rosbags.rosbag1 import Writer

        self._writer = Writer(tmp)
        self._writer.open()

    def _close(self) -> None:
        self._writer.close()

    def _add_connection(self, topic: str, msgtype: str) -> Any:
        return self._writer.add_connection(
            topic, msgtype, typestore=self.store, latching=1 if topic in LATCHED_TOPICS else None)

    def _write(self, conn: Any, t_ns: int, msgtype: str, msg: Any) -> None:
        self._writer.write(conn, t_ns, bytes(self.store.serialize_ros1(msg, msgtype)))


class Ros2BagWriter(LogWriter):
    """A ROS 2 bag folder (rosbag2 metadata version 9), sqlite3 or mcap storage."""

    ros_version = 2
    is_dir = True

    def __init__(self, path: str | Path, storage: str = "sqlite3") -> None:
        if storage not in ("sqlite3", "mcap"):
            raise InputError(f"storage must be 'sqlite3' or 'mcap', got {storage!r}")
        super().__init__(path)
        self.storage = storage

    def _open(self, tmp: Path) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = StoragePlugin.SQLITE3 if self.storage == "sqlite3" else StoragePlugin.MCAP
        self._writer = Writer(tmp, version=9, storage_plugin=plugin)
        self._writer.open()

    def _close(self) -> None:
        self._writer.close()

    def _add_connection(self, topic: str, msgtype: str) -> Any:
        return self._writer.add_connection(topic, msgtype, typestore=self.store)

    def _write(self, conn: Any, t_ns: int, msgtype: str, msg: Any) -> None:
        self._writer.write(conn, t_ns, bytes(self.store.serialize_cdr(msg, msgtype)))


class McapRosWriter(LogWriter):
    """A plain MCAP file with the ``ros1`` or ``ros2`` profile (zstd chunks).

    Parameters
    ----------
    path : str or Path
    profile : {'ros1', 'ros2'}
    in_place : bool
        Write ``path`` directly (no temporary sibling, nothing renamed): the
        header is on disk at once and every :meth:`flush` ends a complete chunk
        there, so a killed process leaves a file that
        :func:`assistdlo.io.mcap_stream.recover` reads up to its last flush.
    """

    def __init__(self, path: str | Path, profile: str = "ros1", in_place: bool = False) -> None:
        if profile not in ("ros1", "ros2"):
            raise InputError(f"profile must be 'ros1' or 'ros2', got {profile!r}")
        self.ros_version = 1 if profile == "ros1" else 2
        super().__init__(path)
        self.profile = profile
        self.in_place = bool(in_place)
        self._seq = 0

    def _open(self, tmp: Path) -> None:
        from mcap.writer import Writer

        self._fh = open(tmp, "wb")
        self._writer = Writer(self._fh)
        self._writer.start(profile=self.profile, library="assistdlo")
        if self.in_place:
            self._fh.flush()  # the header is on disk from the start: never a 0-byte file

    def flush(self) -> None:
        """End the chunk in progress and hand everything to the OS (survives a SIGKILL)."""
        try:
            self._writer.flush()
        except OSError as err:
            raise disk_error(self.path, err, self.path if self.in_place else None) from err

    def _close(self) -> None:
        try:
            self._writer.finish()
            self._fh.flush()
            if self.in_place:
                os.fsync(self._fh.fileno())
        finally:
            try:
                self._fh.close()
            except OSError:
                pass  # the write error above is the one to report

    def _add_connection(self, topic: str, msgtype: str) -> Any:
        text, _ = msgdef(msgtype, self.ros_version)
        if self.ros_version == 1:
            name = msgtype.replace("/msg/", "/")
            schema = self._writer.register_schema(name, "ros1msg", text.encode())
            return self._writer.register_channel(topic, "ros1", schema)
        schema = self._writer.register_schema(msgtype, "ros2msg", text.encode())
        return self._writer.register_channel(topic, "cdr", schema)

    def _write(self, conn: Any, t_ns: int, msgtype: str, msg: Any) -> None:
        if self.ros_version == 1:
            data = bytes(self.store.serialize_ros1(msg, msgtype))
        else:
            data = bytes(self.store.serialize_cdr(msg, msgtype))
        self._seq += 1
        self._writer.add_message(conn, log_time=t_ns, data=data, publish_time=t_ns,
                                 sequence=self._seq)


#: format name -> (factory(path) -> LogWriter, description)
WRITER_FORMATS: dict[str, tuple[Callable[[Path], LogWriter], str]] = {
    "bag": (Ros1BagWriter, "ROS 1 bag (.bag)"),
    "mcap": (lambda p: McapRosWriter(p, "ros1"), "MCAP, ros1 profile (.mcap)"),
    "mcap-ros2": (lambda p: McapRosWriter(p, "ros2"), "MCAP, ros2 profile (.mcap)"),
    "ros2": (lambda p: Ros2BagWriter(p, "sqlite3"), "ROS 2 bag folder, sqlite3 storage"),
    "ros2-mcap": (lambda p: Ros2BagWriter(p, "mcap"), "ROS 2 bag folder, mcap storage"),
}


def open_writer(path: str | Path, fmt: str) -> LogWriter:
    """A :class:`LogWriter` for ``fmt`` (see :data:`WRITER_FORMATS`); use it in ``with``."""
    if fmt not in WRITER_FORMATS:
        raise InputError(f"log format must be {format_choices(WRITER_FORMATS)}, got {fmt!r}")
    return WRITER_FORMATS[fmt][0](Path(path))


def ros_version_of(fmt: str) -> int:
    """The ROS version whose messages a writer format takes."""
    return 2 if fmt in ("mcap-ros2", "ros2", "ros2-mcap") else 1
