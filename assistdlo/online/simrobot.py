"""The simulator backend: MuJoCo workcell + scripted operator behind :class:`RobotInterface`.

Two clocks:

* simulated time (``realtime=False``, tests, ``--sim`` default for recording
  demos): the runner's tick time is the simulation time; frames are rendered
  in-process at their due time; a session is deterministic for a seed;
* real time (``realtime=True``): the clock is ``time.perf_counter`` since
  :meth:`SimRobot.start`; physics catches up to each tick; frames are
  rendered by one child process per camera
  (:class:`~assistdlo.online.render.RenderProcess`), which also quantises them,
  so rendering never holds the control thread's GIL and the cameras render in
  parallel at their own rates.

The wrist cameras run at ``online.camera_rate_hz``; in real time the main
camera (live view only, not perceived) runs at ``online.main_camera_rate_hz``
to keep its renders off the wrist cameras' CPU budget (in simulated time it
runs at the wrist cameras' rate: rendering costs no wall time there). Cameras are staggered
(camera ``k`` of ``n`` starts at ``k / n`` of its period) so their rendering and
perception load spreads out.
Depth leaves the simulated camera as a 16UC1 sensor delivers it (whole
millimetres, decoded as :func:`assistdlo.io.decode.decode_depth` does), so the
recorded session replays bit-identically.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Protocol

import numpy as np

from assistdlo.assist.params import ControlParams
from assistdlo.errors import InputError
from assistdlo.online.interface import HumanInput, RobotInterface, RobotState
from assistdlo.online.operator import ScriptedOperator, profile
from assistdlo.online.render import RenderProcess, quantise_frame
from assistdlo.online.sim import CAMERA_NAMES, MujocoSim, SimConfig
from assistdlo.types import ARMS, ArmCommand, CameraFrame

__all__ = ["SimRobot", "quantise_frame"]

# a camera driver holds at most one frame waiting behind the one it is rendering
_MAX_PENDING_RENDERS = 2


class SimRobotConfig(SimConfig, Protocol):
    """The sections the simulated robot reads: the simulator's and ``[control]`` (the VR rate)."""

    @property
    def control(self) -> ControlParams: ...


class SimRobot(RobotInterface):
    """Simulated bimanual robot with a scripted VR operator.

    Parameters
    ----------
    params : SimRobotConfig
        The ``[online]``, ``[workspace]``, ``[sim]`` and ``[control]`` sections.
    rope : str
    operator : {'expert', 'naive'}
    seed : int
        Seeds the operators' tremor and hesitation.
    realtime : bool
    shape : {'straight', 's_curve'}
    cameras : tuple[str, ...]
        Cameras to render ('left', 'right', 'main').
    sim : MujocoSim, optional
        A prepared simulator (the in-silico study lays out its rope first);
        ``rope`` and ``shape`` are then unused.
    operators : dict[str, operator], optional
        Per arm an object with ``next_stamp()`` and ``sample(robot_pose)`` (the
        scripted grasp-and-pull operators by default).
    frame_source : callable, optional
        ``frame_source(camera, t) -> CameraFrame`` instead of MuJoCo's renderer
        (simulated time only; the study's ``oracle`` perception).
    """

    name = "sim"

    def __init__(self, params: SimRobotConfig, rope: str = "Blue", operator: str = "expert", seed: int = 0,
                 realtime: bool = False, shape: str = "s_curve",
                 cameras: tuple[str, ...] = ("left", "right", "main"), *, sim: MujocoSim | None = None,
                 operators: dict | None = None, frame_source: Callable | None = None) -> None:
        self.params = params
        self.realtime = bool(realtime)
        if frame_source is not None and self.realtime:
            raise InputError("frame_source= works in simulated time only (realtime=False)")
        self.frame_source = frame_source
        self.sim = sim if sim is not None else MujocoSim(params, rope, shape, render=not self.realtime)
        self.cameras = tuple(cameras)
        self._render_procs: dict[str, RenderProcess] = {}
        if self.realtime:
            self._render_procs = {
                cam: RenderProcess(self.sim.xml, params.online.sim_width_px, params.online.sim_height_px,
                                   params.sim.depth_scale_m, {cam: CAMERA_NAMES[cam]},
                                   max_pending=_MAX_PENDING_RENDERS, nice=params.online.worker_nice,
                                   policy=params.online.worker_policy)
                for cam in self.cameras
            }
        centres = self.sim.rope_centres()
        self.operators: dict = dict(operators or {})
        rng = np.random.default_rng(seed)
        prof = profile(operator, params.online) if not self.operators else None
        for arm in ARMS if not self.operators else ():
            start = self.sim.ee_pose(arm).position
            i = int(np.argmin(np.linalg.norm(centres[:, :2] - start[:2], axis=1)))
            i = min(max(i, 1), len(centres) - 2)
            tangent = centres[i + 1] - centres[i - 1]
            pull = np.array([-1.0, 0.0, 0.0])  # both hands lift and pull towards the operator
            self.operators[arm] = ScriptedOperator(
                arm, start, centres[i], tangent, pull, params.online, params.control.vr_rate_hz, prof,
                seed=int(rng.integers(2**31)))
        self.grasp_segment = {
            arm: int(np.argmin(np.linalg.norm(centres - op.grasp_point, axis=1)))
            for arm, op in self.operators.items() if hasattr(op, "grasp_point")
        }
        self._period_ns = {
            cam: round(1e9 / (params.online.main_camera_rate_hz if cam == "main" and self.realtime
                              else params.online.camera_rate_hz))
            for cam in self.cameras
        }
        n = len(self.cameras)
        self._next_ns = {cam: (k * self._period_ns[cam]) // n for k, cam in enumerate(self.cameras)}
        self._inputs: list[HumanInput] = []
        self._frames: list[CameraFrame] = []
        self._t = 0.0
        self._t0_wall: float | None = None
        self._closed = False
        self.reference_frames: dict[str, CameraFrame] = {}

    # ------------------------------------------------------------------ clock
    def start(self) -> None:
        for proc in self._render_procs.values():
            proc.wait_ready()
        self._t0_wall = time.perf_counter()

    def now(self) -> float:
        if self.realtime:
            if self._t0_wall is None:
                return 0.0
            return time.perf_counter() - self._t0_wall
        return self._t

    # ------------------------------------------------------------------ simulation
    def advance(self, t: float) -> None:
        self._t = t
        self.sim.step_to(t)
        t_ns = round(t * 1e9)
        for arm, op in self.operators.items():
            while round(op.next_stamp() * 1e9) <= t_ns:
                s = op.sample(self.sim.ee_pose(arm))
                self._inputs.append(HumanInput(s.stamp, arm, s.pose, s.gripper))
        for cam in self.cameras:
            if self._next_ns[cam] <= t_ns:
                while self._next_ns[cam] <= t_ns:
                    self._next_ns[cam] += self._period_ns[cam]
                self._capture(cam, t)
        for proc in self._render_procs.values():
            if proc.pending:
                self._frames.extend(proc.poll())  # quantised by the driver

    def _capture(self, cam: str, t: float) -> None:
        proc = self._render_procs.get(cam)
        if proc is not None:
            if proc.pending < _MAX_PENDING_RENDERS:  # a busy driver drops frames
                proc.request(cam, t, self.sim.data)
            return
        self._frames.append(quantise_frame(self._render(cam, t), self.params.sim.depth_scale_m))

    def _render(self, cam: str, t: float) -> CameraFrame:
        return self.frame_source(cam, t) if self.frame_source is not None else self.sim.render(cam, t)

    def reference_prompts(self, cameras: tuple[str, ...] = ("left", "right")) -> dict[str, tuple]:
        """Per camera a reference image and positive point prompts on the rope.

        Like the study's hand-labelled reference images: the rope's true centres
        are projected into a frame rendered before the session and kept where
        the rendered depth shows the rope surface there (visible, in the image).

        Returns
        -------
        dict[str, (rgb (H, W, 3) uint8, points_xy (P, 2) float)]
        """
        out = {}
        own = self.sim.renderer is not None or self.frame_source is not None
        renderer_owner = self.sim if own else MujocoSim(
            self.params, render=True)
        try:
            for cam in cameras:
                f = self._render(cam, 0.0) if renderer_owner is self.sim else None
                if f is None:  # real-time: render the current state in a private sim
                    renderer_owner.data.qpos[:] = self.sim.data.qpos
                    renderer_owner.data.mocap_pos[:] = self.sim.data.mocap_pos
                    renderer_owner.data.mocap_quat[:] = self.sim.data.mocap_quat
                    f = renderer_owner.render(cam, 0.0)
                pts = self.sim.rope_centres()  # (n, 3)
                T_cw = np.linalg.inv(f.T_world_camera)
                pc = pts @ T_cw[:3, :3].T + T_cw[:3, 3]  # (n, 3) camera frame
                z = pc[:, 2]
                uv = (pc @ f.K.T)[:, :2] / np.maximum(z, 1e-9)[:, None]
                h, w = f.depth_m.shape
                ui, vi = np.rint(uv[:, 0]).astype(int), np.rint(uv[:, 1]).astype(int)
                inside = ((z > 0) & (uv[:, 0] >= 0) & (uv[:, 0] <= w - 1) & (uv[:, 1] >= 0)
                          & (uv[:, 1] <= h - 1))
                keep = np.zeros(len(pts), dtype=bool)
                surface = np.full(len(pts), np.nan)
                surface[inside] = f.depth_m[vi[inside], ui[inside]]
                keep[inside] = np.abs(surface[inside] - z[inside]) < 2.0 * self.sim.rope_radius_m()
                out[cam] = (f.rgb, uv[keep])
                self.reference_frames[cam] = f
        finally:
            if renderer_owner is not self.sim:
                renderer_owner.close()
        return out

    # ------------------------------------------------------------------ interface
    def poll_inputs(self) -> list[HumanInput]:
        out, self._inputs = self._inputs, []
        return out

    def poll_frames(self) -> list[CameraFrame]:
        out, self._frames = self._frames, []
        return out

    def robot_state(self, arm: str) -> RobotState:
        return RobotState(self._t, arm, self.sim.ee_pose(arm), self.sim.gripper_closed(arm))

    def send(self, commands: dict[str, ArmCommand]) -> None:
        for arm, cmd in commands.items():
            self.sim.set_command(arm, cmd.pose, cmd.gripper_closed)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for proc in self._render_procs.values():
            proc.close()
        self.sim.close()
