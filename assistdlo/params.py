"""Every tunable of AssistDLO, with its default, unit and source.

Parameters live in frozen dataclasses, one section per subsystem, each declared beside its owner
(``assistdlo/<package>/params.py``, fields made with :func:`~assistdlo.paramspec.P`) and gathered in
:class:`Params`. Defaults are the paper's published values
(``shared/published/assistdlo_published.json``, key ``parameters``) where the
paper gives one (``source="paper"``); everything else is our reasoned choice
(``source="ours"``), explained in the field's ``doc``.

Override any subset from TOML::

    [sa_cbf]
    gamma = 50.0
    funnels = "target"

    [perception]
    voxel_coarse_m = 0.008

>>> from assistdlo.params import load_params
>>> p = load_params(overrides={"sa_cbf": {"gamma": 50.0}})
>>> p.sa_cbf.gamma, p.sa_cbf.beta
(50.0, 20.0)

Unknown sections or fields and values of the wrong type raise
:class:`~assistdlo.errors.ConfigError`, naming the file, the field, the value
and what is valid.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import sys
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, get_origin, get_type_hints

from assistdlo.analysis.params import AnalysisParams, ElasticaParams, StudyParams
from assistdlo.assist.params import (
    AdaptiveParams,
    ControlParams,
    IntentParams,
    SACBFParams,
    SALBParams,
    Workspace,
)
from assistdlo.errors import ConfigError, format_choices
from assistdlo.online.params import MOVED as _MOVED
from assistdlo.online.params import (
    LiveParams,
    OnlineParams,
    RecordingParams,
    RosParams,
    TeleopParams,
)
from assistdlo.paramspec import P, check_range, valid_range
from assistdlo.perception.params import PerceptionParams
from assistdlo.replay.params import ReplayParams
from assistdlo.sim.params import SimParams
from assistdlo.study.params import InsilicoParams

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = [
    "AdaptiveParams",
    "AnalysisParams",
    "ControlParams",
    "ElasticaParams",
    "InsilicoParams",
    "IntentParams",
    "LiveParams",
    "OnlineParams",
    "P",
    "Params",
    "PerceptionParams",
    "RecordingParams",
    "ReplayParams",
    "RosParams",
    "SACBFParams",
    "SALBParams",
    "SimParams",
    "StudyParams",
    "TeleopParams",
    "Workspace",
    "describe",
    "load_params",
    "valid_range",
]


@dataclass(frozen=True)
class Params:
    """All parameters. Build with :func:`load_params`; every field has a default."""

    perception: PerceptionParams = field(default_factory=PerceptionParams)
    intent: IntentParams = field(default_factory=IntentParams)
    sa_lb: SALBParams = field(default_factory=SALBParams)
    sa_cbf: SACBFParams = field(default_factory=SACBFParams)
    adaptive: AdaptiveParams = field(default_factory=AdaptiveParams)
    control: ControlParams = field(default_factory=ControlParams)
    workspace: Workspace = field(default_factory=Workspace)
    study: StudyParams = field(default_factory=StudyParams)
    insilico: InsilicoParams = field(default_factory=InsilicoParams)
    sim: SimParams = field(default_factory=SimParams)
    elastica: ElasticaParams = field(default_factory=ElasticaParams)
    replay: ReplayParams = field(default_factory=ReplayParams)
    online: OnlineParams = field(default_factory=OnlineParams)
    live: LiveParams = field(default_factory=LiveParams)
    recording: RecordingParams = field(default_factory=RecordingParams)
    ros: RosParams = field(default_factory=RosParams)
    teleop: TeleopParams = field(default_factory=TeleopParams)
    analysis: AnalysisParams = field(default_factory=AnalysisParams)

    def replace(self, **sections: Any) -> Params:
        """Return a copy with whole sections or ``{"section": {"field": value}}`` replaced."""
        return _apply(self, sections, origin="replace()")

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """Nested plain dict (tuples as lists), e.g. for TOML or JSON output."""
        out: dict[str, dict[str, Any]] = {}
        for sec in fields(self):
            obj = getattr(self, sec.name)
            out[sec.name] = {
                f.name: list(v) if isinstance(v := getattr(obj, f.name), tuple) else v
                for f in fields(obj)
            }
        return out


_SECTIONS = {f.name: f for f in fields(Params)}


def _coerce(section: str, obj_type: type, fld: dataclasses.Field, value: Any, origin: str) -> Any:
    where = f"{origin}: [{section}] {fld.name}"
    hint = get_type_hints(obj_type)[fld.name]
    if get_origin(hint) is tuple:
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
            raise ConfigError(f"{where} must be a list of strings, got {value!r}")
        return tuple(value)
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where} must be true or false, got {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where} must be an integer, got {value!r}")
        check_range(where, fld, value)
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where} must be a number, got {value!r}")
        try:
            number = float(value)
        except OverflowError:  # an integer beyond the float range
            number = math.inf
        if not math.isfinite(number):
            raise ConfigError(f"{where} must be finite, got {value!r:.40}")
        check_range(where, fld, number)
        return number
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where} must be a string, got {value!r}")
        check_range(where, fld, value)
        return value
    raise ConfigError(f"{where}: unsupported parameter type {hint!r}")  # pragma: no cover


def _check_section(section: str, obj: Any, origin: str) -> None:
    """Check every field of a section object (type, choices and range) as if it came from ``origin``."""
    for f in fields(obj):
        _coerce(section, type(obj), f, getattr(obj, f.name), origin)


@functools.lru_cache(maxsize=1)
def _check_defaults() -> None:
    """The defaults must satisfy their own declared ranges (a wrong default is our bug)."""
    defaults = Params()
    for sec in fields(defaults):
        _check_section(sec.name, getattr(defaults, sec.name), "defaults (assistdlo/params.py)")
    _check_order(defaults, {sec.name for sec in fields(defaults)}, "defaults (assistdlo/params.py)")


# Pairs of fields of one section whose values must be strictly ordered (lower < upper).
_ORDERED = (
    ("perception", "depth_min_m", "depth_max_m"),
    ("perception", "focal_px_min", "focal_px_max"),
    ("workspace", "x_min_m", "x_max_m"),
    ("workspace", "y_min_m", "y_max_m"),
    ("workspace", "min_height_above_table_m", "z_max_m"),
    ("sim", "depth_min_m", "depth_max_m"),
    ("elastica", "k_min", "k_max"),
    ("elastica", "length_min_m", "length_max_m"),
    ("elastica", "mass_min_kg", "mass_max_kg"),
    ("elastica", "lambda_min_kg_per_m", "lambda_max_kg_per_m"),
    ("adaptive", "struggle_low", "struggle_high"),
    ("adaptive", "confidence_low", "confidence_high"),
    ("elastica", "warn_k_small", "warn_k_large"),
    ("analysis", "star_3", "star_2"),
    ("analysis", "star_2", "star_1"),
)


def _check_order(params: Params, sections: set[str], origin: str) -> None:
    """Fields that bound an interval must stay ordered (e.g. the workspace box)."""
    for sec, lower, upper in _ORDERED:
        if sec not in sections:
            continue
        obj = getattr(params, sec)
        lo, hi = getattr(obj, lower), getattr(obj, upper)
        if not lo < hi:
            raise ConfigError(f"{origin}: [{sec}] {lower} = {lo!r} must be less than {upper} = {hi!r}")


def _apply(base: Params, overrides: dict[str, Any], origin: str) -> Params:
    new_sections: dict[str, Any] = {}
    for sec_name, sec_value in overrides.items():
        if sec_name not in _SECTIONS:
            raise ConfigError(
                f"{origin}: unknown section [{sec_name}]; valid sections are "
                f"{format_choices(_SECTIONS)}"
            )
        current = getattr(base, sec_name)
        sec_type = type(current)
        if isinstance(sec_value, sec_type):
            _check_section(sec_name, sec_value, origin)
            new_sections[sec_name] = sec_value
            continue
        if not isinstance(sec_value, dict):
            raise ConfigError(
                f"{origin}: section [{sec_name}] must be a table of fields, got {sec_value!r}"
            )
        valid = {f.name: f for f in fields(sec_type)}
        changes = {}
        for key, value in sec_value.items():
            if key not in valid:
                if (moved := _MOVED.get((sec_name, key))) is not None:
                    raise ConfigError(f"{origin}: [{sec_name}] {key} has moved to [{moved[0]}] {moved[1]}")
                raise ConfigError(
                    f"{origin}: unknown field {key!r} in [{sec_name}]; valid fields are "
                    f"{format_choices(valid)}"
                )
            changes[key] = _coerce(sec_name, sec_type, valid[key], value, origin)
        new_sections[sec_name] = dataclasses.replace(current, **changes)
    out = dataclasses.replace(base, **new_sections)
    _check_order(out, set(new_sections), origin)
    return out


def load_params(
    path: str | Path | None = None, overrides: dict[str, Any] | None = None
) -> Params:
    """Load parameters: defaults, then a TOML file, then ``overrides``.

    Parameters
    ----------
    path : str or Path, optional
        TOML file with ``[section]`` tables of fields to override.
    overrides : dict, optional
        ``{"section": {"field": value}}`` applied after the file.

    Raises
    ------
    ConfigError
        The file is missing or not valid TOML, or names an unknown section or
        field, or gives a value of the wrong type, outside its choices or outside its
        declared range (``P(..., gt=, ge=, lt=, le=, odd=)``).
    """
    _check_defaults()
    params = Params()
    if path is not None:
        p = Path(path)
        try:
            data = tomllib.loads(p.read_text(encoding="utf-8"))
        except FileNotFoundError as err:
            raise ConfigError(f"parameter file {str(p)!r} does not exist") from err
        except OSError as err:
            raise ConfigError(f"parameter file {str(p)!r} cannot be read: {err.strerror or err}") from err
        except tomllib.TOMLDecodeError as err:
            raise ConfigError(f"parameter file {str(p)!r} is not valid TOML: {err}") from err
        params = _apply(params, data, origin=str(p))
    if overrides:
        params = _apply(params, overrides, origin="overrides")
    return params


def describe(params: Params | None = None) -> list[dict[str, Any]]:
    """One row per parameter: section, name, value, unit, source, doc, valid (range or choices)."""
    params = params or Params()
    rows = []
    for sec in fields(params):
        obj = getattr(params, sec.name)
        for f in fields(obj):
            rows.append(
                {
                    "section": sec.name,
                    "name": f.name,
                    "value": getattr(obj, f.name),
                    "unit": f.metadata.get("unit", ""),
                    "source": f.metadata.get("source", ""),
                    "doc": f.metadata.get("doc", ""),
                    "valid": valid_range(f),
                }
            )
    return rows

