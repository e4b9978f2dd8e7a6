"""Benchmark: the full default ``assistdlo-stats`` report on the bundled data (target < 60 s on 2 cores).

Prints the median wall and CPU time over ``--repeats`` runs of the full report
(validation, 72 models + 16 condition x group interaction models with every
optimizer, 504 contrasts, 3 Cox models, cluster bootstrap, paper comparison,
figures in PNG/PDF/SVG, Markdown/HTML/LaTeX/CSV/JSON), and, as the baseline in the
same run, the models alone fitted the way a plain script would (one MixedLM
optimizer, no fallback, no report), with the ratio. Measured on the 2-core dev
machine: before issue 13 full 7.4 s / baseline 3.5 s; after it see the printout.

    .venv/bin/python benchmarks/stats.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from assistdlo.analysis.pipeline import load_study, run_report
from assistdlo.analysis.study import analyse
from assistdlo.params import Params


def _timed(fn) -> tuple[float, float]:
    w0, c0 = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - w0, time.process_time() - c0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    params = Params()
    base_params = params.replace(analysis={"lmm_optimizers": ["bfgs"], "lmm_fallback_optimizers": []})
    full, base = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeats):
            full.append(_timed(lambda i=i: run_report(Path(tmp) / f"r{i}", study=params.study, analysis=params.analysis)))
            trials, survey = load_study(study=params.study)
            base.append(_timed(lambda t=trials, s=survey: analyse(t, s, study=base_params.study, analysis=base_params.analysis)))
    fw, fc = statistics.median(w for w, _ in full), statistics.median(c for _, c in full)
    bw, bc = statistics.median(w for w, _ in base), statistics.median(c for _, c in base)
    print(f"full default report (bundled data), {args.repeats} runs: median wall {fw:.2f} s, "
          f"median CPU {fc:.2f} s (target < 60 s)")
    print(f"baseline: models only, single optimizer, no report: median wall {bw:.2f} s, "
          f"median CPU {bc:.2f} s")
    print(f"ratio full / baseline: wall {fw / bw:.2f}x, CPU {fc / bc:.2f}x")
    return 0 if fw < 60.0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
