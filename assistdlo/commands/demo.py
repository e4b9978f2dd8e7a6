"""``assistdlo demo``: run every capability on bundled or synthetic data into ``reports/``.

Each capability contributes one step, a function ``demo(out, params) -> list[str]``
that writes its outputs under ``out`` and returns lines to print.
"""

from __future__ import annotations

import argparse
import importlib
import time
from pathlib import Path

from assistdlo.errors import InputError, format_choices
from assistdlo.params import Params, load_params

#: (label, "module:function") in the order the pipeline runs.
DEMO_STEPS: tuple[tuple[str, str], ...] = (
    ("parameters", "assistdlo.commands.demo:demo_params"),
    ("synthetic scenes", "assistdlo.commands.demo:demo_scenes"),
    ("perception", "assistdlo.commands.perceive:demo"),
    ("assist funnel", "assistdlo.commands.assist:demo"),
    ("replay", "assistdlo.commands.replay:demo"),
    ("online (simulator)", "assistdlo.commands.online:demo"),
    ("calibration", "assistdlo.commands.calibrate:demo"),
    ("study statistics", "assistdlo.analysis.cli:demo"),
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="run every capability on bundled data, results into reports/")
    p.add_argument("--out", default="reports", help="output folder (default: reports)")
    p.add_argument("--params", metavar="FILE", help="TOML file of parameter overrides")
    p.add_argument(
        "--only", action="append", metavar="STEP",
        help="run only this step (repeatable): " + ", ".join(repr(label) for label, _ in DEMO_STEPS),
    )
    p.set_defaults(func=run)


def demo_params(out: Path, params: Params) -> list[str]:
    """Write the parameter table actually used as JSON."""
    import json

    from assistdlo.files import atomic_write_text
    from assistdlo.params import describe

    path = out / "params.json"
    atomic_write_text(path, json.dumps(describe(params), indent=2, default=list) + "\n")
    return [f"{len(describe(params))} parameters -> {path}"]


def demo_scenes(out: Path, params: Params) -> list[str]:
    """Contact sheets of the synthetic scenes (:func:`assistdlo.sim.preview.demo`)."""
    from assistdlo.sim.preview import demo

    return demo(out, params.sim)


def run(args: argparse.Namespace) -> int:
    labels = [label for label, _ in DEMO_STEPS]
    unknown = [name for name in args.only or () if name not in labels]
    if unknown:
        raise InputError(f"--only {unknown[0]!r} is not a demo step; valid steps are {format_choices(labels)}")
    params = load_params(args.params)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for label, target in DEMO_STEPS:
        if args.only and label not in args.only:
            continue
        module_name, func_name = target.split(":")
        func = getattr(importlib.import_module(module_name), func_name)
        t0 = time.perf_counter()
        lines = func(out, params)
        print(f"[{label}] done in {time.perf_counter() - t0:.1f} s")
        for line in lines:
            print(f"  {line}")
    return 0
