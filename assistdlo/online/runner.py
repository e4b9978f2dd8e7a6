"""The online runner: one control loop for every robot backend.

Each control tick at ``t = k / control_rate_hz`` (simulated or wall time):

1. ``robot.advance(t)``; apply the accepted live parameter changes (:meth:`Runner.set_param`,
   :mod:`assistdlo.assist.live_params`) and notes (:meth:`Runner.note`), recorded on
   ``/trial/events`` one nanosecond before the tick so replay applies them first; apply a
   requested mode switch (recorded on ``/assistdlo/mode``);
2. drain the operator's samples and the camera frames; hand each wrist frame
   to its camera's perception worker if that worker is idle (else drop it,
   counted); record the accepted frames;
3. apply every perception result that finished, at ``t`` (recorded on
   ``/assistdlo/perception_done`` at log time ``t`` so replay applies it at the
   same instant);
4. read the robot state; build each arm's :class:`ArmInput` from the latest
   human sample (a zero-order hold of the 90 Hz VR stream, stamped ``t``); a
   sample older than ``control.human_input_timeout_s`` (watchdog) makes the arm
   hold its last safe pose (flag ``input_stale``) and records a ``safety_stop``;
5. run the assistance for both arms (:class:`~assistdlo.loop.AssistLoop`),
   clamp every command into the workspace above the table (a second, idempotent
   safety layer), flag ``rope_stale`` when the rope state is older than
   ``control.rope_timeout_s`` (the modes then pass the human command through);
6. send the commands, record them and stream them to the live view.

Each kind of event has its handler on the session's
:class:`~assistdlo.online.control.ControlSession`; the runner owns the clock,
the threads and the live-change staging.

Trial events (:mod:`assistdlo.online.trial`): ``/trial/meta`` and ``start`` at
the first tick (or ``start`` when the operator asks), outcome requests from the
operator (terminal keys, the robot's ``poll_trial()``, e.g. ROS
``/trial/outcome``, or the simulator's judge) applied at the next tick.

Real time: ticks are scheduled on absolute deadlines of ``time.perf_counter``
(sleep until ``online.spin_s`` before the deadline, then busy-wait; no drift; a
loop more than a period late skips the missed ticks, counted in
``RunStats.skipped_ticks``, rather than bursting); perception runs in worker
processes (or threads), niced below the loop; with ``online.control_rt_priority``
the loop's thread runs under SCHED_FIFO, as robot controllers do;
SIGINT/SIGTERM end the loop after the current tick and the recording is closed
(flushed, renamed into place).
Simulated time: ticks follow each other without sleeping and perception results
arrive after a fixed simulated latency, so a session is deterministic.
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Container, Iterator
from typing import TYPE_CHECKING, Any

import numpy as np

from assistdlo.assist.modes import ALL_MODES
from assistdlo.assist.safety import WorkspaceBox
from assistdlo.errors import InputError, format_choices
from assistdlo.online.control import ControlSession, RunStats
from assistdlo.online.interface import LiveView, PerceptionScheduler, Recorder, RobotInterface
from assistdlo.online.perception import make_scheduler
from assistdlo.online.trial import TrialEvents
from assistdlo.params import Params
from assistdlo.types import ARMS, ArmCommand, CameraFrame

if TYPE_CHECKING:
    from assistdlo.loop import AssistLoop
    from assistdlo.perception.pipeline import CameraPipeline

__all__ = ["RunStats", "Runner", "check_duration", "make_core"]


def make_core(params: Params, mode: str, segmenters: dict | None = None,
              cameras: tuple[str, ...] = ("left", "right")) -> AssistLoop:
    """The deterministic assistance core: an AssistLoop over a RopeEstimator."""
    from assistdlo.loop import AssistLoop
    from assistdlo.perception.pipeline import RopeEstimator

    estimator = RopeEstimator(params.perception, cameras=cameras, segmenters=segmenters)
    return AssistLoop(params, mode=mode, estimator=estimator)


class Runner:
    """Drive ``robot`` with the assistance loop.

    Parameters
    ----------
    robot : RobotInterface
    params : Params
    mode : str
        Initial mode, one of ``ALL_MODES`` (the four modes and ``adaptive``); :meth:`set_mode` switches at run time.
    core : AssistLoop, optional
        The assistance core (default :func:`make_core`).
    pipelines : dict[str, CameraPipeline], optional
        Perception per camera for the workers (default: the core estimator's
        pipeline objects' configuration, built fresh so workers own them).
    recorder : Recorder, optional
        E.g. :class:`~assistdlo.online.record.SessionRecorder`.
    live : LiveView, optional
        E.g. :class:`~assistdlo.online.live.LiveServer`.
    on_tick : callable, optional
        ``on_tick(runner, t, commands)`` after each tick (tests, scripted mode switches).
    trial : TrialEvents, optional
        The session's trial events and metadata (default: a trial from the first tick).
    perceive : container of str, optional
        Cameras whose frames go to perception (default: every pipeline's camera).
        The others' frames are still recorded; a session whose mode never reads
        the rope (the in-silico study's PT and VA trials) can pass ``()``, and
        its rope state then stays empty (every command is flagged ``rope_stale``).

    The runner is the session's wiring: it keeps the whole :class:`Params`
    because a live change (:mod:`assistdlo.assist.live_params`) is validated
    against, and applied to, all of them.
    """

    def __init__(self, robot: RobotInterface, params: Params, mode: str = "sa-cbf", *,
                 core: AssistLoop | None = None, pipelines: dict[str, CameraPipeline] | None = None,
                 recorder: Recorder | None = None, live: LiveView | None = None,
                 on_tick: Callable[[Runner, float, dict[str, ArmCommand]], None] | None = None,
                 trial: TrialEvents | None = None, perceive: Container[str] | None = None) -> None:
        self._check_mode(mode)
        self.robot = robot
        self.params = params
        self.core = core if core is not None else make_core(params, mode)
        if pipelines is None:
            pipelines = self.core.estimator.pipelines
        if not pipelines:
            raise InputError("Runner needs perception pipelines (pass pipelines= or a core with cameras)")
        self.pipelines = pipelines
        if perceive is not None and not set(perceive) <= set(pipelines):
            raise InputError(f"perceive names cameras without a pipeline: {sorted(set(perceive) - set(pipelines))} "
                             f"(pipelines: {sorted(pipelines)})")
        self.recorder = recorder
        self.live = live
        self.on_tick = on_tick
        self.trial = trial if trial is not None else TrialEvents()
        self.dt = 1.0 / params.control.control_rate_hz
        self._dt_ns = round(1e9 / params.control.control_rate_hz)
        self._pending_mode: str | None = None
        self._lock = threading.Lock()
        self._pending_params: list[tuple[str, Any]] = []  # accepted live changes, applied at the next tick
        self._pending_notes: list[str] = []               # events to record at the next tick
        #: accepted live parameter changes as applied: (tick time s, name, value)
        self.param_changes: list[tuple[float, str, Any]] = []
        self._stop = threading.Event()
        self.stats = RunStats()
        self.perception: PerceptionScheduler = make_scheduler(pipelines, robot.now, robot.realtime,
                                                              params.online)
        #: the tick's state and event handlers
        self.session = ControlSession(
            self.core, mode, self.perception, pipelines if perceive is None else frozenset(perceive),
            WorkspaceBox(params.workspace),
            human_input_timeout_s=params.control.human_input_timeout_s,
            rope_timeout_s=params.control.rope_timeout_s, trial=self.trial, stats=self.stats,
            recorder=recorder, live=live)

    @property
    def mode(self) -> str:
        """The assistance mode of the last tick (or the initial one)."""
        return self.session.mode

    @property
    def last_commands(self) -> dict[str, ArmCommand]:
        """The commands the last tick sent."""
        return self.session.last_commands

    @staticmethod
    def _check_mode(mode: str) -> None:
        if mode not in ALL_MODES:
            raise InputError(f"mode must be {format_choices(ALL_MODES)}, got {mode!r}")

    # ------------------------------------------------------------------ control
    def set_mode(self, mode: str) -> None:
        """Switch the assistance mode at the next tick (thread-safe)."""
        self._check_mode(mode)
        self._pending_mode = mode

    def set_param(self, name: str, value: Any) -> Any:
        """Request a live parameter change (:mod:`assistdlo.assist.live_params`), thread-safe.

        Validated now against the parameters as they will be at the next tick
        (:class:`~assistdlo.errors.ConfigError` naming the valid range when
        refused: nothing changes); applied at the next tick and recorded there
        as a ``param`` event on ``/trial/events`` (a mode also on the mode
        topic). Returns the value as it will be stored.
        """
        from assistdlo.assist.live_params import validate

        with self._lock:
            base = self._next_params()
            _, stored = validate(base, name, value)
            self._pending_params.append((name, stored))
        return stored

    def upcoming(self) -> tuple[Params, str, dict[str, Any]]:
        """``(params, mode, pending)`` as of the next tick: accepted changes included, and those changes."""
        with self._lock:
            pending = dict(self._pending_params)
            return self._next_params(), pending.get("mode", self._pending_mode or self.mode), pending

    def _next_params(self) -> Params:
        from assistdlo.assist.live_params import validate

        p = self.params
        for name, value in self._pending_params:
            p, _ = validate(p, name, value)
        return p

    def note(self, text: str) -> None:
        """Record ``text`` on ``/trial/events`` at the next tick (e.g. ``reset_rope``), thread-safe."""
        with self._lock:
            self._pending_notes.append(str(text))

    def _apply_live(self, t: float) -> None:
        """Apply the accepted live changes and notes at tick ``t`` (logged 1 ns before it)."""
        from assistdlo.assist.live_params import TUNABLES, apply_to_loop, event_text, validate

        with self._lock:
            changes, self._pending_params = self._pending_params, []
            notes, self._pending_notes = self._pending_notes, []
        for name, value in changes:
            if name == "mode":
                self._pending_mode = value
            elif name == "online.scripted_operator":
                self.robot.set_scripted(bool(value))
            elif name in TUNABLES:
                self.params, _ = validate(self.params, name, value)
                apply_to_loop(self.core, self.params)
            self.param_changes.append((t, name, value))
            notes.append(event_text(name, value))
        for text in notes:
            self.session.on_note(t, text)  # before the tick's human samples: replay applies it first

    def stop(self, reason: str = "stop()") -> None:
        """End the loop after the current tick (thread- and signal-safe)."""
        self.stats.stopped_by = self.stats.stopped_by or reason
        self._stop.set()

    # ------------------------------------------------------------------ one tick
    def tick(self, t: float) -> dict[str, ArmCommand]:
        """Run one control step at control time ``t`` (seconds): each event to its handler."""
        robot, session = self.robot, self.session
        robot.advance(t)
        session.begin(t)
        if self._pending_params or self._pending_notes:
            self._apply_live(t)
        if self._pending_mode is not None:
            session.on_mode(t, self._pending_mode)
        self._pending_mode = None
        for h in robot.poll_inputs():
            session.on_human(h)
        for name in robot.poll_trial():
            session.on_trial(name)
        for f in robot.poll_frames():
            session.on_frame(t, f)
        for obs, _t_ready in self.perception.finished(t):
            session.on_perception(t, obs)
        states = {arm: robot.robot_state(arm) for arm in ARMS}
        inputs = session.on_states(t, states)
        out, rope, rope_stale = session.on_control(t, inputs, states)
        robot.send(out)
        session.on_sent(t, out, rope, rope_stale)
        if self.on_tick is not None:
            self.on_tick(self, t, out)
        return out

    def warm_up(self, frames: list[CameraFrame] | None = None) -> None:
        """Pay one-off costs before the clock starts (imports, first open3d and OpenCV calls).

        Each frame of ``frames`` is perceived once by its camera's pipeline, which
        is then reset, so the session's results are unchanged.
        """
        from assistdlo.perception.fusion import voxel_downsample

        voxel_downsample(np.zeros((2, 3)), self.params.perception.voxel_coarse_m)
        self.perception.warm_up(list(frames or []))

    # ------------------------------------------------------------------ the loop
    def run(self, duration_s: float, *, handle_signals: bool = True,
            warm_up: list[CameraFrame] | None = None) -> RunStats:
        """Run ticks for ``duration_s`` seconds (or until :meth:`stop` / a signal).

        ``warm_up`` frames are perceived once (then forgotten, see :meth:`warm_up`)
        after the signal handlers are installed and before the clock starts.
        """
        check_duration(duration_s)
        n_ticks = round(duration_s * 1e9 / self._dt_ns)
        previous = {}
        if handle_signals and threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                previous[sig] = signal.signal(sig, lambda s, _f: self.stop(signal.Signals(s).name))
        old_switch = sys.getswitchinterval()
        try:
            if warm_up is not None:
                self.warm_up(warm_up)
            self.robot.start()
            if self.recorder is not None:
                self.recorder.mode(0.0, self.mode)
            if self.robot.realtime:
                sys.setswitchinterval(self.params.online.gil_switch_interval_s)
                with _fifo_priority(self.params.online.control_rt_priority) as prio:
                    self.stats.rt_priority = prio
                    self._run_realtime(n_ticks)
            else:
                for k in range(n_ticks):
                    if self._stop.is_set():
                        break
                    self.stats.wall_starts.append(time.perf_counter())
                    self.tick(k * self._dt_ns / 1e9)
        finally:
            sys.setswitchinterval(old_switch)
            for sig, handler in previous.items():
                signal.signal(sig, handler)
            self.close()
        return self.stats

    def _run_realtime(self, n_ticks: int) -> None:
        clock = time.perf_counter
        spin_s = self.params.online.spin_s
        t0_wall = clock()
        t0_robot = self.robot.now()
        dt = self._dt_ns / 1e9
        k = -1
        while k + 1 < n_ticks:
            if self._stop.is_set():
                break
            k += 1
            late = clock() - (t0_wall + k * dt)
            if late > dt:
                # more than a period behind: skip the missed ticks instead of bursting
                skip = min(int(late / dt), n_ticks - 1 - k)
                self.stats.skipped_ticks += skip
                k += skip
            deadline = t0_wall + k * dt
            wait_until(deadline, spin_s)
            self.stats.wall_starts.append(clock())
            t = t0_robot + k * self._dt_ns / 1e9
            try:
                self.tick(t)
            except Exception as err:  # a failing tick stops the session cleanly, recording kept
                self.stats.errors.append(f"tick {k} at {t:.3f}s: {err!r}")
                self.stop("error")
                raise

    def close(self) -> None:
        """Stop perception workers, the robot, the live view; flush the recording."""
        errors = []
        for part in (self.perception, self.robot, self.live, self.recorder):
            if part is None:
                continue
            try:
                part.close()
            except Exception as err:
                errors.append(f"{type(part).__name__}.close(): {err}")
        self.stats.dropped = dict(self.perception.dropped)
        self.stats.errors.extend(self.perception.errors)
        self.stats.errors.extend(errors)
        self.perception = self.session.scheduler = _Closed()


def check_duration(duration_s: float, name: str = "duration_s") -> float:
    """A session length: a finite number of seconds > 0 (InputError naming ``name`` otherwise)."""
    ok = isinstance(duration_s, (int, float)) and not isinstance(duration_s, bool)
    if not (ok and math.isfinite(duration_s) and duration_s > 0):
        raise InputError(f"{name} must be a finite number of seconds > 0 (SIGINT ends a session early), "
                         f"got {duration_s!r}")
    return float(duration_s)


def wait_until(deadline: float, spin_s: float) -> None:
    """Block until ``time.perf_counter() >= deadline`` (s): sleep most of the way, spin the last ``spin_s``.

    Absolute deadlines do not drift; the spin removes the sleep's wake-up latency.
    """
    remaining = deadline - spin_s - time.perf_counter()
    if remaining > 0:
        time.sleep(remaining)
    while time.perf_counter() < deadline:
        pass


@contextlib.contextmanager
def _fifo_priority(priority: int) -> Iterator[int]:
    """Run the calling thread under SCHED_FIFO ``priority`` (0: leave it); yields what it got.

    Needs CAP_SYS_NICE or an rtprio limit (``ulimit -r``); without them the
    thread keeps normal scheduling (yields 0). Processes started inside the
    block would inherit the policy: the runner starts its workers before.
    """
    if priority <= 0 or not hasattr(os, "sched_setscheduler"):
        yield 0
        return
    try:
        old_policy, old_param = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
    except OSError:
        yield 0
        return
    try:
        yield int(priority)
    finally:
        os.sched_setscheduler(0, old_policy, old_param)


class _Closed:
    """Stands in for the perception scheduler after :meth:`Runner.close` (accepts nothing)."""

    def __init__(self) -> None:
        self.dropped: dict[str, int] = {}
        self.errors: list[str] = []

    def submit(self, frame: CameraFrame, now: float) -> bool:
        return False

    def finished(self, now: float) -> list:
        return []

    def warm_up(self, frames: list[CameraFrame]) -> None:
        pass

    def close(self) -> None:
        pass
