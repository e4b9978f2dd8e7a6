"""`assistdlo prompts`: prompts for a user's own bag reproduce the recorder's own prompts."""

from __future__ import annotations

import json
import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from assistdlo.cli import main
from assistdlo.replay.run import replay_trial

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


def test_a_prompt_on_the_background_is_warned_loudly(tmp_path, capsys):
    # (0, 0) is table, not rope: its colour model takes ~97 % of the frame for rope
    out = tmp_path / "bg.prompts.json"
    assert main(["prompts", str(BAG), "--camera", "left", "--at", "0", "--point", "0,0",
                 "--out", str(out)]) == 0
    cap = capsys.readouterr()
    assert re.search(r"WARNING: implausible rope mask \(mask covers 9\d% of the image \(> 20%\)\)", cap.err)
    assert "WARNING: implausible rope mask" in cap.out and out.exists()
    # the recorder's own prompts give a plausible mask: no warning
    ref = {e["camera"]: e for e in json.loads((SAMPLES / "sample_trial.prompts.json").read_text())}
    args = [a for u, v in ref["left"]["points"] for a in ("--point", f"{u},{v}")]
    assert main(["prompts", str(BAG), "--camera", "left", "--at", "0", *args,
                 "--out", str(tmp_path / "ok.json")]) == 0
    assert "WARNING" not in capsys.readouterr().err


def test_prompts_off_their_mask_are_an_error():
    from assistdlo.commands.prompts import check_mask
    from assistdlo.errors import InputError
    from assistdlo.params import load_params

    mask = np.zeros((120, 160), bool)
    mask[58:63, 20:140] = True  # a straight rope 120 px long, 5 px wide
    P = load_params()
    assert check_mask(mask, np.array([[30.0, 60.0], [100.0, 61.0]]), P.perception) == []
    assert check_mask(mask, np.array([[30.0, 60.0], [100.0, 10.0]]), P.perception) == ["1 of 2 prompt(s) outside the mask"]
    with pytest.raises(InputError, match=r"none of the 2 --point pixels lies on the rope mask .*"
                       r"2 of 2 prompt\(s\) outside the mask\): put the points on the rope"):
        check_mask(mask, np.array([[5.0, 5.0], [150.0, 100.0]]), P.perception)
    with pytest.raises(InputError, match=r"none of the 1 --point pixels .*\(0 pixels; empty mask"):
        check_mask(np.zeros((50, 50), bool), np.array([[5.0, 5.0]]), P.perception)
