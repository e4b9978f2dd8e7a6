"""Benchmark: in-silico study trials per core-hour, ``oracle`` against ``rendered`` perception.

Runs the same trials (one participant, the default design's settings, a fixed
simulated length so both perceptions do the same work) with each perception in
this process (one core), and prints per perception the median CPU seconds per
simulated second and the trials per core-hour for a trial of ``--trial-s``
simulated seconds (default 90 s: about the mean simulated length of the bundled
report's trials). Baseline in the same run: the oracle, reported as the ratio
rendered / oracle; and the oracle under the first session's settings (10 Hz cameras,
5 ms physics step), the baseline of the default design's speed choices. The
configurations alternate trial by trial.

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
    ap.add_argument("--trial-s", type=float, default=90.0,
                    help="trial length for trials per core-hour (the default report's mean simulated length)")
    args = ap.parse_args()
    design = load_design(data_dir() / "insilico" / "default.toml")
    specs = [s for s in trial_specs(design) if s["mode"] == "sa-cbf"][: args.runs]
    # the default design's settings (5 Hz cameras, 10 ms physics) and, as the baseline of the
    # speed choices, the first session's (10 Hz cameras, 5 ms physics), both with the oracle
    slow = {"online": {"camera_rate_hz": 10.0, "sim_timestep_s": 0.005}}
    configs = {"oracle": ("oracle", {}), "rendered": ("rendered", {}),
               "oracle, 10 Hz cameras + 5 ms step": ("oracle", slow)}
    per_s: dict[str, list[float]] = {}

    def spec_of(s: dict, label: str, perception: str, extra: dict, limit: float, name: str) -> dict:
        ov = {k: dict(v) for k, v in s["overrides"].items()}
        for sec, vals in extra.items():
            ov.setdefault(sec, {}).update(vals)
        return {**s, "perception": perception, "time_limit_s": limit, "name": name, "overrides": ov}

    with tempfile.TemporaryDirectory() as tmp:
        for perception in ("oracle", "rendered"):  # warm-up: imports, first OpenGL context, caches
            run_trial(spec_of(specs[0], perception, perception, {}, 1.0, f"warm-{perception}"), tmp)
        for i, s in enumerate(specs):  # alternating configurations, trial by trial
            for label, (perception, extra) in configs.items():
                # a fixed-length trial: the operator may finish early, so the limit is the length
                spec = spec_of(s, label, perception, extra, args.sim_s, f"c{len(per_s.get(label, []))}-{i}")
                c0 = time.process_time()
                res = run_trial(spec, tmp)
                cpu = time.process_time() - c0
                per_s.setdefault(label, []).append(cpu / res.sim_s)
    print(f"in-silico trials, {args.runs} x <= {args.sim_s:g} s simulated each, one core "
          f"(CPU time of this process):")
    base = float(np.median(per_s["oracle"]))
    for label, v in per_s.items():
        med = float(np.median(v))
        print(f"  {label:34s} median {med:.3f} CPU s per simulated s; "
              f"{3600.0 / (med * args.trial_s):6.1f} trials of {args.trial_s:g} s per core-hour; "
              f"ratio to oracle {med / base:.2f}")


if __name__ == "__main__":
    main()
