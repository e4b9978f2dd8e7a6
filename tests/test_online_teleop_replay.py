"""Live tunable changes mid-session replay at the same ticks (``--mode recorded``, 1e-9)."""

from __future__ import annotations

import numpy as np
import pytest

from assistdlo.assist.live_params import apply_param_event, event_text
from assistdlo.online.teleop import Teleop
from assistdlo.params import load_params

OVERRIDES = {"online": {"sim_width_px": 320, "sim_height_px": 180,
                        "sim_gripper_start_height_m": 0.25, "operator_speed_m_per_s": 0.15}}


def test_apply_param_event_rebuilds_the_modes_with_the_new_value():
    from assistdlo.loop import AssistLoop

    loop = AssistLoop(load_params(), mode="sa-cbf")
    assert apply_param_event(loop, event_text("sa_cbf.sigma_m", 0.03)) is True
    assert loop.params.sa_cbf.sigma_m == 0.03 and loop.assist.arms["left"].params.sa_cbf.sigma_m == 0.03
    assert apply_param_event(loop, event_text("mode", "pt")) is True and loop.mode == "sa-cbf"
    assert apply_param_event(loop, "success") is False


@pytest.mark.slow
def test_a_mid_run_blend_change_replays_to_the_same_commands(tmp_path):
    from assistdlo.online.session import run_sim_session
    from assistdlo.replay.run import replay_trial
    from tests.test_online_record import _replayed_commands

    params = load_params(overrides=OVERRIDES)
    path = tmp_path / "live.mcap"
    teleop = Teleop.from_params(params, clock=lambda: 0.0)

    def changes(runner, t, _cmds):
        if abs(t - 0.8) < 1e-9:
            runner.set_param("sa_lb.c", 4.0)  # a softer blend: the commands change at once
            runner.set_param("sa_lb.h", 0.3)
        if abs(t - 1.4) < 1e-9:
            runner.set_param("online.scripted_operator", False)  # the person takes over
        if 1.5 <= t <= 1.7:
            teleop.twist([0.0, 0.0, 0.05])

    res = run_sim_session(params, mode="sa-lb", duration_s=2.0, record=path, cameras=("left", "right"),
                          teleop=teleop, scripted=True, on_tick=changes, handle_signals=False)
    assert [(round(t, 2), n) for t, n, _ in res.runner.param_changes] == [
        (0.81, "sa_lb.c"), (0.81, "sa_lb.h"), (1.41, "online.scripted_operator")]
    assert any(c.engaged for c in res.commands if c.stamp > 0.81)
    summary = replay_trial(path, tmp_path / "replay", mode="recorded", params=params)
    replayed = _replayed_commands(tmp_path / "replay" / "live.mcap")
    sent = {(c.arm, round(c.stamp * 1e9)): np.concatenate([c.pose.position, c.pose.quaternion])
            for c in res.commands}
    assert set(replayed) == set(sent)
    err = max(float(np.max(np.abs(replayed[k] - sent[k]))) for k in sent)
    print(f"\nlive-change parity: max |replayed - sent| = {err:.2e} over {len(sent)} commands")
    assert err <= 1e-9
    assert summary["outcome"] is not None or summary["events"]
