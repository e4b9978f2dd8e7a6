"""Benchmark: one bimanual control step (intent + mode, both arms) on a 300-point rope.

Prints median and p99 microseconds per bimanual step for SA-CBF with the exact
solver and with OSQP, SA-LB, and PT (the baseline: pose validation and command
construction only), with ratios. Next to the wall-clock median it prints the
median CPU time of the step (``time.process_time_ns``), which is much less
sensitive to other processes on a shared machine than wall time (a preempted
step still counts only the CPU it used); the load average is printed in the
header so the wall numbers can be interpreted. The rope state is refreshed every 10 control
steps (perception at 10 Hz, control at 100 Hz), so the KD-trees are rebuilt at
that rate, as online; a second SA-CBF line rebuilds them every step (worst case).

Run: ``.venv/bin/python benchmarks/assist.py [--steps N]``
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from assistdlo.assist.bimanual import BimanualAssist
from assistdlo.assist.qp import suppress_native_stdout
from assistdlo.params import load_params
from assistdlo.types import ArmInput, Pose, RopeState

N_POINTS = 300




def rope_points(n: int = N_POINTS) -> np.ndarray:
    """An S-shaped rope of n points, 1 cm apart, on the table."""
    s = np.linspace(0.0, 1.0, n)
    x = 0.45 + 0.12 * np.sin(2 * np.pi * s)
    y = -0.5 + 1.0 * s
    z = np.full(n, 0.006)
    return np.column_stack([x, y, z])


def run(mode: str, steps: int, solver: str | None = None, refresh: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Wall and CPU microseconds per bimanual step, each shape (steps - steps // 10,)."""
    overrides = {"sa_cbf": {"solver": solver}} if solver else None
    params = load_params(overrides=overrides)
    assist = BimanualAssist(mode, params)
    pts = rope_points()
    dt = 1.0 / params.control.control_rate_hz
    times = np.empty(steps)
    cpu = np.empty(steps)
    robot = {"left": np.array([0.45, -0.2, 0.08]), "right": np.array([0.45, 0.2, 0.08])}
    rope = None
    for k in range(steps):
        t = k * dt
        if k % refresh == 0:
            rope = RopeState(t, pts, pts)
        inputs = {}
        for arm, y0 in (("left", -0.2), ("right", 0.2)):
            x_h = np.array([0.45 + 0.05 * np.sin(0.7 * t), y0 + 0.1 * np.sin(0.3 * t), 0.05 + 0.03 * np.cos(0.5 * t)])
            inputs[arm] = ArmInput(t, arm, Pose(x_h), Pose(robot[arm]))
        c0 = time.process_time_ns()
        t0 = time.perf_counter_ns()
        out = assist.step(rope, inputs, t)
        t1 = time.perf_counter_ns()
        c1 = time.process_time_ns()
        times[k] = (t1 - t0) * 1e-3
        cpu[k] = (c1 - c0) * 1e-3
        for arm in robot:
            robot[arm] = out[arm].pose.position
    return times[steps // 10:], cpu[steps // 10:]  # drop warm-up


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000, help="control steps per configuration")
    args = ap.parse_args()
    configs = [
        ("PT (baseline)", "pt", None, 10),
        ("SA-LB", "sa-lb", None, 10),
        ("SA-CBF exact", "sa-cbf", "exact", 10),
        ("SA-CBF osqp", "sa-cbf", "osqp", 10),
        ("SA-CBF exact, new rope every step", "sa-cbf", "exact", 1),
    ]
    res = {}
    load_before = os.getloadavg()
    for label, mode, solver, refresh in configs:
        with suppress_native_stdout():
            t, c = run(mode, args.steps, solver, refresh)
        res[label] = (float(np.median(t)), float(np.percentile(t, 99)), float(t.min()), float(np.median(c)))
    base = res["PT (baseline)"][0]
    exact = res["SA-CBF exact"][0]
    base_cpu = res["PT (baseline)"][3]
    load = ", ".join(f"{v:.1f}" for v in load_before)
    load_after = ", ".join(f"{v:.1f}" for v in os.getloadavg())
    print(f"bimanual control step, {N_POINTS}-point coarse cloud, {args.steps} steps each (us); "
          f"{os.cpu_count()} CPUs, load average (1, 5, 15 min) {load} before, {load_after} after")
    for label, (med, p99, fastest, med_cpu) in res.items():
        print(f"  {label:<36} median {med:8.1f}  cpu {med_cpu:7.1f}  p99 {p99:8.1f}  min {fastest:7.1f}  "
              f"x{med / base:5.2f} vs PT (cpu x{med_cpu / base_cpu:5.2f})  x{med / exact:5.2f} vs SA-CBF exact")
    print(f"  OSQP / exact median ratio: {res['SA-CBF osqp'][0] / exact:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
