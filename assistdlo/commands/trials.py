"""``assistdlo trials``: replay output folders -> the study's trial table (``assistdlo-stats --trials``).

Examples::

    assistdlo trials runs --out trials.csv
    assistdlo trials runs/p01 runs/p02 --out trials.csv --design design.toml
    assistdlo trials runs --out all.csv --allow-counterfactual

One row per trial from each ``*.summary.json`` (rules:
:mod:`assistdlo.analysis.trialtable`); trials left out (counterfactual replays,
no usable events, no metadata, failed replays of ``index.csv``) are listed with
their reason on stdout and in ``<out stem>.excluded.csv``. Exit status 0 when
a table was written, 2 when no trial could be tabulated.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import pandas as pd

from assistdlo.errors import InputError
from assistdlo.files import atomic_write_text
from assistdlo.params import Params, load_params

_MAX_LISTED = 20


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("trials", help="the study's trial table (trials.csv) from replay summaries",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("inputs", nargs="+", metavar="OUT_DIR",
                   help="folders written by `assistdlo replay` (or summary.json files)")
    p.add_argument("--out", default="trials.csv", metavar="CSV", help="table to write (default trials.csv)")
    p.add_argument("--params", metavar="FILE",
                   help="TOML overrides, e.g. [study] time_limit_s (default: the paper's 180 s)")
    p.add_argument("--design", metavar="TOML",
                   help="study design file (as assistdlo-stats --design reads it): its condition "
                   "and object names are matched case-insensitively, its time_limit_s counts "
                   "failures")
    p.add_argument("--allow-counterfactual", action="store_true",
                   help="keep replays under a mode other than the recorded one")
    p.set_defaults(func=run)


def with_design(params: Params, design_path: str | Path) -> Params:
    """``params`` with the study design's conditions, objects and time limit.

    The design's names come first in ``study.modes``/``study.ropes`` (then the built-in mode
    names, so a replay mode such as ``sa-cbf`` still maps onto ``SA-CBF``).
    """
    from assistdlo.analysis.design import load_design

    design = load_design(design_path)
    study: dict[str, object] = {}
    if design.conditions:
        study["modes"] = list(dict.fromkeys([*design.conditions, *params.study.modes]))
    if design.objects:
        study["ropes"] = list(dict.fromkeys([*design.objects, *params.study.ropes]))
    if design.time_limit_s is not None:
        study["time_limit_s"] = float(design.time_limit_s)
    return params.replace(study=study) if study else params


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
    from assistdlo.analysis.trialtable import (
        build_trial_table,
        read_summaries,
        summary_files,
    )

    params = load_params(args.params)
    if args.design:
        params = with_design(params, args.design)
    folders = [Path(p) for p in args.inputs]
    for f in folders:
        if not f.exists():
            raise InputError(f"{str(f)!r} does not exist (give folders written by `assistdlo replay`)")
    files = summary_files(folders)
    failed = _failed_replays(folders)
    if not files and not failed:
        raise InputError(f"no *.summary.json in {', '.join(map(str, folders))}: run `assistdlo "
                         "replay LOGS --out DIR` first")
    tt = build_trial_table(read_summaries(files), params,
                           allow_counterfactual=args.allow_counterfactual)
    excluded = pd.concat([tt.excluded, pd.DataFrame(failed, columns=tt.excluded.columns)],
                         ignore_index=True) if failed else tt.excluded
    out = Path(args.out)
    side = out.with_name(f"{out.stem}.excluded.csv")
    if len(tt.table):
        atomic_write_text(out, tt.table.to_csv(index=False, lineterminator="\n"))
    atomic_write_text(side, excluded.to_csv(index=False, lineterminator="\n"))
    n_p = tt.table["participant"].nunique() if len(tt.table) else 0
    print(f"{len(files)} summaries: {len(tt.table)} trials of {n_p} participants"
          + (f" -> {out}" if len(tt.table) else "") + f"; {len(excluded)} excluded -> {side}")
    for r in excluded.head(_MAX_LISTED).itertuples(index=False):
        trial = "" if pd.isna(r.trial) else f" trial {r.trial}"
        print(f"  excluded {r.log}{trial} ({Path(str(r.summary)).name}): {r.reason}")
    if len(excluded) > _MAX_LISTED:
        print(f"  ... and {len(excluded) - _MAX_LISTED} more in {side}")
    if not len(tt.table):
        raise InputError(f"no trial could be tabulated from {', '.join(map(str, folders))} "
                         f"({len(excluded)} excluded, listed above)")
    return 0
