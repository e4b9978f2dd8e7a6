"""``assistdlo calibrate``: rope flexural rigidity from a cantilever test, and back.

Modes (one per call):

- measure (default): ``--length L --mass M --free-length LF --projection B``
  [``--tol-length --tol-mass --tol-free-length --tol-projection``] -> lambda, K,
  EI and its interval; ``--save NAME`` stores the result in the rope file.
- ``--predict``: ``--ei EI --length L --mass M --free-length LF`` (or
  ``--rope NAME [--free-length LF]``) -> the expected projection.
- ``--table``: the lookup table as CSV.

``--plot FILE`` draws the shape and the b/L-vs-K curve with the point marked.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import warnings
from pathlib import Path

from assistdlo.errors import InputError, format_choices
from assistdlo.params import Params, load_params


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "calibrate",
        help="rope EI from a cantilever test (heavy elastica), or the projection a rope would show",
        description=__doc__.split("\n\n", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--predict", action="store_true", help="predict the projection of a rope of known EI")
    mode.add_argument("--table", action="store_true", help="print the lookup table as CSV")
    p.add_argument("--length", type=float, metavar="L", help="total rope length (m)")
    p.add_argument("--mass", type=float, metavar="M", help="total rope mass (kg)")
    p.add_argument("--free-length", type=float, metavar="LF", help="free (clamped-out) length (m)")
    p.add_argument("--projection", type=float, metavar="B", help="measured horizontal projection b_proj (m)")
    p.add_argument("--tol-length", type=float, default=0.0, metavar="DL", help="+- tolerance of L (m)")
    p.add_argument("--tol-free-length", type=float, metavar="DLF", help="+- tolerance of LF (m, default DL)")
    p.add_argument("--tol-mass", type=float, default=0.0, metavar="DM", help="+- tolerance of M (kg)")
    p.add_argument("--tol-projection", type=float, default=0.0, metavar="DB", help="+- tolerance of B (m)")
    p.add_argument("--ei", type=float, metavar="EI", help="flexural rigidity (N m^2) for --predict")
    p.add_argument("--rope", metavar="NAME", help="take L, M and EI of --predict from the rope file")
    p.add_argument("--ropes-file", metavar="FILE", help="rope file (default data/ropes.toml)")
    p.add_argument("--save", metavar="NAME", help="add/update rope NAME in the rope file with the result")
    p.add_argument("--diameter", type=float, metavar="D", help="rope diameter (m) for --save")
    p.add_argument("--colour", metavar="R,G,B", help="rope colour 0-255 for --save")
    p.add_argument("--description", metavar="TEXT", help="rope description for --save")
    p.add_argument("--plot", metavar="FILE", help="draw the shape and the b/L-vs-K curve (png, pdf, svg)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--params", metavar="FILE", help="TOML file of parameter overrides")
    p.set_defaults(func=run)


def _need(args: argparse.Namespace, *names: str) -> None:
    missing = [f"--{n.replace('_', '-')}" for n in names if getattr(args, n) is None]
    if missing:
        raise InputError(f"missing {', '.join(missing)}")


_POSITIVE = {"length": "m", "mass": "kg", "free_length": "m", "projection": "m", "ei": "N m^2", "diameter": "m"}
_TOLERANCES = ("tol_length", "tol_free_length", "tol_mass", "tol_projection")


def _check_numbers(args: argparse.Namespace) -> None:
    """Measured quantities are finite and > 0, tolerances finite and >= 0 (errors name the flag)."""
    import math

    from assistdlo.commands.common import check_positive

    for name, unit in _POSITIVE.items():
        check_positive(getattr(args, name, None), f"--{name.replace('_', '-')}", unit)
    for name in _TOLERANCES:
        value = getattr(args, name, None)
        if value is not None and not (math.isfinite(value) and value >= 0):
            raise InputError(f"--{name.replace('_', '-')} must be a finite number >= 0, got {value!r}")


def _colour(text: str) -> tuple[int, int, int]:
    try:
        rgb = tuple(int(v) for v in text.split(","))
    except ValueError as err:
        raise InputError(f"--colour must be R,G,B integers 0-255, got {text!r}") from err
    if len(rgb) != 3 or not all(0 <= c <= 255 for c in rgb):
        raise InputError(f"--colour must be R,G,B integers 0-255, got {text!r}")
    return rgb  # type: ignore[return-value]


def run(args: argparse.Namespace) -> int:
    from assistdlo.analysis.elastica_table import elastica_table

    _check_numbers(args)
    params = load_params(args.params)
    if args.plot:
        _check_plot_format(args.plot)
    table = elastica_table(params.elastica)
    if args.table:
        return _print_table(table)
    if args.predict:
        return _predict(args, params, table)
    return _measure(args, params, table)


def _print_table(table) -> int:
    print("K,b_over_L,one_minus_b_over_L,tip_drop_over_L,tip_angle_rad")
    for row in zip(table.K, table.b_over_L, table.one_minus_b, table.drop, table.tip_angle_rad, strict=True):
        print(",".join(f"{v:.12g}" for v in row))
    return 0


def _predict(args: argparse.Namespace, params: Params, table) -> int:
    from assistdlo.analysis.calibration import predict

    length, mass, ei, name, lam = args.length, args.mass, args.ei, None, None
    if args.rope:
        from assistdlo.ropes import get_rope

        rope = get_rope(args.rope, args.ropes_file)
        name = rope.name
        if length is None and mass is None:
            lam = rope.lambda_kg_per_m  # the rope file's (published) lambda
        length = rope.length_m if length is None else length
        mass = rope.mass_kg if mass is None else mass
        ei = rope.EI_Nm2 if ei is None else ei
    args.length, args.mass, args.ei = length, mass, ei
    _need(args, "ei", "length", "mass", "free_length")
    if lam is None:
        for flag, v in (("--length", length), ("--mass", mass)):
            if not v > 0:
                raise InputError(f"{flag} must be positive, got {v!r}")
        lam = mass / length
    if args.free_length > length:
        raise InputError(f"--free-length {args.free_length!r} m exceeds the rope length {length!r} m"
                         f"{f' of rope {name!r}' if name else ''}: the clamp cannot free more rope "
                         "than there is")
    p = predict(ei, lam, args.free_length, params=params.elastica, table=table)
    if args.plot:
        _plot(args.plot, name or "rope", p.x_m, p.y_m, p.K, p.ratio, p.projection_m, table)
    if args.json:
        print(json.dumps(dict(p.to_dict(), rope=name), indent=2))
        return 0
    print(f"lambda      {p.lambda_kg_per_m:.6g} kg/m")
    print(f"K           {p.K:.6g}")
    print(f"b/L_free    {p.ratio:.8f}")
    print(f"projection  {p.projection_m:.6g} m")
    print(f"tip drop    {p.drop_m:.6g} m, tip angle {math.degrees(p.tip_angle_rad):.3f} deg")
    return 0


def _measure(args: argparse.Namespace, params: Params, table) -> int:
    from assistdlo.analysis.calibration import ElasticaRangeWarning, calibrate

    _need(args, "length", "mass", "free_length", "projection")
    with warnings.catch_warnings():  # printed below as one line each
        warnings.simplefilter("ignore", ElasticaRangeWarning)
        c = calibrate(
            args.length,
            args.mass,
            args.free_length,
            args.projection,
            tol_length_m=args.tol_length,
            tol_mass_kg=args.tol_mass,
            tol_free_length_m=args.tol_free_length,
            tol_projection_m=args.tol_projection,
            params=params.elastica,
            table=table,
        )
    for w in c.warnings:
        print(f"assistdlo calibrate: warning: {w}", file=sys.stderr)
    if args.plot:
        sol = table.solve(c.K, params.elastica)
        x, y = sol.shape()
        _plot(args.plot, args.save or "measurement", x * c.free_length_m, y * c.free_length_m, c.K, c.ratio,
              c.projection_m, table)
    saved = _save(args, c) if args.save else None
    if args.json:
        print(json.dumps(dict(c.to_dict(), saved=saved), indent=2))
        return 0
    print(f"lambda      {c.lambda_kg_per_m:.6g} kg/m")
    print(f"b/L_free    {c.ratio:.8f}")
    print(f"K           {c.K:.6g}")
    print(f"EI          {c.EI_Nm2:.6g} N m^2")
    print(f"EI interval {_interval(c.EI_interval_Nm2)} N m^2 (corners of the tolerance box)")
    print(f"EI linear   {_interval(c.EI_linear_Nm2)} N m^2 (first-order worst case)")
    if saved:
        print(f"saved rope {args.save!r} -> {saved}")
    return 0


def _interval(bounds: tuple[float, float]) -> str:
    """``[lo, hi]``; a bound the tolerances do not limit reads 0 (clipped) or 'unbounded'."""
    lo, hi = bounds
    low = "0 (clipped)" if lo <= 0.0 else f"{lo:.6g}"
    high = "unbounded" if not math.isfinite(hi) else f"{hi:.6g}"
    return f"[{low}, {high}]"


def _save(args: argparse.Namespace, c) -> str:
    import dataclasses

    from assistdlo.ropes import Rope, load_ropes

    path = Path(args.ropes_file) if args.ropes_file else None
    existing = load_ropes(path).get(args.save) if (path is None or path.exists()) else None
    if existing is None and (args.diameter is None or args.colour is None):
        raise InputError(f"--save {args.save!r}: a new rope needs --diameter and --colour")
    base = existing or Rope(args.save, 1.0, 1.0, 1.0, 1.0, 1.0, (0, 0, 0))
    rope = dataclasses.replace(
        base,
        length_m=c.length_m,
        mass_kg=c.mass_kg,
        lambda_kg_per_m=c.lambda_kg_per_m,
        EI_Nm2=c.EI_Nm2,
        **({"diameter_m": args.diameter} if args.diameter is not None else {}),
        **({"colour_rgb": _colour(args.colour)} if args.colour is not None else {}),
        **({"description": args.description} if args.description is not None else {}),
    )
    from assistdlo.ropes import save_rope

    return str(save_rope(rope, path))


def _check_plot_format(path: str) -> None:
    """Refuse a ``--plot`` extension matplotlib cannot write, before any work is done."""
    from matplotlib.backend_bases import FigureCanvasBase

    ext = Path(path).suffix.lstrip(".").lower() or "png"  # no extension: PNG (plot_calibration)
    valid = sorted(FigureCanvasBase.get_supported_filetypes())
    if ext not in valid:
        raise InputError(f"--plot {path!r}: matplotlib cannot write {ext!r} files; valid extensions "
                         f"are {format_choices(valid)}")


def _plot(path: str, label: str, x, y, K: float, ratio: float, projection_m: float, table) -> None:
    from assistdlo.analysis.calibration_report import Curve, plot_calibration

    plot_calibration(path, [Curve(label, x, y, K, ratio, "C0", projection_m)], table)


def demo(out: Path, params: Params) -> list[str]:
    """Worked example for the rope database: markdown table and a figure under ``out``."""
    from assistdlo.analysis.calibration import predict
    from assistdlo.analysis.calibration_report import (
        Curve,
        format_worked_example,
        plot_calibration,
        worked_example,
    )
    from assistdlo.analysis.elastica_table import elastica_table
    from assistdlo.files import atomic_write_text
    from assistdlo.ropes import load_ropes

    ropes = load_ropes()
    table = elastica_table(params.elastica)
    rows = worked_example(ropes, params.elastica, table)
    md = out / "calibration_example.md"
    atomic_write_text(md, format_worked_example(rows))
    curves = []
    for row in rows:
        rope = ropes[row["rope"]]
        rgb = tuple(v / 255 for v in rope.colour_rgb)
        for lf in (row["free_length_half_m"], 0.5):
            p = predict(rope.EI_Nm2, rope.lambda_kg_per_m, lf, params=params.elastica, table=table)
            curves.append(Curve(f"{rope.name} L_free={lf:.2f} m", p.x_m, p.y_m, p.K, p.ratio, rgb))
    fig = plot_calibration(out / "figures" / "calibration_ropes.png", curves, table,
                           "Paper ropes: b/L = 0.5 and L_free = 0.5 m")
    lines = [f"{r['rope']}: b/L = 0.5 at L_free = {r['free_length_half_m']:.3f} m, "
             f"b_proj = {1e3 * r['projection_0.5_m']:.1f} mm at 0.5 m" for r in rows]
    return [*lines, f"table -> {md}", f"figure -> {fig}"]
