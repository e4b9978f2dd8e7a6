"""The CLI skeleton: every subcommand registers, errors exit 2 with one line."""

from __future__ import annotations

import json

from assistdlo.cli import available_commands, build_parser, main


def test_every_subcommand_is_registered():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert set(available_commands()) == set(sub.choices)
    assert {"demo", "params"} <= set(sub.choices)


def test_params_json(capsys):
    assert main(["params", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert any(r["name"] == "gamma" and r["value"] == 100.0 for r in rows)


def test_bad_params_file_exits_2(capsys, tmp_path):
    assert main(["params", "--params", str(tmp_path / "missing.toml")]) == 2
    err = capsys.readouterr().err
    assert "missing.toml" in err and err.count("\n") == 1


def test_demo_rejects_an_unknown_step(capsys, tmp_path):
    assert main(["demo", "--out", str(tmp_path / "o"), "--only", "bogus"]) == 2
    err = capsys.readouterr().err
    assert "--only 'bogus' is not a demo step; valid steps are 'parameters'" in err
    assert not (tmp_path / "o").exists()


def test_demo_parameters_step(tmp_path):
    assert main(["demo", "--out", str(tmp_path), "--only", "parameters"]) == 0
    rows = json.loads((tmp_path / "params.json").read_text())
    assert any(r["name"] == "zeta_m" and r["value"] == 0.02 for r in rows)


def test_broken_pipe_is_quiet():
    import subprocess
    import sys

    proc = subprocess.run(
        f"{sys.executable} -m assistdlo.cli params | head -1", shell=True,
        capture_output=True, text=True, timeout=120,
    )
    assert proc.stdout.count("\n") == 1
    assert "Traceback" not in proc.stderr


def test_online_records_every_session_unless_told_not_to(tmp_path, monkeypatch, capsys):
    """`assistdlo online` without --record still records (nothing is lost), into
    recording.session_dir; --no-record records nothing."""
    from assistdlo.io.readers import open_log

    monkeypatch.chdir(tmp_path)
    (tmp_path / "small.toml").write_text("[online]\nsim_width_px = 160\nsim_height_px = 90\n")
    args = ["online", "--sim", "--clock", "sim", "--duration", "0.5", "--params", "small.toml"]
    assert main(args) == 0
    logs = sorted((tmp_path / "sessions").glob("sim-*.mcap"))
    assert len(logs) == 1 and f"recorded: sessions/{logs[0].name}" in capsys.readouterr().out
    assert (tmp_path / "sessions" / f"{logs[0].stem}.prompts.json").exists()
    with open_log(logs[0]) as log:
        assert "/assistdlo/mode" in log.topics()
    assert main([*args, "--no-record"]) == 0
    assert sorted((tmp_path / "sessions").iterdir()) == sorted(
        [logs[0], tmp_path / "sessions" / f"{logs[0].stem}.prompts.json",
         *(tmp_path / "sessions").glob(f"{logs[0].stem}.prompt_*.png")])
