"""Parameters: the paper's defaults, TOML overrides and clear errors."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from assistdlo.errors import AssistDLOError, ConfigError
from assistdlo.params import Params, describe, load_params

# The paper's numbers: a copy ships in data/study/ (shared/ is the source of truth).
PUBLISHED = Path(__file__).resolve().parents[1] / "data" / "study" / "published.json"


def published_parameters() -> dict:
    return json.loads(PUBLISHED.read_text())["parameters"]


def test_defaults_are_the_papers():
    pub = published_parameters()
    p = Params()
    assert p.perception.rate_hz == pub["perception"]["rate_hz"]
    assert p.perception.point_cloud_timeout_s == pub["perception"]["point_cloud_timeout_s"]
    assert p.control.control_rate_hz == pub["control_rate_hz"]
    assert p.control.vr_rate_hz == pub["vr_rate_hz"]
    for name in ("h", "c", "r"):
        assert getattr(p.sa_lb, name) == pub["sa_lb"][name]
    cbf = pub["sa_cbf"]
    assert p.sa_cbf.zeta_m == cbf["zeta_m"]
    assert p.sa_cbf.sigma_m == cbf["sigma_m"]
    assert p.sa_cbf.epsilon_m == cbf["epsilon_m"]
    assert p.sa_cbf.engagement_radius_m == cbf["engagement_radius_m"]
    assert p.sa_cbf.breakaway_speed_m_per_s == cbf["breakaway_speed_m_per_s"]
    assert p.sa_cbf.breakaway_gain == cbf["breakaway_gain"]
    assert p.sa_cbf.gamma == cbf["gamma"]
    assert p.sa_cbf.beta == cbf["beta"]
    assert p.sa_cbf.v_max_m_per_s == cbf["v_max_m_per_s"]
    assert p.sa_cbf.orientation_weight == cbf["orientation_weight"]


def test_every_parameter_has_unit_source_and_doc():
    rows = describe()
    assert len(rows) > 50
    for row in rows:
        assert row["unit"], row
        assert row["source"] in {"paper", "ours"}, row
        assert len(row["doc"]) > 10, row


def test_toml_override(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text('[sa_cbf]\ngamma = 50\nfunnels = "target"\n[perception]\nvoxel_coarse_m = 0.008\n')
    p = load_params(f)
    assert p.sa_cbf.gamma == 50.0 and isinstance(p.sa_cbf.gamma, float)
    assert p.sa_cbf.funnels == "target"
    assert p.perception.voxel_coarse_m == 0.008
    assert p.sa_cbf.beta == 20.0  # untouched


def test_overrides_after_file(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("[sa_lb]\nc = 5\n")
    p = load_params(f, overrides={"sa_lb": {"c": 7}})
    assert p.sa_lb.c == 7.0


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[nope]\nx = 1\n", r"unknown section \[nope\]; valid sections are 'perception'"),
        ("[sa_cbf]\ngama = 1\n", r"unknown field 'gama' in \[sa_cbf\]; valid fields are .*'gamma'"),
        ('[sa_cbf]\ngamma = "fast"\n', r"\[sa_cbf\] gamma must be a number, got 'fast'"),
        ('[sa_cbf]\nfunnels = "some"\n', r"funnels must be 'all' or 'target', got 'some'"),
        ("[perception]\ncontour_step_px = 2.5\n", r"contour_step_px must be an integer, got 2.5"),
        ("[sa_cbf\n", r"is not valid TOML"),
    ],
)
def test_bad_toml_names_file_field_and_value(tmp_path, text, match):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=match) as info:
        load_params(f)
    assert str(f) in str(info.value)
    assert isinstance(info.value, ValueError) and isinstance(info.value, AssistDLOError)


def test_missing_file():
    with pytest.raises(ConfigError, match=r"parameter file '/no/such.toml' does not exist"):
        load_params("/no/such.toml")


def test_params_are_frozen():
    p = Params()
    with pytest.raises(AttributeError):
        p.sa_cbf.gamma = 1.0  # type: ignore[misc]


def test_to_dict_roundtrip():
    p = load_params(overrides={"sa_cbf": {"gamma": 3.0}})
    assert load_params(overrides=p.to_dict()) == p


# --------------------------------------------------------------------------- declared ranges
def _ranged_fields():
    """(section, field) for every parameter that declares a range, odd or numeric choices."""
    from dataclasses import fields

    out = []
    for sec in fields(Params):
        for f in fields(sec.default_factory):
            if {"range", "odd"} & set(f.metadata) or (
                    "choices" in f.metadata and not isinstance(f.default, str)):
                out.append((sec.name, f))
    return out


def _outside(f):
    """A value of the field's type just outside its declared range (None when all are valid)."""
    is_int = isinstance(f.default, int)
    bounds = f.metadata.get("range", {})
    step = 1 if is_int else 1e-9 * max(1.0, abs(f.default))
    if "gt" in bounds:
        return bounds["gt"] if not is_int else int(bounds["gt"])
    if "ge" in bounds:
        return (int(bounds["ge"]) - 1) if is_int else bounds["ge"] - step
    if "lt" in bounds:
        return bounds["lt"]
    if "le" in bounds:
        return (int(bounds["le"]) + 1) if is_int else bounds["le"] + step
    if f.metadata.get("odd"):
        return f.default + 1
    return max(f.metadata["choices"]) + 1


def test_defaults_satisfy_their_ranges():
    assert len(_ranged_fields()) > 150
    p = load_params()
    assert load_params(overrides=p.to_dict()) == p  # every default through the override checks too


@pytest.mark.parametrize(("section", "fld"), _ranged_fields(), ids=lambda v: getattr(v, "name", v))
def test_every_declared_range_is_enforced(section, fld):
    bad = _outside(fld)
    with pytest.raises(ConfigError, match=rf"^overrides: \[{section}\] {fld.name} must be .*, got "
                       rf"{re.escape(repr(float(bad) if isinstance(fld.default, float) else bad))}$"):
        load_params(overrides={section: {fld.name: bad}})


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[perception]\nrate_hz = -10\n", r"\[perception\] rate_hz must be > 0 Hz, got -10\.0"),
        ("[perception]\nhsv_blur_px = 4\n", r"\[perception\] hsv_blur_px must be an odd integer >= 1 px, got 4"),
        ("[perception]\ncolour_bins = 12\n", r"colour_bins must be 4, 8, 16 or 32, got 12"),
        ("[sim]\ndepth_dropout_edge = 1.5\n", r"\[sim\] depth_dropout_edge must be in \[0, 1\], got 1\.5"),
        ("[study]\nalpha = 1\n", r"\[study\] alpha must be in \(0, 1\), got 1\.0"),
        ("[sa_cbf]\norientation_weight = -0.1\n", r"orientation_weight must be in \[0, 1\], got -0\.1"),
        ("[replay]\nworkers = 0\n", r"\[replay\] workers must be >= 1, got 0"),
    ],
)
def test_out_of_range_toml_names_file_field_value_and_range(tmp_path, text, match):
    f = tmp_path / "range.toml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=match) as info:
        load_params(f)
    assert str(info.value).startswith(f"{f}: ")


def test_replace_checks_ranges_too():
    with pytest.raises(ConfigError, match=r"replace\(\): \[control\] control_rate_hz must be > 0 Hz, got 0\.0"):
        Params().replace(control={"control_rate_hz": 0.0})
    from dataclasses import replace

    bad = replace(Params().control, vr_rate_hz=-1.0)  # a whole section object is checked as well
    with pytest.raises(ConfigError, match=r"\[control\] vr_rate_hz must be > 0 Hz, got -1\.0"):
        Params().replace(control=bad)


def test_bounds_are_declared_consistently():
    from assistdlo.params import P

    with pytest.raises(TypeError, match="at most one lower bound"):
        P(1.0, "m", "ours", "a length with two lower bounds", gt=0, ge=0)


def test_describe_and_cli_show_the_range(capsys):
    from assistdlo.cli import main

    rows = {(r["section"], r["name"]): r for r in describe()}
    assert rows[("perception", "rate_hz")]["valid"] == "> 0"
    assert rows[("perception", "depth_window_px")]["valid"] == "odd, >= 1"
    assert rows[("sim", "depth_dropout_edge")]["valid"] == "in [0, 1]"
    assert rows[("sa_cbf", "funnels")]["valid"] == "'all' or 'target'"
    assert main(["params"]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if x.startswith("perception.rate_hz "))
    assert line.split()[1:4] == ["10.0", "Hz", ">"]


def test_an_integer_beyond_the_float_range_is_a_config_error(tmp_path):
    f = tmp_path / "big.toml"
    f.write_text("[sa_cbf]\ngamma = 1" + "0" * 400 + "\n")
    with pytest.raises(ConfigError, match=r"big\.toml.*gamma must be finite"):
        load_params(f)


@pytest.mark.parametrize(("section", "values", "match"), [
    ("workspace", {"x_min_m": 2.0}, r"\[workspace\] x_min_m = 2.0 must be less than x_max_m = 1.0"),
    ("workspace", {"min_height_above_table_m": 0.9}, r"\[workspace\] min_height_above_table_m = 0.9 must be less than z_max_m = 0.8"),
    ("perception", {"depth_min_m": 3.0}, r"\[perception\] depth_min_m = 3.0 must be less than depth_max_m"),
    ("analysis", {"star_3": 0.2}, r"\[analysis\] star_3 = 0.2 must be less than star_2 = 0.01"),
    ("elastica", {"k_max": 1e-4}, r"\[elastica\] k_min = 0.001 must be less than k_max = 0.0001"),
])
def test_interval_bounds_must_stay_ordered(tmp_path, section, values, match):
    f = tmp_path / "p.toml"
    f.write_text(f"[{section}]\n" + "".join(f"{k} = {v!r}\n" for k, v in values.items()))
    with pytest.raises(ConfigError, match=r"p\.toml: " + match):
        load_params(f)
    with pytest.raises(ConfigError, match=match):
        Params().replace(**{section: values})
