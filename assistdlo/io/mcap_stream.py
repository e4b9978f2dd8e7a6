"""Linear MCAP reading for files without a summary: killed recordings, ``.partial`` files.

A writer that dies (SIGKILL, power loss, full disk) leaves an MCAP without its
summary section and often with a cut last record. ``mcap``'s seeking reader
cannot index such a file; :class:`mcap.stream_reader.StreamReader` reads it
record by record, and a chunk is only handed out once it was read whole
(``breakup_chunk`` decompresses and checks it first), so everything up to the
last complete chunk is recovered and the cut tail is reported, never guessed.

* :func:`scan` reads the file once without decoding any message: schemas,
  channels, header, the log time of every complete message and where it ended.
* :func:`iter_records` streams the messages again in **log-time order**
  (ties in file order), buffering only those that were written out of order.
* :func:`recover` copies every complete record into a new, complete MCAP
  (with summary, chunk indexes and statistics) written atomically.

>>> import io, tempfile, pathlib
>>> from mcap.writer import Writer
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> with open(d / "cut.mcap", "wb") as fh:
...     w = Writer(fh); w.start("ros1", "doc")
...     s = w.register_schema("std_msgs/String", "ros1msg", b"string data")
...     c = w.register_channel("/a", "ros1", s)
...     w.add_message(c, log_time=1, data=b"\\x01\\x00\\x00\\x00x", publish_time=1)
...     w.flush()   # a complete chunk, then the writer "dies": no summary
>>> scan(d / "cut.mcap").n_messages
1
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from assistdlo.errors import BagFormatError

__all__ = ["LinearScan", "iter_records", "recover", "scan"]


@dataclass
class LinearScan:
    """What a linear read of an MCAP found.

    Attributes
    ----------
    header : mcap Header or None
    schemas, channels : dict[int, record]
        By id, as the file defines them.
    log_times_ns : list[int]
        Log time of every complete message, in file order.
    channel_counts : dict[int, int]
        Complete messages per channel id.
    end : str or None
        Why reading stopped before a footer (``None``: the file is complete).
    has_summary : bool
        A footer was read (the file was closed cleanly).
    """

    header: Any = None
    schemas: dict[int, Any] = field(default_factory=dict)
    channels: dict[int, Any] = field(default_factory=dict)
    log_times_ns: list[int] = field(default_factory=list)
    channel_counts: dict[int, int] = field(default_factory=dict)
    end: str | None = None
    has_summary: bool = False
    attachments: list[Any] = field(default_factory=list)
    metadata: list[Any] = field(default_factory=list)

    @property
    def n_messages(self) -> int:
        return len(self.log_times_ns)

    @property
    def duration_s(self) -> float:
        """Span of the complete messages' log times (0 without two messages)."""
        if len(self.log_times_ns) < 2:
            return 0.0
        return (max(self.log_times_ns) - min(self.log_times_ns)) * 1e-9


def _crc_error() -> type:
    from mcap.stream_reader import CRCValidationError

    return CRCValidationError


def _records(path: Path, verify: bool, fh: Any) -> Iterator[Any]:
    """Records of ``fh`` in file order; the last item is ``('end', reason or None)``."""
    from mcap.exceptions import RecordLengthLimitExceeded
    from mcap.stream_reader import StreamReader

    src = _Source(fh)
    reader = StreamReader(src, validate_crcs=verify)
    crc_error = _crc_error()
    try:
        yield from reader.records
    except crc_error as err:
        raise BagFormatError(f"{path}: MCAP CRC check failed ({err}); the file is corrupt "
                             "(read it anyway with --no-verify)") from err
    except Exception as err:
        detail = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        # a cut tail (the writer died there): a read ran into the end of the file, or the
        # last length field is garbage; anything else is a complete record that is damaged
        if src.short_read or isinstance(err, RecordLengthLimitExceeded):
            yield ("end", f"incomplete record after the last complete chunk ({detail})")
            return
        raise BagFormatError(f"{path}: corrupt MCAP record ({type(err).__name__}: {detail})") from err
    yield ("end", None)


class _Source:
    """The file as StreamReader reads it, remembering whether a read hit the end of the file."""

    def __init__(self, fh: Any) -> None:
        self._fh = fh
        self.short_read = False

    def read(self, n: int = -1) -> bytes:
        data = self._fh.read(n)
        if n is not None and n >= 0 and len(data) < n:
            self.short_read = True
        return data


def scan(path: str | Path, verify: bool = True) -> LinearScan:
    """Read ``path`` linearly once (no message is decoded); see :class:`LinearScan`.

    Raises
    ------
    BagFormatError
        Not an MCAP file, or a CRC mismatch (with ``verify``).
    """
    from mcap.records import Attachment, Channel, Footer, Header, Message, Metadata, Schema

    path = Path(path)
    out = LinearScan()
    with open(path, "rb") as fh:
        for rec in _records(path, verify, fh):
            if isinstance(rec, tuple):
                out.end = rec[1]
            elif isinstance(rec, Message):
                out.log_times_ns.append(int(rec.log_time))
                out.channel_counts[rec.channel_id] = out.channel_counts.get(rec.channel_id, 0) + 1
            elif isinstance(rec, Schema):
                out.schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                out.channels[rec.id] = rec
            elif isinstance(rec, Header):
                out.header = rec
            elif isinstance(rec, Footer):
                out.has_summary = True
            elif isinstance(rec, Attachment):
                out.attachments.append(rec)
            elif isinstance(rec, Metadata):
                out.metadata.append(rec)
    if out.header is None:
        raise BagFormatError(f"{path}: not an MCAP file (no header record)")
    if out.end is None and not out.has_summary:
        out.end = "no footer (the writer did not finish)"
    return out


def iter_records(path: str | Path, found: LinearScan, verify: bool = True,
                 channel_ids: set[int] | None = None) -> Iterator[tuple[Any, Any, Any]]:
    """``(schema, channel, message)`` of the complete messages in log-time order.

    ``found`` is :func:`scan`'s result for the same file; it fixes the order
    (log time, then position in the file), so a message written early is held
    back only until every message before it in that order was yielded.
    """
    from mcap.records import Message

    path = Path(path)
    times = found.log_times_ns
    order = sorted(range(len(times)), key=lambda i: (times[i], i))
    rank = [0] * len(order)
    for r, i in enumerate(order):
        rank[i] = r
    waiting: dict[int, Any] = {}
    nxt = 0
    ordinal = 0
    with open(path, "rb") as fh:
        for rec in _records(path, verify, fh):
            if not isinstance(rec, Message):
                continue
            if ordinal >= len(rank):
                break
            waiting[rank[ordinal]] = rec
            ordinal += 1
            while nxt in waiting:
                msg = waiting.pop(nxt)
                nxt += 1
                if channel_ids is None or msg.channel_id in channel_ids:
                    ch = found.channels[msg.channel_id]
                    yield found.schemas.get(ch.schema_id), ch, msg
    if nxt != len(rank):  # pragma: no cover - the file changed between the two reads
        raise BagFormatError(f"{path}: the file changed while it was read "
                             f"({nxt} of {len(rank)} messages)")


def recover(src: str | Path, out: str | Path, verify: bool = True) -> LinearScan:
    """Write every complete message of ``src`` into a complete MCAP ``out``.

    Schemas, channels (ids, metadata), header profile and library, message
    log/publish times, sequences and payloads are copied unchanged, in log-time
    order, with chunk indexes, statistics and a summary; attachments and
    metadata records that were complete are kept. ``out`` is written to a
    temporary sibling and renamed (:func:`assistdlo.files.atomic_path`).

    Returns
    -------
    LinearScan
        What was found in ``src`` (``end`` says where reading stopped).
    """
    from mcap.writer import Writer

    from assistdlo.files import atomic_path, disk_error

    src, out = Path(src), Path(out)
    if out.exists() and out.resolve() == src.resolve():
        raise BagFormatError(f"{out}: the output must differ from the file being recovered")
    found = scan(src, verify)
    try:
        with atomic_path(out) as tmp, open(tmp, "wb") as fh:
            w = Writer(fh)
            w.start(profile=found.header.profile, library=found.header.library)
            schema_ids = {0: 0}
            for sid in sorted(found.schemas):
                s = found.schemas[sid]
                schema_ids[sid] = w.register_schema(s.name, s.encoding, s.data)
            channel_ids = {}
            for cid in sorted(found.channels):
                c = found.channels[cid]
                channel_ids[cid] = w.register_channel(c.topic, c.message_encoding,
                                                      schema_ids.get(c.schema_id, 0), c.metadata)
            for _schema, _ch, m in iter_records(src, found, verify):
                w.add_message(channel_ids[m.channel_id], log_time=m.log_time, data=m.data,
                              publish_time=m.publish_time, sequence=m.sequence)
            for a in found.attachments:
                w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
            for md in found.metadata:
                w.add_metadata(md.name, dict(md.metadata))
            w.finish()
            fh.flush()
            os.fsync(fh.fileno())
    except OSError as err:
        raise disk_error(out, err) from err
    return found
