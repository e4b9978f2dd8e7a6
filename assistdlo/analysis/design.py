"""A study's design: its conditions, objects, groups, questionnaire items and time limit.

The trial table has fixed column names (``mode`` = the condition, ``rope`` = the
object handled, ``expertise`` = the participant group); their *levels* are the
study's own. A design file (TOML, ``assistdlo-stats --design FILE``) names them in
report order, the first of each list being the reference of the treatment coding::

    name = "My study"
    conditions = ["manual", "assisted", "auto"]     # column mode
    objects = ["cable", "hose"]                     # column rope
    groups = ["novice", "pro"]                      # column expertise
    subgroups = ["novice", "pro"]                   # analysed on their own besides "all"
    time_limit_s = 120.0
    [items]
    effort = { scale = [0, 10], lower_is_better = true }
    liking = { scale = [1, 7], by_object = true }

Without a design file, :func:`infer_design` takes the levels from the data in order
of appearance and every numeric questionnaire column as an item on its observed
range. The AssistDLO paper's design is ``data/study/design.toml``
(:func:`paper_design`), used for the bundled reconstruction.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd

from assistdlo.analysis.params import StudyParams
from assistdlo.errors import ConfigError, format_choices
from assistdlo.files import read_toml

__all__ = ["FACTOR_COLUMNS", "Item", "StudyDesign", "apply_design", "infer_design",
           "load_design", "paper_design", "paper_design_path"]

#: Trial-table column of each design factor.
FACTOR_COLUMNS = {"conditions": "mode", "objects": "rope", "groups": "expertise"}
#: Keys of the questionnaire table that are not answers.
SURVEY_KEYS = ("participant", "mode", "rope", "expertise", "order", "trial")
_TOP_KEYS = {"name", "conditions", "objects", "groups", "subgroups", "time_limit_s",
             "items"}
_ITEM_KEYS = {"scale", "lower_is_better", "by_object", "label"}


@dataclass(frozen=True)
class Item:
    """One questionnaire item: integer scale ``[lo, hi]`` and whether lower is better (None: no direction)."""

    name: str
    lo: float
    hi: float
    lower_is_better: bool | None = None
    by_object: bool = False
    label: str = ""
    integer: bool = True


@dataclass(frozen=True)
class StudyDesign:
    """Levels (report order, first = reference), items, subgroups and the time limit of one study."""

    name: str = ""
    conditions: tuple[str, ...] = ()
    objects: tuple[str, ...] = ()
    groups: tuple[str, ...] = ()
    subgroups: tuple[str, ...] | None = None
    time_limit_s: float | None = None
    items: tuple[Item, ...] = ()
    source: str = "the data (levels in order of appearance)"
    fixed_levels: bool = False          # levels come from a design file: data must use them
    item_scales_given: bool = False
    notes: tuple[str, ...] = field(default=())

    def levels(self, column: str) -> tuple[str, ...]:
        """Levels of trial-table column ``mode``, ``rope`` or ``expertise``."""
        return {"mode": self.conditions, "rope": self.objects, "expertise": self.groups}[column]

    def order(self) -> dict[str, tuple[str, ...]]:
        """Column -> level order, as the model design matrices use it."""
        return {"mode": self.conditions, "rope": self.objects, "expertise": self.groups}

    def analysed_subgroups(self) -> tuple[str, ...]:
        """'all' and the groups analysed on their own (none with a single group)."""
        if len(self.groups) < 2:
            return ("all",)
        sub = self.groups if self.subgroups is None else self.subgroups
        return ("all", *[g for g in sub if g in self.groups])

    def item(self, name: str) -> Item | None:
        return next((i for i in self.items if i.name == name), None)


def _levels(raw: object, key: str, where: str) -> tuple[str, ...]:
    if not isinstance(raw, list) or not raw or not all(isinstance(v, str) and v.strip() for v in raw):
        raise ConfigError(f"{where}: {key} must be a non-empty list of level names (strings), got {raw!r}")
    out = tuple(v.strip() for v in raw)
    if len(set(out)) != len(out):
        raise ConfigError(f"{where}: {key} lists a level twice: {list(out)}")
    return out


def _item(name: str, spec: object, where: str) -> Item:
    if not isinstance(spec, dict):
        raise ConfigError(f"{where}: [items] {name} must be a table like "
                          "{ scale = [1, 7], lower_is_better = false }")
    bad = set(spec) - _ITEM_KEYS
    if bad:
        raise ConfigError(f"{where}: [items] {name}: unknown key(s) {sorted(bad)}; valid are "
                          f"{format_choices(sorted(_ITEM_KEYS))}")
    scale = spec.get("scale")
    if (not isinstance(scale, list) or len(scale) != 2
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in scale)
            or not scale[0] < scale[1]):
        raise ConfigError(f"{where}: [items] {name}: scale must be [min, max] with min < max, got {scale!r}")
    lib = spec.get("lower_is_better")
    if lib is not None and not isinstance(lib, bool):
        raise ConfigError(f"{where}: [items] {name}: lower_is_better must be true or false, got {lib!r}")
    return Item(name=name, lo=float(scale[0]), hi=float(scale[1]), lower_is_better=lib,
                by_object=bool(spec.get("by_object", False)), label=str(spec.get("label", "")),
                integer=all(float(v).is_integer() for v in scale))


def load_design(path: str | Path) -> StudyDesign:
    """Read a design TOML file (module doc).

    Raises
    ------
    ConfigError
        Missing or unreadable file, unknown key, or a malformed value (named).
    """
    p = Path(path)
    where = str(p)
    doc = read_toml(p, "design file")
    bad = set(doc) - _TOP_KEYS
    if bad:
        raise ConfigError(f"{where}: unknown key(s) {sorted(bad)}; valid are {format_choices(sorted(_TOP_KEYS))}")
    kw: dict = {"source": f"design file {p.name}", "fixed_levels": True}
    for key in FACTOR_COLUMNS:
        if key in doc:
            kw[key] = _levels(doc[key], key, where)
    if "subgroups" in doc:
        sub = _levels(doc["subgroups"], "subgroups", where)
        unknown = [s for s in sub if "groups" in kw and s not in kw["groups"]]
        if unknown:
            raise ConfigError(f"{where}: subgroups {unknown} are not among the groups {list(kw['groups'])}")
        kw["subgroups"] = sub
    if "time_limit_s" in doc:
        t = doc["time_limit_s"]
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not np.isfinite(t) or t <= 0:
            raise ConfigError(f"{where}: time_limit_s must be a positive number of seconds, got {t!r}")
        kw["time_limit_s"] = float(t)
    if "name" in doc:
        kw["name"] = str(doc["name"])
    items = doc.get("items", {})
    if not isinstance(items, dict):
        raise ConfigError(f"{where}: [items] must be a table of item tables")
    kw["items"] = tuple(_item(n, s, where) for n, s in items.items())
    kw["item_scales_given"] = bool(items)
    return StudyDesign(**kw)


def apply_design(study: StudyParams, design: StudyDesign | str | Path | None) -> StudyParams:
    """The ``[study]`` section with the study design's conditions, objects and time limit.

    What turns replay summaries into the trial table (``assistdlo trials``,
    ``assistdlo-stats --summaries``) reads ``study.modes``/``study.ropes`` (names
    matched case-insensitively) and ``study.time_limit_s`` (failures, timeouts):
    the design's names come first (then the built-in mode names, so a replay mode
    such as ``sa-cbf`` still maps onto ``SA-CBF``) and its ``time_limit_s``
    replaces the parameter's. (A design file's values are checked when it is read.)

    Parameters
    ----------
    study : StudyParams
        The section to start from.
    design : StudyDesign, path of a design TOML file, or None (``study`` unchanged)
    """
    if design is None:
        return study
    d = design if isinstance(design, StudyDesign) else load_design(design)
    changes: dict[str, object] = {}
    if d.conditions:
        changes["modes"] = tuple(dict.fromkeys([*d.conditions, *study.modes]))
    if d.objects:
        changes["ropes"] = tuple(dict.fromkeys([*d.objects, *study.ropes]))
    if d.time_limit_s is not None:
        changes["time_limit_s"] = float(d.time_limit_s)
    return replace(study, **changes) if changes else study


def paper_design_path() -> Path:
    """The AssistDLO paper's design file, ``data/study/design.toml``."""
    from assistdlo.analysis.published import STUDY_DIR

    return STUDY_DIR / "design.toml"


def paper_design() -> StudyDesign:
    """The paper's design (used for the bundled reconstruction)."""
    return load_design(paper_design_path())


def _appearance(values: pd.Series) -> tuple[str, ...]:
    return tuple(str(v) for v in pd.unique(values.dropna()))


def infer_design(trials: pd.DataFrame, survey: pd.DataFrame | None = None,
                 given: StudyDesign | None = None, time_limit_s: float | None = None) -> StudyDesign:
    """Complete ``given`` (or an empty design) from validated tables.

    Factor levels missing from the design come from the data in order of appearance;
    levels a design file names but the data lacks are dropped (with a note); items
    without a design entry are the survey's numeric columns on their observed range.
    """
    d = given or StudyDesign()
    kw: dict = {}
    notes = list(d.notes)
    for key, col in FACTOR_COLUMNS.items():
        seen = _appearance(trials[col])
        listed = getattr(d, key)
        if listed:
            kept = tuple(v for v in listed if v in set(seen))
            gone = [v for v in listed if v not in set(seen)]
            if gone:
                notes.append(f"{key} {gone} of the design have no trials and are left out")
            kw[key] = kept + tuple(v for v in seen if v not in set(listed))
        else:
            kw[key] = seen
    if d.subgroups is not None:
        orphan = [g for g in d.subgroups if g not in kw["groups"]]
        if orphan:
            notes.append(f"subgroups {orphan} of the design match no group of the data "
                         f"({list(kw['groups'])}) and are not analysed")
    if d.time_limit_s is None:
        kw["time_limit_s"] = time_limit_s
    if survey is not None:
        named = {i.name: i for i in d.items}
        items = []
        for c in survey.columns:
            if c in SURVEY_KEYS:
                continue
            if c in named:
                items.append(named[c])
            elif pd.api.types.is_numeric_dtype(survey[c]):
                v = survey[c].to_numpy(dtype=float)
                v = v[np.isfinite(v)]
                if len(v):
                    items.append(Item(name=str(c), lo=float(v.min()), hi=float(v.max()),
                                      integer=bool(np.all(v == np.round(v)))))
        kw["items"] = tuple(items)
    else:
        kw["items"] = ()
    kw["notes"] = tuple(notes)
    return replace(d, **kw)
