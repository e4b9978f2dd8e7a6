"""In-silico study designs: a TOML file -> the list of trials to simulate.

Keys (all but ``participants`` optional)::

    name = "..."
    seed = 1                          # everything random derives from it
    participants = { naive = 6, expert = 6 }
    modes = ["pt", "va", "sa-lb", "sa-cbf"]   # any mode the runner accepts, first = reference
    ropes = ["Blue", "Green"]         # names in data/ropes.toml
    repeats = 1
    order = "latin"                   # "latin": mode order counterbalanced (Williams rows), or "fixed"
    perception = "oracle"             # or "rendered"
    time_limit_s = 180.0              # default: params study.time_limit_s (the paper's 180 s)
    [params]                          # parameter overrides for every trial (any section)
    online = { sim_width_px = 320 }

Participants are ``N01..`` (naive) and ``E01..`` (expert); each gets one skill
draw (:mod:`~assistdlo.study.skill`). Within a participant, modes come in
blocks (counterbalanced order), ropes in a participant-rotated order inside each
block. A trial's layout seed depends on (participant, rope, repeat) only, so a
participant meets the *same* tangle under every mode (a paired comparison);
its crossing count is drawn in ``[insilico.crossings_min, crossings_max]``.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from assistdlo.errors import ConfigError, InputError, format_choices
from assistdlo.files import read_toml
from assistdlo.params import Params, load_params

__all__ = ["PERCEPTION", "StudyDesign", "load_design", "trial_specs"]

PERCEPTION = ("oracle", "rendered")
_KEYS = {"name", "seed", "participants", "modes", "ropes", "repeats", "order", "perception",
         "time_limit_s", "params"}


@dataclass(frozen=True)
class StudyDesign:
    """A parsed design file (see the module docs)."""

    path: Path | None
    name: str
    seed: int
    participants: dict[str, int]
    modes: tuple[str, ...]
    ropes: tuple[str, ...]
    repeats: int = 1
    order: str = "latin"
    perception: str = "oracle"
    time_limit_s: float = 180.0
    overrides: dict[str, Any] = field(default_factory=dict)

    def params(self) -> Params:
        return load_params(overrides=self.overrides)

    @property
    def n_trials(self) -> int:
        return sum(self.participants.values()) * len(self.modes) * len(self.ropes) * self.repeats


def _err(path: Path | None, key: str, value: Any, valid: str) -> ConfigError:
    where = f"design {str(path)!r}" if path else "design"
    return ConfigError(f"{where}: {key} = {value!r} is not valid; {valid}")


def load_design(path: str | Path | None = None, data: dict | None = None) -> StudyDesign:
    """Parse a design TOML file (or its ``data`` as a dict); one clear error per bad key."""
    from assistdlo.assist.modes import ALL_MODES as RUNNER_MODES
    from assistdlo.ropes import get_rope

    p = Path(path) if path is not None else None
    if data is None:
        if p is None:
            raise InputError("load_design needs a path or data")
        data = read_toml(p, "design file")
    unknown = sorted(set(data) - _KEYS)
    if unknown:
        raise _err(p, unknown[0], data[unknown[0]], f"known keys are {format_choices(sorted(_KEYS))}")
    parts = data.get("participants")
    if not isinstance(parts, dict) or not parts:
        raise _err(p, "participants", parts, "give counts per group, e.g. { naive = 6, expert = 6 }")
    for g, n in parts.items():
        if g not in ("naive", "expert"):
            raise _err(p, f"participants.{g}", n, "groups are 'naive' and 'expert'")
        if not isinstance(n, int) or isinstance(n, bool) or n < 0 or n > 99:
            raise _err(p, f"participants.{g}", n, "an integer count 0-99")
    if sum(parts.values()) == 0:
        raise _err(p, "participants", parts, "at least one participant")
    modes = data.get("modes", ["pt", "va", "sa-lb", "sa-cbf"])
    if not isinstance(modes, list) or not modes or len(set(modes)) != len(modes):
        raise _err(p, "modes", modes, "a non-empty list of distinct mode names")
    for m in modes:
        if m not in RUNNER_MODES:
            raise _err(p, "modes", m, f"modes the runner accepts are {format_choices(RUNNER_MODES)}")
    ropes = data.get("ropes", ["Blue", "Green"])
    if not isinstance(ropes, list) or not ropes or len(set(ropes)) != len(ropes):
        raise _err(p, "ropes", ropes, "a non-empty list of distinct rope names")
    for r in ropes:
        try:
            get_rope(r)
        except (InputError, KeyError) as e:
            raise _err(p, "ropes", r, f"a rope of data/ropes.toml ({e})") from e
    repeats = data.get("repeats", 1)
    if not isinstance(repeats, int) or isinstance(repeats, bool) or not 1 <= repeats <= 20:
        raise _err(p, "repeats", repeats, "an integer 1-20")
    order = data.get("order", "latin")
    if order not in ("latin", "fixed"):
        raise _err(p, "order", order, "'latin' (counterbalanced) or 'fixed'")
    perception = data.get("perception", "oracle")
    if perception not in PERCEPTION:
        raise _err(p, "perception", perception, f"one of {format_choices(PERCEPTION)}")
    seed = data.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise _err(p, "seed", seed, "an integer >= 0")
    overrides = data.get("params", {})
    if not isinstance(overrides, dict):
        raise _err(p, "params", overrides, "a table of parameter sections")
    try:
        params = load_params(overrides=overrides)
    except ConfigError as e:
        raise ConfigError(f"design {str(p)!r} [params]: {e}") from e
    limit = data.get("time_limit_s", params.study.time_limit_s)
    if not isinstance(limit, (int, float)) or isinstance(limit, bool) or not 0 < limit <= 3600:
        raise _err(p, "time_limit_s", limit, "seconds, 0 < limit <= 3600")
    ins = params.insilico
    if ins.crossings_min > ins.crossings_max:
        raise _err(p, "params.insilico.crossings_min", ins.crossings_min,
                   f"at most crossings_max ({ins.crossings_max})")
    return StudyDesign(p, str(data.get("name", p.stem if p else "design")), seed,
                       {g: int(n) for g, n in parts.items()}, tuple(modes), tuple(ropes), repeats, order,
                       perception, float(limit), overrides)


def _seed(*parts: Any) -> int:
    """A 31-bit seed from any parts (stable across runs and machines)."""
    return int.from_bytes(hashlib.sha256(repr(parts).encode()).digest()[:4], "little") & 0x7FFFFFFF


def _williams(n: int, row: int) -> list[int]:
    """Row ``row`` of a Williams (balanced Latin square) design for ``n`` conditions."""
    base, lo, hi = [0], 1, n - 1
    while len(base) < n:
        base.append(lo)
        lo += 1
        if len(base) < n:
            base.append(hi)
            hi -= 1
    seq = [(b + row) % n for b in base]
    return seq[::-1] if (n % 2 == 1 and (row // n) % 2 == 1) else seq


def participants(design: StudyDesign) -> list[tuple[str, str]]:
    """``(participant id, group)`` in design order: naive ``N01..`` then expert ``E01..``."""
    out = []
    for g in ("naive", "expert"):
        out += [(f"{g[0].upper()}{i + 1:02d}", g) for i in range(design.participants.get(g, 0))]
    return out


def trial_specs(design: StudyDesign) -> list[dict[str, Any]]:
    """Every trial of ``design`` as a picklable dict for :func:`~assistdlo.study.trial.run_trial`."""
    from assistdlo.study.skill import draw_skill

    params = design.params()
    ins = params.insilico
    specs = []
    for pi, (pid, group) in enumerate(participants(design)):
        skill = draw_skill(group, ins, np.random.default_rng(_seed(design.seed, "skill", pid))).as_dict()
        nm = len(design.modes)
        mode_order = _williams(nm, pi) if design.order == "latin" else list(range(nm))
        order = 0
        for bi, mi in enumerate(mode_order):
            mode = design.modes[mi]
            nr = len(design.ropes)
            for rj in range(nr):
                rope = design.ropes[(rj + pi + bi) % nr] if design.order == "latin" else design.ropes[rj]
                for rep in range(design.repeats):
                    order += 1
                    lseed = _seed(design.seed, "layout", pid, rope, rep)
                    k = int(np.random.default_rng(lseed).integers(ins.crossings_min, ins.crossings_max + 1))
                    name = f"{pid}_{mode}_{rope}_r{rep + 1}"
                    specs.append({
                        "name": name, "participant": pid, "expertise": group, "rope": rope, "mode": mode,
                        "trial": name, "order": order, "repeat": rep + 1, "layout_seed": lseed,
                        "crossings": k, "operator_seed": _seed(design.seed, "operator", name),
                        "skill": skill, "perception": design.perception, "time_limit_s": design.time_limit_s,
                        "overrides": design.overrides,
                    })
    return specs
