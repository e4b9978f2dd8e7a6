"""The ROS 1 node against a real roscore: a player publishes the sample trial, the node commands.

Comparison and its tolerance: over real ROS transport, which rope state a tick
uses depends on when messages arrive, so the node's commands cannot be
compared with a replay of the *sample* tick for tick. The node records what it
consumed (the VR and robot samples each tick used, the frames it perceived and
when each result was applied, ``/assistdlo/perception_done``). Replaying that
recording with ``--mode recorded`` must give exactly (1e-9) the commands a
separate subscriber received from the node: that checks the node's perception,
assistance and publishing end to end. Commands published while the VR input was
stale (after the player finished) hold the last pose and are not replayed
(replay steps on human samples); they must equal the last live command.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import stop_process

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "data" / "samples" / "sample_trial.bag"

_PLAYER = r"""
import sys, time, rospy, rosbag
rospy.init_node("sample_player", disable_signals=True)
bag = rosbag.Bag(sys.argv[1])
skip = ("/assistdlo/", "/trial/")
msgs = [(t, m, ts) for t, m, ts in bag.read_messages() if not t.startswith(skip)]
pubs = {}
for topic, msg, _ in msgs:
    if topic not in pubs:
        pubs[topic] = rospy.Publisher(topic, type(msg), queue_size=100, latch=topic == "/tf_static")
deadline = time.monotonic() + 20
while time.monotonic() < deadline and pubs["/vr/left/pose"].get_num_connections() == 0:
    time.sleep(0.05)
time.sleep(1.0)
t0_bag = msgs[0][2]
t0 = rospy.Time.now()
wall0 = time.monotonic()
lag = [rospy.Duration(0)]
mapped = {}
def restamp(h):
    # live-like stamps: the bag's timing shifted to now, plus how far this player has
    # fallen behind (a loaded machine); one mapping per original stamp keeps colour,
    # depth, camera info and TF of one instant on one stamp
    key = h.stamp.to_nsec()
    if key not in mapped:
        mapped[key] = t0 + (h.stamp - t0_bag) + lag[0]
    h.stamp = mapped[key]
for topic, msg, ts in msgs:
    delay = (ts - t0_bag).to_sec() - (time.monotonic() - wall0)
    if delay > 0:
        time.sleep(delay)
    else:
        lag[0] = max(lag[0], rospy.Duration.from_sec(-delay))
    if hasattr(msg, "header"):
        restamp(msg.header)
    for tr in getattr(msg, "transforms", []):
        restamp(tr.header)
    pubs[topic].publish(msg)
time.sleep(0.5)
print("played", len(msgs), flush=True)
"""

_LISTENER = r"""
import json, signal, sys, time, rospy
from geometry_msgs.msg import PoseStamped
rospy.init_node("command_listener", disable_signals=True)
got = []
def cb(msg, arm):
    p, q = msg.pose.position, msg.pose.orientation
    got.append([arm, msg.header.stamp.secs, msg.header.stamp.nsecs, p.x, p.y, p.z, q.x, q.y, q.z, q.w])
subs = [rospy.Subscriber(f"/assistdlo/{a}/command", PoseStamped, cb, a, queue_size=1000)
        for a in ("left", "right")]
stop = []
signal.signal(signal.SIGINT, lambda *a: stop.append(1))
print("listening", flush=True)
while not stop:
    time.sleep(0.05)
json.dump(got, open(sys.argv[1], "w"))
"""


@pytest.mark.slow
def test_ros_node_commands_match_replay_of_what_it_consumed(ros_master, tmp_path):
    from assistdlo.params import load_params
    from assistdlo.replay.run import replay_trial
    from tests.test_online_record import _replayed_commands

    start = ros_master.start
    listener = start([sys.executable, "-c", _LISTENER, str(tmp_path / "received.json")])
    assert listener.stdout.readline().strip() == "listening"
    record = tmp_path / "node.bag"
    node = start([sys.executable, "-m", "assistdlo.cli", "online", "--ros", "--mode", "sa-cbf",
                  "--duration", "5.5", "--record", str(record),
                  "--prompts", str(SAMPLE.with_suffix(".prompts.json"))])
    line = node.stdout.readline()
    while line and "epoch" not in line:
        line = node.stdout.readline()
    epoch = int(line.split("epoch")[1].split()[0])
    player = start([sys.executable, "-c", _PLAYER, str(SAMPLE)])
    out, _ = player.communicate(timeout=60)
    assert player.returncode == 0 and "played" in out, out
    node_out, _ = node.communicate(timeout=60)
    assert node.returncode == 0, node_out
    print(node_out)  # shown with -s: ticks, frames, perception, flags
    stop_process(listener)
    received = json.loads((tmp_path / "received.json").read_text())
    assert record.exists() and (tmp_path / "node.prompts.json").exists()
    # what the subscriber got, in session time (ns since the node's epoch)
    got = {(r[0], (r[1] - epoch) * 10**9 + r[2]): np.array(r[3:]) for r in received}
    params = load_params()
    summary = replay_trial(record, tmp_path / "replay", mode="recorded", params=params)
    replayed = _replayed_commands(tmp_path / "replay" / "node.mcap")
    # the sample is 4 s at 90 Hz VR; the node ticks at 100 Hz while input is fresh
    # (input that arrives more than 0.1 s late is stale: those ticks hold, not replayed)
    # and the loop skips ticks it is too late for on a loaded machine: ask for a
    # meaningful number, not a rate
    assert min(sum(k[0] == a for k in replayed) for a in ("left", "right")) >= 50, node_out
    # the commands published in the last moments before the node exits may not reach
    # the listener (rospy sends asynchronously); all others must have arrived
    common = set(replayed) & set(got)
    assert len(common) >= 0.9 * len(replayed), (len(common), len(replayed))
    err = max(float(np.max(np.abs(replayed[k] - got[k]))) for k in common)
    bad = sorted(k for k in common if np.max(np.abs(replayed[k] - got[k])) > 1e-9)
    assert err <= 1e-9, (err, len(bad), len(common), [(k, replayed[k], got[k]) for k in bad[:3]])
    assert summary["observations"] > 10, node_out  # the node perceived the sample frames
    # the remaining commands were holds (stale input): each equals the arm's last live command
    for arm in ("left", "right"):
        live = sorted(k for k in replayed if k[0] == arm)
        holds = sorted(k for k in got if k[0] == arm and k not in replayed and k > live[-1])
        for k in holds:
            np.testing.assert_allclose(got[k], replayed[live[-1]], atol=1e-12)
