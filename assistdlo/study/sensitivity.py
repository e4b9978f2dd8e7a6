"""The sensitivity table: each frozen per-mode assumption halved and doubled, on one design.

``python -m assistdlo.study.sensitivity --design D --out OUT [--workers N]`` simulates
the design once as it is (``OUT/base``) and once per assumption and factor
(``OUT/<parameter>-x<factor>``), each with that one parameter of ``[insilico]``
scaled, then writes ``OUT/sensitivity.csv`` and ``OUT/sensitivity.md``: success
rate and mean TCT per mode beside the base run's (:func:`~assistdlo.study.compare.sensitivity_table`).

The numbers come from the simulator's columns of each run's manifest
(``success_sim``, ``tct_sim_s``): the end-to-end test shows they equal what the
lab's pipeline (replay -> trials) computes from the logs, and skipping the replay
keeps the table affordable. Runs are resumable like any ``study simulate``.

The assumptions are the ones ``docs/insilico/README.md`` freezes:
:data:`ASSUMPTIONS`. A mode outside their family (PT: no fine cloud) is
unaffected by them, so a design for this table may leave it out.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd

from assistdlo.files import atomic_write_text
from assistdlo.study.compare import sensitivity_table
from assistdlo.study.design import load_design
from assistdlo.study.simulate import read_manifest, simulate

__all__ = ["ASSUMPTIONS", "FACTORS", "manifest_trials", "run_sensitivity"]

#: the frozen per-mode assumptions (section insilico)
ASSUMPTIONS = ("visual_depth_factor", "visual_grasp_error_factor")
#: halved and doubled
FACTORS = (0.5, 2.0)


def manifest_trials(runs: str | Path) -> pd.DataFrame:
    """A run's manifest as a trial table (``mode``, ``expertise``, ``rope``, ``success``, ``completion_time_s``)."""
    rows = [r for r in read_manifest(Path(runs) / "manifest.csv") if r.get("status") == "ok"]
    df = pd.DataFrame(rows)
    if not len(df):
        return pd.DataFrame(columns=["mode", "expertise", "rope", "success", "completion_time_s",
                                     "disturbance_max_m"])
    df["success"] = df["success_sim"].astype(str) == "True"
    df["completion_time_s"] = pd.to_numeric(df["tct_sim_s"], errors="coerce")
    return df


def run_sensitivity(design_path: str | Path, out_dir: str | Path, *, workers: int = 1) -> pd.DataFrame:
    """Simulate the base and every variant of ``design_path`` into ``out_dir``; the table."""
    import tomllib

    out = Path(out_dir)
    raw = tomllib.loads(Path(design_path).read_text(encoding="utf-8"))
    base_design = load_design(design_path)
    ins = base_design.params().insilico
    simulate(base_design, out / "base", workers=workers)
    variants = {}
    for name in ASSUMPTIONS:
        for f in FACTORS:
            data = {**raw, "params": {k: dict(v) for k, v in raw.get("params", {}).items()}}
            data["params"].setdefault("insilico", {})[name] = float(getattr(ins, name)) * f
            label = f"{name}-x{f:g}"
            data["name"] = f"{raw.get('name', 'design')} ({label})"
            simulate(load_design(data=data), out / label, workers=workers)
            variants[(name, f)] = manifest_trials(out / label)
    modes = list(base_design.modes)
    table = sensitivity_table(manifest_trials(out / "base"), variants, modes)
    atomic_write_text(out / "sensitivity.csv", table.to_csv(index=False))
    lines = [f"Sensitivity of the headline results to the frozen assumptions (design {Path(design_path).name}: "
             f"{base_design.n_trials} trials per run; base values "
             + ", ".join(f"`insilico.{a}` = {getattr(ins, a):g}" for a in ASSUMPTIONS) + ").", "",
             "| assumption | factor | mode | success rate (base) | TCT s (base) |", "|---|---|---|---|---|"]
    for r in table.itertuples(index=False):
        lines.append(f"| {r.assumption} | x{r.factor:g} | {r.mode} | {r.success_rate:.2f} ({r.base_success_rate:.2f}) "
                     f"| {r.tct_mean_s:.1f} ({r.base_tct_mean_s:.1f}) |")
    atomic_write_text(out / "sensitivity.md", "\n".join(lines) + "\n")
    return table


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--design", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--workers", type=int, default=1)
    a = ap.parse_args(argv)
    table = run_sensitivity(a.design, a.out, workers=a.workers)
    print(table.to_string(index=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())
