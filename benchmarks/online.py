"""Online runner benchmark: control-loop period jitter at 100 Hz and perception rate, in the simulator.

Runs the real-time simulated session (MuJoCo physics on the control thread,
each camera rendered by its own child process, perception in one worker
thread (or process) per wrist camera, SA-CBF for both arms) for ``--seconds`` and prints

* the control period (p50, p99) and the period error |period - 10 ms| (p50, p99),
  target p99 error < 2 ms;
* perception results per second per wrist camera (target >= 10 Hz) and the
  frames dropped because a worker was still busy;
* the same scheduler running an empty tick (baseline) in the same run, and the
  ratio of the p99 errors; and the runner without cameras (physics + assistance
  only), which separates the control loop's own cost from the render/perception load.

Usage::

    .venv/bin/python benchmarks/online.py [--seconds 30] [--width 640 --height 360] [--workers process]

On a shared machine the load average and the CPU time printed with the numbers
say how much of the machine the session had; on a virtual machine the
hypervisor's steal time (from /proc/stat, printed for the baseline and the
session) says how much of it the host took away.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("MUJOCO_GL", "osmesa")

from assistdlo.online.runner import _fifo_priority, wait_until
from assistdlo.online.session import run_sim_session
from assistdlo.params import load_params


def _baseline(seconds: float, dt: float, spin_s: float) -> np.ndarray:
    """Wall-clock tick starts of the runner's scheduler (sleep, then spin ``spin_s``) with no work."""
    clock = time.perf_counter
    starts = []
    t0 = clock()
    for k in range(round(seconds / dt)):
        deadline = t0 + k * dt
        wait_until(deadline, spin_s)
        starts.append(clock())
    return np.array(starts)


def _cpu() -> tuple[float, float]:
    """(this process's CPU seconds, its finished children's CPU seconds)."""
    me = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime, kids.ru_utime + kids.ru_stime


def _cpu_ticks() -> tuple[int, int]:
    """(total, steal) jiffies of all CPUs from /proc/stat ((0, 0) where unavailable).

    Steal is CPU time the hypervisor gave to other guests while this machine's
    CPUs wanted to run: on a virtual machine it delays the loop however the
    session itself is scheduled.
    """
    try:
        vals = [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    except (OSError, ValueError):
        return 0, 0
    return sum(vals[:8]), (vals[7] if len(vals) > 7 else 0)


def _steal_line(before: tuple[int, int], after: tuple[int, int]) -> str:
    total, steal = after[0] - before[0], after[1] - before[1]
    if total <= 0:
        return "hypervisor steal: unavailable"
    return f"hypervisor steal during the session: {100.0 * steal / total:.1f} % of CPU time"


def _report(name: str, starts: np.ndarray, dt: float) -> float:
    period = np.diff(starts)
    err = np.abs(period - dt)
    print(f"{name:<28} period p50 {1e3 * np.median(period):7.3f} ms  p99 {1e3 * np.percentile(period, 99):7.3f} ms"
          f"  | error p50 {1e3 * np.median(err):6.3f} ms  p99 {1e3 * np.percentile(err, 99):6.3f} ms"
          f"  max {1e3 * err.max():6.2f} ms  (n={len(period)})")
    return float(np.percentile(err, 99))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", "--duration", type=float, default=30.0,
                    help="length of the full session (the baseline and no-camera runs take min(this, 10 s))")
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=360)
    ap.add_argument("--mode", default="sa-cbf")
    ap.add_argument("--workers", choices=("thread", "process"), default="process",
                    help="perception workers (params online.perception_workers)")
    ap.add_argument("--rt-priority", type=int, default=None,
                    help="SCHED_FIFO priority of the control thread and of the baseline loop "
                         "(params online.control_rt_priority; 0 = normal scheduling)")
    ap.add_argument("--worker-policy", choices=("normal", "batch", "idle"), default=None,
                    help="scheduling policy of the camera drivers and perception workers "
                         "(params online.worker_policy)")
    ap.add_argument("--spin-s", type=float, default=None,
                    help="busy-wait this long before each tick (params online.spin_s)")
    args = ap.parse_args(argv)
    online = {"sim_width_px": args.width, "sim_height_px": args.height, "perception_workers": args.workers}
    if args.spin_s is not None:
        online["spin_s"] = args.spin_s
    if args.worker_policy is not None:
        online["worker_policy"] = args.worker_policy
    if args.rt_priority is not None:
        online["control_rt_priority"] = args.rt_priority
    params = load_params(overrides={"online": online})
    dt = 1.0 / params.control.control_rate_hz
    on = params.online
    print(f"online benchmark: {args.seconds:.0f} s real time, {args.width}x{args.height} renders, "
          f"mode {args.mode}, perception workers: {args.workers}, {os.cpu_count()} CPUs; wrist cameras "
          f"{on.camera_rate_hz:g} Hz, main {on.main_camera_rate_hz:g} Hz, one render process per camera, "
          f"MSAA {on.sim_render_samples}, spin {1e3 * on.spin_s:g} ms, "
          f"SCHED_FIFO priority {on.control_rt_priority or 'off'}, workers' policy {on.worker_policy} "
          f"(nice +{on.worker_nice})")
    print("period error = |actual tick-to-tick period - 10 ms|; p50/p99 over all ticks of each run")
    print(f"load average before (1/5/15 min): {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    ticks_b = _cpu_ticks()
    with _fifo_priority(on.control_rt_priority) as prio:
        base = _baseline(min(args.seconds, 10.0), dt, on.spin_s)
    steal_base = _steal_line(ticks_b, _cpu_ticks()).replace("the session", "the baseline")
    print(f"baseline ran at SCHED_FIFO priority {prio or 'off (normal scheduling)'}")
    # the runner with physics and assistance but no cameras: isolates perception/render load
    bare = run_sim_session(params, mode=args.mode, duration_s=min(args.seconds, 10.0), realtime=True,
                           handle_signals=True, cameras=()).stats
    cpu0, kids0 = _cpu()
    ticks0 = _cpu_ticks()
    w0 = time.perf_counter()
    res = run_sim_session(params, mode=args.mode, duration_s=args.seconds, realtime=True,
                          handle_signals=True)
    wall = time.perf_counter() - w0
    ticks1 = _cpu_ticks()
    cpu1, kids1 = _cpu()
    st = res.stats
    starts = np.array(st.wall_starts)
    p99_base = _report("baseline (empty tick)", base, dt)
    _report("runner, no cameras", np.array(bare.wall_starts), dt)
    print(f"  (no cameras: tick work p50 {1e3 * np.median(bare.tick_durations):.3f} ms, "
          f"p99 {1e3 * np.percentile(bare.tick_durations, 99):.3f} ms, {bare.skipped_ticks} skipped)")
    p99_loop = _report("runner (sim, real time)", starts, dt)
    print(f"p99 period error ratio runner/baseline: {p99_loop / max(p99_base, 1e-9):.1f}x"
          f"   target p99 error < 2 ms: {'met' if p99_loop < 2e-3 else 'NOT met'}")
    print(f"ticks run {st.ticks}, skipped (more than a period late) {st.skipped_ticks}; control thread "
          f"SCHED_FIFO priority {st.rt_priority or 'off'}")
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
    print(f"full session CPU: main process {cpu1 - cpu0:.1f} s, render/perception children "
          f"{kids1 - kids0:.1f} s over {wall:.1f} s wall (setup included) = "
          f"{(cpu1 - cpu0 + kids1 - kids0) / wall:.2f} of {os.cpu_count()} cores")
    print(f"{steal_base}; {_steal_line(ticks0, ticks1).split(': ', 1)[0].split(' during')[0]} during the "
          f"session: {_steal_line(ticks0, ticks1).split(': ', 1)[1]}")
    print(f"load average after (1/5/15 min): {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
