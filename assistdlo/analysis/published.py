"""The paper's published study numbers (``assistdlo_published.json``) and the reconstruction targets.

The JSON is looked up in ``shared/published/`` next to the repository first (the
team's reference copy) and falls back to the copy bundled in ``data/study/``, so
the package works without ``shared/``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from assistdlo.errors import InputError
from assistdlo.ropes import data_dir

__all__ = [
    "KEPT_INCONSISTENT",
    "STUDY_DIR",
    "Target",
    "load_published",
    "published_path",
    "success_targets",
    "tct_targets",
]

#: The bundled study data folder (``data/study``).
STUDY_DIR = data_dir() / "study"
_SHARED = Path(__file__).resolve().parents[3] / "shared" / "published" / "assistdlo_published.json"


def published_path() -> Path:
    """Path of the published-numbers JSON: ``shared/`` first, else ``data/study/published.json``."""
    return _SHARED if _SHARED.is_file() else STUDY_DIR / "published.json"


def load_published(path: str | Path | None = None) -> dict[str, Any]:
    """Load the published numbers as a nested dict.

    Raises
    ------
    InputError
        The file is missing or not valid JSON.
    """
    p = Path(path) if path is not None else published_path()
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError as err:
        raise InputError(f"published-numbers file {str(p)!r} does not exist") from err
    except json.JSONDecodeError as err:
        raise InputError(f"published-numbers file {str(p)!r} is not valid JSON: {err}") from err


@dataclass(frozen=True)
class Target:
    """One published descriptive number the reconstruction must reproduce.

    ``where`` selects trials: keys among ``expertise``, ``mode``, ``rope``.
    ``stat`` is ``count`` (successes), ``mean``, ``sd`` or ``median`` (completion
    time of successful trials, s). ``decimals`` is the printed precision: a value
    agrees when it is within half a unit of the last printed digit.
    """

    name: str
    where: tuple[tuple[str, str], ...]
    stat: str
    value: float
    decimals: int

    @property
    def half_unit(self) -> float:
        return 0.5 * 10.0 ** (-self.decimals)

    def agrees(self, reproduced: float) -> bool:
        """Within half a unit of the last printed digit (counts: exactly equal)."""
        if self.stat == "count":
            return round(reproduced) == int(self.value) and abs(reproduced - self.value) < 1e-9
        return abs(reproduced - self.value) <= self.half_unit + 1e-9


#: Published numbers that contradict others and are NOT reproduced (see data/study/README.md):
#: the naive VA completion-time n=34 contradicts 66.67 % of 48 = 32 successes, the overall
#: VA count 66 = 32 naive + 34 expert, and "experts above 80 % in all modes but SA-LB"
#: (34 naive would leave 32/40 = 80.0 % for expert VA). We keep 32.
KEPT_INCONSISTENT: frozenset[tuple[str, str]] = frozenset({("naive", "VA")})


def _w(**kw: str) -> tuple[tuple[str, str], ...]:
    return tuple(sorted(kw.items()))


def success_targets(pub: dict[str, Any]) -> list[Target]:
    """Exact success-count targets: per mode, per mode x expertise, per rope, named cells."""
    out: list[Target] = []
    for mode in pub["design"]["modes"]:
        out.append(Target(f"success {mode} all", _w(mode=mode), "count",
                          pub["success_by_mode_all"][mode]["successes"], 0))
    naive = pub["naive"]["success_counts_of_48"]
    expert = pub["expert"]["success_counts_of_40_derived"]
    for mode in pub["design"]["modes"]:
        total = pub["success_by_mode_all"][mode]["successes"]
        n_naive = naive.get(mode, total - expert[mode])
        out.append(Target(f"success {mode} naive", _w(mode=mode, expertise="naive"), "count", n_naive, 0))
        out.append(Target(f"success {mode} expert", _w(mode=mode, expertise="expert"), "count",
                          expert[mode], 0))
    for rope, rec in pub["by_rope_all"].items():
        if isinstance(rec, dict):
            out.append(Target(f"success {rope} all", _w(rope=rope), "count", rec["successes_of_88"], 0))
    n_naive = pub["design"]["participants"]["naive"]
    for mode, pct in pub["rope_mode_cells"]["Orange_naive_success_pct"].items():
        if mode.startswith("p_"):
            continue
        out.append(Target(f"success Orange naive {mode}", _w(rope="Orange", mode=mode, expertise="naive"),
                          "count", round(pct / 100.0 * n_naive), 0))
    n_expert = pub["design"]["participants"]["expert"]
    gev = pub["rope_mode_cells"]["Green_expert_VA"]
    out.append(Target("success Green expert VA", _w(rope="Green", mode="VA", expertise="expert"),
                      "count", round(gev["success_pct"] / 100.0 * n_expert), 0))
    return out


def tct_targets(pub: dict[str, Any]) -> list[Target]:
    """Completion-time targets (successful trials): n, mean, SD, median per mode; group, rope, cells."""
    out: list[Target] = []
    for mode in pub["design"]["modes"]:
        rec = pub["tct_by_mode_all_successful"][mode]
        out.append(Target(f"tct n {mode}", _w(mode=mode), "count", rec["n"], 0))
        out.append(Target(f"tct mean {mode}", _w(mode=mode), "mean", rec["mean"], 2))
        out.append(Target(f"tct sd {mode}", _w(mode=mode), "sd", rec["sd"], 2))
        out.append(Target(f"tct median {mode}", _w(mode=mode), "median", rec["median"], 1))
    for group in ("naive", "expert"):
        for mode, rec in pub[group]["tct_mean"].items():
            out.append(Target(f"tct mean {mode} {group}", _w(mode=mode, expertise=group), "mean",
                              rec["mean"], 2))
            if "n" in rec and (group, mode) not in KEPT_INCONSISTENT:
                out.append(Target(f"tct n {mode} {group}", _w(mode=mode, expertise=group), "count",
                                  rec["n"], 0))
    for rope, rec in pub["by_rope_all"].items():
        if isinstance(rec, dict):
            out.append(Target(f"tct mean {rope} all", _w(rope=rope), "mean", rec["mean_tct"], 2))
    cells = pub["rope_mode_cells"]
    for mode in ("PT", "SA-CBF"):
        out.append(Target(f"tct mean Red {mode} all", _w(rope="Red", mode=mode), "mean",
                          cells["Red_tct_all"][mode], 2))
    for mode in ("PT", "VA"):
        out.append(Target(f"tct mean Blue {mode} naive", _w(rope="Blue", mode=mode, expertise="naive"),
                          "mean", cells["Blue_naive_tct"][mode], 1))
    out.append(Target("tct mean Green VA expert", _w(rope="Green", mode="VA", expertise="expert"),
                      "mean", cells["Green_expert_VA"]["mean_tct"], 1))
    return out
