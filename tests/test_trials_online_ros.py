"""The ROS node records the operator's trial events from /trial/outcome (real roscore, rospy)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

_OPERATOR = r"""
import time, rospy
from std_msgs.msg import String
rospy.init_node("operator_buttons", disable_signals=True)
pub = rospy.Publisher("/trial/outcome", String, queue_size=10)
deadline = time.monotonic() + 30
while time.monotonic() < deadline and pub.get_num_connections() == 0:
    time.sleep(0.05)
time.sleep(0.5)
for name in ("success", "start", "bogus", "success"):  # an outcome before any start is ignored
    pub.publish(String(data=name))
    time.sleep(0.6)
print("published", flush=True)
"""


@pytest.mark.slow
def test_outcome_topic_becomes_trial_events(ros_master, tmp_path):
    from assistdlo.io.readers import open_log

    (tmp_path / "p.toml").write_text("[ros]\nwait_for_input_s = 0.0\n")
    start = ros_master.start
    record = tmp_path / "n.bag"
    node = start([sys.executable, "-m", "assistdlo.cli", "online", "--ros", "--duration", "6",
                  "--record", str(record), "--params", str(tmp_path / "p.toml"), "--no-keys",
                  "--start-on", "operator", "--participant", "P05", "--trial", "2",
                  "--rope", "Red", "--mode", "va"])
    line = node.stdout.readline()
    while line and "epoch" not in line:  # the loop starts right after this line
        line = node.stdout.readline()
    operator = start([sys.executable, "-c", _OPERATOR])
    out, _ = operator.communicate(timeout=60)
    assert operator.returncode == 0 and "published" in out, out
    node_out, _ = node.communicate(timeout=60)
    assert node.returncode == 0, node_out
    with open_log(record) as r:
        msgs = list(r.messages(["/trial/events", "/trial/meta"]))
    events = [(m.log_time, m.msg.data) for m in msgs if m.topic == "/trial/events"]
    meta = [json.loads(m.msg.data) for m in msgs if m.topic == "/trial/meta"]
    assert meta == [{"mode": "va", "participant": "P05", "rope": "Red", "trial": "2"}]
    assert [e for _, e in events] == ["start", "success"], node_out
    # published 0.6 s apart (the "bogus" in between is dropped); each lands at the next 10 ms tick
    assert events[1][0] - events[0][0] == pytest.approx(1.2, abs=0.15)
    assert "trial events: start" in node_out
