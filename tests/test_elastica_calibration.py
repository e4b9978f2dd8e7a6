"""EI calibration from a cantilever test: inverse, uncertainty, errors, CLI, worked example."""

from __future__ import annotations

import itertools
import json
import math
import shutil

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from assistdlo.analysis.calibration import (
    ElasticaRangeWarning,
    calibrate,
    free_length_for_ratio,
    k_from_ratio,
    predict,
    ratio_from_k,
)
from assistdlo.analysis.calibration_report import format_worked_example, worked_example
from assistdlo.analysis.elastica_table import elastica_table
from assistdlo.cli import main
from assistdlo.errors import InputError
from assistdlo.params import ElasticaParams
from assistdlo.ropes import ROPES_FILE, load_ropes

P = ElasticaParams()
G = P.g_m_per_s2


def _cache_folder(tmp_path_factory) -> str:
    return str(tmp_path_factory.getbasetemp() / "elastica_cache")


@pytest.fixture(autouse=True)
def _private_cache(tmp_path_factory, monkeypatch):
    """Never read or write the user's cache: tests see only their own (fresh) folder."""
    monkeypatch.setenv("ASSISTDLO_CACHE", _cache_folder(tmp_path_factory))


@pytest.fixture(scope="module")
def table(tmp_path_factory):
    # The same (fresh, private) cache folder as the CLI tests, so the table is built once.
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ASSISTDLO_CACHE", _cache_folder(tmp_path_factory))
        return elastica_table(P)


@pytest.mark.parametrize("K", [1.2e-3, 0.02, 0.5, 3.0, 16.0, 90.0, 700.0, 9e3])
def test_inverse_of_forward_is_identity(table, K):
    r = ratio_from_k(K, P, table)  # exact BVP
    assert k_from_ratio(r, P, table) == pytest.approx(K, rel=1e-6)
    # The table lookup alone (no refinement) is already close: PCHIP in log-log.
    assert k_from_ratio(r, P, table, refine=False) == pytest.approx(K, rel=1e-5)


@settings(max_examples=15, deadline=None)
@given(log_k=st.floats(math.log(2e-3), math.log(5e3)))
def test_inverse_of_forward_hypothesis(table, log_k):
    K = math.exp(log_k)
    assert k_from_ratio(ratio_from_k(K, P, table), P, table) == pytest.approx(K, rel=1e-6)


def test_table_interpolation_matches_exact(table):
    # Midway between grid points (worst case for the PCHIP interpolant).
    ks = np.sqrt(table.K[1:] * table.K[:-1])[::15]
    for K in ks:
        r_exact = ratio_from_k(K, P, table)
        r_table = ratio_from_k(K, P, table, exact=False)
        assert r_table == pytest.approx(r_exact, rel=2e-6)
        assert 1 - r_table == pytest.approx(1 - r_exact, rel=1e-5)


def test_calibrate_recovers_ei_of_a_prediction(table):
    # Blue rope (paper): lambda = 0.14 / 3.91 kg/m, EI = 0.0235 N m^2, at 1 m free length.
    lam = 0.14 / 3.91
    p = predict(0.0235, lam, 1.0, params=P, table=table)
    # K by hand: lambda g L^3 / EI.
    assert p.K == pytest.approx(lam * G / 0.0235, rel=1e-12)
    c = calibrate(3.91, 0.14, 1.0, p.projection_m, params=P, table=table)
    assert c.EI_Nm2 == pytest.approx(0.0235, rel=1e-6)
    assert c.lambda_kg_per_m == pytest.approx(lam, rel=1e-15)
    assert c.EI_interval_Nm2 == (c.EI_Nm2, c.EI_Nm2)  # no tolerance, no width
    assert c.warnings == ()


def test_uncertainty_interval(table):
    kw = dict(params=P, table=table)
    c = calibrate(3.91, 0.14, 0.9, 0.5, tol_length_m=0.002, tol_mass_kg=0.001, tol_projection_m=0.002, **kw)
    lo, hi = c.EI_interval_Nm2
    assert lo < c.EI_Nm2 < hi
    # Brute force over the 16 corners, each an independent zero-tolerance calibration.
    corners = [
        calibrate(3.91 + a * 0.002, 0.14 + b * 0.001, 0.9 + d * 0.002, 0.5 + e * 0.002, **kw).EI_Nm2
        for a, b, d, e in itertools.product((-1, 1), repeat=4)
    ]
    assert (lo, hi) == pytest.approx((min(corners), max(corners)), rel=1e-9)
    # First-order propagation agrees with the corners to second order in the tolerances.
    llo, lhi = c.EI_linear_Nm2
    assert (llo, lhi) == pytest.approx((lo, hi), rel=2e-3)
    # Mass enters linearly: EI scales with m, so its share of the width is dm / m.
    cm = calibrate(3.91, 0.14, 0.9, 0.5, tol_mass_kg=0.0014, **kw)
    assert cm.EI_interval_Nm2 == pytest.approx((c.EI_Nm2 * 0.99, c.EI_Nm2 * 1.01), rel=1e-9)


@pytest.mark.parametrize(("lf", "b"), [(0.5, 0.49), (0.9, 0.5), (2.0, 0.3)])
def test_linear_propagation_matches_finite_differences(table, lf, b):
    # EI_linear is EI (1 +- sum |d ln EI / d ln x_i| dx_i / x_i) with analytic
    # partials (d ln EI / d ln b = -eta from the table's slope). Check each
    # partial against a central difference of independent calibrations.
    kw = dict(params=P, table=table)
    base = calibrate(3.0, 0.1, lf, b, **kw)
    h = 1e-4  # relative step
    for name, tol_kw in (("projection", "tol_projection_m"), ("free", "tol_free_length_m")):
        x = b if name == "projection" else lf
        args = (lf, b * (1 + h)) if name == "projection" else (lf * (1 + h), b)
        args_m = (lf, b * (1 - h)) if name == "projection" else (lf * (1 - h), b)
        fd = (math.log(calibrate(3.0, 0.1, *args, **kw).EI_Nm2)
              - math.log(calibrate(3.0, 0.1, *args_m, **kw).EI_Nm2)) / (2 * h)
        tol = 1e-4 * x
        lin = calibrate(3.0, 0.1, lf, b, **{tol_kw: tol}, **kw).EI_linear_Nm2  # other tolerances 0
        analytic = (lin[1] / base.EI_Nm2 - 1) / 1e-4  # = |d ln EI / d ln x|
        assert analytic == pytest.approx(abs(fd), rel=1e-3), name


@settings(max_examples=10, deadline=None)
@given(
    ei=st.floats(0.005, 0.1),
    lam=st.floats(0.01, 0.1),
    lf=st.floats(0.3, 2.0),
)
def test_calibrate_inverts_predict(table, ei, lam, lf):
    p = predict(ei, lam, lf, params=P, table=table)
    if not P.warn_k_small < p.K < P.warn_k_large:
        return  # the asymptotic ends are covered by the warning tests
    c = calibrate(lf / 0.9, lam * lf / 0.9, lf, p.projection_m, params=P, table=table)
    assert c.EI_Nm2 == pytest.approx(ei, rel=1e-6)


def test_interval_open_when_a_corner_is_straight(table):
    # b + db reaches L_free - dL: the upper bound is unbounded.
    with pytest.warns(ElasticaRangeWarning, match="small-deflection"):
        c = calibrate(3.0, 0.1, 0.3, 0.2995, tol_length_m=0.001, tol_projection_m=0.001, params=P, table=table)
    assert c.EI_interval_Nm2[1] == math.inf
    assert json.loads(json.dumps(c.to_dict()))["EI_interval_Nm2"][1] is None


@pytest.mark.parametrize(
    ("args", "match"),
    [
        ((3.9, 0.14, 0.5, 0.6), "exceeds the free length"),
        ((3.9, 0.14, 0.5, -0.1), "negative"),
        ((3.9, 0.0, 0.5, 0.4), "mass must be a positive"),
        ((-1.0, 0.14, 0.5, 0.4), "length must be a positive"),
        ((3.9, 0.14, 0.0, 0.0), "free length must be a positive"),
        ((0.4, 0.14, 0.5, 0.4), "exceeds the rope length"),
        ((3.9, 0.14, 0.5, 0.5), ">= 1: an inextensible rope"),
        ((3.9, 0.14, 0.5, 0.0), "at or below the table's lowest value"),
        ((3.9, 0.14, 0.5, 0.5 * (1 - 1e-12)), "too straight"),
    ],
)
def test_physically_impossible_measurements(table, args, match):
    with pytest.raises(InputError, match=match):
        calibrate(*args, params=P, table=table)


def test_bad_ratios(table):
    with pytest.raises(InputError, match="negative: gravity cannot"):
        k_from_ratio(-0.2, P, table)
    with pytest.raises(InputError, match="cannot project further"):
        k_from_ratio(1.3, P, table)
    with pytest.raises(InputError, match="lowest value"):
        k_from_ratio(float(table.b_over_L[-1]), P, table)
    with pytest.raises(InputError, match="must be finite"):
        k_from_ratio(math.nan, P, table)
    with pytest.raises(InputError, match="tolerance on mass_kg"):
        calibrate(3.9, 0.14, 0.5, 0.4, tol_mass_kg=-1.0, params=P, table=table)


def test_warnings_near_table_ends(table):
    # Nearly straight: K ~ 0.05 < warn_k_small.
    lf = 0.3
    b_straight = lf * ratio_from_k(0.05, P, table)
    with pytest.warns(ElasticaRangeWarning, match=r"small-deflection regime, b/L = 1 - K\^2/112"):
        c = calibrate(3.0, 0.1, lf, b_straight, params=P, table=table)
    assert c.K == pytest.approx(0.05, rel=1e-6) and "small-deflection" in c.warnings[0]
    # Nearly vertical: K ~ 3000 > warn_k_large.
    b_vertical = lf * ratio_from_k(3000.0, P, table)
    with pytest.warns(ElasticaRangeWarning, match=r"large-deflection regime, b/L ~ sqrt\(2/K\)"):
        calibrate(3.0, 0.1, lf, b_vertical, params=P, table=table)


def test_predict_errors(table):
    with pytest.raises(InputError, match="EI must be a positive"):
        predict(0.0, 0.03, 0.5, params=P, table=table)
    with pytest.raises(InputError, match="too long"):
        predict(1e-6, 0.03, 3.0, params=P, table=table)


def test_worked_example_is_self_consistent(table):
    ropes = load_ropes()
    rows = worked_example(ropes, P, table)
    assert [r["rope"] for r in rows] == list(ropes)
    for r in rows:
        rope = ropes[r["rope"]]
        # At the free length found for b/L = 1/2 the rope indeed shows b/L = 1/2.
        p = predict(rope.EI_Nm2, rope.lambda_kg_per_m, r["free_length_half_m"], params=P, table=table)
        assert p.ratio == pytest.approx(0.5, rel=1e-6)
        assert r["free_length_half_m"] < rope.length_m
        for lf in (0.3, 0.5):
            K = rope.lambda_kg_per_m * G * lf**3 / rope.EI_Nm2  # by hand
            assert r[f"K_{lf}"] == pytest.approx(K, rel=1e-12)
            # These ropes barely sag here: small-deflection theory within O(K^2).
            assert 1 - r[f"ratio_{lf}"] == pytest.approx(K**2 / 112, rel=0.03 * K**2 + 1e-5)
            assert r[f"projection_{lf}_m"] == pytest.approx(lf * r[f"ratio_{lf}"], rel=1e-12)
    md = format_worked_example(rows)
    assert md.count("\n| ") == len(rows) and "| Blue | 0.0358 | 0.0235 |" in md
    assert free_length_for_ratio(0.5, 0.0235, 0.0358, P, table) == pytest.approx(rows[0]["free_length_half_m"])


# --------------------------------------------------------------------------- CLI
def test_cli_calibrate_json(capsys, table):
    lam = 0.14 / 3.91
    b = predict(0.0235, lam, 1.0, params=P, table=table).projection_m
    argv = ["calibrate", "--length", "3.91", "--mass", "0.14", "--free-length", "1.0", "--projection",
            f"{b!r}", "--tol-length", "0.002", "--tol-mass", "0.001", "--tol-projection", "0.002", "--json"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["EI_Nm2"] == pytest.approx(0.0235, rel=1e-6)
    assert out["K"] == pytest.approx(lam * G / 0.0235, rel=1e-6)
    assert out["EI_interval_Nm2"][0] < out["EI_Nm2"] < out["EI_interval_Nm2"][1]
    assert out["saved"] is None


def test_cli_predict_rope_and_text(capsys):
    assert main(["calibrate", "--predict", "--rope", "Green", "--free-length", "0.5", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["rope"] == "Green"
    assert out["K"] == pytest.approx(0.0385 * G * 0.125 / 0.017, rel=1e-12)  # the file's lambda
    assert main(["calibrate", "--predict", "--ei", "0.017", "--length", "2.21", "--mass", "0.085",
                 "--free-length", "0.5"]) == 0
    text = capsys.readouterr().out
    lam = 0.085 / 2.21  # from --length and --mass
    p = predict(0.017, lam, 0.5, params=P)
    assert f"{p.projection_m:.6g} m" in text and f"{lam:.6g} kg/m" in text
    assert main(["calibrate", "--predict", "--ei", "0.017", "--length", "0", "--mass", "0.085",
                 "--free-length", "0.5"]) == 2
    assert "--length must be a finite number > 0 m, got 0.0" in capsys.readouterr().err


def test_cli_table_csv(capsys):
    assert main(["calibrate", "--table"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith("K,b_over_L")
    data = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    assert data.shape == (P.k_count, 5)
    assert np.all(np.diff(data[:, 1]) < 0)


def test_cli_errors_are_one_line(capsys):
    assert main(["calibrate", "--length", "3", "--mass", "0.1", "--free-length", "0.5",
                 "--projection", "0.6"]) == 2
    err = capsys.readouterr().err
    assert "exceeds the free length" in err and err.count("\n") == 1
    assert main(["calibrate", "--length", "3"]) == 2
    assert "--mass" in capsys.readouterr().err


def test_cli_warning_printed_once(capsys, table):
    b = 0.3 * ratio_from_k(0.05, P, table)
    assert main(["calibrate", "--length", "3", "--mass", "0.1", "--free-length", "0.3",
                 "--projection", f"{b!r}"]) == 0
    err = capsys.readouterr().err
    assert err.count("small-deflection") == 1


def test_cli_plot_and_save(tmp_path, capsys):
    ropes_file = tmp_path / "ropes.toml"
    shutil.copy(ROPES_FILE, ropes_file)
    before = ROPES_FILE.read_bytes()
    plot = tmp_path / "fig" / "cal.png"
    argv = ["calibrate", "--length", "2.5", "--mass", "0.1", "--free-length", "1.0", "--projection", "0.55",
            "--plot", str(plot), "--save", "Purple", "--ropes-file", str(ropes_file), "--json"]
    assert main(argv) == 2  # a new rope needs diameter and colour
    assert "--diameter and --colour" in capsys.readouterr().err
    assert main([*argv, "--diameter", "0.01", "--colour", "120,40,160", "--description", "test rope"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["saved"] == str(ropes_file)
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    ropes = load_ropes(ropes_file)
    assert ropes["Purple"].EI_Nm2 == pytest.approx(out["EI_Nm2"], rel=1e-12)
    assert ropes["Purple"].colour_rgb == (120, 40, 160)
    assert {k: v for k, v in ropes.items() if k != "Purple"} == load_ropes()
    # Updating an existing rope keeps its diameter, colour and description.
    assert main(["calibrate", "--length", "3.91", "--mass", "0.14", "--free-length", "1.0",
                 "--projection", "0.5", "--save", "Blue", "--ropes-file", str(ropes_file)]) == 0
    blue = load_ropes(ropes_file)["Blue"]
    assert blue.colour_rgb == load_ropes()["Blue"].colour_rgb and blue.EI_Nm2 != load_ropes()["Blue"].EI_Nm2
    assert ROPES_FILE.read_bytes() == before  # the real data file is never touched


def test_demo_writes_table_and_figure(tmp_path):
    from assistdlo.commands.calibrate import demo
    from assistdlo.params import load_params

    lines = demo(tmp_path, load_params())
    assert (tmp_path / "figures" / "calibration_ropes.png").stat().st_size > 10_000
    assert "| Blue |" in (tmp_path / "calibration_example.md").read_text()
    assert any("Blue" in ln for ln in lines)


@pytest.mark.parametrize(
    ("length", "mass", "match"),
    [
        (1e300, 0.1, r"length = 1e\+300 m is outside the physical range \[0\.01, 100\] m"),
        (1.0, 5000.0, r"mass = 5000 kg is outside the physical range \[1e-05, 1000\] kg"),
        (90.0, 2e-4, r"linear density lambda = 2\.22222e-06 kg/m is outside"),
    ],
)
def test_physical_ranges_are_parameters(table, length, mass, match):
    # issue 16 case 5: calibrate accepted --length 1e300 (EI 9.2e-302)
    with pytest.raises(InputError, match=match):
        calibrate(length, mass, 0.5, 0.45, params=P, table=table)
    wide = ElasticaParams(length_max_m=1e301, lambda_min_kg_per_m=1e-310)
    if length == 1e300:  # the bounds are the parameters, nothing else
        assert calibrate(length, mass, 0.5, 0.45, params=wide, table=table).EI_Nm2 < 1e-290
    with pytest.raises(InputError, match=r"lambda = 1e\+06 kg/m is outside"):
        predict(0.01, 1e6, 0.5, params=P, table=table)


def test_ei_intervals_are_clipped_at_zero_and_unbounded_is_said(table, capsys):
    # issue 16 case 5: large tolerances printed a negative EI bound
    c = calibrate(1.2, 0.05, 0.5, 0.45, tol_length_m=0.3, tol_mass_kg=0.04, tol_projection_m=0.05,
                  params=P, table=table)
    # d ln EI = 0.04/0.05 + 0.3/1.2 + |3 + eta| 0.3/0.5 + |eta| 0.05/0.45 > 1: the raw first-order
    # lower bound EI (1 - rel) is negative; a rigidity is not
    assert c.EI_linear_Nm2[0] == 0.0 and c.EI_linear_Nm2[1] > c.EI_Nm2
    assert c.EI_interval_Nm2[0] >= 0.0
    assert main(["calibrate", "--length", "1.2", "--mass", "0.05", "--free-length", "0.5",
                 "--projection", "0.45", "--tol-length", "0.3", "--tol-mass", "0.04",
                 "--tol-projection", "0.05"]) == 0
    out = capsys.readouterr().out
    assert "EI interval [" in out and ", unbounded] N m^2" in out
    assert "EI linear   [0 (clipped), " in out and "-" not in out.split("EI linear")[1].split("]")[0]
    assert main(["calibrate", "--length", "1e300", "--mass", "0.1", "--free-length", "0.5",
                 "--projection", "0.45"]) == 2
    assert "outside the physical range" in capsys.readouterr().err
