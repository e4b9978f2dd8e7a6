"""Trial events and metadata of an online session: ``start``, the outcome, safety stops.

What a session writes (``/trial/events`` and ``/trial/meta``, read back by
replay and :mod:`assistdlo.analysis.trialtable`):

* ``/trial/meta`` (JSON: participant, expertise, rope, mode, trial, ...) at the first tick;
* ``start`` at the first tick (``start_on="session"``, the default) or when the
  operator starts a trial (``start_on="operator"``: a key, or ``start`` on the
  ROS topic ``/trial/outcome``);
* ``success`` / ``failure`` from the operator: a key in the terminal, the ROS
  topic ``/trial/outcome`` (``std_msgs/String``), or in simulation the scripted
  operator's own judgement (:class:`LiftJudge`). An outcome judged after the
  fact carries the stamp of the moment the judged state began;
* ``safety_stop`` when the human-input watchdog trips (the arm holds its pose).

Requests may come from any thread (:meth:`TrialEvents.request`); the runner
applies them at its next tick (:meth:`TrialEvents.poll`), so events are in the
recording's time line.
"""

from __future__ import annotations

import contextlib
import sys
import threading
from typing import TYPE_CHECKING, Any

from assistdlo.errors import InputError, format_choices

if TYPE_CHECKING:
    from assistdlo.online.interface import Recorder

__all__ = ["EVENTS", "KEYS", "HeldJudge", "LiftJudge", "TerminalKeys", "TrialEvents"]

EVENTS = ("start", "success", "failure", "safety_stop")
#: terminal keys of the operator (and what they record)
KEYS = {"s": "start", "y": "success", "n": "failure"}


class TrialEvents:
    """The trial state of one session and its events.

    Parameters
    ----------
    meta : dict, optional
        Trial metadata for ``/trial/meta`` (JSON values).
    start_on : {'session', 'operator'}
        ``session``: a trial starts at the first tick; ``operator``: on request.
    """

    def __init__(self, meta: dict[str, Any] | None = None, start_on: str = "session") -> None:
        if start_on not in ("session", "operator"):
            raise InputError(f"start_on must be 'session' or 'operator', got {start_on!r}")
        self.meta = {k: v for k, v in (meta or {}).items() if v is not None}
        self.start_on = start_on
        self._lock = threading.Lock()
        self._pending: list[tuple[str, float | None]] = []
        self._begun = False
        self.open = False
        #: every event recorded, as (session time s, name)
        self.events: list[tuple[float, str]] = []
        #: requests that made no sense at the time (e.g. an outcome with no trial open)
        self.ignored: list[tuple[float, str]] = []

    def request(self, name: str, stamp: float | None = None) -> None:
        """Ask for event ``name`` (thread-safe); ``stamp``: when the judged state began."""
        name = str(name).strip().lower()
        if name not in EVENTS:
            raise InputError(f"trial event must be {format_choices(EVENTS)}, got {name!r}")
        with self._lock:
            self._pending.append((name, stamp))

    def begin(self, t: float, recorder: Recorder | None) -> list[tuple[float, str]]:
        """The session's first tick: metadata, and ``start`` unless the operator starts trials.

        Returns the events recorded (none after the first call).
        """
        if self._begun:
            return []
        self._begun = True
        if recorder is not None and self.meta:
            recorder.meta(t, self.meta)
        return [self._emit(t, "start", recorder)] if self.start_on == "session" else []

    def poll(self, t: float, recorder: Recorder | None) -> list[tuple[float, str]]:
        """Apply the pending requests at tick ``t``; returns the events recorded."""
        with self._lock:
            pending, self._pending = self._pending, []
        out = []
        for name, stamp in pending:
            when = t if stamp is None else min(float(stamp), t)
            if name in ("success", "failure", "safety_stop") and not self.open:
                self.ignored.append((when, name))
                continue
            out.append(self._emit(when, name, recorder))
        return out

    def _emit(self, t: float, name: str, recorder: Recorder | None) -> tuple[float, str]:
        if name == "start":
            self.open = True
        elif name in ("success", "failure"):
            self.open = False
        if recorder is not None:
            recorder.event(t, name)
        self.events.append((t, name))
        return t, name


class HeldJudge:
    """Success once a judged state has lasted ``hold_s``; the success is stamped when it began.

    Parameters
    ----------
    hold_s : float
        s.
    """

    def __init__(self, hold_s: float) -> None:
        self.hold_s = float(hold_s)
        self._since: float | None = None
        self.judged = False

    @property
    def streak(self) -> bool:
        """The judged state holds now (not yet long enough, or judged)."""
        return self._since is not None

    def update_state(self, t: float, held: bool) -> float | None:
        """Feed tick ``t`` with whether the state holds; returns the success stamp once."""
        if self.judged:
            return None
        if not held:
            self._since = None
            return None
        if self._since is None:
            self._since = t
        if t - self._since >= self.hold_s - 1e-9:
            self.judged = True
            return self._since
        return None


class LiftJudge(HeldJudge):
    """The scripted operator's judgement: success once the rope is held up long enough.

    The state judged is "every arm holds a rope segment lifted at least
    ``lift_m`` above where it rested". Once it has lasted ``hold_s``, the
    success is stamped when the state began.

    Parameters
    ----------
    lift_m : float
        m, ``online.judge_lift_m``.
    hold_s : float
        s, ``online.judge_hold_s``.
    """

    def __init__(self, lift_m: float, hold_s: float) -> None:
        super().__init__(hold_s)
        self.lift_m = float(lift_m)

    def update(self, t: float, lifts_m: dict[str, float | None]) -> float | None:
        """Feed tick ``t`` with each arm's current lift (None: holds nothing); returns a success stamp once."""
        held = bool(lifts_m) and all(v is not None and v >= self.lift_m for v in lifts_m.values())
        return self.update_state(t, held)


class TerminalKeys:
    """Read the operator's keys (:data:`KEYS`) from a terminal on a background thread.

    Does nothing when stdin is not a TTY. The terminal is put in cbreak mode
    (keys arrive without Enter) and restored by :meth:`close`.
    """

    def __init__(self, trial: TrialEvents, stream: Any = None, poll_s: float = 0.1) -> None:
        self.trial = trial
        self.stream = stream if stream is not None else sys.stdin
        self.poll_s = poll_s
        self._stop = threading.Event()
        self._saved = None
        self._thread: threading.Thread | None = None
        self.active = bool(getattr(self.stream, "isatty", lambda: False)())

    def start(self) -> TerminalKeys:
        if not self.active:
            return self
        import termios
        import tty

        fd = self.stream.fileno()
        with contextlib.suppress(termios.error):
            self._saved = termios.tcgetattr(fd)
            tty.setcbreak(fd)
        self._thread = threading.Thread(target=self._read, name="trial-keys", daemon=True)
        self._thread.start()
        return self

    def _read(self) -> None:
        import os
        import select

        fd = self.stream.fileno()
        while not self._stop.is_set():
            ready, _, _ = select.select([fd], [], [], self.poll_s)
            if not ready:
                continue
            ch = os.read(fd, 1).decode(errors="ignore").lower()
            if ch in KEYS:
                self.trial.request(KEYS[ch])

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        if self._saved is not None:
            import termios

            with contextlib.suppress(termios.error):
                termios.tcsetattr(self.stream.fileno(), termios.TCSADRAIN, self._saved)
            self._saved = None
