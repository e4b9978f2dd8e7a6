"""Online operator proficiency over a sliding window (the ``adaptive`` mode's first estimate).

:class:`ProficiencyEstimator` turns the human's hand positions, the gripper
state and the intent target into a *struggle score* in [0, 1] (0: proficient,
1: struggling). Five signals, each scored in [0, 1] over the last
``adaptive.window_s`` seconds of human input:

Efficiency and hesitation count only while an approach is under way: once the
hand is ``min_path_m`` from where it was at the start or the last release (a
displacement, so tremor never adds up to one), so a resting idle arm gives no
evidence either way.

* **approach-path efficiency** (phases approach and grasp): distance gained
  towards the current target divided by the path length travelled (of the
  jitter-filtered velocity, see tremor), scored ``1 - efficiency``; neutral
  (left out) under ``min_path_m`` of path;
* **hesitation**: the share of approach time (outside ``grasp_radius_m`` of the
  target) with the hand speed, low-passed with time constant
  ``hesitation_lowpass_s``, under ``hesitation_speed_m_per_s``;
* **depth overshoot**: entries of the hand deeper than ``overshoot_depth_m``
  below the target point (re-armed once the hand is back above the target
  point, so tremor at the threshold counts once), per ``events_ref``;
* **failed grasps**: a gripper (robot) closed farther than ``grasp_miss_m`` from
  the last target aimed at, or released within ``failed_grasp_s``, per
  ``events_ref``;
* **tremor**: the RMS of the hand velocity's 3-12 Hz band (the difference of
  two first-order low-passes, time constants ``tremor_jitter_s`` and
  ``tremor_lowpass_s``), per ``tremor_ref_m_per_s``.

The score is their weighted mean (``weight_*``), blended with
``prior_struggle`` while the window is still filling. Only distinct,
increasing human stamps make samples (a control loop faster than the VR input
repeats stamps); a gap longer than ``control.human_input_timeout_s`` restarts
the velocity. Running sums make an update O(1) amortised. Deterministic: the
state depends only on the inputs given.
"""

from __future__ import annotations

import math
from collections import deque

from assistdlo.assist.params import AdaptiveParams, AssistConfig

__all__ = ["COMPONENTS", "ProficiencyEstimator"]

COMPONENTS = ("efficiency", "hesitation", "overshoot", "failed_grasp", "tremor")


def _lowpass(y: list[float] | None, v: tuple[float, float, float], dt: float, tau: float) -> list[float]:
    """One step of the first-order low-pass ``y += (1 - exp(-dt / tau)) (v - y)``; starts at ``v``."""
    if y is None:
        return list(v)
    k = 1.0 - math.exp(-dt / tau)
    return [y[0] + k * (v[0] - y[0]), y[1] + k * (v[1] - y[1]), y[2] + k * (v[2] - y[2])]


class ProficiencyEstimator:
    """Sliding-window struggle score of one arm's operator.

    Parameters
    ----------
    adaptive : AdaptiveParams
        The ``[adaptive]`` section.
    gap_s : float
        A gap between samples longer than this (``control.human_input_timeout_s``)
        restarts the window.
    """

    def __init__(self, adaptive: AdaptiveParams, *, gap_s: float) -> None:
        a = adaptive
        self.a = a
        self.gap_s = gap_s
        self.weights = (a.weight_efficiency, a.weight_hesitation, a.weight_overshoot,
                        a.weight_failed_grasp, a.weight_tremor)
        self.reset()

    @classmethod
    def from_params(cls, params: AssistConfig) -> ProficiencyEstimator:
        """The estimator of ``params.adaptive`` with ``control.human_input_timeout_s`` as the gap."""
        return cls(params.adaptive, gap_s=params.control.human_input_timeout_s)

    def reset(self) -> None:
        """Forget every sample and event."""
        # (stamp, dt s, approach path m, progress m, approach dt s, hesitation dt s, tremor^2 dt m^2/s)
        self._samples: deque[tuple[float, float, float, float, float, float, float]] = deque()
        self._sums = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        self._overshoots: deque[float] = deque()
        self._failed: deque[float] = deque()
        self._prev: tuple[float, list[float]] | None = None  # (stamp, position)
        self._v_fast: list[float] | None = None  # jitter-filtered velocity (12 Hz), m/s
        self._v_lp: list[float] | None = None  # low-passed velocity (tremor, 3 Hz), m/s
        self._v_slow: list[float] | None = None  # low-passed velocity (hesitation), m/s
        self._deep = False  # the hand entered below the overshoot depth and is not back above the target
        self._closed_at: float | None = None  # stamp the gripper closed (None: open)
        self._closed_missed = False
        self._aim: list[float] | None = None  # the last target while the gripper was open
        self._anchor: list[float] | None = None  # the hand at the start or the last release
        self._underway = False  # the hand has left the anchor by min_path_m since

    def update(self, stamp: float, x_h: list[float], gripper_closed: bool,
               target: list[float] | None, near_target: bool, x_robot: list[float] | None = None) -> None:
        """Add one human sample.

        Parameters
        ----------
        stamp : float
            Human input stamp, seconds.
        x_h : list of 3 floats
            Human hand position, metres.
        gripper_closed : bool
        target : list of 3 floats or None
            The intent target (a seen rope point) while the gripper is open.
        near_target : bool
            The hand is within ``grasp_radius_m`` of the target (phase grasp).
        x_robot : list of 3 floats, optional
            The gripper (robot) position, metres: a grasp is judged where the gripper
            closed, which assistance may have moved away from the hand (default ``x_h``).
        """
        a = self.a
        if target is not None:
            self._aim = target
        self._gripper(stamp, gripper_closed, x_h if x_robot is None else x_robot, x_h)
        if target is not None:
            # an entry deeper than overshoot_depth below the target; re-armed back above the target
            z_ref = target[2]
            if not self._deep and x_h[2] < z_ref - a.overshoot_depth_m:
                self._overshoots.append(stamp)
                self._deep = True
            elif self._deep and x_h[2] > z_ref:
                self._deep = False
        prev = self._prev
        if prev is not None and stamp <= prev[0]:
            return  # a repeated stamp: nothing new
        self._prev = (stamp, x_h)
        if prev is None or stamp - prev[0] > self.gap_s:
            self._v_fast = self._v_lp = self._v_slow = None
            self._expire(stamp)
            return
        dt = stamp - prev[0]
        p = prev[1]
        dx = (x_h[0] - p[0], x_h[1] - p[1], x_h[2] - p[2])
        v = (dx[0] / dt, dx[1] / dt, dx[2] / dt)
        fast = self._v_fast = _lowpass(self._v_fast, v, dt, a.tremor_jitter_s)
        lp = self._v_lp = _lowpass(self._v_lp, v, dt, a.tremor_lowpass_s)
        slow = self._v_slow = _lowpass(self._v_slow, v, dt, a.hesitation_lowpass_s)
        r = (fast[0] - lp[0], fast[1] - lp[1], fast[2] - lp[2])
        tremor = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]) * dt
        path = progress = approach = hesitation = 0.0
        if target is not None and not gripper_closed:
            speed_slow = math.sqrt(slow[0] * slow[0] + slow[1] * slow[1] + slow[2] * slow[2])
            # an approach is under way once the hand is min_path_m from where it was at the start
            # or the last release (a displacement, so tremor never adds up to one): a hand resting
            # at its start pose (the idle arm) neither hesitates nor travels inefficiently
            if self._anchor is None:
                self._anchor = x_h
            if not self._underway:
                self._underway = math.dist(x_h, self._anchor) >= a.min_path_m
            if self._underway:
                path = math.sqrt(fast[0] * fast[0] + fast[1] * fast[1] + fast[2] * fast[2]) * dt
                progress = math.dist(p, target) - math.dist(x_h, target)
                if not near_target:
                    approach = dt
                    # the low-passed speed: a trembling hand that makes no headway still hesitates
                    if speed_slow < a.hesitation_speed_m_per_s:
                        hesitation = dt
        sample = (stamp, dt, path, progress, approach, hesitation, tremor)
        self._samples.append(sample)
        s = self._sums
        for i in range(6):
            s[i] += sample[i + 1]
        self._expire(stamp)

    def _gripper(self, stamp: float, closed: bool, x_grip: list[float], x_h: list[float]) -> None:
        """Failed grasps: closing far from the last aim, or releasing within ``failed_grasp_s``."""
        if closed and self._closed_at is None:
            self._closed_at = stamp
            aim = self._aim
            self._closed_missed = aim is None or math.dist(x_grip, aim) > self.a.grasp_miss_m
            if self._closed_missed:
                self._failed.append(stamp)
        elif not closed and self._closed_at is not None:
            if not self._closed_missed and stamp - self._closed_at < self.a.failed_grasp_s:
                self._failed.append(stamp)
            self._closed_at = None
            self._anchor, self._underway = x_h, False

    def _expire(self, now: float) -> None:
        start = now - self.a.window_s
        samples, s = self._samples, self._sums
        while samples and samples[0][0] <= start:
            old = samples.popleft()
            for i in range(6):
                s[i] -= old[i + 1]
        if not samples:
            self._sums = [0.0] * 6
        for events in (self._overshoots, self._failed):
            while events and events[0] <= start:
                events.popleft()

    @property
    def filled(self) -> float:
        """Share of the window covered by samples, in [0, 1]."""
        return min(1.0, max(0.0, self._sums[0]) / self.a.window_s)

    def _scores(self) -> tuple[float | None, ...]:
        """The :data:`COMPONENTS`' scores in their order (see :meth:`components`)."""
        a = self.a
        covered, path, _, approach, hesitation, tremor = (max(0.0, v) for v in self._sums)
        progress = self._sums[2]  # may be negative: moving away from the target
        ref = float(a.events_ref)
        return (
            1.0 - min(1.0, max(0.0, progress / path)) if path >= a.min_path_m else None,
            min(1.0, hesitation / approach) if approach > 0.0 else None,
            min(1.0, len(self._overshoots) / ref),
            min(1.0, len(self._failed) / ref),
            min(1.0, math.sqrt(tremor / covered) / a.tremor_ref_m_per_s) if covered > 0.0 else None,
        )

    def components(self) -> dict[str, float | None]:
        """Each signal's score in [0, 1] over the window (None: no evidence yet)."""
        return dict(zip(COMPONENTS, self._scores(), strict=True))

    def struggle(self) -> float:
        """The struggle score in [0, 1]: the weighted mean of the components, prior-blended while filling."""
        num = den = 0.0
        for w, value in zip(self.weights, self._scores(), strict=True):  # (no dict per control step)
            if value is not None:
                num += w * value
                den += w
        fill = self.filled
        observed = num / den if den > 0.0 else self.a.prior_struggle
        return fill * observed + (1.0 - fill) * self.a.prior_struggle
