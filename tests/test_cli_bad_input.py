"""Bad input to the command-line tools: exit status 2 and one line naming the argument or file,
the value received and what is valid; nothing half-written is left behind."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from assistdlo.analysis.cli import main as stats_main
from assistdlo.analysis.schema import TrialLogError, validate_trials
from assistdlo.cli import main
from assistdlo.commands.common import check_seed
from assistdlo.errors import BackendUnavailable, InputError
from assistdlo.replay.batch import find_trials
from tests.conftest import free_port, require_or_skip

ROOT = Path(__file__).resolve().parents[1]
HEADER = "participant,expertise,mode,rope,order,success,completion_time_s,safety_stops\n"


def one_line_error(capsys, argv: list[str], *needles: str, entry=main) -> str:
    """Run ``argv``; it must exit 2 with exactly one stderr line containing every needle."""
    assert entry(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    for needle in needles:
        assert needle in err, (needle, err)
    return err


def rope_image(path: Path) -> None:
    """A small orange rope on a grey table (enough for ``perceive`` to trace)."""
    img = np.full((120, 160, 3), 140, np.uint8)
    cv2.polylines(img, [np.array([[10, 60], [80, 40], [150, 70]], np.int32)], False, (25, 120, 240), 8)
    cv2.imwrite(str(path), img)


# --------------------------------------------------------------------------- seeds
@pytest.mark.parametrize("bad", [-1, -12345, True, 2.5])
def test_check_seed_rejects_what_numpy_would(bad):
    with pytest.raises(InputError, match=rf"--seed must be a non-negative integer \(0, 1, 2, \.\.\.\), "
                       rf"got {bad!r}"):
        check_seed(bad)
    assert check_seed(0) == 0 and check_seed(7) == 7


def test_sim_record_negative_seed(capsys, tmp_path):
    out = tmp_path / "t.bag"
    one_line_error(capsys, ["sim", "record", "--out", str(out), "--seed", "-1"],
                   "--seed must be a non-negative integer", "got -1")
    assert list(tmp_path.iterdir()) == []


def test_online_negative_seed(capsys):
    one_line_error(capsys, ["online", "--sim", "--seed", "-3", "--duration", "1"],
                   "--seed must be a non-negative integer", "got -3")


@pytest.mark.parametrize("duration", ["inf", "nan", "0", "-2"])
def test_online_duration_must_be_finite_and_positive(capsys, tmp_path, monkeypatch, duration):
    monkeypatch.chdir(tmp_path)  # nothing may be recorded either
    one_line_error(capsys, ["online", "--sim", "--clock", "sim", "--duration", duration],
                   "--duration must be a finite number of seconds > 0", f"got {float(duration)!r}")
    assert list(tmp_path.iterdir()) == []


def test_online_unwritable_session_folder_is_one_line(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "p.toml").write_text('[recording]\nsession_dir = "/proc/nope"\n[online]\nsim_width_px = 160\n'
                                     "sim_height_px = 90\n")
    one_line_error(capsys, ["online", "--sim", "--clock", "sim", "--duration", "0.3", "--params", "p.toml"],
                   "cannot create its folder '/proc/nope'")


# --------------------------------------------------------------------------- sim record
def test_sim_record_failure_leaves_no_prompts(capsys, tmp_path):
    out = tmp_path / "x.bag"
    out.mkdir()  # the log cannot be written over a folder
    one_line_error(capsys, ["sim", "record", "--out", str(out), "--duration", "0.6"],
                   f"cannot write file {str(out)!r}: it is an existing folder")
    assert [p.name for p in tmp_path.iterdir()] == ["x.bag"]  # no x.prompt_*.png, x.prompts.json
    assert list(out.iterdir()) == []


def test_sim_record_commits_log_and_prompts(capsys, tmp_path):
    out = tmp_path / "t.bag"
    assert main(["sim", "record", "--out", str(out), "--duration", "0.6"]) == 0
    assert f"prompts {tmp_path / 't.prompts.json'}" in capsys.readouterr().out
    names = sorted(p.name for p in tmp_path.iterdir())  # no staging folder left
    assert names == ["t.bag", "t.prompt_left.png", "t.prompt_right.png", "t.prompts.json"]
    entries = json.loads((tmp_path / "t.prompts.json").read_text())
    assert [e["image"] for e in entries] == ["t.prompt_left.png", "t.prompt_right.png"]


# --------------------------------------------------------------------------- perceive
def test_perceive_overlay_failure_writes_no_json(capsys, tmp_path):
    img, js, over = tmp_path / "rope.png", tmp_path / "out.json", tmp_path / "over.png"
    rope_image(img)
    over.mkdir()  # the overlay cannot be written
    one_line_error(capsys, ["perceive", str(img), "--json", str(js), "--overlay", str(over)],
                   f"cannot write file {str(over)!r}: it is an existing folder")
    assert not js.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["over.png", "rope.png"]  # no temp files


def test_perceive_writes_json_and_overlay(tmp_path):
    img, js, over = tmp_path / "rope.png", tmp_path / "out.json", tmp_path / "over.png"
    rope_image(img)
    assert main(["perceive", str(img), "--json", str(js), "--overlay", str(over)]) == 0
    assert json.loads(js.read_text())["image_size"] == [160, 120]
    assert cv2.imread(str(over)).shape == (120, 160, 3)


@pytest.mark.parametrize("scale", ["0", "-0.001", "nan"])
def test_perceive_rejects_a_non_positive_depth_scale(capsys, tmp_path, scale):
    img, depth = tmp_path / "rope.png", tmp_path / "d.png"
    rope_image(img)
    cv2.imwrite(str(depth), np.full((120, 160), 400, np.uint16))
    one_line_error(capsys, ["perceive", str(img), "--depth", str(depth), "--intrinsics", "100,100,80,60",
                            "--depth-scale", scale, "--json", str(tmp_path / "o.json")],
                   "--depth-scale must be a finite number > 0 metres per depth unit",
                   f"got {float(scale)!r}")
    assert not (tmp_path / "o.json").exists()


# --------------------------------------------------------------------------- calibrate
def test_calibrate_plot_format_is_checked_first(capsys, tmp_path):
    plot = tmp_path / "p.xyz"
    one_line_error(capsys, ["calibrate", "--predict", "--rope", "Blue", "--free-length", "0.4",
                            "--plot", str(plot)],
                   f"--plot {str(plot)!r}: matplotlib cannot write 'xyz' files; valid extensions are",
                   "'pdf'", "'png'", "'svg'")
    assert capsys.readouterr().out == "" and list(tmp_path.iterdir()) == []


def test_calibrate_plot_upper_case_extension(tmp_path, capsys):
    plot = tmp_path / "p.PDF"
    assert main(["calibrate", "--predict", "--rope", "Blue", "--free-length", "0.4", "--plot", str(plot)]) == 0
    assert plot.read_bytes()[:4] == b"%PDF"


@pytest.mark.parametrize(("argv", "needle"), [
    (["--rope", "Blue", "--free-length", "4"],
     "--free-length 4.0 m exceeds the rope length 3.91 m of rope 'Blue'"),
    (["--ei", "0.02", "--length", "1", "--mass", "0.1", "--free-length", "1.5"],
     "--free-length 1.5 m exceeds the rope length 1.0 m"),
])
def test_calibrate_predict_free_length_beyond_the_rope(capsys, argv, needle):
    one_line_error(capsys, ["calibrate", "--predict", *argv], needle)


# --------------------------------------------------------------------------- assistdlo-stats
def test_stats_header_only_trials(capsys, tmp_path):
    f = tmp_path / "trials.csv"
    f.write_text(HEADER)
    one_line_error(capsys, ["--trials", str(f), "--out", str(tmp_path / "out")],
                   f"{f}: has no trials", "zero rows", entry=stats_main)
    assert not (tmp_path / "out").exists()


def test_validate_trials_empty_frame():
    import pandas as pd

    with pytest.raises(TrialLogError, match=r"^my\.csv: has no trials: the table has its columns but zero rows"):
        validate_trials(pd.DataFrame(columns=HEADER.strip().split(",")), source="my.csv")


# --------------------------------------------------------------------------- replay
def test_replay_missing_path(capsys, tmp_path):
    missing = tmp_path / "nofile.bag"
    one_line_error(capsys, ["replay", str(missing), "--out", str(tmp_path / "out")],
                   f"trial path {str(missing)!r} does not exist")
    with pytest.raises(InputError, match="does not exist"):
        find_trials([ROOT / "data" / "samples" / "sample_trial.bag", missing])


def test_replay_empty_glob_and_folder_keep_their_message(tmp_path):
    with pytest.raises(InputError, match=r"no trials \(\.bag, \.mcap or ROS 2 bag folders\) found"):
        find_trials(str(tmp_path / "*.bag"))
    with pytest.raises(InputError, match=r"no trials \(\.bag, \.mcap or ROS 2 bag folders\) found"):
        find_trials(tmp_path)


# --------------------------------------------------------------------------- online --ros
def test_check_master_fails_fast_on_a_silent_listener():
    require_or_skip("rospy", "ASSISTDLO_REQUIRE_ROS", "the ROS 1 backend")
    from assistdlo.online.ros1 import check_master

    with socket.socket() as s:  # accepts connections but never answers
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        uri = f"http://127.0.0.1:{s.getsockname()[1]}/"
        with pytest.raises(BackendUnavailable, match=rf"no ROS master answers at ROS_MASTER_URI={uri} "
                           r"within 0\.2 s .*start one with `roscore`"):
            check_master(0.2, uri)


def test_online_ros_without_master_exits_with_the_uri():
    require_or_skip("rospy", "ASSISTDLO_REQUIRE_ROS", "the ROS 1 backend")
    uri = f"http://127.0.0.1:{free_port()}"
    env = dict(os.environ, ROS_MASTER_URI=uri)
    t0 = time.monotonic()
    # without the master check rospy.init_node waits forever: the timeout would fire
    proc = subprocess.run([sys.executable, "-m", "assistdlo.cli", "online", "--ros", "--duration", "1"],
                          capture_output=True, text=True, timeout=60, env=env, cwd=ROOT)
    assert proc.returncode == 2, (time.monotonic() - t0, proc.stderr)
    assert f"no ROS master answers at ROS_MASTER_URI={uri}" in proc.stderr
    assert "`roscore`" in proc.stderr and proc.stderr.count("\n") == 1


# --------------------------------------------------------------------------- session prompts
def _prompts() -> dict:
    rgb = np.zeros((24, 32, 3), np.uint8)
    rgb[10:14] = (30, 80, 200)
    return {"left": (rgb, np.array([[4.0, 12.0], [20.0, 12.0]])), "right": (rgb, np.array([[8.0, 11.5]]))}


def test_session_recorder_writes_prompts_at_start(tmp_path):
    # issue 16: a killed session keeps its prompts beside the recoverable .partial log
    from assistdlo.online.record import SessionRecorder

    log = tmp_path / "s.mcap"
    rec = SessionRecorder(log, prompts=_prompts())
    rec.event(0.5, "start")
    assert rec.prompts_path == tmp_path / "s.prompts.json" and rec.prompts_path.exists()
    assert not log.exists()  # the log is still s.mcap.partial
    rec.close()
    assert log.is_file()
    entries = json.loads(rec.prompts_path.read_text())
    assert [(e["camera"], e["image"]) for e in entries] == [("left", "s.prompt_left.png"),
                                                             ("right", "s.prompt_right.png")]
    assert cv2.imread(str(tmp_path / "s.prompt_left.png")).shape == (24, 32, 3)


def test_failed_session_recording_leaves_no_prompts(tmp_path):
    from assistdlo.online.record import SessionRecorder

    log = tmp_path / "s.mcap"
    log.mkdir()  # the log cannot be written
    with pytest.raises(InputError, match=f"cannot write file {str(log)!r}: it is an existing folder"):
        SessionRecorder(log, prompts=_prompts())
    rec = SessionRecorder(tmp_path / "t.mcap", prompts=_prompts())
    rec.abort(RuntimeError("session failed"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.mcap"]


def test_write_prompts_is_all_or_nothing(tmp_path):
    from assistdlo.online.record import write_prompts

    (tmp_path / "s.prompts.json").mkdir()  # the list of prompts cannot be written
    with pytest.raises(InputError, match=r"cannot write file '.*s\.prompts\.json': it is an existing folder"):
        write_prompts(tmp_path / "s.mcap", _prompts())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.prompts.json"]  # no PNGs left


def test_prompt_points_that_are_not_pixels_are_an_input_error(tmp_path):
    import cv2

    from assistdlo.online.record import read_prompts
    from assistdlo.perception.segment import ColourModelSegmenter

    cv2.imwrite(str(tmp_path / "ref.png"), np.zeros((8, 8, 3), np.uint8))
    f = tmp_path / "p.json"
    f.write_text(json.dumps([{"camera": "left", "image": "ref.png", "points": [["x", 1]]}]))
    with pytest.raises(InputError, match=r"p\.json: entry 0 'points' must be \[\[u, v\], \.\.\.\]"):
        read_prompts(f)
    with pytest.raises(InputError, match=r"p\.json: entry 0 'points' must be \[\[u, v\], \.\.\.\]"):
        ColourModelSegmenter.from_prompt_file(f)


@pytest.mark.parametrize(("argv", "needle"), [
    (["sim", "record", "--out", "x.bag", "--duration", "-1"], "--duration must be a finite number of seconds > 0"),
    (["calibrate", "--length", "1", "--mass", "0.1", "--free-length", "-0.5", "--projection", "0.3"],
     "--free-length must be a finite number > 0 m, got -0.5"),
    (["calibrate", "--length", "1", "--mass", "0.1", "--free-length", "0.5", "--projection", "0.3",
      "--tol-mass", "-1"], "--tol-mass must be a finite number >= 0, got -1.0"),
])
def test_errors_name_the_command_line_flag(capsys, tmp_path, monkeypatch, argv, needle):
    monkeypatch.chdir(tmp_path)
    one_line_error(capsys, argv, needle)
    assert list(tmp_path.iterdir()) == []
