"""Issue 16 wired into the replay: each probe case through the real replay and the CLI.

Every input is the bundled sample trial (or a seeded synthetic log) rewritten with the
one defect of the case: a byte-flipped MCAP, a cut JPEG, a camera_info of another size,
no depth topic, VR stamps all 0 or at 2^31 s, a ``.partial`` recording.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import signal
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from assistdlo.cli import main
from assistdlo.errors import BagFormatError, InputError
from assistdlo.io.audit import DataWarning
from assistdlo.io.readers import open_log
from assistdlo.io.synthetic import write_synthetic_log
from assistdlo.io.writers import open_writer
from assistdlo.params import load_params
from assistdlo.replay.batch import batch_names, find_trials, replay_batch
from assistdlo.replay.run import replay_trial

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "data" / "samples"
SAMPLE = SAMPLES / "sample_trial.bag"
PROMPTS = SAMPLES / "sample_trial.prompts.json"
VR = ("/vr/left/pose", "/vr/right/pose")


def _rewrite(src: Path, dst: Path, fn: Callable[[Any], Any]) -> Path:
    """Copy a log message by message; ``fn(message)`` returns the message to write, or None to drop it."""
    fmt = "mcap" if dst.suffix == ".mcap" else "bag"
    with open_log(src) as r, open_writer(dst, fmt) as w:
        for m in r.messages():
            msg = fn(m)
            if msg is not None:
                w.write(m.topic, m.msgtype, m.log_time_ns, msg)
    return dst


def _restamp(msg: Any, sec: int, nanosec: int = 0) -> Any:
    stamp = dataclasses.replace(msg.header.stamp, sec=sec, nanosec=nanosec)
    return dataclasses.replace(msg, header=dataclasses.replace(msg.header, stamp=stamp))


def _replay(path: Path, out: Path, **kw: Any) -> dict[str, Any]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DataWarning)
        return replay_trial(path, out, mode="sa-cbf", prompts=PROMPTS, **kw)


@pytest.fixture(scope="module")
def baseline(tmp_path_factory) -> dict[str, Any]:
    return _replay(SAMPLE, tmp_path_factory.mktemp("base"))


# ---------------------------------------------------------------------- W1 --no-verify
@pytest.mark.slow
def test_no_verify_replays_a_byte_flipped_mcap(tmp_path, capsys):
    from tests.test_reliability_logs import _flip_inside_first_chunk

    bad = tmp_path / "flipped.mcap"
    bad.write_bytes(_flip_inside_first_chunk((SAMPLES / "sample_trial.mcap").read_bytes()))
    shutil.copy(PROMPTS, tmp_path / "flipped.prompts.json")
    shutil.copy(SAMPLES / "sample_trial.prompt_left.png", tmp_path)
    shutil.copy(SAMPLES / "sample_trial.prompt_right.png", tmp_path)
    # default: one line naming the checksum and the escape hatch, no output (exit 2: an input error)
    assert main(["replay", str(bad), "--out", str(tmp_path / "a"), "--no-cache"]) == 2
    cap = capsys.readouterr()
    lines = [ln for ln in cap.err.splitlines() if "CRC" in ln]
    assert len(lines) == 1 and "--no-verify" in lines[0] and "Traceback" not in cap.err
    assert not list((tmp_path / "a").glob("*.mcap")) if (tmp_path / "a").exists() else True
    with pytest.raises(BagFormatError, match=r"checksum \(CRC\) mismatch"):
        _replay(bad, tmp_path / "b")
    # --no-verify: the damaged file is read (the flip sits in image data, zstd still decodes it)
    assert main(["replay", str(bad), "--out", str(tmp_path / "c"), "--no-cache", "--no-verify"]) == 0
    assert (tmp_path / "c" / "flipped.sa-cbf.summary.json").exists()
    assert _replay(bad, tmp_path / "d", verify=False)["messages_read"] > 0


# ---------------------------------------------------------------------- W2 corrupt frames
def _cut_one_jpeg(tmp_path: Path) -> tuple[Path, str]:
    topic = "/left_camera/color/image_raw/compressed"
    seen = {"n": 0}

    def cut(m: Any) -> Any:
        if m.topic == topic:
            seen["n"] += 1
            if seen["n"] == 10:  # the 10th left colour frame: its JPEG cut at 2/3
                data = bytes(m.msg.data)
                import numpy as np

                return dataclasses.replace(m.msg, data=np.frombuffer(data[: len(data) * 2 // 3], np.uint8))
        return m.msg

    return _rewrite(SAMPLE, tmp_path / "cut.bag", cut), topic


@pytest.mark.slow
def test_corrupt_jpeg_is_counted_skipped_and_strict_fails(tmp_path, baseline, capsys):
    bag, topic = _cut_one_jpeg(tmp_path)
    with pytest.warns(DataWarning, match=r"could not be decoded.*frame skipped"):
        s = replay_trial(bag, tmp_path / "out", mode="sa-cbf", prompts=PROMPTS)
    assert s["frames_corrupt"] == 1 and s["frames_corrupt_by_topic"] == {topic: 1}
    assert s["frames_processed"]["left"] == baseline["frames_processed"]["left"] - 1
    assert any("1 corrupt image message(s) skipped" in w for w in s["warnings"])
    # the perception workers count the same frame, with the same outputs
    s2 = _replay(bag, tmp_path / "pool", perception_workers=2)
    assert (s2["frames_corrupt"], s2["frames_processed"]) == (1, s["frames_processed"])
    assert (tmp_path / "pool" / "cut.mcap").read_bytes() == (tmp_path / "out" / "cut.mcap").read_bytes()
    # a perception-cache hit reads no image, yet its summary says the same (the entry keeps the audit)
    for run in ("miss", "hit"):
        _replay(bag, tmp_path / run, cache="use", cache_folder=tmp_path / "cache")
    assert (tmp_path / "hit" / "cut.summary.json").read_bytes() == \
        (tmp_path / "miss" / "cut.summary.json").read_bytes() == (tmp_path / "out" / "cut.summary.json").read_bytes()
    assert json.loads((tmp_path / "hit" / "cut.timing.json").read_text())["perception_cache"]["state"] == "hit"
    # --strict: an error naming the topic
    rc = main(["replay", str(bag), "--out", str(tmp_path / "strict"), "--prompts", str(PROMPTS),
               "--no-cache", "--strict"])
    cap = capsys.readouterr()
    assert rc == 2 and topic in cap.err and "--strict" in cap.err and "Traceback" not in cap.err


# ---------------------------------------------------------------------- W3 camera_info size
def test_camera_info_of_another_size_is_an_error_naming_the_topic(tmp_path, capsys):
    src = tmp_path / "src.bag"
    write_synthetic_log(src, "bag", seconds=0.3, width=640, height=360)
    info = "/left_camera/color/camera_info"

    def halve(m: Any) -> Any:
        return dataclasses.replace(m.msg, width=320, height=180) if m.topic == info else m.msg

    bag = _rewrite(src, tmp_path / "half_info.bag", halve)
    with pytest.raises(BagFormatError, match=r"half_info\.bag: camera_info topic '/left_camera/color/"
                       r"camera_info' is 320x180 but the images on '/left_camera/color/image_raw' are 640x360"):
        replay_trial(bag, tmp_path / "out", mode="pt")
    assert main(["replay", str(bag), "--out", str(tmp_path / "cli"), "--no-cache"]) == 2
    cap = capsys.readouterr()
    assert f"camera_info topic {info!r} is 320x180" in cap.err and "Traceback" not in cap.err
    # the perception-worker path checks it too
    with pytest.raises(BagFormatError, match=r"is 320x180 but the images"):
        replay_trial(bag, tmp_path / "pool", mode="pt", perception_workers=2)


# ---------------------------------------------------------------------- W4 missing streams
@pytest.mark.slow
def test_no_depth_topic_warns_that_every_observation_is_empty_and_strict_fails(tmp_path, capsys):
    bag = _rewrite(SAMPLE, tmp_path / "nodepth.bag", lambda m: None if "depth" in m.topic else m.msg)
    rc = main(["replay", str(bag), "--out", str(tmp_path / "out"), "--prompts", str(PROMPTS), "--no-cache"])
    cap = capsys.readouterr()
    assert rc == 0
    assert "every observation of this camera is empty" in cap.err
    s = json.loads((tmp_path / "out" / "nodepth.sa-cbf.summary.json").read_text())
    assert s["empty_observations"] == s["observations"] == 81  # the 81 of 81
    assert {(d["role"], d["problem"]) for d in s["streams_missing"]} == {
        ("left depth", "missing"), ("right depth", "missing")}
    assert any("all 81 observations were empty" in w for w in s["warnings"])
    rc = main(["replay", str(bag), "--out", str(tmp_path / "strict"), "--prompts", str(PROMPTS),
               "--no-cache", "--strict"])
    cap = capsys.readouterr()
    assert rc == 2 and "expected left depth stream" in cap.err and "(--strict)" in cap.err


# ---------------------------------------------------------------------- W5 stamps
@pytest.mark.slow
@pytest.mark.parametrize("sec", [0, 2**31 - 1])  # 2^31 s: the largest ROS int32 second
def test_unusable_vr_stamps_fall_back_to_receive_time(tmp_path, baseline, capsys, sec):
    bag = _rewrite(SAMPLE, tmp_path / "stamps.bag",
                   lambda m: _restamp(m.msg, sec) if m.topic in VR else m.msg)
    with pytest.warns(DataWarning, match=r"topic '/vr/left/pose': 361 (zero|out-of-range) header stamps "
                      r"of 361; the receive time was used for 361"):
        s = replay_trial(bag, tmp_path / "out", mode="sa-cbf", prompts=PROMPTS)
    kind = "zero" if sec == 0 else "out_of_range"
    for topic in VR:
        assert s["stamps"][topic][kind] == s["stamps"][topic]["fallback"] == 361
    # the sample's header stamps are its receive times: the fallback replays exactly as the original
    for k in ("time_engaged_s", "qp_corrections", "min_barrier_h_m", "barrier"):
        assert s[k] == baseline[k], k
    assert s["time_engaged_s"]["left"] > 0  # 2^31 s: the left arm was never assisted before
    rc = main(["replay", str(bag), "--out", str(tmp_path / "strict"), "--prompts", str(PROMPTS),
               "--no-cache", "--strict"])
    assert rc == 2 and "header stamps" in capsys.readouterr().err


# ---------------------------------------------------------------------- W6 barrier accounting
def test_barrier_accounting_of_the_sample_reports_the_fallback_violations(baseline, tmp_path, capsys):
    b = baseline["barrier"]
    lv = b["last_valid"]["by_cause"]
    # docs/reliability.md: 166 rope_lost commands below tolerance for 1.84 s down to -14.3 mm;
    # 2 qp_clamped at -3.3 mm
    assert lv["rope_lost"]["n_below"] == 166
    assert lv["rope_lost"]["time_below_s"] == pytest.approx(1.84, abs=0.005)
    assert lv["rope_lost"]["min_h_m"] == pytest.approx(-0.0143, abs=5e-5)
    assert lv["qp_clamped"]["n_below"] == 2
    assert lv["qp_clamped"]["min_h_m"] == pytest.approx(-0.0033, abs=5e-5)
    assert b["step"]["by_cause"]["engaged"]["n_below"] == 0  # the QP's own commands hold
    assert main(["replay", str(SAMPLE), "--out", str(tmp_path), "--no-cache"]) == 0
    out = capsys.readouterr().out
    assert "barrier: 168 of " in out and "rope_lost 166 (1.84 s, min -14.3 mm)" in out
    assert "qp_clamped 2 (0.02 s, min -3.3 mm)" in out


# ---------------------------------------------------------------------- W7 .partial
def test_replaying_a_partial_recording_finds_its_prompts(tmp_path):
    src = tmp_path / "S.mcap.partial"
    shutil.copy(SAMPLES / "sample_trial.mcap", src)
    prompts = json.loads(PROMPTS.read_text())
    (tmp_path / "S.prompts.json").write_text(json.dumps(prompts))
    for side in ("left", "right"):
        shutil.copy(SAMPLES / f"sample_trial.prompt_{side}.png", tmp_path)
    from assistdlo.replay.run import default_prompts, trial_name

    assert trial_name(src) == "S" and default_prompts(src) == tmp_path / "S.prompts.json"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DataWarning)
        s = replay_trial(src, tmp_path / "out", mode="pt")
    assert s["trial"] == "S" and (tmp_path / "out" / "S.mcap").exists()
    assert s["rope_points_median"] > 0  # prompted: the rope was found


# ---------------------------------------------------------------------- --start/--end
def test_start_or_end_past_the_log_and_override_warning(tmp_path, capsys):
    log = tmp_path / "t.bag"
    write_synthetic_log(log, "bag", seconds=0.6)
    with pytest.raises(InputError, match=r"--end 5 s is past the log's end \(the log is 0\.[0-9]+ s long"):
        replay_trial(log, tmp_path / "o", mode="pt",
                     outcome={"start_s": 0.1, "end_s": 5.0, "outcome": "success", "source": "command line"})
    assert main(["replay", str(log), "--out", str(tmp_path / "c"), "--start", "9"]) == 2
    assert "--start 9 s is past the log's end" in capsys.readouterr().err
    assert main(["replay", str(log), "--out", str(tmp_path / "c"), "--start", "0.2", "--end", "0.2",
                 "--outcome", "success"]) == 2
    assert "--outcome success needs --end after --start" in capsys.readouterr().err
    # the synthetic log records start/success on /trial/events: the given outcome replaces them
    s = replay_trial(log, tmp_path / "o", mode="pt",
                     outcome={"start_s": 0.1, "end_s": 0.4, "outcome": "failure", "source": "command line"})
    n = len(s["events"]) if isinstance(s.get("events"), list) else None
    assert any(w.startswith("command line replaces the ") and "recorded trial event(s) on "
               "'/trial/events': the outcome is the given one, not the log's" in w for w in s["warnings"]), \
        (n, s["warnings"])


# ---------------------------------------------------------------------- batch names
def test_same_file_name_in_participant_folders(tmp_path):
    logs = tmp_path / "logs"
    for p, seed in (("a", 1), ("b", 2)):
        (logs / p).mkdir(parents=True)
        write_synthetic_log(logs / p / "t.bag", "bag", seconds=0.4, seed=seed)
    (tmp_path / "m.csv").write_text("log,participant\na/t.bag,P1\nb/t.bag,P2\n")
    from assistdlo.io.trial import Manifest

    trials = find_trials(logs)
    assert batch_names(trials, [logs]) == ["a__t", "b__t"]
    with pytest.raises(InputError, match=r"trial names must be unique.*\['t'\]"):
        batch_names(trials)
    out = tmp_path / "out"
    res = replay_batch(trials, out, mode="pt", params=load_params(), manifest=Manifest.read(tmp_path / "m.csv"),
                       roots=[logs])
    assert res.ok and sorted(res.replayed) == ["a__t.pt", "b__t.pt"]
    s = json.loads((out / "a__t.pt.summary.json").read_text())
    assert (s["trial"], s["name"], s["inputs"], s["meta"]["participant"]) == ("a__t", "a__t.pt", ["t.bag"], "P1")
    again = replay_batch(trials, out, mode="pt", params=load_params(),
                         manifest=Manifest.read(tmp_path / "m.csv"), roots=[logs])
    assert sorted(again.skipped) == ["a__t.pt", "b__t.pt"]  # is_complete finds them by that name


# ---------------------------------------------------------------------- W8 batch hygiene
def test_batch_removes_stale_temporaries_and_never_takes_them_as_trials(tmp_path):
    src = tmp_path / "in"
    src.mkdir()
    write_synthetic_log(src / "t0.bag", "bag", seconds=0.3)
    (src / ".t1.mcap.k3j_x9ab.tmp.mcap").write_bytes(b"x")  # a killed batch's temporary
    (src / "S.mcap.partial").write_bytes(b"x")
    assert [p.name for p in find_trials(src)] == ["t0.bag"]
    out = tmp_path / "out"
    out.mkdir()
    stale = out / ".t0.pt.mcap.ab12cd34.tmp.mcap"
    stale.write_bytes(b"x")
    res = replay_batch(find_trials(src), out, mode="pt", params=load_params())
    assert res.ok and not stale.exists()


@pytest.mark.slow
def test_sigint_to_the_batch_parent_starts_no_further_trial(tmp_path):
    # case 4: SIGINT to the parent alone let three more trials start
    from tests.test_replay_batch import start_batch_until_first_trial

    proc, out = start_batch_until_first_trial(tmp_path, 8, 2, "--mode", "pt", "--no-cache")
    proc.send_signal(signal.SIGINT)  # the parent alone (its workers get nothing)
    done_at_signal = len(list(out.glob("*.summary.json")))
    _, err = proc.communicate(timeout=120)
    assert proc.returncode in (130, -signal.SIGINT), err.decode()
    done = len(list(out.glob("*.summary.json")))
    # at most the two trials running at the signal still finish; none is started after it
    assert done_at_signal <= done <= done_at_signal + 2, (done_at_signal, done)
    assert done < 8
