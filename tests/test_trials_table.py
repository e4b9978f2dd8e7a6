"""Trial events -> trials -> the study table; manifests; outcome flags; counterfactual honesty.

Expected values are computed by hand from the events in each test (cited in comments).
"""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from assistdlo.analysis.params import StudyParams
from assistdlo.analysis.trialtable import build_trial_table, segment_trials
from assistdlo.cli import main
from assistdlo.errors import InputError
from assistdlo.io.readers import open_log
from assistdlo.io.synthetic import write_synthetic_log
from assistdlo.io.trial import Manifest
from assistdlo.replay.run import replay_trial

SAMPLE = Path(__file__).resolve().parents[1] / "data" / "samples" / "sample_trial.bag"
RULES = {"time_limit_s": 180.0, "safety_stops_for_failure": 3}


def test_each_start_opens_a_trial_to_its_outcome():
    ev = [(5.0, "success"),                       # before any start: no trial
          (10.0, "start"), (12.5, "safety_stop"), (40.25, "success"),  # 30.25 s, 1 stop
          (50.0, "start"), (60.0, "failure"),      # operator failure: the time limit
          (70.0, "start"),                         # left open 10 s before the next start: excluded
          (80.0, "start"), (81, "safety_stop"), (82, "safety_stop"), (83, "safety_stop"), (90, "success"),
          (100.0, "start"), (290.0, "success"),    # 190 s > 180 s: a timeout
          (300.0, "start")]                        # open to the log's end 200 s later: a timeout
    tr = segment_trials(ev, log_end_s=500.0, **RULES)
    assert [t["index"] for t in tr] == [1, 2, 3, 4, 5, 6]
    assert [(t["success"], t["completion_time_s"], t["failure_reason"], t["safety_stops"])
            for t in tr] == [(True, 30.25, "", 1), (False, 180.0, "operator", 0), (None, None, "", 0),
                             (False, 180.0, "safety_stops", 3), (False, 180.0, "time_limit", 0),
                             (False, 180.0, "time_limit", 0)]
    assert tr[3]["end_s"] == 83 and tr[4]["end_s"] == 280.0 and tr[5]["end_s"] == 480.0
    assert "no 'success' or 'failure' event within 10.000 s" in tr[2]["excluded"]
    # the last trial ends with the log 20 s after its start: below the limit, never guessed
    short = segment_trials([(0.0, "start")], log_end_s=20.0, **RULES)
    assert short[0]["success"] is None and "before the end of the log" in short[0]["excluded"]


@pytest.fixture(scope="module")
def sample_runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("sample")
    (d / "m.csv").write_text("log,participant,expertise,rope,mode,order,site\n"
                             "sample_trial.bag,P01,expert,Blue,pt,1,lab A\n")
    assert main(["replay", str(SAMPLE), "--manifest", str(d / "m.csv"), "--mode", "recorded",
                 "--out", str(d / "runs")]) == 0
    assert main(["replay", str(SAMPLE), "--manifest", str(d / "m.csv"), "--mode", "sa-cbf",
                 "--out", str(d / "runs"), "--images"]) == 0
    return d


def test_the_sample_trial_row_has_tct_3_88_s(sample_runs, capsys):
    d = sample_runs
    capsys.readouterr()
    assert main(["trials", str(d / "runs"), "--out", str(d / "t.csv")]) == 0
    out = capsys.readouterr().out
    assert "1 trials of 1 participants" in out and "1 excluded" in out and "counterfactual" in out
    rows = list(csv.DictReader((d / "t.csv").open()))
    assert len(rows) == 1
    r = rows[0]
    # sim record: start at 1000 s, success at 0.97 x 4 s = 3.88 s later
    assert float(r["completion_time_s"]) == pytest.approx(3.88, abs=1e-9)
    assert (r["log"], r["participant"], r["mode"], r["replay_mode"], r["recorded_mode"], r["site"]) == \
        ("sample_trial.bag", "P01", "PT", "recorded", "PT", "lab A")
    with open_log(SAMPLE) as log:
        ev = {m.msg.data: m.log_time for m in log.messages(["/trial/events"])}
    assert float(r["completion_time_s"]) == pytest.approx(ev["success"] - ev["start"], abs=1e-3)
    x = list(csv.DictReader((d / "t.excluded.csv").open()))
    assert [e["replay_mode"] for e in x] == ["sa-cbf"] and "counterfactual" in x[0]["reason"]
    # unless asked: then the counterfactual replay is an extra row beside the real one
    assert main(["trials", str(d / "runs"), "--out", str(d / "all.csv"), "--allow-counterfactual"]) == 0
    rows = list(csv.DictReader((d / "all.csv").open()))
    assert [(r["replay_mode"], r["counterfactual"]) for r in rows] == [("recorded", "False"),
                                                                     ("SA-CBF", "True")]


def test_counterfactual_summary_and_images(sample_runs):
    d = sample_runs
    s = json.loads((d / "runs" / "sample_trial.sa-cbf.summary.json").read_text())
    assert s["counterfactual"] is True and s["outcome_source"] == "recorded events"
    assert s["recorded_mode"] == "pt" and any("counterfactual" in w for w in s["warnings"])
    assert s["meta_sources"]["participant"] == "manifest m.csv row 1" and s["images"] is True
    rec = json.loads((d / "runs" / "sample_trial.recorded.summary.json").read_text())
    assert rec["counterfactual"] is False and rec["images"] is False
    with open(d / "runs" / "sample_trial.sa-cbf.mcap", "rb") as fh:
        msgs = [(ch.topic, m) for _, ch, _, m in make_reader(fh, decoder_factories=[DecoderFactory()])
                .iter_decoded_messages(topics=["/camera/left/image", "/camera/right/image"])]
    n = {t: sum(1 for tt, _ in msgs if tt == t) for t in ("/camera/left/image", "/camera/right/image")}
    assert n == {f"/camera/{c}/image": s["frames_processed"][c] for c in ("left", "right")}
    img = cv2.imdecode(np.frombuffer(msgs[0][1].data, np.uint8), cv2.IMREAD_COLOR)
    assert msgs[0][1].format == "jpeg" and img.shape == (180, 320, 3)
    assert msgs[0][1].frame_id == "left_camera_color_optical_frame"
    assert (d / "runs" / "sample_trial.recorded.mcap").stat().st_size < \
        (d / "runs" / "sample_trial.sa-cbf.mcap").stat().st_size


def test_manifest_matches_names_stems_and_paths(tmp_path):
    logs = [tmp_path / "a" / "t1.bag", tmp_path / "b" / "t1.bag", tmp_path / "b" / "t2.mcap",
            tmp_path / "b" / "r2"]
    for p in logs[:3]:
        p.parent.mkdir(exist_ok=True)
        p.write_bytes(b"x")
    logs[3].mkdir()
    (tmp_path / "m.csv").write_text("log,participant\na/t1.bag,P1\nb/t1,P2\nt2.mcap,P3\nr2,P4\n"
                                    "gone.bag,P5\n")
    rows, unmatched, unused = Manifest.read(tmp_path / "m.csv").match(logs, [tmp_path])
    assert {p.relative_to(tmp_path).as_posix(): r.values["participant"] for p, r in rows.items()} == \
        {"a/t1.bag": "P1", "b/t1.bag": "P2", "b/t2.mcap": "P3", "b/r2": "P4"}
    assert unmatched == [] and [r.log for r in unused] == ["gone.bag"]
    (tmp_path / "m2.csv").write_text("log,participant\nt1.bag,P1\n")
    with pytest.raises(InputError, match=r"row 1: log 't1.bag' matches 2 logs"):
        Manifest.read(tmp_path / "m2.csv").match(logs, [tmp_path])
    for text, match in [("participant\nP1\n", "has no 'log' column"),
                        ("log,p\nx,1\nx,2\n", r"row 2 \(line 3\): log 'x' is already in row 1"),
                        ("log,start_s,end_s\nx,1,2\n", "give 'end_s' and 'outcome' together"),
                        ("log,start_s,end_s,outcome\nx,5,2,success\n", "end_s 2 is before start_s 5"),
                        ("log,start_s,end_s,outcome\nx,1,2,won\n", "column 'outcome': got 'won'")]:
        (tmp_path / "bad.csv").write_text(text)
        with pytest.raises(InputError, match=match):
            Manifest.read(tmp_path / "bad.csv")


def test_a_log_without_events_gets_its_outcome_from_the_flags(tmp_path, capsys):
    # the synthetic log's events live on /trial/events; a topic map that reads them elsewhere
    # leaves the log without any (as many lab bags are)
    write_synthetic_log(tmp_path / "lab.bag", "bag", seconds=1.0, seed=4)
    (tmp_path / "topics.toml").write_text('events = "/nothing"\n')
    (tmp_path / "m.csv").write_text("log,participant,rope,mode\nlab.bag,P7,Red,SA-CBF\n")
    base = ["replay", str(tmp_path / "lab.bag"), "--topics", str(tmp_path / "topics.toml"),
            "--manifest", str(tmp_path / "m.csv"), "--mode", "recorded"]
    assert main([*base, "--out", str(tmp_path / "none")]) == 0
    assert "no trial events topic '/nothing'" in capsys.readouterr().err
    assert main([*base, "--out", str(tmp_path / "given"), "--start", "0.2", "--end", "0.9",
                 "--outcome", "success"]) == 0
    s = json.loads((tmp_path / "given" / "lab.recorded.summary.json").read_text())
    # log start 100 s (first message); 0.2 -> 0.9 s after it: 0.7 s
    assert s["outcome"] == "success" and s["completion_time_s"] == pytest.approx(0.7, abs=1e-9)
    assert s["outcome_source"] == "command line" and s["counterfactual"] is False
    tt = build_trial_table([("n", json.loads((tmp_path / "none" / "lab.recorded.summary.json")
                                             .read_text())), ("g", s)], StudyParams())
    assert len(tt.table) == 1 and tt.table.at[0, "completion_time_s"] == pytest.approx(0.7)
    assert tt.table.at[0, "mode"] == "SA-CBF" and tt.table.at[0, "outcome_source"] == "command line"
    assert "no 'start' in the trial events" in tt.excluded.at[0, "reason"]
    for bad, match in [(["--end", "2"], "--end and --outcome need --start"),
                       (["--start", "1", "--end", "0.5", "--outcome", "failure"], "is before --start")]:
        assert main([*base, "--out", str(tmp_path / "x"), *bad]) == 2
        assert match in capsys.readouterr().err


def test_missing_depth_is_warned_and_counted(tmp_path, capsys):
    write_synthetic_log(tmp_path / "nodepth.mcap", "mcap", seconds=0.5, seed=5)
    (tmp_path / "topics.toml").write_text(
        '[cameras.left]\ndepth = "/left_camera/depth/none"\n')
    assert main(["replay", str(tmp_path / "nodepth.mcap"), "--topics", str(tmp_path / "topics.toml"),
                 "--mode", "pt", "--out", str(tmp_path / "o")]) == 0
    err = capsys.readouterr().err
    assert "camera 'left': no depth topic '/left_camera/depth/none', so every observation" in err
    s = json.loads((tmp_path / "o" / "nodepth.pt.summary.json").read_text())
    assert s["observations"] == 5 and s["empty_observations"] == 5
    assert any("all 5 observations were empty" in w for w in s["warnings"])


def test_meta_topic_and_manifest_merge(tmp_path):
    from assistdlo.sim.recorder import record_trial

    rec = record_trial(tmp_path / "m.bag", "bag", seed=2, duration_s=0.8, rope="Green",
                       meta={"participant": "P1", "expertise": "naive", "mode": "VA", "trial": 3})
    s = replay_trial(rec.path, tmp_path / "o", mode="recorded",
                     meta={"log": "m.bag", "participant": "P2"}, meta_source="manifest x.csv row 1")
    assert s["meta"] == {"participant": "P2", "expertise": "naive", "mode": "VA", "trial": 3,
                         "rope": "Green"}
    assert s["meta_sources"] == {"participant": "manifest x.csv row 1", "expertise": "topic /trial/meta",
                                 "mode": "topic /trial/meta", "trial": "topic /trial/meta",
                                 "rope": "topic /trial/meta"}
    row = build_trial_table([("s", s)], StudyParams()).table.iloc[0]
    assert (row["participant"], row["mode"], row["recorded_mode"], row["order"]) == ("P2", "VA", "PT", 3)


def test_summaries_with_trial_columns_pass_through():
    """Hand-made summaries that already hold a trial's columns (as schema.trials_from_summaries reads)."""
    flat = {"participant_id": "P3", "expertise": "expert", "mode": "sa-lb", "rope": "red",
            "trial_index": 2, "completion_time_s": 31.5, "safety_stop_count": 0, "outcome": "success"}
    t = build_trial_table([("f.json", flat)], StudyParams()).table
    assert t.loc[0, ["participant", "mode", "rope", "order", "completion_time_s", "success"]].tolist() == \
        ["P3", "SA-LB", "Red", 2, 31.5, True]
    # the log's length is never taken for a completion time (the bug of issue 12)
    flat = {**flat, "duration_s": 40.0}
    del flat["completion_time_s"]
    t = build_trial_table([("g.json", flat)], StudyParams()).table
    assert "completion_time_s" not in t.columns or t["completion_time_s"].isna().all()


def test_trials_cli_errors(tmp_path, capsys):
    assert main(["trials", str(tmp_path / "none"), "--out", str(tmp_path / "t.csv")]) == 2
    assert "does not exist" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main(["trials", str(tmp_path / "empty"), "--out", str(tmp_path / "t.csv")]) == 2
    assert "no *.summary.json in" in capsys.readouterr().err
    (tmp_path / "empty" / "x.summary.json").write_text("[1]")
    assert main(["trials", str(tmp_path / "empty"), "--out", str(tmp_path / "t.csv")]) == 2
    assert "must be a JSON object" in capsys.readouterr().err


def test_a_single_replay_can_show_progress(tmp_path, monkeypatch):
    import assistdlo.replay.run as R

    log = write_synthetic_log(tmp_path / "p.bag", "bag", seconds=0.3, seed=6)
    seen = []
    real = R._progress

    def spy(show, name, total):
        seen.append((show, name, total))
        return real(show, name, total)

    monkeypatch.setattr(R, "_progress", spy)
    replay_trial(tmp_path / "p.bag", tmp_path / "o", mode="pt", progress=True)
    assert seen == [(True, "p", log.n_messages)]  # the bar runs over every message of the log


def test_batch_lists_logs_without_rows_and_rows_without_logs(tmp_path, capsys):
    for i in (1, 2):
        write_synthetic_log(tmp_path / "logs" / f"s{i}.bag", "bag", seconds=0.3, seed=i)
    (tmp_path / "m.csv").write_text("log,participant,rope,mode\ns1,P1,Blue,PT\ns9.bag,P9,Blue,PT\n")
    assert main(["replay", str(tmp_path / "logs"), "--manifest", str(tmp_path / "m.csv"),
                 "--mode", "recorded", "--out", str(tmp_path / "runs")]) == 0
    err = capsys.readouterr().err
    assert f"no manifest row for {(tmp_path / 'logs' / 's2.bag').resolve()}" in err
    assert "manifest row 2 names no log given: 's9.bag'" in err
    assert main(["trials", str(tmp_path / "runs"), "--out", str(tmp_path / "t.csv")]) == 0
    out = capsys.readouterr().out
    # s2 replays (its recorded mode is known: pt) but cannot be tabulated without its person
    assert "1 trials of 1 participants" in out
    assert "excluded s2.bag trial 1 (s2.recorded.summary.json): no participant, rope (give" in out


_EVENT = st.tuples(st.floats(0, 1000, allow_nan=False), st.sampled_from(
    ["start", "success", "failure", "safety_stop", "pause"]))


@settings(max_examples=200, deadline=None)
@given(st.lists(_EVENT, max_size=30), st.floats(1, 500), st.integers(1, 4))
def test_segmentation_invariants(events, limit, k_fail):
    events = sorted(events, key=lambda e: e[0])
    tr = segment_trials(events, time_limit_s=limit, safety_stops_for_failure=k_fail, log_end_s=1000.0)
    assert len(tr) == sum(e == "start" for _, e in events)  # one trial per start
    for t in tr:
        if t["excluded"]:
            assert t["success"] is None and t["completion_time_s"] is None
            continue
        assert 0.0 <= t["completion_time_s"] <= limit and t["start_s"] <= t["end_s"] <= t["start_s"] + limit
        if t["success"]:
            assert t["completion_time_s"] == pytest.approx(t["end_s"] - t["start_s"], abs=1e-9)
            assert t["failure_reason"] == "" and t["safety_stops"] < k_fail
        else:
            assert t["completion_time_s"] == limit and t["failure_reason"] in (
                "operator", "time_limit", "safety_stops")


@settings(max_examples=100, deadline=None)
@given(st.text(alphabet=st.characters(codec="utf-8", exclude_categories=["Cs"]), max_size=200))
def test_any_manifest_text_parses_or_is_one_clear_error(tmp_path_factory, text):
    p = tmp_path_factory.mktemp("m") / "m.csv"
    p.write_text(text, encoding="utf-8")
    try:
        m = Manifest.read(p)
    except InputError as err:
        assert "manifest" in str(err)
    else:
        assert all(r.log for r in m.rows)


def test_recorded_mode_falls_back_to_the_trial_condition(tmp_path, capsys):
    write_synthetic_log(tmp_path / "lab.bag", "bag", seconds=0.4, seed=8)
    (tmp_path / "topics.toml").write_text('mode = "/no/mode"\n')  # a lab bag without the mode topic
    base = ["replay", str(tmp_path / "lab.bag"), "--topics", str(tmp_path / "topics.toml"),
            "--mode", "recorded", "--out", str(tmp_path / "o")]
    assert main(base) == 2
    assert "--mode recorded needs the mode topic '/no/mode'" in capsys.readouterr().err
    (tmp_path / "m.csv").write_text("log,participant,rope,mode\nlab,P1,Blue,Sa-Cbf\n")
    assert main([*base, "--manifest", str(tmp_path / "m.csv")]) == 0
    s = json.loads((tmp_path / "o" / "lab.recorded.summary.json").read_text())
    assert s["recorded_mode"] == "sa-cbf" and s["counterfactual"] is False
    assert s["qp_corrections"] >= 0 and s["meta"]["mode"] == "Sa-Cbf"
    row = build_trial_table([("s", s)], StudyParams()).table.iloc[0]
    assert (row["mode"], row["recorded_mode"]) == ("SA-CBF", "SA-CBF")


def test_stats_from_summaries_lists_the_excluded_trials(tmp_path, capsys):
    from assistdlo.analysis.cli import main as stats_main
    from assistdlo.analysis.schema import trials_from_summaries

    runs = tmp_path / "runs"
    runs.mkdir()
    no_start = {"mode": "sa-cbf", "recorded_mode": "sa-cbf", "inputs": ["a.bag"],
                "trial_events": [{"t_s": 3.0, "event": "success"}], "meta": {"participant": "P1"}}
    (runs / "a.sa-cbf.summary.json").write_text(json.dumps(no_start))
    left_out: list[dict] = []
    with pytest.raises(InputError, match=r"no usable trial \(1 excluded; .*no 'start'"):
        trials_from_summaries([runs], StudyParams(), excluded=left_out)
    assert [r["summary"] for r in left_out] == [str(runs / "a.sa-cbf.summary.json")]
    assert stats_main(["--summaries", str(runs), "--out", str(tmp_path / "rep")]) == 2
    err = capsys.readouterr().err
    assert "no usable trial" in err and "Traceback" not in err


# --- review fixes (issue 12 review) -------------------------------------------------------------

def _summary(events, *, mode="recorded", recorded="pt", cf=False, sha="a" * 64, log="t1.bag",
             start=1000.0, end=1020.0, cond=None, **meta):
    """A replay summary as `assistdlo replay` writes it (the keys the trial table reads);
    ``cond`` is the manifest's condition (meta ``mode``)."""
    return {"mode": mode, "recorded_mode": recorded, "counterfactual": cf, "inputs": [log],
            "log_start_s": start, "log_end_s": end, "replay_key": {"input_sha256": sha},
            "trial_events": [{"t_s": t, "event": e} for t, e in events],
            "meta": {"participant": "P1", "rope": "Blue", **({"mode": cond} if cond else {}), **meta}}


_OK = [(1000.0, "start"), (1010.0, "success")]


def test_logs_with_one_file_name_in_two_folders_are_two_trials(tmp_path, capsys):
    # two participants' t1.bag (different content): two trials, not one
    a = _summary(_OK, sha="a" * 64, participant="P1")
    b = _summary(_OK, sha="b" * 64, participant="P2")
    tt = build_trial_table([("siteA/t1.recorded.summary.json", a), ("siteB/t1.recorded.summary.json", b)],
                           StudyParams())
    assert tt.table["participant"].tolist() == ["P1", "P2"] and tt.excluded.empty
    # the same recording replayed twice (same content hash) is one trial, wherever its summaries are
    tt = build_trial_table([("x/t1.recorded.summary.json", a), ("y/t1.recorded.summary.json", a)],
                           StudyParams())
    assert len(tt.table) == 1 and "already in the table from x/t1" in tt.excluded.at[0, "reason"]
    # hand-made summaries without a content hash: the summary's folder tells them apart
    for s in (a, b):
        del s["replay_key"]
    tt = build_trial_table([("p01/t1.s.json", a), ("p02/t1.s.json", b)], StudyParams())
    assert tt.table["participant"].tolist() == ["P1", "P2"]
    # through the CLI, as the reviewer ran it: runs/p01 runs/p02
    for d, s in (("p01", a), ("p02", b)):
        (tmp_path / d).mkdir()
        (tmp_path / d / "t1.recorded.summary.json").write_text(json.dumps(s))
    assert main(["trials", str(tmp_path / "p01"), str(tmp_path / "p02"), "--out",
                 str(tmp_path / "t.csv")]) == 0
    assert "2 trials of 2 participants" in capsys.readouterr().out


def test_a_counterfactual_replay_never_replaces_the_real_row():
    # recorded under VA, replayed with --mode va (real) and --mode pt (counterfactual): the
    # counterfactual's summary name sorts first, the real row must still be the table's
    va = _summary(_OK, mode="va", recorded="va", cond="VA")
    pt = {**va, "mode": "pt", "counterfactual": True}
    rec = {**va, "mode": "recorded"}
    P = StudyParams()
    one = build_trial_table([("r/t1.pt.summary.json", pt), ("r/t1.va.summary.json", va)], P).table
    assert one[["replay_mode", "counterfactual"]].values.tolist() == [["VA", False]]
    both = build_trial_table([("r/t1.pt.summary.json", pt), ("r/t1.va.summary.json", va)], P,
                             allow_counterfactual=True)
    assert both.table[["mode", "replay_mode", "counterfactual", "summary"]].values.tolist() == [
        ["VA", "VA", False, "r/t1.va.summary.json"], ["VA", "PT", True, "r/t1.pt.summary.json"]]
    # two real replays of the trial are one row: the --mode recorded one
    tt = build_trial_table([("r/t1.va.summary.json", va), ("r/t1.recorded.summary.json", rec),
                            ("r/t1.pt.summary.json", pt)], P, allow_counterfactual=True)
    assert tt.table["replay_mode"].tolist() == ["recorded", "PT"]
    assert tt.excluded["summary"].tolist() == ["r/t1.va.summary.json"]


def test_the_design_time_limit_counts_failures_in_trials_and_stats(tmp_path, capsys):
    from assistdlo.analysis.cli import main as stats_main

    runs = tmp_path / "runs"
    runs.mkdir()
    k = 0
    for p, group in (("P1", "naive"), ("P2", "expert"), ("P3", "naive"), ("P4", "expert")):
        for m in ("pt", "sa-cbf"):
            for rope in ("Blue", "Green"):
                k += 1
                ev = [(1000.0, "start"), (1000.0 + 5 + k, "failure" if k % 3 == 0 else "success")]
                s = _summary(ev, recorded=m, sha=f"{k:064x}", log=f"{p}_{m}_{rope}.bag", end=1300.0,
                             participant=p, expertise=group, rope=rope, cond=m.upper())
                (runs / f"{p}_{m}_{rope}.recorded.summary.json").write_text(json.dumps(s))
    (tmp_path / "d.toml").write_text('conditions = ["PT", "SA-CBF"]\ntime_limit_s = 100\n')
    assert main(["trials", str(runs), "--out", str(tmp_path / "t.csv"), "--design",
                 str(tmp_path / "d.toml")]) == 0
    t = list(csv.DictReader((tmp_path / "t.csv").open()))
    # failures count as the design's 100 s, not study.time_limit_s's 180 s
    assert sorted({float(r["completion_time_s"]) for r in t if r["success"] == "False"}) == [100.0]
    capsys.readouterr()
    assert stats_main(["--summaries", str(runs), "--design", str(tmp_path / "d.toml"), "--out",
                       str(tmp_path / "rep")]) == 0, capsys.readouterr().err
    cells = json.loads((tmp_path / "rep" / "tables.json").read_text())
    assert "valid is (0, 100]" not in json.dumps(cells)


@pytest.mark.parametrize("events,match", [
    ("start at 0", r"x\.pt\.summary\.json'?: trial_events must be a list .* got str"),
    ([{"event": "start"}], r"trial_events\[0\] must be an object with keys 't_s' and 'event'"),
    ([{"t_s": "abc", "event": "start"}], r"trial_events\[0\]\.t_s: .*finite number.*'abc'"),
    ([{"t_s": 0, "event": "start"}, {"t_s": float("nan"), "event": "success"}],
     r"trial_events\[1\]\.t_s: .*finite number of seconds, got nan"),
    ([{"t_s": True, "event": "start"}], r"trial_events\[0\]\.t_s: .*got True"),
    ([{"t_s": 0, "event": 3}], r"trial_events\[0\]\.event must be a name \(text\), got 3"),
])
def test_malformed_trial_events_are_one_error_naming_the_file(tmp_path, capsys, events, match):
    s = {"mode": "pt", "recorded_mode": "pt", "inputs": ["x.bag"], "trial_events": events,
         "meta": {"participant": "P1", "rope": "Blue"}}
    with pytest.raises(InputError, match=match):
        build_trial_table([("runs/x.pt.summary.json", s)], StudyParams())
    (tmp_path / "x.pt.summary.json").write_text(json.dumps(s))  # NaN as JSON's NaN
    assert main(["trials", str(tmp_path), "--out", str(tmp_path / "t.csv")]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and re.search(match, err) and str(tmp_path / "x.pt") in err


def test_event_times_must_be_finite():
    for bad in (float("nan"), float("inf")):
        with pytest.raises(InputError, match=r"trial event time must be a finite number of seconds"):
            segment_trials([(0.0, "start"), (bad, "success")], **RULES)


def test_a_success_at_its_start_or_an_override_past_the_log_is_excluded():
    P = StudyParams()
    # --start 0 --end 0 --outcome success: a TCT of 0 s would poison the statistics
    s = _summary([], start=100.0, end=101.0)
    del s["trial_events"]
    zero = {**s, "outcome_override": {"start_s": 0.0, "end_s": 0.0, "outcome": "success",
                                      "source": "command line"}}
    tt = build_trial_table([("z.json", zero)], P)
    assert tt.table.empty and "a completion time of 0 s is not a trial" in tt.excluded.at[0, "reason"]
    assert segment_trials([(5.0, "start"), (5.0, "success")], **RULES)[0]["success"] is None
    # --end 3 s into a log of 1 s: not this recording
    late = {**s, "outcome_override": {"start_s": 0.5, "end_s": 3.0, "outcome": "success",
                                      "source": "command line"}}
    tt = build_trial_table([("l.json", late)], P)
    assert tt.table.empty
    assert tt.excluded.at[0, "reason"] == ("command line: --start/--end 3.000 s is past the log's end "
                                           "(1.000 s after its first message)")
    ok = {**s, "outcome_override": {"start_s": 0.25, "end_s": 0.75, "outcome": "success"}}
    assert build_trial_table([("o.json", ok)], P).table.at[0, "completion_time_s"] == 0.5


def test_a_condition_that_contradicts_the_recorded_mode_is_flagged(tmp_path, capsys):
    sham = _summary(_OK, recorded="pt", cond="SA-CBF", sha="1" * 64, log="a.bag")
    same = _summary(_OK, recorded="sa-cbf", cond="Sa-Cbf", sha="2" * 64, log="b.bag")
    unknown = _summary(_OK, recorded=None, cond="SA-CBF", sha="3" * 64, log="c.bag")
    t = build_trial_table([("a.json", sham), ("b.json", same), ("c.json", unknown)], StudyParams()).table
    assert t[["log", "mode", "condition_mismatch"]].values.tolist() == [
        ["a.bag", "SA-CBF", True], ["b.bag", "SA-CBF", False], ["c.bag", "SA-CBF", False]]
    assert t["recorded_mode"].tolist()[:2] == ["PT", "SA-CBF"] and pd.isna(t.at[2, "recorded_mode"])
    for name, s in (("a", sham), ("b", same)):
        (tmp_path / f"{name}.recorded.summary.json").write_text(json.dumps(s))
    assert main(["trials", str(tmp_path), "--out", str(tmp_path / "t.csv")]) == 0
    out = capsys.readouterr().out
    assert "warning: 1 trial(s) were recorded under another mode than their condition" in out
    assert "a.bag: condition 'SA-CBF', recorded mode 'PT'" in out and "b.bag:" not in out


def test_an_empty_run_leaves_no_stale_table(tmp_path, capsys):
    (tmp_path / "runs").mkdir()
    (tmp_path / "runs" / "a.recorded.summary.json").write_text(json.dumps(_summary([(3.0, "success")])))
    out = tmp_path / "t.csv"
    out.write_text("log,participant\nold.bag,P9\n")
    assert main(["trials", str(tmp_path / "runs"), "--out", str(out)]) == 2
    assert "no trial could be tabulated" in capsys.readouterr().err
    assert pd.read_csv(out).empty and out.read_text().startswith("log,participant,expertise,rope,mode")


def test_the_table_is_written_in_the_format_of_its_suffix(tmp_path, capsys):
    (tmp_path / "runs").mkdir()
    s = _summary(_OK, trial=3)
    (tmp_path / "runs" / "a.recorded.summary.json").write_text(json.dumps(s))
    assert main(["trials", str(tmp_path / "runs"), "--out", str(tmp_path / "t.parquet")]) == 0
    assert (tmp_path / "t.parquet").read_bytes()[:4] == b"PAR1"
    t = pd.read_parquet(tmp_path / "t.parquet")
    assert t[["participant", "completion_time_s", "success"]].values.tolist() == [["P1", 10.0, True]]
    assert main(["trials", str(tmp_path / "runs"), "--out", str(tmp_path / "t.xlsx")]) == 2
    assert "--out '" + str(tmp_path / "t.xlsx") + "': unknown table format '.xlsx'; valid are " \
        "'.csv' or '.parquet'" in capsys.readouterr().err
    assert not (tmp_path / "t.xlsx").exists()


def test_manifest_headers_and_row_lengths(tmp_path):
    p = tmp_path / "m.csv"
    p.write_text("Log, Participant ,MODE,Session\nt1.bag,P1,PT,am\n\nt2.bag,P2,VA,pm\n")
    m = Manifest.read(p)
    assert [r.values for r in m.rows] == [{"log": "t1.bag", "participant": "P1", "mode": "PT",
                                           "Session": "am"},
                                          {"log": "t2.bag", "participant": "P2", "mode": "VA",
                                           "Session": "pm"}]
    for text, match in [
            ("log,participant\nt1.bag,P1\nt2.bag,P2,extra\n",
             r"m\.csv' row 2 \(line 3\): 3 fields, the header has 2 \('log' or 'participant'\)"),
            ("log,participant,rope\nt1.bag,P1\n", r"row 1 \(line 2\): 2 fields, the header has 3"),
            ("log,Log\nt1,t2\n", r"column\(s\) 'log' named twice in the header"),
            ("log;participant\nt1;P1\n", r"no 'log' column .*; the manifest is comma-separated, not ';'"),
            ("log,start_s,end_s,outcome\nx,1.5,1.5,success\n",
             r"row 1 \(line 2\): a success needs end_s after start_s \(got 1\.5 and 1\.5")]:
        p.write_text(text)
        with pytest.raises(InputError, match=match):
            Manifest.read(p)
    p.write_text("log,start_s,end_s,outcome\nx,1.5,1.5,failure\n")  # a failure at once is a failure
    assert Manifest.read(p).rows[0].values["end_s"] == "1.5"


def test_hand_made_trial_rows_in_two_folders_are_two_trials():
    flat = {"participant": "P1", "mode": "PT", "rope": "Blue", "success": True,
            "completion_time_s": 12.5, "inputs": ["t1.bag"]}
    tt = build_trial_table([("a/t1.json", flat), ("b/t1.json", {**flat, "participant": "P2"})],
                           StudyParams())
    assert tt.table["participant"].tolist() == ["P1", "P2"] and tt.excluded.empty
    # without order, trial or start time the order is the rows' rank within the participant
    assert tt.table["order"].tolist() == [1, 1]
