"""Replay statistics: the per-trial JSON summary (deterministic) and timings.

:class:`ReplayStats` accumulates what a replay saw. Its :meth:`summary` holds
only values that depend on the log and the parameters, so it is
byte-identical between runs; wall-clock latencies go to :meth:`timing`
(``<trial>.timing.json``), which is not.
"""

from __future__ import annotations

import math
from collections import Counter, defaultdict
from typing import Any, Protocol

import numpy as np

from assistdlo.analysis.params import StudyParams
from assistdlo.replay.params import ReplayParams
from assistdlo.types import ArmCommand

__all__ = ["ReplayStats", "StatsConfig", "trial_outcome"]



class StatsConfig(Protocol):
    """The sections :class:`ReplayStats` reads (the aggregate ``Params`` is one)."""

    @property
    def replay(self) -> ReplayParams: ...

    @property
    def study(self) -> StudyParams: ...


def trial_outcome(events: list[tuple[float, str]], study: StudyParams,
                  log_end_s: float | None = None) -> dict[str, Any]:
    """Outcome of the first trial of ``/trial/events`` ``(log time s, name)``.

    The trials are cut by :func:`assistdlo.analysis.trialtable.segment_trials`
    (the study table's rules). Returns ``outcome`` ('success', 'failure',
    'incomplete' or 'no_start'), ``completion_time_s`` (s; the time limit for a
    failure; None otherwise), ``start_s``, ``end_s``, ``safety_stops``,
    ``reason``, and ``trials`` (every trial of the log).
    """
    from assistdlo.analysis.trialtable import segment_trials

    st = study
    trials = segment_trials(events, time_limit_s=st.time_limit_s,
                            safety_stops_for_failure=st.safety_stops_for_failure, log_end_s=log_end_s)
    if not trials:
        return {"outcome": "no_start", "completion_time_s": None, "start_s": None, "end_s": None,
                "safety_stops": 0, "reason": "no 'start' event", "trials": []}
    first = trials[0]
    if first["excluded"]:
        outcome, reason = "incomplete", first["excluded"]
    else:
        outcome = "success" if first["success"] else "failure"
        reason = {"": "'success' event", "operator": "'failure' event",
                  "time_limit": f"time limit {st.time_limit_s:g} s reached",
                  "safety_stops": f"{first['safety_stops']} safety stops"}[first["failure_reason"]]
    return {"outcome": outcome, "completion_time_s": first["completion_time_s"],
            "start_s": first["start_s"], "end_s": first["end_s"],
            "safety_stops": first["safety_stops"], "reason": reason,
            "trials": [{k: (_round(v) if isinstance(v, float) else v) for k, v in t.items()}
                       for t in trials]}


def _round(x: float | None, nd: int = 9) -> float | None:
    return None if x is None else round(float(x), nd)


def _stats_ms(samples: list[float]) -> dict[str, float]:
    if not samples:
        return {"n": 0}
    a = np.asarray(samples) * 1e3
    return {"n": len(a), "median_ms": float(np.median(a)), "p99_ms": float(np.percentile(a, 99)),
            "mean_ms": float(a.mean()), "max_ms": float(a.max())}


class ReplayStats:
    """Accumulate a replay's counts, engagement, barrier values and events."""

    def __init__(self, params: StatsConfig) -> None:
        self.params = params
        self.frames: Counter[str] = Counter()
        self.frames_skipped: Counter[str] = Counter()
        self.observations = 0
        self.empty_observations = 0
        self.rope_points: list[int] = []
        self.commands: Counter[str] = Counter()
        self.engaged_s: defaultdict[str, float] = defaultdict(float)
        self.flags: defaultdict[str, Counter[str]] = defaultdict(Counter)
        self.min_h: float | None = None
        self.qp_active = 0
        self.qp_clamped = 0
        self.grasps: list[dict[str, Any]] = []
        self.events: list[tuple[float, str]] = []
        self.modes: list[tuple[float, str]] = []
        self._last: dict[str, tuple[float, bool]] = {}
        self._gripper: dict[tuple[str, str], bool] = {}
        self.timings: defaultdict[str, list[float]] = defaultdict(list)
        self.alpha: dict[str, list[float]] = {}  # arm -> [n, sum, min, max, s at 0, s at 1] (adaptive)
        self._alpha_last: dict[str, tuple[float, float]] = {}

    def _authority(self, cmd: ArmCommand) -> None:
        """The adaptive mode's alpha (commands with ``alpha_reason``): count, sum, range, time at 0 and 1."""
        alpha = cmd.diagnostics["alpha"]
        acc = self.alpha.setdefault(cmd.arm, [0, 0.0, alpha, alpha, 0.0, 0.0])
        acc[0] += 1
        acc[1] += alpha
        acc[2], acc[3] = min(acc[2], alpha), max(acc[3], alpha)
        prev = self._alpha_last.get(cmd.arm)
        if prev is not None:  # the interval since the last command at that command's alpha
            dt = min(max(cmd.stamp - prev[0], 0.0), self.params.replay.engaged_gap_max_s)
            acc[4] += dt if prev[1] == 0.0 else 0.0
            acc[5] += dt if prev[1] == 1.0 else 0.0
        self._alpha_last[cmd.arm] = (cmd.stamp, alpha)

    def frame(self, camera: str, processed: bool) -> None:
        (self.frames if processed else self.frames_skipped)[camera] += 1

    def observation(self, n_points: int, timings_s: dict[str, float]) -> None:
        self.observations += 1
        self.empty_observations += n_points == 0
        self.rope_points.append(int(n_points))
        for k, v in timings_s.items():
            self.timings[f"perception.{k}"].append(float(v))
        if timings_s:  # none for a result from the perception cache
            self.timings["perception.total"].append(float(sum(timings_s.values())))

    def command(self, cmd: ArmCommand) -> None:
        arm = cmd.arm
        self.commands[arm] += 1
        prev = self._last.get(arm)
        if prev is not None and prev[1]:
            self.engaged_s[arm] += min(max(cmd.stamp - prev[0], 0.0),
                                       self.params.replay.engaged_gap_max_s)
        self._last[arm] = (cmd.stamp, bool(cmd.engaged))
        for f in cmd.flags:
            self.flags[arm][f] += 1
        h = cmd.diagnostics.get("h")
        if h is not None and math.isfinite(h):
            self.min_h = h if self.min_h is None else min(self.min_h, h)
        self.qp_active += cmd.diagnostics.get("qp_active", 0.0) > 0.0
        self.qp_clamped += "qp_clamped" in cmd.flags
        if "alpha_reason" in cmd.diagnostics:
            self._authority(cmd)

    def gripper(self, arm: str, source: str, stamp: float, closed: bool) -> None:
        key = (arm, source)
        if self._gripper.get(key, False) != closed:
            self.grasps.append({"arm": arm, "source": source, "stamp_s": _round(stamp),
                                "event": "close" if closed else "open"})
        self._gripper[key] = closed

    def summary(self, *, name: str, inputs: list[str], mode: str, duration_s: float,
                messages_read: int, outputs: dict[str, str], params_sha256: str,
                log_range_s: tuple[float, float] | None = None,
                override: dict[str, Any] | None = None) -> dict[str, Any]:
        """The deterministic summary (JSON-ready).

        ``override`` (``start_s``/``end_s`` from the log's start, ``outcome``)
        replaces the recorded trial events for the outcome fields.
        """
        t0, t1 = log_range_s or (None, None)
        events = self.events
        if override:
            events = [(t0 + override["start_s"], "start")]
            if override.get("end_s") is not None:
                events.append((t0 + override["end_s"], override["outcome"]))
        dur = max(duration_s, 1e-9)
        arms = sorted(set(self.commands) | set(self.engaged_s))
        return {
            "trial": name,
            "inputs": inputs,
            "mode": mode,
            "modes_recorded": [{"t_s": _round(t), "mode": m} for t, m in self.modes],
            "params_sha256": params_sha256,
            "duration_s": _round(duration_s),
            "messages_read": int(messages_read),
            "frames_processed": {c: int(n) for c, n in sorted(self.frames.items())},
            "frames_skipped": {c: int(n) for c, n in sorted(self.frames_skipped.items())},
            "perception_rate_hz": {c: _round(n / dur, 6) for c, n in sorted(self.frames.items())},
            "observations": self.observations,
            "empty_observations": int(self.empty_observations),
            "rope_points_median": float(np.median(self.rope_points)) if self.rope_points else 0.0,
            "commands": {a: int(self.commands[a]) for a in arms},
            "time_engaged_s": {a: _round(self.engaged_s[a]) for a in arms},
            "flags": {a: dict(sorted(self.flags[a].items())) for a in arms},
            "min_barrier_h_m": _round(self.min_h),
            "qp_corrections": int(self.qp_active),
            "qp_clamped": int(self.qp_clamped),
            "grasp_events": self.grasps,
            **({"alpha": {a: {"commands": int(v[0]), "mean": _round(v[1] / v[0]), "min": _round(v[2]),
                              "max": _round(v[3]), "time_at_0_s": _round(v[4]), "time_at_1_s": _round(v[5])}
                          for a, v in sorted(self.alpha.items())}} if self.alpha else {}),
            "trial_events": [{"t_s": _round(t), "event": e} for t, e in self.events],
            "log_start_s": _round(t0), "log_end_s": _round(t1),
            **({"outcome_override": override} if override else {}),
            **{k: (_round(v) if isinstance(v, float) else v)
               for k, v in trial_outcome(events, self.params.study, t1).items()},
            "outputs": outputs,
        }

    def timing(self, wall_s: float, duration_s: float) -> dict[str, Any]:
        """Wall-clock latencies per stage (not deterministic)."""
        return {
            "wall_s": wall_s,
            "realtime_factor": duration_s / wall_s if wall_s > 0 else None,
            "stages": {k: _stats_ms(v) for k, v in sorted(self.timings.items())},
        }
