"""Cross-check our GEE and mixed models against R's reference implementations (geepack, lme4).

Conventions aligned (see assistdlo.analysis.models):
- GEE: geepack's moment estimators of the scale and the exchangeable correlation
  divide by N and by the number of pairs (no ddof); statsmodels' default removes
  the number of coefficients. We fit with ``ddof_scale = params.analysis.gee_ddof_scale
  = 0``. The binomial scale itself is 1 in both for the sandwich (it cancels).
  Only the robust ("san.se") covariance is compared: geepack has no Mancl-DeRouen
  bias-reduced covariance.
- LMM: lme4's ``vcov`` is (X' V^-1 X)^-1 at the REML variance estimates; statsmodels'
  ``cov_params()`` inverts the joint Hessian. We report the former.
Coefficients are compared relative to max(|coef|, SE) so a coefficient that is
exactly 0 in the data (e.g. a balanced rope effect) does not make the ratio 0/0.
"""

from __future__ import annotations

import os
import shutil
import subprocess

import numpy as np
import pandas as pd
import pytest

from assistdlo.analysis.models import fit_lmm, fit_success
from assistdlo.analysis.params import AnalysisParams, StudyParams
from assistdlo.analysis.pipeline import BUNDLED_SURVEY, BUNDLED_TRIALS, load_study
from assistdlo.analysis.schema import SURVEY_ITEMS
from assistdlo.analysis.study import merge_survey

pytestmark = [pytest.mark.r, pytest.mark.slow]
STUDY, ANALYSIS = StudyParams(), AnalysisParams()

R_SCRIPT = r"""
args <- commandArgs(trailingOnly = TRUE)
suppressPackageStartupMessages({library(geepack); library(lme4)})
tr <- read.csv(args[1], stringsAsFactors = FALSE)
sv <- read.csv(args[2], stringsAsFactors = FALSE, check.names = FALSE)
tr$mode <- factor(tr$mode, levels = c("PT", "VA", "SA-LB", "SA-CBF"))
tr$rope <- factor(tr$rope, levels = c("Green", "Blue", "Red", "Orange"))
tr$success <- as.integer(tr$success == "True")
tr <- tr[order(tr$participant, tr$order), ]          # geeglm needs contiguous clusters
tr$pid <- as.integer(factor(tr$participant))
out <- data.frame()
add <- function(model, est, se) {
  out <<- rbind(out, data.frame(model = model, term = names(est), estimate = unname(est),
                                se = unname(se)))
}
for (sg in c("all", "naive", "expert")) {
  d <- if (sg == "all") tr else tr[tr$expertise == sg, ]
  g <- geeglm(success ~ mode + rope, id = pid, data = d, family = binomial,
              corstr = "exchangeable", std.err = "san.se")
  add(paste0("gee_", sg), coef(g), sqrt(diag(g$geese$vbeta)))
  ok <- d[d$success == 1, ]
  m <- lmer(completion_time_s ~ mode + rope + (1 | participant), data = ok, REML = TRUE)
  add(paste0("lmm_tct_", sg), fixef(m), sqrt(diag(as.matrix(vcov(m)))))
}
mg <- merge(tr, sv, by = c("participant", "mode", "rope"))
for (item in strsplit(args[4], ",")[[1]]) {
  mg$y <- mg[[item]]
  m <- lmer(y ~ mode + rope + (1 | participant), data = mg, REML = TRUE)
  add(paste0("lmm_", item, "_all"), fixef(m), sqrt(diag(as.matrix(vcov(m)))))
}
write.csv(out, args[3], row.names = FALSE)
"""


def _require_r() -> str:
    exe = shutil.which("Rscript")
    why = "R with geepack and lme4 (Debian r-base-core r-cran-geepack r-cran-lme4)"
    if exe is None:
        if os.environ.get("ASSISTDLO_REQUIRE_R"):
            pytest.fail(f"Rscript is required here (ASSISTDLO_REQUIRE_R is set): {why}")
        pytest.skip(f"Rscript not installed: {why}")
    probe = subprocess.run([exe, "-e", "library(geepack); library(lme4)"], capture_output=True,
                           text=True, timeout=120)
    if probe.returncode != 0:
        if os.environ.get("ASSISTDLO_REQUIRE_R"):
            pytest.fail(f"R packages missing (ASSISTDLO_REQUIRE_R is set): {probe.stderr[-500:]}")
        pytest.skip(f"R packages geepack/lme4 missing: {why}")
    return exe


@pytest.fixture(scope="module")
def r_fits(tmp_path_factory) -> pd.DataFrame:
    exe = _require_r()
    d = tmp_path_factory.mktemp("r")
    (d / "fit.R").write_text(R_SCRIPT)
    out = d / "out.csv"
    proc = subprocess.run([exe, str(d / "fit.R"), str(BUNDLED_TRIALS), str(BUNDLED_SURVEY), str(out),
                           ",".join(SURVEY_ITEMS)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return pd.read_csv(out)


def _r_term(name: str) -> str:
    """Our column names -> R's: 'Intercept' -> '(Intercept)', 'mode[VA]' -> 'modeVA'."""
    return "(Intercept)" if name == "Intercept" else name.replace("[", "").replace("]", "")


def _compare(fit, r: pd.DataFrame, key: str, cov: str) -> None:
    rr = r[r["model"] == key].set_index("term")
    assert len(rr) == len(fit.names), key
    est_r = rr.loc[[_r_term(n) for n in fit.names], "estimate"].to_numpy()
    se_r = rr.loc[[_r_term(n) for n in fit.names], "se"].to_numpy()
    se = np.sqrt(np.diag(fit.covs[cov]))
    np.testing.assert_array_less(np.abs(fit.beta - est_r) / np.maximum(np.abs(est_r), se_r), 1e-4)
    np.testing.assert_array_less(np.abs(se - se_r) / se_r, 1e-4)


@pytest.fixture(scope="module")
def study():
    return load_study()


@pytest.mark.parametrize("subgroup", ["all", "naive", "expert"])
def test_gee_matches_geepack(r_fits, study, subgroup):
    trials, _ = study
    d = trials if subgroup == "all" else trials[trials["expertise"] == subgroup]
    fit = fit_success(d, STUDY, ANALYSIS, subgroup=subgroup)
    assert fit.kind == "GEE"
    _compare(fit, r_fits, f"gee_{subgroup}", "robust")


@pytest.mark.parametrize("subgroup", ["all", "naive", "expert"])
def test_tct_lmm_matches_lmer(r_fits, study, subgroup):
    trials, _ = study
    d = trials if subgroup == "all" else trials[trials["expertise"] == subgroup]
    fit = fit_lmm(d[d["success"]], "completion_time_s", STUDY, ANALYSIS, subgroup=subgroup)
    _compare(fit, r_fits, f"lmm_tct_{subgroup}", "model")


def test_questionnaire_lmms_match_lmer(r_fits, study):
    merged = merge_survey(*study)
    for item in SURVEY_ITEMS:
        _compare(fit_lmm(merged, item, STUDY, ANALYSIS), r_fits, f"lmm_{item}_all", "model")
