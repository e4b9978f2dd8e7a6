"""``assistdlo trials``: replay output folders -> the study's trial table (``assistdlo-stats --trials``).

Examples::

    assistdlo trials runs --out trials.csv
    assistdlo trials runs/p01 runs/p02 --out trials.csv --design design.toml
    assistdlo trials runs --out all.csv --allow-counterfactual

One row per trial from each ``*.summary.json`` (rules:
:mod:`assistdlo.analysis.trialtable`); trials left out (counterfactual replays,
no usable events, no metadata, failed replays of ``index.csv``) are listed with
their reason on stdout and in ``<out stem>.excluded.csv``. ``--out`` is CSV
(``.csv``) or Parquet (``.parquet``), chosen by its suffix. Rows whose
recorded mode is not the condition the manifest or ``/trial/meta`` names
(``condition_mismatch``) are warned about. Exit status 0 when a table was
written, 2 when no trial could be tabulated (``--out`` is then replaced by a
table with the header only, so no earlier table survives).
"""

from __future__ import annotations

import argparse
import csv
import io
from pathlib import Path

import pandas as pd

from assistdlo.errors import InputError, format_choices
from assistdlo.files import atomic_write_bytes, atomic_write_text
from assistdlo.params import load_params

_MAX_LISTED = 20


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("trials", help="the study's trial table (trials.csv) from replay summaries",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("inputs", nargs="+", metavar="OUT_DIR",
                   help="folders written by `assistdlo replay` (or summary.json files)")
    p.add_argument("--out", default="trials.csv", metavar="CSV",
                   help="table to write: .csv or .parquet (default trials.csv)")
    p.add_argument("--params", metavar="FILE",
                   help="TOML overrides, e.g. [study] time_limit_s (default: the paper's 180 s)")
    p.add_argument("--design", metavar="TOML",
                   help="study design file (as assistdlo-stats --design reads it): its condition "
                   "and object names are matched case-insensitively, its time_limit_s counts "
                   "failures")
    p.add_argument("--allow-counterfactual", action="store_true",
                   help="keep replays under a mode other than the recorded one, as extra rows "
                   "(counterfactual True) beside the trial's real row")
    p.set_defaults(func=run)


def _failed_replays(folders: list[Path]) -> list[dict]:
    """Rows of ``index.csv`` whose replay failed (they have no summary)."""
    out = []
    for d in folders:
        index = d / "index.csv"
        if not (d.is_dir() and index.is_file()):
            continue
        with open(index, newline="", encoding="utf-8") as fh:
            for r in csv.DictReader(fh):
                if r.get("status") == "failed":
                    out.append({"log": r.get("trial", ""), "replay_mode": r.get("mode", ""),
                                "trial": None, "summary": str(index),
                                "reason": f"replay failed: {r.get('error', '')}"})
    return out


def run(args: argparse.Namespace) -> int:
    from assistdlo.analysis.design import apply_design
    from assistdlo.analysis.trialtable import (
        TABLE_COLUMNS,
        build_trial_table,
        read_summaries,
        summary_files,
    )

    out = Path(args.out)
    if out.suffix.lower() not in _WRITERS:
        raise InputError(f"--out {str(out)!r}: unknown table format {out.suffix!r}; valid are "
                         f"{format_choices(sorted(_WRITERS))}")
    study = apply_design(load_params(args.params).study, args.design)
    folders = [Path(p) for p in args.inputs]
    for f in folders:
        if not f.exists():
            raise InputError(f"{str(f)!r} does not exist (give folders written by `assistdlo replay`)")
    files = summary_files(folders)
    failed = _failed_replays(folders)
    if not files and not failed:
        raise InputError(f"no *.summary.json in {', '.join(map(str, folders))}: run `assistdlo "
                         "replay LOGS --out DIR` first")
    tt = build_trial_table(read_summaries(files), study,
                           allow_counterfactual=args.allow_counterfactual)
    excluded = pd.concat([tt.excluded, pd.DataFrame(failed, columns=tt.excluded.columns)],
                         ignore_index=True) if failed else tt.excluded
    side = out.with_name(f"{out.stem}.excluded.csv")
    # an empty run replaces the table by its header: a stale table never survives
    table = tt.table if len(tt.table) else pd.DataFrame(columns=list(TABLE_COLUMNS))
    atomic_write_bytes(out, _WRITERS[out.suffix.lower()](table))
    atomic_write_text(side, excluded.to_csv(index=False, lineterminator="\n"))
    n_p = tt.table["participant"].nunique() if len(tt.table) else 0
    print(f"{len(files)} summaries: {len(tt.table)} trials of {n_p} participants"
          + (f" -> {out}" if len(tt.table) else "") + f"; {len(excluded)} excluded -> {side}")
    for r in excluded.head(_MAX_LISTED).itertuples(index=False):
        trial = "" if pd.isna(r.trial) else f" trial {r.trial}"
        print(f"  excluded {r.log}{trial} ({Path(str(r.summary)).name}): {r.reason}")
    if len(excluded) > _MAX_LISTED:
        print(f"  ... and {len(excluded) - _MAX_LISTED} more in {side}")
    _warn_mismatch(tt.table)
    if not len(tt.table):
        raise InputError(f"no trial could be tabulated from {', '.join(map(str, folders))} "
                         f"({len(excluded)} excluded, listed above)")
    return 0


def _warn_mismatch(table: pd.DataFrame) -> None:
    """Warn about rows whose recorded mode is not the labelled condition."""
    if not len(table) or "condition_mismatch" not in table.columns:
        return
    bad = table[table["condition_mismatch"].astype(bool)]
    if not len(bad):
        return
    print(f"  warning: {len(bad)} trial(s) were recorded under another mode than their condition "
          "(column condition_mismatch): the manifest or /trial/meta labels do not match what the "
          "controller ran")
    for r in bad.head(_MAX_LISTED).itertuples(index=False):
        print(f"    {r.log}: condition {r.mode!r}, recorded mode {r.recorded_mode!r}")
    if len(bad) > _MAX_LISTED:
        print(f"    ... and {len(bad) - _MAX_LISTED} more")


def _csv_bytes(df: pd.DataFrame) -> bytes:
    return df.to_csv(index=False, lineterminator="\n").encode("utf-8")


def _parquet_bytes(df: pd.DataFrame) -> bytes:
    """Parquet (pyarrow); object columns of mixed types (a trial id 3 or 'a') are written as text."""
    df = df.copy()
    for c in df.columns:
        if df[c].dtype == object:
            kinds = {type(v) for v in df[c] if v is not None and v == v}
            if len(kinds) > 1:
                df[c] = [None if v is None or v != v else str(v) for v in df[c]]
    buf = io.BytesIO()
    df.to_parquet(buf, engine="pyarrow", index=False)
    return buf.getvalue()


_WRITERS = {".csv": _csv_bytes, ".parquet": _parquet_bytes}
