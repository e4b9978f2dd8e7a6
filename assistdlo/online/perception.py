"""Perception schedulers of the online runner: per camera, off the control thread.

Three implementations of :class:`~assistdlo.online.interface.PerceptionScheduler`
(``submit(frame, now) -> bool``, ``finished(now) -> [(Observation, t_available)]``,
``warm_up(frames)``, ``close()``, counters ``dropped`` and ``errors``);
:func:`make_scheduler` picks one from ``[online]``:

* :class:`ThreadedPerception` (real time): one worker thread per camera runs
  that camera's :class:`~assistdlo.perception.pipeline.CameraPipeline`. A
  camera accepts a frame only when its worker is idle, so control never waits
  and every accepted frame is processed in order (the recorder logs only the
  accepted frames, which is what replay re-processes). ``t_available`` is the
  backend clock when the result was ready.
* :class:`ProcessPerception` (real time, ``online.perception_workers = "process"``):
  the same with one child process per camera, so perception never holds the
  control thread's GIL; frames travel through shared memory (only metadata
  goes through the pipe, so handing a frame over never waits for the worker
  to be scheduled);

Real-time workers run ``online.worker_nice`` steps nicer than the control loop,
so on a busy machine the loop's thread wins the CPU when both are runnable.
* :class:`SimulatedPerception` (simulated time, deterministic): the pipeline runs
  at once, and the result becomes available ``latency_s`` after the frame's
  stamp. A camera is busy until then, exactly like the threaded scheduler.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from assistdlo.online.interface import PerceptionScheduler
from assistdlo.online.priority import lower_priority
from assistdlo.types import CameraFrame

if TYPE_CHECKING:
    from assistdlo.online.params import OnlineParams
    from assistdlo.perception.pipeline import CameraPipeline

__all__ = ["ProcessPerception", "SimulatedPerception", "ThreadedPerception", "make_scheduler"]


def make_scheduler(pipelines: dict[str, CameraPipeline], clock: Callable[[], float], realtime: bool,
                   online: OnlineParams) -> PerceptionScheduler:
    """The scheduler a session uses: simulated time, or real-time threads or processes.

    Parameters
    ----------
    pipelines : dict[str, CameraPipeline]
        One per perceived camera.
    clock : callable
        The robot backend's clock (s).
    realtime : bool
        Wall-clock session (else deterministic simulated time, ``online.sim_perception_latency_s``).
    online : OnlineParams
        ``perception_workers``, ``worker_nice``, ``worker_policy``, ``sim_perception_latency_s``.
    """
    if realtime and online.perception_workers == "process":
        return ProcessPerception(pipelines, clock, online.worker_nice, online.worker_policy)
    if realtime:
        return ThreadedPerception(pipelines, clock, online.worker_nice, online.worker_policy)
    return SimulatedPerception(pipelines, online.sim_perception_latency_s)


def _warm_up_in_place(pipelines: dict[str, CameraPipeline], frames: list[CameraFrame]) -> None:
    """Perceive each frame once with its camera's pipeline, then reset that pipeline."""
    for f in frames:
        pipe = pipelines.get(f.camera)
        if pipe is not None:
            pipe.process(f)
            pipe.reset()


class SimulatedPerception:
    """Deterministic perception with a fixed simulated latency.

    Parameters
    ----------
    pipelines : dict[str, CameraPipeline]
        One per perceived camera.
    latency_s : float
        Result availability = frame stamp + latency.
    """

    def __init__(self, pipelines: dict[str, CameraPipeline], latency_s: float) -> None:
        self.pipelines = pipelines
        self.latency_s = float(latency_s)
        self._pending: list[tuple[float, int, Any]] = []
        self._busy_until: dict[str, float] = dict.fromkeys(pipelines, -float("inf"))
        self._n = 0
        self.dropped = dict.fromkeys(pipelines, 0)
        self.errors: list[str] = []

    def busy(self, camera: str, now: float) -> bool:
        return now < self._busy_until[camera]

    def warm_up(self, frames: list[CameraFrame]) -> None:
        """Perceive each frame once and reset its pipeline (results unchanged)."""
        _warm_up_in_place(self.pipelines, frames)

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
    nice : int
        Niceness added to each worker thread (Linux schedules threads separately).
    policy : str
        Linux scheduling policy of the workers (:func:`~assistdlo.online.priority.lower_priority`;
        ``idle`` runs as ``batch`` here, see :meth:`_work`).
    """

    def __init__(self, pipelines: dict[str, CameraPipeline], clock: Callable[[], float], nice: int = 0,
                 policy: str = "normal") -> None:
        self.pipelines = pipelines
        self.clock = clock
        self.nice = int(nice)
        self.policy = policy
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
        # never SCHED_IDLE here: a starved idle thread holding the GIL would stall the control
        # thread behind it (priority inversion); worker processes share no GIL with the loop
        policy = "batch" if self.policy == "idle" else self.policy
        lower_priority(self.nice, policy, threading.get_native_id())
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

    def warm_up(self, frames: list[CameraFrame]) -> None:
        """Perceive each frame once (on the calling thread, before the workers get frames) and reset."""
        _warm_up_in_place(self.pipelines, frames)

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


# capacity of a worker's result block; a larger pickled observation goes through the pipe
_RESULT_BLOCK_BYTES = 16 * 1024 * 1024


def _worker_main(pipe: Any, nice: int, policy: str, conn: Any,
                 result_name: str) -> None:  # pragma: no cover - child
    import pickle
    import signal
    from multiprocessing import shared_memory

    import numpy as np

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent stops the workers
    lower_priority(int(nice), policy)
    shm: Any = None
    result = shared_memory.SharedMemory(name=result_name)
    conn.send("ready")
    try:
        while True:
            msg = conn.recv()
            if msg is None:
                break
            if msg == "reset":
                pipe.reset()
                continue
            name, rgb_shape, depth_shape, stamp, cam, K, T = msg
            try:
                if shm is None or shm.name != name:
                    if shm is not None:
                        shm.close()
                    shm = shared_memory.SharedMemory(name=name)
                rgb = np.ndarray(rgb_shape, dtype=np.uint8, buffer=shm.buf).copy()
                depth = None
                if depth_shape is not None:
                    depth = np.ndarray(depth_shape, dtype=np.float32, buffer=shm.buf,
                                       offset=rgb.nbytes).copy()
                obs = pipe.process(CameraFrame(stamp, cam, rgb, depth, K, T))
                blob = pickle.dumps(obs, protocol=pickle.HIGHEST_PROTOCOL)
                if len(blob) <= result.size:  # the parent reads it without waiting for us
                    result.buf[:len(blob)] = blob
                    conn.send(("shm", len(blob)))
                else:
                    conn.send(("ok", obs))
            except Exception as err:
                conn.send(("error", f"{type(err).__name__}: {err}"))
    except (EOFError, OSError, KeyboardInterrupt):
        pass
    finally:
        if shm is not None:
            shm.close()
        result.close()


class ProcessPerception:
    """Real-time perception in one child process per camera (no GIL shared with control).

    Each worker owns a copy of that camera's
    :class:`~assistdlo.perception.pipeline.CameraPipeline` (taken before any frame,
    so it starts untracked). A frame's pixels are copied into the
    camera's shared-memory block (one frame in flight per camera, so one block)
    and only its metadata goes through the pipe: a 1.6 MB pickle through a pipe
    blocks the sender until the worker has read all but the last 64 kB.
    Observations come back pickled in a per-camera result block (the pipe says
    how many bytes), since reading a large pickle from the pipe waited up to
    26 ms for the niced worker to be scheduled. Same acceptance rule as
    :class:`ThreadedPerception`.

    Parameters
    ----------
    pipelines, clock, nice, policy
        As :class:`ThreadedPerception`, per worker process (any policy, ``idle`` included).
    start_timeout_s : float
        A worker must report ready within this long (s).
    """

    def __init__(self, pipelines: dict[str, CameraPipeline], clock: Callable[[], float], nice: int = 0,
                 policy: str = "normal", start_timeout_s: float = 120.0) -> None:
        import multiprocessing as mp
        from multiprocessing import shared_memory

        ctx = mp.get_context("spawn")
        self.clock = clock
        self.pipelines = pipelines
        self.dropped = dict.fromkeys(pipelines, 0)
        self.errors: list[str] = []
        self._conn: dict[str, Any] = {}
        self._proc: dict[str, Any] = {}
        self._shm: dict[str, Any] = {}
        self._result: dict[str, Any] = {}
        self._busy = dict.fromkeys(pipelines, False)
        for cam, pipe in pipelines.items():
            parent, child = ctx.Pipe()
            self._result[cam] = shared_memory.SharedMemory(create=True, size=_RESULT_BLOCK_BYTES)
            proc = ctx.Process(target=_worker_main,
                               args=(pipe, int(nice), policy, child, self._result[cam].name),
                               daemon=True, name=f"assistdlo-perception-{cam}")
            proc.start()
            child.close()
            self._conn[cam], self._proc[cam] = parent, proc
        for cam, conn in self._conn.items():
            if not conn.poll(start_timeout_s) or conn.recv() != "ready":
                self.close()
                raise RuntimeError(f"perception worker for {cam!r} did not start")

    def _send(self, frame: CameraFrame) -> None:
        """Copy ``frame``'s pixels into its camera's shared block and send the metadata."""
        from multiprocessing import shared_memory

        import numpy as np

        rgb = np.ascontiguousarray(frame.rgb, dtype=np.uint8)
        depth = None if frame.depth_m is None else np.ascontiguousarray(frame.depth_m, dtype=np.float32)
        size = rgb.nbytes + (0 if depth is None else depth.nbytes)
        shm = self._shm.get(frame.camera)
        if shm is None or shm.size < size:  # first frame, or a larger image: a new block
            if shm is not None:
                shm.close()
                shm.unlink()
            shm = self._shm[frame.camera] = shared_memory.SharedMemory(create=True, size=size)
        np.ndarray(rgb.shape, dtype=np.uint8, buffer=shm.buf)[...] = rgb
        if depth is not None:
            np.ndarray(depth.shape, dtype=np.float32, buffer=shm.buf, offset=rgb.nbytes)[...] = depth
        self._conn[frame.camera].send((shm.name, rgb.shape, None if depth is None else depth.shape,
                                       frame.stamp, frame.camera, frame.K, frame.T_world_camera))

    def warm_up(self, frames: list) -> None:
        """Perceive each frame once in its worker and reset the worker's tracking."""
        for f in frames:
            conn = self._conn.get(f.camera)
            if conn is None:
                continue
            self._send(f)
            self._take(f.camera, conn.recv())
            conn.send("reset")

    def busy(self, camera: str, now: float = 0.0) -> bool:
        return self._busy[camera]

    def submit(self, frame: CameraFrame, now: float = 0.0) -> bool:
        if self._busy[frame.camera]:
            self.dropped[frame.camera] += 1
            return False
        self._busy[frame.camera] = True
        self._send(frame)
        return True

    def finished(self, now: float = 0.0) -> list[tuple[Any, float]]:
        out = []
        for cam, conn in self._conn.items():
            while self._busy[cam] and conn.poll():
                obs = self._take(cam, conn.recv())
                self._busy[cam] = False
                if obs is not None:
                    out.append((obs, self.clock()))
        return out

    def _take(self, cam: str, msg: tuple) -> Any:
        """The observation of a worker's reply (None after an error, which is recorded)."""
        import pickle

        kind, value = msg
        if kind == "shm":
            return pickle.loads(self._result[cam].buf[:value])
        if kind == "ok":
            return value
        self.errors.append(f"{cam}: {value}")
        return None

    def close(self) -> None:
        for cam, conn in self._conn.items():
            try:
                conn.send(None)
            except (BrokenPipeError, OSError):
                pass
            proc = self._proc[cam]
            proc.join(timeout=5.0)
            if proc.is_alive():
                proc.terminate()
                proc.join(timeout=2.0)
            conn.close()
        self._conn = {}
        for shm in (*self._shm.values(), *self._result.values()):
            shm.close()
            shm.unlink()
        self._shm, self._result = {}, {}
