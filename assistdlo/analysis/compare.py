"""Published versus reproduced: every number the paper prints next to ours.

Two tidy tables:

- ``published_descriptives``: ``quantity, published, reproduced, decimals, agrees, note``.
  ``agrees`` means within half a unit of the printed last digit (counts: equal).
- ``published_tests``: ``quantity, metric, subgroup, cell, factor, A, B, published_p,
  published_significant, claimed_direction, estimate, p_unc, p_holm, p_holm_small,
  stars, method, same_conclusion, note``: every qualitative claim of the paper about
  a contrast (including "not significant" ones such as the expert completion times).
  A published "<0.001" or "p < 0.01" counts as significant; "not significant" as not.
  ``same_conclusion``: our Holm p (small-sample when ``analysis.small_sample``) is
  below ``study.alpha`` exactly when the paper's is, *and* a significant
  directed claim has our estimate's sign.

Model p-values are not expected to match: the bundled data is a reconstruction
that reproduces the paper's descriptive aggregates, not its trials.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from assistdlo.analysis.published import KEPT_INCONSISTENT, load_published
from assistdlo.analysis.reconstruct import check_targets

__all__ = ["compare_descriptives", "compare_tests", "published_test_specs"]


def published_test_specs(pub: dict) -> list[tuple]:
    """(quantity, metric, subgroup, cell, factor, A, B, published p, direction) for every
    qualitative claim of the paper about a contrast.

    ``direction`` is the claimed sign of A minus B: ``"+"`` / ``"-"`` for a significant
    claim with a direction, ``""`` for "not significant", ``"not+"`` for "did not improve"
    (significant only if A < B, not significant, both agree).
    """
    st, rl, rc = pub["subjective_tests"], pub["rope_likert"], pub["rope_mode_cells"]
    ns = "not significant"
    out = [("success SA-CBF vs PT (all)", "success", "all", "", "mode", "SA-CBF", "PT",
            pub["success_by_mode_all"]["p_SA-CBF_vs_PT"], "")]
    for m, p in pub["tct_by_mode_all_successful"]["p_vs_PT"].items():
        out.append((f"TCT {m} vs PT (all)", "tct", "all", "", "mode", m, "PT", p, "-"))
    for a, b in (("SA-LB", "VA"), ("SA-CBF", "VA"), ("SA-CBF", "SA-LB")):
        out.append((f"TCT {a} vs {b} (all)", "tct", "all", "", "mode", a, b, ns, ""))
    for m, p in pub["naive"]["p_success_SA-CBF_vs"].items():
        out.append((f"success SA-CBF vs {m} (naive)", "success", "naive", "", "mode", "SA-CBF", m, p, "+"))
    for m, rec in pub["naive"]["tct_mean"].items():
        if "p_vs_PT" in rec:
            out.append((f"TCT {m} vs PT (naive)", "tct", "naive", "", "mode", m, "PT", rec["p_vs_PT"], "-"))
    # "While assistive methods lowered their mean completion times ..., these differences
    # were not statistically significant for the expert group": every assisted mode vs PT.
    for m in ("VA", "SA-LB", "SA-CBF"):
        out.append((f"TCT {m} vs PT (expert)", "tct", "expert", "", "mode", m, "PT", ns, ""))
    out.append(("TCT Blue vs Green (all)", "tct", "all", "", "rope", "Blue", "Green",
                pub["by_rope_all"]["p_tct_Blue_vs_Green"], "+"))
    ropes = pub["design"]["ropes"]
    for i, a in enumerate(ropes):          # "success_by_rope_significant": false
        for b in ropes[i + 1:]:
            out.append((f"success {b} vs {a} (all)", "success", "all", "", "rope", b, a, ns, ""))
    out.append(("TCT Red: SA-CBF vs PT (all)", "tct", "all", "Red", "mode", "SA-CBF", "PT",
                rc["Red_tct_all"]["p"], "-"))
    out.append(("success Orange: SA-CBF vs PT (naive)", "success", "naive", "Orange", "mode", "SA-CBF",
                "PT", rc["Orange_naive_success_pct"]["p_SA-CBF_vs_PT"], "+"))
    out.append(("TCT Blue: VA vs PT (naive)", "tct", "naive", "Blue", "mode", "VA", "PT",
                rc["Blue_naive_tct"]["p"], "-"))
    for m in ("SA-LB", "SA-CBF"):          # "action assistance did not improve success over PT"
        out.append((f"success Blue: {m} vs PT (all)", "success", "all", "Blue", "mode", m, "PT",
                    "did not improve", "not+"))
    out.append(("R-EXP Orange vs Green (all)", "R-EXP", "all", "", "rope", "Orange", "Green",
                rl["R-EXP_all_mean"]["p_Orange_vs_Green"], "-"))
    for r, p in rl["R-EXP_expert_lower_than_Green_p"].items():
        out.append((f"R-EXP {r} vs Green (expert)", "R-EXP", "expert", "", "rope", r, "Green", p, "-"))
    for a in ("Orange", "Blue"):
        for b in ("Green", "Red"):
            out.append((f"R-PROP {a} vs {b} (all)", "R-PROP", "all", "", "rope", a, b, "<0.01", "+"))
    for sg, p in st["PD_SA-CBF_vs_PT"].items():
        out.append((f"PD SA-CBF vs PT ({sg})", "PD", sg, "", "mode", "SA-CBF", "PT", p, "-"))
    for item in ("EF", "PS"):
        out.append((f"{item} SA-LB vs VA (expert)", item, "expert", "", "mode", "SA-LB", "VA",
                    st["expert_EF_PS_SA-LB_vs_VA"], "+"))
    out.append(("CTRL SA-CBF vs PT (expert)", "CTRL", "expert", "", "mode", "SA-CBF", "PT",
                st["expert_CTRL_SA-CBF_vs_PT"], "-"))
    for item in ("HELP", "SAVE"):
        out.append((f"{item} SA-CBF vs PT (all)", item, "all", "", "mode", "SA-CBF", "PT",
                    st["HELP_SAVE_SA-CBF_vs_PT_all"], "+"))
    out.append(("HELP SA-CBF vs SA-LB (expert)", "HELP", "expert", "", "mode", "SA-CBF", "SA-LB",
                st["expert_HELP_SA-CBF_vs_SA-LB"], "+"))
    for m, p in st["UND_all_VA_vs"].items():
        out.append((f"UND VA vs {m} (all)", "UND", "all", "", "mode", "VA", m, p, "+"))
    for m, p in st["UND_expert_p_vs_PT_or_VA"].items():
        for ref in ("PT", "VA"):
            out.append((f"UND {m} vs {ref} (expert)", "UND", "expert", "", "mode", m, ref, p, "-"))
    out.append(("UND SA-CBF vs SA-LB (expert)", "UND", "expert", "", "mode", "SA-CBF", "SA-LB", ns, ""))
    modes = pub["design"]["modes"]
    for i, a in enumerate(modes):
        for b in modes[i + 1:]:
            out.append((f"UND {b} vs {a} (naive)", "UND", "naive", "", "mode", b, a, ns, ""))
    for m in ("VA", "SA-LB", "SA-CBF"):
        out.append((f"WANT {m} vs PT (all)", "WANT", "all", "", "mode", m, "PT",
                    st["WANT_assisted_vs_PT_all"], "+"))
    out.append(("INT VA vs PT (all)", "INT", "all", "", "mode", "VA", "PT", "significant", "-"))
    return out


def _significant(p: object, alpha: float) -> bool:
    if isinstance(p, (int, float)):
        return float(p) < alpha
    s = str(p).strip().lower()
    return not s.startswith("not") and not s.startswith("did not") and (
        s.startswith("<") or s.startswith("significant"))


def _agrees(direction: str, sig_pub: bool, sig_ours: bool, est: float) -> tuple[bool, str]:
    """Same conclusion: significance and, for a directed claim, the sign of the estimate."""
    sign = "+" if est > 0 else "-" if est < 0 else "0"
    if direction == "not+":
        ok = not (sig_ours and sign == "+")
        return ok, "" if ok else "significant improvement where the paper reports none"
    if sig_pub != sig_ours:
        return False, ""
    if sig_pub and direction in ("+", "-") and sign != direction:
        return False, "significant in the opposite direction"
    return True, ""


def compare_tests(contrasts: pd.DataFrame, pub: dict | None = None, *, alpha: float,
                  small_sample: bool) -> pd.DataFrame:
    """Published claims next to our contrasts (see module doc): significance and direction.

    Parameters
    ----------
    contrasts : DataFrame
        :data:`~assistdlo.analysis.contrasts.CONTRAST_COLUMNS` rows.
    pub : dict, optional
        The published numbers (default :func:`~assistdlo.analysis.published.load_published`).
    alpha : float
        Significance level of a Holm p (``study.alpha``).
    small_sample : bool
        Use the small-sample Holm p where there is one (``analysis.small_sample``).
    """
    pub = pub or load_published()
    use_small = small_sample and "p_holm_small" in contrasts.columns
    rows = []
    for q, metric, sg, cell, factor, l1, l2, p_pub, direction in published_test_specs(pub):
        c = contrasts
        hit = c[(c["metric"] == metric) & (c["subgroup"] == sg) & (c["cell"] == cell)
                & (c["factor"] == factor)
                & (((c["A"] == l1) & (c["B"] == l2)) | ((c["A"] == l2) & (c["B"] == l1)))]
        sig = _significant(p_pub, alpha)
        base = {"quantity": q, "metric": metric, "subgroup": sg, "cell": cell, "factor": factor,
                "A": l1, "B": l2, "published_p": str(p_pub), "published_significant": sig,
                "claimed_direction": {"+": "A > B", "-": "A < B", "not+": "A not > B"}.get(direction, "")}
        if len(hit):
            r = hit.iloc[0]
            est = float(r["estimate"]) * (1.0 if r["A"] == l1 else -1.0)   # as A - B of the claim
            p_used = float(r["p_holm_small"] if use_small else r["p_holm"])
            ours = bool(p_used < alpha)
            same, why = _agrees(direction, sig, ours, est)
            note = why
            if str(r["method"]).startswith("Firth"):
                note = "; ".join(n for n in (note, "the data separate (a 0 % or 100 % level); a GEE "
                                             "there returns a huge coefficient with a tiny SE and "
                                             "a bogus small p, so we test with Firth") if n)
            if not np.isfinite(p_used):
                note = "; ".join(n for n in (note, str(r.get("note", "")) or "not estimable") if n)
            rows.append({**base, "estimate": est, "p_unc": r["p_unc"], "p_holm": r["p_holm"],
                         "p_holm_small": r.get("p_holm_small", np.nan), "stars": r["stars"],
                         "method": r["method"], "same_conclusion": same, "note": note})
        else:
            rows.append({**base, "estimate": np.nan, "p_unc": np.nan, "p_holm": np.nan,
                         "p_holm_small": np.nan, "stars": "", "method": "model not fitted",
                         "same_conclusion": False, "note": "no model for this family in these data"})
    return pd.DataFrame(rows)


def compare_descriptives(trials: pd.DataFrame, survey: pd.DataFrame | None,
                         tables: dict[str, pd.DataFrame], pub: dict | None = None) -> pd.DataFrame:
    """Every published descriptive number with ours (see module doc)."""
    pub = pub or load_published()
    items = pub["subjective_means_all"]["columns"]
    if survey is not None and not all(c in survey.columns for c in (*items, "R-EXP")):
        survey = None                 # a questionnaire without the paper's items: compare trials only
    exact = check_targets(trials, survey, pub)
    out = exact.rename(columns={"target": "quantity"}).drop(columns="stat")
    out["note"] = "exact reconstruction target"
    extra = []
    sbm = tables["success_by_mode"]

    def rate(sg: str, mode: str) -> float:
        r = sbm[(sbm["subgroup"] == sg) & (sbm["mode"] == mode)]
        return float(r["rate_pct"].iloc[0]) if len(r) else np.nan

    def first(v: pd.Series) -> float:
        return float(v.iloc[0]) if len(v) else np.nan

    for m in pub["design"]["modes"]:
        extra.append((f"success rate % {m} all", pub["success_by_mode_all"][m]["rate_pct"],
                      rate("all", m), 2, ""))
    for m, v in pub["naive"]["success_rate_pct"].items():
        extra.append((f"success rate % {m} naive", v, rate("naive", m), 2, ""))
    for m, v in pub["expert"]["success_rate_pct"].items():
        extra.append((f"success rate % {m} expert", v, rate("expert", m), 1, ""))
    sbr = tables["success_by_rope"]
    for rope, rec in pub["by_rope_all"].items():
        if isinstance(rec, dict):
            v = sbr[(sbr["subgroup"] == "all") & (sbr["rope"] == rope)]["rate_pct"]
            extra.append((f"success rate % {rope} all", rec["success_rate_pct"], first(v), 2, ""))
    tbm = tables["tct_by_mode"]
    for (sg, m) in sorted(KEPT_INCONSISTENT):
        rec = pub[sg]["tct_mean"][m]
        v = tbm[(tbm["subgroup"] == sg) & (tbm["mode"] == m)]["n"]
        extra.append((f"tct n {m} {sg}", rec["n"], first(v), 0,
                      "contradicts the published success rate; the reconstruction keeps the rate"))
    if survey is not None and "subjective_by_mode" in tables:
        sub = tables["subjective_by_mode"]
        for m, v in pub["subjective_tests"]["UND_expert_means"].items():
            r = sub[(sub["subgroup"] == "expert") & (sub["mode"] == m) & (sub["item"] == "UND")]
            extra.append((f"UND mean {m} expert", v, first(r["mean"]), 2,
                          "40 integer answers: reachable means are k/40"))
    sc = tables["success_cells"]
    green = sc[(sc["subgroup"] == "all") & (sc["rope"] == "Green")]["rate_pct"]
    extra.append(("Green min success rate % over modes (> printed)",
                  pub["rope_mode_cells"]["Green_all_success_pct_min"],
                  float(green.min()) if len(green) else np.nan, -1, "the paper says > 83 %: agrees when above"))
    for m in pub["design"]["modes"]:       # "experts above 80% in all modes except SA-LB"
        if m != "SA-LB":
            extra.append((f"expert success rate % {m} (> 80)", 80.0, rate("expert", m), -1,
                          "the paper says above 80 % in all modes but SA-LB"))
    rows = []
    for q, p, r, dec, note in extra:
        if not np.isfinite(r):
            ok, note = False, "not in these data"
        elif dec == -1:
            ok = r > p
        elif dec == 0:
            ok = abs(r - p) < 1e-9
        else:
            ok = abs(r - p) <= 0.5 * 10.0 ** (-dec) + 1e-9
        rows.append({"quantity": q, "published": p, "reproduced": r, "decimals": max(dec, 0),
                     "agrees": ok, "note": note})
    return pd.concat([out, pd.DataFrame(rows)], ignore_index=True)
