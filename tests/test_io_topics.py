"""Topic map: TOML file equals the defaults; overrides; clear errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from assistdlo.errors import ConfigError
from assistdlo.io.topics import default_topic_map, load_topic_map

DATA = Path(__file__).resolve().parents[1] / "data" / "topics.toml"


def test_bundled_toml_equals_defaults():
    assert load_topic_map(DATA) == default_topic_map()


def test_defaults_follow_contract():
    tm = default_topic_map()
    assert tm.cameras["left"].depth == "/left_camera/aligned_depth_to_color/image_raw"
    assert tm.cameras["right"].frame == "right_camera_color_optical_frame"
    assert tm.arms["left"].human_pose == "/vr/left/pose"
    assert tm.arms["right"].gripper_state == "/franka_right/gripper_closed"
    assert tm.perception_done == "/assistdlo/perception_done"


def test_partial_override_keeps_the_rest(tmp_path):
    p = tmp_path / "t.toml"
    p.write_text('tf = "/tf2"\n[cameras.left]\ncolor = "/cam_l/rgb"\n')
    tm = load_topic_map(p)
    assert tm.tf == "/tf2"
    assert tm.cameras["left"].color == "/cam_l/rgb"
    assert tm.cameras["left"].depth == default_topic_map().cameras["left"].depth


@pytest.mark.parametrize("text,match", [
    ('bogus = "/x"\n', r"unknown key 'bogus'; valid keys are 'cameras'"),
    ('[cameras.left]\ncolour = "/x"\n', r"unknown key 'colour' in \[cameras.left\]; valid keys are 'color'"),
    ('[arms.left]\nhuman_pose = 3\n', r"\[arms.left\] human_pose must be a non-empty string, got 3"),
    ('[cameras.wrist3]\ncolor = "/x"\n', r"new \[cameras.wrist3\] must give every key; missing 'depth'"),
    ('tf = \n', r"is not valid TOML"),
])
def test_errors_name_file_key_and_valid(tmp_path, text, match):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=match):
        load_topic_map(p)


def test_missing_file():
    with pytest.raises(ConfigError, match="does not exist"):
        load_topic_map("/nonexistent/topics.toml")
