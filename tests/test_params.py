"""Parameters: the paper's defaults, TOML overrides and clear errors."""

from __future__ import annotations

import json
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
