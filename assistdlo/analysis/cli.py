"""``assistdlo-stats``: trial logs -> GEE / mixed models -> report.

Usage::

    assistdlo-stats                                   # bundled reconstruction -> reports/
    assistdlo-stats --trials T.csv --survey S.csv --design design.toml --out reports/
    assistdlo-stats --summaries runs/                 # trial table from replay summaries

The paper comparison is on for the bundled reconstruction only; ``--compare-paper``
turns it on for other data of the paper's design, ``--no-compare-paper`` off.

Exit status 0 on success, 2 on bad input (one line on stderr naming the file,
row and column).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from assistdlo.errors import AssistDLOError
from assistdlo.params import Params, load_params

__all__ = ["build_parser", "demo", "main"]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="assistdlo-stats",
        description="Study analysis of any design: GEE for success, mixed models for times and "
                    "questionnaires, a Cox time-to-event model, Holm-corrected contrasts with "
                    "small-sample tests and effect sizes, condition x group interaction tests, "
                    "tables, figures and a report (docs/stats.md).")
    p.add_argument("--trials", metavar="FILE", help="trial table (.csv/.parquet); default: bundled data")
    p.add_argument("--survey", metavar="FILE", help="questionnaire table (.csv/.parquet) for --trials "
                   "or --summaries; default: none (the bundled data brings its own)")
    p.add_argument("--summaries", metavar="PATH", nargs="+",
                   help="build the trial table from replay summaries instead of --trials: "
                   "<trial>.<mode>.summary.json files or the folders assistdlo replay wrote them to")
    p.add_argument("--design", metavar="TOML", help="study design file: level order and reference "
                   "levels, questionnaire items and scales, subgroups, time limit (see "
                   "data/study/design.toml); default: levels from the data in order of appearance")
    cmp = p.add_mutually_exclusive_group()
    cmp.add_argument("--compare-paper", dest="compare_paper", action="store_true", default=None,
                     help="compare with the AssistDLO paper's published numbers (default: only for "
                     "the bundled reconstruction)")
    cmp.add_argument("--no-compare-paper", dest="compare_paper", action="store_false",
                     help="no comparison, also for the bundled data")
    p.add_argument("--out", default="reports", help="output folder (default: reports); replaced whole")
    p.add_argument("--params", metavar="FILE", help="TOML file of parameter overrides")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``assistdlo-stats``; returns the exit status."""
    args = build_parser().parse_args(argv)
    try:
        from assistdlo.analysis.design import apply_design, load_design
        from assistdlo.analysis.pipeline import run_report
        from assistdlo.analysis.schema import trials_from_summaries

        params = load_params(args.params)
        design = load_design(args.design) if args.design else None
        if args.summaries and args.trials:
            print("assistdlo-stats: error: give --trials or --summaries, not both", file=sys.stderr)
            return 2
        trials = args.trials
        if args.summaries:
            left_out: list[dict] = []
            # the design's time limit and level names count failures and match names
            trials = trials_from_summaries(args.summaries, apply_design(params.study, design),
                                           excluded=left_out)
            for row in left_out:
                print(f"assistdlo-stats: warning: excluded {row['summary']} (trial "
                      f"{row.get('trial')}): {row['reason']}", file=sys.stderr)
        if args.survey and trials is None:
            print("assistdlo-stats: error: --survey needs --trials or --summaries (the bundled "
                  "data has its own questionnaire table)", file=sys.stderr)
            return 2
        res = run_report(args.out, trials=trials, survey=args.survey, study=params.study,
                         analysis=params.analysis, design=design, compare_paper=args.compare_paper)
    except AssistDLOError as err:
        print(f"assistdlo-stats: error: {' / '.join(str(err).splitlines())}", file=sys.stderr)
        return 2
    for line in _summary_lines(res, Path(args.out)):
        print(line)
    return 0


def _summary_lines(res, out: Path) -> list[str]:
    m = res.analysis.tables["models"]
    flagged = int(((m["notes"] != "") | (m["warnings"] != "")).sum())
    bad = int((m["model"] == "not estimable").sum()) if len(m) else 0
    lines = [f"report -> {out / 'report.md'} and {out / 'report.html'} ({len(res.paths)} files, "
             f"{res.seconds:.1f} s)",
             f"{len(m)} models ({bad} not estimable, {flagged} with notes or warnings), "
             f"{len(res.analysis.tables['contrasts'])} contrasts"]
    if res.compared_with_paper and res.discrepancies is not None:
        lines.append(f"{len(res.discrepancies)} discrepancies with the paper listed in the report")
    return lines


def demo(out: Path, params: Params) -> list[str]:
    """``assistdlo demo`` step: the full default report on the bundled data into ``out/stats``."""
    from assistdlo.analysis.pipeline import run_report

    res = run_report(out / "stats", study=params.study, analysis=params.analysis)
    return _summary_lines(res, out / "stats")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
