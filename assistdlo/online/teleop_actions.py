"""Session actions a person triggers: trial events, rope reset, emergency stop, next mode.

One implementation behind the Foxglove services
(:class:`~assistdlo.online.foxglove_input.TeleopServer`) and the keys of
``--input keyboard`` (:mod:`assistdlo.online.keyboard`), so both record the
same events: trial requests on ``/trial/events`` (``start``, ``success``,
``failure``), and the notes ``reset_rope``, ``emergency_stop`` and
``emergency_stop_released`` there too (trial analysis ignores names it does
not know), each at the next control tick.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from assistdlo.assist.modes import MODES
from assistdlo.errors import ConfigError, InputError

if TYPE_CHECKING:
    from assistdlo.online.runner import Runner
    from assistdlo.online.teleop import Teleop

__all__ = ["ACTIONS", "next_mode", "session_action"]

#: action name -> what it does
ACTIONS = {
    "start_trial": "start a trial (/trial/events 'start')",
    "mark_success": "end the trial as a success",
    "mark_failure": "end the trial as a failure",
    "reset_rope": "put the simulator's rope back where it started (grippers open)",
    "emergency_stop": "latch a hold: the arms stop until release_emergency_stop",
    "release_emergency_stop": "release the emergency stop (the hands restart from the arms' poses)",
}
_TRIAL = {"start_trial": "start", "mark_success": "success", "mark_failure": "failure"}


def next_mode(runner: Runner) -> str:
    """Request the mode after the current one (in ``MODES`` order); returns it."""
    current = runner.upcoming()[1]
    mode = MODES[(MODES.index(current) + 1) % len(MODES)] if current in MODES else MODES[0]
    return runner.set_param("mode", mode)


def session_action(runner: Runner | None, teleop: Teleop | None, name: str) -> tuple[bool, str]:
    """Run action ``name`` (:data:`ACTIONS`, or ``mode``) on a running session: ``(done, message)``."""
    if runner is None:
        return False, "the session has not started"
    try:
        if name in _TRIAL:
            runner.trial.request(_TRIAL[name])
            return True, f"trial {_TRIAL[name]} requested (recorded at the next control tick)"
        if name == "mode":
            return True, f"mode {next_mode(runner)} from the next control tick"
        if name == "reset_rope":
            from assistdlo.online.teleop import TeleopRobot

            if not isinstance(runner.robot, TeleopRobot):
                raise InputError("reset_rope needs the simulator with teleop input")
            runner.robot.request_reset_rope()
            runner.note("reset_rope")
            return True, "rope reset at the next control tick"
        if name in ("emergency_stop", "release_emergency_stop") and teleop is None:
            raise InputError(f"{name} needs teleop input (--input foxglove or keyboard)")
        if name == "emergency_stop":
            teleop.emergency_stop()
            runner.note("emergency_stop")
            return True, "emergency stop latched: the arms hold until release_emergency_stop"
        if name == "release_emergency_stop":
            teleop.release()
            runner.note("emergency_stop_released")
            return True, "emergency stop released"
    except (InputError, ConfigError) as err:
        return False, str(err)
    return False, f"unknown action {name!r}"
