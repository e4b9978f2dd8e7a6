"""In-silico comparisons from trial tables: a mode against the best fixed mode, and the sensitivity table.

Both read only the lab's trial table (``trials.csv``: ``mode``, ``expertise``,
``rope``, ``success``, ``completion_time_s``, ``disturbance_max_m``), so they hold
for any study whose trials went through ``assistdlo trials``.

* :func:`against_best_fixed` (issue 19's goal): per group and rope, the best fixed
  mode (highest success rate; ties: lower mean TCT of successful trials) beside
  the candidate mode, with the 95% Newcombe (Wilson score) interval of the
  success-rate difference (candidate - best). The candidate is "at least as good
  within the CI" when that interval's upper end is >= 0; "better than every fixed
  mode averaged over groups and ropes" compares pooled success rates (ties: TCT).
* :func:`sensitivity_table`: the headline numbers (success rate and mean TCT per
  mode) of each variant run (a frozen assumption halved or doubled) beside the
  base run's, and their differences.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from statsmodels.stats.proportion import confint_proportions_2indep

__all__ = ["against_best_fixed", "headline", "sensitivity_table"]

_IMPLAUSIBLE_M = 1.2  # m: a rope point moved farther than the table is wide (it fell off)


def _ok(df: pd.DataFrame) -> pd.Series:
    return df["success"].astype(str).str.lower().isin(("true", "1"))


def _cell(df: pd.DataFrame) -> dict[str, float]:
    ok = _ok(df)
    d = pd.to_numeric(df.get("disturbance_max_m"), errors="coerce")
    d = d.where(d <= _IMPLAUSIBLE_M)
    return {"trials": len(df), "successes": int(ok.sum()), "success_rate": float(ok.mean()) if len(df) else np.nan,
            "tct_mean_s": float(df.loc[ok, "completion_time_s"].mean()) if ok.any() else np.nan,
            "disturbance_median_m": float(d.median()) if d.notna().any() else np.nan}


def _rank_key(c: dict[str, float]) -> tuple[float, float]:
    return (-c["success_rate"], c["tct_mean_s"] if np.isfinite(c["tct_mean_s"]) else np.inf)


def _diff_ci(a: dict[str, float], b: dict[str, float]) -> tuple[float, float]:
    """95% Newcombe interval of success rate a - b."""
    if not a["trials"] or not b["trials"]:
        return (np.nan, np.nan)
    lo, hi = confint_proportions_2indep(a["successes"], a["trials"], b["successes"], b["trials"],
                                        method="newcomb", compare="diff")
    return float(lo), float(hi)


def against_best_fixed(trials: pd.DataFrame, fixed: list[str], candidate: str) -> tuple[pd.DataFrame, dict]:
    """The candidate mode against the best fixed mode per expertise x rope, and the goal's verdict.

    Returns
    -------
    table : DataFrame
        One row per (expertise, rope) and per expertise over ropes: ``best_fixed``,
        success/TCT/disturbance of both, ``diff`` and its CI, ``as_good_within_ci``.
    verdict : dict
        ``both_groups_as_good`` (bool), ``pooled`` (per mode success rate and TCT),
        ``beats_every_fixed_pooled`` (bool), ``shortfall`` (how far from the goal).
    """
    rows = []
    cells: list[tuple[str, str, pd.DataFrame]] = []
    for (g, r), sub in trials.groupby(["expertise", "rope"], sort=True):
        cells.append((str(g), str(r), sub))
    for g, sub in trials.groupby("expertise", sort=True):
        cells.append((str(g), "all", sub))
    for g, r, sub in cells:
        per = {m: _cell(sub[sub["mode"] == m]) for m in fixed if (sub["mode"] == m).any()}
        if not per or not (sub["mode"] == candidate).any():
            continue
        best = min(per, key=lambda m: _rank_key(per[m]))
        c, b = _cell(sub[sub["mode"] == candidate]), per[best]
        lo, hi = _diff_ci(c, b)
        rows.append({"expertise": g, "rope": r, "best_fixed": best,
                     "best_success_rate": b["success_rate"], "candidate_success_rate": c["success_rate"],
                     "diff": c["success_rate"] - b["success_rate"], "diff_ci_low": lo, "diff_ci_high": hi,
                     "best_tct_mean_s": b["tct_mean_s"], "candidate_tct_mean_s": c["tct_mean_s"],
                     "best_disturbance_median_m": b["disturbance_median_m"],
                     "candidate_disturbance_median_m": c["disturbance_median_m"],
                     "as_good_within_ci": bool(np.isfinite(hi) and hi >= 0)})
    table = pd.DataFrame(rows)
    pooled = {m: _cell(trials[trials["mode"] == m]) for m in [*fixed, candidate] if (trials["mode"] == m).any()}
    groups = table[table["rope"] == "all"] if len(table) else table
    both = bool(len(groups) >= 2 and groups["as_good_within_ci"].all())
    beats = candidate in pooled and all(_rank_key(pooled[candidate]) < _rank_key(pooled[m])
                                        for m in fixed if m in pooled)
    shortfall = {}
    if len(groups):
        shortfall["worst_group_diff"] = float(groups["diff"].min())
        shortfall["worst_group_ci_high"] = float(groups["diff_ci_high"].min())
    if candidate in pooled and fixed:
        best_pooled = min((m for m in fixed if m in pooled), key=lambda m: _rank_key(pooled[m]))
        shortfall["best_pooled_fixed"] = best_pooled
        shortfall["pooled_diff"] = pooled[candidate]["success_rate"] - pooled[best_pooled]["success_rate"]
    return table, {"both_groups_as_good": both, "beats_every_fixed_pooled": bool(beats),
                   "pooled": pooled, "shortfall": shortfall}


def headline(trials: pd.DataFrame, modes: list[str]) -> pd.DataFrame:
    """Success rate and mean TCT (successful trials) per mode (tidy)."""
    return pd.DataFrame([{"mode": m, **_cell(trials[trials["mode"] == m])} for m in modes
                         if (trials["mode"] == m).any()])


def sensitivity_table(base: pd.DataFrame, variants: dict[tuple[str, float], pd.DataFrame],
                      modes: list[str]) -> pd.DataFrame:
    """Per variant (assumption, factor) and mode: success rate and TCT beside the base run's.

    Parameters
    ----------
    base : DataFrame
        The base run's trial table.
    variants : dict
        ``(parameter, factor) -> trial table`` of the run with that parameter scaled.
    modes : list of str
    """
    b = headline(base, modes).set_index("mode")
    rows = []
    for (param, factor), df in variants.items():
        h = headline(df, modes).set_index("mode")
        for m in h.index:
            rows.append({"assumption": param, "factor": factor, "mode": m,
                         "success_rate": h.at[m, "success_rate"], "base_success_rate": b.at[m, "success_rate"]
                         if m in b.index else np.nan,
                         "tct_mean_s": h.at[m, "tct_mean_s"],
                         "base_tct_mean_s": b.at[m, "tct_mean_s"] if m in b.index else np.nan})
    out = pd.DataFrame(rows, columns=["assumption", "factor", "mode", "success_rate", "base_success_rate",
                                      "tct_mean_s", "base_tct_mean_s"])
    out["success_change"] = out["success_rate"] - out["base_success_rate"]
    out["tct_change_s"] = out["tct_mean_s"] - out["base_tct_mean_s"]
    return out
