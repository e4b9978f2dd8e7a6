"""Replay speed of the bundled sample trial: recorded duration / wall time, per mode.

Run: ``.venv/bin/python benchmarks/replay.py [--reps 3] [--copies 4]``

* Pinned to one core (``sched_setaffinity``; BLAS/OpenMP threads 1).
* Baseline in the same run: reading and decoding the log only (TrialLog
  events: images decoded, TF looked up), i.e. the I/O floor of a replay.
* Per mode: median wall time over ``--reps`` runs, real-time factor
  (trial duration / wall), ratio of wall time to the I/O baseline, and the
  per-stage medians / p99 from the replay's ``timing.json``.
* Batch scaling: ``--copies`` copies of the sample, 1 worker vs 2 workers.
Target (issue 4): >= 20x real time with SA-CBF.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ.setdefault(var, "1")

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
SAMPLE = ROOT / "data" / "samples" / "sample_trial.bag"


def io_only(params) -> float:
    from assistdlo.io.trial import TrialLog

    t0 = time.perf_counter()
    with TrialLog(SAMPLE, params) as log:
        for _ in log.events():
            pass
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--copies", type=int, default=4)
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    from assistdlo.io.batch import replay_batch
    from assistdlo.io.replay import REPLAY_MODES, replay_trial
    from assistdlo.params import load_params

    params = load_params()
    tmp = Path(tempfile.mkdtemp(prefix="assistdlo_bench_"))
    try:
        replay_trial(SAMPLE, tmp / "warm", mode="pt", params=params)  # imports, caches
        duration = json.loads((tmp / "warm" / "sample_trial.summary.json").read_text())["duration_s"]
        base = statistics.median(io_only(params) for _ in range(args.reps))
        print(f"sample: {SAMPLE.name}, {duration:.2f} s recorded, 1 core, {args.reps} reps (medians)")
        print(f"baseline I/O only (read + decode + TF): {base:.3f} s wall, {duration / base:.1f}x real time")
        print(f"{'mode':<9} {'wall_s':>7} {'cpu_s':>6} {'x_realtime':>10} {'x_rt_cpu':>8} {'vs_io':>6}"
              "   stage medians / p99 (ms)")
        for mode in REPLAY_MODES:
            walls, cpus, stages = [], [], None
            for r in range(args.reps):
                out = tmp / f"{mode}{r}"
                t0, c0 = time.perf_counter(), time.process_time()
                replay_trial(SAMPLE, out, mode=mode, params=params)
                walls.append(time.perf_counter() - t0)
                cpus.append(time.process_time() - c0)
                stages = json.loads((out / "sample_trial.timing.json").read_text())["stages"]
            w, c = statistics.median(walls), statistics.median(cpus)
            st = "  ".join(f"{k.split('.')[-1]} {v['median_ms']:.2f}/{v['p99_ms']:.2f}"
                           for k, v in stages.items() if k in ("perception.total", "perception.mask",
                                                               "perception.trace", "assist.step"))
            print(f"{mode:<9} {w:7.3f} {c:6.3f} {duration / w:10.2f} {duration / c:8.2f} {w / base:6.2f}   {st}")
        print("(x_rt_cpu = duration / CPU time of this process: what a quiet core would give; "
              f"load average now {os.getloadavg()[0]:.1f})")
        # batch scaling
        src = tmp / "batch_in"
        src.mkdir()
        for i in range(args.copies):
            shutil.copy(SAMPLE, src / f"copy{i}.bag")
            shutil.copy(SAMPLE.with_suffix("").with_name("sample_trial.prompts.json"),
                        src / f"copy{i}.prompts.json")
            for cam in ("left", "right"):
                shutil.copy(SAMPLE.parent / f"sample_trial.prompt_{cam}.png", src / f"sample_trial.prompt_{cam}.png")
        if hasattr(os, "sched_setaffinity"):
            os.sched_setaffinity(0, set(range(os.cpu_count() or 1)))
        walls = {}
        for label, workers in (("1", 1), ("2 cold", 2), ("2 warm", 2)):
            # "cold" includes starting the fork server (it imports open3d & co. once);
            # "warm" reuses it, as every later pool in a process does
            t0 = time.perf_counter()
            res = replay_batch(sorted(src.glob("*.bag")), tmp / f"batch{len(walls)}", mode="sa-cbf",
                               params=params, workers=workers, resume=False)
            walls[label] = time.perf_counter() - t0
            assert res.ok, res.failed
        print(f"batch of {args.copies} sample copies (sa-cbf), {os.cpu_count()} CPUs, load "
              f"{os.getloadavg()[0]:.1f}: 1 worker {walls['1']:.2f} s; 2 workers {walls['2 cold']:.2f} s "
              f"cold (speed-up {walls['1'] / walls['2 cold']:.2f}x), {walls['2 warm']:.2f} s with the "
              f"fork server warm (speed-up {walls['1'] / walls['2 warm']:.2f}x)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
