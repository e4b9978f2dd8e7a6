"""``assistdlo study``: the in-silico user study (simulated participants in MuJoCo).

Examples::

    assistdlo study simulate --design data/insilico/tiny.toml --out runs/tiny
    assistdlo study simulate --design data/insilico/default.toml --out runs/default --workers 2
    assistdlo study simulate --design study.toml --out runs --dask tcp://127.0.0.1:8786
    assistdlo study report runs/default --out reports/insilico

``simulate`` writes one MCAP log per trial (``/trial/meta``, ``/trial/events``)
and ``manifest.csv``; it is resumable (complete trials are skipped unless
``--force``). ``report`` is ``assistdlo replay RUNS --mode recorded`` ->
``assistdlo trials`` -> ``assistdlo-stats --design``, plus the in-silico tables,
figures and the comparison of effect directions with the paper (see
docs/insilico/README.md). These are simulated participants under stated
assumptions, never a substitute for a user study.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from assistdlo.errors import InputError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("study", help="in-silico user study: simulate participants, report like a lab",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ss = p.add_subparsers(dest="study_cmd", metavar="{simulate,report}")
    s = ss.add_parser("simulate", help="simulate every trial of a design (one MCAP log each, manifest.csv)")
    s.add_argument("--design", required=True, metavar="TOML", help="study design (see data/insilico/*.toml)")
    s.add_argument("--out", required=True, metavar="DIR", help="folder for the logs and manifest.csv")
    s.add_argument("--workers", type=int, default=1, metavar="N", help="worker processes (default 1)")
    s.add_argument("--dask", metavar="ADDRESS", help="run the trials on this Dask scheduler")
    s.add_argument("--force", action="store_true", help="re-run trials that are complete")
    s.set_defaults(func=run_simulate)
    r = ss.add_parser("report", help="replay -> trials -> stats on simulated runs, plus in-silico tables")
    r.add_argument("runs", metavar="RUNS", help="folder written by `assistdlo study simulate`")
    r.add_argument("--out", required=True, metavar="DIR", help="report folder (report.md, trials.csv, ...)")
    r.add_argument("--design", metavar="TOML", help="design file (default: RUNS/design.toml)")
    r.add_argument("--workers", type=int, default=1, metavar="N", help="replay worker processes (default 1)")
    r.add_argument("--sensitivity", metavar="MD", help="a sensitivity.md (python -m assistdlo.study.sensitivity) "
                   "to include as the report's sensitivity section")
    r.set_defaults(func=run_report)
    p.set_defaults(func=lambda a: (p.print_help(), 2)[1])


def run_simulate(args: argparse.Namespace) -> int:
    os.environ.setdefault("MUJOCO_GL", "osmesa")
    os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
    from assistdlo.study.design import load_design
    from assistdlo.study.simulate import simulate

    design = load_design(args.design)
    if args.workers < 1:
        raise InputError(f"--workers must be >= 1, got {args.workers}")
    print(f"{design.name}: {design.n_trials} trials, perception {design.perception} -> {args.out}")

    def show(row: dict) -> None:
        if row.get("status") == "ok":
            tct = row.get("tct_sim_s")
            print(f"  {row['trial']}: {'success' if str(row.get('success_sim')) == 'True' else 'failure'}"
                  f"{f' TCT {float(tct):.1f} s' if tct not in ('', None) else ''}, crossings "
                  f"{row.get('crossings_start')} -> {row.get('crossings_end')}, {float(row.get('wall_s', 0)):.0f} s",
                  flush=True)
        else:
            print(f"  {row['trial']}: FAILED TO RUN: {row.get('error')}", flush=True)

    res = simulate(design, Path(args.out), workers=args.workers, dask=args.dask, resume=not args.force,
                   progress=show)
    print(f"{res['ran']} run, {res['skipped']} already complete, {res['failed']} failed to run -> "
          f"{res['manifest']}")
    return 1 if res["failed"] else 0


def run_report(args: argparse.Namespace) -> int:
    from assistdlo.study.report import make_report

    res = make_report(args.runs, args.out, design_path=args.design, workers=args.workers,
                      sensitivity=args.sensitivity)
    print(f"report -> {Path(args.out) / 'report.md'}")
    d = res["directions"]
    print(f"effect directions agreeing with the paper: {(d.agrees == 'yes').sum()} of {(d.agrees != 'n/a').sum()}")
    return 0
