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

Run: ``.venv/bin/python benchmarks/assist.py [--steps N]``. Before/after:
``--ab TREE [--rounds R]`` alternates this benchmark with TREE's own copy (run
by TREE's ``.venv/bin/python``, e.g. a checkout of the previous commit), R rounds
each in a fresh process, and prints per configuration the median over rounds
of the wall and CPU medians, and the ratio this tree / TREE.
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path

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


_LINE = re.compile(r"^ +(?P<label>\S.*?) +median +(?P<wall>[\d.]+) +cpu +(?P<cpu>[\d.]+)", re.MULTILINE)


def ab(tree: Path, rounds: int, steps: int) -> int:
    """Alternate TREE's benchmark and this one, ``rounds`` times; print medians and ratios."""
    runs = {"A": (tree, tree / ".venv" / "bin" / "python"), "B": (Path(__file__).resolve().parents[1],
                                                                  Path(sys.executable))}
    got: dict[str, dict[str, list[tuple[float, float]]]] = {"A": {}, "B": {}}
    for _ in range(rounds):
        for key, (root, python) in runs.items():
            out = subprocess.run([str(python), "benchmarks/assist.py", "--steps", str(steps)], cwd=root,
                                 capture_output=True, text=True, check=True).stdout
            for m in _LINE.finditer(out):
                got[key].setdefault(m["label"], []).append((float(m["wall"]), float(m["cpu"])))
    print(f"A/B, {rounds} alternating rounds of {steps} steps; A = {tree}, B = this tree; "
          f"median over rounds of each round's median (us)")
    for label, a in got["A"].items():
        b = got["B"].get(label, [])
        if not b:
            continue
        (wa, ca), (wb, cb) = ([statistics.median(v) for v in zip(*r, strict=True)] for r in (a, b))
        print(f"  {label:<36} wall A {wa:8.1f}  B {wb:8.1f}  B/A {wb / wa:5.3f}   "
              f"cpu A {ca:8.1f}  B {cb:8.1f}  B/A {cb / ca:5.3f}")
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000, help="control steps per configuration")
    ap.add_argument("--ab", type=Path, metavar="TREE", help="A/B against TREE's copy of this benchmark")
    ap.add_argument("--rounds", type=int, default=5, help="A/B rounds (with --ab)")
    args = ap.parse_args()
    if args.ab is not None:
        return ab(args.ab, args.rounds, args.steps)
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
