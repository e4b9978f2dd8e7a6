"""A transparent reconstruction of the study's trial-level data from its published aggregates.

The real trial data of the AssistDLO study is not public. This module builds a
trial table and a questionnaire table (22 participants x 16 trials) that agree
*exactly* with every descriptive number the paper prints, by construction, not by
random search:

1. **Success table** (0/1 per participant x mode x rope): a small integer linear
   program (``scipy.optimize.milp``). Equality constraints are the published
   success counts; the objective prefers trials that a seeded latent logistic model
   (participant ability + mode + rope) finds likely, so the table looks like data.
2. **Completion times** of successful trials: seeded latent times from a linear
   model are moved as little as possible (least squares, SLSQP) subject to the
   published n / mean / SD / median per mode and the listed group, rope and cell
   means (each as an interval of half a printed unit, shrunk by a safety margin so
   the millisecond rounding of the output cannot leave it). Medians are imposed by
   fixing the middle order statistic(s) and bounding the others to their side.
3. **Questionnaire answers**: seeded latent answers, then rounding to integers on
   the scale with a rounding-aware adjustment that hits integer cell sums equal
   to the published mean x n (largest-residual first).

Nothing is tuned to the paper's p-values. :func:`check_targets` verifies the result.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy.optimize import Bounds, LinearConstraint, NonlinearConstraint, milp, minimize

from assistdlo.analysis.params import AnalysisParams, StudyParams
from assistdlo.analysis.published import Target, load_published, success_targets, tct_targets
from assistdlo.analysis.schema import SURVEY_ITEMS, TLX_ITEMS
from assistdlo.errors import SolverError

_FEAS_TOL = 1e-6  # constraint violation accepted from SLSQP, far below the rounding margins
_POLISH_ACTIVE_TOL = 1e-5  # a constraint this close to its bound at SLSQP's point is active
_POLISH_MAX_ITER = 50
_POLISH_MAX_MOVE_S = 0.01  # the polish refines SLSQP's point; a larger move means a wrong active set

__all__ = ["LatentModel", "build_study", "check_targets", "impose_median", "round_to_sum", "to_csv_text"]


@dataclass(frozen=True)
class LatentModel:
    """Shape of the seeded latent model the reconstruction starts from (data design, not fitted).

    Effects are in log-odds (success), seconds (time) or scale points (answers).
    They only decide *which* of the many data sets consistent with the published
    aggregates is produced; the aggregates themselves are hard constraints.
    """

    ability_sd: float = 0.8                 # participant log-odds SD
    success_mode: tuple[float, ...] = (0.0, 0.0, -0.1, 0.6)      # PT VA SA-LB SA-CBF
    success_rope: tuple[float, ...] = (0.9, -0.4, -0.2, 0.3)     # Green Blue Red Orange
    success_noise_sd: float = 0.7
    min_success_per_participant: int = 8
    green_min_success_per_mode: int = 19   # paper: Green "> 83 %" in every mode (19/22 = 86 %)
    time_base_s: float = 100.0
    time_participant_sd_s: float = 12.0
    time_mode_s: tuple[float, ...] = (20.0, -8.0, -4.0, -3.0)
    time_rope_s: tuple[float, ...] = (-8.0, 22.0, 0.0, -2.0)
    time_expert_s: float = -6.0
    time_noise_sd_s: float = 30.0
    time_min_s: float = 20.0
    time_max_success_s: float = 179.0
    median_gap_s: float = 0.25
    sum_margin_s: float = 0.06             # > 88 trials x 0.0005 s rounding
    sd_margin_s: float = 0.001
    answer_participant_sd: float = 0.7
    answer_noise_sd: float = 1.1
    safety_stop_failure_prob: tuple[float, ...] = (0.5, 0.45, 0.3, 0.25)
    success_stop_probs: tuple[float, ...] = (0.8, 0.15, 0.05)   # 0, 1, 2 stops
    # Expert minus all-users mean per mode (PT VA SA-LB SA-CBF), after the paper's narrative.
    expert_shift: dict[str, tuple[float, ...]] = field(default_factory=lambda: {
        "CTRL": (0.5, 0.4, -0.7, -0.9), "WANT": (0.2, 0.8, -0.8, -0.4),
        "HELP": (0.2, 0.3, -0.6, -0.1), "EF": (0.0, -0.4, 0.5, 0.0), "PS": (0.0, -0.3, 0.5, 0.0),
        "FGHT": (-0.4, -0.4, 0.6, 0.4), "INT": (-0.3, -0.4, 0.5, 0.3),
    })
    rope_item_means: dict[str, tuple[float, ...]] = field(default_factory=lambda: {
        "R-EXP": (5.51, 4.95, 5.30, 4.84), "R-PROP": (2.6, 4.2, 2.9, 4.3),
    })
    rope_expert_shift: dict[str, tuple[float, ...]] = field(default_factory=lambda: {
        "R-EXP": (0.3, -0.4, 0.1, -0.2), "R-PROP": (-0.2, 0.5, 0.0, -0.4),
    })


# ----------------------------------------------------------------------------- helpers
def round_to_sum(x: np.ndarray, total: int, lo: int, hi: int) -> np.ndarray:
    """Integers on ``[lo, hi]`` near ``x`` (shape (n,)) whose sum is exactly ``total``.

    Round, clip, then move one unit at a time on the entry whose rounding residual
    most favours the move (largest ``x - y`` when raising, smallest when lowering).
    """
    n = len(x)
    if not lo * n <= total <= hi * n:
        raise SolverError(f"round_to_sum: total {total} impossible for {n} answers on [{lo}, {hi}]")
    y = np.clip(np.rint(x), lo, hi).astype(int)
    while y.sum() < total:
        cand = np.where(y < hi, x - y, -np.inf)
        y[int(np.argmax(cand))] += 1
    while y.sum() > total:
        cand = np.where(y > lo, x - y, np.inf)
        y[int(np.argmin(cand))] -= 1
    return y


def impose_median(y: np.ndarray, median: int, lo: int, hi: int) -> np.ndarray:
    """Move integer answers ``y`` (shape (n,)) so their median is ``median``, keeping the sum.

    Each step raises the largest answer below the median by one and lowers the
    largest answer by one (or the mirror image), until at most ``ceil(n/2) - 1``
    answers lie strictly on either side.
    """
    y = y.copy()
    n = len(y)
    side = (n + 1) // 2 - 1
    for _ in range(10 * n * (hi - lo)):
        below, above = y < median, y > median
        if below.sum() > side:
            i = int(np.argmax(np.where(below, y, lo - 1)))
            j = int(np.argmax(np.where(y > lo, y, lo - 1)))
            y[i] += 1
            y[j] -= 1
        elif above.sum() > side:
            i = int(np.argmin(np.where(above, y, hi + 1)))
            j = int(np.argmin(np.where(y < hi, y, hi + 1)))
            y[i] -= 1
            y[j] += 1
        else:
            return y
    raise SolverError(f"impose_median: cannot reach median {median} with sum {y.sum()} of {n}")


def _select(df: pd.DataFrame, where: tuple[tuple[str, str], ...]) -> np.ndarray:
    mask = np.ones(len(df), dtype=bool)
    for col, val in where:
        mask &= (df[col] == val).to_numpy()
    return mask


# ----------------------------------------------------------------------------- success
def _design(study: StudyParams, rng: np.random.Generator, pub: dict) -> pd.DataFrame:
    n_naive = pub["design"]["participants"]["naive"]
    n_expert = pub["design"]["participants"]["expert"]
    modes, ropes = study.modes, study.ropes
    rows = []
    for i in range(n_naive + n_expert):
        pid = f"P{i + 1:02d}"
        expertise = "naive" if i < n_naive else "expert"
        order = rng.permutation(len(modes) * len(ropes)) + 1
        k = 0
        for m in modes:
            for r in ropes:
                rows.append({"participant": pid, "expertise": expertise, "mode": m, "rope": r,
                             "order": int(order[k])})
                k += 1
    return pd.DataFrame(rows)


def _solve_success(df: pd.DataFrame, study: StudyParams, lm: LatentModel, rng: np.random.Generator,
                   pub: dict) -> np.ndarray:
    modes, ropes = list(study.modes), list(study.ropes)
    pids = df["participant"].unique()
    ability = dict(zip(pids, rng.normal(0.0, lm.ability_sd, len(pids)), strict=True))
    w = (df["participant"].map(ability).to_numpy()
         + np.array([lm.success_mode[modes.index(m)] for m in df["mode"]])
         + np.array([lm.success_rope[ropes.index(r)] for r in df["rope"]])
         + rng.normal(0.0, lm.success_noise_sd, len(df)))
    n = len(df)
    rows, lo, hi = [], [], []

    def add(mask: np.ndarray, a: float, b: float) -> None:
        rows.append(mask.astype(float))
        lo.append(a)
        hi.append(b)

    for t in success_targets(pub):
        m = _select(df, t.where)
        add(m, t.value, t.value)
    for mode in modes:
        add(_select(df, (("mode", mode), ("rope", "Green"))), lm.green_min_success_per_mode, np.inf)
    blue_pt = _select(df, (("mode", "PT"), ("rope", "Blue"))).astype(float)
    for mode in ("SA-LB", "SA-CBF"):   # paper: action assistance did not improve Blue over PT
        rows.append(_select(df, (("mode", mode), ("rope", "Blue"))).astype(float) - blue_pt)
        lo.append(-np.inf)
        hi.append(0.0)
    for pid in pids:
        add((df["participant"] == pid).to_numpy(), lm.min_success_per_participant, np.inf)
    res = milp(c=-w, constraints=LinearConstraint(np.array(rows), lo, hi),
               integrality=np.ones(n), bounds=Bounds(0, 1))
    if not res.success:
        raise SolverError(f"success table: milp found no table meeting the targets ({res.message})")
    return np.rint(res.x).astype(bool)


# ----------------------------------------------------------------------------- times
def _solve_times(ok: pd.DataFrame, study: StudyParams, lm: LatentModel, rng: np.random.Generator,
                 pub: dict) -> np.ndarray:
    modes, ropes = list(study.modes), list(study.ropes)
    pids = ok["participant"].unique()
    pe = dict(zip(pids, rng.normal(0.0, lm.time_participant_sd_s, len(pids)), strict=True))
    t0 = (lm.time_base_s + ok["participant"].map(pe).to_numpy()
          + np.array([lm.time_mode_s[modes.index(m)] for m in ok["mode"]])
          + np.array([lm.time_rope_s[ropes.index(r)] for r in ok["rope"]])
          + lm.time_expert_s * (ok["expertise"] == "expert").to_numpy()
          + rng.normal(0.0, lm.time_noise_sd_s, len(ok)))
    t0 = np.clip(t0, lm.time_min_s + 5.0, lm.time_max_success_s - 5.0)
    n = len(ok)
    lb = np.full(n, lm.time_min_s)
    ub = np.full(n, lm.time_max_success_s)
    fixed = np.full(n, np.nan)
    lin_rows, lin_lo, lin_hi, sd_specs = [], [], [], []
    for t in tct_targets(pub):
        mask = _select(ok, t.where)
        k = int(mask.sum())
        if t.stat == "count":
            if k != int(t.value):
                raise SolverError(f"{t.name}: success table has {k} trials, published {t.value}")
        elif t.stat == "mean":
            lin_rows.append(mask.astype(float))
            lin_lo.append((t.value - t.half_unit) * k + lm.sum_margin_s)
            lin_hi.append((t.value + t.half_unit) * k - lm.sum_margin_s)
        elif t.stat == "sd":
            sd_specs.append((mask, t.value - t.half_unit + lm.sd_margin_s,
                             t.value + t.half_unit - lm.sd_margin_s))
        elif t.stat == "median":
            idx = np.flatnonzero(mask)
            order = idx[np.argsort(t0[idx], kind="stable")]
            half = k // 2
            if k % 2:
                mids, low, high = [order[half]], order[:half], order[half + 1:]
                fixed[mids[0]] = t.value
            else:
                mids, low, high = order[half - 1: half + 1], order[: half - 1], order[half + 1:]
                fixed[mids[0]] = t.value - lm.median_gap_s
                fixed[mids[1]] = t.value + lm.median_gap_s
            ub[low] = np.minimum(ub[low], fixed[mids[0]])
            lb[high] = np.maximum(lb[high], fixed[mids[-1]])
    free = np.isnan(fixed)
    A = np.array(lin_rows)
    off = A[:, ~free] @ fixed[~free]
    Af = A[:, free]

    def full(x: np.ndarray) -> np.ndarray:
        t = fixed.copy()
        t[free] = x
        return t

    def sd_fun(x: np.ndarray) -> np.ndarray:
        t = full(x)
        return np.array([np.std(t[m], ddof=1) for m, _, _ in sd_specs])

    def sd_jac(x: np.ndarray) -> np.ndarray:
        t = full(x)
        J = np.zeros((len(sd_specs), n))
        for i, (m, _, _) in enumerate(sd_specs):
            d = t[m] - t[m].mean()
            J[i, m] = d / ((m.sum() - 1) * np.std(t[m], ddof=1))
        return J[:, free]

    x0 = np.clip(t0[free], lb[free], ub[free])
    lin = LinearConstraint(Af, np.array(lin_lo) - off, np.array(lin_hi) - off)
    sd_lo, sd_hi = np.array([s[1] for s in sd_specs]), np.array([s[2] for s in sd_specs])
    res = minimize(
        lambda x: float(np.sum((x - t0[free]) ** 2)), x0, jac=lambda x: 2.0 * (x - t0[free]),
        method="SLSQP", bounds=Bounds(lb[free], ub[free]),
        constraints=[lin, NonlinearConstraint(sd_fun, sd_lo, sd_hi, jac=sd_jac)],
        options={"maxiter": 500, "ftol": 1e-10},
    )
    # SLSQP may end on a line-search message at a feasible point: judge feasibility ourselves.
    x = np.clip(res.x, lb[free], ub[free])
    v_lin, v_sd = Af @ x, sd_fun(x)
    viol = max(np.max(lin.lb - v_lin), np.max(v_lin - lin.ub), np.max(sd_lo - v_sd),
               np.max(v_sd - sd_hi))
    if viol > _FEAS_TOL:
        raise SolverError(f"completion times: SLSQP did not meet the targets ({res.message}, "
                          f"largest violation {viol:.3g})")
    x = _polish_kkt(x, t0[free], Af, lin.lb, lin.ub, sd_specs,
                    full, free, lb[free], ub[free])
    return np.round(full(x), 3)


def _polish_kkt(x: np.ndarray, target: np.ndarray, A: np.ndarray, a_lo: np.ndarray, a_hi: np.ndarray,
                sd_specs: list, full, free: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> np.ndarray:
    """Newton-KKT polish of SLSQP's point (free times ``x``, shape (m,)) on its active set.

    SLSQP stops about 1e-4 s from the optimum (line-search exit), so the third decimal of
    the written times would depend on the last bits of its floating-point reductions
    (CPU, BLAS). The optimum of ``min |x - target|^2`` on the active constraints (mean
    sums and SDs at their interval ends, times at their bounds) is solved to ~1e-12 s
    with exact Newton steps on the KKT system; the rounded output is then the same on
    every machine. Falls back to ``x`` unless the polished point is feasible and near ``x``.
    """
    tol = _POLISH_ACTIVE_TOL
    v = A @ x
    lin_act = [(i, a_lo[i]) for i in range(len(v)) if v[i] - a_lo[i] < tol] + \
              [(i, a_hi[i]) for i in range(len(v)) if a_hi[i] - v[i] < tol]
    sd_act = []
    for j, (mask, lo, hi) in enumerate(sd_specs):
        sdv = float(np.std(full(x)[mask], ddof=1))
        if sdv - lo < tol:
            sd_act.append((j, lo))
        elif hi - sdv < tol:
            sd_act.append((j, hi))
    move = ~((x - lb < tol) | (ub - x < tol))          # times at a bound stay there
    y = x.copy()
    idx_free = np.flatnonzero(free)

    def sd_parts(z: np.ndarray, mask: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        t = full(z)
        k = int(mask.sum())
        d = t[mask] - t[mask].mean()
        s = float(np.sqrt(d @ d / (k - 1)))
        g_all = d / ((k - 1) * s)
        H_all = (np.eye(k) - 1.0 / k) / ((k - 1) * s) - np.outer(g_all, g_all) / s
        pos = np.flatnonzero(mask)
        sel = np.isin(pos, idx_free)
        cols = np.searchsorted(idx_free, pos[sel])
        g = np.zeros(len(z))
        g[cols] = g_all[sel]
        H = np.zeros((len(z), len(z)))
        H[np.ix_(cols, cols)] = H_all[np.ix_(sel, sel)]
        return s, g, H

    lam = np.zeros(len(lin_act) + len(sd_act))
    ok = False
    for _ in range(_POLISH_MAX_ITER):
        rows, res_c, hess = [], [], 2.0 * np.eye(len(y))
        for (i, c) in lin_act:
            rows.append(A[i])
            res_c.append(A[i] @ y - c)
        for k, (j, c) in enumerate(sd_act):
            s, g, H = sd_parts(y, sd_specs[j][0])
            rows.append(g)
            res_c.append(s - c)
            hess += lam[len(lin_act) + k] * H
        J = np.array(rows).reshape(len(rows), len(y))[:, move]
        Hm = hess[np.ix_(move, move)]
        grad = 2.0 * (y - target)[move]
        K = np.block([[Hm, J.T], [J, np.zeros((len(rows), len(rows)))]])
        rhs = -np.concatenate([grad + J.T @ lam, np.array(res_c)])
        try:
            step = np.linalg.solve(K, rhs)
        except np.linalg.LinAlgError:
            break
        y[move] += step[: int(move.sum())]
        lam = lam + step[int(move.sum()):]
        if np.max(np.abs(step[: int(move.sum())])) < 1e-12:
            ok = True
            break
    if not ok or not np.all(np.isfinite(y)):
        return x
    v = A @ y
    sds = np.array([np.std(full(y)[m], ddof=1) for m, _, _ in sd_specs])
    viol = max(np.max(a_lo - v), np.max(v - a_hi), np.max(np.array([s[1] for s in sd_specs]) - sds),
               np.max(sds - np.array([s[2] for s in sd_specs])), np.max(lb - y), np.max(y - ub))
    near = float(np.max(np.abs(y - x))) < _POLISH_MAX_MOVE_S
    return y if viol <= _FEAS_TOL and near else x


# ----------------------------------------------------------------------------- answers
def _solve_answers(trials: pd.DataFrame, study: StudyParams, lm: LatentModel, rng: np.random.Generator,
                   pub: dict) -> pd.DataFrame:
    modes, ropes = list(study.modes), list(study.ropes)
    sub = pub["subjective_means_all"]
    und_expert = pub["subjective_tests"]["UND_expert_means"]
    expert = (trials["expertise"] == "expert").to_numpy()
    n_e, n_n = int(expert.sum()) / len(modes), int((~expert).sum()) / len(modes)
    out = trials[["participant", "mode", "rope"]].copy()
    pids = trials["participant"].unique()
    for item in SURVEY_ITEMS:
        lo, hi = (0, 10) if item in TLX_ITEMS else (1, 7)
        spread = (hi - lo) / 6.0
        pe = dict(zip(pids, rng.normal(0.0, lm.answer_participant_sd * spread, len(pids)), strict=True))
        noise = rng.normal(0.0, lm.answer_noise_sd * spread, len(trials))
        if item in lm.rope_item_means:
            key, levels, means = "rope", ropes, lm.rope_item_means[item]
            shift = lm.rope_expert_shift[item]
        else:
            key, levels = "mode", modes
            means = tuple(sub[m][sub["columns"].index(item)] for m in modes)
            shift = lm.expert_shift.get(item, (0.0,) * len(modes))
        y = np.zeros(len(trials), dtype=int)
        for j, level in enumerate(levels):
            cell = (trials[key] == level).to_numpy()
            k = int(cell.sum())
            total = round(means[j] * k)
            mean_e = means[j] + shift[j]
            if item == "UND" and key == "mode":
                mean_e = und_expert[level]
            mean_n = (means[j] * (n_e + n_n) - mean_e * n_e) / n_n
            latent = (np.where(expert, mean_e, mean_n) + trials["participant"].map(pe).to_numpy()
                      + noise)
            e_cell, n_cell = cell & expert, cell & ~expert
            total_e = int(np.clip(round(mean_e * e_cell.sum()), lo * e_cell.sum(), hi * e_cell.sum()))
            y[e_cell] = round_to_sum(latent[e_cell], total_e, lo, hi)
            y[n_cell] = round_to_sum(latent[n_cell], total - total_e, lo, hi)
            if item == "MD" and key == "mode" and level in sub.get("MD_median", {}):
                y[cell] = impose_median(y[cell], int(sub["MD_median"][level]), lo, hi)
        out[item] = y
    return out


# ----------------------------------------------------------------------------- public
def build_study(study: StudyParams | None = None, seed: int | None = None,
                latent: LatentModel | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Build the reconstructed ``(trials, survey)`` tables (352 rows each).

    Parameters
    ----------
    study : StudyParams, optional
        Study design (modes, ropes, time limit, safety stops); defaults.
    seed : int, optional
        Seed of the latent model (default ``AnalysisParams.reconstruction_seed``,
        ``[analysis] reconstruction_seed``).
    latent : LatentModel, optional
        Shape of the latent model.

    Raises
    ------
    SolverError
        No table meets the published targets (should not happen with the defaults).
    """
    study = study or StudyParams()
    lm = latent or LatentModel()
    seed = AnalysisParams().reconstruction_seed if seed is None else seed
    rng = np.random.default_rng(seed)
    pub = load_published()
    modes = list(study.modes)
    df = _design(study, rng, pub)
    df["success"] = _solve_success(df, study, lm, rng, pub)
    ok = df[df["success"]].reset_index(drop=True)
    times = _solve_times(ok, study, lm, rng, pub)
    df["completion_time_s"] = np.nan
    df.loc[df["success"], "completion_time_s"] = times
    limit, k_fail = study.time_limit_s, study.safety_stops_for_failure
    stops = np.zeros(len(df), dtype=int)
    reason = np.array(["none"] * len(df), dtype=object)
    for i in np.flatnonzero(~df["success"].to_numpy()):
        if rng.random() < lm.safety_stop_failure_prob[modes.index(df.at[i, "mode"])]:
            stops[i] = k_fail
            reason[i] = "safety_stops"
            df.at[i, "completion_time_s"] = round(float(rng.uniform(30.0, limit - 10.0)), 3)
        else:
            stops[i] = int(rng.choice(k_fail))
            reason[i] = "time_limit"
            df.at[i, "completion_time_s"] = limit
    for i in np.flatnonzero(df["success"].to_numpy()):
        stops[i] = int(rng.choice(len(lm.success_stop_probs), p=lm.success_stop_probs))
    df["safety_stops"] = stops
    df["failure_reason"] = reason
    df = df.sort_values(["participant", "order"]).reset_index(drop=True)
    survey = _solve_answers(df, study, lm, rng, pub)
    return df, survey


def _stat(x: np.ndarray, stat: str) -> float:
    """count / mean / sd / median of ``x`` (NaN when too few values)."""
    if stat == "count":
        return float(len(x))
    if len(x) < (2 if stat == "sd" else 1):
        return float("nan")
    return float({"mean": np.mean, "sd": lambda a: np.std(a, ddof=1), "median": np.median}[stat](x))


def check_targets(trials: pd.DataFrame, survey: pd.DataFrame | None = None,
                  pub: dict | None = None) -> pd.DataFrame:
    """Compare a trial (and survey) table with every exact published target.

    Returns a tidy table ``target, stat, published, reproduced, decimals, agrees``.
    """
    pub = pub or load_published()
    rows = []
    succ = trials[trials["success"].astype(bool)]
    for t in success_targets(pub):
        v = float((_select(trials, t.where) & trials["success"].astype(bool).to_numpy()).sum())
        rows.append((t.name, t.stat, t.value, v, t.decimals, t.agrees(v)))
    for t in tct_targets(pub):
        x = succ.loc[_select(succ, t.where), "completion_time_s"].to_numpy(float)
        v = _stat(x, t.stat)
        rows.append((t.name, t.stat, t.value, float(v), t.decimals, t.agrees(float(v))))
    if survey is not None:
        sub = pub["subjective_means_all"]
        for mode in pub["design"]["modes"]:
            for item, val in zip(sub["columns"], sub[mode], strict=True):
                v = float(survey.loc[survey["mode"] == mode, item].mean())
                t = Target(f"{item} mean {mode} all", (("mode", mode),), "mean", val, 2)
                rows.append((t.name, "mean", val, v, 2, t.agrees(v)))
        for mode, val in sub["MD_median"].items():
            v = float(survey.loc[survey["mode"] == mode, "MD"].median())
            rows.append((f"MD median {mode} all", "median", val, v, 1, abs(v - val) < 1e-9))
        for rope in ("Green", "Orange"):
            val = pub["rope_likert"]["R-EXP_all_mean"][rope]
            v = float(survey.loc[survey["rope"] == rope, "R-EXP"].mean())
            t = Target(f"R-EXP mean {rope} all", (("rope", rope),), "mean", val, 2)
            rows.append((t.name, "mean", val, v, 2, t.agrees(v)))
    return pd.DataFrame(rows, columns=["target", "stat", "published", "reproduced", "decimals",
                                       "agrees"])



def to_csv_text(df: pd.DataFrame) -> str:
    """CSV text of a study table: times with millisecond resolution, answers as integers."""
    return df.to_csv(index=False, float_format="%.3f", lineterminator="\n")
