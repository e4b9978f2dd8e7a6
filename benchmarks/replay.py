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

What is timed (printed at the top of the output too): one call of
``replay_trial(sample, out_dir, mode=M)``, from entry to return: opening the
bag, the TF / camera-info pre-pass, reading and decoding every message on the
topic map's topics, perception of every frame, one assistance step per human
input, fusion, the Foxglove MCAP, and the summary and timing JSON (written
atomically, fsync included). Not timed: interpreter start-up, imports, and a
warm-up replay before the timed ones (its time is printed as "first replay in
this process": it includes lazy imports and builds the rosbags type store and
deserializers, which later replays of logs with the same message definitions
reuse). ``wall_s`` is
``time.perf_counter``; ``cpu_s`` is ``time.process_time`` of this process,
which on a shared machine is the better estimate of a quiet core. The SA-CBF
split uses the replay's own per-stage sums (``timing.json``, perf_counter).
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


def io_only(params) -> tuple[float, float]:
    """(wall s, CPU s) of reading the sample: TrialLog open + pre-pass + every event."""
    from assistdlo.io.trial import TrialLog

    t0, c0 = time.perf_counter(), time.process_time()
    with TrialLog(SAMPLE, params) as log:
        for _ in log.events():
            pass
    return time.perf_counter() - t0, time.process_time() - c0


def stage_sum_s(stages: dict, name: str) -> float:
    """Total seconds of one stage of a replay's timing.json (mean x count)."""
    st = stages.get(name)
    return 0.0 if st is None else st["mean_ms"] * st["n"] / 1e3


def perception_cpu(params) -> float:
    """CPU s of perceiving every frame of the sample (decoded beforehand), as replay does."""
    from assistdlo.assist.loop import AssistLoop
    from assistdlo.io.replay import default_prompts, load_segmenters
    from assistdlo.io.trial import TrialLog

    with TrialLog(SAMPLE, params) as log:
        frames = [ev.value for ev in log.events() if ev.kind == "frame"]
        cams = list(log.cameras)
    loop = AssistLoop(params, "sa-cbf", cameras=cams,
                      segmenters=load_segmenters(default_prompts(SAMPLE), cams, params))
    c0 = time.process_time()
    for f in frames:
        loop.perceive(f)
    return time.process_time() - c0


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
        t0, c0 = time.perf_counter(), time.process_time()
        replay_trial(SAMPLE, tmp / "warm", mode="sa-cbf", params=params)  # first: builds caches
        cold_w, cold_c = time.perf_counter() - t0, time.process_time() - c0
        duration = json.loads((tmp / "warm" / "sample_trial.summary.json").read_text())["duration_s"]
        ios = [io_only(params) for _ in range(args.reps)]
        base = statistics.median(w for w, _ in ios)
        base_cpu = statistics.median(c for _, c in ios)
        print(f"sample: {SAMPLE.name}, {duration:.2f} s recorded, 1 core "
              f"(cpu {sorted(os.sched_getaffinity(0)) if hasattr(os, 'sched_getaffinity') else '?'}), "
              f"{args.reps} reps (medians), load average {os.getloadavg()[0]:.1f}")
        print("timed: one replay_trial() call, entry to return (open, read, decode, TF, perception, "
              "assistance, MCAP + JSON written); not timed: start-up, imports, one warm-up replay")
        print(f"first replay in this process (sa-cbf; lazy imports, type store, deserializers): "
              f"{cold_w:.3f} s wall, {cold_c:.3f} s cpu, {duration / cold_w:.2f}x real time")
        print(f"baseline I/O only (read + decode + TF): {base:.3f} s wall, {base_cpu:.3f} s cpu, "
              f"{duration / base:.1f}x real time ({duration / base_cpu:.1f}x on cpu)")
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
            if mode == "sa-cbf":
                cpus_cbf = cpus
            st = "  ".join(f"{k.split('.')[-1]} {v['median_ms']:.2f}/{v['p99_ms']:.2f}"
                           for k, v in stages.items() if k in ("perception.total", "perception.mask",
                                                               "perception.trace", "assist.step"))
            print(f"{mode:<9} {w:7.3f} {c:6.3f} {duration / w:10.2f} {duration / c:8.2f} {w / base:6.2f}   {st}")
            if mode == "sa-cbf":
                split = (stage_sum_s(stages, "perception.total"), stage_sum_s(stages, "assist.step"))
        _, assist = split
        cpu_cbf = statistics.median(cpus_cbf)
        perc = statistics.median(perception_cpu(params) for _ in range(args.reps))
        rest = cpu_cbf - base_cpu - perc
        print(f"sa-cbf CPU split: I/O {base_cpu:.3f} s (baseline above) + perception {perc:.3f} s "
              f"(decoded frames alone) + the rest {rest:.3f} s (assistance ~{assist:.3f} s wall "
              f"in timing.json, fusion, MCAP, JSON) = {cpu_cbf:.3f} s; 20x needs <= "
              f"{duration / 20:.3f} s")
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
