"""The full report: load and validate, analyse, (optionally) compare with the paper, write every output.

:func:`run_report` is what ``assistdlo-stats`` and ``assistdlo demo`` call. The output
folder is checked for writability before any fitting; everything is written into a
temporary sibling folder that replaces ``out`` whole at the end (a failed run leaves
no partial report, and an earlier report stays intact until the new one is complete).

Both take the ``[study]`` and ``[analysis]`` sections (``study=``, ``analysis=``; default:
the paper's values); ``assistdlo-stats`` passes those of the loaded parameters.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from assistdlo.analysis.blocks import report_blocks
from assistdlo.analysis.compare import compare_descriptives, compare_tests
from assistdlo.analysis.design import StudyDesign, load_design, paper_design
from assistdlo.analysis.figures import write_figures
from assistdlo.analysis.params import AnalysisParams, StudyParams
from assistdlo.analysis.published import STUDY_DIR, load_published
from assistdlo.analysis.report import fmt_p, render_html, render_markdown, write_tables
from assistdlo.analysis.schema import read_table, validate_survey, validate_trials
from assistdlo.analysis.study import StudyAnalysis, analyse, merge_survey
from assistdlo.analysis.texout import write_latex
from assistdlo.errors import InputError
from assistdlo.files import atomic_write_text, disk_error

__all__ = ["BUNDLED_SURVEY", "BUNDLED_TRIALS", "ReportResult", "load_study", "run_report"]

BUNDLED_TRIALS = STUDY_DIR / "trials.csv"
BUNDLED_SURVEY = STUDY_DIR / "survey.csv"


@dataclass(frozen=True)
class ReportResult:
    """What :func:`run_report` wrote and found."""

    paths: list[Path]
    analysis: StudyAnalysis
    discrepancies: pd.DataFrame | None
    seconds: float
    compared_with_paper: bool


def _design(design: StudyDesign | str | Path | None, bundled: bool) -> StudyDesign | None:
    if isinstance(design, StudyDesign):
        return design
    if design is not None:
        return load_design(design)
    return paper_design() if bundled else None


def load_study(trials: str | Path | pd.DataFrame | None = None, survey: str | Path | pd.DataFrame | None = None,
               *, study: StudyParams | None = None, design: StudyDesign | str | Path | None = None
               ) -> tuple[pd.DataFrame, pd.DataFrame | None]:
    """Read and validate the trial (and questionnaire) tables; ``None`` trials = the bundled data
    (with the paper's design file unless ``design`` is given). ``study``: the time limit and
    safety stops that bound valid trials (:func:`~assistdlo.analysis.schema.validate_trials`)."""
    bundled = trials is None
    if bundled:
        trials, survey = BUNDLED_TRIALS, BUNDLED_SURVEY if survey is None else survey
    d = _design(design, bundled)
    src_t = "trials" if isinstance(trials, pd.DataFrame) else str(trials)
    t = validate_trials(trials if isinstance(trials, pd.DataFrame) else read_table(trials), study, src_t, d)
    if survey is None:
        return t, None
    src_s = "survey" if isinstance(survey, pd.DataFrame) else str(survey)
    s = validate_survey(survey if isinstance(survey, pd.DataFrame) else read_table(survey), t, src_s, d)
    return t, s


def _discrepancies(desc: pd.DataFrame, tests: pd.DataFrame) -> pd.DataFrame:
    rows = [{"kind": "descriptive", "quantity": r.quantity,
             "text": f"{r.quantity}: published {r.published:g}, reproduced {r.reproduced:.4g}"
                     + (f" ({r.note})" if r.note else "")}
            for r in desc[~desc["agrees"]].itertuples(index=False)]
    rows += [{"kind": "test", "quantity": r.quantity,
              "text": f"{r.quantity}: published p {r.published_p}, ours Holm p {fmt_p(r.p_holm_small)} "
                      f"(estimate {r.estimate:.3g})" + (f"; {r.note}" if r.note else "")}
             for r in tests[~tests["same_conclusion"]].itertuples(index=False)]
    return pd.DataFrame(rows, columns=["kind", "quantity", "text"])


def _prepare_out(out: Path) -> Path:
    """Refuse an ``out`` we may not replace; return a fresh temporary folder beside it."""
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {str(out)!r} is an existing file; give a folder")
    if out.is_dir() and any(out.iterdir()) and not (out / "report.md").is_file():
        raise InputError(f"--out {str(out)!r} is a non-empty folder that is not an earlier report "
                         "(no report.md): it would be replaced whole; choose an empty or new folder")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
        probe = tmp / ".probe"
        probe.write_bytes(b"0" * 4096)
        probe.unlink()
    except OSError as err:
        raise disk_error(out, err) from err
    return tmp


def _swap(tmp: Path, out: Path) -> None:
    old = None
    if out.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".old", dir=out.parent))
        os.replace(out, old / "report")
    os.replace(tmp, out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _check_comparable(tr: pd.DataFrame, pub: dict) -> None:
    """The paper comparison needs data of the paper's design (a subset of its levels)."""
    want = {"mode": pub["design"]["modes"], "rope": pub["design"]["ropes"], "expertise": ["naive", "expert"]}
    for col, levels in want.items():
        extra = sorted(set(tr[col]) - set(levels))
        if extra:
            raise InputError(f"--compare-paper needs data of the paper's design: column {col!r} has "
                             f"{extra}, the paper's levels are {levels}; run without --compare-paper")


def _interaction_json(t: pd.DataFrame) -> dict:
    """``{metric: {model: {chisq, df, p, F, df_denom, p_small_sample, note}}}``."""
    out: dict = {}
    for r in t.to_dict("records"):
        rec = {k: (None if isinstance(v, float) and v != v else v) for k, v in r.items()
               if k in ("chisq", "df", "p", "F", "df_denom", "p_small_sample", "cov",
                        "cov_small_sample", "n_obs", "n_clusters", "note", "term")}
        out.setdefault(r["metric"], {})[r["model"]] = rec
    return out


def run_report(out: str | Path = "reports", trials: str | Path | pd.DataFrame | None = None,
               survey: str | Path | pd.DataFrame | None = None, *, study: StudyParams | None = None,
               analysis: AnalysisParams | None = None, design: StudyDesign | str | Path | None = None,
               compare_paper: bool | None = None) -> ReportResult:
    """Validate, analyse and write the full report into ``out`` (see :mod:`assistdlo.analysis.report`).

    ``compare_paper`` (default: only for the bundled reconstruction) adds the published
    numbers and claims; without it no output mentions the paper.

    Raises
    ------
    InputError
        The tables break the schema (TrialLogError names row and column), or ``out``
        cannot be written (checked before fitting).
    """
    t0 = time.perf_counter()
    study = study or StudyParams()
    analysis = analysis or AnalysisParams()
    out = Path(out)
    out = out.resolve() if out.name in ("", ".", "..") else out
    bundled = trials is None
    compare = bundled if compare_paper is None else compare_paper
    d = _design(design, bundled)
    tr, sv = load_study(trials, survey, study=study, design=d)
    pub = load_published() if compare else None
    if pub is not None:
        _check_comparable(tr, pub)
    tmp = _prepare_out(out)
    try:
        a = analyse(tr, sv, study=study, analysis=analysis, design=d)
        desc = tests = disc = None
        tables = dict(a.tables)
        if pub is not None:
            desc = compare_descriptives(tr, sv, a.tables, pub)
            tests = compare_tests(a.tables["contrasts"], pub, alpha=study.alpha,
                                  small_sample=analysis.small_sample)
            disc = _discrepancies(desc, tests)
            tables.update(published_descriptives=desc, published_tests=tests, discrepancies=disc)
        merged = merge_survey(tr, sv) if sv is not None else None
        source = _source(tr, sv, bundled, a)
        figs = write_figures(a.tables, merged, tmp / "figures", analysis.ci_level, a.design,
                             marker="reconstructed data" if bundled else "")
        blocks = report_blocks(a, study, analysis, source,
                               [p.relative_to(tmp) for p in figs if p.suffix == ".png"],
                               pub, desc, tests, disc)
        atomic_write_text(tmp / "report.md", render_markdown(blocks))
        atomic_write_text(tmp / "report.html", render_html(blocks, "Study analysis"))
        rel = [p.relative_to(tmp) for p in figs] + [Path("report.md"), Path("report.html")]
        rel += [p.relative_to(tmp) for p in write_latex(a, analysis, source, pub, tmp)]
        meta = {"source": source, "n_participants": int(tr["participant"].nunique()), "n_trials": len(tr),
                "design": a.design.source, "gee_stars_cov": analysis.gee_stars_cov,
                "small_sample": analysis.small_sample, "failures": a.failures}
        if compare:
            meta["compared_with_paper"] = True
        rel += [p.relative_to(tmp) for p in write_tables(
            tables, tmp, meta, {"interaction": _interaction_json(a.tables["interactions"])})]
        _swap(tmp, out)
    except OSError as err:
        shutil.rmtree(tmp, ignore_errors=True)
        raise disk_error(out, err) from err
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return ReportResult(paths=[out / p for p in rel], analysis=a, discrepancies=disc,
                        seconds=time.perf_counter() - t0, compared_with_paper=compare)


def _source(tr: pd.DataFrame, sv: pd.DataFrame | None, bundled: bool, a: StudyAnalysis) -> str:
    what = ("the bundled reconstruction in data/study/ (NOT the real study data: a seeded "
            "reconstruction consistent with the published aggregates, see data/study/README.md)"
            if bundled else "user-supplied tables")
    groups = tr.groupby("participant")["expertise"].first().value_counts()
    per = ", ".join(f"{int(groups.get(g, 0))} {g}" for g in a.design.groups)
    reps = int(tr.groupby(["participant", "mode", "rope"]).size().max())
    return (f"Data: {what}; {tr['participant'].nunique()} participants ({per}), {len(tr)} trials "
            f"({int(tr['success'].sum())} successful; up to {reps} per participant and cell), "
            f"{len(a.design.conditions)} conditions x {len(a.design.objects)} objects; levels from "
            f"{a.design.source}" + ("" if sv is not None else "; no questionnaire table") + ".")
