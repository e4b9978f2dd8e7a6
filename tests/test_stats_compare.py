"""The paper comparison: direction as well as significance, every claim, opt-in; disk errors."""

from __future__ import annotations

import errno

import numpy as np
import pandas as pd
import pytest

from assistdlo.analysis import pipeline
from assistdlo.analysis.cli import main
from assistdlo.analysis.compare import compare_tests, published_test_specs
from assistdlo.analysis.contrasts import CONTRAST_COLUMNS
from assistdlo.analysis.params import AnalysisParams, StudyParams
from assistdlo.analysis.pipeline import BUNDLED_TRIALS
from assistdlo.analysis.published import load_published

PUB = load_published()


def _contrast(metric, sg, cell, factor, a, b, est, p_holm) -> dict:
    row = dict.fromkeys(CONTRAST_COLUMNS, np.nan)
    row.update(metric=metric, subgroup=sg, cell=cell, factor=factor, A=a, B=b, estimate=est,
               p_unc=p_holm, p_holm=p_holm, p_holm_small=p_holm, stars="*", method="LMM Wald (REML)",
               note="")
    return row


def test_opposite_direction_is_not_the_same_conclusion():
    """Issue 13: INT VA-PT significant the other way round was reported as 'same conclusion'."""
    c = pd.DataFrame([_contrast("INT", "all", "", "mode", "VA", "PT", +0.5, 0.01),
                      _contrast("tct", "all", "", "mode", "VA", "PT", -20.0, 0.001),
                      _contrast("tct", "expert", "", "mode", "SA-LB", "PT", -29.5, 0.009),
                      _contrast("success", "all", "Blue", "mode", "SA-CBF", "PT", -0.4, 0.02)])
    t = compare_tests(c, PUB, alpha=StudyParams().alpha,
                      small_sample=AnalysisParams().small_sample).set_index("quantity")
    assert not t.loc["INT VA vs PT (all)", "same_conclusion"]
    assert t.loc["INT VA vs PT (all)", "note"] == "significant in the opposite direction"
    assert t.loc["TCT VA vs PT (all)", "same_conclusion"]
    # "no significant expert TCT differences": a significant one contradicts the paper
    assert not t.loc["TCT SA-LB vs PT (expert)", "same_conclusion"]
    # "action assistance did not improve Blue": a significant *drop* agrees, a rise would not
    assert t.loc["success Blue: SA-CBF vs PT (all)", "same_conclusion"]
    assert not t.loc["TCT SA-CBF vs PT (all)", "same_conclusion"]      # not in these contrasts


def test_every_qualitative_claim_is_listed():
    q = [s[0] for s in published_test_specs(PUB)]
    assert len(q) == len(set(q))
    for claim in ("TCT VA vs PT (expert)", "TCT SA-LB vs PT (expert)", "TCT SA-CBF vs PT (expert)",
                  "success Red vs Blue (all)", "success Blue: SA-LB vs PT (all)", "INT VA vs PT (all)",
                  "UND SA-CBF vs SA-LB (expert)", "R-PROP Blue vs Red (all)"):
        assert claim in q, claim
    assert all(s[8] in ("+", "-", "", "not+") for s in published_test_specs(PUB))


def test_compare_paper_refuses_another_design(tmp_path, capsys):
    df = pd.read_csv(BUNDLED_TRIALS)
    df["mode"] = df["mode"].replace({"PT": "manual"})
    f = tmp_path / "t.csv"
    df.to_csv(f, index=False)
    assert main(["--trials", str(f), "--compare-paper", "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "--compare-paper needs data of the paper's design: column 'mode' has ['manual']" in err
    assert not (tmp_path / "r").exists()


def test_full_disk_leaves_no_partial_report(tmp_path, capsys, monkeypatch):
    df = pd.read_csv(BUNDLED_TRIALS)
    f = tmp_path / "t.csv"
    df[df["participant"].isin(["P01", "P02", "P13", "P14"])].to_csv(f, index=False)

    def full(*_a, **_k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(pipeline, "render_html", full)
    assert main(["--trials", str(f), "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "no space left on device" in err and "the partial output was removed" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.csv"]


@pytest.mark.parametrize("bad", ["file"])
def test_out_that_is_a_file(tmp_path, capsys, bad):
    (tmp_path / bad).write_text("x")
    f = tmp_path / "t.csv"
    pd.read_csv(BUNDLED_TRIALS).head(32).to_csv(f, index=False)
    assert main(["--trials", str(f), "--out", str(tmp_path / bad)]) == 2
    assert "is an existing file" in capsys.readouterr().err
