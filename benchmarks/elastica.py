"""Benchmark the heavy-elastica calibration: table build and inverse lookup.

Targets (issue 6): building the table < 2 s, one inverse lookup < 1 ms.
Baseline in the same run: the inverse by root finding (brentq on log K) on the
exact BVP directly, without a table, each evaluation seeded from the linear
(small-deflection) solution by continuation as a table-free solver must be.

Run: ``.venv/bin/python benchmarks/elastica.py [--builds 5] [--lookups 2000]``
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import time

import numpy as np
from scipy.optimize import brentq

from assistdlo.analysis.calibration import k_from_ratio
from assistdlo.analysis.elastica import solve_elastica
from assistdlo.analysis.elastica_table import build_table
from assistdlo.params import ElasticaParams


def _us(samples: list[float]) -> tuple[float, float]:
    a = np.asarray(samples) * 1e6
    return float(np.median(a)), float(np.percentile(a, 99))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--builds", type=int, default=5, help="cold table builds (no cache)")
    ap.add_argument("--lookups", type=int, default=2000, help="inverse lookups")
    ap.add_argument("--baseline", type=int, default=3, help="direct BVP root-finding inverses")
    args = ap.parse_args()
    params = ElasticaParams()

    builds, cpu = [], []
    for _ in range(args.builds):
        t0, c0 = time.perf_counter(), time.process_time()
        table = build_table(params)  # no memory or disk cache
        builds.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    build_med, cpu_med = statistics.median(builds), statistics.median(cpu)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else math.nan
    print(f"table build ({params.k_count} K in [{params.k_min:g}, {params.k_max:g}], cold, no cache): "
          f"median {build_med:.3f} s wall, {cpu_med:.3f} s CPU over {args.builds} "
          f"(wall min {min(builds):.3f}, max {max(builds):.3f}; 1-min load average {load:.1f} "
          f"on {os.cpu_count()} CPUs); target < 2 s: wall {'PASS' if build_med < 2 else 'FAIL'}, "
          f"CPU {'PASS' if cpu_med < 2 else 'FAIL'}")

    rng = np.random.default_rng(0)
    ratios = rng.uniform(0.05, 0.999, args.lookups)
    k_from_ratio(0.5, params, table, refine=False)  # build the interpolants once
    lookups = []
    for r in ratios:
        t0 = time.perf_counter()
        k_from_ratio(float(r), params, table, refine=False)
        lookups.append(time.perf_counter() - t0)
    look_med, look_p99 = _us(lookups)
    print(f"inverse lookup (table PCHIP): median {look_med:.1f} us, p99 {look_p99:.1f} us "
          f"over {args.lookups}; target < 1000 us: {'PASS' if look_med < 1000 else 'FAIL'}")

    refined = []
    for r in ratios[:50]:
        t0 = time.perf_counter()
        k_from_ratio(float(r), params, table, refine=True)
        refined.append(time.perf_counter() - t0)
    ref_med, ref_p99 = _us(refined)
    print(f"inverse lookup + Newton on exact BVP (1e-10 in log K): median {ref_med:.0f} us, p99 {ref_p99:.0f} us")

    base = []
    lo, hi = math.log(params.k_min), math.log(params.k_max)
    for r in ratios[: args.baseline]:
        t0 = time.perf_counter()
        k_base = math.exp(brentq(lambda lk, r=r: solve_elastica(math.exp(lk), params).b_over_L - r,
                                 lo, hi, xtol=1e-8))
        base.append(time.perf_counter() - t0)
        k_tab = k_from_ratio(float(r), params, table)
        if abs(k_base / k_tab - 1) > 1e-5:
            print(f"  mismatch at b/L={r:.4f}: baseline K={k_base:.8g}, table K={k_tab:.8g}")
    base_med, base_p99 = _us(base)
    print(f"baseline inverse (brentq on the BVP, no table): median {base_med / 1e3:.1f} ms, "
          f"p99 {base_p99 / 1e3:.1f} ms over {args.baseline}")
    print(f"ratio baseline / table lookup: {base_med / look_med:.0f}x; "
          f"baseline / refined lookup: {base_med / ref_med:.0f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
