"""Where a replay's observations come from: this process, the worker pool, or the perception cache.

:meth:`PerceptionSource.lookup` picks one for a trial and yields the trial's
events with each perceived frame's result (:class:`~assistdlo.replay.perception_cache.Perceived`):

* **cache hit** (``cache='use'`` and a valid entry): only the non-image topics
  are read; frame events come back from the cache at their recorded places
  among the other events, and the fused states come from it too
  (:class:`~assistdlo.replay.perception_cache.CachedFusion`);
* **workers** (``perception_workers > 1``): frames travel encoded to the warm
  pool (:mod:`assistdlo.replay.perception_pool`);
* otherwise the frames are decoded and perceived here.

Without a hit and with the cache on, what perception produced is recorded and
written to the cache when the replay succeeds (:meth:`finish`). The cache is
not used with rope memory on (it needs every frame's depth and mask) or with
``images`` (the colour frames go into the MCAP); :meth:`timing_info` says so.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from assistdlo.errors import AssistDLOError
from assistdlo.io.readers import detect_format
from assistdlo.io.topics import default_topic_map
from assistdlo.io.trial import Event, Prepass, TrialLog
from assistdlo.perception.fusion import RopeFusion
from assistdlo.perception.pipeline import RopeEstimator
from assistdlo.replay.perception_cache import (
    CacheConfig,
    CachedFusion,
    FrameRecord,
    Perceived,
    PerceptionRecord,
    RecordingFusion,
    cache_key,
    cache_path,
    content_sha256,
    load_record,
    prune_cache,
    save_record,
)
from assistdlo.types import Pose

__all__ = ["PerceptionSource"]


class PerceptionSource:
    """A trial's perception for :func:`~assistdlo.replay.run.replay_sweep` (see the module doc).

    Parameters
    ----------
    params : CacheConfig
        The ``perception``, ``sim`` and ``replay`` sections (the aggregate ``Params`` is one).

    Attributes
    ----------
    estimator : RopeEstimator
        The one estimator every mode's loop shares; its ``fusion`` is cached,
        recording or plain.
    """

    def __init__(self, params: CacheConfig, estimator: RopeEstimator | None, cameras: list[str]) -> None:
        self.params = params
        self.estimator = estimator
        self.cameras = cameras
        self.record: PerceptionRecord | None = None  # a cache hit
        self.recording: PerceptionRecord | None = None  # to be written
        self.pool: Any = None
        self.workers = 1
        self.cache_info: dict[str, Any] = {"used": False}
        self.folder: Path | None = None

    @property
    def fusion(self) -> RopeFusion:
        return self.estimator.fusion

    @classmethod
    def lookup(cls, paths: list[Path], params: CacheConfig, opts: Any) -> PerceptionSource:
        """Choose the source for one trial before its logs are read (``opts``: the replay's options).

        On a cache hit the source holds the record, and :attr:`prepass` what the
        log's first pass would find; :meth:`start` then builds the estimator.
        """
        src = cls(params, None, [])
        info = src.cache_info
        info["mode"] = opts.cache
        reason = None
        if params.perception.memory_max_age_s > 0:
            reason = "rope memory (perception.memory_max_age_s > 0) needs every frame's depth and mask"
        elif opts.images:
            reason = "--images writes the colour frames, so they are read and decoded"
        if opts.cache != "off" and reason is None:
            for p in paths:  # a missing or unreadable log is its reader's error, not the hash's
                detect_format(p)
            key0 = opts.keys[0] or {}
            shas = ([key0["input_sha256"]] if len(paths) == 1 and key0.get("input_sha256")
                    else [content_sha256(p) for p in paths])
            key = cache_key(shas, params, (opts.topic_map or default_topic_map()).to_dict(), opts.prompts)
            src.folder = None if opts.cache_folder is None else Path(opts.cache_folder)
            info["file"] = str(cache_path(key, src.folder))
            rec = load_record(key, src.folder) if opts.cache == "use" else None
            if rec is not None:
                src.record = rec
                info.update(used=True, state="hit")
                return src
            src.recording = PerceptionRecord(key)
            info["state"] = "miss" if opts.cache == "use" else "refresh"
        elif reason is not None and opts.cache != "off":
            info.update(state="off", reason=reason)
        else:
            info["state"] = "off"
        return src

    @property
    def prepass(self) -> Prepass | None:
        """The log's first-pass findings from a cache hit (give them to the :class:`TrialLog`)."""
        return None if self.record is None else self.record.prepass

    def start(self, cameras: list[str], segmenters: Callable[[], dict | None], workers: int = 1) -> None:
        """Build the estimator for ``cameras``; ``segmenters()`` is called only when frames are perceived."""
        params = self.params
        self.cameras = cameras
        if self.record is not None:
            self.estimator = RopeEstimator(params.perception, cameras=cameras)  # its pipelines never run
            self.estimator.fusion = CachedFusion(params.perception, self.record.states)
            return
        segs = segmenters()
        self.estimator = RopeEstimator(params.perception, cameras=cameras, segmenters=segs)
        if self.recording is not None:
            self.estimator.fusion = RecordingFusion(params.perception)
        if workers > 1:
            from assistdlo.replay.perception_pool import shared_pool

            self.pool = shared_pool(workers)
            self.pool.start_trial(self.estimator.pipelines, params.sim.depth_scale_m)
            self.workers = workers

    # ------------------------------------------------------------------ events
    def events(self, log: TrialLog) -> Iterator[tuple[Event, Perceived | None]]:
        """The trial's events in log order, each frame of ``cameras`` with its result."""
        if self.record is not None:
            yield from self._cached(log)
            return
        cams = set(self.cameras)
        if self.pool is not None:
            from assistdlo.replay.perception_pool import perceived_events

            window = self.params.replay.perception_readahead_frames * self.workers
            stream = perceived_events(log.events(decode=False), self.pool, self.cameras, window,
                                      log.corrupt)
        else:
            stream = ((ev, self._perceive(ev.value) if ev.kind == "frame" and ev.source in cams else None)
                      for ev in log.events())
        n_other = 0
        rec = self.recording
        for ev, result in stream:
            if ev.kind != "frame":
                n_other += 1
            elif rec is not None:
                rec.frames.append(_frame_record(n_other, ev, result))
            yield ev, result

    def _perceive(self, frame: Any) -> Perceived:
        return Perceived.from_observation(self.estimator.pipelines[frame.camera].process(frame))

    def _cached(self, log: TrialLog) -> Iterator[tuple[Event, Perceived | None]]:
        frames = self.record.frames
        i, n_other = 0, 0

        def due() -> Iterator[tuple[Event, Perceived | None]]:
            nonlocal i
            while i < len(frames) and frames[i].after == n_other:
                f = frames[i]
                i += 1
                obs = (Perceived(f.camera, f.stamp, f.points_world, f.crossings, f.implausible)
                       if f.perceived else None)
                yield Event(f.t, "frame", f.camera, f.stamp, f), obs

        n_frames = len(frames)
        for ev in log.events(images=False):
            if i < n_frames and frames[i].after == n_other:  # (most events have no frame before them)
                yield from due()
            n_other += 1
            yield ev, None
        yield from due()
        # the image topics' audits, as the replay that wrote the entry found them
        audit = self.record.audit
        log.stamps._counts.update({t: dict(c) for t, c in audit.get("stamps", {}).items()})
        log.corrupt.by_topic.update(audit.get("corrupt", {}))
        if log.strict:
            from assistdlo.io.audit import raise_if_strict

            n = sum(log.corrupt.by_topic.values())
            raise_if_strict(log.stamps.problems() + ([f"{n} corrupt image message(s)"] if n else []),
                            True, log.name)

    @staticmethod
    def camera_pose(frame: Any) -> np.ndarray | Pose:
        """``T_world_camera`` of a frame event's value: the cache's pose, else the (4, 4) matrix."""
        if isinstance(frame, FrameRecord) and frame.pose_world_camera is not None:
            return frame.pose_world_camera
        return frame.T_world_camera

    def rgb(self, frame: Any) -> np.ndarray:
        """The colour image of a frame event's value (decoded here for an encoded frame)."""
        rgb = frame.rgb
        return rgb if isinstance(rgb, np.ndarray) else rgb.decode_color()

    # ------------------------------------------------------------------ totals
    def time_range(self, log: TrialLog) -> tuple[float, float]:
        """The log's time range over every topic replay reads (images included)."""
        if self.record is not None:
            lo, hi = log.time_range
            return (min(x for x in (lo, self.record.t_first) if x is not None),
                    max(x for x in (hi, self.record.t_last) if x is not None))
        return log.time_range

    def messages_read(self, log: TrialLog) -> int:
        """Messages a full read counts (a cached replay adds the image messages it skipped)."""
        return log.messages_read + (self.record.image_messages if self.record is not None else 0)

    def finish(self, log: TrialLog) -> None:
        """Write the recorded perception to the cache (a failure is noted, never raised)."""
        rec = self.recording
        if rec is None:
            return
        rec.t_first, rec.t_last = log.time_range
        rec.image_messages = log.image_messages
        images = {t for c in log.cameras for t in log.image_topics[c]}
        rec.audit = {"stamps": {t: c for t, c in log.stamps.report().items() if t in images},
                     "corrupt": dict(log.corrupt.by_topic)}
        rec.states = dict(self.fusion.recorded)
        rec.prepass = log.prepass()
        try:
            path = save_record(rec, self.folder)
            self.cache_info["written"] = True
            removed = prune_cache(self.folder, self.params.replay.cache_max_mb * 1e6, keep=path)
            if removed:
                self.cache_info["evicted"] = len(removed)
        except (OSError, AssistDLOError) as err:
            self.cache_info.update(written=False, error=f"{type(err).__name__}: {err}")

    def timing_info(self) -> dict[str, Any]:
        """What the timing file says about perception: cache use and workers."""
        info = dict(self.cache_info)
        if isinstance(self.fusion, CachedFusion):
            info["fusion_misses"] = self.fusion.misses
        return {"perception_cache": info, "perception_workers": self.workers if self.record is None else 0}


def _frame_record(after: int, ev: Event, result: Perceived | None) -> FrameRecord:
    if result is None:
        return FrameRecord(after, ev.t, ev.source, ev.stamp, ev.value.T_world_camera)
    return FrameRecord(after, ev.t, ev.source, ev.stamp, ev.value.T_world_camera, True,
                       np.asarray(result.points_world, dtype=np.float64), tuple(result.crossings),
                       bool(result.implausible))
