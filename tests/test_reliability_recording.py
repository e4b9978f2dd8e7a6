"""Issue 16, kill-safe recordings: SIGKILL of `assistdlo online`, `recover`, a full disk."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from assistdlo.cli import main
from assistdlo.io.audit import DataWarning
from assistdlo.io.mcap_stream import scan
from assistdlo.io.trial import TrialLog
from assistdlo.online.record import SessionRecorder, final_path, partial_path, prompts_path
from assistdlo.params import load_params
from assistdlo.types import CameraFrame

ENV = dict(os.environ, MUJOCO_GL="osmesa", PYOPENGL_PLATFORM="osmesa")


def _kill_online_after(tmp_path: Path, seconds: float) -> tuple[Path, float]:
    """Start `assistdlo online --sim --record S.mcap`, SIGKILL it ``seconds`` after the file appears."""
    exe = Path(sys.executable).with_name("assistdlo")
    cmd = [str(exe), "online", "--sim", "--record", "S.mcap", "--duration", "60"]
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, cwd=tmp_path, env=ENV, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    part = tmp_path / "S.mcap.partial"
    try:
        while not part.exists():
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.monotonic() - t0 < 120, "the recording never appeared"
            time.sleep(0.01)
        time.sleep(seconds)  # start-up before the first tick counts against these seconds
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    return part, time.monotonic() - t0


@pytest.mark.slow
def test_sigkilled_online_session_is_recovered(tmp_path):
    # case 3: a SIGKILLed `online` left only a hidden temp file, no summary, no prompts
    part, _ = _kill_online_after(tmp_path, 8.0)
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "S.mcap.partial", "S.prompt_left.png", "S.prompt_right.png", "S.prompts.json"]
    assert main(["recover", str(part), "--out", str(tmp_path / "S.mcap")]) == 0
    from mcap.reader import make_reader

    with open(tmp_path / "S.mcap", "rb") as fh:
        stats = make_reader(fh, validate_crcs=True).get_summary().statistics
    span_s = (stats.message_end_time - stats.message_start_time) * 1e-9
    assert span_s >= 4.5, span_s  # the bar: >= 4.5 s of the 8 s survive the kill
    # the recovered log is a trial: every tick's human input up to the cut, and its prompts
    with TrialLog(tmp_path / "S.mcap", load_params()) as log:
        humans = [ev for ev in log.events() if ev.kind == "human"]
    assert len(humans) >= 2 * 100 * 4.5 * 0.9  # two arms, 100 Hz, allowing skipped late ticks
    assert json.loads(prompts_path(tmp_path / "S.mcap").read_text())[0]["camera"] == "left"
    # replay reads the .partial itself too (linearly, with a warning)
    with pytest.warns(DataWarning, match="read linearly"):
        with TrialLog(part, load_params()) as log:
            assert sum(1 for ev in log.events() if ev.kind == "human") == len(humans)


@pytest.mark.slow
def test_early_kill_leaves_a_readable_header_and_the_prompts(tmp_path):
    # case 3: a kill 0.6 s in left a 0-byte file
    part, _ = _kill_online_after(tmp_path, 0.6)
    assert part.stat().st_size > 0
    found = scan(part)
    assert found.header.profile == "ros1" and found.end is not None
    assert prompts_path(part).exists()
    assert main(["recover", str(part)]) == 0  # default --out: S.mcap
    assert (tmp_path / "S.mcap").exists()


def _frame(k: int, rng: np.random.Generator) -> CameraFrame:
    K = np.array([[300.0, 0, 160], [0, 300.0, 90], [0, 0, 1]])
    return CameraFrame(0.1 * k, "left", rng.integers(0, 255, (180, 320, 3), dtype=np.uint8),
                       rng.uniform(0.3, 1.0, (180, 320)), K, np.eye(4))


@pytest.mark.parametrize("threaded", [True, False])
def test_recorder_flushes_chunks_while_it_runs(tmp_path, threaded):
    rng = np.random.default_rng(0)
    path = tmp_path / "s.mcap"
    rec = SessionRecorder(path, flush_s=0.05, threaded=threaded)
    assert rec.writing_path == partial_path(path) and final_path(rec.writing_path) == path
    for k in range(5):
        rec.frame(_frame(k, rng))
        time.sleep(0.15)  # > flush_s between frames: each one is on disk before the next
    # the file on disk now, as a SIGKILL would leave it: the thread flushes on its timer, so every
    # frame is there; unthreaded, the flush comes with the first write after flush_s, so the last
    # frame's first message (its /tf) is on disk and its other three are not yet
    assert scan(rec.writing_path).n_messages == rec.messages - (0 if threaded else 3) == 5 * 4 - (0 if threaded else 3)
    assert rec.flushes >= 4
    rec.close()
    assert path.exists() and not rec.writing_path.exists() and rec.error is None
    assert scan(path).n_messages == 5 * 4


def test_an_unthreaded_recording_holds_the_same_messages(tmp_path):
    from mcap.reader import make_reader

    rng = np.random.default_rng(1)
    frames = [_frame(k, rng) for k in range(3)]
    for threaded in (True, False):
        rec = SessionRecorder(tmp_path / f"{threaded}.mcap", threaded=threaded)
        for f in frames:
            rec.frame(f)
        rec.event(0.3, "success")
        rec.close()
    logs = []
    for threaded in (True, False):
        with open(tmp_path / f"{threaded}.mcap", "rb") as fh:
            logs.append([(c.topic, m.log_time, m.data) for _, c, m in make_reader(fh).iter_messages()])
    assert len(logs[0]) == 3 * 4 + 1 and logs[0] == logs[1]


def test_abort_leaves_nothing(tmp_path):
    rgb = np.zeros((8, 8, 3), np.uint8)
    rec = SessionRecorder(tmp_path / "s.mcap", prompts={"left": (rgb, np.array([[1.0, 2.0]]))})
    assert rec.prompts_path.exists()  # written at start
    rec.abort(KeyboardInterrupt())
    assert list(tmp_path.iterdir()) == []


_RECORD_TO_FULL_DISK = textwrap.dedent("""
    import sys
    import numpy as np
    from assistdlo.errors import InputError
    from assistdlo.online.record import SessionRecorder
    from assistdlo.types import CameraFrame
    rng = np.random.default_rng(0)
    K = np.array([[300.0, 0, 160], [0, 300.0, 90], [0, 0, 1]])
    rec = SessionRecorder(sys.argv[1] + "/s.mcap", flush_s=0.01, threaded=sys.argv[2] == "threaded")
    for k in range(60):  # ~15 MB of incompressible frames into a 3 MB disk
        rec.frame(CameraFrame(0.1 * k, "left", rng.integers(0, 255, (180, 320, 3), dtype=np.uint8),
                              rng.uniform(0.3, 1.0, (180, 320)), K, np.eye(4)))
    try:
        rec.close()
    except InputError as err:
        print("ERR", err)
        print("ATTR", rec.error == str(err))
""")


@pytest.mark.parametrize("threaded", ["threaded", "unthreaded"])
def test_full_disk_during_a_recording_is_one_clear_error(tmp_path, threaded):
    # case 3: `online` on a full disk printed "[Errno 28]", then "recorded: ..." that did not exist
    if shutil.which("unshare") is None or subprocess.run(["unshare", "-rm", "true"]).returncode:
        pytest.skip("no user/mount namespaces here")
    cmd = (f"mount -t tmpfs -o size=3m none /mnt && {sys.executable} -c \"$0\" /mnt {threaded}; ls -a /mnt")
    r = subprocess.run(["unshare", "-rm", "sh", "-c", cmd, _RECORD_TO_FULL_DISK], capture_output=True,
                       text=True, timeout=300, env=ENV)
    assert "Traceback" not in r.stderr, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0].startswith("ERR recording /mnt/s.mcap failed: cannot write '/mnt/s.mcap.partial': "
                               "no space left on device"), r.stdout
    assert "kept in '/mnt/s.mcap.partial'" in lines[0] and "assistdlo recover" in lines[0]
    assert lines[1] == "ATTR True"
    assert "s.mcap" not in lines[2:]  # no final file that does not hold the session


@pytest.mark.slow
def test_online_on_a_full_disk_exits_non_zero_and_claims_no_recording(tmp_path):
    # case 3: `assistdlo online` on a full disk exited 0 and printed "recorded: ..." for a file
    # that did not exist; a 2 MB tmpfs in a private mount namespace is the full disk
    if shutil.which("unshare") is None or subprocess.run(["unshare", "-rm", "true"]).returncode:
        pytest.skip("no user/mount namespaces here")
    cli = Path(sys.executable).with_name("assistdlo")
    cmd = (f"mount -t tmpfs -o size=2m none /mnt && {cli} online --sim --duration 3 --clock sim "
           "--record /mnt/s.mcap; echo rc=$?; ls -a /mnt")
    r = subprocess.run(["unshare", "-rm", "sh", "-c", cmd], capture_output=True, text=True,
                       timeout=300, env=ENV, cwd=tmp_path)
    assert "Traceback" not in r.stderr, r.stderr
    assert "rc=1" in r.stdout, r.stdout[-2000:]
    assert "recorded:" not in r.stdout
    assert "no space left on device" in r.stdout and "assistdlo recover /mnt/s.mcap.partial" in r.stdout
    listing = r.stdout.split("rc=1", 1)[1].split()
    assert "s.mcap" not in listing and "s.mcap.partial" in listing and "s.prompts.json" in listing
