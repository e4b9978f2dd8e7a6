"""Online sessions assembled: robot backend (the MuJoCo simulator or a ROS 1 node), perception,
assistance, recording (:func:`run_sim_session`, :func:`run_ros_node`).

>>> from assistdlo.params import load_params
>>> p = load_params(overrides={"online": {"sim_width_px": 160, "sim_height_px": 90}})
>>> result = run_sim_session(p, mode="pt", duration_s=0.2, cameras=("left", "right"))
>>> result.stats.ticks
20
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from assistdlo.online.interface import LiveView, RobotInterface
from assistdlo.online.record import SessionRecorder
from assistdlo.online.runner import Runner, RunStats, check_duration, make_core
from assistdlo.online.simrobot import SimRobot
from assistdlo.online.trial import LiftJudge, TrialEvents
from assistdlo.params import Params
from assistdlo.types import ArmCommand, CameraFrame

if TYPE_CHECKING:
    from assistdlo.online.teleop import Teleop

__all__ = ["SessionResult", "prompted_segmenters", "run_ros_node", "run_sim_session"]


def prompted_segmenters(prompts: dict[str, tuple], params: Params,
                        cameras: tuple[str, ...] = ("left", "right")) -> dict[str, Any]:
    """One colour segmenter per camera, all prompted with every reference image (sorted by camera).

    The same model ``ColourModelSegmenter.from_prompt_file`` builds from the
    file :func:`~assistdlo.online.record.write_prompts` writes, so replay
    segments exactly like the session did.
    """
    from assistdlo.perception.segment import ColourModelSegmenter

    out = {}
    for cam in cameras:
        seg = ColourModelSegmenter(params.perception)
        for ref in sorted(prompts):
            rgb, pts = prompts[ref]
            seg.prompt(rgb, pts)
        out[cam] = seg
    return out


@dataclass
class SessionResult:
    """Outputs of :func:`run_sim_session`."""

    stats: RunStats
    commands: list[ArmCommand] = field(default_factory=list)   # every command sent, in order
    record: Path | None = None
    prompts: Path | None = None
    grasped: dict[str, int | None] = field(default_factory=dict)  # segment welded at the end
    rope_lift_m: dict[str, float] = field(default_factory=dict)   # grasped segment's rise
    runner: Runner | None = None


def run_sim_session(params: Params, *, mode: str = "sa-cbf", duration_s: float = 5.0,
                    record: str | Path | None = None, rope: str = "Blue", operator: str = "expert",
                    seed: int = 0, realtime: bool = False, live: LiveView | None = None,
                    cameras: tuple[str, ...] = ("left", "right", "main"),
                    on_tick: Callable | None = None, handle_signals: bool = True,
                    trial: TrialEvents | None = None, teleop: Teleop | bool | None = None,
                    scripted: bool | None = None,
                    on_start: Callable | None = None) -> SessionResult:
    """Run the closed loop against the MuJoCo simulator.

    Parameters
    ----------
    params : Params
    mode : str
        Initial assistance mode (``pt``, ``va``, ``sa-lb``, ``sa-cbf``).
    duration_s : float
        Session length (simulated or wall seconds).
    record : path, optional
        ``.bag`` or ``.mcap`` to record into (plus ``<stem>.prompts.json``).
    rope, operator, seed
        Scene rope, scripted operator profile (``expert``/``naive``) and seed.
    realtime : bool
        Wall-clock pacing with threaded perception (else deterministic simulated time).
    live : LiveServer, optional
        Foxglove live view.
    on_tick : callable, optional
        ``on_tick(runner, t, commands)`` after every tick.
    trial : TrialEvents, optional
        Trial metadata and events (default: a trial from the first tick, metadata
        ``rope``, ``mode`` and ``expertise`` = the operator profile). The scripted
        operator judges success (:class:`~assistdlo.online.trial.LiftJudge`:
        ``online.judge_lift_m`` held ``online.judge_hold_s``, stamped when the lift began).
    teleop : Teleop or True, optional
        A person drives (:mod:`assistdlo.online.teleop`): the robot is wrapped
        in a :class:`~assistdlo.online.teleop.TeleopRobot` whose teleop clock is
        the robot's; ``True`` makes a fresh :class:`~assistdlo.online.teleop.Teleop`.
        The scripted operator is then off (and judges nothing) unless ``scripted``.
    scripted : bool, optional
        The scripted operator drives (default: True without ``teleop``, else False);
        switched live by the ``online.scripted_operator`` parameter.
    on_start : callable, optional
        ``on_start(runner)`` once the runner is built, before the first tick
        (the Foxglove input server binds to it there).
    """
    check_duration(duration_s)
    sim = SimRobot(params, rope=rope, operator=operator, seed=seed, realtime=realtime, cameras=cameras)
    robot: RobotInterface = sim
    if scripted is None:
        scripted = teleop is None or teleop is False
    if teleop is not None and teleop is not False:
        from assistdlo.online.teleop import Teleop, TeleopRobot

        teleop = Teleop.from_params(params, sim.now) if teleop is True else teleop
        teleop.clock = sim.now
        robot = TeleopRobot(sim, teleop, scripted=scripted)
    recorder = None
    result = SessionResult(RunStats())
    if trial is None:
        trial = TrialEvents({"rope": rope, "mode": mode, "expertise": operator if scripted else None,
                             "input": None if scripted else "teleop"})
    judge = LiftJudge(params.online.judge_lift_m, params.online.judge_hold_s)
    try:
        prompts = sim.reference_prompts(("left", "right"))
        segmenters = prompted_segmenters(prompts, params)
        core = make_core(params, mode, segmenters=segmenters)
        if record is not None:
            # the prompts are written by close(), after the log is in place
            recorder = SessionRecorder(record, depth_scale_m=params.sim.depth_scale_m, prompts=prompts,
                                       flush_s=params.recording.flush_s)
            result.prompts = recorder.prompts_path
            result.record = Path(record)
        rest_z = sim.sim.rope_centres()[:, 2].copy()  # (n,) rope at rest

        def tick_hook(runner: Runner, t: float, out: dict) -> None:
            result.commands.extend(out[a] for a in sorted(out))
            lifts: dict[str, float | None] = {}
            for arm in out:
                seg = sim.sim.grasped_segment(arm)
                lifts[arm] = None
                if seg is not None:
                    result.grasped[arm] = seg
                    lift = float(sim.sim.rope_centres()[seg, 2] - rest_z[seg])
                    lifts[arm] = lift
                    result.rope_lift_m[arm] = max(result.rope_lift_m.get(arm, 0.0), lift)
            if runner.trial.open and runner.robot.scripted:
                since = judge.update(t, lifts)
                if since is not None:
                    runner.trial.request("success", stamp=since)
            if on_tick is not None:
                on_tick(runner, t, out)

        runner = Runner(robot, params, mode, core=core, recorder=recorder, live=live,
                        on_tick=tick_hook, trial=trial)
    except BaseException as err:  # a failed start-up records nothing (no empty log, no prompts)
        robot.close()
        if recorder is not None:
            recorder.abort(err)
        raise
    result.runner = runner
    if on_start is not None:
        try:
            on_start(runner)
        except BaseException:
            runner.close()
            raise
    warm = [sim.reference_frames[c] for c in sorted(sim.reference_frames)] if realtime else None
    result.stats = runner.run(duration_s, handle_signals=handle_signals, warm_up=warm)  # closes all
    return result


def _reference_frames(prompts: str | Path | None) -> list[CameraFrame]:
    """Frames of the prompts' reference images (flat 0.5 m depth) to warm perception up."""
    import json

    import cv2
    import numpy as np

    if prompts is None:
        return []
    src = Path(prompts)
    entries = json.loads(src.read_text())
    out = []
    for e in entries if isinstance(entries, list) else [entries]:
        bgr = cv2.imread(str(src.parent / e["image"]), cv2.IMREAD_COLOR)
        if bgr is None:
            continue
        h, w = bgr.shape[:2]
        f = 0.5 * w
        K = np.array([[f, 0.0, 0.5 * (w - 1)], [0.0, f, 0.5 * (h - 1)], [0.0, 0.0, 1.0]])
        depth = np.full((h, w), 0.5, dtype=np.float32)
        for cam in ("left", "right"):
            out.append(CameraFrame(0.0, cam, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), depth, K, np.eye(4)))
        break
    return out


def run_ros_node(params: Params, *, mode: str = "sa-cbf", duration_s: float = 3600.0,
                 record: str | Path | None = None, live: LiveView | None = None,
                 topics: str | Path | None = None,
                 prompts: str | Path | None = None, on_tick: Callable | None = None,
                 wait_for_input_s: float | None = None, trial: TrialEvents | None = None,
                 teleop: Teleop | None = None, on_start: Callable | None = None) -> RunStats:
    """Run the ROS 1 assistance node until ``duration_s`` passes or SIGINT/SIGTERM.

    The robot is a :class:`~assistdlo.online.ros1.Ros1Robot` on the topic map
    ``topics`` (default ``data/topics.toml``); its recorder also announces the
    mode and perception results on ROS (:class:`~assistdlo.online.ros1.RosAnnouncer`).

    Parameters
    ----------
    prompts : path, optional
        Colour-segmenter prompts JSON (as replay's ``--prompts``); saved beside
        the recording as ``<stem>.prompts.json`` once the log is in place, so
        replay picks it up.
    wait_for_input_s : float, optional
        Wait up to this long for the first human input before the clock starts.
    trial : TrialEvents, optional
        Trial metadata and events (:mod:`assistdlo.online.trial`).
    teleop : Teleop, optional
        A person drives from Foxglove or the keyboard instead of the VR
        controllers (:class:`~assistdlo.online.teleop.TeleopRobot`); on a real
        robot the dead-man applies (``teleop.deadman`` is set).
    on_start : callable, optional
        ``on_start(runner)`` before the first tick.
    """
    import time

    from assistdlo.io.topics import load_topic_map
    from assistdlo.online.record import read_prompts
    from assistdlo.online.ros1 import Ros1Robot, RosAnnouncer

    check_duration(duration_s)
    tm = load_topic_map(topics)
    segmenters = None
    if prompts is not None:
        from assistdlo.replay.run import load_segmenters

        segmenters = load_segmenters(prompts, ("left", "right"), params)
    ros = Ros1Robot.from_params(params, tm)
    robot: RobotInterface = ros
    if teleop is not None:
        from assistdlo.online.teleop import TeleopRobot

        teleop.deadman = True
        teleop.clock = robot.now
        robot = TeleopRobot(ros, teleop, scripted=False)
    recorder = None
    try:
        core = make_core(params, mode, segmenters=segmenters)
        if record is not None:
            recorder = SessionRecorder(record, tm, params.sim.depth_scale_m,
                                       prompts=read_prompts(prompts) if prompts is not None else None,
                                       flush_s=params.recording.flush_s)
        runner = Runner(robot, params, mode, core=core, recorder=RosAnnouncer(ros, recorder),
                        live=live, on_tick=on_tick, trial=trial)
        runner.warm_up(_reference_frames(prompts))  # before waiting: inputs flow then
        print(f"assistdlo ROS node: epoch {ros.epoch_s} s; waiting for input", flush=True)
        wait = params.ros.wait_for_input_s if wait_for_input_s is None else wait_for_input_s
        deadline = time.monotonic() + wait
        while teleop is None and time.monotonic() < deadline and not ros.has_input():
            time.sleep(0.01)
        if on_start is not None:
            on_start(runner)
    except BaseException as err:  # a failed start-up records nothing (no empty log, no prompts)
        robot.close()
        if recorder is not None:
            recorder.abort(err)
        raise
    return runner.run(duration_s)
