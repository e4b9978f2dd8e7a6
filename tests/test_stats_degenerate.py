"""``assistdlo-stats`` never ends in a traceback: degenerate studies give a report with the
affected models marked "not estimable (why)", or one clean error line (exit 2)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from assistdlo.analysis.cli import main

pytestmark = pytest.mark.slow


def table(n_part: int = 6, conditions=("a", "b"), objects=("x",), groups=("g1", "g2"), repeats: int = 1,
          p_success: float | None = 0.6, constant_time: bool = False, seed: int = 0) -> pd.DataFrame:
    """A small trial table: every participant does every condition x object ``repeats`` times."""
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(n_part):
        order = 0
        for c in conditions:
            for o in objects:
                for _ in range(repeats):
                    order += 1
                    p = rng.random() if p_success is None else p_success
                    ok = bool(rng.random() < p)
                    t = 50.0 if constant_time else float(np.round(rng.uniform(20, 170), 3))
                    rows.append({"participant": f"p{i}", "expertise": groups[i % len(groups)], "mode": c,
                                 "rope": o, "order": order, "success": ok,
                                 "completion_time_s": t if ok else 180.0, "safety_stops": 0})
    return pd.DataFrame(rows)


def _run(tmp_path, df: pd.DataFrame, *extra: str, capsys=None) -> tuple[int, Path, str]:
    f = tmp_path / "t.csv"
    df.to_csv(f, index=False)
    out = tmp_path / "out"
    rc = main(["--trials", str(f), "--out", str(out), *extra])
    err = capsys.readouterr().err if capsys else ""
    assert rc in (0, 2), rc
    if rc == 2:
        assert err.startswith("assistdlo-stats: error: ") and err.count("\n") == 1, err
    return rc, out, err


def _models(out) -> pd.DataFrame:
    return pd.read_csv(out / "tables" / "models.csv", keep_default_na=False)


@pytest.mark.parametrize(("case", "kw", "expect"), [
    ("one participant", {"n_part": 1}, "GEE needs at least 2 clusters"),
    ("all successes", {"p_success": 1.0}, "every trial is a success"),
    ("all failures", {"p_success": 0.0}, "no values of 'completion_time_s'"),
    ("constant times", {"p_success": 1.0, "constant_time": True}, "no variance to model"),
    ("one group", {"groups": ("only",)}, ""),
    ("five objects, two conditions", {"objects": ("o1", "o2", "o3", "o4", "o5"), "n_part": 4}, ""),
])
def test_degenerate_studies_give_a_report(tmp_path, capsys, case, kw, expect):
    rc, out, _ = _run(tmp_path, table(**kw), capsys=capsys)
    assert rc == 0, case
    m = _models(out)
    text = " ".join(m["notes"]) + " " + (out / "report.md").read_text()
    assert expect in text, case
    assert not list(tmp_path.glob(".out.*")), "temporary folder left behind"
    for ext in ("png", "pdf", "svg"):
        assert (out / "figures" / f"success_by_mode.{ext}").is_file()


def test_separated_cell_and_zero_standard_error(tmp_path, capsys):
    """Issue 11: a 100 % cell made est / se_r divide by zero; now a Firth fit or 'not estimable'."""
    df = table(n_part=6, conditions=("a", "b", "c"), p_success=None, seed=3)
    df.loc[df["mode"] == "c", "success"] = True
    df.loc[df["mode"] == "c", "completion_time_s"] = 60.0
    rc, out, _ = _run(tmp_path, df, capsys=capsys)
    assert rc == 0
    c = pd.read_csv(out / "tables" / "contrasts.csv", keep_default_na=False)
    assert len(c) and all(p == "" or np.isfinite(float(p)) for p in c["p_unc"])


def test_few_participants_get_no_stars(tmp_path, capsys):
    """4 participants (< analysis.min_clusters_for_stars = 6): a huge effect, but no stars, a note."""
    df = table(n_part=4, conditions=("slow", "fast"), objects=("x", "y"), repeats=2, p_success=1.0, seed=5)
    df["completion_time_s"] = 60.0 + np.random.default_rng(5).normal(0, 2, len(df)).round(3)
    df.loc[df["mode"] == "fast", "completion_time_s"] -= 15.0
    rc, out, _ = _run(tmp_path, df, capsys=capsys)
    c = pd.read_csv(out / "tables" / "contrasts.csv", keep_default_na=False)
    fam = c[(c["metric"] == "tct") & (c["subgroup"] == "all") & (c["cell"] == "") & (c["factor"] == "mode")]
    assert rc == 0 and float(fam["p_holm"].iloc[0]) < 1e-3
    assert fam["stars"].tolist() == [""] and "no stars" in fam["note"].iloc[0]


def test_confounded_design_is_not_estimable(tmp_path, capsys):
    """Object 'y' is only ever used with condition 'b': the design is rank deficient."""
    df = table(n_part=6, conditions=("a", "b"), objects=("x",))
    extra = df[df["mode"] == "b"].copy()
    extra["rope"] = "y"
    df = pd.concat([df[df["mode"] == "a"], extra], ignore_index=True)
    rc, out, _ = _run(tmp_path, df, capsys=capsys)
    assert rc == 0 and "has rank" in " ".join(_models(out)["notes"])


def test_empty_subgroup_of_the_design(tmp_path, capsys):
    (tmp_path / "d.toml").write_text('groups = ["g1", "g2", "g3"]\nsubgroups = ["g3"]\n')
    rc, out, _ = _run(tmp_path, table(), "--design", str(tmp_path / "d.toml"), capsys=capsys)
    assert rc == 0 and "have no trials and are left out" in (out / "report.md").read_text()


def test_bad_out_is_refused_before_fitting(tmp_path, capsys):
    f = tmp_path / "t.csv"
    table().to_csv(f, index=False)
    (tmp_path / "file").write_text("x")
    assert main(["--trials", str(f), "--out", str(tmp_path / "file" / "r")]) == 2
    assert "cannot write" in capsys.readouterr().err
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "thesis.tex").write_text("keep me")
    assert main(["--trials", str(f), "--out", str(tmp_path / "mine")]) == 2
    err = capsys.readouterr().err
    assert "not an earlier report" in err and (tmp_path / "mine" / "thesis.tex").read_text() == "keep me"


def test_report_is_replaced_whole(tmp_path, capsys):
    rc, out, _ = _run(tmp_path, table(), capsys=capsys)
    (out / "stale.txt").write_text("old")
    rc, out, _ = _run(tmp_path, table(seed=1), capsys=capsys)
    assert rc == 0 and not (out / "stale.txt").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "t.csv"]


def test_summaries_that_are_not_json(tmp_path, capsys):
    bag = tmp_path / "x.bag"
    bag.write_bytes(b"#ROSBAG V2.0\n\xff\xfe\x00\x81binary")
    assert main(["--summaries", str(bag), "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "x.bag" in err and "not a JSON text file" in err and err.count("\n") == 1


names = st.text(alphabet="abcdefghijklmnopqrstuvwxyz-_ ", min_size=1, max_size=6).map(str.strip).filter(bool)


# ~4 s per example on the 2-core CI machine: 15 examples fit in about a minute
@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(n_part=st.integers(1, 5), conditions=st.lists(names, min_size=1, max_size=4, unique=True),
       objects=st.lists(names, min_size=1, max_size=3, unique=True), n_groups=st.integers(1, 2),
       repeats=st.integers(1, 2), p=st.sampled_from([0.0, 1.0, 0.5, None]), const=st.booleans(),
       seed=st.integers(0, 100), survey=st.booleans())
def test_property_whole_cli_on_generated_tables(tmp_path_factory, capsys, n_part, conditions, objects,
                                                n_groups, repeats, p, const, seed, survey):
    tmp = tmp_path_factory.mktemp("prop")
    capsys.readouterr()
    df = table(n_part, tuple(conditions), tuple(objects), ("g1", "g2")[:n_groups], repeats, p, const, seed)
    df = df.sample(frac=0.5 + 0.5 * np.random.default_rng(seed).random(), random_state=seed)   # unbalanced
    f = tmp / "t.csv"
    df.to_csv(f, index=False)
    args = ["--trials", str(f), "--out", str(tmp / "out")]
    if survey:
        rng = np.random.default_rng(seed)
        s = df[["participant", "mode", "rope"]].drop_duplicates().copy()
        s["q1"] = rng.integers(1, 8, len(s))
        s["q2"] = 4 if const else rng.integers(0, 11, len(s))
        s.to_csv(tmp / "s.csv", index=False)
        args += ["--survey", str(tmp / "s.csv")]
    rc = main(args)
    err = capsys.readouterr().err
    assert rc in (0, 2) and "Traceback" not in err, err
    if rc == 2:  # one clean line, never a traceback
        assert err.startswith("assistdlo-stats: error: ") and err.count("\n") == 1, err
    if rc == 0:
        doc = json.loads((tmp / "out" / "tables.json").read_text())
        assert doc["meta"]["n_trials"] == len(df)
