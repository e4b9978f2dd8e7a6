"""``--ros --input foxglove`` against a real roscore: the dead-man gates a person's Foxglove input."""

from __future__ import annotations

import asyncio
import json
import struct
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import free_port

ROOT = Path(__file__).resolve().parents[1]

# the robot: both arms' measured TCP poses and gripper states at 100 Hz, stamped now
_ROBOT = r"""
import sys, time, rospy
from geometry_msgs.msg import PoseStamped
from std_msgs.msg import Bool
rospy.init_node("fake_franka", disable_signals=True)
pubs = {a: (rospy.Publisher(f"/franka_{a}/ee_pose", PoseStamped, queue_size=10),
            rospy.Publisher(f"/franka_{a}/gripper_closed", Bool, queue_size=10)) for a in ("left", "right")}
print("publishing", flush=True)
end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < end:
    for arm, (pose, grip) in pubs.items():
        m = PoseStamped()
        m.header.stamp, m.header.frame_id = rospy.Time.now(), "world"
        m.pose.position.x, m.pose.position.y, m.pose.position.z = 0.4, 0.2 if arm == "left" else -0.2, 0.3
        m.pose.orientation.w = 1.0
        pose.publish(m)
        grip.publish(Bool(False))
    time.sleep(0.01)
"""


async def _drive(url: str) -> None:
    import websockets

    async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"], open_timeout=30) as ws:
        await ws.send(json.dumps({"op": "advertise", "channels": [
            {"id": 1, "topic": "/cmd_vel", "encoding": "json", "schemaName": "geometry_msgs/Twist"},
            {"id": 2, "topic": "/teleop/keepalive", "encoding": "json", "schemaName": "std_msgs/Empty"}]}))
        await asyncio.sleep(0.5)
        twist = b"\x01" + struct.pack("<I", 1) + json.dumps({"linear": {"x": 0.05}}).encode()
        alive = b"\x01" + struct.pack("<I", 2) + b"{}"
        for k in range(40):  # 2 s at 20 Hz; the keep-alive only in the second
            await ws.send(twist)
            if k >= 20:
                await ws.send(alive)
            await asyncio.sleep(0.05)


@pytest.mark.slow
def test_ros_teleop_moves_only_while_the_deadman_keepalive_arrives(ros_master, tmp_path):
    from assistdlo.io.readers import open_log

    start = ros_master.start
    record = tmp_path / "node.bag"
    robot = start([sys.executable, "-c", _ROBOT, "20"])
    assert robot.stdout.readline().strip() == "publishing"
    ws_port = free_port()
    node = start([sys.executable, "-m", "assistdlo.cli", "online", "--ros", "--input", "foxglove",
                  "--port", str(ws_port), "--mode", "pt", "--duration", "5", "--record", str(record)])
    lines = []
    line = node.stdout.readline()
    while line and "epoch" not in line:
        lines.append(line)
        line = node.stdout.readline()
    assert any(f"ws://127.0.0.1:{ws_port}" in x for x in lines), lines
    asyncio.run(_drive(f"ws://127.0.0.1:{ws_port}"))
    node_out, _ = node.communicate(timeout=60)
    assert node.returncode == 0, node_out
    with open_log(record) as r:
        cmds = [(m.log_time, m.msg.pose.position.x) for m in r.messages(["/assistdlo/left/command"])]
        humans = [m.log_time for m in r.messages(["/vr/left/pose"])]
        events = [m.msg.data for m in r.messages(["/trial/events"])]
    x = np.array([c for _, c in cmds])
    assert len(x) > 200 and x[0] == pytest.approx(0.4)
    # the first second of Twists came without a keep-alive: nothing counted, the arm held;
    # the second second counted: about 0.05 m/s x 1 s (the input stops 100 ms after the last keep-alive)
    moved = x[-1] - x[0]
    print(f"\n--ros dead-man: moved {moved * 1000:.1f} mm, {len(humans)} left human samples recorded")
    assert 0.035 < moved < 0.07, moved
    assert 50 <= len(humans) <= 140, len(humans)  # only while the dead-man was alive (~1.1 s at 100 Hz)
    assert "safety_stop" in events  # the dead-man lapsed: the watchdog held the arms
