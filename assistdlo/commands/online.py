"""``assistdlo online``: run perception and assistance live, in the simulator or on a ROS 1 robot.

Examples::

    assistdlo online --sim                               # MuJoCo, real time, SA-CBF, 30 s
    assistdlo online --sim --foxglove                    # ... and watch ws://127.0.0.1:8765
    assistdlo online --sim --mode va --record s.mcap --clock sim --duration 10
    assistdlo online --sim --switch 5:pt --switch 10:sa-lb
    assistdlo online --ros --mode sa-cbf --record trial.bag   # inside a ROS 1 environment
    assistdlo online --sim --participant P07 --expertise naive --trial 3 --start-on operator
    assistdlo online --sim --input foxglove              # drive it yourself from Foxglove
    assistdlo online --sim --input keyboard              # ... or from this terminal (keys below)

Teleop (--input foxglove / keyboard; the scripted operator is off): Foxglove's
Teleop panel publishes geometry_msgs/Twist on /cmd_vel (m/s, world frame, the
driven arm's hand; --speed-scale, clamped to v_max), a gamepad sensor_msgs/Joy
(left stick x/y, right stick z/yaw, A gripper, B other arm, Y next mode), the
3D panel's pose/point publish tool "move the hand above this point"; live
parameters (mode, sa_cbf gamma/sigma/zeta/epsilon/funnels/engagement radius,
sa_lb h/c/r, scripted operator on/off) and services start_trial, mark_success,
mark_failure, reset_rope, emergency_stop, release_emergency_stop. A silent
input holds the hand. With --ros a dead-man applies: hold the gamepad's LB or
publish on /teleop/keepalive at >= 10 Hz. Control is served on loopback only
unless --allow-remote-control (the protocol has no authentication; --tls-cert
and --tls-key serve wss://). docs/drive-it-yourself.md has the layout to import.

Trial events go on /trial/events: ``start`` at the session's start (or, with
``--start-on operator``, when the operator presses s or publishes ``start`` on
/trial/outcome), ``success``/``failure`` from the operator (keys y / n in the
terminal, /trial/outcome on ROS, the scripted operator's judgement in the
simulator), ``safety_stop`` from the input watchdog. The metadata (participant,
expertise, rope, mode, trial) go on /trial/meta.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from assistdlo.assist.modes import ALL_MODES
from assistdlo.errors import InputError, format_choices
from assistdlo.params import Params, load_params


def _switch(text: str) -> tuple[float, str]:
    t, sep, mode = text.partition(":")
    try:
        when = float(t)
    except ValueError:
        when = float("nan")
    if not sep or mode not in ALL_MODES or not when >= 0:
        raise argparse.ArgumentTypeError(
            f"--switch must be SECONDS:MODE with MODE {format_choices(ALL_MODES)}, got {text!r}")
    return when, mode


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("online", help="run the closed loop live (MuJoCo simulator or ROS 1 robot)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--sim", action="store_true", help="the embedded MuJoCo simulator")
    where.add_argument("--ros", action="store_true", help="a ROS 1 robot (rospy node)")
    p.add_argument("--mode", default="sa-cbf", choices=ALL_MODES, help="initial assistance mode")
    p.add_argument("--switch", type=_switch, action="append", default=[], metavar="T:MODE",
                   help="switch mode at T seconds (repeatable)")
    p.add_argument("--duration", type=float, default=30.0, metavar="S", help="session length (s)")
    rec = p.add_mutually_exclusive_group()
    rec.add_argument("--record", metavar="FILE",
                     help="record the session into FILE (.bag or .mcap); default: a new "
                          "recording.session_dir/<backend>-<UTC time>.<recording.session_format>")
    rec.add_argument("--no-record", action="store_true", help="do not record the session")
    p.add_argument("--foxglove", action="store_true", help="serve the live view over WebSocket")
    p.add_argument("--host", default=None, help="Foxglove bind address (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=None, help="Foxglove port (default 8765; 0 = any)")
    p.add_argument("--params", metavar="FILE", help="TOML file of parameter overrides")
    i = p.add_argument_group("teleop (a person drives)")
    i.add_argument("--input", choices=("scripted", "foxglove", "keyboard"), default="scripted",
                   help="who drives: the scripted VR operator (simulator default; the VR controllers "
                        "with --ros), Foxglove client publishing (serves the live view too), or this "
                        "terminal's keys")
    i.add_argument("--cmd-vel-topic", metavar="TOPIC", default=None,
                   help="Twist topic of --input foxglove (default teleop.cmd_vel_topic, /cmd_vel)")
    i.add_argument("--speed-scale", type=float, default=None, metavar="K",
                   help="hand velocity = K x Twist linear (default teleop.speed_scale, 1.0)")
    i.add_argument("--allow-remote-control", action="store_true",
                   help="allow Foxglove control on a --host other than loopback (no authentication!)")
    i.add_argument("--tls-cert", metavar="PEM", help="serve wss:// with this certificate (and --tls-key)")
    i.add_argument("--tls-key", metavar="PEM", help="the certificate's private key")
    p.add_argument("--rt-priority", type=int, default=None, metavar="N",
                   help="run the control thread under SCHED_FIFO priority N (1-99; needs "
                        "CAP_SYS_NICE or `ulimit -r`; default online.control_rt_priority, 0 = off)")
    g = p.add_argument_group("simulator")
    g.add_argument("--clock", choices=("real", "sim"), default="real",
                   help="real: wall-clock pacing, threaded perception; sim: deterministic simulated time")
    g.add_argument("--rope", default="Blue", help="rope of data/ropes.toml")
    g.add_argument("--operator", choices=("expert", "naive"), default="expert",
                   help="scripted operator profile")
    g.add_argument("--seed", type=int, default=0)
    t = p.add_argument_group("trial (recorded on /trial/events and /trial/meta)")
    t.add_argument("--participant", help="participant id")
    t.add_argument("--expertise", help="participant group (default in the simulator: --operator)")
    t.add_argument("--trial", help="trial id or number")
    t.add_argument("--start-on", choices=("session", "operator"), default="session",
                   help="a trial starts with the session (default) or when the operator starts it")
    t.add_argument("--no-keys", action="store_true",
                   help="do not read the operator's keys (s start, y success, n failure) from the terminal")
    from assistdlo.online.keyboard import HELP

    p.epilog = "--input keyboard " + HELP
    r = p.add_argument_group("ROS 1")
    r.add_argument("--topics", metavar="FILE", help="topic map TOML (default data/topics.toml)")
    r.add_argument("--prompts", metavar="FILE", help="colour-segmenter prompts JSON")
    p.set_defaults(func=run)


def _on_tick(switches: list[tuple[float, str]]):
    pending = sorted(switches)

    def hook(runner, t, _cmds) -> None:
        while pending and t >= pending[0][0] - 1e-9:
            runner.set_mode(pending.pop(0)[1])

    return hook


def _print_stats(stats, extra: list[str]) -> None:
    for line in summary_lines(stats) + extra:
        print(line)


def summary_lines(stats) -> list[str]:
    """Human-readable lines of a :class:`~assistdlo.online.runner.RunStats`."""
    events = ", ".join(f"{e} {t:.2f} s" for t, e in stats.trial_events) or "none"
    lines = [f"ticks: {stats.ticks} ({stats.stopped_by or 'duration reached'}; "
             f"{stats.skipped_ticks} skipped late; SCHED_FIFO {stats.rt_priority or 'off'})",
             f"frames: {dict(sorted(stats.frames.items()))}; perceived: "
             f"{dict(sorted(stats.perceived.items()))}; dropped: {dict(sorted(stats.dropped.items()))}"]
    lines.append(f"trial events: {events}")
    if stats.flags:
        lines.append(f"command flags: {dict(sorted(stats.flags.items()))}")
    lines.extend(f"error: {e}" for e in stats.errors)
    return lines


def session_path(params: Params, backend: str) -> Path:
    """A new recording path ``recording.session_dir/<backend>-<UTC time>[-k].<recording.session_format>``."""
    import datetime

    from assistdlo.online.record import prompts_path

    folder = Path(params.recording.session_dir)
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    ext = params.recording.session_format
    path, k = folder / f"{backend}-{stamp}.{ext}", 1
    while path.exists() or prompts_path(path).exists():
        path, k = folder / f"{backend}-{stamp}-{k}.{ext}", k + 1
    return path  # the recorder creates the folder when the session starts


def run(args: argparse.Namespace) -> int:
    from assistdlo.commands.common import check_seed

    check_seed(args.seed)
    params = load_params(args.params)
    from assistdlo.online.runner import check_duration

    check_duration(args.duration, "--duration")
    if args.rt_priority is not None:
        if not 0 <= args.rt_priority <= 99:
            raise InputError(f"--rt-priority must be 0 (off) to 99, got {args.rt_priority}")
        params = params.replace(online={"control_rt_priority": args.rt_priority})
    if args.speed_scale is not None:
        params = params.replace(teleop={"speed_scale": args.speed_scale})
    record = None if args.no_record else (args.record or session_path(params, "ros" if args.ros else "sim"))
    live = _live_server(args, params)
    from assistdlo.online.trial import TerminalKeys, TrialEvents

    teleop_on = args.input != "scripted"
    expertise = args.expertise if args.expertise or args.ros or teleop_on else args.operator
    meta = {"participant": args.participant, "trial": args.trial, "rope": args.rope, "mode": args.mode,
            "expertise": expertise, "input": args.input if teleop_on else None}
    trial = TrialEvents(meta, start_on=args.start_on)
    teleop = keys = None
    bound: dict = {}
    if teleop_on:
        from assistdlo.online.teleop import Teleop

        teleop = Teleop.from_params(params, lambda: 0.0)  # the session gives it the robot's clock
    if args.input == "keyboard":
        from assistdlo.online.keyboard import HELP, KeyboardTeleop
        from assistdlo.online.teleop_actions import session_action

        def act(name: str) -> None:
            _ok, message = session_action(bound.get("runner"), teleop, name)
            print(message, flush=True)

        keys = KeyboardTeleop(teleop, act)
        if not keys.active:
            raise InputError("--input keyboard needs a terminal on stdin (or use --input foxglove)")
        print(HELP, flush=True)
    elif not args.no_keys:
        keys = TerminalKeys(trial)
        if keys.active:
            print("keys: s start a trial, y success, n failure", flush=True)

    def on_start(runner) -> None:
        bound["runner"] = runner
        if hasattr(live, "attach"):
            live.attach(runner, teleop)

    try:
        if keys is not None:
            keys.start()
        if args.ros:
            from assistdlo.online.session import run_ros_node

            stats = run_ros_node(params, mode=args.mode, duration_s=args.duration, record=record,
                                 live=live, topics=args.topics, prompts=args.prompts,
                                 on_tick=_on_tick(args.switch), trial=trial, teleop=teleop,
                                 on_start=on_start)
            error = _recording_error(bound.get("runner"))
            _print_stats(stats, [f"recorded: {record}"] if record and not error else [])
            return 1 if error else 0
        from assistdlo.online.session import run_sim_session

        res = run_sim_session(params, mode=args.mode, duration_s=args.duration, record=record,
                              rope=args.rope, operator=args.operator, seed=args.seed,
                              realtime=args.clock == "real", live=live,
                              on_tick=_on_tick(args.switch), trial=trial, teleop=teleop,
                              on_start=on_start)
    finally:
        if keys is not None:
            keys.close()
    extra = [f"grasped rope segment per arm: {res.grasped or 'none'}"]
    error = _recording_error(res.runner)
    if res.record is not None and not error:
        extra.append(f"recorded: {res.record} (+ {res.prompts.name}); replay it with "
                     f"`assistdlo replay {res.record} --mode recorded`")
    _print_stats(res.stats, extra)
    return 1 if error else 0


def _recording_error(runner) -> str | None:
    """Why the session's recording failed (the recorder's one line; printed among the stats' errors)."""
    error = getattr(getattr(runner, "recorder", None), "error", None)
    return error if isinstance(error, str) else None


def _live_server(args: argparse.Namespace, params: Params):
    """The Foxglove server: none, the live view, or (``--input foxglove``) the view plus teleop control."""
    from assistdlo.online.live import is_loopback

    tls = [args.tls_cert, args.tls_key]
    if any(tls) and not all(tls):
        raise InputError("TLS needs both --tls-cert and --tls-key")
    if args.input != "foxglove":
        if any(tls):
            raise InputError("--tls-cert/--tls-key serve Foxglove control: use them with --input foxglove")
        if args.allow_remote_control:
            raise InputError("--allow-remote-control applies to --input foxglove")
        if not args.foxglove:
            return None
        from assistdlo.online.live import LiveServer

        live = LiveServer.from_params(params, host=args.host, port=args.port)
        print(f"Foxglove live view: open {live.url} in Foxglove (Open connection)", flush=True)
        return live
    host = params.live.host if args.host is None else args.host
    if not is_loopback(host) and not args.allow_remote_control:
        raise InputError(f"--input foxglove on --host {host!r} (not loopback) needs --allow-remote-control: "
                         "the Foxglove WebSocket protocol has no authentication, anyone who can reach "
                         "the address could drive the robot (or bind 127.0.0.1 and use an SSH tunnel)")
    pem = []
    for flag, path in (("--tls-cert", args.tls_cert), ("--tls-key", args.tls_key)):
        if path is None:
            pem.append(None)
            continue
        try:
            pem.append(Path(path).read_bytes())
        except OSError as err:
            raise InputError(f"{flag} {path!r} cannot be read: {err.strerror or err}") from err
    from assistdlo.online.foxglove_input import TeleopServer

    live = TeleopServer.from_params(params, host=host, port=args.port,
                                    allow_remote_control=args.allow_remote_control,
                                    tls_cert=pem[0], tls_key=pem[1], cmd_vel_topic=args.cmd_vel_topic)
    print(f"Foxglove teleop: open {live.url} in Foxglove (Open connection), import the layout "
          "data/foxglove/teleop-layout.json; the Teleop panel drives the left hand on "
          f"{live.cmd_vel_topic}", flush=True)
    return live


def demo(out: Path, params: Params) -> list[str]:
    """A short headless simulated session (simulated time) recorded into ``out/online/``."""
    from assistdlo.online.session import run_sim_session

    # small renders and a closer start keep it to a few seconds of CPU, grasp included
    small = params.replace(online={"sim_width_px": 320, "sim_height_px": 180,
                                   "sim_gripper_start_height_m": 0.25, "operator_speed_m_per_s": 0.15})
    path = Path(out) / "online" / "sim_session.mcap"
    path.parent.mkdir(parents=True, exist_ok=True)
    res = run_sim_session(small, mode="sa-cbf", duration_s=4.5, record=path, handle_signals=False,
                          cameras=("left", "right", "main"))
    lift = {a: round(v * 100, 1) for a, v in res.rope_lift_m.items()}
    return [f"sim session (SA-CBF, 4.5 s simulated) -> {path}",
            *summary_lines(res.stats),
            f"grasped segments {res.grasped or 'none'}, rope lifted (cm) {lift or 'none'}"]
