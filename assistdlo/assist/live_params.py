"""Live parameters: the tunables a person may change during a session, validated, logged, replayed.

A change is requested by name (the Foxglove parameter name, e.g.
``sa_cbf.gamma``) with a value. :func:`validate` checks it with the parameter's
declared range (``P()`` in :mod:`assistdlo.params`) and returns the new
parameters, or raises :class:`~assistdlo.errors.ConfigError` saying what is
valid. The runner applies an accepted change at its next tick and writes it on
``/trial/events`` as ``param <json>`` one nanosecond before that tick
(:func:`event_text`), so a replay that sees the event first (:func:`apply_param_event`)
steps the assistance with the same parameters from the same tick on.
Trial analysis ignores event names it does not know, so these events do not
disturb the trial's segmentation.

Live names (:data:`LIVE`)
-------------------------
``mode``
    the assistance mode (applied through the mode topic, as ``--switch`` is);
``sa_cbf.gamma``, ``sa_cbf.sigma_m``, ``sa_cbf.zeta_m``, ``sa_cbf.epsilon_m``, ``sa_cbf.funnels``
    SA-CBF barrier gain, funnel width and depth, safety margin, funnel set;
``sa_lb.h``, ``sa_lb.c``, ``sa_lb.r``
    SA-LB's blend sigmoid (distance scale, steepness, centre);
``sa_cbf.engagement_radius_m``
    the distance below which assistance engages;
``online.scripted_operator``
    the scripted VR operator on (true) or off (false; the teleop input drives).

Applying a tunable rebuilds both arms' modes with the new parameters, exactly
as a live mode switch does (:meth:`~assistdlo.assist.bimanual.BimanualAssist.set_mode`):
each arm continues from its last command at the usual rate limits (no jump),
targets and solver warm starts start afresh.
"""

from __future__ import annotations

import json
import math
from typing import Any, Protocol, Self, TypeVar

from assistdlo.assist.modes import MODES
from assistdlo.assist.params import AssistConfig
from assistdlo.errors import ConfigError, format_choices

__all__ = ["EVENT_PREFIX", "LIVE", "TUNABLES", "apply_param_event", "apply_to_loop", "current_values",
           "event_text", "parse_event", "validate"]

#: live tunables: Foxglove parameter name -> (params section, field)
TUNABLES: dict[str, tuple[str, str]] = {
    "sa_cbf.gamma": ("sa_cbf", "gamma"),
    "sa_cbf.sigma_m": ("sa_cbf", "sigma_m"),
    "sa_cbf.zeta_m": ("sa_cbf", "zeta_m"),
    "sa_cbf.epsilon_m": ("sa_cbf", "epsilon_m"),
    "sa_cbf.funnels": ("sa_cbf", "funnels"),
    "sa_cbf.engagement_radius_m": ("sa_cbf", "engagement_radius_m"),
    "sa_lb.h": ("sa_lb", "h"),
    "sa_lb.c": ("sa_lb", "c"),
    "sa_lb.r": ("sa_lb", "r"),
}
#: every live name: the mode, the tunables, the scripted operator switch
LIVE: tuple[str, ...] = ("mode", *TUNABLES, "online.scripted_operator")
#: prefix of a parameter event on /trial/events
EVENT_PREFIX = "param "


class Tunable(AssistConfig, Protocol):
    """Parameters a live change applies to: the assist sections and a checked ``replace``.

    ``replace(**{section: {field: value}})`` returns a copy with that field
    changed, checked against its declared range (``ConfigError``), as
    :meth:`assistdlo.params.Params.replace` does.
    """

    def replace(self, **sections: Any) -> Self: ...


T = TypeVar("T", bound=Tunable)


def validate(params: T, name: str, value: Any) -> tuple[T, Any]:
    """Check one live change; returns ``(new params, value as stored)``.

    ``mode`` and ``online.scripted_operator`` leave ``params`` unchanged (the
    runner and the robot hold them).

    Raises
    ------
    ConfigError
        Unknown name, wrong type, or a value outside the parameter's declared range.
    """
    if name == "mode":
        if not isinstance(value, str) or value.lower() not in MODES:
            raise ConfigError(f"live parameter 'mode' must be {format_choices(MODES)}, got {value!r}")
        return params, value.lower()
    if name == "online.scripted_operator":
        if not isinstance(value, bool):
            raise ConfigError(f"live parameter 'online.scripted_operator' must be true or false, got {value!r}")
        return params, value
    if name not in TUNABLES:
        raise ConfigError(f"live parameter must be {format_choices(LIVE)}, got {name!r}")
    section, fld = TUNABLES[name]
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"live parameter {name!r} must be finite, got {value!r}")
    new = params.replace(**{section: {fld: value}})  # ConfigError names the range
    return new, getattr(getattr(new, section), fld)


def current_values(params: AssistConfig, mode: str, scripted: bool) -> dict[str, Any]:
    """Every live parameter's current value (for the Foxglove parameter list)."""
    out: dict[str, Any] = {"mode": mode}
    for name, (section, fld) in TUNABLES.items():
        out[name] = getattr(getattr(params, section), fld)
    out["online.scripted_operator"] = bool(scripted)
    return out


def event_text(name: str, value: Any) -> str:
    """The ``/trial/events`` text of an accepted change (lower case: the log reader lower-cases events)."""
    return EVENT_PREFIX + json.dumps({"name": name, "value": value}, sort_keys=True).lower()


def parse_event(text: str) -> tuple[str, Any] | None:
    """``(name, value)`` of a parameter event, None for any other event text."""
    if not isinstance(text, str) or not text.startswith(EVENT_PREFIX):
        return None
    try:
        data = json.loads(text[len(EVENT_PREFIX):])
    except json.JSONDecodeError:
        return None
    if not isinstance(data, dict) or "name" not in data or "value" not in data:
        return None
    return str(data["name"]), data["value"]


def apply_to_loop(loop: Any, params: Tunable) -> None:
    """Give an :class:`~assistdlo.loop.AssistLoop` new parameters: rebuild both arms' modes."""
    loop.params = params
    loop.assist.params = params
    loop.assist.set_mode(loop.assist.mode)


def apply_param_event(loop: Any, text: str) -> bool:
    """Replay side: apply the parameter event ``text`` to ``loop``; False when ``text`` is another event.

    ``mode`` is skipped (the mode topic carries it; a counterfactual replay
    keeps its own mode) and so is ``online.scripted_operator`` (the recorded
    human input already is what drove the session). The hook in
    :meth:`assistdlo.replay.session.ReplaySession.on_trial`::

        for r in self.runs:
            if not apply_param_event(r.loop, ev.value):
                r.stats.events.append((ev.t, ev.value))
    """
    parsed = parse_event(text)
    if parsed is None:
        return False
    name, value = parsed
    if name in TUNABLES:
        new, _ = validate(loop.params, name, value)
        apply_to_loop(loop, new)
    return True
