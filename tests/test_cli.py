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
