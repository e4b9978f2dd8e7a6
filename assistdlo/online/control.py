"""One control session's state, with one handler per event kind of a tick.

:class:`~assistdlo.online.runner.Runner` owns the clock, the threads and the
live-change staging; each tick it polls the robot and hands every event to the
:class:`ControlSession` handler of its kind, in this order (the order of the
recording, which replay parity relies on):

=====================================  ================================================================
handler                                event
=====================================  ================================================================
:meth:`~ControlSession.begin`          the first tick: trial metadata and ``start``
:meth:`~ControlSession.on_note`        a live change or note (``/trial/events``, 1 ns before the tick)
:meth:`~ControlSession.on_mode`        a requested mode switch (``/assistdlo/mode``)
:meth:`~ControlSession.on_human`       an operator sample (held until a newer one)
:meth:`~ControlSession.on_trial`       a trial outcome request from the robot backend
:meth:`~ControlSession.on_frame`       a camera frame: to perception if its worker is idle, recorded
:meth:`~ControlSession.on_perception`  a finished perception result, applied at the tick
:meth:`~ControlSession.on_states`      the arms' measured states: watchdog, this tick's inputs
:meth:`~ControlSession.on_control`     assistance, hold, safety clamp: the commands to send
:meth:`~ControlSession.on_sent`        the sent commands: trial requests, recording, live view, stats
=====================================  ================================================================
"""

from __future__ import annotations

import time
from collections.abc import Container
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from assistdlo.online.interface import (
    HumanInput,
    LiveView,
    PerceptionScheduler,
    Recorder,
    RobotState,
)
from assistdlo.online.trial import TrialEvents
from assistdlo.types import ARMS, ArmCommand, ArmInput, CameraFrame, Pose, RopeState

if TYPE_CHECKING:
    from assistdlo.assist.safety import WorkspaceBox
    from assistdlo.loop import AssistLoop
    from assistdlo.perception.pipeline import Observation

__all__ = ["ControlSession", "RunStats"]


@dataclass
class RunStats:
    """What a session did (for reports, tests and the benchmark)."""

    ticks: int = 0
    tick_times: list[float] = field(default_factory=list)       # control time of each tick, s
    wall_starts: list[float] = field(default_factory=list)      # perf_counter at each tick start
    tick_durations: list[float] = field(default_factory=list)   # wall seconds spent in each tick
    skipped_ticks: int = 0  # real time: ticks skipped because the loop fell a period behind
    frames: dict[str, int] = field(default_factory=dict)        # frames received per camera
    perceived: dict[str, int] = field(default_factory=dict)     # results applied per camera
    perception_done: list[tuple[str, float, float]] = field(default_factory=list)  # (cam, stamp, t)
    dropped: dict[str, int] = field(default_factory=dict)
    min_h: dict[str, float] = field(default_factory=dict)       # smallest barrier value seen (SA-CBF)
    flags: dict[str, int] = field(default_factory=dict)
    errors: list[str] = field(default_factory=list)
    stopped_by: str = ""
    rt_priority: int = 0  # SCHED_FIFO priority the real-time loop ran at (0: normal scheduling)
    trial_events: list[tuple[float, str]] = field(default_factory=list)  # (t, start/success/...)
    notes: list[tuple[float, str]] = field(default_factory=list)  # (t, live change / reset_rope / ...)


def _count(counter: dict[str, int], key: str) -> None:
    counter[key] = counter.get(key, 0) + 1


class ControlSession:
    """The state between ticks and one handler per event kind (times in seconds).

    Parameters
    ----------
    core : AssistLoop
        The deterministic assistance core.
    mode : str
        The assistance mode at the start.
    scheduler : PerceptionScheduler
        Perceives the frames of ``perceived`` cameras off the control loop.
    perceived : container of str
        Cameras whose frames go to perception (the pipelines' cameras).
    box : WorkspaceBox
        Every command is clamped into it (the second safety layer).
    human_input_timeout_s : float
        Watchdog: an arm whose latest human sample is older holds (``control.human_input_timeout_s``).
    rope_timeout_s : float
        A rope state older than this flags ``rope_stale`` (``control.rope_timeout_s``).
    trial : TrialEvents
    stats : RunStats
        Filled in place.
    recorder : Recorder, optional
    live : LiveView, optional
    """

    def __init__(self, core: AssistLoop, mode: str, scheduler: PerceptionScheduler,
                 perceived: Container[str], box: WorkspaceBox, *,
                 human_input_timeout_s: float, rope_timeout_s: float, trial: TrialEvents,
                 stats: RunStats, recorder: Recorder | None = None, live: LiveView | None = None) -> None:
        self.core = core
        self.mode = mode
        self.scheduler = scheduler
        self.perceived = perceived
        self.box = box
        self.human_input_timeout_s = float(human_input_timeout_s)
        self.rope_timeout_s = float(rope_timeout_s)
        self.trial = trial
        self.stats = stats
        self.recorder = recorder
        self.live = live
        #: the latest human sample per arm (a zero-order hold of the operator's stream)
        self.human: dict[str, HumanInput] = {}
        self._fresh: dict[str, bool] = {}  # arm -> its human input was fresh at the last tick
        self._last_cmd: dict[str, ArmCommand] = {}
        #: the commands of the last tick
        self.last_commands: dict[str, ArmCommand] = {}

    # ------------------------------------------------------------------ events before control
    def begin(self, t: float) -> None:
        """Trial metadata and ``start`` at the session's first tick (nothing afterwards)."""
        self.stats.trial_events.extend(self.trial.begin(t, self.recorder))

    def on_note(self, t: float, text: str) -> None:
        """A live change or note, recorded 1 ns before tick ``t`` (replay applies it first)."""
        if self.recorder is not None:
            self.recorder.event(t - 1e-9, text)
        self.stats.notes.append((t, text))

    def on_mode(self, t: float, mode: str) -> None:
        """Switch the assistance to ``mode`` at tick ``t`` (recorded when it changes)."""
        if mode == self.mode:
            return
        self.mode = mode
        self.core.set_mode(mode)
        if self.recorder is not None:
            self.recorder.mode(t, mode)

    def on_human(self, h: HumanInput) -> None:
        """An operator sample: held until a newer one for its arm arrives."""
        self.human[h.arm] = h

    def on_trial(self, name: str) -> None:
        """A trial outcome request from the robot backend, applied after this tick's commands."""
        self.trial.request(name)

    def on_frame(self, t: float, f: CameraFrame) -> None:
        """A camera frame received at tick ``t``: perceived if its worker is idle (else dropped), recorded."""
        st = self.stats
        _count(st.frames, f.camera)
        if f.camera in self.perceived and not self.scheduler.submit(f, t):
            _count(st.dropped, f.camera)
            return
        if self.recorder is not None:
            self.recorder.frame(f, t)
        if self.live is not None and f.camera == "main":
            self.live.image(f)

    def on_perception(self, t: float, obs: Observation) -> None:
        """A finished perception result, applied at tick ``t`` (recorded at ``t`` for replay)."""
        self.core.on_observation(obs)
        _count(self.stats.perceived, obs.camera)
        self.stats.perception_done.append((obs.camera, obs.stamp, t))
        if self.recorder is not None:
            self.recorder.perception_done(t, obs.camera, obs.stamp)

    def on_states(self, t: float, states: dict[str, RobotState | None]) -> dict[str, ArmInput]:
        """The arms' measured states at tick ``t`` (in ``ARMS`` order): this tick's assistance inputs.

        An arm with no fresh human sample (older than ``human_input_timeout_s``)
        gets no input and holds in :meth:`on_control`; an arm whose input goes
        stale requests one ``safety_stop``.
        """
        rec = self.recorder
        inputs: dict[str, ArmInput] = {}
        tripped = False  # the input watchdog trips (one safety stop, however many arms)
        for arm in ARMS:
            s = states[arm]
            if s is not None and rec is not None:
                rec.robot(t, s)
            h = self.human.get(arm)
            fresh = h is not None and t - h.stamp <= self.human_input_timeout_s
            tripped |= bool(self._fresh.get(arm)) and not fresh
            self._fresh[arm] = fresh
            if not fresh or s is None:
                continue  # watchdog: no fresh human input -> hold the last safe pose
            # the controller samples the VR stream: the input of this tick is stamped t
            inputs[arm] = ArmInput(t, arm, h.pose, s.pose, h.gripper)
            if rec is not None:
                rec.human(t, h)
        if tripped:
            self.trial.request("safety_stop")
        return inputs

    # ------------------------------------------------------------------ control and after
    def on_control(self, t: float, inputs: dict[str, ArmInput],
                   states: dict[str, RobotState | None]
                   ) -> tuple[dict[str, ArmCommand], RopeState | None, bool]:
        """Assist the arms with inputs, hold the others, clamp all: ``(commands, rope, rope_stale)``.

        ``rope`` is the rope state the assistance saw at ``t`` (None before any).
        """
        st = self.stats
        rope = self.core.rope_state(t)
        rope_stale = rope is None or rope.is_empty or rope.is_stale(t, self.rope_timeout_s)
        commands = self.core.step(inputs, t) if inputs else {}
        out: dict[str, ArmCommand] = {}
        for arm in ARMS:
            cmd = commands.get(arm)
            if cmd is None:
                cmd = self.hold(arm, t, states[arm])
                if cmd is None:
                    continue
            cmd = self.safe(cmd, rope_stale)
            out[arm] = cmd
            for fl in cmd.flags:
                _count(st.flags, fl)
            h_val = cmd.diagnostics.get("h") if cmd.diagnostics else None
            if h_val is not None and np.isfinite(h_val):
                st.min_h[arm] = min(st.min_h.get(arm, np.inf), float(h_val))
        return out, rope, rope_stale

    def on_sent(self, t: float, out: dict[str, ArmCommand], rope: RopeState | None, rope_stale: bool) -> None:
        """The commands of tick ``t`` went out: trial requests, recording, live view, stats."""
        st, rec = self.stats, self.recorder
        st.trial_events.extend(self.trial.poll(t, rec))
        self._last_cmd.update(out)
        self.last_commands = out
        if rec is not None:
            for cmd in out.values():
                rec.command(t, cmd)
        if self.live is not None:
            self.live.update(t, rope, out, {a: h.pose for a, h in self.human.items()},
                             self.mode, rope_stale, barrier=self.core.assist.last_barrier())
        st.ticks += 1
        st.tick_times.append(t)
        if st.wall_starts:
            st.tick_durations.append(time.perf_counter() - st.wall_starts[-1])

    # ------------------------------------------------------------------ safety
    def hold(self, arm: str, t: float, state: RobotState | None) -> ArmCommand | None:
        """No fresh human input: hold the last command (or the measured pose)."""
        last = self._last_cmd.get(arm)
        if last is not None:
            return ArmCommand(t, arm, last.pose, last.gripper_closed, flags=frozenset({"input_stale"}))
        if state is not None:
            return ArmCommand(t, arm, state.pose, state.gripper_closed, flags=frozenset({"input_stale"}))
        return None

    def safe(self, cmd: ArmCommand, rope_stale: bool) -> ArmCommand:
        """``cmd`` clamped into the workspace box (flag ``clamped``), flagged ``rope_stale`` when so."""
        x, changed = self.box.clamp(np.asarray(cmd.pose.position))
        flags = set(cmd.flags)
        if changed:
            flags.add("clamped")
        if rope_stale:
            flags.add("rope_stale")
        if not changed and flags == set(cmd.flags):
            return cmd
        pose = cmd.pose if not changed else Pose(x, cmd.pose.quaternion)
        return ArmCommand(cmd.stamp, cmd.arm, pose, cmd.gripper_closed, cmd.target, cmd.engaged,
                          frozenset(flags), cmd.diagnostics)
