"""The online layer's parameter sections: [online], [live], [recording], [ros], [teleop]."""

from __future__ import annotations

import dataclasses
import json

import pytest

from assistdlo.errors import ConfigError
from assistdlo.online.params import (
    MOVED,
    LiveParams,
    OnlineParams,
    RecordingParams,
    RosParams,
    TeleopParams,
)
from assistdlo.params import Params, load_params

SECTIONS = {"online": OnlineParams, "live": LiveParams, "recording": RecordingParams, "ros": RosParams,
            "teleop": TeleopParams}

# What each moved field was in [online] before the split (default, unit, source, valid range): the
# split must keep them (OnlineParams in assistdlo/params.py at 48140a7, before the split).
BEFORE = {
    "foxglove_host": ("127.0.0.1", "-", "ours", {}),
    "foxglove_port": (8765, "-", "ours", {"ge": 0, "le": 65535}),
    "live_pose_rate_hz": (30.0, "Hz", "ours", {"gt": 0}),
    "session_dir": ("sessions", "-", "ours", {}),
    "session_format": ("mcap", "-", "ours", {}),
    "record_flush_s": (0.5, "s", "ours", {"gt": 0, "le": 60}),
    "ros_frame_wait_s": (0.5, "s", "ours", {"ge": 0}),
    "ros_wait_for_input_s": (10.0, "s", "ours", {"ge": 0}),
    "ros_master_timeout_s": (3.0, "s", "ours", {"gt": 0}),
    "teleop_cmd_vel_topic": ("/cmd_vel", "-", "ours", {}),
    "teleop_speed_scale": (1.0, "-", "ours", {"gt": 0}),
    "teleop_twist_timeout_s": (0.25, "s", "ours", {"gt": 0}),
    "teleop_joy_speed_m_per_s": (0.1, "m/s", "ours", {"gt": 0}),
    "teleop_yaw_rate_rad_s": (0.5, "rad/s", "ours", {"gt": 0}),
    "teleop_hover_m": (0.05, "m", "ours", {"ge": 0}),
    "teleop_joy_axis_x": (1, "-", "ours", {"ge": 0}),
    "teleop_joy_axis_y": (0, "-", "ours", {"ge": 0}),
    "teleop_joy_axis_z": (3, "-", "ours", {"ge": 0}),
    "teleop_joy_axis_yaw": (2, "-", "ours", {"ge": 0}),
    "teleop_joy_button_gripper": (0, "-", "ours", {"ge": 0}),
    "teleop_joy_button_arm": (1, "-", "ours", {"ge": 0}),
    "teleop_joy_button_mode": (3, "-", "ours", {"ge": 0}),
    "teleop_joy_button_deadman": (4, "-", "ours", {"ge": 0}),
    "teleop_deadman_rate_hz": (10.0, "Hz", "ours", {"gt": 0}),
    "teleop_keyboard_speed_m_per_s": (0.05, "m/s", "ours", {"gt": 0}),
}


def test_every_moved_field_keeps_its_default_unit_source_and_range():
    assert {old for (_, old) in MOVED} == set(BEFORE)
    for (old_section, old), (section, name) in MOVED.items():
        assert old_section == "online" and old not in {f.name for f in dataclasses.fields(OnlineParams)}
        fld = {f.name: f for f in dataclasses.fields(SECTIONS[section])}[name]
        default, unit, source, bounds = BEFORE[old]
        assert (fld.default, fld.metadata["unit"], fld.metadata["source"]) == (default, unit, source), old
        assert fld.metadata.get("range", {}) == bounds, old
        assert getattr(getattr(Params(), section), name) == default


@pytest.mark.parametrize(("old", "new"), sorted((old, new) for (_, old), new in MOVED.items()))
def test_an_old_file_setting_a_moved_field_in_online_names_its_new_place(tmp_path, old, new):
    default = BEFORE[old][0]
    path = tmp_path / "old.toml"
    path.write_text(f"[online]\n{old} = {json.dumps(default)}\n")
    section, name = new
    with pytest.raises(ConfigError, match=rf"old\.toml: \[online\] {old} has moved to \[{section}\] {name}$"):
        load_params(path)


def test_the_new_sections_load_from_toml_and_are_checked(tmp_path):
    path = tmp_path / "new.toml"
    path.write_text('[live]\nport = 0\n[recording]\nflush_s = 0.1\n[ros]\nwait_for_input_s = 0.0\n'
                    '[teleop]\nspeed_scale = 2.0\n[online]\nsim_width_px = 160\n')
    p = load_params(path)
    assert (p.live.port, p.recording.flush_s, p.ros.wait_for_input_s, p.teleop.speed_scale,
            p.online.sim_width_px) == (0, 0.1, 0.0, 2.0, 160)
    with pytest.raises(ConfigError, match=r"\[live\] port must be in \[0, 65535\], got 70000"):
        load_params(overrides={"live": {"port": 70000}})
    with pytest.raises(ConfigError, match=r"\[recording\] session_format must be 'mcap' or 'bag', got 'db3'"):
        load_params(overrides={"recording": {"session_format": "db3"}})


def test_assistdlo_params_lists_the_online_sections(capsys):
    from assistdlo.cli import main

    assert main(["params", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    listed = {(r["section"], r["name"]) for r in rows}
    for section, cls in SECTIONS.items():
        assert {(section, f.name) for f in dataclasses.fields(cls)} <= listed
    assert ("teleop", "speed_scale") in listed and ("online", "teleop_speed_scale") not in listed
