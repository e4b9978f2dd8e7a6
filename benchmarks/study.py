"""Benchmark: in-silico study trials per core-hour, ``oracle`` against ``rendered`` perception.

Runs the same trials (one participant, the default design's settings, a fixed
simulated length so both perceptions do the same work) with each perception in
this process (one core), and prints per perception the median CPU seconds per
simulated second and the trials per core-hour for a trial of ``--trial-s``
simulated seconds (default 90 s: about the mean simulated length of the bundled
report's trials). Baseline in the same run: the oracle, reported as the ratio
rendered / oracle; and the oracle under the first session's settings (10 Hz cameras,
5 ms physics step), the baseline of the default design's speed choices. The
configurations alternate trial by trial. Then the study's own hot spot, the
planner's crossing count of one strand's candidates (every grasp joint x every
carry of the default design, on its start layouts): the midpoint broad phase
against the all-pairs test it must equal (checked here too), alternating.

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

from assistdlo.params import load_params  # noqa: E402
from assistdlo.ropes import data_dir  # noqa: E402
from assistdlo.study import planner  # noqa: E402
from assistdlo.study.design import load_design, trial_specs  # noqa: E402
from assistdlo.study.layout import crossings, layout_points  # noqa: E402
from assistdlo.study.trial import run_trial  # noqa: E402

_RADIUS_M = 0.005  # about the study ropes' radius (m): it lifts the layouts' crossings, sets the neighbour rule


def planner_candidates(design_overrides: dict, n_layouts: int = 4) -> list[np.ndarray]:
    """One strand's candidate ropes (J*K, N, 2) per crossing of the default design's start layouts."""
    p = load_params(overrides=design_overrides)
    ins, on = p.insilico, p.online
    carry = np.linspace(ins.plan_carry_min_m, ins.plan_carry_max_m, ins.plan_carry_steps)
    ang = np.arange(ins.plan_directions) * (2.0 * np.pi / ins.plan_directions)
    carries = (carry[:, None, None] * np.stack([np.cos(ang), np.sin(ang)], axis=1)[None]).reshape(-1, 2)
    centre = np.array([on.sim_rope_centre_x_m, on.sim_rope_centre_y_m])
    out = []
    for seed in range(n_layouts):
        pts = layout_points(on.sim_rope_segments, on.sim_rope_length_m, _RADIUS_M, centre, seed, 3)
        xy = pts[:, :2]
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
        for seg, _under in crossings(pts, _RADIUS_M):
            joints = np.flatnonzero(np.abs(s - 0.5 * (s[seg] + s[seg + 1])) <= ins.plan_reach_m)
            out.append(planner.drag_many(xy, joints, carries).reshape(-1, *xy.shape))
    return out


def bench_crossing_count(batches: list[np.ndarray], rounds: int = 5) -> tuple[float, float]:
    """Median CPU ms per strand: (broad phase, all pairs), alternating; the counts must be equal."""
    fast, full = [], []
    for _ in range(rounds):
        for fn, acc in ((planner.count_crossings_batch, fast), (planner.count_crossings_all_pairs, full)):
            c0 = time.process_time()
            for b in batches:
                fn(b)
            acc.append((time.process_time() - c0) / len(batches) * 1e3)
    for b in batches:
        if not np.array_equal(planner.count_crossings_batch(b), planner.count_crossings_all_pairs(b)):
            raise SystemExit("the broad-phase crossing count differs from the all-pairs test")
    return float(np.median(fast)), float(np.median(full))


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
    batches = planner_candidates(specs[0]["overrides"])
    fast, full = bench_crossing_count(batches)
    print(f"planner crossing count, one strand's {len(batches[0])} candidate ropes (median of {len(batches)} strands):"
          f"\n  broad phase {fast:.2f} ms; all pairs {full:.2f} ms; ratio all pairs / broad phase {full / fast:.1f}"
          f" (equal counts)")


if __name__ == "__main__":
    main()
