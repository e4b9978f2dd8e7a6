"""Both cores for one trial: decode and perceive camera frames in a small warm process pool.

``replay --perception-workers N`` hands each camera to one of ``N`` worker
processes (cameras in order, round robin), so a camera's frames are decoded
and perceived in order by one :class:`~assistdlo.perception.pipeline.CameraPipeline`
(its segmenter tracks from frame to frame, exactly as in one process). The
replay reads ahead (:func:`perceived_events`): frames are sent as they are
read, with their images still encoded (:class:`~assistdlo.io.trial.EncodedFrame`),
and each frame's result is taken when the event loop reaches that frame, so
results join the other events in log order and the outputs are byte-identical
to a single-process replay.

Each worker runs OpenCV single-threaded (``cv2.setNumThreads(1)``): the
workers are the parallelism, and OpenCV's own thread pool in each of them
would oversubscribe the cores (the results do not depend on it).

The pool is warm: started once per process (``forkserver``, with the
perception stack preloaded in the server, so each worker starts in
milliseconds) and reused by every later replay in that process; open3d is not
imported by workers (fusion stays in the replay process). Workers ask for
SIGTERM when their parent dies (:func:`~assistdlo.io.procs.set_parent_death_signal`).
A worker's error (a corrupt image, say) is raised in the replay process.
"""

from __future__ import annotations

import atexit
import queue
import threading
from collections import deque
from collections.abc import Iterable, Iterator
from typing import Any

from assistdlo.errors import InputError
from assistdlo.replay.perception_cache import Perceived

__all__ = ["PerceptionPool", "perceived_events", "shared_pool"]

#: imported once in the fork server (not open3d: fusion runs in the replay process)
_PRELOAD = ("assistdlo.perception.pipeline", "assistdlo.io.trial", "assistdlo.io.procs")


def _worker(inbox: Any, outbox: Any) -> None:
    """A worker's loop: ``('trial', n, {camera: pipeline}, depth_scale_m)``, ``('frame', EncodedFrame)``, ``None``."""
    import cv2

    from assistdlo.io.procs import set_parent_death_signal

    set_parent_death_signal()
    cv2.setNumThreads(1)  # the pool is the parallelism: one OpenCV thread per worker, no oversubscription
    pipes: dict[str, Any] = {}  # camera -> CameraPipeline
    depth_scale, trial = 0.001, 0
    while True:
        msg = inbox.recv()
        if msg is None:
            return
        if msg[0] == "trial":
            trial, pipes, depth_scale = msg[1], msg[2], msg[3]
            continue
        try:
            frame = msg[1]
            result: Any = Perceived.from_observation(pipes[frame.camera].process(frame.decode(depth_scale)))
        except Exception as err:  # raised again in the replay process, at this frame
            result = err
        outbox.send((trial, result))


class PerceptionPool:
    """``workers`` perception processes; one camera per worker (round robin).

    Use :func:`shared_pool` for the warm, reused pool.
    """

    def __init__(self, workers: int) -> None:
        if not isinstance(workers, int) or workers < 1:
            raise InputError(f"perception workers must be an integer >= 1, got {workers!r}")
        import multiprocessing as mp

        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(list(_PRELOAD))
        self.workers = workers
        self._procs, self._inbox, self._results = [], [], []
        for _ in range(workers):
            recv_in, send_in = ctx.Pipe(duplex=False)
            recv_out, send_out = ctx.Pipe(duplex=False)
            p = ctx.Process(target=_worker, args=(recv_in, send_out), daemon=True)
            p.start()
            recv_in.close()
            send_out.close()
            q: queue.Queue = queue.Queue()
            # a reader thread per worker drains its results, so a send never waits on a full pipe
            threading.Thread(target=self._drain, args=(recv_out, q), daemon=True).start()
            self._procs.append(p)
            self._inbox.append(send_in)
            self._results.append(q)
        self._of: dict[str, int] = {}
        self._trial = 0

    @staticmethod
    def _drain(conn: Any, q: queue.Queue) -> None:
        while True:
            try:
                q.put(conn.recv())
            except (EOFError, OSError):
                q.put((None, EOFError("a perception worker exited")))
                return

    def start_trial(self, pipelines: dict[str, Any], depth_scale_m: float) -> None:
        """Give each worker a copy of its cameras' fresh pipelines (a new trial).

        ``pipelines``: camera -> fresh :class:`~assistdlo.perception.pipeline.CameraPipeline`
        (pickled to the worker, so it tracks from its first frame as in this process);
        ``depth_scale_m`` decodes 16-bit depth (``sim.depth_scale_m``).
        """
        cams = list(pipelines)
        self._trial += 1  # results of an earlier, interrupted trial are dropped by result()
        self._of = {c: i % self.workers for i, c in enumerate(cams)}
        for w in range(self.workers):
            mine = {c: pipelines[c] for c in cams if self._of[c] == w}
            self._inbox[w].send(("trial", self._trial, mine, float(depth_scale_m)))

    def submit(self, frame: Any) -> None:
        """Send an :class:`~assistdlo.io.trial.EncodedFrame` to its camera's worker."""
        self._inbox[self._of[frame.camera]].send(("frame", frame))

    def result(self, camera: str) -> Perceived:
        """The next result of ``camera``'s worker (its frames come back in the order sent)."""
        q = self._results[self._of[camera]]
        while True:
            trial, out = q.get()
            if trial is None or trial == self._trial:
                break
        if isinstance(out, BaseException):
            raise out
        return out

    def close(self) -> None:
        for conn in self._inbox:
            try:
                conn.send(None)
                conn.close()
            except OSError:
                pass
        for p in self._procs:
            p.join(timeout=5)
            if p.is_alive():
                p.terminate()


_SHARED: dict[int, PerceptionPool] = {}


def shared_pool(workers: int) -> PerceptionPool:
    """The process's warm pool of ``workers`` workers (started on first use, closed at exit)."""
    pool = _SHARED.get(workers)
    if pool is None or not all(p.is_alive() for p in pool._procs):
        pool = _SHARED[workers] = PerceptionPool(workers)
    return pool


@atexit.register
def _close_shared() -> None:
    for pool in _SHARED.values():
        pool.close()
    _SHARED.clear()


def perceived_events(events: Iterable[Any], pool: PerceptionPool, cameras: Iterable[str],
                     window: int, corrupt: Any = None) -> Iterator[tuple[Any, Perceived | None]]:
    """``(event, result)`` in the order of ``events``; ``result`` for frames of ``cameras``.

    Up to ``window`` frames are in the workers at once (read ahead). A frame whose
    image a worker found corrupt is counted in ``corrupt``
    (:class:`~assistdlo.io.decode.CorruptFrames`, which may raise with ``strict``)
    and left out, as the in-process replay leaves it out; without ``corrupt`` it raises.
    """
    from assistdlo.io.decode import CorruptImageError
    cams = set(cameras)
    buf: deque = deque()
    inflight = 0
    it = iter(events)
    exhausted = False
    while True:
        while not exhausted and inflight < window:
            ev = next(it, None)
            if ev is None:
                exhausted = True
                break
            if ev.kind == "frame" and ev.source in cams:
                pool.submit(ev.value)
                inflight += 1
            buf.append(ev)
        if not buf:
            return
        ev = buf.popleft()
        if ev.kind == "frame" and ev.source in cams:
            inflight -= 1
            try:
                result = pool.result(ev.source)
            except CorruptImageError as err:
                if corrupt is None:
                    raise
                corrupt.decode(getattr(err, "topic", "") or ev.source, _raise, err)
                continue
            yield ev, result
        else:
            yield ev, None


def _raise(err: BaseException) -> None:
    raise err
