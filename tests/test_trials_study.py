"""Done-when of the trial-table chain: the README's "Your own study" walk-through, run as written.

A study of its own (8 logs: 7 ROS 1 bags from `sim record`, 1 ROS 2 bag; 2 participants x 2
conditions x 2 ropes) plus a manifest -> replay -> `assistdlo trials` -> `assistdlo-stats`.
Reference values are the logs' own `/trial/events`, read back with the real readers.
"""

from __future__ import annotations

import csv
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from assistdlo.io.readers import open_log

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
pytestmark = pytest.mark.slow


def _walkthrough() -> str:
    text = README.read_text(encoding="utf-8")
    section = text[text.index("## Your own study"):]
    section = section[:section.index("\n## ", 3)]
    return re.search(r"```bash\n(.*?)```", section, re.S).group(1)


def _bash(script: str, cwd: Path) -> str:
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}",
               MUJOCO_GL="osmesa", PYOPENGL_PLATFORM="osmesa")
    proc = subprocess.run(["bash", "-e", "-c", script], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc.stdout + proc.stderr


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    d = tmp_path_factory.mktemp("study")
    out = _bash(_walkthrough(), d)
    return d, out


def _events(log: Path) -> list[tuple[float, str]]:
    with open_log(log) as r:
        return [(m.log_time, m.msg.data) for m in r.messages(["/trial/events"])]


def test_walkthrough_builds_the_table_from_the_logs(study):
    d, out = study
    logs = [*sorted((d / "logs").glob("*.bag")), d / "logs" / "P02_SA-CBF_Green"]
    assert len(logs) == 8 and (logs[-1] / "metadata.yaml").exists()  # one ROS 2 bag
    assert "8 trials: 8 replayed, 0 up to date, 0 failed" in out
    table = pd.read_csv(d / "trials.csv", dtype={"participant": str})
    assert len(table) == 8
    # TCT = the logs' own success - start (1 ms); a failure is the time limit
    for log in logs:
        row = table[table["log"] == log.name].iloc[0]
        ev = dict((e, t) for t, e in _events(log))
        if "success" in ev:
            assert row["success"] and row["completion_time_s"] == pytest.approx(
                ev["success"] - ev["start"], abs=1e-3)
        else:
            assert not row["success"] and row["completion_time_s"] == 180.0
            assert row["failure_reason"] == "operator"
    # by hand: sim record's operator succeeds at 0.97 x --duration (1.1 ... 1.7 s), one fails
    assert sorted(table["completion_time_s"].round(3)) == [1.067, 1.164, 1.261, 1.358, 1.455, 1.552,
                                                           1.649, 180.0]
    # the manifest's metadata, conditions matched case-insensitively, extra columns kept
    with open(d / "manifest.csv", newline="") as fh:
        manifest = {r["log"]: r for r in csv.DictReader(fh)}
    for r in table.itertuples(index=False):
        m = manifest.get(r.log) or manifest[Path(r.log).stem]
        assert (r.participant, r.expertise, r.rope, str(r.trial), r.session) == \
            (m["participant"], m["expertise"], m["rope"], m["trial"], m["session"])
        assert r.mode == m["mode"].upper() and r.replay_mode == "recorded" and r.recorded_mode == "PT"
        assert r.order == int(m["trial"]) and not r.counterfactual
    summary = json.loads((d / "runs" / "P02_PT_Blue.recorded.summary.json").read_text())
    assert summary["meta_sources"]["participant"].startswith("manifest manifest.csv row 5")
    assert summary["meta_sources"]["rope"].startswith("manifest")  # over /trial/meta's rope
    # the prompts step: frame, prompts and overlay for the bag (its mask covers the rope)
    doc = json.loads((d / "check.prompts.json").read_text())
    assert doc[0]["camera"] == "left" and len(doc[0]["points"]) == 4
    assert (d / "check.prompt_left.png").exists() and (d / "check.prompt_left.overlay.png").exists()
    assert re.search(r"colour model finds \d{3,} rope pixels", out)
    # the stats report from it
    assert (d / "report" / "report.md").exists() and (d / "report" / "tables.json").exists()
    doc = json.loads((d / "report" / "tables.json").read_text())
    assert doc["meta"]["n_trials"] == 8 and doc["meta"]["n_participants"] == 2


def test_another_mode_and_other_params_replay_again(study):
    d, _ = study
    again = _bash("assistdlo replay logs/ --manifest manifest.csv --mode recorded --out runs", d)
    assert "8 trials: 0 replayed, 8 up to date" in again
    sweep = _bash("assistdlo replay logs/ --manifest manifest.csv --mode sa-cbf --out runs", d)
    assert "8 trials: 8 replayed, 0 up to date" in sweep
    names = {p.name for p in (d / "runs").glob("*.summary.json")}
    assert len(names) == 16 and {"P01_PT_Blue.recorded.summary.json",
                                 "P01_PT_Blue.sa-cbf.summary.json"} <= names
    with open(d / "runs" / "index.csv", newline="") as fh:
        index = list(csv.DictReader(fh))
    assert sorted({r["mode"] for r in index}) == ["recorded", "sa-cbf"] and len(index) == 16
    cf = json.loads((d / "runs" / "P01_PT_Blue.sa-cbf.summary.json").read_text())
    assert cf["counterfactual"] is True and cf["outcome_source"] == "recorded events"
    # the mode sweep still tabulates its recorded-mode rows; the counterfactual ones are listed
    out = _bash("assistdlo trials runs --out t2.csv --design design.toml", d)
    assert "8 trials of 2 participants" in out and "8 excluded" in out and "counterfactual" in out
    assert pd.read_csv(d / "t2.csv")["replay_mode"].eq("recorded").all()
    (d / "p.toml").write_text("[replay]\nscene_rate_hz = 5.0\n")
    changed = _bash("assistdlo replay logs/ --manifest manifest.csv --mode recorded --out runs "
                    "--params p.toml", d)
    assert "8 trials: 8 replayed, 0 up to date" in changed
    # a changed manifest row replays that log only
    text = (d / "manifest.csv").read_text().replace("P01_PT_Blue.bag,P01,expert,Blue,PT,1,am",
                                                      "P01_PT_Blue.bag,P01,expert,Blue,PT,1,eve")
    (d / "manifest.csv").write_text(text)
    one = _bash("assistdlo replay logs/ --manifest manifest.csv --mode recorded --out runs "
                "--params p.toml", d)
    assert "8 trials: 1 replayed, 7 up to date" in one
