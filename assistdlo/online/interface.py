"""The robot interface every backend implements (simulator, ROS 1).

Inputs: camera frames (with stamps, intrinsics and optical-frame poses), the
operator's VR samples (pose and gripper button), the measured end-effector
poses and gripper states. Outputs: commanded poses and gripper commands.

The :class:`~assistdlo.online.runner.Runner` drives any backend with one loop:
each control tick at time ``t`` it calls :meth:`RobotInterface.advance` (a
simulator integrates up to ``t``; a real robot does nothing), drains the new
human samples and frames, reads the robot state, and sends the commands.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

from assistdlo.types import ArmCommand, CameraFrame, Pose

__all__ = ["HumanInput", "RobotInterface", "RobotState"]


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
    """

    name: str = "robot"
    realtime: bool = True
    perception_cameras: tuple[str, ...] = ("left", "right")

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

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release resources (renderers, child processes, ROS subscriptions)."""
