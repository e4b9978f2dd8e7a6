"""``assistdlo params``: list every parameter with its default, unit, valid range and source."""

from __future__ import annotations

import argparse
import json

from assistdlo.params import describe, load_params


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("params", help="list every parameter (default, unit, valid range, source)")
    p.add_argument("--params", metavar="FILE", help="TOML file of overrides to apply first")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    rows = describe(load_params(args.params))
    if args.json:
        print(json.dumps(rows, indent=2, default=list))
        return 0
    for r in rows:
        value = r["value"]
        valid = r["valid"] or "-"
        print(f"{r['section']}.{r['name']:<28} {value!s:<24} {r['unit']:<10} {valid:<14} "
              f"{r['source']:<5} {r['doc']}")
    return 0
