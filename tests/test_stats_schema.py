"""Trial-log schema: validation errors name row and column; CSV, Parquet and replay summaries."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from assistdlo.analysis.design import paper_design
from assistdlo.analysis.pipeline import BUNDLED_SURVEY, BUNDLED_TRIALS
from assistdlo.analysis.schema import (
    TrialLogError,
    read_table,
    trials_from_summaries,
    validate_survey,
    validate_trials,
)
from assistdlo.errors import InputError

PAPER = paper_design()


@pytest.fixture(scope="module")
def raw_trials() -> pd.DataFrame:
    return read_table(BUNDLED_TRIALS)


@pytest.fixture(scope="module")
def raw_survey() -> pd.DataFrame:
    return read_table(BUNDLED_SURVEY)


def test_bundled_tables_validate(raw_trials, raw_survey):
    t = validate_trials(raw_trials)
    s = validate_survey(raw_survey, t)
    assert len(t) == len(s) == 352
    assert t["success"].dtype == bool and t["safety_stops"].dtype.kind == "i"
    assert set(t["mode"]) == {"PT", "VA", "SA-LB", "SA-CBF"}


# Row numbers in messages are 1-based data rows (header excluded): df index 4 is "row 5".
@pytest.mark.parametrize(("column", "value", "match"), [
    ("mode", "XX", r"row 5 \(line 6\), column 'mode': got 'XX'; valid are 'PT', 'VA', 'SA-LB' or 'SA-CBF'"),
    ("rope", "Purple", r"row 5 \(line 6\), column 'rope': got 'Purple'"),
    ("completion_time_s", 181.0, r"row 5 \(line 6\), column 'completion_time_s': got 181.0 s; valid is \(0, 180\]"),
    ("completion_time_s", -1.0, r"row 5 \(line 6\), column 'completion_time_s': got -1.0 s"),
    ("success", "maybe", r"row 5 \(line 6\), column 'success': got 'maybe'"),
    ("safety_stops", -2, r"row 5 \(line 6\), column 'safety_stops'"),
    ("expertise", "guru", r"row 5 \(line 6\), column 'expertise': got 'guru'"),
])
def test_bad_values_name_row_and_column(raw_trials, column, value, match):
    df = raw_trials.copy()
    df[column] = df[column].astype(object)
    df.at[4, column] = value
    with pytest.raises(TrialLogError, match=match):
        validate_trials(df, source="trials.csv", design=PAPER)


def test_success_with_three_safety_stops(raw_trials):
    df = raw_trials.copy()
    i = int(df.index[df["success"]][0])
    df.at[i, "safety_stops"] = 3
    with pytest.raises(TrialLogError, match=rf"row {i + 1} .*column 'safety_stops': success=True with 3"):
        validate_trials(df)


def test_repeated_trials_and_free_levels_are_accepted(raw_trials):
    """Repeats per participant x cell are the normal design; without a design file any level
    names go; extra columns of a trial table (issue 12's `assistdlo trials`) pass through."""
    df = pd.concat([raw_trials, raw_trials.iloc[:5]], ignore_index=True)
    df["rope"] = df["rope"].replace({"Green": "hose"})
    df["log"] = "run.mcap"
    df["replay_mode"] = "live"
    t = validate_trials(df)
    assert len(t) == 357 and "hose" in set(t["rope"]) and (t["log"] == "run.mcap").all()
    with pytest.raises(TrialLogError, match=r"column 'rope': got 'hose'; valid are 'Green', 'Blue', "
                       r"'Red' or 'Orange' \(the design file's levels\)"):
        validate_trials(df, design=PAPER)


def test_optional_columns_default(raw_trials):
    t = validate_trials(raw_trials.drop(columns=["expertise", "order", "safety_stops"]))
    assert t["expertise"].nunique() == 1 and (t["safety_stops"] == 0).all()
    assert t.groupby("participant")["order"].apply(lambda o: list(o) == list(range(1, len(o) + 1))).all()


def test_inconsistent_expertise(raw_trials):
    df = raw_trials.copy()
    df.at[3, "expertise"] = "expert"           # P01 is naive in its other 15 rows
    with pytest.raises(TrialLogError, match=r"row 4 \(line 5\), column 'expertise': participant 'P01' is 'naive'"):
        validate_trials(df)


def test_missing_column(raw_trials):
    with pytest.raises(TrialLogError, match=r"column 'completion_time_s': required column missing"):
        validate_trials(raw_trials.drop(columns="completion_time_s"))


def test_survey_out_of_range_and_unknown_trial(raw_trials, raw_survey):
    t = validate_trials(raw_trials)
    s = raw_survey.copy()
    s.at[9, "MD"] = 11                           # NASA-TLX is 0..10
    s.at[10, "R-EXP"] = 0                        # Likert is 1..7
    s.at[11, "participant"] = "P99"
    with pytest.raises(TrialLogError) as info:
        validate_survey(s, t, source="survey.csv", design=PAPER)
    msg = str(info.value)
    assert "survey.csv, row 10 (line 11), column 'MD': got 11; valid are integers 0..10" in msg
    assert "row 11 (line 12), column 'R-EXP': got 0; valid are integers 1..7" in msg
    assert "row 12 (line 13), column 'participant': no trial for participant 'P99'" in msg


def test_string_booleans_are_not_truthy(raw_trials):
    """pandas 3: 'False'.astype(bool) is True; our parser must not do that."""
    df = raw_trials.copy()
    df["success"] = df["success"].map({True: "True", False: "False"}).astype("str")
    t = validate_trials(df)
    assert int(t["success"].sum()) == int(raw_trials["success"].sum())
    df["success"] = df["success"].map({"True": "yes", "False": "no"})
    assert int(validate_trials(df)["success"].sum()) == int(raw_trials["success"].sum())


def test_parquet_and_numeric_ids_round_trip(raw_trials, tmp_path):
    df = raw_trials.copy()
    df["participant"] = df["participant"].str[1:].astype(int)     # ids 1..22 as numbers
    p = tmp_path / "t.parquet"
    df.to_parquet(p)
    t = validate_trials(read_table(p))
    assert t["participant"].nunique() == 22 and pd.api.types.is_string_dtype(t["participant"])
    c = tmp_path / "t.csv"
    df.to_csv(c, index=False)
    assert validate_trials(read_table(c))["participant"].iloc[0] == "1"


def test_read_table_errors(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        read_table(tmp_path / "nope.csv")
    (tmp_path / "x.xlsx").write_text("")
    with pytest.raises(InputError, match=r"unknown format '.xlsx'"):
        read_table(tmp_path / "x.xlsx")


def _summaries(tmp_path, raw_trials, n_participants=2):
    paths = []
    sub = raw_trials[raw_trials["participant"].isin(sorted(set(raw_trials["participant"]))[:n_participants])]
    for i, r in enumerate(sub.itertuples(index=False)):
        body = {"participant_id": r.participant, "expertise": r.expertise, "mode": r.mode,
                "rope": r.rope, "trial_index": int(r.order), "completion_time_s": float(r.completion_time_s),
                "safety_stop_count": int(r.safety_stops), "bag": f"trial{i}.bag",
                "commands": {"n": 10}}
        if i % 2:
            body["outcome"] = "success" if r.success else r.failure_reason
        else:
            body["trial"] = {"success": bool(r.success)}
        p = tmp_path / f"t{i:02d}" / "summary.json"
        p.parent.mkdir()
        p.write_text(json.dumps(body))
        paths.append(p)
    return sub, paths


def test_trials_from_replay_summaries(tmp_path, raw_trials):
    sub, paths = _summaries(tmp_path, raw_trials)
    t = trials_from_summaries(paths)
    assert len(t) == 32
    assert t["success"].tolist() == sub["success"].tolist()
    assert t["completion_time_s"].tolist() == pytest.approx(sub["completion_time_s"].tolist())
    assert t["bag"].iloc[0] == "trial0.bag" and "commands" not in t.columns
    failed_odd = t[(~t["success"]) & t["failure_reason"].notna()]
    assert set(failed_odd["failure_reason"]) <= {"time_limit", "safety_stops"}


def test_summaries_missing_key(tmp_path, raw_trials):
    _, paths = _summaries(tmp_path, raw_trials, 1)
    for p in paths:
        d = json.loads(p.read_text())
        d.pop("rope")
        p.write_text(json.dumps(d))
    with pytest.raises(TrialLogError, match=r"replay summaries, column 'rope': no summary has this key"):
        trials_from_summaries(paths)
    bad = tmp_path / "bad.json"
    bad.write_text("[1, 2]")
    with pytest.raises(InputError, match="must be a JSON object"):
        trials_from_summaries([bad])


def test_a_repeated_questionnaire_row_is_an_error(raw_trials, raw_survey):
    """One answer per participant x cell: a second row for P01/PT/Green would count twice."""
    t = validate_trials(raw_trials)
    s = raw_survey.copy()
    key = s.loc[0, ["participant", "mode", "rope"]].tolist()
    s = pd.concat([s, s.iloc[[0]]], ignore_index=True)
    with pytest.raises(TrialLogError, match=rf"survey.csv, row 353 \(line 354\), column 'participant': "
                       rf"participant '{key[0]}', mode '{key[1]}', rope '{key[2]}' is already answered "
                       r"in row 1: the questionnaire has one row per participant and cell"):
        validate_survey(s, t, source="survey.csv", design=PAPER)
    # repeated *trials* of that cell stay allowed, with their one questionnaire row
    rep = validate_trials(pd.concat([raw_trials, raw_trials.iloc[[0]]], ignore_index=True))
    assert len(validate_survey(raw_survey, rep, design=PAPER)) == 352


def test_level_names_match_the_design_case_insensitively(raw_trials, raw_survey):
    df = raw_trials.copy()
    df["mode"] = df["mode"].str.lower()                      # 'sa-cbf' for the design's 'SA-CBF'
    df["rope"] = df["rope"].str.upper()
    t = validate_trials(df, design=PAPER)
    assert set(t["mode"]) == {"PT", "VA", "SA-LB", "SA-CBF"} and set(t["rope"]) == set(PAPER.objects)
    s = raw_survey.copy()
    s["mode"] = s["mode"].str.lower()
    assert set(validate_survey(s, t, design=PAPER)["mode"]) == set(PAPER.conditions)
    # without a design file, 'pt' and 'PT' are one level, spelled as first seen
    df = raw_trials.copy()
    df.loc[df.index[1::2], "mode"] = df.loc[df.index[1::2], "mode"].str.lower()
    first = str(df["mode"].iloc[0])
    t = validate_trials(df)
    assert t["mode"].nunique() == 4 and first in set(t["mode"])


def test_errors_show_plain_values_and_at_most_five_problems(raw_trials):
    df = raw_trials.copy()
    df["order"] = df["order"].astype("int64")
    df.loc[:7, "order"] = -1                                 # 8 problems
    with pytest.raises(TrialLogError) as info:
        validate_trials(df, source="t.csv")
    msg = str(info.value)
    assert "t.csv, row 1 (line 2), column 'order': got -1; must be an integer >= 1" in msg
    assert "np.int64" not in msg and msg.count("column 'order'") == 5
    assert msg.splitlines()[0] == "t.csv: 8 problem(s) in the trial log"
    assert msg.splitlines()[-1] == "... and 3 more"
