"""Declaring parameters: :func:`P` (a dataclass field with unit, source, rationale and valid range) and
the checks of a value against its declaration.

Base layer: it imports only :mod:`assistdlo.errors`, so every package's section module
(``assistdlo/<package>/params.py``) can declare its fields with :func:`P` and
:mod:`assistdlo.params` can gather those sections without an import cycle.
"""

from __future__ import annotations

import dataclasses
from dataclasses import field
from typing import Any

from assistdlo.errors import ConfigError, format_choices

__all__ = ["P", "check_range", "valid_range"]


def P(default: Any, unit: str, source: str, doc: str, choices: tuple | None = None, *,
      gt: float | None = None, ge: float | None = None, lt: float | None = None,
      le: float | None = None, odd: bool = False) -> Any:
    """Declare a parameter field with its unit, source and a one-line rationale.

    ``choices`` lists the valid values (any type); ``gt``/``ge`` (strict/inclusive
    lower bound), ``lt``/``le`` (upper bound) and ``odd`` (an odd integer, e.g. a
    kernel size) declare the valid range of a number. :func:`load_params` checks
    the default and every TOML or override value against them.
    """
    meta: dict[str, Any] = {"unit": unit, "source": source, "doc": doc}
    if choices is not None:
        meta["choices"] = choices
    if (gt is not None and ge is not None) or (lt is not None and le is not None):
        raise TypeError("give at most one lower bound (gt or ge) and one upper bound (lt or le)")
    bounds = {k: v for k, v in (("gt", gt), ("ge", ge), ("lt", lt), ("le", le)) if v is not None}
    if bounds:
        meta["range"] = bounds
    if odd:
        meta["odd"] = True
    if isinstance(default, (list, dict)):
        raise TypeError("parameters must be immutable: use a tuple")
    return field(default=default, metadata=meta)


_OPS = {"gt": (">", lambda v, b: v > b), "ge": (">=", lambda v, b: v >= b),
        "lt": ("<", lambda v, b: v < b), "le": ("<=", lambda v, b: v <= b)}


def _bounds_text(fld: dataclasses.Field) -> str:
    """``"> 0"``, ``">= 1"``, ``"in [0, 1]"``, ``"in (0, 1]"`` or ``""``."""
    bounds = fld.metadata.get("range", {})
    lo = next(((k, v) for k, v in bounds.items() if k in ("gt", "ge")), None)
    hi = next(((k, v) for k, v in bounds.items() if k in ("lt", "le")), None)
    if lo and hi:
        return f"in {'(' if lo[0] == 'gt' else '['}{lo[1]:g}, {hi[1]:g}{')' if hi[0] == 'lt' else ']'}"
    return " ".join(f"{_OPS[k][0]} {v:g}" for k, v in bounds.items())


def valid_range(fld: dataclasses.Field) -> str:
    """A parameter's declared valid values in words (``"> 0"``, ``"odd, >= 1"``, ``"'a' or 'b'"``), or ``""``."""
    parts = []
    if choices := fld.metadata.get("choices"):
        parts.append(format_choices(choices))
    if fld.metadata.get("odd"):
        parts.append("odd")
    if bounds := _bounds_text(fld):
        parts.append(bounds)
    return ", ".join(parts)


def check_range(where: str, fld: dataclasses.Field, value: Any) -> None:
    """Raise a ConfigError when ``value`` is not among the field's choices or outside its range."""
    choices = fld.metadata.get("choices")
    if choices and value not in choices:
        raise ConfigError(f"{where} must be {format_choices(choices)}, got {value!r}")
    bounds = fld.metadata.get("range", {})
    odd = fld.metadata.get("odd", False)
    if all(_OPS[k][1](value, b) for k, b in bounds.items()) and (not odd or value % 2 == 1):
        return
    text = _bounds_text(fld)
    if odd:
        text = f"an odd integer {text}".rstrip()
    unit = fld.metadata.get("unit", "-")
    if unit not in ("-", "") and bounds:
        text += f" {unit}"
    raise ConfigError(f"{where} must be {text}, got {value!r}")

