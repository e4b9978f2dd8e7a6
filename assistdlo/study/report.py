"""``assistdlo study report``: the lab's pipeline on the simulated logs, plus the in-silico tables.

Exactly the steps a lab runs on real logs (each through its own CLI entry point):

1. ``assistdlo replay RUNS --mode recorded --manifest RUNS/manifest.csv --out OUT/replay``
2. ``assistdlo trials OUT/replay --out OUT/trials.csv``
3. ``assistdlo-stats --trials OUT/trials.csv --design OUT/stats_design.toml --out OUT/stats``

with ``OUT/params.toml`` = the design's parameter overrides plus the study's time
limit and ``safety_stops_for_failure = 1`` (a simulated trial with a safety stop
fails). Then, from ``trials.csv`` alone: success and TCT by mode x expertise x
rope (``tables.csv``), disturbance per mode (``disturbance.csv`` and
``fig_disturbance.png``), success/TCT per mode and group (``fig_success_tct.png``)
and the direction of each effect beside the paper's human study
(``directions.csv``), all written into ``report.md``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from assistdlo.errors import InputError
from assistdlo.files import atomic_write_text
from assistdlo.study.compare import against_best_fixed
from assistdlo.study.design import StudyDesign, load_design

__all__ = ["directions", "make_report", "summary_tables"]

_IMPLAUSIBLE_M = 1.2  # m: farther than the table's width (a rope that fell off it)

_DISCLAIMER = (
    "**These are simulated participants**, not people: a planning operator model with "
    "per-participant skills drawn from assumed group distributions, in a MuJoCo rope "
    "simulation, under the per-mode assumptions stated below. The numbers test the "
    "pipeline and the controllers' mechanics; they are not evidence about human users."
)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(v)


def _params_toml(design: StudyDesign) -> str:
    sections = {k: dict(v) for k, v in design.overrides.items()}
    study = sections.setdefault("study", {})
    study.setdefault("time_limit_s", design.time_limit_s)
    study.setdefault("safety_stops_for_failure", 1)
    lines = ["# parameters of the report's replay, trial table and statistics (from the design)"]
    for sec in sorted(sections):
        lines.append(f"[{sec}]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in sorted(sections[sec].items())]
    return "\n".join(lines) + "\n"


def _conditions(design: StudyDesign) -> list[str]:
    from assistdlo.analysis.trialtable import canonical_name

    known = design.params().study.modes
    return [canonical_name(m, known) for m in design.modes]


def _stats_design_toml(design: StudyDesign) -> str:
    present = [g for g in ("naive", "expert") if design.participants.get(g)]
    return "\n".join([
        f"name = {json.dumps('In-silico: ' + design.name)}",
        f"conditions = {_toml_value(_conditions(design))}",
        f"objects = {_toml_value(list(design.ropes))}",
        f"groups = {_toml_value(present)}",
        f"subgroups = {_toml_value(present if len(present) > 1 else [])}",
        f"time_limit_s = {design.time_limit_s!r}",
    ]) + "\n"


def _replay(runs: Path, manifest: Path, out: Path, params_file: Path, workers: int) -> tuple[int, int]:
    """Step 1, as ``assistdlo replay RUNS --mode recorded --manifest M`` runs it: (exit code, trials)."""
    from assistdlo.io.trial import Manifest
    from assistdlo.params import load_params
    from assistdlo.replay.batch import find_trials, replay_batch
    from assistdlo.replay.run import parse_modes

    params = load_params(params_file)
    trials = find_trials([str(runs)], exclude=out)
    res = replay_batch(trials, out, mode=parse_modes("recorded"), params=params, workers=workers,
                       resume=True, progress=False, manifest=Manifest.read(manifest), roots=[str(runs)],
                       cache="use", perception_workers=params.replay.perception_workers)
    for name, err in res.failed:
        print(f"  replay FAILED {name}: {err}")
    return (0 if res.ok else 1), len(trials)


def _trial_table(replay: Path, out_csv: Path, params_file: Path) -> int:
    """Step 2, as ``assistdlo trials REPLAY --out trials.csv --params P`` builds it (exit code)."""
    from assistdlo.analysis.design import apply_design
    from assistdlo.analysis.trialtable import (
        TABLE_COLUMNS,
        build_trial_table,
        read_summaries,
        summary_files,
    )
    from assistdlo.params import load_params

    files = summary_files([replay])
    if not files:
        return 1
    tt = build_trial_table(read_summaries(files), apply_design(load_params(params_file).study, None))
    table = tt.table if len(tt.table) else pd.DataFrame(columns=list(TABLE_COLUMNS))
    atomic_write_text(out_csv, table.to_csv(index=False, lineterminator="\n"))
    atomic_write_text(out_csv.with_name(f"{out_csv.stem}.excluded.csv"),
                      tt.excluded.to_csv(index=False, lineterminator="\n"))
    return 0 if len(tt.table) else 1


def _stats(argv: list[str]) -> int:
    """Step 3: ``assistdlo-stats`` (the analysis package's entry point) with ``argv``."""
    from assistdlo.analysis.cli import main

    return int(main(argv) or 0)


def summary_tables(trials: pd.DataFrame) -> pd.DataFrame:
    """Success rate and TCT per mode x expertise x rope, with margins (tidy; fixed columns)."""
    rows = []
    df = trials.copy()
    df["success"] = df["success"].astype(str).str.lower().isin(("true", "1"))
    levels = [("mode", "expertise", "rope"), ("mode", "expertise"), ("mode",), ("expertise",), ("rope",)]
    for keys in levels:
        for vals, g in df.groupby(list(keys), sort=False):
            vals = vals if isinstance(vals, tuple) else (vals,)
            row = {"mode": "all", "expertise": "all", "rope": "all"}
            row.update(dict(zip(keys, vals, strict=True)))
            ok = g[g["success"]]
            row.update(trials=len(g), successes=int(g["success"].sum()),
                       success_rate=float(g["success"].mean()),
                       tct_mean_s=float(ok["completion_time_s"].mean()) if len(ok) else np.nan,
                       tct_sd_s=float(ok["completion_time_s"].std()) if len(ok) > 1 else np.nan,
                       tct_median_s=float(ok["completion_time_s"].median()) if len(ok) else np.nan)
            rows.append(row)
    return pd.DataFrame(rows, columns=["mode", "expertise", "rope", "trials", "successes", "success_rate",
                                       "tct_mean_s", "tct_sd_s", "tct_median_s"])


def _sign(x: float, tol: float) -> str:
    if not np.isfinite(x):
        return "n/a"
    return "higher" if x > tol else "lower" if x < -tol else "same"


def _agree(sim: str, paper: str) -> str:
    return "n/a" if "n/a" in (sim, paper) else "yes" if sim == paper else "no"


def directions(table: pd.DataFrame, published: dict[str, Any], reference: str = "PT") -> pd.DataFrame:
    """Direction of each effect vs ``reference`` (and between groups and ropes), simulated vs paper."""
    pub_s = {m: v["rate_pct"] / 100 for m, v in published["success_by_mode_all"].items() if isinstance(v, dict)}
    pub_t = {m: v["mean"] for m, v in published["tct_by_mode_all_successful"].items()
             if isinstance(v, dict) and "mean" in v}
    allm = table[(table.expertise == "all") & (table.rope == "all") & (table["mode"] != "all")].set_index("mode")
    rows = []
    for m in allm.index:
        if m == reference or reference not in allm.index:
            continue
        for what, sim_d, pub in (("success rate", allm.success_rate, pub_s), ("TCT (successful)", allm.tct_mean_s, pub_t)):
            s = _sign(float(sim_d[m] - sim_d[reference]), 1e-9)
            p = _sign(pub[m] - pub[reference], 1e-9) if m in pub and reference in pub else "n/a"
            rows.append({"effect": f"{what}: {m} vs {reference}", "simulated": s, "paper": p,
                         "simulated_value": f"{sim_d[m]:.3g} vs {sim_d[reference]:.3g}",
                         "paper_value": f"{pub[m]:.3g} vs {pub[reference]:.3g}" if p != "n/a" else "",
                         "agrees": _agree(s, p)})
    nv = published.get("naive", {}).get("success_rate_pct", {})
    cell = table[(table.rope == "all") & (table["mode"] != "all") & (table.expertise == "naive")].set_index("mode")
    if "SA-CBF" in cell.index and reference in cell.index and "SA-CBF" in nv and reference in nv:
        s = _sign(float(cell.success_rate["SA-CBF"] - cell.success_rate[reference]), 1e-9)
        p = _sign(nv["SA-CBF"] - nv[reference], 1e-9)
        rows.append({"effect": f"naive success rate: SA-CBF vs {reference}", "simulated": s, "paper": p,
                     "simulated_value": f"{cell.success_rate['SA-CBF']:.3g} vs {cell.success_rate[reference]:.3g}",
                     "paper_value": f"{nv['SA-CBF'] / 100:.3g} vs {nv[reference] / 100:.3g}",
                     "agrees": _agree(s, p)})
    grp = table[(table["mode"] == "all") & (table.rope == "all") & (table.expertise != "all")].set_index("expertise")
    if {"naive", "expert"} <= set(grp.index):
        n_ok = sum(published["naive"]["success_counts_of_48"].values())
        e_ok = sum(published["expert"]["success_counts_of_40_derived"].values())
        # naive SA-LB successes are not printed: all-participant SA-LB minus the experts' derived count
        n_ok += published["success_by_mode_all"]["SA-LB"]["successes"] - \
            published["expert"]["success_counts_of_40_derived"]["SA-LB"]
        pe, pn = e_ok / 160, n_ok / 192
        s = _sign(float(grp.success_rate["expert"] - grp.success_rate["naive"]), 1e-9)
        p = _sign(pe - pn, 1e-9)
        rows.append({"effect": "success rate: expert vs naive", "simulated": s, "paper": p,
                     "simulated_value": f"{grp.success_rate['expert']:.3g} vs {grp.success_rate['naive']:.3g}",
                     "paper_value": f"{pe:.3g} vs {pn:.3g} (derived counts)", "agrees": _agree(s, p)})
    rp = table[(table["mode"] == "all") & (table.expertise == "all") & (table.rope != "all")].set_index("rope")
    br = published.get("by_rope_all", {})
    if {"Blue", "Green"} <= set(rp.index) and {"Blue", "Green"} <= set(br):
        for what, col, key in (("success rate", "success_rate", "success_rate_pct"), ("TCT", "tct_mean_s", "mean_tct")):
            s = _sign(float(rp[col]["Blue"] - rp[col]["Green"]), 1e-9)
            p = _sign(br["Blue"][key] - br["Green"][key], 1e-9)
            rows.append({"effect": f"{what}: Blue vs Green", "simulated": s, "paper": p,
                         "simulated_value": f"{rp[col]['Blue']:.3g} vs {rp[col]['Green']:.3g}",
                         "paper_value": f"{br['Blue'][key]:.3g} vs {br['Green'][key]:.3g}",
                         "agrees": _agree(s, p)})
    return pd.DataFrame(rows, columns=["effect", "simulated", "paper", "simulated_value", "paper_value", "agrees"])


def _figures(trials: pd.DataFrame, out: Path, modes: list[str]) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    made = []
    fig, ax = plt.subplots(figsize=(5.5, 3.2))
    d = pd.to_numeric(trials["disturbance_max_m"], errors="coerce")
    d = d.where(d <= _IMPLAUSIBLE_M)
    data = [d[trials["mode"] == m].dropna() * 1000 for m in modes]
    ax.boxplot(data, showfliers=True)
    for i, d in enumerate(data, start=1):
        ax.plot(np.full(len(d), i) + np.linspace(-0.12, 0.12, len(d)), d, "k.", ms=3, alpha=0.6)
    ax.set_xticks(range(1, len(modes) + 1), modes)
    ax.set_ylabel("max displacement outside\ntarget neighbourhood (mm)")
    ax.set_title("Disturbance before each grasp (per trial max), simulated", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "fig_disturbance.png", dpi=110)
    plt.close(fig)
    made.append("fig_disturbance.png")
    fig, axs = plt.subplots(1, 2, figsize=(8, 3.2))
    ok = trials["success"].astype(str).str.lower().isin(("true", "1"))
    groups = [g for g in ("naive", "expert") if g in set(trials["expertise"])]
    w = 0.8 / max(len(groups), 1)
    for gi, g in enumerate(groups):
        x = np.arange(len(modes)) + gi * w
        sel = trials["expertise"] == g
        rate = [ok[sel & (trials["mode"] == m)].mean() if (sel & (trials["mode"] == m)).any() else np.nan
                for m in modes]
        tct = [trials.loc[sel & ok & (trials["mode"] == m), "completion_time_s"].mean() for m in modes]
        axs[0].bar(x, rate, w, label=g)
        axs[1].bar(x, tct, w, label=g)
    for ax, lab in zip(axs, ("success rate", "TCT of successful trials (s)"), strict=True):
        ax.set_xticks(np.arange(len(modes)) + 0.4 - w / 2, modes)
        ax.set_ylabel(lab)
        ax.legend(fontsize=8)
    axs[0].set_ylim(0, 1.05)
    fig.suptitle("Simulated participants", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "fig_success_tct.png", dpi=110)
    plt.close(fig)
    made.append("fig_success_tct.png")
    return made


def _md_table(df: pd.DataFrame, floatfmt: str = ".3g") -> str:
    cols = list(df.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for _, r in df.iterrows():
        cells = []
        for c in cols:
            v = r[c]
            cells.append(format(v, floatfmt) if isinstance(v, (float, np.floating)) and np.isfinite(v)
                         else ("" if isinstance(v, float) else str(v)))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def make_report(runs: str | Path, out_dir: str | Path, *, design_path: str | Path | None = None,
                workers: int = 1, extra_md: str = "", sensitivity: str | Path | None = None) -> dict[str, Any]:
    """Run the report pipeline on ``runs`` into ``out_dir``; returns the headline numbers.

    ``sensitivity`` is a ``sensitivity.md`` written by :mod:`assistdlo.study.sensitivity`; its
    table becomes the report's section on the frozen assumptions.
    """
    from assistdlo.analysis.published import load_published
    from assistdlo.study.simulate import read_manifest

    sens_md = ""
    if sensitivity is not None:
        try:
            sens_md = Path(sensitivity).read_text(encoding="utf-8").strip()
        except OSError as e:
            raise InputError(f"--sensitivity {str(sensitivity)!r}: cannot read it ({e.strerror}); "
                             "give the sensitivity.md that `python -m assistdlo.study.sensitivity` wrote") from e
    runs, out = Path(runs), Path(out_dir)
    dpath = Path(design_path) if design_path else runs / "design.toml"
    if not dpath.is_file():
        raise InputError(f"no design file: {str(dpath)!r} (give --design, or simulate into {str(runs)!r} first)")
    design = load_design(dpath)
    manifest = runs / "manifest.csv"
    rows = read_manifest(manifest)
    if not rows:
        raise InputError(f"{str(manifest)!r} is missing or empty: run `assistdlo study simulate` first")
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "params.toml", _params_toml(design))
    atomic_write_text(out / "stats_design.toml", _stats_design_toml(design))
    p = out / "params.toml"
    t0 = time.perf_counter()
    code, n_logs = _replay(runs, manifest, out / "replay", p, workers)
    codes = [code]
    t1 = time.perf_counter()
    codes.append(_trial_table(out / "replay", out / "trials.csv", p))
    if codes[-1] != 0:
        raise InputError(f"no usable trial in {str(out / 'replay')!r} (exit {codes[-1]})")
    codes.append(_stats(["--trials", str(out / "trials.csv"), "--design", str(out / "stats_design.toml"),
                         "--out", str(out / "stats"), "--params", str(p), "--no-compare-paper"]))
    timing = {"replay_s": t1 - t0, "table_and_stats_s": time.perf_counter() - t1, "logs": n_logs}
    trials = pd.read_csv(out / "trials.csv")
    modes = _conditions(design)
    table = summary_tables(trials)
    atomic_write_text(out / "tables.csv", table.to_csv(index=False))
    d = pd.to_numeric(trials["disturbance_max_m"], errors="coerce")
    # a rope point moving farther than the table is wide left the table (the physics lost it): such
    # a trial's disturbance is not a measurement; counted and left out of the statistics
    lost = d > _IMPLAUSIBLE_M
    dist = (trials.assign(d=d.where(~lost), lost=lost).groupby("mode", sort=False)
            .agg(trials=("d", "size"), implausible=("lost", "sum"), mean_m=("d", "mean"),
                 median_m=("d", "median"), max_m=("d", "max")).reindex(modes).reset_index())
    atomic_write_text(out / "disturbance.csv", dist.to_csv(index=False))
    dirs = directions(table, load_published(), reference=modes[0])
    atomic_write_text(out / "directions.csv", dirs.to_csv(index=False))
    figs = _figures(trials, out, modes)
    man = pd.DataFrame(rows)
    wall = pd.to_numeric(man.get("wall_s"), errors="coerce")
    cpu = pd.to_numeric(man.get("cpu_s"), errors="coerce") if "cpu_s" in man else pd.Series(dtype=float)
    sim = pd.to_numeric(man.get("sim_s"), errors="coerce")
    fixed = [m for m in modes if m in design.params().study.modes]
    extra_sections = [_cost_md(wall, cpu, sim, timing)]
    for cand in (m for m in modes if m not in fixed):
        cmp_table, verdict = against_best_fixed(trials, fixed, cand)
        atomic_write_text(out / f"{cand}_vs_fixed.csv", cmp_table.to_csv(index=False))
        extra_sections.append(_candidate_md(cand, fixed, cmp_table, verdict))
    if sens_md:
        extra_sections.append("## Sensitivity to the frozen assumptions (each halved and doubled)\n\n"
                              + sens_md.replace("\n# ", "\n### "))
    md = _markdown(design, trials, table, dist, dirs, figs, codes, wall, "\n\n".join([*extra_sections, extra_md]))
    atomic_write_text(out / "report.md", md)
    return {"table": table, "directions": dirs, "disturbance": dist, "exit_codes": codes}


def _cost_md(wall: pd.Series, cpu: pd.Series, sim: pd.Series, timing: dict) -> str:
    lines = ["## Cost", ""]
    lines.append(f"- Simulation: {len(sim)} trials, {np.nansum(sim):.0f} simulated s; worker wall time "
                 f"{np.nansum(wall):.0f} s (sum over trials; a shared machine inflates it)"
                 + (f", worker CPU time {np.nansum(cpu):.0f} s ({np.nansum(cpu) / max(np.nansum(sim), 1e-9):.2f} "
                    f"CPU s per simulated s; {np.nansum(cpu) / 2 / 60:.1f} min on an idle 2-core machine)"
                    if cpu.notna().any() else "") + ".")
    lines.append(f"- Report: replay of {timing['logs']} logs (`--mode recorded`, perception cache 'use') "
                 f"{timing['replay_s']:.0f} s wall (a rerun skips the logs whose replay is up to date); trial table "
                 f"and statistics {timing['table_and_stats_s']:.0f} s.")
    return "\n".join(lines)


def _candidate_md(cand: str, fixed: list[str], table: pd.DataFrame, verdict: dict) -> str:
    pooled = verdict["pooled"]
    pool = pd.DataFrame([{"mode": m, "trials": c["trials"], "success_rate": c["success_rate"],
                          "tct_mean_s": c["tct_mean_s"], "disturbance_median_m": c["disturbance_median_m"]}
                         for m, c in pooled.items()])
    sf = verdict["shortfall"]
    goal1 = ("met" if verdict["both_groups_as_good"] else
             f"not met (worst group: success {sf.get('worst_group_diff', float('nan')):+.3f} against its best "
             f"fixed mode, 95% CI upper end {sf.get('worst_group_ci_high', float('nan')):+.3f})")
    goal2 = ("met" if verdict["beats_every_fixed_pooled"] else
             f"not met ({sf.get('pooled_diff', float('nan')):+.3f} success rate against "
             f"{sf.get('best_pooled_fixed', '?')}, the best fixed mode pooled)")
    return "\n".join([
        f"## {cand} against the best fixed mode (issue 19)",
        "",
        f"Per group and rope, the best of {', '.join(fixed)} (highest success rate; ties: lower TCT) beside "
        f"{cand}; `diff` = {cand} - best, with its 95% Newcombe interval (`{cand}_vs_fixed.csv`). Nothing in the "
        f"frozen assumptions is tuned for {cand}: it gets the family assumption of a mode that shows the fine cloud.",
        "",
        _md_table(table),
        "",
        "Pooled over groups and ropes:",
        "",
        _md_table(pool),
        "",
        f"- Goal 1 (for both groups at least as good as the best fixed mode within the CI): **{goal1}**.",
        f"- Goal 2 (better than every fixed mode averaged over groups and ropes): **{goal2}**.",
    ])


def _markdown(design: StudyDesign, trials: pd.DataFrame, table: pd.DataFrame, dist: pd.DataFrame,
              dirs: pd.DataFrame, figs: list[str], codes: list[int], wall: pd.Series, extra: str) -> str:
    ins = design.params().insilico
    mg = table[(table.rope == "all") & (table["mode"] != "all")][
        ["mode", "expertise", "trials", "successes", "success_rate", "tct_mean_s", "tct_sd_s"]]
    agree = int((dirs.agrees == "yes").sum())
    n_dir = int((dirs.agrees != "n/a").sum())
    parts = [
        f"# In-silico study report: {design.name}",
        "",
        _DISCLAIMER,
        "",
        f"Design: {sum(design.participants.values())} simulated participants "
        f"({', '.join(f'{n} {g}' for g, n in design.participants.items())}) x {len(design.modes)} modes "
        f"({', '.join(design.modes)}) x {len(design.ropes)} ropes ({', '.join(design.ropes)}) x "
        f"{design.repeats} repeat(s) = {design.n_trials} trials; time limit {design.time_limit_s:g} s; "
        f"perception **{design.perception}**; seed {design.seed}; mode order {design.order}.",
        f"Trials in the table: {len(trials)}. Simulation: {np.nansum(wall):.0f} s of worker wall time "
        f"(sum over trials). Pipeline exit codes (replay, trials, stats): {codes}.",
        "",
        "Success = zero crossings of the rope's top-down projection (simulator ground truth), held "
        f"{ins.success_hold_s:g} s, within the time limit and with no safety stop; TCT = start to "
        "the first crossing-free state that lasted that long. The table comes from the lab's "
        "pipeline: `assistdlo replay --mode recorded` -> `assistdlo trials` -> `assistdlo-stats` "
        "(statistics in `stats/`).",
        "",
        "## Success and TCT by mode and group",
        "",
        _md_table(mg),
        "",
        "By mode x expertise x rope: `tables.csv`.",
        "",
        "## Disturbance per mode (funnel, not magnet)",
        "",
        "Per trial, the largest displacement of rope points farther than "
        f"{ins.neighbourhood_m * 1000:g} mm from the aimed grasp point during each grasp's approach "
        "(move start to gripper closing), relative to where they lay at the move's start. "
        f"`implausible`: trials where a rope point moved more than {_IMPLAUSIBLE_M:g} m (the rope "
        "left the table: a simulation failure), left out of the statistics.",
        "",
        _md_table(dist),
        "",
        *[f"![{f}]({f})" for f in figs],
        "",
        "## Directions of the effects against the paper's human study",
        "",
        f"{agree} of {n_dir} comparable directions agree.",
        "",
        _md_table(dirs),
        "",
        "## Assumptions (frozen; by mode family, read from the mode)",
        "",
        "- PT (no fine cloud shown): the operator uses its own estimates (depth misestimate, aiming error).",
        f"- Modes that show the fine rope cloud (VA, SA-LB, SA-CBF, any later one that does): depth "
        f"misestimate x {ins.visual_depth_factor:g} (`insilico.visual_depth_factor`), aiming error x "
        f"{ins.visual_grasp_error_factor:g} (`insilico.visual_grasp_error_factor`).",
        "- SA-LB / SA-CBF: the controllers as implemented, on the perceived rope; no assumed benefit.",
        "- Group skills (means; per-participant log-normal spread "
        f"{ins.participant_spread:g}): see `assistdlo params` section `insilico`.",
        "",
    ]
    if extra:
        parts += [extra, ""]
    return "\n".join(parts)
