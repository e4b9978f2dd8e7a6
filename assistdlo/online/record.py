"""Session recording: every online session as a ROS 1 bag or MCAP with the replay topic map.

What is written (topics from :class:`~assistdlo.io.topics.TopicMap`; log time
in brackets):

* accepted wrist frames and main-camera frames: colour ``rgb8``, depth
  ``16UC1`` millimetres, ``camera_info`` and the optical frame's pose on
  ``/tf``, headers stamped with the frame's stamp [the tick that received it - 2 ns];
* per control tick ``t`` and arm: robot EE pose and gripper state [t - 1 ns],
  the gripper button [t - 1 ns] and the human pose the tick used, stamped
  ``t`` [t], then the command on ``/assistdlo/<arm>/command`` [t];
* ``/assistdlo/perception_done`` (``frame_id`` = camera, ``stamp`` = frame stamp)
  [t - 1 ns, where ``t`` is the tick at which control first used the result];
* ``/assistdlo/mode`` at the start and at every switch [t - 1 ns], ``/trial/events``.

Everything a tick reads is logged one nanosecond before the tick, so any
reader that orders by log time (whatever it does with ties) replays the
tick's inputs before its human sample, which is what triggers replay's step.

``assistdlo replay SESSION --mode recorded`` therefore steps the assistance at
the runner's ticks with the same inputs, rope observations and modes: its
commands equal the runner's (the parity test). The colour segmenters' prompts
are saved beside the log as ``<stem>.prompts.json`` (+ reference PNGs), which
replay picks up by default.

Messages are serialised on a background thread. Kill safety (MCAP, the
default session format; docs/reliability.md): the log is written under the
final name plus ``.partial`` (:func:`partial_path`), the prompts are written
when the session starts, and the thread ends a chunk and hands it to the OS at
least every ``recording.flush_s`` (0.5 s). A SIGKILLed session therefore
leaves ``S.mcap.partial`` with every message up to the last flush, which
``assistdlo recover S.mcap.partial --out S.mcap`` (or replay itself) reads.
:meth:`close` finishes the file (summary, indexes), fsyncs it and renames it
to the final name; a failure there (a full disk) is one
:class:`~assistdlo.errors.InputError` saying where the partial data is, and
:attr:`SessionRecorder.error` keeps it for the caller's exit status.
``.bag`` recordings are written to a temporary sibling and renamed at the end
(a killed ROS 1 bag has no index).
"""

from __future__ import annotations

import json
import os
import queue
import threading
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from assistdlo.errors import InputError
from assistdlo.files import atomic_write_files, disk_error, prepare_target
from assistdlo.io.messages import MessageFactory, to_ns
from assistdlo.io.topics import TopicMap, default_topic_map
from assistdlo.io.writers import McapRosWriter, open_writer, ros_version_of
from assistdlo.online.interface import HumanInput, RobotState
from assistdlo.online.params import RecordingParams
from assistdlo.types import ArmCommand, CameraFrame

__all__ = ["PARTIAL_SUFFIX", "SessionRecorder", "final_path", "format_of", "partial_path",
           "prompts_path", "read_prompts", "remove_prompts", "write_prompts"]

_FORMATS = {".bag": "bag", ".mcap": "mcap"}

#: suffix of a recording that is still being written (or whose writer died)
PARTIAL_SUFFIX = ".partial"


def partial_path(path: str | Path) -> Path:
    """``S.mcap`` -> ``S.mcap.partial``: where a kill-safe recording is written."""
    path = Path(path)
    return path if path.name.endswith(PARTIAL_SUFFIX) else path.with_name(path.name + PARTIAL_SUFFIX)


def final_path(path: str | Path) -> Path:
    """``S.mcap.partial`` -> ``S.mcap`` (other paths unchanged)."""
    path = Path(path)
    if path.name.endswith(PARTIAL_SUFFIX) and len(path.name) > len(PARTIAL_SUFFIX):
        return path.with_name(path.name[: -len(PARTIAL_SUFFIX)])
    return path


def format_of(path: str | Path) -> str:
    """Writer format from the extension: ``.bag`` (ROS 1 bag) or ``.mcap`` (MCAP, ros1 profile)."""
    suffix = final_path(path).suffix.lower()
    if suffix not in _FORMATS:
        raise InputError(f"recording path {str(path)!r} must end in '.bag' or '.mcap', got {suffix!r}")
    return _FORMATS[suffix]


def write_prompts(log_path: str | Path, prompts: dict[str, tuple[np.ndarray, np.ndarray]]) -> Path:
    """Save reference images and point prompts as ``<stem>.prompts.json`` beside the log.

    Parameters
    ----------
    prompts : dict[str, (rgb (H, W, 3) uint8, points_xy (P, 2))]
        Per camera; all entries form one colour model (the file is a list).
    """
    log_path = Path(log_path)
    entries, images = [], {}
    for cam in sorted(prompts):  # encode everything first, then write
        rgb, pts = prompts[cam]
        name = f"{log_path.stem}.prompt_{cam}.png"
        ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        if not ok:  # pragma: no cover
            raise InputError(f"cannot encode the {cam} reference image as PNG")
        images[log_path.parent / name] = buf.tobytes()
        entries.append({"camera": cam, "image": name,
                        "points": [[float(u), float(v)] for u, v in np.asarray(pts)]})
    out = prompts_path(log_path)
    # no reference images without the file that lists them
    atomic_write_files([*images.items(), (out, (json.dumps(entries, indent=1) + "\n").encode())])
    return out


def read_prompts(path: str | Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Load a prompts JSON file (as :func:`write_prompts` writes) into ``{camera: (rgb, points_xy)}``.

    Parsed by :func:`~assistdlo.perception.segment.read_prompt_file`; entries
    without a ``camera`` are keyed ``ref<k>``.
    """
    from assistdlo.perception.segment import read_prompt_file

    return {e.camera or f"ref{k}": (e.rgb, e.points) for k, e in enumerate(read_prompt_file(path))}


def prompts_path(log_path: str | Path) -> Path:
    """``<stem>.prompts.json`` beside the log (where replay looks for it); ``S.mcap.partial`` -> ``S``."""
    log_path = final_path(log_path)
    return log_path.parent / f"{log_path.stem}.prompts.json"


def remove_prompts(log_path: str | Path) -> None:
    """Remove the prompts file of ``log_path`` and the reference images it lists."""
    out = prompts_path(log_path)
    try:
        entries = json.loads(out.read_text())
    except (OSError, ValueError):
        entries = []
    for e in entries if isinstance(entries, list) else []:
        if isinstance(e, dict) and isinstance(e.get("image"), str) and "/" not in e["image"]:
            (out.parent / e["image"]).unlink(missing_ok=True)
    out.unlink(missing_ok=True)


class SessionRecorder:
    """Record one session to ``path`` (``.bag`` or ``.mcap``).

    Parameters
    ----------
    path : str or Path
    topic_map : TopicMap, optional
    depth_scale_m : float
        16UC1 unit (metres per count).
    prompts : dict, optional
        Colour-segmenter prompts (as :func:`write_prompts` takes), written beside
        the log when the recording starts (a killed session keeps them);
        :meth:`abort` removes them again, so a session that fails to start
        leaves nothing behind.
    flush_s : float, optional
        MCAP: end a chunk and hand it to the OS at least this often (s; default
        ``recording.flush_s``); what a SIGKILL can lose at most, plus the queue.
    threaded : bool
        True (default): a background thread serialises and writes, so a slow
        disk never delays a real-time control loop. False: every message is
        written in the caller's thread (for sessions in simulated time, such as
        the in-silico study's trials, where the hand-over between two threads
        cost a fifth of a trial's CPU): the same messages, flushed at the first
        write after ``flush_s`` (so a session that stops writing keeps its last
        messages in memory until :meth:`close`).
    """

    def __init__(self, path: str | Path, topic_map: TopicMap | None = None,
                 depth_scale_m: float = 0.001,
                 prompts: dict[str, tuple[np.ndarray, np.ndarray]] | None = None,
                 flush_s: float | None = None, threaded: bool = True) -> None:
        self.path = final_path(path)
        self.fmt = format_of(self.path)
        self.flush_s = float(RecordingParams().flush_s if flush_s is None else flush_s)
        if not self.flush_s > 0:
            raise InputError(f"flush_s must be a number of seconds > 0, got {flush_s!r}")
        self.tm = topic_map or default_topic_map()
        self.depth_scale_m = float(depth_scale_m)
        self.f = MessageFactory(ros_version_of(self.fmt))
        #: the file being written: ``<path>.partial`` for MCAP (renamed by close), else ``path``
        self.writing_path = partial_path(self.path) if self.fmt == "mcap" else self.path
        if self.fmt == "mcap":  # the final name must be writable: refuse now, not at close
            prepare_target(self.path)
            prepare_target(self.writing_path)
        #: the prompts file (None without prompts), written now
        self.prompts_path = write_prompts(self.path, prompts) if prompts else None
        try:
            if self.fmt == "mcap":
                self._writer = McapRosWriter(self.writing_path, "ros1", in_place=True)
            else:
                self._writer = open_writer(self.path, self.fmt)
            self._writer.__enter__()
        except BaseException:
            if self.prompts_path is not None:
                remove_prompts(self.path)
            raise
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._error: BaseException | None = None
        #: why the recording failed (one line), or None; the CLI's exit status reads it
        self.error: str | None = None
        self._closed = False
        self.messages = 0
        self.flushes = 0
        self.threaded = bool(threaded)
        # what the writer (the thread, or unthreaded the caller) owns: bags are written at close
        self._flush = self._writer.flush if isinstance(self._writer, McapRosWriter) else None
        self._last_flush = time.monotonic()
        self._dirty = False  # written since the last flush
        self._thread: threading.Thread | None = None
        if self.threaded:
            self._thread = threading.Thread(target=self._drain, name="recorder", daemon=True)
            self._thread.start()

    # ------------------------------------------------------------------ plumbing
    def _drain(self) -> None:
        while True:
            timeout = None
            if self._flush is not None and self._dirty:  # wake up for the next flush even if idle
                timeout = max(0.0, self._last_flush + self.flush_s - time.monotonic())
            try:
                item = self._queue.get(timeout=timeout)
            except queue.Empty:
                item = ()
            if item is None:
                return
            self._write_item(item)

    def _write_item(self, item: tuple) -> None:
        """Write one queued message (``()``: none), then flush if ``flush_s`` has passed since the last flush.

        After a failure nothing more is written; :meth:`close` reports the error.
        """
        if self._error is not None:
            return
        try:
            if item:
                self._writer.write(*item)
                self._dirty = True
            if self._dirty and self._flush is not None and time.monotonic() - self._last_flush >= self.flush_s:
                self._flush()
                self.flushes += 1
                self._last_flush, self._dirty = time.monotonic(), False
        except BaseException as err:
            self._error = err

    def _put(self, topic: str, msgtype: str, t: float, msg: Any, before: int = 0) -> None:
        """Queue (or, unthreaded, write) ``msg`` at log time ``t`` minus ``before`` nanoseconds."""
        if self._closed:
            raise InputError(f"recorder {self.path} is closed")
        item = (topic, msgtype, max(to_ns(t) - int(before), 0), msg)
        self.messages += 1
        if self.threaded:
            self._queue.put(item)
        else:
            self._write_item(item)

    # ------------------------------------------------------------------ content
    def frame(self, frame: CameraFrame, t_received: float | None = None) -> None:
        """A camera frame: colour, depth (16UC1), camera_info, camera pose on /tf.

        Headers carry the frame's stamp; the log time is when the runner received
        it (``t_received`` minus 2 ns: before that tick's other inputs), so replay
        perceives the frames in the order the runner did, and never after the
        tick that applied their result (a late-running loop can apply a result
        at a scheduled tick time earlier than the frame's stamp).
        """
        ct = self.tm.cameras[frame.camera]
        t, f = frame.stamp, self.f
        t_log, before = (t, 0) if t_received is None else (t_received, 2)
        h, w = frame.rgb.shape[:2]
        tf = f.tf_message([f.transform_stamped(t, self.tm.world_frame, ct.frame, frame.T_world_camera)])
        self._put(self.tm.tf, "tf2_msgs/msg/TFMessage", t_log, tf, before)
        self._put(ct.info, "sensor_msgs/msg/CameraInfo", t_log, f.camera_info(t, ct.frame, frame.K, w, h),
                  before)
        self._put(ct.color, "sensor_msgs/msg/Image", t_log, f.image(t, ct.frame, frame.rgb, "rgb8"), before)
        if frame.depth_m is not None:
            d = frame.depth_m
            units = np.zeros(d.shape, dtype=np.uint16)
            ok = np.isfinite(d)
            units[ok] = np.clip(np.rint(d[ok] / self.depth_scale_m), 0, 65535).astype(np.uint16)
            self._put(ct.depth, "sensor_msgs/msg/Image", t_log, f.image(t, ct.frame, units, "16UC1"),
                      before)

    def robot(self, t: float, state: RobotState) -> None:
        """Measured EE pose and gripper state of one arm at tick ``t``."""
        at = self.tm.arms[state.arm]
        self._put(at.robot_pose, "geometry_msgs/msg/PoseStamped", t,
                  self.f.pose_stamped(t, self.tm.world_frame, state.pose), before=1)
        self._put(at.gripper_state, "std_msgs/msg/Bool", t, self.f.bool(state.gripper_closed),
                  before=1)

    def human(self, t: float, inp: HumanInput) -> None:
        """The human input a tick used (gripper first, so replay pairs them), stamped ``t``."""
        at = self.tm.arms[inp.arm]
        self._put(at.gripper_cmd, "std_msgs/msg/Bool", t, self.f.bool(inp.gripper), before=1)
        self._put(at.human_pose, "geometry_msgs/msg/PoseStamped", t,
                  self.f.pose_stamped(t, self.tm.world_frame, inp.pose))

    def command(self, t: float, cmd: ArmCommand) -> None:
        at = self.tm.arms[cmd.arm]
        self._put(at.command, "geometry_msgs/msg/PoseStamped", t,
                  self.f.pose_stamped(t, self.tm.world_frame, cmd.pose))

    def perception_done(self, t: float, camera: str, frame_stamp: float) -> None:
        self._put(self.tm.perception_done, "std_msgs/msg/Header", t,
                  self.f.header_msg(frame_stamp, camera), before=1)

    def mode(self, t: float, mode: str) -> None:
        self._put(self.tm.mode, "std_msgs/msg/String", t, self.f.string(mode), before=1)

    def event(self, t: float, name: str) -> None:
        self._put(self.tm.events, "std_msgs/msg/String", t, self.f.string(name))

    def meta(self, t: float, meta: dict) -> None:
        """Trial metadata on ``/trial/meta`` (std_msgs/String, a JSON object, sorted keys)."""
        import json

        from assistdlo.io.trial import meta_topic

        self._put(meta_topic(self.tm), "std_msgs/msg/String", t,
                  self.f.string(json.dumps(meta, sort_keys=True)), before=1)

    # ------------------------------------------------------------------ end
    def close(self) -> None:
        """Write everything queued, finish the log (summary), fsync and rename it into place.

        Raises
        ------
        InputError
            The recording failed (e.g. a full disk); the message names the file
            and, for MCAP, the ``.partial`` that keeps what was flushed.
        """
        if self._closed:
            return
        self._closed = True
        self._stop_thread()
        kept = self.writing_path if self.fmt == "mcap" else None
        if self._error is not None:
            err = self._error
            try:
                self._writer.__exit__(type(err), err, None)
            except Exception:
                pass  # the first error is the one to report
            self._fail(err, kept)
        try:
            self._writer.__exit__(None, None, None)
            if self.fmt == "mcap":
                os.replace(self.writing_path, self.path)
        except InputError as err:
            self._fail(err, kept)
        except OSError as err:
            self._fail(disk_error(self.path, err, kept), kept)

    def _stop_thread(self) -> None:
        if self._thread is not None:
            self._queue.put(None)
            self._thread.join()

    def _fail(self, err: BaseException, kept: Path | None) -> None:
        detail = str(err) if isinstance(err, InputError) else str(
            disk_error(self.path, err, kept) if isinstance(err, OSError) else err)
        hint = (f"; recover it with `assistdlo recover {kept} --out FILE.mcap`"
                if kept is not None and kept.exists() else "")
        self.error = f"recording {self.path} failed: {detail}{hint}"
        raise InputError(self.error) from err

    def abort(self, err: BaseException) -> None:
        """Drop the recording: no log, no ``.partial``, no prompts (the final path is untouched)."""
        if self._closed:
            return
        self._closed = True
        self._stop_thread()
        try:
            self._writer.__exit__(type(err), err, None)
        finally:
            if self.fmt == "mcap":
                self.writing_path.unlink(missing_ok=True)
            if self.prompts_path is not None:
                remove_prompts(self.path)
