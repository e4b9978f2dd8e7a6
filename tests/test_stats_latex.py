"""The LaTeX tables are paper-ready: they compile with a real pdflatex and render to PNG."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from assistdlo.analysis.cli import main
from assistdlo.analysis.latex import tex_cell, to_booktabs


def test_cells_minus_dash_and_negative_zero():
    assert tex_cell("-0.000") == "0.000" and tex_cell("-0.00 ± 1.20") == r"0.00 $\pm$ 1.20"
    assert tex_cell("-1.25") == "$-$1.25" and tex_cell("SA-CBF") == "SA-CBF"
    assert tex_cell("b \u2013 a") == "b -- a" and tex_cell("0.9\u20131.4") == "0.9--1.4"
    assert tex_cell("<0.0001") == "$<$0.0001" and tex_cell("R_EXP 5%") == r"R\_EXP 5\%"


def test_booktabs_wide_tables_bold_best_and_notes():
    df = pd.DataFrame({"Condition": ["a", "b"], "all": ["81.00 (9/11)", "90.00 (9/10)"],
                       **{f"c{i}": ["1", "2"] for i in range(5)}})
    tex = to_booktabs(df, "Rates", "tab:r", notes="GEE, Holm.", bold={"all": "max"})
    assert tex.startswith("\\begin{table*}") and "\\resizebox{\\ifdim\\width>\\textwidth" in tex
    assert "\\textbf{90.00 (9/10)}" in tex and "\\textbf{81.00" not in tex
    assert "\\textit{Notes:} GEE, Holm." in tex and "\\toprule" in tex and "\\bottomrule" in tex
    narrow = to_booktabs(df.iloc[:, :4], "Rates", "tab:r")
    assert narrow.startswith("\\begin{table}[t]") and "resizebox" not in narrow


def compile_and_render(latex_dir: Path, tmp: Path) -> Path:
    """pdflatex latex/tables.tex (nonstop, halting on error), then page 1 -> PNG via pdftoppm."""
    exe, ppm = shutil.which("pdflatex"), shutil.which("pdftoppm")
    if exe is None or ppm is None:
        why = "pdflatex/pdftoppm missing (Debian texlive-latex-base texlive-latex-recommended poppler-utils)"
        if os.environ.get("ASSISTDLO_REQUIRE_TEX") or os.environ.get("CI"):
            pytest.fail(why)
        pytest.skip(why)
    build = tmp / "tex"
    shutil.copytree(latex_dir, build)
    proc = subprocess.run([exe, "-interaction=nonstopmode", "-halt-on-error", "tables.tex"], cwd=build,
                          capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stdout[-3000:]
    log = (build / "tables.log").read_text(errors="replace")
    assert "Missing character" not in log and "Undefined control sequence" not in log
    subprocess.run([ppm, "-png", "-r", "60", "-f", "1", "-l", "1", "tables.pdf", "page"], cwd=build,
                   check=True, capture_output=True, timeout=120)
    png = next(build.glob("page*.png"))
    import matplotlib.image as mpimg

    img = mpimg.imread(png)
    assert img.shape[0] > 300 and img.shape[1] > 300
    assert float(np.std(img)) > 0.01, "the rendered page is blank"
    return png


@pytest.mark.slow
def test_design_study_latex_compiles(tmp_path):
    from tests.test_stats_design import DESIGN, make_study

    trials, survey = make_study()
    trials.to_csv(tmp_path / "t.csv", index=False)
    survey.to_csv(tmp_path / "s.csv", index=False)
    (tmp_path / "d.toml").write_text(DESIGN)
    assert main(["--trials", str(tmp_path / "t.csv"), "--survey", str(tmp_path / "s.csv"), "--design",
                 str(tmp_path / "d.toml"), "--out", str(tmp_path / "out")]) == 0
    latex = tmp_path / "out" / "latex"
    contrasts = (latex / "contrasts.tex").read_text()
    assert contrasts.startswith("\\begin{table*}") and " -- " in contrasts and "$-$" in contrasts
    assert "-0.000" not in contrasts and "\\textit{Notes:}" in contrasts
    assert "\\textbf{" in (latex / "questionnaire.tex").read_text().split("\\midrule")[1]
    compile_and_render(latex, tmp_path)
