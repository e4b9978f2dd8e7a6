"""Rope memory in closed loop: how much of an SA-CBF session with the long Blue rope falls back to PT.

Run::

    MUJOCO_GL=osmesa PYOPENGL_PLATFORM=osmesa .venv/bin/python benchmarks/memory.py
    ... benchmarks/memory.py --duration 20 --seeds 0 1 2 --width 320 --height 180

For each seed, the same deterministic MuJoCo session (simulated time, scripted
``expert`` operator, SA-CBF, wrist cameras only, the long Blue rope) runs with
``perception.memory_max_age_s = 0`` (the paper: no memory) and with memory
(``--memory-s``, default 10 s). Printed per run and as totals:

* ``PT fallback``: share of SA-CBF commands flagged ``assist_unavailable`` (no
  usable *seen* rope: the 1 s timeout decides, with or without memory);
* ``remembered``: share of control ticks whose rope state holds remembered points;
* ``rope under funnels``: median share of the true rope (the simulator's
  capsule centres) within one funnel width ``sa_cbf.sigma_m`` (table plane) of
  a barrier point: seen points only without memory, seen + remembered with it;
* ``engaged``: share of SA-CBF commands engaged.

Uses only the public online / sim APIs (``run_sim_session``).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
from scipy.spatial import cKDTree

os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")

from assistdlo.online.session import run_sim_session
from assistdlo.params import load_params


def run(seed: int, memory_s: float, duration_s: float, width: int, height: int) -> dict[str, float]:
    """One session; the measured shares (see the module doc)."""
    params = load_params(overrides={
        "perception": {"memory_max_age_s": float(memory_s)},
        "online": {"sim_width_px": width, "sim_height_px": height},
    })
    radius = params.sa_cbf.sigma_m
    ticks = {"n": 0, "remembered": 0}
    covered: list[float] = []

    def on_tick(runner, t, out) -> None:
        rope = runner.core.rope_state(t)
        ticks["n"] += 1
        if rope is None:
            covered.append(0.0)
            return
        pts = rope.coarse if not len(rope.remembered) else np.concatenate([rope.coarse, rope.remembered])
        ticks["remembered"] += int(len(rope.remembered) > 0)
        truth = runner.robot.sim.rope_centres()[:, :2]
        if len(pts) == 0:
            covered.append(0.0)
        else:
            d, _ = cKDTree(pts[:, :2]).query(truth)
            covered.append(float(np.mean(d <= radius)))

    t0 = time.perf_counter()
    res = run_sim_session(params, mode="sa-cbf", duration_s=duration_s, rope="Blue", seed=seed,
                          cameras=("left", "right"), on_tick=on_tick, handle_signals=False)
    wall = time.perf_counter() - t0
    cmds = res.commands
    n = max(len(cmds), 1)
    return {
        "pt_fallback": sum("assist_unavailable" in c.flags for c in cmds) / n,
        "engaged": sum(c.engaged for c in cmds) / n,
        "remembered": ticks["remembered"] / max(ticks["n"], 1),
        "rope_under_funnels": float(np.median(covered)) if covered else 0.0,
        "commands": float(len(cmds)),
        "wall_s": wall,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds per session")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--memory-s", type=float, default=10.0, help="memory_max_age_s of the memory runs")
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=180)
    a = ap.parse_args(argv)
    print(f"SA-CBF, Blue rope, expert operator, {a.duration:g} s simulated per session, wrist cameras "
          f"{a.width}x{a.height}, seeds {a.seeds}")
    print(f"{'seed':>4} {'memory':>8} {'PT fallback':>12} {'engaged':>8} {'remembered':>11} "
          f"{'rope under funnels':>19} {'wall s':>7}")
    totals: dict[float, list[dict]] = {0.0: [], a.memory_s: []}
    for seed in a.seeds:
        for mem in (0.0, a.memory_s):
            r = run(seed, mem, a.duration, a.width, a.height)
            totals[mem].append(r)
            print(f"{seed:>4} {mem:>7g}s {100 * r['pt_fallback']:>11.1f}% {100 * r['engaged']:>7.1f}% "
                  f"{100 * r['remembered']:>10.1f}% {100 * r['rope_under_funnels']:>18.1f}% {r['wall_s']:>7.1f}")
    for mem, rows in totals.items():
        w = np.array([r["commands"] for r in rows])
        pt = float(np.sum(w * [r["pt_fallback"] for r in rows]) / w.sum())
        cov = float(np.median([r["rope_under_funnels"] for r in rows]))
        print(f"all  {mem:>7g}s PT fallback {100 * pt:.1f}% of {int(w.sum())} commands; "
              f"median rope under funnels {100 * cov:.1f}%")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
