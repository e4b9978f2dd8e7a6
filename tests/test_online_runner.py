"""Runner watchdogs: VR dropout -> hold the last safe pose; camera loss -> PT with a flag."""

from __future__ import annotations

import numpy as np
import pytest

from assistdlo.errors import InputError
from assistdlo.online.runner import Runner, make_core
from assistdlo.online.session import prompted_segmenters
from assistdlo.online.simrobot import SimRobot
from assistdlo.params import load_params

OVERRIDES = {"online": {"sim_width_px": 320, "sim_height_px": 180}}


class DropoutSim(SimRobot):
    """The simulator with a VR dropout in [1.0, 1.5) s and the cameras lost after 0.6 s."""

    def poll_inputs(self):
        out = super().poll_inputs()
        return [h for h in out if not 1.0 <= h.stamp < 1.5]

    def poll_frames(self):
        out = super().poll_frames()
        return [f for f in out if f.stamp <= 0.6]


@pytest.fixture(scope="module")
def run():
    params = load_params(overrides=OVERRIDES)
    robot = DropoutSim(params, cameras=("left", "right"), seed=2)
    segs = prompted_segmenters(robot.reference_prompts(), params)
    log = []
    runner = Runner(robot, params, "sa-cbf", core=make_core(params, "sa-cbf", segmenters=segs),
                    on_tick=lambda r, t, cmds: log.append((t, cmds, dict(r.session.human))))
    stats = runner.run(2.5, handle_signals=False)
    return params, stats, log


def test_stale_human_input_holds_the_last_safe_pose(run):
    params, _, log = run
    timeout = params.control.human_input_timeout_s
    last_fresh = {}
    held = 0
    for t, cmds, human in log:
        for arm, cmd in cmds.items():
            age = t - human[arm].stamp
            if age <= timeout:
                assert "input_stale" not in cmd.flags
                last_fresh[arm] = cmd.pose.position
            else:
                # the last sample before the dropout is 89/90 s = 0.989 s: stale from
                # 1.09 s (age > 0.1 s) until the first sample at 1.5 s
                assert 1.085 < t < 1.505, t
                assert "input_stale" in cmd.flags
                np.testing.assert_array_equal(cmd.pose.position, last_fresh[arm])
                held += 1
    assert held >= 2 * 35  # ~0.4 s of holds per arm at 100 Hz


def test_the_input_watchdog_records_one_safety_stop(run):
    _, stats, _ = run
    # the trial starts at the first tick; the last VR sample before the dropout is at
    # 89/90 s, so both arms go stale at the first tick past 0.989 + 0.1 s: one stop, 1.09 s
    (t0, e0), (t1, e1) = stats.trial_events
    assert (t0, e0) == (0.0, "start") and e1 == "safety_stop"
    assert t1 == pytest.approx(1.09, abs=1e-9)


def test_stale_rope_turns_assistance_off_with_a_visible_flag(run):
    params, stats, log = run
    # the last frame is at 0.6 s; its cloud times out 1.0 s later
    limit = 0.6 + params.control.rope_timeout_s
    for t, cmds, _ in log:
        for cmd in cmds.values():
            if t > limit + 0.011 and "input_stale" not in cmd.flags:
                assert "rope_stale" in cmd.flags, t
                assert "assist_unavailable" in cmd.flags and not cmd.engaged
            elif 0.2 < t < limit - 0.011:
                assert "rope_stale" not in cmd.flags, t
    # 10 Hz up to 0.6 s; the right camera is staggered by half a period (0.05, ..., 0.55 s)
    assert stats.perceived == {"left": 7, "right": 6}


def test_every_command_is_finite_and_inside_the_workspace(run):
    params, _, log = run
    w = params.workspace
    for _, cmds, _ in log:
        for cmd in cmds.values():
            x = cmd.pose.position
            assert np.all(np.isfinite(x)) and np.all(np.isfinite(cmd.pose.quaternion))
            assert w.x_min_m <= x[0] <= w.x_max_m and w.y_min_m <= x[1] <= w.y_max_m
            assert w.table_height_m + w.min_height_above_table_m <= x[2] <= w.table_height_m + w.z_max_m


def test_safety_clamp_moves_commands_into_the_box():
    params = load_params(overrides=OVERRIDES)
    robot = SimRobot(params, cameras=())
    try:
        from assistdlo.types import ArmCommand, Pose

        runner = Runner(robot, params, "pt", core=make_core(params, "pt"))
        cmd = ArmCommand(0.0, "left", Pose(np.array([2.0, -1.0, -0.3])))
        safe = runner.session.safe(cmd, rope_stale=False)
        np.testing.assert_allclose(safe.pose.position, [params.workspace.x_max_m,
                                                        params.workspace.y_min_m,
                                                        params.workspace.table_height_m])
        assert "clamped" in safe.flags
        with pytest.raises(InputError, match="mode must be"):
            runner.set_mode("autopilot")
        with pytest.raises(InputError, match="duration_s must be a finite number of seconds > 0"):
            runner.run(0.0)
    finally:
        robot.close()
        runner.close()


@pytest.mark.slow
@pytest.mark.parametrize("workers", ["thread", "process"])
def test_realtime_session_perceives_off_the_control_thread(workers):
    from assistdlo.online.session import run_sim_session

    params = load_params(overrides={"online": {"sim_width_px": 160, "sim_height_px": 90,
                                               "perception_workers": workers}})
    res = run_sim_session(params, mode="sa-cbf", duration_s=2.0, realtime=True,
                          handle_signals=False, cameras=("left", "right"))
    st = res.stats
    assert st.ticks + st.skipped_ticks == 200 and not st.errors
    assert sum(st.perceived.values()) >= 2  # results arrived from the workers while control ran
    # control times are on the 10 ms grid (skipped ticks leave gaps, never off-grid times)
    steps = np.diff(st.tick_times) / 0.01
    np.testing.assert_allclose(steps, np.rint(steps), atol=1e-6)
    assert np.all(steps >= 1 - 1e-9)


def test_trial_events_follow_the_operator():
    from assistdlo.online.trial import TrialEvents

    class Rec:
        def __init__(self):
            self.log = []

        def meta(self, t, meta):
            self.log.append((t, "meta", meta))

        def event(self, t, name):
            self.log.append((t, name))

    rec = Rec()
    tr = TrialEvents({"participant": "P03", "trial": None}, start_on="operator")
    assert tr.begin(0.0, rec) == [] and tr.begin(0.5, rec) == []  # metadata once, no start
    tr.request("success")  # no trial open: ignored, never recorded
    assert tr.poll(0.1, rec) == [] and tr.ignored == [(0.1, "success")]
    tr.request("start")
    tr.request("safety_stop")
    tr.request("failure", stamp=0.15)  # judged after the fact: stamped when its state began
    assert tr.poll(0.2, rec) == [(0.2, "start"), (0.2, "safety_stop"), (0.15, "failure")]
    assert rec.log[0] == (0.0, "meta", {"participant": "P03"}) and not tr.open
    with pytest.raises(InputError, match="trial event must be 'start'"):
        tr.request("done")


def test_lift_judge_stamps_success_when_the_lift_began():
    from assistdlo.online.trial import LiftJudge

    j = LiftJudge(lift_m=0.03, hold_s=1.0)
    t = np.round(np.arange(0, 3, 0.01), 2)
    # both arms lift past 3 cm at 0.50 s, the left one drops at 1.20 s, both lift again at 1.40 s
    out = []
    for ti in t:
        left = 0.05 if 0.5 <= ti < 1.2 or ti >= 1.4 else 0.01
        out.append(j.update(float(ti), {"left": left, "right": 0.04 if ti >= 0.5 else None}))
    hits = [(ti, o) for ti, o in zip(t, out, strict=True) if o is not None]
    assert hits == [(2.4, 1.4)]  # judged at 2.40 s (1 s held), stamped 1.40 s


def test_terminal_keys_request_trial_events():
    import os
    import time

    from assistdlo.online.trial import TerminalKeys, TrialEvents

    master, slave = os.openpty()
    with os.fdopen(slave, "r") as tty_in:
        tr = TrialEvents(start_on="operator")
        keys = TerminalKeys(tr, stream=tty_in, poll_s=0.01).start()
        assert keys.active
        os.write(master, b"sxY")  # start, an unbound key, success (case-insensitive)
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and len(tr._pending) < 2:
            time.sleep(0.01)
        keys.close()
    os.close(master)
    assert tr.poll(1.0, None) == [(1.0, "start"), (1.0, "success")]
    with open(os.devnull) as null:
        assert not TerminalKeys(tr, stream=null).active  # not a terminal: no keys


class _CallLog:
    """A Recorder that keeps the calls in order: (method, log time s, what) per call."""

    def __init__(self):
        self.calls = []

    def frame(self, frame, t_received=None):
        self.calls.append(("frame", t_received, frame.camera))

    def robot(self, t, state):
        self.calls.append(("robot", t, state.arm))

    def human(self, t, inp):
        self.calls.append(("human", t, inp.arm))

    def command(self, t, cmd):
        self.calls.append(("command", t, cmd.arm))

    def perception_done(self, t, camera, frame_stamp):
        self.calls.append(("perception_done", t, camera))

    def mode(self, t, mode):
        self.calls.append(("mode", t, mode))

    def event(self, t, name):
        self.calls.append(("event", t, name))

    def meta(self, t, meta):
        self.calls.append(("meta", t, tuple(sorted(meta))))

    def close(self):
        self.calls.append(("close", None, None))


def test_a_tick_hands_its_events_to_the_recorder_in_the_order_replay_reads_them():
    # replay parity rests on this order (online/control.py): notes and the mode switch first, then the
    # frames, the applied perception results, per arm the robot state and the human input, the trial
    # requests, the commands
    from assistdlo.online.trial import TrialEvents

    params = load_params(overrides=OVERRIDES)
    robot = SimRobot(params, cameras=("left", "right"), seed=1)
    rec = _CallLog()
    runner = Runner(robot, params, "pt", core=make_core(params, "pt"), recorder=rec,
                    trial=TrialEvents({"rope": "Blue"}))

    def script(r, t, _cmds):
        if abs(t - 0.2) < 1e-9:
            r.note("reset_rope")
            r.set_mode("va")
            r.trial.request("failure")

    runner.on_tick = script
    runner.run(0.4, handle_signals=False)
    calls = rec.calls
    assert calls[:3] == [("mode", 0.0, "pt"), ("meta", 0.0, ("rope",)), ("event", 0.0, "start")]
    assert calls[-1] == ("close", None, None)
    tick = [c for c in calls if c[1] is not None and abs(c[1] - 0.21) < 2e-9]  # the tick after the requests
    kinds = [c[0] for c in tick]
    assert tick[:2] == [("event", pytest.approx(0.21 - 1e-9), "reset_rope"), ("mode", 0.21, "va")]
    arms = [(c[0], c[2]) for c in tick if c[0] in ("robot", "human")]
    assert arms == [("robot", "left"), ("human", "left"), ("robot", "right"), ("human", "right")]
    assert kinds[-3:] == ["event", "command", "command"] and tick[-3][2] == "failure"
    # every tick: notes (1 ns early), mode, frames, results, states and inputs, trial events, commands
    rank = {"mode": 1, "frame": 2, "perception_done": 3, "robot": 4, "human": 4, "command": 6}
    ticks: dict[float, list[int]] = {}
    for kind, t, _ in calls[3:-1]:
        tick_t = round(t, 6)
        ticks.setdefault(tick_t, []).append((0 if t < tick_t else 5) if kind == "event" else rank[kind])
    assert len(ticks) == 40 and {2, 3} <= {r for rs in ticks.values() for r in rs}  # frames and results seen
    for tick_t, ranks in ticks.items():
        assert ranks == sorted(ranks), (tick_t, ranks)


def test_a_session_that_perceives_no_camera_records_its_frames_and_flags_every_command():
    # the in-silico study's PT and VA trials: nothing reads the rope, so perception is not run
    params = load_params(overrides=OVERRIDES)
    robot = SimRobot(params, cameras=("left", "right"), seed=2)
    segs = prompted_segmenters(robot.reference_prompts(), params)
    sent = []
    runner = Runner(robot, params, "pt", core=make_core(params, "pt", segmenters=segs), perceive=(),
                    on_tick=lambda r, t, cmds: sent.extend(cmds.values()))
    stats = runner.run(0.5, handle_signals=False)
    assert sum(stats.frames.values()) >= 2 * 5  # 10 Hz x 2 cameras x 0.5 s, every one received
    assert not any(stats.perceived.values()) and not any(stats.dropped.values())
    assert sent and all("rope_stale" in c.flags for c in sent)


def test_perceive_names_only_cameras_with_a_pipeline():
    params = load_params(overrides=OVERRIDES)
    robot = SimRobot(params, cameras=("left", "right"), seed=2)
    with pytest.raises(InputError, match=r"perceive names cameras without a pipeline: \['top'\]"):
        Runner(robot, params, "pt", core=make_core(params, "pt"), perceive=("left", "top"))
    robot.close()
