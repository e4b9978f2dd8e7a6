"""Stream and stamp audits of a log: what may make a replay silently wrong.

* :func:`audit_streams` -- expected streams (depth, camera_info, poses, ...)
  that are missing from the log or present with no message.
* :class:`StampAudit` -- per topic: zero (or non-finite) header stamps,
  stamps that go backwards, stamps far outside the log's time range. Each
  unusable stamp is replaced by the message's receive (log) time, and counted,
  so a VR stream stamped 0 or 2^31 s is still timed right and the summary says
  it happened.
* :class:`DataWarning` -- the warning category of every such finding; the CLI
  prints it, ``--strict`` turns it into an error (:func:`raise_if_strict`).

>>> audit = StampAudit(log_range_s=(100.0, 110.0), max_offset_s=5.0)
>>> audit.stamp("/vr/left", 0.0, 100.5)        # zero stamp: receive time is used
100.5
>>> audit.stamp("/vr/left", 2.0**31, 100.6)    # far outside the log: receive time
100.6
>>> audit.report()["/vr/left"]["zero"], audit.report()["/vr/left"]["out_of_range"]
(1, 1)
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from assistdlo.errors import BagFormatError

__all__ = ["DataWarning", "StampAudit", "StreamIssue", "audit_streams", "raise_if_strict", "warn"]


class DataWarning(UserWarning):
    """A result may be wrong: a missing stream, a corrupt frame, an unusable stamp, a cut log."""


def warn(message: str) -> None:
    """Emit ``message`` as a :class:`DataWarning` (the CLI prints it on stderr)."""
    warnings.warn(message, DataWarning, stacklevel=2)


@dataclass(frozen=True)
class StreamIssue:
    """An expected stream that is ``missing`` (no such topic) or ``empty`` (no message)."""

    role: str
    topic: str
    problem: str  # "missing" | "empty"

    def __str__(self) -> str:
        what = "is missing from the log" if self.problem == "missing" else "has no message"
        return f"expected {self.role} stream {self.topic!r} {what}"


def audit_streams(expected: Mapping[str, str], counts: Mapping[str, int]) -> list[StreamIssue]:
    """Expected streams that are absent or empty.

    Parameters
    ----------
    expected : {role: topic}
        E.g. ``{"left depth": "/left/depth", "left camera_info": ..., "left human pose": ...}``.
    counts : {topic: message count}
        Of the log (topics not in the log are absent).

    Returns
    -------
    list of StreamIssue
        In ``expected``'s order; empty when everything is there.
    """
    out = []
    for role, topic in expected.items():
        if topic not in counts:
            out.append(StreamIssue(role, topic, "missing"))
        elif counts[topic] <= 0:
            out.append(StreamIssue(role, topic, "empty"))
    return out


def raise_if_strict(problems: Iterable[object], strict: bool, where: str) -> list[str]:
    """Warn about each problem; with ``strict``, raise one :class:`BagFormatError` listing all."""
    texts = [str(p) for p in problems]
    if texts and strict:
        raise BagFormatError(f"{where}: " + "; ".join(texts) + " (--strict)")
    for text in texts:
        warnings.warn(f"{where}: {text}", DataWarning, stacklevel=2)
    return texts


_COUNTERS = ("messages", "zero", "non_finite", "out_of_range", "non_monotonic", "fallback")


class StampAudit:
    """Check header stamps per topic and fall back to the receive time where unusable.

    Parameters
    ----------
    log_range_s : (float, float), optional
        First and last log time of the log (s). Without it each stamp is
        compared with its own message's log time.
    max_offset_s : float
        A stamp further than this outside the range (or from its log time) is
        unusable (``replay.stamp_max_offset_s``).
    """

    def __init__(self, log_range_s: tuple[float, float] | None = None,
                 max_offset_s: float = 5.0) -> None:
        if not max_offset_s > 0:
            raise ValueError(f"max_offset_s must be > 0, got {max_offset_s!r}")
        self.log_range_s = log_range_s
        self.max_offset_s = float(max_offset_s)
        self._counts: dict[str, dict[str, int]] = {}
        self._last: dict[str, float] = {}

    def stamp(self, topic: str, stamp_s: float, log_time_s: float) -> float:
        """The time to use for one message (s): its header stamp, or its log time when unusable.

        Zero, negative and non-finite stamps and stamps outside the log's range
        by more than ``max_offset_s`` are unusable; a usable stamp earlier than
        the topic's previous one is kept and counted as ``non_monotonic``.
        """
        c = self._counts.get(topic)
        if c is None:  # (not setdefault: its default would be built for every message)
            c = self._counts[topic] = dict.fromkeys(_COUNTERS, 0)
        c["messages"] += 1
        lo, hi = self.log_range_s if self.log_range_s is not None else (log_time_s, log_time_s)
        bad = None
        if not math.isfinite(stamp_s):
            bad = "non_finite"
        elif stamp_s <= 0.0:
            bad = "zero"
        elif stamp_s < lo - self.max_offset_s or stamp_s > hi + self.max_offset_s:
            bad = "out_of_range"
        if bad is not None:
            c[bad] += 1
            c["fallback"] += 1
            used = float(log_time_s)
        else:
            used = float(stamp_s)
        last = self._last.get(topic)
        if last is not None and used < last:
            c["non_monotonic"] += 1
        self._last[topic] = used
        return used

    def report(self) -> dict[str, dict[str, int]]:
        """``{topic: {messages, zero, non_finite, out_of_range, non_monotonic, fallback}}`` (sorted)."""
        return {t: dict(self._counts[t]) for t in sorted(self._counts)}

    def problems(self) -> list[str]:
        """One sentence per topic with any finding (for warnings and ``--strict``)."""
        out = []
        for topic, c in self.report().items():
            found = [f"{c[k]} {k.replace('_', '-')}" for k in _COUNTERS[1:5] if c[k]]
            if found:
                out.append(f"topic {topic!r}: {', '.join(found)} header stamps of {c['messages']}"
                           + (f"; the receive time was used for {c['fallback']}" if c["fallback"] else ""))
        return out
