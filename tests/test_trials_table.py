"""Trial events -> trials -> the study table; manifests; outcome flags; counterfactual honesty.

Expected values are computed by hand from the events in each test (cited in comments).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from assistdlo.analysis.trialtable import build_trial_table, segment_trials
from assistdlo.cli import main
from assistdlo.errors import InputError
from assistdlo.io.readers import open_log
from assistdlo.io.replay import replay_trial
from assistdlo.io.synthetic import write_synthetic_log
from assistdlo.io.trial import Manifest
from assistdlo.params import load_params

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
    # unless asked: then both replays of the one trial are there once (the recorded one)
    assert main(["trials", str(d / "runs"), "--out", str(d / "all.csv"), "--allow-counterfactual"]) == 0
    assert "already in the table" in capsys.readouterr().out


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
                                             .read_text())), ("g", s)], load_params())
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
    row = build_trial_table([("s", s)], load_params()).table.iloc[0]
    assert (row["participant"], row["mode"], row["recorded_mode"], row["order"]) == ("P2", "VA", "PT", 3)


def test_summaries_with_trial_columns_pass_through():
    """Hand-made summaries that already hold a trial's columns (as schema.trials_from_summaries reads)."""
    flat = {"participant_id": "P3", "expertise": "expert", "mode": "sa-lb", "rope": "red",
            "trial_index": 2, "completion_time_s": 31.5, "safety_stop_count": 0, "outcome": "success"}
    t = build_trial_table([("f.json", flat)], load_params()).table
    assert t.loc[0, ["participant", "mode", "rope", "order", "completion_time_s", "success"]].tolist() == \
        ["P3", "SA-LB", "Red", 2, 31.5, True]
    # the log's length is never taken for a completion time (the bug of issue 12)
    flat = {**flat, "duration_s": 40.0}
    del flat["completion_time_s"]
    t = build_trial_table([("g.json", flat)], load_params()).table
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
    import assistdlo.io.replay as R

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
    row = build_trial_table([("s", s)], load_params()).table.iloc[0]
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
        trials_from_summaries([runs], load_params(), excluded=left_out)
    assert [r["summary"] for r in left_out] == [str(runs / "a.sa-cbf.summary.json")]
    assert stats_main(["--summaries", str(runs), "--out", str(tmp_path / "rep")]) == 2
    err = capsys.readouterr().err
    assert "no usable trial" in err and "Traceback" not in err
