"""The replay's event loop: one handler per event kind on a small session object.

:class:`ReplaySession` takes a trial's events in log order (with each perceived
frame's result, from an :class:`ObservationSource`) and drives one
:class:`ModeRun` per replayed mode: perception once (one fusion for every
mode), every mode's assistance, statistics, barrier audit and output
(:class:`TrialRecorder`, the MCAP writer). The handlers (``on_<kind>``, see
:class:`~assistdlo.io.trial.Event`) hold what the log has said so far: results
waiting for their ``perception_done``, the recorded robot poses and the
gripper states.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from assistdlo.assist.barrier import Barrier
from assistdlo.assist.live_params import apply_param_event
from assistdlo.io.trial import Event, TrialLog
from assistdlo.loop import AssistLoop
from assistdlo.perception.fusion import RopeFusion
from assistdlo.replay.barrier_audit import BarrierAudit
from assistdlo.replay.params import ReplayParams
from assistdlo.replay.perception_cache import Perceived
from assistdlo.replay.summary import ReplayStats
from assistdlo.types import ArmCommand, ArmInput, Pose, RopeState

__all__ = ["ModeRun", "ObservationSource", "ReplaySession", "TrialRecorder", "barrier_mesh"]


class ObservationSource(Protocol):
    """Where a replay's observations come from (:class:`~assistdlo.replay.perception_source.PerceptionSource`)."""

    @property
    def fusion(self) -> RopeFusion: ...

    def events(self, log: TrialLog) -> Iterator[tuple[Event, Perceived | None]]:
        """The trial's events in log order, each perceived frame with its result."""

    def rgb(self, frame: Any) -> np.ndarray:
        """The colour image (H, W, 3) uint8 of a frame event's value."""

    def camera_pose(self, frame: Any) -> np.ndarray | Pose:
        """``T_world_camera`` of a frame event's value."""


class TrialRecorder(Protocol):
    """What a mode's output records (:class:`~assistdlo.io.foxglove_out.ReplayMcapWriter`)."""

    def rope(self, t_ns: int, state: RopeState) -> None: ...

    def transforms(self, t_ns: int, transforms: list[tuple[str, str, np.ndarray | Pose]]) -> None: ...

    def command(self, t_ns: int, cmd: ArmCommand, human: Pose) -> None: ...

    def scene(self, t_ns: int, targets: dict[str, Pose | None],
              mesh: tuple[np.ndarray, np.ndarray] | None = None) -> None: ...

    def compressed_image(self, t_ns: int, topic: str, frame_id: str, data: bytes, fmt: str) -> None: ...


def _ns(t: float) -> int:
    return round(t * 1e9)


def barrier_mesh(barrier: Barrier, points: np.ndarray, replay: ReplayParams) -> tuple[np.ndarray, np.ndarray]:
    """Triangle mesh of the barrier surface ``h = 0``, i.e. ``z = z_b(x, y) + eps``.

    Parameters
    ----------
    barrier : HeightFieldBarrier
    points : ndarray, shape (N, 3)
        Rope points; the grid covers their xy box plus ``replay.barrier_mesh_margin_m``
        at ``replay.barrier_mesh_step_m``.

    Returns
    -------
    vertices : ndarray, shape (V, 3)
    triangles : ndarray, shape (F, 3) int
    """
    lo = points[:, :2].min(axis=0) - replay.barrier_mesh_margin_m
    hi = points[:, :2].max(axis=0) + replay.barrier_mesh_margin_m
    nx, ny = (np.ceil((hi - lo) / replay.barrier_mesh_step_m).astype(int) + 1).tolist()
    gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], nx), np.linspace(lo[1], hi[1], ny))  # (ny, nx)
    xy = np.column_stack([gx.ravel(), gy.ravel()])
    z = barrier.surface(xy) + barrier.eps
    vertices = np.column_stack([xy, z])
    idx = np.arange(nx * ny).reshape(ny, nx)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    triangles = np.concatenate([np.column_stack([a, b, d]), np.column_stack([a, d, c])])
    return vertices, triangles


def _jpeg(rgb: np.ndarray, quality: int) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR),
                           [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:  # pragma: no cover - OpenCV encodes any uint8 RGB image
        from assistdlo.errors import InputError

        raise InputError("cannot encode a colour frame as JPEG")
    return buf.tobytes()


@dataclass
class ModeRun:
    """One mode's assistance, statistics, barrier audit and output within a (sweep) replay."""

    mode: str
    loop: AssistLoop
    stats: ReplayStats
    out: TrialRecorder
    barrier: BarrierAudit
    commanded: dict[str, Pose] = field(default_factory=dict)
    targets: dict[str, Pose | None] = field(default_factory=dict)
    last_scene: float = -np.inf
    last_mesh: float = -np.inf
    mesh_version: int = 0

    @property
    def recorded(self) -> bool:
        return self.mode == "recorded"


class ReplaySession:
    """One pass over a trial's events for every mode (see the module docstring).

    Parameters
    ----------
    log : TrialLog
        The open trial (topic map, arms, topics, deferred results).
    runs : sequence of ModeRun
        One per replayed mode; all share one rope estimator.
    source : ObservationSource
    replay : ReplayParams
        ``scene_rate_hz``, ``barrier_mesh_rate_hz``, the mesh grid and ``images_jpeg_quality``.
    images : bool
        Also record each perceived colour frame (JPEG).
    """

    def __init__(self, log: TrialLog, runs: Sequence[ModeRun], source: ObservationSource,
                 replay: ReplayParams, images: bool = False) -> None:
        self.log, self.runs, self.source, self.replay, self.images = log, list(runs), source, replay, images
        self.tm = log.tm
        self.deferred = log.has_perception_done
        self.cameras = self.runs[0].loop.cameras
        self.has_cmd = {a: self.tm.arms[a].gripper_cmd in log.topics for a in log.arms}
        self.scene_dt = 1.0 / replay.scene_rate_hz
        self.mesh_dt = 1.0 / replay.barrier_mesh_rate_hz
        #: results waiting for their ``perception_done`` (camera, stamp rounded to 1 us)
        self.pending: dict[tuple[str, float], Perceived | None] = {}
        self.robot_rec: dict[str, Pose] = {}
        self.grip: dict[str, dict[str, bool]] = {"gripper_cmd": {}, "gripper_state": {}}
        self.handlers: dict[str, Callable[[Event, Perceived | None], None]] = {
            "frame": self.on_frame, "perception_done": self.on_perception_done, "human": self.on_human,
            "robot": self.on_robot, "gripper_cmd": self.on_gripper, "gripper_state": self.on_gripper,
            "mode": self.on_mode, "trial": self.on_trial,
        }

    def run(self, events: Iterable[tuple[Event, Perceived | None]],
            advance: Callable[[int], object] = lambda n: None) -> None:
        """Handle every event; ``advance(messages read)`` after each (a progress bar)."""
        log, handlers = self.log, self.handlers
        for ev, result in events:
            advance(log.messages_read)
            handlers[ev.kind](ev, result)

    # ------------------------------------------------------------------ perception
    def observe(self, obs: Perceived, t: float) -> None:
        """Fuse one result (once, for every mode) and record each mode's rope at ``t``."""
        obs.add_to(self.source.fusion)
        for r in self.runs:
            r.loop.observations += 1
            r.stats.observation(len(obs.points_world), obs.timings_s)
            r.out.rope(_ns(t), r.loop.rope_state(t))

    def on_frame(self, ev: Event, result: Perceived | None) -> None:
        src = ev.source
        if src not in self.cameras:
            for r in self.runs:
                r.stats.frame(src, processed=False)
            return
        frame_id = self.tm.cameras[src].frame
        T = self.source.camera_pose(ev.value)
        for r in self.runs:
            r.stats.frame(src, processed=True)
            r.out.transforms(_ns(ev.stamp), [(self.tm.world_frame, frame_id, T)])
        if self.images:
            data = _jpeg(self.source.rgb(ev.value), self.replay.images_jpeg_quality)
            for r in self.runs:
                r.out.compressed_image(_ns(ev.stamp), f"/camera/{src}/image", frame_id, data, "jpeg")
        if self.deferred:
            self.pending[(src, round(ev.stamp, 6))] = result
        else:
            self.observe(result, ev.stamp)

    def on_perception_done(self, ev: Event, result: Perceived | None) -> None:
        obs = self.pending.pop((ev.source, round(ev.stamp, 6)), None)
        if obs is not None:
            self.observe(obs, ev.t)

    # ------------------------------------------------------------------ control
    def on_human(self, ev: Event, result: Perceived | None) -> None:
        """One assistance step per mode at the input's stamp, with the arm's gripper."""
        arm = ev.source
        closed = self.grip["gripper_cmd" if self.has_cmd[arm] else "gripper_state"].get(arm, False)
        recorded_robot = self.robot_rec.get(arm)
        for r in self.runs:
            robot = recorded_robot if r.recorded else r.commanded.get(arm, recorded_robot)
            inp = ArmInput(ev.stamp, arm, ev.value, robot if robot is not None else ev.value, closed)
            t0 = time.perf_counter()
            cmd = r.loop.on_arm_input(inp)
            r.stats.timings["assist.step"].append(time.perf_counter() - t0)
            r.commanded[arm] = cmd.pose
            r.stats.command(cmd)
            r.barrier.add(cmd, r.loop.rope_state(ev.stamp), r.loop.assist.arms[arm])
            r.out.command(_ns(ev.stamp), cmd, ev.value)
            r.targets[arm] = cmd.target
            if ev.stamp - r.last_scene >= self.scene_dt:
                self.scene(r, ev.stamp)

    def scene(self, r: ModeRun, stamp: float) -> None:
        """The mode's ghosts and, when the rope changed, its barrier surface on ``/assist/scene``."""
        r.last_scene = stamp
        mesh = None
        loop = r.loop
        barrier = loop.assist.last_barrier()
        rope = loop.rope_state(stamp)
        if (barrier is not None and loop.observations != r.mesh_version
                and len(rope.coarse) and stamp - r.last_mesh >= self.mesh_dt):
            mesh = barrier_mesh(barrier, rope.coarse, self.replay)
            r.mesh_version, r.last_mesh = loop.observations, stamp
        r.out.scene(_ns(stamp), dict(r.targets), mesh)

    def on_robot(self, ev: Event, result: Perceived | None) -> None:
        self.robot_rec[ev.source] = ev.value

    def on_gripper(self, ev: Event, result: Perceived | None) -> None:
        self.grip[ev.kind][ev.source] = ev.value
        role = "command" if ev.kind == "gripper_cmd" else "state"
        for r in self.runs:
            r.stats.gripper(ev.source, role, ev.t, ev.value)

    def on_mode(self, ev: Event, result: Perceived | None) -> None:
        for r in self.runs:
            if r.recorded:
                r.loop.set_mode(ev.value)

    def on_trial(self, ev: Event, result: Perceived | None) -> None:
        for r in self.runs:
            # a live parameter change (issue 20) applies from this stamp on; not a trial event
            if not apply_param_event(r.loop, ev.value):
                r.stats.events.append((ev.t, ev.value))
