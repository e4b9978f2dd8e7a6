"""The robot interface every backend implements (simulator, ROS 1).

Inputs: camera frames (with stamps, intrinsics and optical-frame poses), the
operator's VR samples (pose and gripper button), the measured end-effector
poses and gripper states. Outputs: commanded poses and gripper commands.

The :class:`~assistdlo.online.runner.Runner` drives any backend with one loop:
each control tick at time ``t`` it calls :meth:`RobotInterface.advance` (a
simulator integrates up to ``t``; a real robot does nothing), drains the new
human samples and frames, reads the robot state, and sends the commands.

The runner's other collaborators are structural types (:class:`typing.Protocol`):
a :class:`PerceptionScheduler` (:mod:`assistdlo.online.perception`), a
:class:`Recorder` (:class:`~assistdlo.online.record.SessionRecorder`, the ROS
node's announcer) and a :class:`LiveView` (:class:`~assistdlo.online.live.LiveServer`).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

from assistdlo.types import ArmCommand, CameraFrame, Pose, RopeState

if TYPE_CHECKING:
    from assistdlo.assist.barrier import HeightFieldBarrier
    from assistdlo.perception.pipeline import Observation

__all__ = ["HumanInput", "LiveView", "PerceptionScheduler", "Recorder", "RobotInterface", "RobotState"]


@dataclass(frozen=True)
class HumanInput:
    """One operator input sample of one arm: VR controller pose and gripper button.

    The scripted operator, the VR controllers (ROS) and a person's Foxglove or
    keyboard input (:class:`~assistdlo.online.teleop.Teleop`) all produce it.
    """

    stamp: float
    arm: str
    pose: Pose
    gripper: bool


@dataclass(frozen=True)
class RobotState:
    """Measured state of one arm at ``stamp``."""

    stamp: float
    arm: str
    pose: Pose
    gripper_closed: bool


class RobotInterface(ABC):
    """A robot backend.

    Attributes
    ----------
    name : str
    realtime : bool
        True when time is the wall clock (ROS, real-time sim); False when the
        runner drives simulated time (deterministic).
    perception_cameras : tuple[str, ...]
        Cameras whose frames go to perception (the wrist cameras).
    scripted : bool
        The backend's own operator drives (the simulator's scripted operator, the
        VR controllers on ROS); False while a person drives through a
        :class:`~assistdlo.online.teleop.TeleopRobot` (live parameter
        ``online.scripted_operator``).
    """

    name: str = "robot"
    realtime: bool = True
    perception_cameras: tuple[str, ...] = ("left", "right")
    scripted: bool = True

    @abstractmethod
    def now(self) -> float:
        """Current time in the backend's clock, seconds."""

    def start(self) -> None:  # noqa: B027 - optional hook
        """Called once before the first tick."""

    def advance(self, t: float) -> None:  # noqa: B027 - optional hook
        """Bring the backend to time ``t`` (simulators integrate; real robots do nothing)."""

    @abstractmethod
    def poll_inputs(self) -> list[HumanInput]:
        """Human input samples received since the last call, oldest first."""

    @abstractmethod
    def poll_frames(self) -> list[CameraFrame]:
        """Camera frames captured since the last call, oldest first."""

    @abstractmethod
    def robot_state(self, arm: str) -> RobotState | None:
        """Latest measured state of ``arm`` (None until one was received)."""

    @abstractmethod
    def send(self, commands: dict[str, ArmCommand]) -> None:
        """Send the commanded poses and gripper states to the arms."""

    def poll_trial(self) -> list[str]:
        """Trial outcome requests received since the last call (e.g. ROS ``/trial/outcome``); none by default."""
        return []

    def set_scripted(self, on: bool) -> None:  # noqa: B027 - optional hook
        """Switch the scripted operator on or off (only a teleop-driven backend can; ignored otherwise)."""

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release resources (renderers, child processes, ROS subscriptions)."""


class PerceptionScheduler(Protocol):
    """Runs each camera's perception off the control loop (:mod:`assistdlo.online.perception`).

    Attributes
    ----------
    dropped : dict[str, int]
        Frames refused per camera because its worker was busy.
    errors : list[str]
        Frames whose perception failed (one line each).
    """

    dropped: dict[str, int]
    errors: list[str]

    def submit(self, frame: CameraFrame, now: float) -> bool:
        """Hand ``frame`` to its camera's worker unless busy (never blocks); True when accepted."""
        ...

    def finished(self, now: float) -> list[tuple[Observation, float]]:
        """Results ready at control time ``now`` (s): ``(observation, time it was ready)``, in order."""
        ...

    def warm_up(self, frames: list[CameraFrame]) -> None:
        """Perceive each frame once and forget it (one-off costs paid before the clock starts)."""
        ...

    def close(self) -> None:
        """Stop the workers."""
        ...


class Recorder(Protocol):
    """Writes a session's inputs, perception results, commands and events (log times in s)."""

    def frame(self, frame: CameraFrame, t_received: float | None = None) -> None:
        """A camera frame the runner accepted at tick ``t_received``."""
        ...

    def robot(self, t: float, state: RobotState) -> None:
        """The measured state of one arm at tick ``t``."""
        ...

    def human(self, t: float, inp: HumanInput) -> None:
        """The human input tick ``t`` used."""
        ...

    def command(self, t: float, cmd: ArmCommand) -> None:
        """The command sent at tick ``t``."""
        ...

    def perception_done(self, t: float, camera: str, frame_stamp: float) -> None:
        """The result of ``camera``'s frame stamped ``frame_stamp`` was applied at tick ``t``."""
        ...

    def mode(self, t: float, mode: str) -> None:
        """The assistance mode from tick ``t`` on."""
        ...

    def event(self, t: float, name: str) -> None:
        """A trial event or live change (``/trial/events``)."""
        ...

    def meta(self, t: float, meta: dict[str, Any]) -> None:
        """Trial metadata (``/trial/meta``)."""
        ...

    def close(self) -> None:
        """Finish the log."""
        ...


class LiveView(Protocol):
    """Streams the running session to a viewer (:class:`~assistdlo.online.live.LiveServer`)."""

    def image(self, frame: CameraFrame) -> None:
        """The main camera's image."""
        ...

    def update(self, t: float, rope: RopeState | None, commands: dict[str, ArmCommand],
               humans: dict[str, Pose], mode: str, rope_stale: bool,
               barrier: HeightFieldBarrier | None = None) -> None:
        """What changed at control time ``t`` (called every tick)."""
        ...

    def close(self) -> None:
        """Stop serving."""
        ...
