"""Benchmark: in-silico study trials per core-hour, ``oracle`` against ``rendered`` perception.

Runs the same trials (one participant, the default design's settings, a fixed
simulated length so both perceptions do the same work) with each perception in
this process (one core), and prints per perception the median CPU seconds per
simulated second and the trials per core-hour for a trial of ``--trial-s``
simulated seconds (default 60 s: about the mean simulated length of the bundled
report's trials). Baseline in the same run: the oracle, reported as the ratio
rendered / oracle.

Run: ``MUJOCO_GL=osmesa .venv/bin/python benchmarks/study.py [--runs N] [--sim-s S]``
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core
os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

import argparse  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from assistdlo.ropes import data_dir  # noqa: E402
from assistdlo.study.design import load_design, trial_specs  # noqa: E402
from assistdlo.study.trial import run_trial  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3, help="trials per perception")
    ap.add_argument("--sim-s", type=float, default=15.0, help="simulated seconds per benchmark trial")
    ap.add_argument("--trial-s", type=float, default=60.0, help="trial length for trials per core-hour")
    args = ap.parse_args()
    design = load_design(data_dir() / "insilico" / "default.toml")
    specs = [s for s in trial_specs(design) if s["mode"] == "sa-cbf"][: args.runs]
    per_s: dict[str, list[float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for perception in ("oracle", "rendered"):  # warm-up: imports, first OpenGL context, caches
            run_trial({**specs[0], "perception": perception, "time_limit_s": 1.0, "name": f"warm-{perception}"}, tmp)
        for perception in ("oracle", "rendered"):
            per_s[perception] = []
            for i, s in enumerate(specs):
                # a fixed-length trial: the operator may finish early, so the limit is the length
                spec = {**s, "perception": perception, "time_limit_s": args.sim_s, "name": f"{perception}{i}"}
                c0 = time.process_time()
                res = run_trial(spec, tmp)
                cpu = time.process_time() - c0
                per_s[perception].append(cpu / res.sim_s)
    print(f"in-silico trials, {args.runs} x <= {args.sim_s:g} s simulated each, one core "
          f"(CPU time of this process):")
    base = float(np.median(per_s["oracle"]))
    for perception, v in per_s.items():
        med = float(np.median(v))
        print(f"  {perception:9s} median {med:.3f} CPU s per simulated s; "
              f"{3600.0 / (med * args.trial_s):6.1f} trials of {args.trial_s:g} s per core-hour; "
              f"ratio to oracle {med / base:.2f}")


if __name__ == "__main__":
    main()
