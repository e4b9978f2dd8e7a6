"""The deterministic assistance loop: perception + fusion + per-arm modes.

:class:`AssistLoop` is what both the online runner and replay drive. Its
outputs depend only on the events it is fed (camera frames, perception
results, arm inputs, mode switches) and on ``params``: it reads no wall clock,
starts no threads and does no I/O. Scheduling lives with the caller:

* offline, with no record of when perception finished, call
  :meth:`on_camera_frame` (perception runs and its result is usable at once);
* online, or in a replay that logged ``/assistdlo/perception_done``, call
  :meth:`perceive` when the frame arrives and :meth:`on_observation` when the
  result became available, so control sees exactly the rope state it saw live.

>>> from assistdlo.params import load_params
>>> from assistdlo.types import ArmInput, Pose
>>> import numpy as np
>>> loop = AssistLoop(load_params(), mode="pt")
>>> p = Pose(np.array([0.4, 0.0, 0.3]))
>>> loop.on_arm_input(ArmInput(1.0, "left", p, p)).pose.position.tolist()
[0.4, 0.0, 0.3]
"""

from __future__ import annotations

from collections.abc import Iterable

from assistdlo.assist.bimanual import BimanualAssist
from assistdlo.errors import InputError, format_choices
from assistdlo.params import Params
from assistdlo.perception.pipeline import Observation, RopeEstimator
from assistdlo.perception.segment import Segmenter
from assistdlo.types import ArmCommand, ArmInput, CameraFrame, RopeState

__all__ = ["AssistLoop"]


class AssistLoop:
    """Rope estimation and bimanual assistance driven by timestamped events.

    Parameters
    ----------
    params : Params
    mode : {'pt', 'va', 'sa-lb', 'sa-cbf'}
        Initial control mode of both arms.
    estimator : RopeEstimator, optional
        Defaults to one over ``cameras`` with ``segmenters``.
    cameras : iterable of str
        Cameras perceived when ``estimator`` is not given.
    segmenters : dict, optional
        Camera -> prompted :class:`~assistdlo.perception.segment.Segmenter`.
    """

    def __init__(self, params: Params, mode: str = "sa-cbf", estimator: RopeEstimator | None = None,
                 cameras: Iterable[str] = ("left", "right"),
                 segmenters: dict[str, Segmenter] | None = None) -> None:
        self.params = params
        self.estimator = estimator if estimator is not None else RopeEstimator(
            params.perception, cameras=tuple(cameras), segmenters=segmenters)
        self.assist = BimanualAssist(mode, params)
        self.observations = 0

    @property
    def mode(self) -> str:
        """The current mode name (lower case)."""
        return self.assist.mode

    @property
    def cameras(self) -> tuple[str, ...]:
        """Cameras this loop perceives."""
        return tuple(self.estimator.cameras)

    def set_mode(self, mode: str) -> None:
        """Switch both arms to ``mode``, live; no-op if unchanged.

        Each arm's next command catches up from its last one at the usual rate
        limits (flag ``handover``); targets and velocity estimates restart.
        """
        if mode.lower() != self.assist.mode:
            self.assist.set_mode(mode)

    # ------------------------------------------------------------------ perception
    def perceive(self, frame: CameraFrame) -> Observation:
        """Run ``frame``'s camera pipeline without fusing the result (see :meth:`on_observation`)."""
        pipe = self.estimator.pipelines.get(frame.camera)
        if pipe is None:
            raise InputError(f"frame.camera must be {format_choices(self.cameras)}, "
                             f"got {frame.camera!r}")
        return pipe.process(frame)

    def on_observation(self, obs: Observation) -> None:
        """A perception result became available: fuse it into the rope state."""
        self.estimator.add_observation(obs)
        self.observations += 1

    def on_camera_frame(self, frame: CameraFrame) -> Observation:
        """Perceive ``frame`` and fuse the result at once; returns the observation."""
        obs = self.perceive(frame)
        self.on_observation(obs)
        return obs

    def rope_state(self, t: float) -> RopeState:
        """The fused rope state at time ``t`` (seconds)."""
        return self.estimator.state(t)

    # ------------------------------------------------------------------ assistance
    def step(self, inputs: dict[str, ArmInput], t: float) -> dict[str, ArmCommand]:
        """Commands for the arms in ``inputs`` at time ``t`` from the current rope state."""
        return self.assist.step(self.rope_state(t), inputs, t)

    def on_arm_input(self, inp: ArmInput) -> ArmCommand:
        """Assistance for one arm at the input's stamp."""
        return self.step({inp.arm: inp}, inp.stamp)[inp.arm]

    def reset(self) -> None:
        """Forget rope clouds, tracking and per-arm state."""
        self.estimator.reset()
        self.assist.reset()
        self.observations = 0
