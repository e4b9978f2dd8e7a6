"""The in-silico study end to end: tiny design -> logs -> replay -> trials -> stats, and a failing operator."""

from __future__ import annotations

import os

import numpy as np
import pandas as pd
import pytest

from assistdlo.ropes import data_dir
from assistdlo.study.design import load_design, trial_specs
from assistdlo.study.simulate import read_manifest, simulate
from assistdlo.study.trial import run_trial
from tests.test_online_record import _replayed_commands

os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

TINY = data_dir() / "insilico" / "tiny.toml"


@pytest.mark.slow
def test_tiny_design_end_to_end(tmp_path):
    from assistdlo.study.report import make_report

    design = load_design(TINY)
    runs, out = tmp_path / "runs", tmp_path / "report"
    res = simulate(design, runs, workers=1)
    assert (res["trials"], res["ran"], res["failed"]) == (4, 4, 0)
    again = simulate(design, runs, workers=1)  # resumable: nothing left to do
    assert (again["ran"], again["skipped"]) == (0, 4)
    rows = {r["log"]: r for r in read_manifest(runs / "manifest.csv")}
    assert len(rows) == 4 and all((runs / log).is_file() for log in rows)

    sens = tmp_path / "sensitivity.md"
    sens.write_text("Sensitivity (a test table).\n\n| assumption | factor |\n|---|---|\n| visual_depth_factor | x0.5 |\n")
    make_report(runs, out, sensitivity=sens)
    trials = pd.read_csv(out / "trials.csv")
    # the table's rows are the logs, with the logs' metadata and outcomes
    assert sorted(trials["log"]) == sorted(rows)
    for t in trials.itertuples():
        m = rows[t.log]
        assert (t.participant, t.expertise, t.rope) == (m["participant"], m["expertise"], m["rope"])
        assert t.mode.lower() == m["mode"] and t.recorded_mode.lower() == m["mode"]
        # success is the simulator's crossing count at the end
        assert bool(t.success) == (int(m["crossings_end"]) == 0) == (m["success_sim"] == "True")
        if t.success:
            assert t.completion_time_s == pytest.approx(float(m["tct_sim_s"]), abs=1e-6)
            assert t.completion_time_s <= design.time_limit_s
        else:
            assert t.completion_time_s == design.time_limit_s and int(m["crossings_start"]) >= 1
    assert int(trials["participant"].nunique()) == 2
    report = (out / "report.md").read_text()
    assert "simulated participants" in report and "oracle" in report
    assert "## Sensitivity to the frozen assumptions" in report and "| visual_depth_factor | x0.5 |" in report
    for f in ("fig_disturbance.png", "fig_success_tct.png", "tables.csv", "directions.csv", "disturbance.csv"):
        assert (out / f).stat().st_size > 0
    assert (out / "stats").is_dir() and any((out / "stats").iterdir())
    table = pd.read_csv(out / "tables.csv")
    allm = table[(table.expertise == "all") & (table.rope == "all") & (table["mode"] != "all")]
    assert int(allm.trials.sum()) == 4 and int(allm.successes.sum()) == int(trials.success.sum())

    # `--mode recorded` replays reproduce the runner's commands: re-run the shortest trial in
    # process (deterministic: the same log) keeping every command sent, compare with the replay
    spec = min(trial_specs(design), key=lambda s: float(rows[f"{s['name']}.mcap"]["sim_s"]))
    again_dir = tmp_path / "again"
    again_dir.mkdir()
    res1 = run_trial(spec, again_dir, keep_commands=True)
    assert res1.events == [(e[0], e[1]) for e in res1.events] and res1.crossings_end == int(
        rows[f"{spec['name']}.mcap"]["crossings_end"])
    sent = {(c.arm, round(c.stamp * 1e9)): np.concatenate([c.pose.position, c.pose.quaternion])
            for c in res1.commands}
    replayed = _replayed_commands(out / "replay" / f"{spec['name']}.recorded.mcap")
    assert set(replayed) == set(sent)
    err = max(float(np.max(np.abs(replayed[k] - sent[k]))) for k in sent)
    assert err <= 1e-9, err


@pytest.mark.slow
def test_an_operator_who_misses_the_rope_fails_its_trials(tmp_path):
    # aiming error (std 0.25 m per axis) far larger than the rope's spacing (a few cm)
    design = load_design(data={
        "participants": {"naive": 1}, "modes": ["pt"], "ropes": ["Green"], "seed": 5, "time_limit_s": 12.0,
        "perception": "oracle",
        "params": {"online": {"sim_width_px": 160, "sim_height_px": 90},
                   "insilico": {"naive_grasp_error_m": 0.25, "participant_spread": 0.0, "naive_p_under": 0.0}}})
    for spec in trial_specs(design):
        res = run_trial(spec, tmp_path)
        assert not res.success and res.crossings_end >= 1, res
        assert res.moves >= 1 and res.tct_s is None
        assert [n for _, n in res.events] == ["start", "failure"]


@pytest.mark.slow
def test_dask_runs_the_same_trials_as_this_process(tmp_path):
    distributed = pytest.importorskip("distributed")
    design = load_design(data={
        "participants": {"expert": 1}, "modes": ["pt"], "ropes": ["Green"], "seed": 9, "time_limit_s": 2.0,
        "params": {"online": {"sim_width_px": 160, "sim_height_px": 90}}})
    here = simulate(design, tmp_path / "here", workers=1)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        there = simulate(design, tmp_path / "dask", dask=cluster.scheduler_address)
    assert here["failed"] == there["failed"] == 0 and there["ran"] == 1
    a, b = read_manifest(tmp_path / "here" / "manifest.csv"), read_manifest(tmp_path / "dask" / "manifest.csv")
    drop = ("wall_s", "cpu_s")
    assert [{k: v for k, v in r.items() if k not in drop} for r in a] == \
        [{k: v for k, v in r.items() if k not in drop} for r in b]


def test_a_missing_sensitivity_table_is_one_clear_error(tmp_path):
    from assistdlo.errors import InputError
    from assistdlo.study.report import make_report

    with pytest.raises(InputError, match=r"--sensitivity '.*nothing\.md': cannot read it"):
        make_report(tmp_path, tmp_path / "out", sensitivity=tmp_path / "nothing.md")
