"""``assistdlo replay``: re-run logged trials through perception and assistance.

One log (ROS 1 ``.bag``, ROS 2 bag folder or ``.mcap``) is replayed in this
process, with a progress bar on a terminal and a warning per missing stream; a
folder, a glob pattern or several logs run as a resumable batch (``--workers N``
processes or ``--dask tcp://HOST:PORT``) that ends with ``index.csv``. Outputs
are ``<trial>.<mode>.mcap/.summary.json/.timing.json``, so several modes share
one folder. ``--manifest`` gives each log its trial metadata; ``--start/--end/
--outcome`` give an outcome to logs without ``/trial/events``. Exit status 1
when any trial of a batch failed.

``--mode pt,va,sa-lb,sa-cbf`` (or ``all``) reads and perceives each log once
for every mode. What perception produced is kept in the perception cache
(``$ASSISTDLO_CACHE``, default the user cache folder): a later replay of the
same log with the same perception parameters, prompts and topic map reads only
the non-image topics (``--no-cache``, ``--refresh-cache``; the timing file says
whether it was used). ``--perception-workers N`` decodes and perceives a
trial's cameras in N processes. Outputs are byte-identical in every case.

MCAP checksums are checked (``--no-verify`` reads a damaged file anyway). A
corrupt image is skipped and counted, an unusable header stamp is replaced by
the receive time, and a missing depth, camera_info or pose stream is named, each
with a warning and a summary field; ``--strict`` makes any of them an error. The
summary lines give the barrier accounting (commands below the barrier, per cause).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from assistdlo.params import Params, load_params
from assistdlo.ropes import data_dir

SAMPLE = data_dir() / "samples" / "sample_trial.bag"


def register(sub: argparse._SubParsersAction) -> None:
    from assistdlo.replay.run import REPLAY_MODES

    p = sub.add_parser("replay", help="replay logged trials (bag/MCAP) under any mode; "
                       "Foxglove MCAP + JSON summary per trial")
    p.add_argument("inputs", nargs="+", metavar="BAG|DIR|GLOB",
                   help="a log, a folder of logs or a glob pattern (quote it)")
    p.add_argument("--mode", default="sa-cbf", metavar="MODE[,MODE...]",
                   help=f"control mode(s) to replay under: {', '.join(REPLAY_MODES)}, a comma-separated "
                   "list or 'all' (pt,va,sa-lb,sa-cbf): read and perceived once, one output set per "
                   "mode; 'recorded' follows /assistdlo/mode (default: sa-cbf)")
    p.add_argument("--params", metavar="FILE", help="TOML file of parameter overrides")
    p.add_argument("--topics", metavar="FILE", help="TOML topic map (default: data/topics.toml)")
    p.add_argument("--prompts", metavar="FILE",
                   help="colour-segmenter prompts JSON (default: <log stem>.prompts.json beside it)")
    p.add_argument("--out", default="reports/replay", metavar="DIR",
                   help="output folder (default: reports/replay)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="worker processes for a batch (default: params replay.workers)")
    p.add_argument("--dask", metavar="ADDRESS", help="submit the batch to this Dask scheduler")
    p.add_argument("--perception-workers", type=int, default=None, metavar="N",
                   help="processes that decode and perceive one trial's frames, one camera each "
                   "(default: params replay.perception_workers); outputs are byte-identical")
    c = p.add_mutually_exclusive_group()
    c.add_argument("--no-cache", action="store_true",
                   help="neither read nor write the perception cache ($ASSISTDLO_CACHE, default "
                   "~/.cache/assistdlo)")
    c.add_argument("--refresh-cache", action="store_true",
                   help="perceive again and rewrite the perception cache")
    p.add_argument("--force", action="store_true", help="replay even trials whose outputs are complete")
    p.add_argument("--manifest", metavar="CSV",
                   help="trial metadata, one row per log: log, participant, expertise, rope, mode, "
                   "trial/order, free extra columns (wins over the logs' /trial/meta)")
    p.add_argument("--no-verify", action="store_true",
                   help="do not check the logs' checksums (MCAP chunk CRCs): read a damaged file anyway")
    p.add_argument("--strict", action="store_true",
                   help="a corrupt frame, an unusable header stamp or a missing expected stream "
                   "(depth, camera_info, poses) is an error, not a warning")
    p.add_argument("--images", action="store_true",
                   help="add the colour frames (foxglove.CompressedImage, JPEG) to the output MCAP")
    g = p.add_argument_group("outcome of logs without /trial/events (seconds from the log's start)")
    g.add_argument("--start", type=float, metavar="S", help="the trial's start")
    g.add_argument("--end", type=float, metavar="S", help="the trial's end (with --outcome)")
    g.add_argument("--outcome", choices=("success", "failure"), help="the trial's outcome at --end")
    p.set_defaults(func=run)


def _print_summary(s: dict, out: Path) -> None:
    arms = ", ".join(f"{a} {v:.2f} s" for a, v in s["time_engaged_s"].items())
    cf = " (counterfactual)" if s.get("counterfactual") else ""
    print(f"{s['trial']}: {s['messages_read']} messages, "
          f"{sum(s['frames_processed'].values())} frames, mode {s['mode']}{cf}")
    print(f"  engaged: {arms or '-'}; min barrier h: {s['min_barrier_h_m']}; "
          f"QP corrections: {s['qp_corrections']}; outcome: {s['outcome']}" + _tct(s))
    if s.get("barrier"):
        print(f"  barrier: {_barrier_line(s['barrier'])}")
    if s.get("frames_corrupt"):
        print(f"  corrupt frames skipped: {s['frames_corrupt']}")
    for w in s.get("warnings", []):
        print(f"  warning: {w}", file=sys.stderr)
    print(f"  -> {out / s['outputs']['mcap']} (open in Foxglove), {out / (s['name'] + '.summary.json')}")


def _barrier_line(b: dict) -> str:
    """The barrier accounting in one line: commands below -tolerance per cause, time, min h."""
    lv = b["last_valid"]
    causes = ", ".join(f"{c} {v['n_below']} ({v['time_below_s']:.2f} s, min {1e3 * v['min_h_m']:.1f} mm)"
                       for c, v in lv["by_cause"].items() if v["n_below"])
    mn = "-" if lv["min_h_m"] is None else f"{1e3 * lv['min_h_m']:.1f} mm"
    return (f"{lv['n_below']} of {b['commands']} commands below -{1e3 * b['tolerance_m']:.2f} mm "
            f"for {lv['time_below_s']:.2f} s (min h {mn}, against the last valid barrier)"
            + (f": {causes}" if causes else ""))


def _tct(s: dict) -> str:
    if s["completion_time_s"] is None:
        return f" ({s['reason']})" if s.get("reason") else ""
    if s["outcome"] == "success":
        return f" in {s['completion_time_s']:.2f} s"
    return f" ({s['reason']}; counts as {s['completion_time_s']:g} s)"


def _outcome(args: argparse.Namespace) -> dict | None:
    from assistdlo.errors import InputError

    if args.start is None:
        if args.end is not None or args.outcome is not None:
            raise InputError("--end and --outcome need --start (seconds from the log's first message)")
        return None
    if (args.end is None) != (args.outcome is None):
        raise InputError("give --end and --outcome together")
    for flag, v in (("--start", args.start), ("--end", args.end)):
        if v is not None and not (math.isfinite(v) and v >= 0):
            raise InputError(f"{flag} must be a finite number of seconds >= 0, got {v!r}")
    if args.end is not None and args.end < args.start:
        raise InputError(f"--end {args.end} is before --start {args.start}")
    if args.outcome == "success" and not args.end > args.start:
        raise InputError(f"--outcome success needs --end after --start (got --start {args.start}, "
                         f"--end {args.end}: a completion time of 0 s)")
    return {"start_s": args.start, "end_s": args.end, "outcome": args.outcome, "source": "command line"}


def _report_manifest(res) -> None:
    for log in res.unmatched_logs:
        print(f"  warning: no manifest row for {log} (metadata from its /trial/meta only)",
              file=sys.stderr)
    for row in res.unused_rows:
        print(f"  warning: manifest row {row.row} names no log given: {row.log!r}", file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    from assistdlo.errors import InputError
    from assistdlo.io.readers import detect_format
    from assistdlo.io.topics import load_topic_map
    from assistdlo.io.trial import Manifest
    from assistdlo.replay.batch import find_trials, replay_batch, replay_key
    from assistdlo.replay.run import output_name, parse_modes, replay_sweep

    params = load_params(args.params)
    tm = load_topic_map(args.topics)
    out = Path(args.out)
    outcome = _outcome(args)
    modes = parse_modes(args.mode)
    cache = "off" if args.no_cache else "refresh" if args.refresh_cache else "use"
    pworkers = params.replay.perception_workers if args.perception_workers is None else args.perception_workers
    if pworkers < 1:
        raise InputError(f"--perception-workers must be >= 1, got {pworkers}")
    manifest = Manifest.read(args.manifest) if args.manifest else None
    single = len(args.inputs) == 1 and not args.dask and args.workers is None and (
        Path(args.inputs[0]).is_file() or (Path(args.inputs[0]) / "metadata.yaml").exists())
    if single:
        log = Path(args.inputs[0])
        detect_format(log)
        meta, source = None, "manifest"
        if manifest is not None:
            rows, _, _ = manifest.match([log], [log.parent])
            if log in rows:
                meta, source = dict(rows[log].values), f"manifest {manifest.path.name} row {rows[log].row}"
            else:
                print(f"  warning: no manifest row names {log}", file=sys.stderr)
        from assistdlo.replay.batch import content_sha256

        sha = content_sha256(log)
        keys = [replay_key(log, m, params, tm, args.prompts, meta, outcome, args.images, sha) for m in modes]
        summaries = replay_sweep(log, out, modes=modes, params=params, topic_map=tm, prompts=args.prompts,
                                 names=[output_name(log, m) for m in modes], meta=meta, meta_source=source,
                                 outcome=outcome, images=args.images, progress=sys.stderr.isatty(),
                                 keys=keys, cache=cache, perception_workers=pworkers,
                                 verify=not args.no_verify, strict=args.strict)
        for s in summaries:
            _print_summary(s, out)
        return 0
    trials = find_trials(args.inputs, exclude=out)
    workers = params.replay.workers if args.workers is None else args.workers
    res = replay_batch(trials, out, mode=modes, params=params, workers=workers,
                       dask=args.dask, resume=not args.force, progress=True, topic_map=tm,
                       prompts=args.prompts, manifest=manifest, roots=args.inputs,
                       outcome=outcome, images=args.images, cache=cache, perception_workers=pworkers,
                       verify=not args.no_verify, strict=args.strict)
    print(f"{len(trials)} trials: {len(res.replayed)} replayed, {len(res.skipped)} up to date, "
          f"{len(res.failed)} failed -> {res.index}")
    _report_manifest(res)
    for name, err in res.failed:
        print(f"  FAILED {name}: {err}")
    return 0 if res.ok else 1


def demo(out: Path, params: Params) -> list[str]:
    """Replay the bundled sample trial under SA-CBF into ``out/replay/``."""
    from assistdlo.replay.run import replay_trial

    s = replay_trial(SAMPLE, out / "replay", mode="sa-cbf", params=params)
    engaged = ", ".join(f"{a} {v:.2f} s" for a, v in s["time_engaged_s"].items())
    return [
        f"replayed {SAMPLE.name} ({s['duration_s']:.1f} s, {s['messages_read']} messages, "
        f"{sum(s['frames_processed'].values())} frames) under SA-CBF",
        f"engaged {engaged}; min barrier h {s['min_barrier_h_m']}; QP corrections "
        f"{s['qp_corrections']}; outcome {s['outcome']}",
        f"-> {out / 'replay' / s['outputs']['mcap']} (Foxglove), "
        f"{out / 'replay' / (s['trial'] + '.summary.json')}",
    ]
