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


def run(args: argparse.Namespace) -> int:
    for line in demo(Path(args.out), load_params(args.params), args.rope):
        print(line)
    return 0
