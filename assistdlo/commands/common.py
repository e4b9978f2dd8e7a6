"""Checks shared by the subcommands: each bad argument is one :class:`InputError` naming it.

Not a subcommand (``assistdlo.cli.COMMANDS`` does not list it).
"""

from __future__ import annotations

import math

from assistdlo.errors import InputError

__all__ = ["check_positive", "check_seed"]


def check_seed(value: object, flag: str = "--seed") -> int:
    """Return ``value`` as a seed: a non-negative integer (what ``numpy.random.default_rng`` takes).

    Raises
    ------
    InputError
        Naming ``flag``, the value and the valid range.
    """
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise InputError(f"{flag} must be a non-negative integer (0, 1, 2, ...), got {value!r}")
    return value


def check_positive(value: float | None, flag: str, unit: str = "") -> float | None:
    """Return ``value`` unchanged when it is ``None`` or a finite number > 0.

    Raises
    ------
    InputError
        Naming ``flag``, the value and the valid range.
    """
    if value is None:
        return None
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        suffix = f" {unit}" if unit else ""
        raise InputError(f"{flag} must be a finite number > 0{suffix}, got {value!r}")
    return value
