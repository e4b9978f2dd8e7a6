"""Recording of online sessions and parity with ``assistdlo replay --mode recorded``."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from assistdlo.errors import InputError
from assistdlo.io.trial import TrialLog
from assistdlo.online.record import format_of
from assistdlo.online.session import run_sim_session
from assistdlo.params import load_params
from assistdlo.replay.run import replay_trial

OVERRIDES = {"online": {"sim_width_px": 320, "sim_height_px": 180,
                        "sim_gripper_start_height_m": 0.25, "operator_speed_m_per_s": 0.15}}


def _replayed_commands(mcap: Path) -> dict[tuple[str, int], np.ndarray]:
    """(arm, log time ns) -> commanded position (3,) from replay's Foxglove MCAP."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    out = {}
    with open(mcap, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, ch, msg, dec in reader.iter_decoded_messages(
                topics=["/assist/left/command", "/assist/right/command"]):
            p, q = dec.pose.position, dec.pose.orientation
            out[(ch.topic.split("/")[2], msg.log_time)] = np.array([p.x, p.y, p.z, q.x, q.y, q.z, q.w])
    return out


@pytest.mark.slow
@pytest.mark.parametrize(("suffix", "duration_s"), [(".bag", 2.5), (".mcap", 1.2)])
def test_replay_of_a_recorded_session_reproduces_the_commands(tmp_path, suffix, duration_s):
    params = load_params(overrides=OVERRIDES)
    path = tmp_path / f"session{suffix}"
    t_switch = round(0.6 * duration_s, 2)

    during = []

    def switch(runner, t, cmds):
        during.append((len(list(tmp_path.glob("session.prompt*"))), path.exists()))
        if abs(t - t_switch) < 1e-9:
            runner.set_mode("sa-lb")  # a run-time switch, applied at the next tick

    res = run_sim_session(params, mode="sa-cbf", duration_s=duration_s, record=path,
                          cameras=("left", "right"), on_tick=switch, handle_signals=False)
    assert path.exists() and res.prompts.exists()
    # the prompts are there from the start (a killed session keeps them: issue 16); the log
    # appears under its final name only once it is complete (MCAP: renamed from .partial)
    assert during and all(n == 3 for n, _ in during)
    assert not any(done for _, done in during)
    assert not list(tmp_path.glob("*.partial"))
    summary = replay_trial(path, tmp_path / "replay", mode="recorded", params=params)
    assert [m["mode"] for m in summary["modes_recorded"]] == ["sa-cbf", "sa-lb"]
    replayed = _replayed_commands(tmp_path / "replay" / "session.mcap")
    sent = {(c.arm, round(c.stamp * 1e9)): np.concatenate([c.pose.position, c.pose.quaternion])
            for c in res.commands}
    assert len(sent) == 2 * round(100 * duration_s)
    assert set(replayed) == set(sent)
    err = max(float(np.max(np.abs(replayed[k] - sent[k]))) for k in sent)
    assert err <= 1e-9, err
    # the session engaged the assistance (so the parity is not trivial pass-through)
    assert any(c.engaged for c in res.commands)
    assert sum(res.stats.perceived.values()) >= 18 * duration_s


def test_recording_has_the_replay_topic_map(tmp_path):
    params = load_params(overrides=OVERRIDES)
    path = tmp_path / "s.bag"
    res = run_sim_session(params, mode="pt", duration_s=0.5, record=path, handle_signals=False)
    with TrialLog(path, params) as log:
        assert set(log.cameras) == {"left", "right", "main"}
        assert log.has_perception_done
        kinds = {}
        for ev in log.events():
            kinds[ev.kind] = kinds.get(ev.kind, 0) + 1
        topics = set(log.topics)
    assert {"/assistdlo/left/command", "/assistdlo/right/command", "/assistdlo/mode",
            "/assistdlo/perception_done", "/trial/events", "/tf"} <= topics
    # 0.5 s at 10 Hz: 5 frames per camera; 50 ticks x 2 arms of human input
    assert kinds["frame"] == 15
    assert kinds["human"] == 100 and kinds["robot"] == 100
    assert kinds["perception_done"] == sum(res.stats.perceived.values())
    prompts = json.loads(res.prompts.read_text())
    assert [e["camera"] for e in prompts] == ["left", "right"]
    assert all(len(e["points"]) >= 3 for e in prompts)


def test_format_from_extension():
    assert format_of("a.bag") == "bag" and format_of("b.MCAP") == "mcap"
    with pytest.raises(InputError, match=r"must end in '\.bag' or '\.mcap'"):
        format_of("c.db3")


_SCRIPT = """
import sys
from assistdlo.params import load_params
from assistdlo.online.session import run_sim_session
p = load_params(overrides={"online": {"sim_width_px": 160, "sim_height_px": 90}})
print("ready", flush=True)
r = run_sim_session(p, mode="sa-cbf", duration_s=60.0, record=sys.argv[1], realtime=True)
print("stopped", r.stats.stopped_by, r.stats.ticks, flush=True)
"""


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_stops_a_realtime_session_and_keeps_the_recording(tmp_path, sig):
    path = tmp_path / "rt.mcap"
    env = dict(os.environ, MUJOCO_GL="osmesa", PYOPENGL_PLATFORM="osmesa")
    proc = subprocess.Popen([sys.executable, "-c", _SCRIPT, str(path)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    try:
        assert proc.stdout.readline().strip() == "ready"
        deadline = time.monotonic() + 60
        # wait until the loop runs: the recording's .partial file fills with chunks
        def written() -> int:
            return sum(p.stat().st_size for p in tmp_path.glob("rt.mcap.partial"))

        while written() < 200_000 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.1)
        time.sleep(1.0)
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert f"stopped {sig.name}" in out
    ticks = int(out.split()[-1])
    assert ticks > 50
    params = load_params()
    with TrialLog(path, params) as log:
        n_cmd = sum(1 for ev in log.events() if ev.kind == "human")
    assert n_cmd >= ticks  # every tick's inputs are in the file: nothing lost on shutdown
    assert not list(tmp_path.glob("*.partial")) and not list(tmp_path.glob(".rt*"))  # renamed


def test_a_session_that_fails_to_start_records_nothing(tmp_path, monkeypatch):
    import assistdlo.online.session as session

    def refuse(*_a, **_k):
        raise KeyboardInterrupt  # e.g. Ctrl-C while the runner starts

    monkeypatch.setattr(session, "Runner", refuse)
    params = load_params(overrides=OVERRIDES)
    with pytest.raises(KeyboardInterrupt):
        session.run_sim_session(params, duration_s=0.5, record=tmp_path / "s.mcap", cameras=("left", "right"),
                                handle_signals=False)
    assert list(tmp_path.iterdir()) == []
