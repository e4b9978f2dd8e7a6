"""Trial-log schema and validation (CSV, Parquet, or ``assistdlo replay`` JSON summaries).

Trial table, one row per trial:

=====================  =======  ==========================================================
column                 type     meaning
=====================  =======  ==========================================================
participant            str      participant id (numbers are read as text)
expertise              str      group (paper: ``naive``/``expert``), constant per participant
mode                   str      condition (paper: ``PT``, ``VA``, ``SA-LB``, ``SA-CBF``)
rope                   str      object handled (paper: ``Green``, ``Blue``, ``Red``, ``Orange``)
order                  int      presentation order within the participant, 1-based
success                bool     ``True``/``False`` (also ``1/0``, ``yes/no``, ``success/failure``)
completion_time_s      float    s, in (0, time limit]; required for successful trials
safety_stops           int      hardware safety stops in the trial, >= 0
(optional)             any      e.g. ``failure_reason`` or replay-summary keys, passed through
=====================  =======  ==========================================================

Questionnaire table: ``participant``, ``mode``, ``rope`` and one column per item (the
paper's: ``MD PD TD PS EF`` NASA-TLX 0-10, ``CTRL HELP UND INT WANT FGHT SAVE R-EXP
R-PROP`` Likert 1-7; any others with a design file naming their scales). Empty
answers are allowed (left out of that item's model); every row must match a trial, and
there is one row per participant, mode and rope (a repeated row is an error).

Levels of ``mode`` (the condition), ``rope`` (the object) and ``expertise`` (the
group) are the study's own (a design file may fix them, see
:mod:`assistdlo.analysis.design`); names are matched case-insensitively and spelled as
the design's (without one, as their first appearance); repeated trials per participant and cell are
allowed; ``expertise``, ``order`` and ``safety_stops`` are optional. Every problem is
reported as ``<file> row <n> (line <n+1>), column '<col>': ...`` in one
:class:`TrialLogError` (an :class:`~assistdlo.errors.InputError`).

Replay summaries: :func:`trials_from_summaries` builds the table from the
``<trial>.<mode>.summary.json`` files that ``assistdlo replay`` writes (or folders of
them), through :mod:`assistdlo.analysis.trialtable`: trials from the recorded trial
events, metadata from the manifest or ``/trial/meta``. A hand-made summary without
events may carry the trial columns itself (top level, or inside a ``"trial"`` object):
``participant`` (or ``participant_id``), ``expertise``, ``mode``, ``rope``, ``order`` (or
``trial_index``), ``success`` or ``outcome``, ``completion_time_s`` (never the log's
``duration_s``), ``safety_stops`` (or ``safety_stop_count``).
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np
import pandas as pd

from assistdlo.analysis.params import StudyParams
from assistdlo.errors import InputError, format_choices

__all__ = [
    "EXPERTISE",
    "LIKERT_ITEMS",
    "ONE_GROUP",
    "REQUIRED_TRIAL_COLUMNS",
    "SUBJECTIVE_ITEMS",
    "SURVEY_ITEMS",
    "TLX_ITEMS",
    "TRIAL_COLUMNS",
    "TrialLogError",
    "item_scale",
    "read_table",
    "trials_from_summaries",
    "validate_survey",
    "validate_trials",
]

TRIAL_COLUMNS = ("participant", "expertise", "mode", "rope", "order", "success",
                 "completion_time_s", "safety_stops")
REQUIRED_TRIAL_COLUMNS = ("participant", "mode", "rope", "success", "completion_time_s")
#: ``expertise`` of every participant when the table has no such column.
ONE_GROUP = "all participants"
SURVEY_KEY_COLUMNS = ("participant", "mode", "rope", "expertise", "order", "trial")
EXPERTISE = ("naive", "expert")
TLX_ITEMS = ("MD", "PD", "TD", "PS", "EF")
LIKERT_ITEMS = ("CTRL", "HELP", "UND", "INT", "WANT", "FGHT", "SAVE", "R-EXP", "R-PROP")
SURVEY_ITEMS = TLX_ITEMS + LIKERT_ITEMS
#: The 12 per-mode subjective metrics of the paper's table, in its column order.
SUBJECTIVE_ITEMS = ("MD", "PD", "TD", "PS", "EF", "CTRL", "INT", "FGHT", "SAVE", "UND", "HELP", "WANT")
#: problems spelled out in one error; the rest are counted ("... and N more")
_MAX_LISTED = 5
_TRUE = {"true", "1", "yes", "success", "t", "y"}
_FALSE = {"false", "0", "no", "failure", "f", "n"}


class TrialLogError(InputError):
    """A trial or questionnaire table breaks the schema; ``problems`` lists each (row, column, text)."""

    def __init__(self, source: str, problems: list[tuple[int | None, str | None, str]]):
        self.source = source
        self.problems = problems
        lines = [_where(source, r, c) + msg for r, c, msg in problems[:_MAX_LISTED]]
        more = len(problems) - _MAX_LISTED
        if more > 0:
            lines.append(f"... and {more} more")
        head = f"{source}: {len(problems)} problem(s) in the trial log" if len(problems) > 1 else ""
        super().__init__("\n".join([head, *lines]) if head else lines[0])


def _show(v: object) -> str:
    """``repr`` of a cell value as the user wrote it: numpy scalars as plain numbers (-1, not np.int64(-1))."""
    if isinstance(v, np.generic):
        v = v.item()
    return repr(v)


def _canonical(v: object, choices: tuple[str, ...]) -> object:
    """``v`` spelled as in ``choices`` when it matches one case-insensitively; else unchanged."""
    if not isinstance(v, str):
        return v
    return next((c for c in choices if c.lower() == v.lower()), v)


def _where(source: str, row: int | None, col: str | None) -> str:
    parts = [source]
    if row is not None:
        parts.append(f"row {row} (line {row + 1})")
    if col is not None:
        parts.append(f"column {col!r}")
    return ", ".join(parts) + ": "


def item_scale(item: str) -> tuple[int, int]:
    """(min, max) of a questionnaire item's scale."""
    return (0, 10) if item in TLX_ITEMS else (1, 7)


def read_table(path: str | Path) -> pd.DataFrame:
    """Read a CSV (``.csv``/``.tsv``) or Parquet (``.parquet``/``.pq``) table.

    Raises
    ------
    InputError
        Missing file, unknown extension or unreadable content.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"table {str(p)!r} does not exist")
    ext = p.suffix.lower()
    try:
        if ext in (".csv", ".tsv"):
            return pd.read_csv(p, sep="\t" if ext == ".tsv" else ",",
                               dtype={"participant": str}, keep_default_na=True)
        if ext in (".parquet", ".pq"):
            return pd.read_parquet(p)
    except (OSError, ValueError, pd.errors.ParserError) as err:
        raise InputError(f"table {str(p)!r} could not be read: {err}") from err
    raise InputError(f"table {str(p)!r}: unknown format {ext!r}; valid are "
                     f"{format_choices(['.csv', '.tsv', '.parquet', '.pq'])}")


def _text(series: pd.Series) -> pd.Series:
    """Stripped text (pandas 3 string dtype safe); missing stays NA."""
    return series.map(lambda v: v if v is None or (isinstance(v, float) and np.isnan(v))
                      else str(v).strip())


def _missing(v: object) -> bool:
    return v is None or v is pd.NA or (isinstance(v, float) and np.isnan(v))


def _parse_bool(v: object) -> bool | None:
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)) and int(v) in (0, 1):
        return bool(v)
    if isinstance(v, (float, np.floating)) and float(v) in (0.0, 1.0):
        return bool(v)
    if isinstance(v, str):
        s = v.strip().lower()
        if s in _TRUE:
            return True
        if s in _FALSE:
            return False
    return None


def _as_int(v: object) -> int | None:
    try:
        f = float(v)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None
    return int(f) if np.isfinite(f) and f == int(f) else None


def _design_levels(design, column: str) -> tuple[str, ...] | None:
    if design is None or not design.fixed_levels:
        return None
    lv = design.levels(column)
    return lv or None


def validate_trials(df: pd.DataFrame, study: StudyParams | None = None,
                    source: str = "trials", design=None) -> pd.DataFrame:
    """Check a trial table against the schema and return a normalised copy.

    Conditions (``mode``), objects (``rope``) and groups (``expertise``) may have any
    names and any number of levels; a design file (:mod:`assistdlo.analysis.design`)
    restricts them to its lists. Repeated trials per participant and cell are
    allowed. ``order`` (default: row order within the participant), ``safety_stops``
    (default 0) and ``expertise`` (default: one group) are optional; other columns
    (``trial``, ``log``, ``failure_reason`` ...) are passed through.

    Parameters
    ----------
    study : StudyParams, optional
        ``time_limit_s`` (the longest valid completion time, s; a design's own limit wins)
        and ``safety_stops_for_failure`` (default: the paper's).

    Returns
    -------
    DataFrame
        The trial columns with types ``str, str, str, str, int, bool, float, int``
        (plus optional columns unchanged), index 0..N-1.

    Raises
    ------
    TrialLogError
        Naming the row and column of every problem found.
    """
    study = study or StudyParams()
    limit = study.time_limit_s
    if design is not None and design.time_limit_s is not None:
        limit = design.time_limit_s
    k_fail = study.safety_stops_for_failure
    missing_cols = [c for c in REQUIRED_TRIAL_COLUMNS if c not in df.columns]
    if missing_cols:
        raise TrialLogError(source, [(None, c, f"required column missing; the table has "
                                      f"{format_choices(map(str, df.columns))}")
                                     for c in missing_cols])
    if len(df) == 0:
        raise TrialLogError(source, [(None, None, "has no trials: the table has its columns but "
                                      "zero rows; at least one trial is needed")])
    df = df.reset_index(drop=True).copy()
    if "expertise" not in df.columns or all(_missing(v) or str(v).strip() == "" for v in df["expertise"]):
        df["expertise"] = ONE_GROUP          # no groups recorded: one group
    if "safety_stops" not in df.columns:
        df["safety_stops"] = 0
    out = df.copy()
    problems: list[tuple[int | None, str | None, str]] = []
    for col in ("participant", "expertise", "mode", "rope"):
        out[col] = _text(df[col])
    if "order" not in df.columns:
        df["order"] = out.groupby("participant", sort=False, dropna=False).cumcount() + 1
    valid = {c: _design_levels(design, c) for c in ("expertise", "mode", "rope")}
    for col, choices in valid.items():
        if choices is None:  # no design: 'pt' and 'PT' are one level, spelled as first seen
            seen = tuple(v for v in pd.unique(out[col].dropna()) if isinstance(v, str))
            out[col] = out[col].map(lambda v, lv=seen: _canonical(v, lv))
    success, time_s, stops, order = [], [], [], []
    for i in range(len(df)):
        row = i + 1
        if _missing(out.at[i, "participant"]) or out.at[i, "participant"] == "":
            problems.append((row, "participant", "empty participant id"))
        for col, choices in valid.items():
            v = out.at[i, col]
            if _missing(v) or v == "":
                problems.append((row, col, f"empty {col}" + (f"; valid are {format_choices(choices)}"
                                                             if choices else "")))
            elif choices is not None and _canonical(v, choices) not in choices:
                problems.append((row, col, f"got {v!r}; valid are {format_choices(choices)} "
                                 "(the design file's levels)"))
            elif choices is not None:
                out.at[i, col] = _canonical(v, choices)  # 'sa-cbf' -> the design's 'SA-CBF'

        o = _as_int(df.at[i, "order"])
        if o is None or o < 1:
            problems.append((row, "order", f"got {_show(df.at[i, 'order'])}; must be an integer >= 1"))
        order.append(o if o is not None else -1)
        s = _parse_bool(df.at[i, "success"])
        if s is None:
            problems.append((row, "success", f"got {_show(df.at[i, 'success'])}; valid are "
                             "True/False, 1/0, yes/no or success/failure"))
        success.append(bool(s))
        k = _as_int(df.at[i, "safety_stops"])
        if k is None or k < 0:
            problems.append((row, "safety_stops", f"got {_show(df.at[i, 'safety_stops'])}; must be an "
                             "integer >= 0"))
            k = 0
        elif s and k >= k_fail:
            problems.append((row, "safety_stops", f"success=True with {k} safety stops; "
                             f"{k_fail} or more stops fail a trial"))
        stops.append(k)
        raw_t = df.at[i, "completion_time_s"]
        try:
            t = float(raw_t)
        except (TypeError, ValueError):
            problems.append((row, "completion_time_s", f"got {_show(raw_t)}; must be a number of seconds"))
            t = float("nan")
        if np.isnan(t):
            if s:
                problems.append((row, "completion_time_s", "missing for a successful trial"))
        elif not 0.0 < t <= limit:
            problems.append((row, "completion_time_s", f"got {t!r} s; valid is (0, {limit:g}] s "
                             "(the trial time limit)"))
        time_s.append(t)
    out["order"] = np.asarray(order, dtype=int)
    out["success"] = np.asarray(success, dtype=bool)
    out["completion_time_s"] = np.asarray(time_s, dtype=float)
    out["safety_stops"] = np.asarray(stops, dtype=int)
    problems += _check_groups(out)
    if problems:
        raise TrialLogError(source, problems)
    return out


def _check_groups(df: pd.DataFrame) -> list[tuple[int | None, str | None, str]]:
    """Each participant belongs to one group (expertise constant per participant)."""
    problems: list[tuple[int | None, str | None, str]] = []
    for pid, g in df.groupby("participant", sort=True, dropna=True):
        levels = g["expertise"].dropna().unique()
        if len(levels) > 1:
            first = g["expertise"].iloc[0]
            for i in g.index[g["expertise"] != first]:
                problems.append((i + 1, "expertise", f"participant {pid!r} is {first!r} in row "
                                 f"{g.index[0] + 1} but {g.at[i, 'expertise']!r} here"))
    return problems


def _number(v: object) -> float | None:
    if isinstance(v, (bool, np.bool_)):
        return None
    try:
        f = float(v)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None
    return f if np.isfinite(f) else None


def _survey_items(df: pd.DataFrame, design) -> list[tuple[str, float | None, float | None, bool]]:
    """(item, lo, hi, integer) for each answer column: the design's items, else numeric columns."""
    if design is not None and design.item_scales_given:
        return [(i.name, i.lo, i.hi, i.integer) for i in design.items]
    out = []
    for c in df.columns:
        if c in SURVEY_KEY_COLUMNS:
            continue
        vals = [v for v in df[c].tolist() if not (_missing(v) or (isinstance(v, str) and v.strip() == ""))]
        if vals and any(_number(v) is not None for v in vals):
            out.append((str(c), None, None, False))
    return out


def validate_survey(df: pd.DataFrame, trials: pd.DataFrame | None = None,
                    source: str = "survey", design=None) -> pd.DataFrame:
    """Check a questionnaire table and return a normalised copy (float answers, NaN unanswered).

    Rows are keyed by ``participant, mode, rope``: one answer per participant and cell
    (repeated *trials* are allowed, a repeated questionnaire row is an error naming
    both rows). Level names are spelled as the design's (or, without a design file,
    as the trial table's) when they match case-insensitively. Items are the design file's (integers on their scale), else
    every column with numbers in it (any value; a non-number there is an error).

    Raises
    ------
    TrialLogError
        Naming the row and column of every problem found.
    """
    items = _survey_items(df, design)
    need = ("participant", "mode", "rope", *[i[0] for i in items])
    missing_cols = [c for c in need if c not in df.columns]
    if missing_cols:
        raise TrialLogError(source, [(None, c, "required column missing") for c in missing_cols])
    if not items:
        raise TrialLogError(source, [(None, None, "has no answer columns (numbers besides "
                                      "participant, mode and rope)")])
    df = df.reset_index(drop=True)
    out = df.copy()
    for col in ("participant", "mode", "rope"):
        out[col] = _text(df[col])
    for col in ("mode", "rope"):
        levels = _design_levels(design, col)
        if levels is None and trials is not None:
            levels = tuple(str(v) for v in pd.unique(trials[col].dropna()))
        if levels:
            out[col] = out[col].map(lambda v, lv=levels: _canonical(v, lv))
    problems: list[tuple[int | None, str | None, str]] = []
    first: dict[tuple, int] = {}
    for i, key in enumerate(zip(out["participant"], out["mode"], out["rope"], strict=True)):
        if any(_missing(k) for k in key):
            continue
        if key in first:
            problems.append((i + 1, "participant", f"participant {key[0]!r}, mode {key[1]!r}, rope "
                             f"{key[2]!r} is already answered in row {first[key]}: the "
                             "questionnaire has one row per participant and cell"))
        else:
            first[key] = i + 1
    for item, lo, hi, integer in items:
        vals = np.full(len(df), np.nan)
        for i, v in enumerate(df[item].tolist()):
            if _missing(v) or (isinstance(v, str) and v.strip() == ""):
                continue
            f = _number(v)
            if lo is not None and (f is None or (integer and f != int(f)) or not lo <= f <= hi):
                problems.append((i + 1, item, f"got {_show(v)}; valid are {'integers' if integer else 'numbers'} "
                                 f"{lo:g}..{hi:g}"))
            elif f is None:
                problems.append((i + 1, item, f"got {_show(v)}; must be a number"))
            else:
                vals[i] = f
        out[item] = vals
    if trials is not None:
        known = set(zip(trials["participant"], trials["mode"], trials["rope"], strict=True))
        for i, key in enumerate(zip(out["participant"], out["mode"], out["rope"], strict=True)):
            if key not in known:
                problems.append((i + 1, "participant", f"no trial for participant {key[0]!r}, mode "
                                 f"{key[1]!r}, rope {key[2]!r} in the trial table"))
    if problems:
        raise TrialLogError(source, problems)
    return out


def trials_from_summaries(paths: Iterable[str | Path], study: StudyParams | None = None, *,
                          excluded: list[dict] | None = None) -> pd.DataFrame:
    """Build and validate a trial table from replay summaries (files or replay output folders).

    The table is :func:`assistdlo.analysis.trialtable.build_trial_table`'s (the one place that
    turns trial events into trials); trials it leaves out are not in the returned frame (use
    :func:`~assistdlo.analysis.trialtable.table_from_summary_files` to see them and why).

    Parameters
    ----------
    study : StudyParams, optional
        Time limit, safety stops and level names (:func:`~assistdlo.analysis.design.apply_design`
        puts a design's into it); default: the paper's.
    excluded : list, optional
        Receives one dict per trial left out (``log``, ``summary``, ``trial``, ``reason``).

    Raises
    ------
    InputError
        A file is missing or not a JSON object; TrialLogError for schema problems.
    """
    from assistdlo.analysis.trialtable import table_from_summary_files

    study = study or StudyParams()
    tt = table_from_summary_files(list(paths), study)
    if excluded is not None:
        excluded.extend(tt.excluded.to_dict("records"))
    if tt.table.empty and tt.excluded.empty:
        raise InputError("trials_from_summaries: no summary files given")
    if tt.table.empty:
        first = tt.excluded.iloc[0]
        raise InputError(f"replay summaries: no usable trial ({len(tt.excluded)} excluded; "
                         f"{first['summary']}: {first['reason']})")
    missing = [c for c in TRIAL_COLUMNS if c not in tt.table.columns]
    if missing:
        raise TrialLogError("replay summaries", [(None, c, "no summary has this key") for c in missing])
    return validate_trials(tt.table, study, source="replay summaries")
