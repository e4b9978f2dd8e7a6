"""Teleop input (Teleop state, keyboard, live parameters) without a simulator or a network."""

from __future__ import annotations

import os

import numpy as np
import pytest

from assistdlo.assist.live_params import LIVE, event_text, parse_event, validate
from assistdlo.errors import ConfigError, InputError
from assistdlo.online.interface import RobotState
from assistdlo.online.keyboard import KeyboardTeleop
from assistdlo.online.teleop import Teleop
from assistdlo.params import load_params
from assistdlo.types import Pose


class _Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


START = Pose(np.array([0.4, 0.2, 0.3]))


def _state(arm: str) -> RobotState:
    return RobotState(0.0, arm, START if arm == "left" else Pose(np.array([0.4, -0.2, 0.3])), False)


def _run(tp: Teleop, clock: _Clock, until: float, feed=None, dt: float = 0.01):
    """Advance the control clock in 10 ms ticks to ``until``; returns every sample."""
    out = []
    while clock.t < until - 1e-12:
        clock.t = round(clock.t + dt, 9)
        if feed is not None:
            feed(clock.t)
        out.extend(tp.samples(clock.t, _state))
    return out


@pytest.fixture
def params():
    return load_params()


def test_twist_moves_the_driven_hand_at_the_commanded_speed_for_the_timeout(params):
    clock = _Clock()
    tp = Teleop.from_params(params, clock)
    before = _run(tp, clock, 0.2)  # silent: hold at the measured pose, 90 Hz, both arms
    assert len(before) == 2 * 19  # stamps 0 .. 0.2 s at 1/90 s
    assert all(np.allclose(s.pose.position, _state(s.arm).pose.position, atol=0) for s in before)
    tp.twist([0.05, 0.0, 0.0])  # at 0.2 s; holds for teleop.twist_timeout_s (0.25 s)
    after = _run(tp, clock, 1.0)
    left = [s for s in after if s.arm == "left"]
    moved = left[-1].pose.position - START.position
    # 0.25 s at 0.05 m/s, counted in whole 1/90 s sample periods: 23 periods start before 0.45 s
    n = sum(1 for s in left if 0.2 <= s.stamp < 0.45)
    np.testing.assert_allclose(moved, [0.05 * n / 90, 0, 0], atol=1e-12)
    assert abs(moved[0] - 0.0125) <= 0.1 * 0.0125
    # the other arm holds, and the stamps are the VR clock's
    right = [s for s in after if s.arm == "right"]
    assert all(np.allclose(s.pose.position, [0.4, -0.2, 0.3]) for s in right)
    stamps = np.array([s.stamp for s in left])
    np.testing.assert_allclose(np.diff(stamps), 1 / 90, atol=1e-9)


def test_speeds_clamp_to_v_max_and_goals_outside_the_workspace_are_clamped_and_flagged(params):
    clock = _Clock()
    tp = Teleop.from_params(params, clock)
    _run(tp, clock, 0.05)
    tp.twist([5.0, -5.0, float("nan")])  # per axis to v_max = 0.2 m/s; NaN -> 0
    s = _run(tp, clock, 0.15)
    n = sum(1 for x in s if x.arm == "left")  # sample periods integrated since the twist
    v = (s[-2].pose.position - START.position) / (n / 90)
    assert abs(v[0]) <= 0.2 + 1e-9 and abs(v[1]) <= 0.2 + 1e-9 and v[2] == 0
    assert tp.goal([3.0, 0.0, -1.0]) is True and tp.counts["goals_clamped"] == 1
    _run(tp, clock, 8.0)
    hand = tp.hand("left").position
    box = params.workspace
    assert hand[0] == pytest.approx(box.x_max_m) and hand[2] >= box.table_height_m
    with pytest.raises(InputError, match="3 finite coordinates"):
        tp.goal([0.1, float("inf"), 0.0])


def test_joy_sticks_move_and_buttons_toggle_gripper_and_switch_arm(params):
    clock = _Clock()
    tp = Teleop.from_params(params, clock)
    _run(tp, clock, 0.05)
    on = params.teleop
    buttons = [0] * 8
    buttons[on.joy_button_gripper] = 1
    tp.joy([0.0] * 6, buttons)
    s = _run(tp, clock, 0.1)
    assert s[-1].arm == "right" and s[-2].arm == "left" and s[-2].gripper is True
    tp.joy([0.0] * 6, buttons)  # still held: no second toggle
    assert _run(tp, clock, 0.15)[-2].gripper is True
    arm_press = [0] * 8
    arm_press[on.joy_button_arm] = 1
    tp.joy([0.0] * 6, arm_press)
    assert tp.arm == "right"
    axes = [0.0] * 6
    axes[on.joy_axis_z] = 1.0  # right stick up: the right hand rises
    tp.joy(axes, [0] * 8)
    s = _run(tp, clock, 0.3)
    right = [x for x in s if x.arm == "right"]
    assert right[-1].pose.position[2] > 0.3 + 0.5 * on.joy_speed_m_per_s * 0.1


def test_deadman_and_emergency_stop_stop_the_samples(params):
    clock = _Clock()
    tp = Teleop.from_params(params, clock, deadman=True)
    assert _run(tp, clock, 0.3) == []  # no keep-alive: no input counts (the runner's watchdog holds)
    alive = _run(tp, clock, 1.0, feed=lambda t: tp.keep_alive() if round(t * 100) % 5 == 0 else None)
    assert len(alive) >= 2 * 50  # keep-alive at 20 Hz >= 10 Hz: flows from the second one (0.4 s)
    slow = _run(tp, clock, 2.0, feed=lambda t: tp.keep_alive() if round(t * 100) % 20 == 0 else None)
    # keep-alive at 5 Hz < 10 Hz: the arms hold once the last 20 Hz one (1.0 s) is 100 ms old
    assert slow and max(x.stamp for x in slow) <= 1.1 + 1e-9
    tp.deadman = False
    tp.emergency_stop()
    assert _run(tp, clock, 2.5) == [] and tp.stopped
    tp.twist([0.1, 0, 0])
    assert _run(tp, clock, 2.6) == []  # latched: input does not release it
    tp.release()
    assert len(_run(tp, clock, 2.7)) > 0 and not tp.stopped


def test_live_parameters_are_validated_by_the_declared_ranges(params):
    new, v = validate(params, "sa_cbf.gamma", 50)
    assert v == 50.0 and new.sa_cbf.gamma == 50.0 and params.sa_cbf.gamma == 100.0
    with pytest.raises(ConfigError, match=r"gamma must be > 0 1/s, got -1"):
        validate(params, "sa_cbf.gamma", -1)
    with pytest.raises(ConfigError, match=r"funnels must be 'all' or 'target'"):
        validate(params, "sa_cbf.funnels", "some")
    with pytest.raises(ConfigError, match=r"'mode' must be"):
        validate(params, "mode", "fast")
    with pytest.raises(ConfigError, match=r"live parameter must be"):
        validate(params, "perception.voxel_coarse_m", 0.01)
    with pytest.raises(ConfigError, match="true or false"):
        validate(params, "online.scripted_operator", 1)
    assert set(LIVE) >= {"mode", "sa_cbf.sigma_m", "sa_cbf.zeta_m", "sa_cbf.epsilon_m", "sa_lb.c",
                         "sa_cbf.engagement_radius_m", "online.scripted_operator"}
    text = event_text("sa_cbf.funnels", "target")
    assert parse_event(text) == ("sa_cbf.funnels", "target")
    assert parse_event(event_text("online.scripted_operator", False)) == ("online.scripted_operator", False)
    assert parse_event("success") is None and parse_event("param {bad") is None


def test_keyboard_keys_over_a_pty_drive_the_hand_and_call_actions(params):
    import time

    clock = _Clock()
    tp = Teleop.from_params(params, clock)
    calls = []
    master, slave = os.openpty()
    stream = os.fdopen(slave, "rb", buffering=0)
    keys = KeyboardTeleop(tp, calls.append, stream=stream, poll_s=0.02)
    assert keys.active
    keys.start()
    try:
        os.write(master, b"ig\tsme")
        deadline = time.monotonic() + 5.0
        while keys.keys < 6 and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        keys.close()
        stream.close()
        os.close(master)
    assert keys.keys == 6
    assert calls == ["start_trial", "mode", "emergency_stop"]
    assert tp.arm == "right" and tp.counts["twists"] == 1


def test_the_shipped_foxglove_layout_is_the_generated_one(params):
    import json
    from pathlib import Path

    from assistdlo.online.teleop_layout import GOAL_TOPIC, teleop_layout

    shipped = json.loads((Path(__file__).parents[1] / "data/foxglove/teleop-layout.json").read_text())
    assert shipped == json.loads(teleop_layout(params.teleop.cmd_vel_topic).to_json())
    text = json.dumps(shipped)
    assert '"topic": "/cmd_vel"' in text and GOAL_TOPIC in text and '"serviceName": "mark_success"' in text


def test_goals_and_bad_messages_from_a_client_are_bounded_and_reported(params):
    import json

    from assistdlo.online.foxglove_input import TeleopServer

    server = TeleopServer.from_params(params, port=0)
    try:
        tp = Teleop.from_params(params, _Clock())
        server.attach(None, tp)
        server.advertised(1, 5, "/teleop/goal", "geometry_msgs/msg/PointStamped", "json")
        server.message(1, 5, json.dumps({"header": {"frame_id": "world"},
                                         "point": {"x": 0.5, "y": 0.0, "z": 0.01}}).encode())
        assert tp.counts["goals"] == 1 and "goals_clamped" not in tp.counts
        server.message(1, 5, json.dumps({"header": {"frame_id": "world"},
                                         "point": {"x": 9.0, "y": 0.0, "z": 0.0}}).encode())
        assert tp.counts["goals_clamped"] == 1 and "outside the workspace" in server.statuses[-1][1]
        server.message(1, 5, json.dumps({"header": {"frame_id": "camera"}, "point": {}}).encode())
        assert "must be in frame 'world'" in server.statuses[-1][1]
        server.advertised(1, 6, "/cmd_vel", "geometry_msgs/Twist", "json")
        server.message(1, 6, b'{"linear": {"x": "fast"}}')
        assert "linear.x must be a finite number" in server.statuses[-1][1]
        server.message(1, 6, b"not json")
        assert server.received["refused"] == 3 and tp.counts.get("twists", 0) == 0
        assert server.call("mark_success") == (False, "the session has not started")
    finally:
        server.close()


def test_cli_serves_foxglove_teleop_and_refuses_keyboard_without_a_terminal(tmp_path, capsys):
    from assistdlo.cli import main

    toml = tmp_path / "p.toml"
    toml.write_text("[online]\nsim_width_px = 160\nsim_height_px = 90\n")
    rc = main(["online", "--sim", "--input", "foxglove", "--port", "0", "--clock", "sim", "--duration",
               "0.2", "--no-record", "--params", str(toml), "--no-keys"])
    out = capsys.readouterr().out
    assert rc == 0 and "Foxglove teleop: open ws://127.0.0.1:" in out and "/cmd_vel" in out
    assert "ticks: 20" in out
    rc = main(["online", "--sim", "--input", "keyboard", "--duration", "0.2", "--no-record"])
    assert rc == 2 and "--input keyboard needs a terminal" in capsys.readouterr().err
    rc = main(["online", "--sim", "--tls-cert", "c.pem", "--duration", "0.2", "--no-record"])
    assert rc == 2 and "both --tls-cert and --tls-key" in capsys.readouterr().err


def test_services_stop_reset_and_switch_mode_at_the_next_tick(params):
    from assistdlo.online.foxglove_input import TeleopServer
    from assistdlo.online.runner import Runner, make_core
    from assistdlo.online.simrobot import SimRobot
    from assistdlo.online.teleop import TeleopRobot

    sim = SimRobot(params, cameras=())
    tp = Teleop.from_params(params, sim.now)
    robot = TeleopRobot(sim, tp)
    runner = Runner(robot, params, "pt", core=make_core(params, "pt"))
    server = TeleopServer.from_params(params, port=0)
    try:
        server.attach(runner, tp)
        for k in range(5):
            out = runner.tick(k / 100)
        assert "input_stale" not in out["left"].flags  # a silent teleop holds the hand, fresh
        rope0 = sim.sim.rope_centres().copy()
        sim.sim.data.qpos[robot._rope0["qpos_index"][:3]] += 0.05  # disturb the rope's root
        assert server.call("reset_rope")[0] and server.call("emergency_stop")[0]
        buttons = [0] * 8
        buttons[params.teleop.joy_button_mode] = 1
        tp.joy([0.0] * 6, buttons)  # Y: next mode
        for k in range(5, 30):
            out = runner.tick(k / 100)
        assert runner.mode == "va" and "input_stale" in out["left"].flags and tp.stopped
        np.testing.assert_allclose(sim.sim.rope_centres(), rope0, atol=5e-3)
        notes = [n for _, n in runner.stats.notes]
        assert notes[:2] == ["reset_rope", "emergency_stop"] and '"mode"' in notes[2]
        assert ("safety_stop" in [e for _, e in runner.stats.trial_events])
        assert server.call("release_emergency_stop")[0]
        out = runner.tick(0.30)
        out = runner.tick(0.31)
        assert "input_stale" not in out["left"].flags and not tp.stopped
        assert server.call("launch")[0] is False
    finally:
        server.close()
        runner.close()


def test_a_gamepad_at_rest_does_not_cancel_the_teleop_panel(params):
    clock = _Clock()
    tp = Teleop.from_params(params, clock)
    _run(tp, clock, 0.05)
    tp.twist([0.1, 0.0, 0.0])
    tp.joy([0.0] * 6, [0] * 8)  # a Joystick panel publishing its idle sticks
    s = _run(tp, clock, 0.2)
    assert s[-2].pose.position[0] > START.position[0] + 0.01
    axes = [0.0] * 6
    axes[params.teleop.joy_axis_y] = -1.0  # stick right: the gamepad drives now
    tp.joy(axes, [0] * 8)
    tp.joy([0.0] * 6, [0] * 8)  # ... and its release stops the hand
    x = tp.hand("left").position.copy()
    _run(tp, clock, 0.4)
    np.testing.assert_allclose(tp.hand("left").position, x, atol=1e-12)
