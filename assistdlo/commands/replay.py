"""``assistdlo replay``: re-run logged trials through perception and assistance.

One log (ROS 1 ``.bag``, ROS 2 bag folder or ``.mcap``) is replayed in this
process; a folder, a glob pattern or several logs run as a resumable batch
(``--workers N`` processes or ``--dask tcp://HOST:PORT``) that ends with
``index.csv``. Exit status 1 when any trial of a batch failed.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from assistdlo.params import Params, load_params
from assistdlo.ropes import data_dir

SAMPLE = data_dir() / "samples" / "sample_trial.bag"


def register(sub: argparse._SubParsersAction) -> None:
    from assistdlo.io.replay import REPLAY_MODES

    p = sub.add_parser("replay", help="replay logged trials (bag/MCAP) under any mode; "
                       "Foxglove MCAP + JSON summary per trial")
    p.add_argument("inputs", nargs="+", metavar="BAG|DIR|GLOB",
                   help="a log, a folder of logs or a glob pattern (quote it)")
    p.add_argument("--mode", default="sa-cbf", choices=REPLAY_MODES,
                   help="control mode to replay under; 'recorded' follows /assistdlo/mode "
                   "(default: sa-cbf)")
    p.add_argument("--params", metavar="FILE", help="TOML file of parameter overrides")
    p.add_argument("--topics", metavar="FILE", help="TOML topic map (default: data/topics.toml)")
    p.add_argument("--prompts", metavar="FILE",
                   help="colour-segmenter prompts JSON (default: <log stem>.prompts.json beside it)")
    p.add_argument("--out", default="reports/replay", metavar="DIR",
                   help="output folder (default: reports/replay)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="worker processes for a batch (default: params replay.workers)")
    p.add_argument("--dask", metavar="ADDRESS", help="submit the batch to this Dask scheduler")
    p.add_argument("--force", action="store_true", help="replay even trials whose outputs are complete")
    p.set_defaults(func=run)


def _print_summary(s: dict, out: Path) -> None:
    arms = ", ".join(f"{a} {v:.2f} s" for a, v in s["time_engaged_s"].items())
    print(f"{s['trial']}: {s['messages_read']} messages, "
          f"{sum(s['frames_processed'].values())} frames, mode {s['mode']}")
    print(f"  engaged: {arms or '-'}; min barrier h: {s['min_barrier_h_m']}; "
          f"QP corrections: {s['qp_corrections']}; outcome: {s['outcome']}"
          + (f" in {s['completion_time_s']:.2f} s" if s["completion_time_s"] is not None else ""))
    print(f"  -> {out / s['outputs']['mcap']} (open in Foxglove), {out / (s['trial'] + '.summary.json')}")


def run(args: argparse.Namespace) -> int:
    from assistdlo.io.batch import find_trials, replay_batch
    from assistdlo.io.readers import detect_format
    from assistdlo.io.replay import replay_trial
    from assistdlo.io.topics import load_topic_map

    params = load_params(args.params)
    tm = load_topic_map(args.topics)
    out = Path(args.out)
    single = len(args.inputs) == 1 and not args.dask and args.workers is None and (
        Path(args.inputs[0]).is_file() or (Path(args.inputs[0]) / "metadata.yaml").exists())
    if single:
        detect_format(args.inputs[0])
        s = replay_trial(args.inputs[0], out, mode=args.mode, params=params, topic_map=tm,
                         prompts=args.prompts)
        _print_summary(s, out)
        return 0
    trials = find_trials(args.inputs, exclude=out)
    workers = params.replay.workers if args.workers is None else args.workers
    res = replay_batch(trials, out, mode=args.mode, params=params, workers=workers,
                       dask=args.dask, resume=not args.force, progress=True, topic_map=tm,
                       prompts=args.prompts)
    print(f"{len(trials)} trials: {len(res.replayed)} replayed, {len(res.skipped)} up to date, "
          f"{len(res.failed)} failed -> {res.index}")
    for name, err in res.failed:
        print(f"  FAILED {name}: {err}")
    return 0 if res.ok else 1


def demo(out: Path, params: Params) -> list[str]:
    """Replay the bundled sample trial under SA-CBF into ``out/replay/``."""
    from assistdlo.io.replay import replay_trial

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
