"""A study of our own design through ``assistdlo-stats``, checked against R (geepack, lme4).

Design (not the paper's): 3 conditions ``manual, haptic, auto``, 2 objects ``cable, hose``,
2 groups ``novice, pro`` of 8 participants, 3 repeats per participant x cell, with a
planted condition x group interaction (``haptic`` helps novices, not pros), and a
questionnaire of two items named in a design file. Checked to 1e-4 against R: GEE and
LMM coefficients (main and interaction models), the interaction Wald chi-square and its
p (``tables.json`` ``interaction``), and the Holm-adjusted contrast p-values (asymptotic
and, for the LMM, t on clusters - 1 df). No output may mention the paper.
"""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pandas as pd
import pytest

from assistdlo.analysis.cli import main
from assistdlo.errors import ConfigError
from tests.test_stats_r import _r_term, _require_r

pytestmark = [pytest.mark.r, pytest.mark.slow]

CONDITIONS = ("manual", "haptic", "auto")
OBJECTS = ("cable", "hose")
GROUPS = ("novice", "pro")
DESIGN = """
name = "Cable routing pilot"
conditions = ["manual", "haptic", "auto"]
objects = ["cable", "hose"]
groups = ["novice", "pro"]
time_limit_s = 120.0
[items]
effort = { scale = [0, 10], lower_is_better = true }
trust = { scale = [1, 7], lower_is_better = false }
"""
PARAMS = '[analysis]\ngee_stars_cov = "robust"\n'   # geepack has only the robust sandwich

R_SCRIPT = r"""
args <- commandArgs(trailingOnly = TRUE)
suppressPackageStartupMessages({library(geepack); library(lme4)})
tr <- read.csv(args[1], stringsAsFactors = FALSE)
tr$mode <- factor(tr$mode, levels = c("manual", "haptic", "auto"))
tr$rope <- factor(tr$rope, levels = c("cable", "hose"))
tr$expertise <- factor(tr$expertise, levels = c("novice", "pro"))
tr$success <- as.integer(tr$success == "True")
tr <- tr[order(tr$participant, tr$order), ]
tr$pid <- as.integer(factor(tr$participant))
G <- length(unique(tr$pid))
coefs <- data.frame(); inter <- data.frame(); holm <- data.frame()
addc <- function(model, est) coefs <<- rbind(coefs, data.frame(model = model, term = names(est),
                                                                 estimate = unname(est)))
pairs <- function(model, b, V, metric) {
  lv <- c("manual", "haptic", "auto"); rows <- data.frame()
  for (i in 1:2) for (j in (i + 1):3) {
    k <- setNames(rep(0, length(b)), names(b))
    if (lv[j] != "manual") k[paste0("mode", lv[j])] <- 1
    if (lv[i] != "manual") k[paste0("mode", lv[i])] <- -1
    z <- sum(k * b) / sqrt(drop(t(k) %*% V %*% k))
    rows <- rbind(rows, data.frame(A = lv[j], B = lv[i], p = 2 * pnorm(-abs(z)),
                                   p_t = 2 * pt(-abs(z), G - 1)))
  }
  rows$p_holm <- p.adjust(rows$p, "holm"); rows$p_holm_t <- p.adjust(rows$p_t, "holm")
  rows$model <- model; holm <<- rbind(holm, rows)
}
wald <- function(model, b, V) {
  idx <- grep(":", names(b)); w <- drop(t(b[idx]) %*% solve(V[idx, idx]) %*% b[idx])
  inter <<- rbind(inter, data.frame(model = model, chisq = w, df = length(idx),
                                    p = pchisq(w, length(idx), lower.tail = FALSE)))
}
g <- geeglm(success ~ mode + rope, id = pid, data = tr, family = binomial, corstr = "exchangeable")
addc("gee_main", coef(g)); pairs("gee_main", coef(g), g$geese$vbeta, "success")
gi <- geeglm(success ~ mode * expertise + rope, id = pid, data = tr, family = binomial,
             corstr = "exchangeable")
addc("gee_inter", coef(gi)); wald("gee_inter", coef(gi), gi$geese$vbeta)
a <- anova(gi); inter <- rbind(inter, data.frame(model = "gee_inter_anova", chisq = a[nrow(a), "X2"],
                                                  df = a[nrow(a), "Df"], p = a[nrow(a), "P(>|Chi|)"]))
ok <- tr[tr$success == 1, ]
m <- lmer(completion_time_s ~ mode + rope + (1 | participant), data = ok, REML = TRUE)
addc("lmm_main", fixef(m)); pairs("lmm_main", fixef(m), as.matrix(vcov(m)), "tct")
mi <- lmer(completion_time_s ~ mode * expertise + rope + (1 | participant), data = ok, REML = TRUE)
addc("lmm_inter", fixef(mi)); wald("lmm_inter", fixef(mi), as.matrix(vcov(mi)))
write.csv(coefs, args[2], row.names = FALSE)
write.csv(inter, args[3], row.names = FALSE)
write.csv(holm, args[4], row.names = FALSE)
"""


def make_study(seed: int = 7) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Seeded trials and answers of the module doc's design (true effects below)."""
    rng = np.random.default_rng(seed)
    logit = {"manual": 0.3, "haptic": 0.9, "auto": 0.6}
    time_s = {"manual": 70.0, "haptic": 58.0, "auto": 62.0}
    rows, answers = [], []
    for p in range(16):
        group = GROUPS[p // 8]
        pid, ability, speed = f"S{p + 1:02d}", rng.normal(0, 0.5), rng.normal(0, 6)
        order = 0
        for cond in CONDITIONS:
            for obj in OBJECTS:
                for _rep in range(3):
                    order += 1
                    # planted interaction: haptic helps novices only (success and time)
                    bonus = -0.8 if (group == "pro" and cond == "haptic") else 0.0
                    eta = logit[cond] + bonus + (0.4 if group == "pro" else 0) - 0.3 * (obj == "hose") + ability
                    ok = bool(rng.random() < 1 / (1 + np.exp(-eta)))
                    t = time_s[cond] + (12.0 if group == "pro" and cond == "haptic" else 0.0) \
                        + 8.0 * (obj == "hose") - 6.0 * (group == "pro") + speed + rng.normal(0, 9)
                    rows.append({"participant": pid, "expertise": group, "mode": cond, "rope": obj,
                                 "order": order, "trial": _rep + 1, "success": ok,
                                 "completion_time_s": round(float(np.clip(t, 5, 119)), 3) if ok else 120.0,
                                 "safety_stops": 0})
                answers.append({"participant": pid, "mode": cond, "rope": obj,
                                "effort": int(np.clip(round(5 - (cond != "manual") + rng.normal(0, 1.5)), 0, 10)),
                                "trust": int(np.clip(round(4 + (cond == "auto") + rng.normal(0, 1.2)), 1, 7))})
    return pd.DataFrame(rows), pd.DataFrame(answers)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    exe = _require_r()
    d = tmp_path_factory.mktemp("design")
    trials, survey = make_study()
    trials.to_csv(d / "trials.csv", index=False)
    survey.to_csv(d / "survey.csv", index=False)
    (d / "design.toml").write_text(DESIGN)
    (d / "params.toml").write_text(PARAMS)
    rc = main(["--trials", str(d / "trials.csv"), "--survey", str(d / "survey.csv"), "--design",
               str(d / "design.toml"), "--params", str(d / "params.toml"), "--out", str(d / "out")])
    assert rc == 0
    (d / "fit.R").write_text(R_SCRIPT)
    outs = [d / f"r_{n}.csv" for n in ("coef", "inter", "holm")]
    proc = subprocess.run([exe, str(d / "fit.R"), str(d / "trials.csv"), *map(str, outs)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    doc = json.loads((d / "out" / "tables.json").read_text())
    return d / "out", doc, [pd.read_csv(p) for p in outs]


def _ours(doc: dict, metric: str, terms: str) -> pd.DataFrame:
    c = pd.DataFrame(doc["tables"]["coefficients"])
    return c[(c["metric"] == metric) & (c["subgroup"] == "all") & (c["cell"] == "") & (c["terms"] == terms)]


@pytest.mark.parametrize(("metric", "terms", "key"), [
    ("success", "mode + rope", "gee_main"), ("success", "mode + expertise + mode x expertise + rope", "gee_inter"),
    ("tct", "mode + rope", "lmm_main"), ("tct", "mode + expertise + mode x expertise + rope", "lmm_inter")])
def test_coefficients_match_r(run, metric, terms, key):
    _, doc, (rc, _, _) = run
    ours = _ours(doc, metric, terms)
    r = rc[rc["model"] == key]
    assert len(ours) == len(r) > 0
    # R names interaction columns "modehaptic:expertisepro"; ours "mode[haptic]:expertise[pro]"
    est_r = r.set_index("term")["estimate"]
    for name, est in zip(ours["term"], ours["estimate"], strict=True):
        ref = est_r[":".join(_r_term(p) for p in name.split(":"))]
        assert abs(est - ref) <= 1e-4 * max(1.0, abs(ref)), (key, name, est, ref)


def test_interaction_wald_matches_r(run):
    _, doc, (_, ri, _) = run
    r = ri.set_index("model")
    gee, lmm = doc["interaction"]["success"]["GEE"], doc["interaction"]["tct"]["LMM"]
    assert gee["df"] == lmm["df"] == 2
    for ours, key in ((gee, "gee_inter"), (gee, "gee_inter_anova"), (lmm, "lmm_inter")):
        assert abs(ours["chisq"] - r.loc[key, "chisq"]) <= 1e-4 * max(1.0, r.loc[key, "chisq"]), key
        assert abs(ours["p"] - r.loc[key, "p"]) <= 1e-4, key
    # the small-sample version is there too, on clusters - 1 = 15 denominator df
    assert gee["df_denom"] == lmm["df_denom"] == 15 and 0 < gee["p_small_sample"] <= 1
    assert lmm["p"] < 0.05, "the planted interaction in completion time is detected"


def test_holm_p_values_match_r(run):
    _, doc, (_, _, rh) = run
    c = pd.DataFrame(doc["tables"]["contrasts"])
    for metric, key in (("success", "gee_main"), ("tct", "lmm_main")):
        fam = c[(c["metric"] == metric) & (c["subgroup"] == "all") & (c["cell"] == "") & (c["factor"] == "mode")]
        ref = rh[rh["model"] == key].set_index(["A", "B"])
        assert len(fam) == len(ref) == 3
        for row in fam.itertuples(index=False):
            assert abs(row.p_holm - ref.loc[(row.A, row.B), "p_holm"]) <= 1e-4, (key, row.A, row.B)
            if metric == "tct":
                assert abs(row.p_holm_small - ref.loc[(row.A, row.B), "p_holm_t"]) <= 1e-4


def test_nothing_mentions_the_paper(run):
    out, doc, _ = run
    assert "compared_with_paper" not in doc["meta"]
    assert not {"published_tests", "published_descriptives", "discrepancies"} & set(doc["tables"])
    for path in out.rglob("*"):
        if path.suffix in (".md", ".html", ".tex", ".csv", ".json"):
            text = path.read_text().lower()
            for word in ("paper", "published", "assistdlo", "reconstruct", "sa-cbf", "naive"):
                assert word not in text, (path.name, word)
    md = (out / "report.md").read_text()
    assert "haptic" in md and "novice" in md and "Condition x group interaction" in md


def test_subgroups_matching_no_group_are_named(tmp_path):
    """A design's ``subgroups`` that match no group of the data are not dropped silently."""
    from assistdlo.analysis.design import infer_design, load_design

    trials = pd.DataFrame({"mode": ["a", "b"], "rope": ["x", "x"], "expertise": ["g1", "g2"]})
    (tmp_path / "d.toml").write_text('subgroups = ["x", "g2"]\n')   # no groups: nothing to check here
    d = infer_design(trials, given=load_design(tmp_path / "d.toml"))
    assert d.notes == ("subgroups ['x'] of the design match no group of the data (['g1', 'g2']) "
                       "and are not analysed",)
    assert d.analysed_subgroups() == ("all", "g2")
    (tmp_path / "e.toml").write_text('groups = ["g1", "g2"]\nsubgroups = ["x"]\n')
    with pytest.raises(ConfigError, match=r"subgroups \['x'\] are not among the groups \['g1', 'g2'\]"):
        load_design(tmp_path / "e.toml")


def test_apply_design(tmp_path):
    from assistdlo.analysis.design import apply_design
    from assistdlo.analysis.params import StudyParams

    (tmp_path / "d.toml").write_text('conditions = ["manual", "SA-CBF"]\ntime_limit_s = 100\n')
    s = apply_design(StudyParams(), tmp_path / "d.toml")
    assert s.time_limit_s == 100.0 and s.modes[:2] == ("manual", "SA-CBF")
    assert "PT" in s.modes and s.modes.count("SA-CBF") == 1 and s.ropes == StudyParams().ropes
    assert apply_design(StudyParams(), None) == StudyParams()
