"""The adaptive mode in replay: per-arm alpha statistics, determinism, and ``--mode recorded`` parity."""

from __future__ import annotations

import json

import numpy as np
import pytest

from assistdlo.assist.modes import ALL_MODES
from assistdlo.params import load_params
from assistdlo.replay.run import REPLAY_MODES, replay_trial
from assistdlo.replay.summary import ReplayStats
from assistdlo.types import ArmCommand, Pose
from tests.test_replay_sample import BAG


def test_alpha_statistics_by_hand():
    params = load_params()
    stats = ReplayStats(params)
    # alpha 0, 0, 0.5, 1 at 10 ms steps: 20 ms at 0 (the intervals after the first two commands),
    # none yet at 1 (the interval after the last command is not known); mean of the commands 0.375
    for k, a in enumerate((0.0, 0.0, 0.5, 1.0)):
        stats.command(ArmCommand(0.01 * k, "left", Pose(np.zeros(3)),
                                 diagnostics={"alpha": a, "alpha_reason": 0.0}))
    stats.command(ArmCommand(0.0, "right", Pose(np.zeros(3)), diagnostics={"alpha": 0.2, "d": 0.1}))  # SA-LB's
    s = stats.summary(name="x", inputs=[], mode="adaptive", duration_s=0.03, messages_read=0, outputs={},
                      params_sha256="")
    assert s["alpha"] == {"left": {"commands": 4, "mean": 0.375, "min": 0.0, "max": 1.0,
                                   "time_at_0_s": 0.02, "time_at_1_s": 0.0}}
    # no adaptive command: no alpha entry (the fixed modes' summaries are unchanged)
    plain = ReplayStats(params)
    assert "alpha" not in plain.summary(name="x", inputs=[], mode="va", duration_s=1.0, messages_read=0,
                                        outputs={}, params_sha256="")


def test_sample_trial_replays_in_adaptive_mode(tmp_path):
    assert "adaptive" in REPLAY_MODES and "adaptive" in ALL_MODES
    a = replay_trial(BAG, tmp_path / "a", mode="adaptive")
    b = replay_trial(BAG, tmp_path / "b", mode="adaptive")
    assert (tmp_path / "a" / "sample_trial.summary.json").read_bytes() == \
        (tmp_path / "b" / "sample_trial.summary.json").read_bytes()
    doc = json.loads((tmp_path / "a" / "sample_trial.summary.json").read_text())
    assert doc["mode"] == "adaptive" and a["alpha"] == b["alpha"] == doc["alpha"]
    for arm, st in doc["alpha"].items():
        assert st["commands"] == doc["commands"][arm]
        assert 0.0 <= st["min"] <= st["mean"] <= st["max"] <= 1.0
        assert st["time_at_0_s"] + st["time_at_1_s"] <= doc["duration_s"]


@pytest.mark.slow
def test_recorded_adaptive_session_replays_to_1e9(tmp_path):
    """Online sim (SA-CBF, switched live to adaptive) recorded, then replay --mode recorded."""
    from assistdlo.online.session import run_sim_session
    from tests.test_online_record import OVERRIDES, _replayed_commands

    params = load_params(overrides=OVERRIDES)
    path = tmp_path / "session.bag"

    def switch(runner, t, cmds):
        if abs(t - 0.75) < 1e-9:
            runner.set_mode("adaptive")

    res = run_sim_session(params, mode="sa-cbf", duration_s=2.5, record=path, cameras=("left", "right"),
                          on_tick=switch, handle_signals=False, operator="naive")
    s = replay_trial(path, tmp_path / "replay", mode="recorded", params=params)
    assert [m["mode"] for m in s["modes_recorded"]] == ["sa-cbf", "adaptive"]
    replayed = _replayed_commands(tmp_path / "replay" / "session.mcap")
    sent = {(c.arm, round(c.stamp * 1e9)): np.concatenate([c.pose.position, c.pose.quaternion])
            for c in res.commands}
    assert set(replayed) == set(sent)
    assert max(float(np.max(np.abs(replayed[k] - sent[k]))) for k in sent) <= 1e-9
    adaptive = [c for c in res.commands if "alpha_reason" in c.diagnostics]
    assert len(adaptive) > 300 and any(c.engaged for c in adaptive)  # the parity is not pass-through
    assert s["alpha"]["left"]["commands"] == sum(c.arm == "left" for c in adaptive)


def test_replay_mcap_carries_each_arms_authority(tmp_path):
    # the authority is plotted from /assist/<arm>/authority; its mean equals the summary's
    from mcap.reader import make_reader

    s = replay_trial(BAG, tmp_path / "a", mode="adaptive")
    alphas: dict[str, list[float]] = {"left": [], "right": []}
    with open(tmp_path / "a" / "sample_trial.mcap", "rb") as fh:
        for _schema, channel, message in make_reader(fh).iter_messages():
            if channel.topic.endswith("/authority"):
                doc = json.loads(message.data)
                assert 0.0 <= doc["alpha"] <= 1.0 and isinstance(doc["reason"], str)
                alphas[channel.topic.split("/")[2]].append(doc["alpha"])
    for arm, values in alphas.items():
        assert len(values) == s["alpha"][arm]["commands"]
        assert np.mean(values) == pytest.approx(s["alpha"][arm]["mean"], abs=1e-9)
    # a fixed mode writes no authority topic
    replay_trial(BAG, tmp_path / "v", mode="va")
    with open(tmp_path / "v" / "sample_trial.mcap", "rb") as fh:
        assert not any(c.topic.endswith("/authority")
                       for c in make_reader(fh).get_summary().channels.values())
