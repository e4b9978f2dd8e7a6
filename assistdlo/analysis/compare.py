"""Published versus reproduced: every number the paper prints next to ours.

Two tidy tables:

- ``published_descriptives``: ``quantity, published, reproduced, decimals, agrees, note``.
  ``agrees`` means within half a unit of the printed last digit (counts: equal).
- ``published_tests``: ``quantity, metric, subgroup, cell, factor, A, B, published_p,
  published_significant, p_unc, p_holm, stars, method, same_conclusion``. A
  published "<0.001" or "p < 0.01" counts as significant; "not significant" as
  not. ``same_conclusion``: our Holm-adjusted p is below ``params.study.alpha``
  exactly when the paper's result is significant.

Model p-values are not expected to match: the bundled data is a reconstruction
that reproduces the paper's descriptive aggregates, not its trials.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from assistdlo.analysis.published import KEPT_INCONSISTENT, load_published
from assistdlo.analysis.reconstruct import check_targets
from assistdlo.params import Params

__all__ = ["compare_descriptives", "compare_tests", "published_test_specs"]


def published_test_specs(pub: dict) -> list[tuple]:
    """(quantity, metric, subgroup, cell, factor, level 1, level 2, published p) for each test."""
    st, rl, rc = pub["subjective_tests"], pub["rope_likert"], pub["rope_mode_cells"]
    ns = "not significant"
    out = [("success SA-CBF vs PT (all)", "success", "all", "", "mode", "SA-CBF", "PT",
            pub["success_by_mode_all"]["p_SA-CBF_vs_PT"])]
    for m, p in pub["tct_by_mode_all_successful"]["p_vs_PT"].items():
        out.append((f"TCT {m} vs PT (all)", "tct", "all", "", "mode", m, "PT", p))
    for a, b in (("SA-LB", "VA"), ("SA-CBF", "VA"), ("SA-CBF", "SA-LB")):
        out.append((f"TCT {a} vs {b} (all)", "tct", "all", "", "mode", a, b, ns))
    for m, p in pub["naive"]["p_success_SA-CBF_vs"].items():
        out.append((f"success SA-CBF vs {m} (naive)", "success", "naive", "", "mode", "SA-CBF", m, p))
    for m, rec in pub["naive"]["tct_mean"].items():
        if "p_vs_PT" in rec:
            out.append((f"TCT {m} vs PT (naive)", "tct", "naive", "", "mode", m, "PT", rec["p_vs_PT"]))
    out.append(("TCT SA-CBF vs PT (expert)", "tct", "expert", "", "mode", "SA-CBF", "PT", ns))
    out.append(("TCT Blue vs Green (all)", "tct", "all", "", "rope", "Blue", "Green",
                pub["by_rope_all"]["p_tct_Blue_vs_Green"]))
    out.append(("success Blue vs Green (all)", "success", "all", "", "rope", "Blue", "Green", ns))
    out.append(("TCT Red: SA-CBF vs PT (all)", "tct", "all", "Red", "mode", "SA-CBF", "PT",
                rc["Red_tct_all"]["p"]))
    out.append(("success Orange: SA-CBF vs PT (naive)", "success", "naive", "Orange", "mode", "SA-CBF",
                "PT", rc["Orange_naive_success_pct"]["p_SA-CBF_vs_PT"]))
    out.append(("TCT Blue: VA vs PT (naive)", "tct", "naive", "Blue", "mode", "VA", "PT",
                rc["Blue_naive_tct"]["p"]))
    out.append(("R-EXP Orange vs Green (all)", "R-EXP", "all", "", "rope", "Orange", "Green",
                rl["R-EXP_all_mean"]["p_Orange_vs_Green"]))
    for r, p in rl["R-EXP_expert_lower_than_Green_p"].items():
        out.append((f"R-EXP {r} vs Green (expert)", "R-EXP", "expert", "", "rope", r, "Green", p))
    for a in ("Orange", "Blue"):
        for b in ("Green", "Red"):
            out.append((f"R-PROP {a} vs {b} (all)", "R-PROP", "all", "", "rope", a, b, "<0.01"))
    for sg, p in st["PD_SA-CBF_vs_PT"].items():
        out.append((f"PD SA-CBF vs PT ({sg})", "PD", sg, "", "mode", "SA-CBF", "PT", p))
    for item in ("EF", "PS"):
        out.append((f"{item} SA-LB vs VA (expert)", item, "expert", "", "mode", "SA-LB", "VA",
                    st["expert_EF_PS_SA-LB_vs_VA"]))
    out.append(("CTRL SA-CBF vs PT (expert)", "CTRL", "expert", "", "mode", "SA-CBF", "PT",
                st["expert_CTRL_SA-CBF_vs_PT"]))
    for item in ("HELP", "SAVE"):
        out.append((f"{item} SA-CBF vs PT (all)", item, "all", "", "mode", "SA-CBF", "PT",
                    st["HELP_SAVE_SA-CBF_vs_PT_all"]))
    out.append(("HELP SA-CBF vs SA-LB (expert)", "HELP", "expert", "", "mode", "SA-CBF", "SA-LB",
                st["expert_HELP_SA-CBF_vs_SA-LB"]))
    for m, p in st["UND_all_VA_vs"].items():
        out.append((f"UND VA vs {m} (all)", "UND", "all", "", "mode", "VA", m, p))
    for m, p in st["UND_expert_p_vs_PT_or_VA"].items():
        for ref in ("PT", "VA"):
            out.append((f"UND {m} vs {ref} (expert)", "UND", "expert", "", "mode", m, ref, p))
    out.append(("UND SA-CBF vs SA-LB (expert)", "UND", "expert", "", "mode", "SA-CBF", "SA-LB", ns))
    modes = pub["design"]["modes"]
    for i, a in enumerate(modes):
        for b in modes[i + 1:]:
            out.append((f"UND {b} vs {a} (naive)", "UND", "naive", "", "mode", b, a, ns))
    for m in ("VA", "SA-LB", "SA-CBF"):
        out.append((f"WANT {m} vs PT (all)", "WANT", "all", "", "mode", m, "PT",
                    st["WANT_assisted_vs_PT_all"]))
    out.append(("INT VA vs PT (all)", "INT", "all", "", "mode", "VA", "PT", "significant"))
    return out


def _significant(p: object, alpha: float) -> bool:
    if isinstance(p, (int, float)):
        return float(p) < alpha
    s = str(p).strip().lower()
    return not s.startswith("not") and (s.startswith("<") or s.startswith("significant"))


def compare_tests(contrasts: pd.DataFrame, params: Params, pub: dict | None = None) -> pd.DataFrame:
    """Published p-values next to our contrast p-values (see module doc)."""
    pub = pub or load_published()
    alpha = params.study.alpha
    rows = []
    for q, metric, sg, cell, factor, l1, l2, p_pub in published_test_specs(pub):
        c = contrasts
        hit = c[(c["metric"] == metric) & (c["subgroup"] == sg) & (c["cell"] == cell)
                & (c["factor"] == factor)
                & (((c["A"] == l1) & (c["B"] == l2)) | ((c["A"] == l2) & (c["B"] == l1)))]
        sig = _significant(p_pub, alpha)
        if len(hit):
            r = hit.iloc[0]
            ours = bool(r["p_holm"] < alpha)
            note = ""
            if r["method"].startswith("Firth"):
                note = ("the data separate (a 0 % or 100 % level); a GEE there returns a huge "
                        "coefficient with a tiny SE and a bogus small p, so we test with Firth")
            rows.append({"quantity": q, "metric": metric, "subgroup": sg, "cell": cell,
                         "factor": factor, "A": r["A"], "B": r["B"], "published_p": str(p_pub),
                         "published_significant": sig, "estimate": r["estimate"],
                         "p_unc": r["p_unc"], "p_holm": r["p_holm"], "stars": r["stars"],
                         "method": r["method"], "same_conclusion": ours == sig, "note": note})
        else:
            rows.append({"quantity": q, "metric": metric, "subgroup": sg, "cell": cell,
                         "factor": factor, "A": l1, "B": l2, "published_p": str(p_pub),
                         "published_significant": sig, "estimate": np.nan, "p_unc": np.nan,
                         "p_holm": np.nan, "stars": "", "method": "model not fitted",
                         "same_conclusion": False, "note": "no model for this family"})
    return pd.DataFrame(rows)


def compare_descriptives(trials: pd.DataFrame, survey: pd.DataFrame | None,
                         tables: dict[str, pd.DataFrame], pub: dict | None = None) -> pd.DataFrame:
    """Every published descriptive number with ours (see module doc)."""
    pub = pub or load_published()
    exact = check_targets(trials, survey, pub)
    out = exact.rename(columns={"target": "quantity"}).drop(columns="stat")
    out["note"] = "exact reconstruction target"
    extra = []
    sbm = tables["success_by_mode"]

    def rate(sg: str, mode: str) -> float:
        r = sbm[(sbm["subgroup"] == sg) & (sbm["mode"] == mode)]
        return float(r["rate_pct"].iloc[0]) if len(r) else np.nan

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
            extra.append((f"success rate % {rope} all", rec["success_rate_pct"], float(v.iloc[0]), 2, ""))
    tbm = tables["tct_by_mode"]
    for (sg, m) in sorted(KEPT_INCONSISTENT):
        rec = pub[sg]["tct_mean"][m]
        v = tbm[(tbm["subgroup"] == sg) & (tbm["mode"] == m)]["n"]
        extra.append((f"tct n {m} {sg}", rec["n"], float(v.iloc[0]), 0,
                      "contradicts the published success rate; the reconstruction keeps the rate"))
    if survey is not None and "subjective_by_mode" in tables:
        sub = tables["subjective_by_mode"]
        for m, v in pub["subjective_tests"]["UND_expert_means"].items():
            r = sub[(sub["subgroup"] == "expert") & (sub["mode"] == m) & (sub["item"] == "UND")]
            extra.append((f"UND mean {m} expert", v, float(r["mean"].iloc[0]), 2,
                          "40 integer answers: reachable means are k/40"))
    sc = tables["success_cells"]
    green = sc[(sc["subgroup"] == "all") & (sc["rope"] == "Green")]["rate_pct"]
    extra.append(("Green min success rate % over modes (> printed)",
                  pub["rope_mode_cells"]["Green_all_success_pct_min"], float(green.min()), -1,
                  "the paper says > 83 %: agrees when above"))
    rows = []
    for q, p, r, dec, note in extra:
        if dec == -1:
            ok = r > p
        elif dec == 0:
            ok = abs(r - p) < 1e-9
        else:
            ok = abs(r - p) <= 0.5 * 10.0 ** (-dec) + 1e-9
        rows.append({"quantity": q, "published": p, "reproduced": r, "decimals": max(dec, 0),
                     "agrees": ok, "note": note})
    return pd.concat([out, pd.DataFrame(rows)], ignore_index=True)
