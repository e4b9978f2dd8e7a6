"""`assistdlo prompts`: prompts for a user's own bag reproduce the recorder's own prompts."""

from __future__ import annotations

import json
import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from assistdlo.cli import main
from assistdlo.io.replay import replay_trial

SAMPLES = Path(__file__).resolve().parents[1] / "data" / "samples"
BAG = SAMPLES / "sample_trial.bag"


def test_prompts_from_the_bag_equal_the_recorded_ones(tmp_path, capsys):
    ref = {e["camera"]: e for e in json.loads((SAMPLES / "sample_trial.prompts.json").read_text())}
    out = tmp_path / "mine.prompts.json"
    # the recorder prompted each camera's first frame: pick the same frames from the bag
    for cam in ("left", "right"):
        args = [a for u, v in ref[cam]["points"] for a in ("--point", f"{u},{v}")]
        assert main(["prompts", str(BAG), "--camera", cam, "--at", "0", *args, "--out", str(out)]) == 0
        mine = cv2.imread(str(tmp_path / f"mine.prompt_{cam}.png"))
        theirs = cv2.imread(str(SAMPLES / ref[cam]["image"]))
        np.testing.assert_array_equal(mine, theirs)  # the same decoded frame, pixel for pixel
        assert (tmp_path / f"mine.prompt_{cam}.overlay.png").exists()
    text = capsys.readouterr().out
    assert "camera right frame at 0.044 s (320x180)" in text and "rope pixels" in text
    doc = json.loads(out.read_text())
    assert [e["camera"] for e in doc] == ["left", "right"]  # the second call kept the first entry
    assert doc[0]["points"] == ref["left"]["points"]
    # replay with them: the same colour model, the same rope as with the recorder's prompts
    a = replay_trial(BAG, tmp_path / "a", mode="pt")
    b = replay_trial(BAG, tmp_path / "b", mode="pt", prompts=out)
    assert b["rope_points_median"] == a["rope_points_median"] > 10
    assert b["empty_observations"] == a["empty_observations"]


def test_without_points_only_the_frame_is_written(tmp_path, capsys):
    out = tmp_path / "p.prompts.json"
    assert main(["prompts", str(BAG), "--camera", "left", "--at", "1.5", "--out", str(out)]) == 0
    assert "frame at 1.500 s" in capsys.readouterr().out  # left frames every 0.1 s from 0
    assert (tmp_path / "p.prompt_left.png").exists() and not out.exists()


@pytest.mark.parametrize("argv,match", [
    (["--camera", "left", "--point", "400,10"], r"--point 400,10 outside the 320x180 frame"),
    (["--camera", "wrist"], r"--camera must be 'left', 'main' or 'right', got 'wrist'"),
    (["--camera", "left", "--at", "99"], r"--at 99.0 s is past the last frame"),
])
def test_bad_input_is_one_line(tmp_path, capsys, argv, match):
    assert main(["prompts", str(BAG), *argv, "--out", str(tmp_path / "x.json")]) == 2
    err = capsys.readouterr().err
    assert re.search(match, err) and not list(tmp_path.iterdir())


def test_a_point_that_is_not_u_v_is_a_usage_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["prompts", str(BAG), "--point", "1;2", "--out", str(tmp_path / "x.json")])
    assert e.value.code == 2 and "--point must be U,V in pixels" in capsys.readouterr().err
