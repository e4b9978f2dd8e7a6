"""The in-silico participant: a planning operator that untangles the rope, one move at a time.

It extends the scripted grasp-and-pull operator (:mod:`assistdlo.online.operator`:
minimum-jerk legs, OU tremor, 90 Hz samples, waiting for the gripper to arrive)
with a plan made from what it sees. Each *move*:

1. ``look``: look at the rope (``insilico.look_s`` plus a hesitation) and plan;
   with no crossing left it keeps looking (the trial ends once the rope has stayed
   crossing-free long enough);
2. plan (:func:`~assistdlo.study.planner.plan_move`): per crossing the strand it
   takes to be on top (the under-strand with chance ``p_under``); the move (a
   grasp joint and a horizontal carry) whose follow-the-leader prediction has the
   fewest crossings, short and dragging little; a rope near the table's edge
   (``insilico.plan_edge_m``) is first pulled back towards the middle; the aim is
   the grasp joint plus the aiming error (Gaussian, ``grasp_error_m`` per axis);
3. ``approach`` the point at ``online.operator_hover_m``, ``hesitate``, ``descend``
   to the seen rope height plus the depth misestimate, ``settle`` (until the TCP
   is within ``online.operator_reach_tol_m`` of the aim or
   ``online.operator_settle_timeout_s``), ``close``;
4. ``lift`` by ``online.operator_lift_m`` and check the grasp: the rope must be
   within ``insilico.hold_check_m`` of the TCP, else ``release``, back off and look
   again (a miss); ``carry`` by the planned carry, ``lower``, ``release`` and
   ``retreat`` upwards; then look again (a check: the move may have failed,
   another crossing may remain).

The arm nearer the grasp point (by its start y) moves; the other holds its start
pose. Both arms stream samples all the time (no watchdog trips).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from assistdlo.assist.params import Workspace
from assistdlo.online.operator import HumanSample, Tremor, min_jerk
from assistdlo.online.params import OnlineParams
from assistdlo.params import Params
from assistdlo.study.layout import crossings
from assistdlo.study.params import InsilicoParams
from assistdlo.study.planner import plan_move
from assistdlo.study.skill import Skill
from assistdlo.types import ARMS, Pose

__all__ = ["Leg", "UntangleOperator"]

_CLOSE_HOLD_S = 0.3


@dataclass
class Leg:
    """One leg of a move: go to ``goal`` (m) with the button ``grip``; ``duration`` None: by speed."""

    phase: str
    goal: np.ndarray
    grip: bool
    duration: float | None = None
    wait_near: bool = False  # settle: also ends once the robot reaches the goal


class _ArmView:
    """One arm's VR stream of the shared operator (``next_stamp`` / ``sample`` like ScriptedOperator)."""

    def __init__(self, op: UntangleOperator, arm: str) -> None:
        self.op, self.arm = op, arm

    def next_stamp(self) -> float:
        return self.op.next_stamp(self.arm)

    def sample(self, robot: Pose | None = None) -> HumanSample:
        return self.op.sample(self.arm, robot)


class UntangleOperator:
    """Both hands of one simulated participant in one trial.

    Parameters
    ----------
    skill : Skill
        The participant's skill under this trial's mode.
    see : callable
        ``see() -> (polyline (N, 3), radius_m)``: the rope as the operator sees it now.
    starts : dict[str, ndarray (3,)]
        Each arm's start hand position.
    insilico : InsilicoParams
        Look time, grasp check and the planner's settings.
    online : OnlineParams
        ``operator_hover_m``, ``operator_lift_m``, ``operator_reach_tol_m``, ``operator_settle_timeout_s``.
    workspace : Workspace
        The table (height and edges).
    vr_rate_hz : float
        Sample rate of the hands (``control.vr_rate_hz``).
    seed : int
    """

    def __init__(self, skill: Skill, see: Callable[[], tuple[np.ndarray, float]], starts: dict[str, np.ndarray],
                 *, insilico: InsilicoParams, online: OnlineParams, workspace: Workspace, vr_rate_hz: float,
                 seed: int = 0) -> None:
        self.ins, self.online, self.ws = insilico, online, workspace
        self.skill = skill
        self.see = see
        self.rate_hz = float(vr_rate_hz)
        self._rng = np.random.default_rng(seed)
        self._k = dict.fromkeys(ARMS, 0)
        self._tremor = {a: Tremor(skill.tremor_m, self.rate_hz, np.random.default_rng(self._rng.integers(2**31)))
                        for a in ARMS}
        self.starts = {a: np.asarray(starts[a], dtype=float) for a in ARMS}
        self.hand = {a: self.starts[a].copy() for a in ARMS}   # nominal hand positions
        self.grip = dict.fromkeys(ARMS, False)
        self.active = ARMS[0]
        self._legs: list[Leg] = []
        self._leg_t0 = 0.0
        self._leg_from = self.hand[self.active].copy()
        self._t = 0.0
        self.phase = "look"
        self.moves = 0
        self.misses = 0
        #: the current grasp aim (3,) during approach..close of a move, else None
        self.aim: np.ndarray | None = None
        self.move_id = 0
        self._last_finished = ""
        self._quat = {a: np.array([0.0, 0.0, 0.0, 1.0]) for a in ARMS}
        self._dur_key: tuple[Leg, np.ndarray, float] | None = None  # (leg, its start, its duration)
        self._new_look(0.0)

    @classmethod
    def from_params(cls, params: Params, skill: Skill, see: Callable[[], tuple[np.ndarray, float]],
                    starts: dict[str, np.ndarray], seed: int = 0) -> UntangleOperator:
        """The operator of a study trial's parameters."""
        return cls(skill, see, starts, insilico=params.insilico, online=params.online, workspace=params.workspace,
                   vr_rate_hz=params.control.vr_rate_hz, seed=seed)

    def views(self) -> dict[str, _ArmView]:
        """Per-arm objects for :class:`~assistdlo.online.simrobot.SimRobot` (``operators=``)."""
        return {a: _ArmView(self, a) for a in ARMS}

    # ------------------------------------------------------------------ timing
    def next_stamp(self, arm: str) -> float:
        return round(self._k[arm] * 1e9 / self.rate_hz) / 1e9

    def _jitter(self) -> float:
        return float(self._rng.uniform(0.5, 1.5))

    def _dur(self, a: np.ndarray, b: np.ndarray) -> float:
        return max(float(np.linalg.norm(b - a)) / self.skill.speed_m_per_s, 0.2)

    # ------------------------------------------------------------------ planning
    def _new_look(self, t: float) -> None:
        hold = self.hand[self.active].copy()
        self._legs = [Leg("look", hold, self.grip[self.active],
                          self.ins.look_s + self.skill.hesitation_s * self._jitter())]
        self._start_leg(t)

    def _start_leg(self, t: float) -> None:
        self._leg_t0 = t
        self._leg_from = self.hand[self.active].copy()
        if self._legs:
            self.phase = self._legs[0].phase

    def _plan(self, t: float) -> None:
        """Plan the next move from what the operator sees (or keep looking)."""
        pts, radius = self.see()
        cr = crossings(pts, radius)
        self.aim = None
        if len(cr) == 0:
            self._new_look(t)
            return
        ws = self.ws
        strands = [(int(u) if self._rng.random() < self.skill.p_under else int(o), ci)
                   for ci, (o, u) in enumerate(cr)]
        ins, edge = self.ins, self.ins.plan_edge_m
        move = plan_move(pts[:, :2], strands, (ws.x_min_m + edge, ws.x_max_m - edge,
                                               ws.y_min_m + edge, ws.y_max_m - edge),
                         reach_m=ins.plan_reach_m, carry_lengths_m=tuple(np.linspace(ins.plan_carry_min_m, ins.plan_carry_max_m,
                                                          ins.plan_carry_steps)),
                         n_directions=ins.plan_directions, effort_per_m=ins.plan_effort_per_m,
                         drag_per_m=ins.plan_drag_per_m, hold_m=ins.plan_hold_m,
                         centre_per_m=ins.plan_centre_per_m)
        k, carry = move.joint, move.carry_m
        lo = np.array([ws.x_min_m + edge, ws.y_min_m + edge])
        hi = np.array([ws.x_max_m - edge, ws.y_max_m - edge])
        past = np.maximum(lo - pts[:, :2], 0.0) + np.maximum(pts[:, :2] - hi, 0.0)  # (N, 2) beyond the safe box
        if past.max() > 0.0:  # the rope is near the table's edge: first pull it back towards the middle
            k = int(np.argmax(past.sum(axis=1)))
            inward = 0.5 * (lo + hi) - pts[k, :2]
            carry = inward / max(np.linalg.norm(inward), 1e-9) * min(float(np.linalg.norm(inward)),
                                                                      ins.plan_carry_max_m)
        on = self.online
        aim = pts[k].copy()
        aim[:2] += self._rng.normal(0.0, self.skill.grasp_error_m, 2)
        target = aim.copy()
        target[:2] += carry
        target[0] = np.clip(target[0], ws.x_min_m + 0.05, ws.x_max_m - 0.05)
        target[1] = np.clip(target[1], ws.y_min_m + 0.05, ws.y_max_m - 0.05)
        table = ws.table_height_m
        low = aim.copy()
        low[2] = max(aim[2] + self.skill.depth_error_m, table - 0.02)
        hover = aim + np.array([0.0, 0.0, on.operator_hover_m])
        lifted = aim + np.array([0.0, 0.0, on.operator_lift_m])
        carried = np.array([target[0], target[1], lifted[2]])
        put = np.array([target[0], target[1], table + radius + 0.02])
        up = np.array([target[0], target[1], table + on.operator_hover_m])
        arm = min(ARMS, key=lambda a: abs(self.starts[a][1] - aim[1]))
        if arm != self.active:
            self.active = arm
        h = self.skill.hesitation_s
        self._legs = [Leg("approach", hover, False)]
        if h > 0:
            self._legs.append(Leg("hesitate", hover, False, h * self._jitter()))
        self._legs += [Leg("descend", low, False),
                       Leg("settle", low, False, on.operator_settle_timeout_s, wait_near=True)]
        if h > 0:
            self._legs.append(Leg("hesitate", low, False, h * self._jitter()))
        self._legs += [Leg("close", low, True, _CLOSE_HOLD_S), Leg("lift", lifted, True),
                       Leg("carry", carried, True), Leg("lower", put, True),
                       Leg("release", put, False, _CLOSE_HOLD_S), Leg("retreat", up, False)]
        t_k = pts[min(k + 1, len(pts) - 1), :2] - pts[k, :2]
        yaw = float(np.arctan2(t_k[1], t_k[0]))
        yaw = (yaw + 0.5 * np.pi) % np.pi - 0.5 * np.pi
        self._quat[arm] = np.array([0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)])
        self.aim = aim
        self.move_id += 1
        self.moves += 1
        self._start_leg(t)

    # ------------------------------------------------------------------ playing
    def _advance(self, t: float, robot: Pose | None) -> None:
        """Move the active hand along the legs up to time ``t``."""
        for _ in range(64):  # legs that ended before t are finished in order
            if not self._legs:
                if self._last_finished == "look":
                    self._plan(t)
                else:
                    self._new_look(t)
            leg = self._legs[0]
            dur = self._leg_duration(leg)
            done = t - self._leg_t0 >= dur
            if leg.wait_near and robot is not None and not done:
                done = bool(np.linalg.norm(robot.position - leg.goal) < self.online.operator_reach_tol_m)
            self.phase = leg.phase
            self.grip[self.active] = leg.grip
            if not done:
                s = min_jerk((t - self._leg_t0) / dur)
                self.hand[self.active] = self._leg_from + (leg.goal - self._leg_from) * s
                return
            self.hand[self.active] = leg.goal.copy()
            self._legs.pop(0)
            self._last_finished = leg.phase
            if leg.phase == "close":
                self.aim = None  # the grasp happened: the disturbance window is over
            if leg.phase == "lift" and not self._holding(robot):
                self.misses += 1  # the rope did not come up: open, back off, look again
                self._legs = [Leg("release", self.hand[self.active].copy(), False, _CLOSE_HOLD_S),
                              Leg("retreat", self.hand[self.active] + np.array([0.0, 0.0, 0.03]), False)]
            self._leg_t0 = t if leg.wait_near else min(self._leg_t0 + dur, t)
            self._leg_from = self.hand[self.active].copy()

    def _leg_duration(self, leg: Leg) -> float:
        """``leg``'s duration (s) from where it started (computed once per leg, not per sample)."""
        if leg.duration is not None:
            return leg.duration
        key = self._dur_key
        if key is None or key[0] is not leg or key[1] is not self._leg_from:  # a leg begins: new start
            self._dur_key = (leg, self._leg_from, self._dur(self._leg_from, leg.goal))
        return self._dur_key[2]

    def _holding(self, robot: Pose | None) -> bool:
        """Whether the rope came up with the gripper: it sees the rope within reach of the TCP."""
        tcp = self.hand[self.active] if robot is None else robot.position
        pts, _ = self.see()
        a, d = pts[:-1], np.diff(pts, axis=0)
        u = np.clip(np.einsum("ij,ij->i", tcp - a, d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-18), 0, 1)
        return float(np.min(np.linalg.norm(a + u[:, None] * d - tcp, axis=1))) < self.ins.hold_check_m

    def sample(self, arm: str, robot: Pose | None = None) -> HumanSample:
        """The next 90 Hz sample of ``arm``; ``robot``: that arm's TCP pose now."""
        t = self.next_stamp(arm)
        self._k[arm] += 1
        if arm == self.active and t >= self._t:
            self._t = t
            self._advance(t, robot)
        pos = self.hand[arm] + self._tremor[arm].sample()
        grip = self.grip[arm] if arm == self.active else False
        return HumanSample(t, Pose(pos, self._quat[arm]), grip, self.phase if arm == self.active else "hold")
