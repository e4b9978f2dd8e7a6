"""``assistdlo assist funnel``: the funnel-versus-magnet experiment (paper Figs 4-5)."""

from __future__ import annotations

import argparse
from pathlib import Path

from assistdlo.params import Params, load_params


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("assist", help="assistance experiments (funnel vs magnet)")
    sp = p.add_subparsers(dest="assist_command", required=True)
    f = sp.add_parser("funnel", help="SA-LB vs SA-CBF on a scripted approach: figures + clearances")
    f.add_argument("--out", default="reports", help="output folder; figures go to OUT/figures (default: reports)")
    f.add_argument("--params", metavar="FILE", help="TOML file of parameter overrides")
    f.add_argument("--rope", default="Blue", help="rope whose radius the scene uses (default: Blue)")
    f.add_argument("--sweep", action="store_true",
                   help="also sweep start height, start distance and human speed (54 scenes, ~1 min): "
                        "table printed and written to OUT/funnel_sweep.csv")
    f.set_defaults(func=run)


def demo(out: Path, params: Params, rope: str = "Blue") -> list[str]:
    """Run the funnel-versus-magnet experiment; figures into ``out/figures``; return printed lines."""
    from assistdlo.assist.funnel import run_funnel
    from assistdlo.assist.funnel_plot import save_funnel_figures

    scene, results = run_funnel(params, rope)
    paths = save_funnel_figures(scene, results, params, Path(out) / "figures")
    lines = [r.line() for r in results.values()]
    lines += [f"figure -> {p}" for p in paths]
    return lines


def sweep(out: Path, params: Params, rope: str = "Blue") -> list[str]:
    """The geometry/speed sweep of the experiment; CSV into ``out``; return printed lines."""
    from assistdlo.assist.funnel import SweepRow, sweep_funnel, sweep_summary
    from assistdlo.files import atomic_write_text

    rows = sweep_funnel(params, rope)
    path = Path(out) / "funnel_sweep.csv"
    atomic_write_text(path, "\n".join([SweepRow.CSV_HEADER, *(r.csv() for r in rows)]) + "\n")
    return [*sweep_summary(rows), f"table -> {path}"]


def run(args: argparse.Namespace) -> int:
    params = load_params(args.params)
    for line in demo(Path(args.out), params, args.rope):
        print(line)
    if args.sweep:
        for line in sweep(Path(args.out), params, args.rope):
            print(line)
    return 0
