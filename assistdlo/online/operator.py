"""A scripted VR operator: 90 Hz human input for a grasp-and-pull sequence.

Each arm's operator picks a grasp point on the rope (ground truth seen through
the operator's eyes), then plays the phases

1. ``wait``: hold the start pose briefly;
2. ``approach``: move to ``operator_hover_m`` above the grasp point;
3. ``hesitate``: pause (naive operators only);
4. ``descend``: go down to the grasp height plus the profile's depth
   misestimate (a naive operator judging depth from the 2D feed aims into
   the table);
5. ``settle``: wait until the robot's TCP is near the rope (as a person watches
   the gripper arrive) or a timeout passes, plus a hesitation for the naive;
6. ``close``: press the gripper button;
7. ``pull``: lift ``operator_lift_m`` and pull outwards, keep the button pressed.

Motions between waypoints follow a minimum-jerk profile at
``operator_speed_m_per_s``; hand tremor is a seeded Ornstein-Uhlenbeck process
of the profile's standard deviation added to the position (:class:`Tremor`).
Samples are stamped at exactly ``k / vr_rate_hz`` (rounded to the nanosecond).

The in-silico study's planning operator (:class:`assistdlo.study.operator.UntangleOperator`)
builds on :func:`min_jerk`, :class:`Tremor` and :class:`HumanSample`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from assistdlo.errors import InputError, format_choices
from assistdlo.online.params import OnlineParams
from assistdlo.types import Pose

__all__ = ["PROFILES", "HumanSample", "OperatorProfile", "ScriptedOperator", "Tremor", "min_jerk", "profile"]

PROFILES = ("expert", "naive")


@dataclass(frozen=True)
class OperatorProfile:
    """How a scripted operator behaves."""

    name: str
    noise_m: float          # tremor std, metres
    hesitation_s: float     # pause before descending and before closing, seconds
    depth_error_m: float    # added to the aimed grasp height, metres (negative: too deep)


def profile(name: str, on: OnlineParams) -> OperatorProfile:
    """The ``expert`` or ``naive`` profile from the ``[online]`` ``operator_*`` fields."""
    if name == "expert":
        return OperatorProfile("expert", on.operator_expert_noise_m, 0.0, 0.0)
    if name == "naive":
        return OperatorProfile("naive", on.operator_naive_noise_m, on.operator_naive_hesitation_s,
                               on.operator_naive_depth_error_m)
    raise InputError(f"operator profile must be {format_choices(PROFILES)}, got {name!r}")


@dataclass(frozen=True)
class HumanSample:
    """One VR controller sample: pose and gripper button at ``stamp`` (seconds)."""

    stamp: float
    pose: Pose
    gripper: bool
    phase: str


def min_jerk(s: float) -> float:
    """Minimum-jerk progress (0..1) at normalised time ``s`` (clipped to [0, 1])."""
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


_min_jerk = min_jerk


class Tremor:
    """Hand tremor: an Ornstein-Uhlenbeck process sampled at ``rate_hz``.

    Parameters
    ----------
    std_m : float
        Stationary standard deviation per axis, metres.
    rate_hz : float
        Sampling rate (the VR rate).
    rng : numpy.random.Generator
        Draws come from this generator (three normals per sample).
    tau_s : float
        Correlation time (s).
    """

    def __init__(self, std_m: float, rate_hz: float, rng: np.random.Generator, tau_s: float = 0.2) -> None:
        self.std_m = float(std_m)
        dt = 1.0 / rate_hz
        self._a = float(np.exp(-dt / tau_s))
        self._b = self.std_m * np.sqrt(1 - self._a * self._a)  # innovation scale: stationary std = std_m
        self._rng = rng
        self.value = np.zeros(3)

    def sample(self) -> np.ndarray:
        """The next offset (3,), metres."""
        self.value = self._a * self.value + self._b * self._rng.standard_normal(3)
        return self.value


class ScriptedOperator:
    """One arm's scripted operator.

    Parameters
    ----------
    arm : str
    start : ndarray, shape (3,)
        Start hand position (the robot's initial TCP).
    grasp_point : ndarray, shape (3,)
        Rope point to grasp (world metres, on the rope's centreline).
    rope_tangent : ndarray, shape (3,)
        Rope direction at the grasp point; the fingers open across it.
    pull_dir : ndarray, shape (3,)
        Horizontal direction of the pull after lifting.
    on : OnlineParams
        The ``operator_*`` fields (hover and lift heights, reach tolerance).
    rate_hz : float
        The VR stream's rate (Hz), ``control.vr_rate_hz``.
    prof : OperatorProfile
    seed : int
    """

    def __init__(self, arm: str, start: np.ndarray, grasp_point: np.ndarray, rope_tangent: np.ndarray,
                 pull_dir: np.ndarray, on: OnlineParams, rate_hz: float, prof: OperatorProfile,
                 seed: int = 0) -> None:
        self.arm = arm
        self.profile = prof
        self.reach_tol_m = float(on.operator_reach_tol_m)
        self.rate_hz = float(rate_hz)
        self._rng = np.random.default_rng(seed)
        self._tremor_process = Tremor(prof.noise_m, self.rate_hz, self._rng)
        self._k = 0
        t = np.asarray(rope_tangent, dtype=float)
        # x along the rope, fingers (opening along gripper y) across it, as intent's yaw
        yaw = float(np.arctan2(t[1], t[0]))
        yaw = (yaw + 0.5 * np.pi) % np.pi - 0.5 * np.pi
        self.quaternion = Rotation.from_euler("z", yaw).as_quat()
        g = np.asarray(grasp_point, dtype=float)
        hover = g + np.array([0.0, 0.0, on.operator_hover_m])
        low = g + np.array([0.0, 0.0, prof.depth_error_m])
        pull = np.asarray(pull_dir, dtype=float)
        pull = pull / max(np.linalg.norm(pull), 1e-12)
        lifted = g + np.array([0.0, 0.0, on.operator_lift_m]) + 0.5 * on.operator_lift_m * pull
        self.grasp_point = g
        self._speed = on.operator_speed_m_per_s
        # (phase, start, end, duration) legs; settle is resolved online
        self._legs: list[tuple[str, np.ndarray, np.ndarray, float]] = []
        self._append("wait", start, start, 0.3)
        self._append("approach", start, hover)
        if prof.hesitation_s > 0:
            self._append("hesitate", hover, hover, prof.hesitation_s * self._jitter())
        self._append("descend", hover, low)
        self._pre_settle_end = sum(leg[3] for leg in self._legs)
        self._low = low
        self._lifted = lifted
        self._settle_until: float | None = None
        self._settle_timeout = on.operator_settle_timeout_s
        self._close_hold = 0.3

    def _jitter(self) -> float:
        return float(self._rng.uniform(0.5, 1.5))

    def _append(self, phase: str, a: np.ndarray, b: np.ndarray, duration: float | None = None) -> None:
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        if duration is None:
            duration = max(float(np.linalg.norm(b - a)) / self._speed, 0.2)
        self._legs.append((phase, a, b, float(duration)))

    def _tremor(self) -> np.ndarray:
        # OU process sampled at the VR rate: tau = 0.2 s, stationary std = noise_m
        return self._tremor_process.sample()

    def _nominal(self, t: float, robot: Pose | None) -> tuple[np.ndarray, bool, str]:
        t0 = 0.0
        for phase, a, b, dur in self._legs:
            if t < t0 + dur:
                return a + (b - a) * _min_jerk((t - t0) / dur), False, phase
            t0 += dur
        # settle: wait for the robot to reach the rope (or time out), then hesitate
        if self._settle_until is None:
            near = robot is not None and (
                np.linalg.norm(robot.position - self._low) < self.reach_tol_m
                or np.linalg.norm(robot.position - self.grasp_point)
                < self.reach_tol_m)
            if near or t >= t0 + self._settle_timeout:
                self._settle_until = t + self.profile.hesitation_s * (self._jitter() if
                                                                     self.profile.hesitation_s else 0)
            return self._low, False, "settle"
        if t < self._settle_until:
            return self._low, False, "settle"
        t1 = self._settle_until
        if t < t1 + self._close_hold:
            return self._low, True, "close"
        t1 += self._close_hold
        dur = max(float(np.linalg.norm(self._lifted - self._low)) / self._speed, 0.2)
        s = _min_jerk((t - t1) / dur)
        return self._low + (self._lifted - self._low) * s, True, "pull" if s < 1.0 else "hold"

    def next_stamp(self) -> float:
        """Stamp of the next sample, seconds."""
        return round(self._k * 1e9 / self.rate_hz) / 1e9

    def sample(self, robot: Pose | None = None) -> HumanSample:
        """The next 90 Hz sample; ``robot`` is the TCP pose the operator sees now."""
        t = self.next_stamp()
        self._k += 1
        pos, grip, phase = self._nominal(t, robot)
        pos = pos + self._tremor()
        return HumanSample(t, Pose(pos, self.quaternion), grip, phase)
