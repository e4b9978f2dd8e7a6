"""Replay statistics: the per-trial JSON summary (deterministic) and timings.

:class:`ReplayStats` accumulates what a replay saw. Its :meth:`summary` holds
only values that depend on the log and the parameters, so it is
byte-identical between runs; wall-clock latencies go to :meth:`timing`
(``<trial>.timing.json``), which is not.
"""

from __future__ import annotations

import math
from collections import Counter, defaultdict
from typing import Any

import numpy as np

from assistdlo.params import Params
from assistdlo.types import ArmCommand

__all__ = ["ReplayStats", "trial_outcome"]

TERMINAL_EVENTS = ("success", "failure")


def trial_outcome(events: list[tuple[float, str]], params: Params) -> dict[str, Any]:
    """Outcome and completion time from ``/trial/events`` ``(log time s, name)``.

    The trial runs from the first ``start`` to the first ``success`` or
    ``failure`` after it. ``study.safety_stops_for_failure`` safety stops fail
    it at the last of them; a success after ``study.time_limit_s`` is a
    failure. Without a terminal event the outcome is ``incomplete``.

    Returns
    -------
    dict
        ``outcome`` ('success', 'failure', 'incomplete' or 'no_start'),
        ``completion_time_s`` (None unless success), ``start_s``, ``end_s``,
        ``safety_stops``, ``reason``.
    """
    st = params.study
    start = next((t for t, e in events if e == "start"), None)
    out: dict[str, Any] = {"outcome": "no_start", "completion_time_s": None, "start_s": start,
                           "end_s": None, "safety_stops": 0, "reason": "no 'start' event"}
    if start is None:
        return out
    stops = 0
    for t, e in events:
        if t < start:
            continue
        if e == "safety_stop":
            stops += 1
            if stops >= st.safety_stops_for_failure:
                out.update(outcome="failure", end_s=t, reason=f"{stops} safety stops")
                break
        elif e in TERMINAL_EVENTS:
            out.update(outcome=e, end_s=t, reason=f"'{e}' event")
            break
    else:
        out.update(outcome="incomplete", reason="no 'success' or 'failure' event")
    out["safety_stops"] = stops
    if out["outcome"] == "success":
        duration = out["end_s"] - start
        if duration > st.time_limit_s:
            out.update(outcome="failure", reason=f"time limit {st.time_limit_s} s exceeded")
        else:
            out["completion_time_s"] = duration
    return out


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

    def __init__(self, params: Params) -> None:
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

    def frame(self, camera: str, processed: bool) -> None:
        (self.frames if processed else self.frames_skipped)[camera] += 1

    def observation(self, n_points: int, timings_s: dict[str, float]) -> None:
        self.observations += 1
        self.empty_observations += n_points == 0
        self.rope_points.append(int(n_points))
        for k, v in timings_s.items():
            self.timings[f"perception.{k}"].append(float(v))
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

    def gripper(self, arm: str, source: str, stamp: float, closed: bool) -> None:
        key = (arm, source)
        if self._gripper.get(key, False) != closed:
            self.grasps.append({"arm": arm, "source": source, "stamp_s": _round(stamp),
                                "event": "close" if closed else "open"})
        self._gripper[key] = closed

    def summary(self, *, name: str, inputs: list[str], mode: str, duration_s: float,
                messages_read: int, outputs: dict[str, str], params_sha256: str) -> dict[str, Any]:
        """The deterministic summary (JSON-ready)."""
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
            "trial_events": [{"t_s": _round(t), "event": e} for t, e in self.events],
            **{k: (_round(v) if isinstance(v, float) else v)
               for k, v in trial_outcome(self.events, self.params).items()},
            "outputs": outputs,
        }

    def timing(self, wall_s: float, duration_s: float) -> dict[str, Any]:
        """Wall-clock latencies per stage (not deterministic)."""
        return {
            "wall_s": wall_s,
            "realtime_factor": duration_s / wall_s if wall_s > 0 else None,
            "stages": {k: _stats_ms(v) for k, v in sorted(self.timings.items())},
        }
