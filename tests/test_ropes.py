"""The rope database: loading, validation and atomic save_rope (on temporary copies only)."""

from __future__ import annotations

import dataclasses
import os
import shutil
from pathlib import Path

import pytest

from assistdlo.errors import ConfigError, InputError
from assistdlo.ropes import ROPES_FILE, Rope, get_rope, load_ropes, save_rope


@pytest.fixture
def ropes_copy(tmp_path) -> Path:
    path = tmp_path / "ropes.toml"
    shutil.copy(ROPES_FILE, path)
    return path


def test_paper_ropes():
    ropes = load_ropes()
    assert list(ropes) == ["Blue", "Green", "Red", "Orange"]
    blue = ropes["Blue"]
    assert (blue.length_m, blue.mass_kg, blue.diameter_m, blue.lambda_kg_per_m, blue.EI_Nm2) == (
        3.91, 0.14, 0.0127, 0.0358, 0.0235
    )
    assert blue.radius_m == pytest.approx(0.00635)
    for r in ropes.values():  # lambda = m / L as published (rounded to 3 significant digits)
        assert r.lambda_kg_per_m == pytest.approx(r.mass_kg / r.length_m, rel=5e-3)


def test_matches_published_values():
    from assistdlo.analysis.published import load_published

    published = load_published()["ropes"]
    for name, rope in load_ropes().items():
        for key in ("length_m", "mass_kg", "diameter_m", "lambda_kg_per_m", "EI_Nm2"):
            assert getattr(rope, key) == published[name][key], (name, key)


def test_get_rope_unknown_lists_choices():
    with pytest.raises(InputError, match="unknown rope 'Purple'; valid ropes are 'Blue', 'Green', 'Red' or 'Orange'"):
        get_rope("Purple")


def test_save_rope_adds_and_updates(ropes_copy):
    before = load_ropes(ropes_copy)
    header = [ln for ln in ropes_copy.read_text().splitlines() if ln.startswith("#")]
    new = Rope("Purple", 2.0, 0.08, 0.01, 0.04, 0.02, (120, 40, 160), "test rope")
    assert save_rope(new, ropes_copy) == ropes_copy
    after = load_ropes(ropes_copy)
    assert after["Purple"] == new
    assert list(after) == [*before, "Purple"]
    assert {k: v for k, v in after.items() if k != "Purple"} == before
    text = ropes_copy.read_text()
    assert text.splitlines()[: len(header)] == header  # comment header kept
    assert "colour_rgb = [120, 40, 160]" in text
    # Update in place: same position, new values, others unchanged.
    blue = dataclasses.replace(before["Blue"], EI_Nm2=0.03)
    save_rope(blue, ropes_copy)
    again = load_ropes(ropes_copy)
    assert list(again) == list(after)
    assert again["Blue"].EI_Nm2 == 0.03 and again["Green"] == before["Green"]
    assert sorted(os.listdir(ropes_copy.parent)) == ["ropes.toml"]  # no temporary files left


def test_save_rope_validates_before_writing(ropes_copy):
    original = ropes_copy.read_bytes()
    with pytest.raises(ConfigError, match="EI_Nm2 must be a positive number"):
        save_rope(Rope("Bad", 2.0, 0.08, 0.01, 0.04, -1.0, (0, 0, 0)), ropes_copy)
    with pytest.raises(ConfigError, match="colour_rgb must be 3 integers"):
        save_rope(Rope("Bad", 2.0, 0.08, 0.01, 0.04, 0.02, (0, 0, 300)), ropes_copy)
    with pytest.raises(InputError, match="non-empty string"):
        save_rope(Rope(" ", 2.0, 0.08, 0.01, 0.04, 0.02, (0, 0, 0)), ropes_copy)
    assert ropes_copy.read_bytes() == original


def test_save_rope_new_file_and_corrupt_file(tmp_path):
    path = tmp_path / "sub" / "ropes.toml"
    rope = Rope("Only", 1.0, 0.05, 0.01, 0.05, 0.01, (1, 2, 3))
    save_rope(rope, path)
    assert load_ropes(path) == {"Only": rope}
    path.write_text("[broken\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        save_rope(rope, path)
    assert path.read_text() == "[broken\n"


def test_load_errors(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_ropes(tmp_path / "none.toml")
    p = tmp_path / "r.toml"
    p.write_text("[X]\nlength_m = 1.0\n")
    with pytest.raises(ConfigError, match="lacks field"):
        load_ropes(p)
