"""The bundled study reconstruction reproduces every exact published target, from the files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from assistdlo.analysis.pipeline import load_study
from assistdlo.analysis.published import STUDY_DIR, load_published
from assistdlo.analysis.reconstruct import (
    build_study,
    check_targets,
    impose_median,
    round_to_sum,
    to_csv_text,
)
from assistdlo.analysis.schema import SURVEY_ITEMS, item_scale
from assistdlo.errors import SolverError

SHARED = Path(__file__).resolve().parents[2] / "shared" / "published" / "assistdlo_published.json"
BUNDLED = STUDY_DIR / "published.json"


@pytest.fixture(scope="module")
def pub() -> dict:
    """The team's reference copy when present, else the copy bundled with the data."""
    return load_published(SHARED if SHARED.is_file() else BUNDLED)


@pytest.fixture(scope="module")
def study():
    return load_study()     # the bundled CSV files, validated


def test_bundled_published_copy_is_identical():
    if not SHARED.is_file():
        pytest.skip("shared/published not present (the bundled copy is the only one)")
    assert json.loads(BUNDLED.read_text()) == json.loads(SHARED.read_text())


def test_every_exact_target_is_reproduced(study, pub):
    trials, survey = study
    report = check_targets(trials, survey, pub)
    bad = report[~report["agrees"]]
    assert bad.empty, bad.to_string()
    # 4 modes x (overall + 2 groups) + 4 ropes + 3 Orange-naive + Green-expert-VA success counts,
    # 4 x (n, mean, SD, median) + 5 group means + 4 group n + 4 rope means + 5 cells for time,
    # 48 subjective means + 4 MD medians + 2 R-EXP rope means.
    assert len(report) == 20 + 34 + 54


def test_specific_published_numbers(study, pub):
    trials, survey = study
    ok = trials[trials["success"]]
    pt = ok[ok["mode"] == "PT"]["completion_time_s"]
    assert (len(pt), round(pt.mean(), 2), round(pt.std(ddof=1), 2), pt.median()) == (67, 115.01, 36.55, 116.0)
    va = ok[ok["mode"] == "VA"]["completion_time_s"]
    assert va.median() == pub["tct_by_mode_all_successful"]["VA"]["median"] == 84.5
    cell = trials[(trials["rope"] == "Orange") & (trials["expertise"] == "naive")]
    assert cell.groupby("mode")["success"].sum().to_dict() == {"PT": 8, "VA": 8, "SA-LB": 8, "SA-CBF": 12}
    gev = ok[(ok["rope"] == "Green") & (ok["expertise"] == "expert") & (ok["mode"] == "VA")]
    assert len(gev) == 10 and round(gev["completion_time_s"].mean(), 1) == 71.4
    sub = survey[survey["mode"] == "SA-CBF"]["HELP"]
    assert round(sub.mean(), 2) == 5.19


def test_documented_inconsistency_keeps_the_rate(study, pub):
    """Naive VA: 66.67 % of 48 = 32 successes, but the paper also prints n=34 for its TCT."""
    trials, _ = study
    naive_va = trials[(trials["expertise"] == "naive") & (trials["mode"] == "VA")]
    assert int(naive_va["success"].sum()) == 32 == round(pub["naive"]["success_rate_pct"]["VA"] * 48 / 100)
    assert pub["naive"]["tct_mean"]["VA"]["n"] == 34
    assert "32" in (STUDY_DIR / "README.md").read_text()


def test_design_and_ranges(study, pub):
    trials, survey = study
    assert trials.groupby("participant")["expertise"].first().value_counts().to_dict() == \
        pub["design"]["participants"]
    assert (trials.groupby("participant").size() == 16).all()
    assert (trials["completion_time_s"] > 0).all() and (trials["completion_time_s"] <= 180).all()
    assert (trials.loc[trials["success"], "safety_stops"] < 3).all()
    for item in SURVEY_ITEMS:
        lo, hi = item_scale(item)
        v = survey[item].to_numpy()
        assert np.all(v == np.round(v)) and v.min() >= lo and v.max() <= hi, item
    # qualitative published constraints built into the success table
    green = trials[trials["rope"] == "Green"].groupby("mode")["success"].mean() * 100
    assert (green > pub["rope_mode_cells"]["Green_all_success_pct_min"]).all()
    blue = trials[trials["rope"] == "Blue"].groupby("mode")["success"].sum()
    assert blue["SA-LB"] <= blue["PT"] and blue["SA-CBF"] <= blue["PT"]
    expert = trials[trials["expertise"] == "expert"].groupby("mode")["success"].mean()
    assert (expert.drop("SA-LB") > 0.8).all() and expert["SA-LB"] < 0.8


LOCK = Path(__file__).resolve().parents[1] / "requirements.lock"
#: The packages whose numerics decide the reconstruction (milp, SLSQP, the RNG, CSV writing).
NUMERIC_DEPS = ("numpy", "scipy", "pandas")


def _locked_versions() -> dict[str, str]:
    """Versions that requirements.lock pins for this interpreter (environment markers applied)."""
    from packaging.markers import Marker

    out: dict[str, str] = {}
    if not LOCK.is_file():
        return out
    for line in LOCK.read_text().splitlines():
        spec, _, marker = line.partition(";")
        name, sep, ver = spec.strip().partition("==")
        if sep and name in NUMERIC_DEPS and (not marker.strip() or
                                             Marker(marker.strip().rstrip("\\").strip()).evaluate()):
            out[name] = ver.strip()
    return out


@pytest.mark.slow
def test_generator_reproduces_the_committed_files():
    """The same lock regenerates data/study byte for byte (see make_study.py and the KKT polish)."""
    from importlib.metadata import version

    trials, survey = build_study()
    same = (to_csv_text(trials) == (STUDY_DIR / "trials.csv").read_text()
            and to_csv_text(survey) == (STUDY_DIR / "survey.csv").read_text())
    if same:
        return
    locked = _locked_versions()
    found = {n: version(n) for n in NUMERIC_DEPS}
    off = {n: (found[n], locked.get(n, "?")) for n in NUMERIC_DEPS if found[n] != locked.get(n)}
    if off:
        pytest.xfail("the committed reconstruction was generated with requirements.lock; this "
                     "environment differs: " + ", ".join(f"{n} {f} (locked {lk})" for n, (f, lk)
                                                         in sorted(off.items()))
                     + "; install from requirements.lock to check byte identity")
    pytest.fail(f"with the locked versions {found} the generator no longer reproduces "
                "data/study/*.csv: run data/study/make_study.py and check the published targets")


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-2, 12, allow_nan=False), min_size=1, max_size=40), st.data())
def test_round_to_sum(x, data):
    x = np.asarray(x)
    total = data.draw(st.integers(0, 10 * len(x)))
    y = round_to_sum(x, total, 0, 10)
    assert y.sum() == total and y.min() >= 0 and y.max() <= 10
    assert np.all(np.abs(y - np.clip(x, 0, 10)) <= 10)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, 10), min_size=2, max_size=40), st.data())
def test_impose_median_keeps_sum(y, data):
    y = np.asarray(y)
    med = data.draw(st.integers(0, 10))
    try:
        z = impose_median(y, med, 0, 10)
    except SolverError:
        # only allowed when the median is out of reach; all answers equal to med is one solution
        assert y.sum() != med * len(y)
        return
    assert z.sum() == y.sum() and np.median(z) == med and z.min() >= 0 and z.max() <= 10
