"""``assistdlo-stats`` and the demo step write every output of the report."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from assistdlo.analysis.cli import demo, main
from assistdlo.analysis.design import paper_design_path
from assistdlo.analysis.pipeline import BUNDLED_SURVEY, BUNDLED_TRIALS
from assistdlo.params import Params

FIGURES = ("success_by_mode", "tct_by_mode", "tct_by_rope", "subjective_naive", "subjective_expert",
           "rope_likert")
TABLES = ("success_by_mode", "success_by_rope", "success_cells", "tct_by_mode", "tct_by_rope",
          "tct_cells", "subjective_by_mode", "rope_items_by_rope", "contrasts", "models",
          "coefficients", "interactions", "time_to_event", "published_descriptives", "published_tests",
          "discrepancies")
LATEX = ("success_rate", "completion_time", "contrasts", "interactions", "time_to_event", "questionnaire")
PAPER_DESIGN = paper_design_path()


@pytest.fixture(scope="module")
def demo_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    lines = demo(out, Params())
    return out / "stats", lines


@pytest.mark.slow
def test_demo_writes_every_output(demo_out):
    out, lines = demo_out
    assert any("report ->" in line for line in lines)
    for name in FIGURES:
        png = out / "figures" / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
        assert (out / "figures" / f"{name}.pdf").read_bytes()[:5] == b"%PDF-", name
        assert "<svg" in (out / "figures" / f"{name}.svg").read_text(), name
    for name in TABLES:
        assert len(pd.read_csv(out / "tables" / f"{name}.csv")) > 0, name
    for name in LATEX:
        tex = (out / "latex" / f"{name}.tex").read_text()
        assert r"\toprule" in tex and r"\bottomrule" in tex and r"\begin{tabular}" in tex, name
    doc = json.loads((out / "tables.json").read_text())
    assert set(TABLES) <= set(doc["tables"]) and doc["meta"]["gee_stars_cov"] == "bias_reduced"
    assert doc["meta"]["compared_with_paper"] is True
    for metric, model in (("success", "GEE"), ("tct", "LMM"), ("UND", "LMM")):
        rec = doc["interaction"][metric][model]
        assert rec["df"] == 3 and rec["df_denom"] == 21 and 0 <= rec["p"] <= 1 and rec["F"] >= 0
    assert len(doc["tables"]["contrasts"]) == len(pd.read_csv(out / "tables" / "contrasts.csv"))
    md = (out / "report.md").read_text()
    for heading in ("## Methods", "## Published tests and ours", "## Discrepancies", "## Model diagnostics"):
        assert heading in md
    assert "bias-reduced" in md and "Firth" in md and "NOT the real study data" in md
    assert "tct n VA naive: published 34, reproduced 32" in md
    assert all(f"figures/{n}.png" in md for n in FIGURES)
    html = (out / "report.html").read_text()
    assert html.startswith("<!DOCTYPE html>") and "<table>" in html
    assert not list(out.rglob("*.tmp*")), "a temporary file was left behind"


@pytest.mark.slow
def test_demo_report_content(demo_out):
    out, _ = demo_out
    models = pd.read_csv(out / "tables" / "models.csv", keep_default_na=False)
    sep = models[(models["metric"] == "success") & (models["subgroup"] == "naive") & (models["cell"] == "Orange")]
    assert sep["model"].tolist() == ["Firth"] and "separation" in sep["notes"].iloc[0]
    c = pd.read_csv(out / "tables" / "contrasts.csv", keep_default_na=False)
    fam = c[(c["metric"] == "tct") & (c["subgroup"] == "all") & (c["cell"] == "") & (c["factor"] == "mode")]
    assert len(fam) == 6
    tests = pd.read_csv(out / "tables" / "published_tests.csv", keep_default_na=False)
    assert (tests["p_holm"] != "").all()
    # every qualitative claim is listed, the expert completion times included, with direction
    assert {"TCT VA vs PT (expert)", "TCT SA-LB vs PT (expert)", "success Blue: SA-CBF vs PT (all)",
            "INT VA vs PT (all)"} <= set(tests["quantity"])
    assert tests.set_index("quantity").loc["INT VA vs PT (all)", "claimed_direction"] == "A < B"
    tte = pd.read_csv(out / "tables" / "time_to_event.csv")
    assert set(tte["subgroup"]) == {"all", "naive", "expert"} and (tte["hazard_ratio"] > 0).all()


@pytest.mark.slow
def test_demo_latex_compiles(demo_out, tmp_path):
    from tests.test_stats_latex import compile_and_render

    out, _ = demo_out
    tex = (out / "latex" / "success_rate.tex").read_text()
    assert "published (all)" in tex and "\\textbf{85.23 (75/88)}" in tex
    compile_and_render(out / "latex", tmp_path)


def test_cli_parquet_without_survey(tmp_path, capsys):
    trials = tmp_path / "trials.parquet"
    pd.read_csv(BUNDLED_TRIALS).to_parquet(trials)
    assert main(["--trials", str(trials), "--out", str(tmp_path / "r")]) == 0
    assert "report ->" in capsys.readouterr().out
    assert (tmp_path / "r" / "report.html").is_file()
    assert not (tmp_path / "r" / "figures" / "subjective_naive.png").exists()
    assert (tmp_path / "r" / "figures" / "success_by_mode.png").is_file()
    md = (tmp_path / "r" / "report.md").read_text()
    assert "user-supplied" in md and "published" not in md.lower() and "paper" not in md.lower()


def test_cli_bad_input_exits_2_with_row_and_column(tmp_path, capsys):
    df = pd.read_csv(BUNDLED_TRIALS)
    df.loc[6, "rope"] = "Purple"
    bad = tmp_path / "bad.csv"
    df.to_csv(bad, index=False)
    assert main(["--trials", str(bad), "--survey", str(BUNDLED_SURVEY), "--design", str(PAPER_DESIGN),
                 "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "bad.csv, row 7 (line 8), column 'rope': got 'Purple'" in err and err.count("\n") == 1
    assert not (tmp_path / "r").exists()


def test_cli_from_replay_summaries(tmp_path, capsys):
    df = pd.read_csv(BUNDLED_TRIALS, dtype={"participant": str})
    df = df[df["participant"].isin(["P01", "P02", "P13", "P14"])]
    paths = []
    for i, r in enumerate(df.to_dict("records")):
        p = tmp_path / "runs" / f"{i:03d}" / "summary.json"
        p.parent.mkdir(parents=True)
        p.write_text(json.dumps(r))
        paths.append(str(p))
    assert main(["--summaries", *paths, "--out", str(tmp_path / "r")]) == 0
    doc = json.loads((tmp_path / "r" / "tables.json").read_text())
    assert doc["meta"]["n_trials"] == 64 and doc["meta"]["n_participants"] == 4
