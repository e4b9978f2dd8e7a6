"""The project's exception hierarchy.

Every error AssistDLO raises on purpose is an :class:`AssistDLOError`. Errors
caused by what the caller passed in (a file, a field, an argument) are
:class:`InputError` and therefore also :class:`ValueError`, so generic callers
can catch them the usual way. Messages name the offending file, field or
argument, the value received and what would have been valid.

Third-party failures are wrapped with ``raise ... from err`` so the original
traceback is kept.
"""

from __future__ import annotations

from collections.abc import Iterable

__all__ = [
    "AssistDLOError",
    "BackendUnavailable",
    "BagFormatError",
    "ConfigError",
    "InputError",
    "MissingTopicError",
    "MissingTransformError",
    "SolverError",
    "SystemLibraryMissing",
    "format_choices",
]


class AssistDLOError(Exception):
    """Base class of every error AssistDLO raises on purpose."""


class InputError(AssistDLOError, ValueError):
    """Bad input: a wrong shape, dtype, range, file content or argument."""


class ConfigError(InputError):
    """A parameter file or override names an unknown field or a bad value."""


class BagFormatError(InputError):
    """A log file (ROS 1 bag, ROS 2 bag, MCAP) is corrupt, empty or unsupported."""


class MissingTopicError(BagFormatError):
    """A topic the topic map needs is absent from a log file."""


class MissingTransformError(InputError):
    """A transform between two frames is not available at the requested time."""


class BackendUnavailable(AssistDLOError, ImportError):
    """An optional backend (segmenter, QP solver, log format, robot) is not installed."""


class SystemLibraryMissing(BackendUnavailable):
    """A Python dependency is installed but a system library it loads is not (``make sysdeps``)."""


class SolverError(AssistDLOError):
    """A numerical solver failed in a way the caller cannot recover from."""


def format_choices(choices: Iterable[object]) -> str:
    """Render valid choices for an error message, e.g. ``'a', 'b' or 'c'``."""
    items = [repr(c) for c in choices]
    if not items:
        return "(none)"
    if len(items) == 1:
        return items[0]
    return ", ".join(items[:-1]) + " or " + items[-1]
