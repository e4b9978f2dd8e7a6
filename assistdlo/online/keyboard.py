"""``--input keyboard``: drive the hands from a terminal (no Foxglove, no VR).

Keys (:data:`MOVE_KEYS`, :data:`ACTION_KEYS`; the terminal's key repeat keeps
a held key moving the hand at ``teleop.keyboard_speed_m_per_s``; each
press moves it for ``teleop.twist_timeout_s``, the hand then holds)::

    i / k   hand +x / -x (away from / towards the operator)
    j / l   hand +y / -y (left / right)
    u / o   hand up / down
    , / .   yaw left / right
    g       toggle the gripper          TAB  drive the other arm
    m       next assistance mode        SPACE stop (hold here)
    s y n   trial start / success / failure
    r       reset the rope (simulator)  e    emergency stop (latched)   c  release it

Keys arrive without Enter (cbreak mode, restored on close). Actions go
through the same calls as the Foxglove services
(:meth:`~assistdlo.online.foxglove_input.TeleopServer.call`), so a key and a
service record the same event.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from assistdlo.online.trial import TerminalKeys

if TYPE_CHECKING:
    from assistdlo.online.teleop import Teleop

__all__ = ["ACTION_KEYS", "HELP", "MOVE_KEYS", "KeyboardTeleop"]

#: key -> (unit velocity direction x, y, z, yaw)
MOVE_KEYS: dict[str, tuple[float, float, float, float]] = {
    "i": (1, 0, 0, 0), "k": (-1, 0, 0, 0), "j": (0, 1, 0, 0), "l": (0, -1, 0, 0),
    "u": (0, 0, 1, 0), "o": (0, 0, -1, 0), ",": (0, 0, 0, 1), ".": (0, 0, 0, -1),
}
#: key -> action name (the Foxglove services, plus gripper / arm / mode / stop)
ACTION_KEYS: dict[str, str] = {
    "g": "gripper", "\t": "switch_arm", "m": "mode", " ": "stop",
    "s": "start_trial", "y": "mark_success", "n": "mark_failure", "r": "reset_rope",
    "e": "emergency_stop", "c": "release_emergency_stop",
}
#: the key table for --help
HELP = ("keys: i/k +x/-x, j/l +y/-y, u/o up/down, ,/. yaw, g gripper, TAB other arm, m next mode, "
        "SPACE stop, s/y/n trial start/success/failure, r reset rope, e emergency stop (latched), "
        "c release it")


class KeyboardTeleop(TerminalKeys):
    """Read keys from a terminal on a background thread and drive a :class:`Teleop`.

    The terminal handling (cbreak mode, the reader thread, restoring the
    terminal) is :class:`~assistdlo.online.trial.TerminalKeys`'.

    Parameters
    ----------
    teleop : Teleop
    call : callable
        ``call(action)`` for the session actions (:data:`~assistdlo.online.teleop_actions.ACTIONS`
        and ``mode``), e.g. :func:`~assistdlo.online.teleop_actions.session_action` bound to the runner.
    stream : file, optional
        A TTY (default ``sys.stdin``); nothing is read when it is not one.
    poll_s : float
        Seconds between checks for the end of the session.
    """

    def __init__(self, teleop: Teleop, call: Callable[[str], Any], stream: Any = None,
                 poll_s: float = 0.1) -> None:
        super().__init__(None, stream, poll_s)
        self.teleop = teleop
        self.call = call
        self.speed = teleop.config.keyboard_speed_m_per_s
        #: keys handled (for tests and the session summary)
        self.keys = 0

    def press(self, ch: str) -> None:
        """Handle one key (also called by tests)."""
        tp = self.teleop
        if ch in MOVE_KEYS:
            x, y, z, yaw = MOVE_KEYS[ch]
            k = self.speed / tp.config.speed_scale
            tp.twist([x * k, y * k, z * k], yaw)
        elif ch in ACTION_KEYS:
            action = ACTION_KEYS[ch]
            if action == "gripper":
                tp.gripper()
            elif action == "switch_arm":
                tp.switch_arm()
            elif action == "stop":
                tp.twist([0.0, 0.0, 0.0], 0.0)
            else:
                self.call(action)
        else:
            return
        self.keys += 1

    def _read(self) -> None:
        import os
        import select

        fd = self.stream.fileno()
        while not self._stop.is_set():
            if select.select([fd], [], [], self.poll_s)[0]:
                for ch in os.read(fd, 64).decode(errors="ignore"):
                    self.press(ch if ch in ("\t", " ") else ch.lower())
