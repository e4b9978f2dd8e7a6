"""Perception schedulers of the online runner: per camera, off the control thread.

Two implementations of one interface (``submit(frame) -> bool``,
``finished(now) -> [(Observation, t_available)]``, ``close()``):

* :class:`ThreadedPerception` (real time): one worker thread per camera runs
  that camera's :class:`~assistdlo.perception.pipeline.CameraPipeline`. A
  camera accepts a frame only when its worker is idle, so control never waits
  and every accepted frame is processed in order (the recorder logs only the
  accepted frames, which is what replay re-processes). ``t_available`` is the
  backend clock when the result was ready.
* :class:`SimulatedPerception` (simulated time, deterministic): the pipeline runs
  at once, and the result becomes available ``latency_s`` after the frame's
  stamp. A camera is busy until then, exactly like the threaded scheduler.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable
from typing import Any

from assistdlo.types import CameraFrame

__all__ = ["SimulatedPerception", "ThreadedPerception"]


class SimulatedPerception:
    """Deterministic perception with a fixed simulated latency.

    Parameters
    ----------
    pipelines : dict[str, CameraPipeline]
        One per perceived camera.
    latency_s : float
        Result availability = frame stamp + latency.
    """

    def __init__(self, pipelines: dict[str, Any], latency_s: float) -> None:
        self.pipelines = pipelines
        self.latency_s = float(latency_s)
        self._pending: list[tuple[float, int, Any]] = []
        self._busy_until: dict[str, float] = dict.fromkeys(pipelines, -float("inf"))
        self._n = 0
        self.dropped = dict.fromkeys(pipelines, 0)

    def busy(self, camera: str, now: float) -> bool:
        return now < self._busy_until[camera]

    def submit(self, frame: CameraFrame, now: float) -> bool:
        """Process ``frame`` unless its camera is still busy; True when accepted."""
        if self.busy(frame.camera, now):
            self.dropped[frame.camera] += 1
            return False
        obs = self.pipelines[frame.camera].process(frame)
        t_avail = max(frame.stamp, now) + self.latency_s
        self._busy_until[frame.camera] = t_avail
        self._pending.append((t_avail, self._n, obs))
        self._n += 1
        return True

    def finished(self, now: float) -> list[tuple[Any, float]]:
        """Results available at ``now``, in availability order."""
        ready = sorted(p for p in self._pending if p[0] <= now + 1e-12)
        self._pending = [p for p in self._pending if p[0] > now + 1e-12]
        return [(obs, t) for t, _, obs in ready]

    def close(self) -> None:
        self._pending.clear()


class ThreadedPerception:
    """Real-time perception: one worker thread per camera.

    Parameters
    ----------
    pipelines : dict[str, CameraPipeline]
    clock : callable
        The backend clock (seconds), read when a result is ready.
    """

    def __init__(self, pipelines: dict[str, Any], clock: Callable[[], float]) -> None:
        self.pipelines = pipelines
        self.clock = clock
        self._results: queue.SimpleQueue = queue.SimpleQueue()
        self._inbox = {cam: queue.SimpleQueue() for cam in pipelines}
        self._idle = {cam: threading.Event() for cam in pipelines}
        self._stop = threading.Event()
        self.dropped = dict.fromkeys(pipelines, 0)
        self.errors: list[str] = []
        self._threads = []
        for cam in pipelines:
            self._idle[cam].set()
            th = threading.Thread(target=self._work, args=(cam,), name=f"perception-{cam}", daemon=True)
            th.start()
            self._threads.append(th)

    def _work(self, cam: str) -> None:
        inbox = self._inbox[cam]
        while not self._stop.is_set():
            frame = inbox.get()
            if frame is None:
                break
            try:
                obs = self.pipelines[cam].process(frame)
                self._results.put((obs, self.clock()))
            except Exception as err:
                self.errors.append(f"{cam} frame at {frame.stamp:.3f}s: {err}")
            finally:
                self._idle[cam].set()

    def busy(self, camera: str, now: float = 0.0) -> bool:
        return not self._idle[camera].is_set()

    def submit(self, frame: CameraFrame, now: float = 0.0) -> bool:
        """Hand ``frame`` to its camera's worker if idle; never blocks. True when accepted."""
        if self.busy(frame.camera):
            self.dropped[frame.camera] += 1
            return False
        self._idle[frame.camera].clear()
        self._inbox[frame.camera].put(frame)
        return True

    def finished(self, now: float = 0.0) -> list[tuple[Any, float]]:
        out = []
        while True:
            try:
                out.append(self._results.get_nowait())
            except queue.Empty:
                return out

    def close(self) -> None:
        self._stop.set()
        for cam in self._inbox:
            self._inbox[cam].put(None)
        for th in self._threads:
            th.join(timeout=5.0)
