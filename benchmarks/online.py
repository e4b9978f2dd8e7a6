"""Online runner benchmark: control-loop period jitter at 100 Hz and perception rate, in the simulator.

Runs the real-time simulated session (MuJoCo physics on the control thread,
cameras rendered by a child process, perception in one worker thread per
wrist camera, SA-CBF for both arms) for ``--seconds`` and prints

* the control period (p50, p99) and the period error |period - 10 ms| (p50, p99),
  target p99 error < 2 ms;
* perception results per second per wrist camera (target >= 10 Hz) and the
  frames dropped because a worker was still busy;
* the same scheduler running an empty tick (baseline) in the same run, and the
  ratio of the p99 errors; and the runner without cameras (physics + assistance
  only), which separates the control loop's own cost from the render/perception load.

Usage::

    .venv/bin/python benchmarks/online.py [--seconds 30] [--width 640 --height 360]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("MUJOCO_GL", "osmesa")

from assistdlo.online.session import run_sim_session
from assistdlo.params import load_params


def _baseline(seconds: float, dt: float) -> np.ndarray:
    """Wall-clock tick starts of the runner's scheduler with no work per tick."""
    starts = []
    t0 = time.perf_counter()
    for k in range(round(seconds / dt)):
        deadline = t0 + k * dt
        while True:
            remaining = deadline - time.perf_counter()
            if remaining <= 0:
                break
            time.sleep(remaining - 5e-4 if remaining > 1e-3 else 0)
        starts.append(time.perf_counter())
    return np.array(starts)


def _report(name: str, starts: np.ndarray, dt: float) -> float:
    period = np.diff(starts)
    err = np.abs(period - dt)
    print(f"{name:<28} period p50 {1e3 * np.median(period):7.3f} ms  p99 {1e3 * np.percentile(period, 99):7.3f} ms"
          f"  | error p50 {1e3 * np.median(err):6.3f} ms  p99 {1e3 * np.percentile(err, 99):6.3f} ms"
          f"  max {1e3 * err.max():6.2f} ms  (n={len(period)})")
    return float(np.percentile(err, 99))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=360)
    ap.add_argument("--mode", default="sa-cbf")
    ap.add_argument("--workers", choices=("thread", "process"), default="thread",
                    help="perception workers (params online.perception_workers)")
    args = ap.parse_args(argv)
    params = load_params(overrides={"online": {"sim_width_px": args.width, "sim_height_px": args.height,
                                               "perception_workers": args.workers}})
    dt = 1.0 / params.control.control_rate_hz
    print(f"online benchmark: {args.seconds:.0f} s real time, {args.width}x{args.height} renders, "
          f"mode {args.mode}, perception in {args.workers}s, {os.cpu_count()} CPUs")
    base = _baseline(min(args.seconds, 10.0), dt)
    # the runner with physics and assistance but no cameras: isolates perception/render load
    bare = run_sim_session(params, mode=args.mode, duration_s=min(args.seconds, 10.0), realtime=True,
                           handle_signals=True, cameras=()).stats
    res = run_sim_session(params, mode=args.mode, duration_s=args.seconds, realtime=True,
                          handle_signals=True)
    st = res.stats
    starts = np.array(st.wall_starts)
    p99_base = _report("baseline (empty tick)", base, dt)
    _report("runner, no cameras", np.array(bare.wall_starts), dt)
    print(f"  (no cameras: tick work p50 {1e3 * np.median(bare.tick_durations):.3f} ms, "
          f"p99 {1e3 * np.percentile(bare.tick_durations, 99):.3f} ms, {bare.skipped_ticks} skipped)")
    p99_loop = _report("runner (sim, real time)", starts, dt)
    print(f"p99 period error ratio runner/baseline: {p99_loop / max(p99_base, 1e-9):.1f}x"
          f"   target p99 error < 2 ms: {'met' if p99_loop < 2e-3 else 'NOT met'}")
    print(f"ticks run {st.ticks}, skipped (more than a period late) {st.skipped_ticks}")
    work = np.array(st.tick_durations)
    print(f"tick work (control thread)   p50 {1e3 * np.median(work):7.3f} ms  p99 "
          f"{1e3 * np.percentile(work, 99):7.3f} ms")
    elapsed = starts[-1] - starts[0] if len(starts) > 1 else float("nan")
    for cam in ("left", "right"):
        rate = st.perceived.get(cam, 0) / elapsed
        print(f"perception {cam:<5}: {rate:5.2f} Hz ({st.perceived.get(cam, 0)} results, "
              f"{st.frames.get(cam, 0)} frames, {st.dropped.get(cam, 0)} dropped busy)"
              f"   target >= 10 Hz: {'met' if rate >= 10 else 'NOT met'}")
    print(f"main camera: {st.frames.get('main', 0) / elapsed:5.2f} Hz delivered; "
          f"grasped {res.grasped or 'none'}; errors {st.errors or 'none'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
