"""``assistdlo sim``: synthetic trials. ``sim record`` writes a scripted trial as a real ROS log."""

from __future__ import annotations

import argparse
import math
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    from assistdlo.io.writers import WRITER_FORMATS

    p = sub.add_parser("sim", help="synthetic scenes and trials")
    sp = p.add_subparsers(dest="sim_command", metavar="SUBCOMMAND")
    r = sp.add_parser("record", help="render a scripted approach-and-grasp trial into a "
                      "ROS 1 bag, MCAP or ROS 2 bag (+ colour-segmenter prompts)")
    r.add_argument("--out", required=True, metavar="FILE", help="log to write (.bag, .mcap, folder)")
    r.add_argument("--format", default=None, choices=sorted(WRITER_FORMATS),
                   help="log format (default: from the extension; bag for .bag, mcap for .mcap)")
    r.add_argument("--seed", type=int, default=0, help="scene, noise and operator seed (default 0)")
    r.add_argument("--duration", type=float, default=None, metavar="S",
                   help="trial length in seconds (default: params replay.record_duration_s)")
    r.add_argument("--rope", default="Blue", help="rope of data/ropes.toml (default Blue)")
    r.add_argument("--shape", default="s_curve", help="straight, s_curve or knot (default s_curve)")
    r.add_argument("--params", metavar="FILE", help="TOML file of parameter overrides")
    m = r.add_argument_group("trial metadata (written on /trial/meta)")
    m.add_argument("--participant", help="participant id")
    m.add_argument("--expertise", help="participant group (e.g. naive, expert)")
    m.add_argument("--mode", help="the study condition of this trial (any name, e.g. PT, SA-CBF)")
    m.add_argument("--trial", help="trial id or number")
    m.add_argument("--outcome", choices=("success", "failure"), default="success",
                   help="the scripted operator's judgement at the end (default success)")
    r.set_defaults(func=run_record)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def run_record(args: argparse.Namespace) -> int:
    from assistdlo.commands.common import check_seed
    from assistdlo.errors import InputError
    from assistdlo.params import load_params

    out = Path(args.out)
    fmt = args.format or {".bag": "bag", ".mcap": "mcap"}.get(out.suffix)
    if fmt is None:
        raise InputError(f"--out {str(out)!r}: cannot tell the format from the extension; "
                         f"give --format (bag, mcap, ros2, ...)")
    seed = check_seed(args.seed)
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise InputError(f"--duration must be a finite number of seconds > 0, got {args.duration!r}")
    params = load_params(args.params)
    from assistdlo.sim.recorder import OperatorScript

    meta = {k: getattr(args, k) for k in ("participant", "expertise", "mode", "trial")
            if getattr(args, k) is not None}
    rec = _record_staged(out, fmt, seed=seed, duration_s=args.duration, params=params,
                         rope=args.rope, shape=args.shape, meta=meta,
                         script=OperatorScript(outcome=args.outcome))
    size = sum(p.stat().st_size for p in ([out] if out.is_file() else out.rglob("*")) if p.is_file())
    print(f"{out} ({fmt}): {rec.n_messages} messages, {rec.n_frames} camera frames, "
          f"{rec.duration_s:.2f} s, {size / 1e6:.2f} MB; prompts {rec.prompts}")
    return 0


def _record_staged(out: Path, fmt: str, **kwargs):
    """Record into a hidden staging folder beside ``out``; commit the log, then its prompts.

    :func:`~assistdlo.sim.recorder.record_trial` writes the prompt images while it
    renders, before the log: staged, a failure anywhere leaves neither behind.
    """
    import dataclasses
    import os
    import shutil
    import tempfile

    from assistdlo.errors import InputError
    from assistdlo.files import atomic_path
    from assistdlo.sim.recorder import record_trial

    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".stage", dir=out.parent))
    except OSError as err:
        raise InputError(f"--out {str(out)!r}: cannot write in its folder: {err.strerror or err}") from err
    try:
        rec = record_trial(stage / out.name, fmt, **kwargs)
        staged_log = stage / out.name
        with atomic_path(out, is_dir=staged_log.is_dir()) as tmp:
            os.replace(staged_log, tmp)
        prompts = out.parent / rec.prompts.name
        for f in sorted(stage.iterdir()):  # the prompts JSON and its reference PNGs
            os.replace(f, out.parent / f.name)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    return dataclasses.replace(rec, path=out, prompts=prompts)
