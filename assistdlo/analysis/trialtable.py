"""The study's trial table from replay summaries: one row per trial, outcomes from trial events.

This is the one place that turns ``/trial/events`` into outcomes and
completion times; ``assistdlo replay`` (the per-log summary),
``assistdlo trials`` and ``assistdlo-stats --summaries`` all use it. It reads
summaries as data (pandas only; nothing from io, replay or online).

Trials from events (:func:`segment_trials`)
    Every ``start`` opens a trial, which runs to the next ``success`` or
    ``failure`` (or to the next ``start``). The task completion time (TCT) is
    ``success - start``. A ``failure``, a success past ``study.time_limit_s``,
    ``study.safety_stops_for_failure`` safety stops, or a trial that was still
    open ``time_limit_s`` after its start all fail the trial, with
    ``completion_time_s = time_limit_s`` and a ``failure_reason``
    (``operator``, ``time_limit``, ``safety_stops``). A trial that ends before
    the time limit with no outcome is never guessed: it is excluded, with the
    reason.

Rows (:func:`build_trial_table`)
    ``log`` (the log's file name), the metadata (``participant``,
    ``expertise``, ``rope``, ``mode`` = the condition the participant had: the
    manifest's, else ``/trial/meta``'s, else the recorded mode; names matched
    case-insensitively against ``study.modes`` / ``study.ropes``, others kept),
    ``replay_mode`` and ``recorded_mode`` beside it, ``trial`` (the trial's id,
    or its number within the log), ``order``, ``success``,
    ``completion_time_s``, ``safety_stops``, ``failure_reason``, ``start_s``,
    ``end_s``, ``outcome_source``, ``counterfactual``, ``condition_mismatch``
    (the recorded mode is known and is not the manifest's or ``/trial/meta``'s
    condition: the labels say one condition, the controller ran another),
    ``summary`` and any extra manifest columns. Counterfactual replays
    (``--mode`` other than the recorded mode: the rope never responded to those
    commands) are excluded unless ``allow_counterfactual``.

Duplicates
    A trial is identified by the content of its log (the summary's
    ``replay_key.input_sha256``; for a hand-made summary without it, the
    summary's folder and the log's file name), its trial id and start time, so
    two participants' ``t1.bag`` in different folders are two trials. Replays
    of one trial that are not counterfactual (``--mode recorded`` and ``--mode
    <the recorded mode>``) are kept once, the ``recorded`` replay first. With
    ``allow_counterfactual`` each counterfactual replay mode of a trial is an
    *extra* row (``counterfactual`` True, its ``replay_mode``), beside the
    trial's real row, never instead of it.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from assistdlo.analysis.params import StudyParams
from assistdlo.errors import InputError

__all__ = [
    "EXCLUDED_COLUMNS",
    "TABLE_COLUMNS",
    "TrialTable",
    "build_trial_table",
    "canonical_name",
    "read_summaries",
    "segment_trials",
    "summary_files",
    "table_from_summary_files",
]

TABLE_COLUMNS = ("log", "participant", "expertise", "rope", "mode", "replay_mode", "recorded_mode",
                 "trial", "order", "success", "completion_time_s", "safety_stops", "failure_reason",
                 "start_s", "end_s", "outcome_source", "counterfactual", "condition_mismatch",
                 "summary")
EXCLUDED_COLUMNS = ("log", "replay_mode", "trial", "summary", "reason")
_META = ("participant", "expertise", "rope", "mode", "trial", "order")
#: bookkeeping keys of a manifest row or /trial/meta that are not table columns
_NOT_EXTRA = {"log", "start_s", "end_s", "outcome", "start", "end"}


def segment_trials(events: Iterable[tuple[float, str]], *, time_limit_s: float,
                   safety_stops_for_failure: int, log_end_s: float | None = None
                   ) -> list[dict[str, Any]]:
    """Split a log's trial events into trials (rules: module docstring).

    Parameters
    ----------
    events : iterable of (t_s, name)
        Log time (s) and event name (``start``, ``success``, ``failure``,
        ``safety_stop``; others are ignored), in time order.
    time_limit_s : float
        s; a trial open this long fails (``study.time_limit_s``).
    safety_stops_for_failure : int
        This many safety stops fail a trial.
    log_end_s : float, optional
        Log time of the last message (s): a last trial still open there fails
        on time only if the log runs past its time limit.

    Returns
    -------
    list of dict
        Per trial, in order: ``index`` (1-based), ``start_s``, ``end_s``,
        ``success`` (bool, or None when excluded), ``completion_time_s`` (s),
        ``safety_stops``, ``failure_reason`` ('' on success), ``excluded``
        ('' or why). Events before the first ``start`` form no trial; a
        ``success`` at its ``start`` time (a completion time of 0 s) is
        excluded, never tabulated.

    Raises
    ------
    InputError
        An event time that is not a finite number (NaN, inf, text).
    """
    ev = sorted(((_finite_time(t), str(e).strip().lower()) for t, e in events), key=lambda x: x[0])
    starts = [i for i, (_, e) in enumerate(ev) if e == "start"]
    trials = []
    for k, i in enumerate(starts):
        t0 = ev[i][0]
        stop = starts[k + 1] if k + 1 < len(starts) else len(ev)
        bound = ev[stop][0] if stop < len(ev) else log_end_s
        out = {"index": k + 1, "start_s": t0, "end_s": None, "success": None,
               "completion_time_s": None, "safety_stops": 0, "failure_reason": "", "excluded": ""}
        for t, e in ev[i + 1:stop]:
            if t - t0 > time_limit_s:
                break  # past the limit: whatever follows is too late
            if e == "safety_stop":
                out["safety_stops"] += 1
                if out["safety_stops"] >= safety_stops_for_failure:
                    out.update(end_s=t, success=False, failure_reason="safety_stops")
                    break
            elif e in ("success", "failure"):
                out.update(end_s=t, success=e == "success",
                           failure_reason="" if e == "success" else "operator")
                break
        if out["success"] and not out["end_s"] > t0:
            out.update(success=None, end_s=None, failure_reason="",
                       excluded=f"'success' at {t0:.3f} s, the time of its 'start': a completion "
                                "time of 0 s is not a trial (give an end after the start)")
        elif out["success"] is None:
            if bound is not None and bound - t0 >= time_limit_s:
                out.update(end_s=t0 + time_limit_s, success=False, failure_reason="time_limit")
            else:
                open_s = "" if bound is None else f" within {bound - t0:.3f} s"
                nxt = "the next 'start'" if stop < len(ev) else "the end of the log"
                out["excluded"] = (f"no 'success' or 'failure' event{open_s} after 'start' at "
                                   f"{t0:.3f} s, before {nxt} (below the {time_limit_s:g} s time "
                                   "limit, so not a timeout)")
        if out["success"] is not None:
            # log times are whole nanoseconds: round the difference to them
            out["completion_time_s"] = (round(out["end_s"] - t0, 9) if out["success"]
                                        else float(time_limit_s))
        trials.append(out)
    return trials


def _finite_time(t: Any) -> float:
    if isinstance(t, bool):
        raise InputError(f"trial event time must be a finite number of seconds, got {t!r}")
    try:
        f = float(t)
    except (TypeError, ValueError) as err:
        raise InputError(f"trial event time must be a finite number of seconds, got {t!r}") from err
    if not math.isfinite(f):
        raise InputError(f"trial event time must be a finite number of seconds, got {t!r}")
    return f


def _events_of(name: str, raw: Any) -> list[tuple[float, str]]:
    """``trial_events`` checked: a list of ``{"t_s": finite number, "event": str}``.

    Raises
    ------
    InputError
        Naming the summary file, the event's index and what is wrong.
    """
    where = f"replay summary {name!r}: trial_events"
    if not isinstance(raw, list):
        raise InputError(f"{where} must be a list of {{\"t_s\": seconds, \"event\": name}} objects, "
                         f"got {type(raw).__name__} {str(raw)[:40]!r}")
    out = []
    for i, e in enumerate(raw):
        if not isinstance(e, dict) or "t_s" not in e or "event" not in e:
            raise InputError(f"{where}[{i}] must be an object with keys 't_s' and 'event', got "
                             f"{str(e)[:60]!r}")
        if not isinstance(e["event"], str):
            raise InputError(f"{where}[{i}].event must be a name (text), got {e['event']!r}")
        try:
            out.append((_finite_time(e["t_s"]), e["event"]))
        except InputError as err:
            raise InputError(f"{where}[{i}].t_s: {err}") from err
    return out


def canonical_name(value: Any, known: Sequence[str]) -> Any:
    """``value`` spelled as in ``known`` when it matches case-insensitively; else unchanged."""
    if not isinstance(value, str):
        return value
    v = value.strip()
    return next((k for k in known if k.lower() == v.lower()), v)


@dataclass
class TrialTable:
    """The trial table and the trials left out of it (each with its reason)."""

    table: pd.DataFrame
    excluded: pd.DataFrame


def _missing(v: Any) -> bool:
    return v is None or (isinstance(v, float) and v != v) or (isinstance(v, str) and not v.strip())


def _limits(study: StudyParams) -> tuple[float, int]:
    return float(study.time_limit_s), int(study.safety_stops_for_failure)


def _trials_of(name: str, summary: dict[str, Any], study: StudyParams) -> tuple[list[dict[str, Any]], str]:
    """The trials of one summary and where their outcome came from."""
    limit, k_fail = _limits(study)
    given = summary.get("outcome_override")
    if given:  # --start/--end/--outcome or manifest columns, seconds from the log's start
        if not isinstance(given, dict) or "start_s" not in given:
            raise InputError(f"replay summary {name!r}: outcome_override must be an object with "
                             f"'start_s' (and 'end_s', 'outcome'), got {str(given)[:60]!r}")
        try:
            t0 = _finite_time(summary.get("log_start_s") or 0.0)
            events = [(t0 + _finite_time(given["start_s"]), "start")]
            if given.get("end_s") is not None:
                events.append((t0 + _finite_time(given["end_s"]), str(given.get("outcome"))))
        except InputError as err:
            raise InputError(f"replay summary {name!r}: outcome_override: {err}") from err
        source = str(given.get("source", "given"))
        end = summary.get("log_end_s")
        late = [t for t, _ in events if end is not None and t > float(end) + 1e-9]
        if late:  # an override past the log's end describes another recording
            tr = {"index": 1, "start_s": events[0][0], "end_s": None, "success": None,
                  "completion_time_s": None, "safety_stops": 0, "failure_reason": "",
                  "excluded": f"{source}: --start/--end {max(late) - t0:.3f} s is past the log's end "
                              f"({float(end) - t0:.3f} s after its first message)"}
            return [tr], source
        return (segment_trials(events, time_limit_s=limit, safety_stops_for_failure=k_fail), source)
    if "trial_events" in summary:
        events = _events_of(name, summary["trial_events"])
        return (segment_trials(events, time_limit_s=limit, safety_stops_for_failure=k_fail,
                               log_end_s=summary.get("log_end_s")), "recorded events")
    return [], ""


def _flat_row(summary: dict[str, Any]) -> dict[str, Any] | None:
    """A hand-made summary that already holds one trial's columns (no events)."""
    flat = {k: v for k, v in summary.items() if not isinstance(v, (dict, list))}
    if isinstance(summary.get("trial"), dict):
        flat.update({k: v for k, v in summary["trial"].items() if not isinstance(v, (dict, list))})
    # a log's length (duration_s) is never a completion time: a hand-made summary names its TCT
    keymap = {"participant_id": "participant", "trial_index": "order",
              "safety_stop_count": "safety_stops"}
    row = {keymap.get(k, k): v for k, v in flat.items()}
    if "success" not in row and "outcome" in row:
        outcome = str(row["outcome"]).strip().lower()
        row["success"] = outcome == "success"
        if outcome in ("time_limit", "safety_stops"):
            row.setdefault("failure_reason", outcome)
    return row if "success" in row else None


def _rows_of(name: str, summary: dict[str, Any], study: StudyParams, allow_cf: bool
             ) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    modes, ropes = study.modes, study.ropes
    trial = summary.get("trial")
    log = (summary.get("inputs") or [trial if isinstance(trial, str) and trial else name])[0]
    replay_mode = summary.get("mode")
    base = {"log": log, "replay_mode": replay_mode, "summary": name}
    if "trial_events" not in summary and "outcome_override" not in summary:
        row = _flat_row(summary)
        if row is None:
            return [], [{**base, "trial": None, "reason": "no trial events and no outcome fields"}]
        row.setdefault("log", log)
        row["summary"] = name
        for col, known in (("mode", modes), ("rope", ropes)):
            if col in row:
                row[col] = canonical_name(row[col], known)
        row.setdefault("outcome_source", "summary fields")
        row["_content"] = _content_key(name, summary, str(row["log"]))
        return [row], []
    cf = summary.get("counterfactual")
    if cf and not allow_cf:
        return [], [{**base, "trial": None,
                     "reason": f"counterfactual replay (--mode {replay_mode}, recorded "
                               f"{summary.get('recorded_mode')}): the rope never responded to "
                               "these commands (give --allow-counterfactual to keep it)"}]
    meta = dict(summary.get("meta") or {})
    recorded = summary.get("recorded_mode")
    condition = meta.get("mode")
    if _missing(condition):
        condition = recorded
    trials, source = _trials_of(name, summary, study)
    if not trials:
        return [], [{**base, "trial": None, "reason": "no 'start' in the trial events (give "
                                                      "--start/--end/--outcome or manifest columns)"}]
    missing = [f for f in ("participant", "rope") if _missing(meta.get(f))]
    if _missing(condition):
        missing.append("mode")
    mismatch = bool(not _missing(recorded) and not _missing(condition)
                    and str(canonical_name(recorded, modes)).lower()
                    != str(canonical_name(condition, modes)).lower())
    key = _content_key(name, summary, log)
    rows, excluded = [], []
    extras = {k: v for k, v in meta.items() if k not in _META and k not in _NOT_EXTRA}
    several = len(trials) > 1
    for tr in trials:
        trial_id = tr["index"] if several or _missing(meta.get("trial")) else meta["trial"]
        if tr["excluded"] or missing:
            why = tr["excluded"] or (f"no {', '.join(missing)} (give a manifest row or a /trial/meta "
                                     "topic)")
            excluded.append({**base, "trial": trial_id, "reason": why})
            continue
        rows.append({
            **extras, "log": log, "participant": str(meta["participant"]).strip(),
            "expertise": meta.get("expertise"), "rope": canonical_name(meta["rope"], ropes),
            "mode": canonical_name(condition, modes),
            "replay_mode": canonical_name(replay_mode, modes),
            "recorded_mode": canonical_name(recorded, modes), "trial": trial_id,
            "order": None if several or _missing(meta.get("order")) else meta["order"],
            "success": bool(tr["success"]), "completion_time_s": tr["completion_time_s"],
            "safety_stops": tr["safety_stops"], "failure_reason": tr["failure_reason"],
            "start_s": tr["start_s"], "end_s": tr["end_s"], "outcome_source": source,
            "counterfactual": bool(cf), "condition_mismatch": mismatch, "summary": name,
            "_content": key,
        })
    return rows, excluded


def _content_key(name: str, summary: dict[str, Any], log: str) -> str:
    """What identifies the recording: its content hash, else the summary's folder and the log name."""
    key = summary.get("replay_key")
    sha = key.get("input_sha256") if isinstance(key, dict) else None
    if isinstance(sha, str) and sha:
        return f"sha256:{sha}"
    return f"path:{Path(name).parent.as_posix()}/{log}"


def _rank(df: pd.DataFrame) -> pd.DataFrame:
    """Fill a missing ``order`` with the trial's rank in time within its participant."""
    if "order" not in df.columns:
        df["order"] = None
    if "trial" in df.columns:  # a numeric trial id is the presentation order
        num = pd.to_numeric(df["trial"], errors="coerce")
        df["order_source"] = ["given" if not _missing(o) else "trial" if n == n and n == int(n) and n >= 1
                              else "log time" for o, n in zip(df["order"], num, strict=True)]
        df["order"] = [int(n) if s == "trial" else o
                       for o, n, s in zip(df["order"], num, df["order_source"], strict=True)]
    else:
        df["order_source"] = ["given" if not _missing(o) else "log time" for o in df["order"]]
    if (df["order_source"] == "log time").any():
        start = df["start_s"] if "start_s" in df.columns else pd.Series(0.0, index=df.index)
        rank = (df.assign(_t=pd.to_numeric(start, errors="coerce").fillna(0.0))
                .sort_values(["_t", "log"]).groupby("participant", sort=False).cumcount() + 1)
        df["order"] = [o if s == "given" else int(rank[i])
                       for i, (o, s) in enumerate(zip(df["order"], df["order_source"], strict=True))]
    return df


def build_trial_table(summaries: Iterable[tuple[str, dict[str, Any]]], study: StudyParams, *,
                      allow_counterfactual: bool = False) -> TrialTable:
    """The trial table from ``(name, summary dict)`` pairs (columns: module docstring).

    Parameters
    ----------
    summaries : iterable of (str, dict)
        Summary name (e.g. its file) and content, as ``assistdlo replay`` writes it.
    study : StudyParams
        The ``[study]`` section: ``time_limit_s``, ``safety_stops_for_failure``, ``modes``,
        ``ropes`` (:func:`~assistdlo.analysis.design.apply_design` puts a design's into it).
    allow_counterfactual : bool
        Keep replays under a mode other than the recorded one.
    """
    rows: list[dict[str, Any]] = []
    excluded: list[dict[str, Any]] = []
    for name, s in summaries:
        r, x = _rows_of(name, s, study, allow_counterfactual)
        rows += r
        excluded += x
    # one row per recorded trial (rules: module docstring): real replays before counterfactual
    # ones, the 'recorded' replay first, then by summary name
    rows.sort(key=lambda r: (str(r["log"]), str(r.get("trial")), bool(r.get("counterfactual")),
                             str(r.get("replay_mode")).lower() != "recorded", str(r["summary"])))
    kept, seen = [], {}
    for r in rows:
        content = r.pop("_content", None) or r["log"]
        cf_mode = str(r.get("replay_mode")).lower() if r.get("counterfactual") else None
        key = (content, str(r.get("trial")), r.get("start_s"), cf_mode)
        if key in seen:
            excluded.append({"log": r["log"], "replay_mode": r.get("replay_mode"), "trial": r.get("trial"),
                             "summary": r["summary"],
                             "reason": f"the same trial is already in the table from {seen[key]}"})
            continue
        seen[key] = r["summary"]
        kept.append(r)
    table = pd.DataFrame(kept)
    if len(table):
        table = _rank(table)
    lead = [c for c in TABLE_COLUMNS if c in table.columns]
    table = table[lead + [c for c in table.columns if c not in lead]] if len(table) else table
    return TrialTable(table.reset_index(drop=True),
                      pd.DataFrame(excluded, columns=list(EXCLUDED_COLUMNS)))


def summary_files(folders: Iterable[str | Path]) -> list[Path]:
    """Every ``*.summary.json`` in the given replay output folders (sorted)."""
    out: list[Path] = []
    for f in folders:
        p = Path(f)
        out += sorted(p.glob("*.summary.json")) if p.is_dir() else [p]
    return out


def read_summaries(paths: Iterable[str | Path]) -> list[tuple[str, dict[str, Any]]]:
    """Load summary JSON files as ``(path, dict)``.

    Raises
    ------
    InputError
        A missing file, invalid JSON or not a JSON object (naming the file).
    """
    out = []
    for path in paths:
        p = Path(path)
        try:
            data = json.loads(p.read_text(encoding="utf-8"))
        except FileNotFoundError as err:
            raise InputError(f"replay summary {str(p)!r} does not exist") from err
        except json.JSONDecodeError as err:
            raise InputError(f"replay summary {str(p)!r} is not valid JSON: {err}") from err
        except UnicodeDecodeError as err:
            raise InputError(f"replay summary {str(p)!r} is not a JSON text file (binary content, "
                             "e.g. a log file; give the .summary.json that replay writes)") from err
        except IsADirectoryError as err:
            raise InputError(f"replay summary {str(p)!r} is a folder with no *.summary.json") from err
        except OSError as err:
            raise InputError(f"replay summary {str(p)!r} could not be read: {err.strerror or err}"
                             ) from err
        if not isinstance(data, dict):
            raise InputError(f"replay summary {str(p)!r} must be a JSON object, got "
                             f"{type(data).__name__}")
        out.append((str(p), data))
    return out


def table_from_summary_files(paths: Iterable[str | Path], study: StudyParams, *,
                             allow_counterfactual: bool = False) -> TrialTable:
    """:func:`build_trial_table` over summary files (or folders of them)."""
    return build_trial_table(read_summaries(summary_files(paths)), study,
                             allow_counterfactual=allow_counterfactual)
