"""A person drives a real-time simulated session over the Foxglove WebSocket protocol.

The client is ``websockets`` speaking ``foxglove.sdk.v1`` as the Foxglove app
does (ws-protocol spec: client advertise, binary client message data 0x01,
setParameters, service call request 0x02 / response 0x03).
"""

from __future__ import annotations

import asyncio
import json
import struct
import threading
import time

import numpy as np
import pytest

from assistdlo.online.foxglove_input import TeleopServer
from assistdlo.online.teleop import Teleop
from assistdlo.params import load_params

SUBPROTOCOL = "foxglove.sdk.v1"
V_X = 0.05  # m/s, the Teleop panel's linear.x


class _Client:
    """Collects the server's JSON messages and service responses in the background."""

    def __init__(self, ws) -> None:
        self.ws = ws
        self.json: list[dict] = []
        self.responses: list[tuple[int, int, bytes]] = []
        self.task = asyncio.get_running_loop().create_task(self._recv())

    async def _recv(self) -> None:
        async for raw in self.ws:
            if isinstance(raw, bytes):
                if raw[0] == 0x03:  # service call response
                    sid, cid, n = struct.unpack_from("<III", raw, 1)
                    self.responses.append((sid, cid, raw[13 + n:]))
            else:
                self.json.append(json.loads(raw))

    async def wait_for(self, pred, timeout_s: float = 10.0):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for m in self.json:
                if pred(m):
                    return m
            await asyncio.sleep(0.01)
        raise TimeoutError(f"no matching message; got ops {[m.get('op') for m in self.json]}")

    async def advertise(self, chans: list[tuple[int, str, str]]) -> None:
        await self.ws.send(json.dumps({"op": "advertise", "channels": [
            {"id": i, "topic": t, "encoding": "json", "schemaName": s} for i, t, s in chans]}))

    async def publish(self, channel_id: int, msg: dict) -> None:
        await self.ws.send(b"\x01" + struct.pack("<I", channel_id) + json.dumps(msg).encode())

    async def call(self, service_id: int, call_id: int, payload: bytes = b"{}") -> None:
        enc = b"json"
        await self.ws.send(b"\x02" + struct.pack("<III", service_id, call_id, len(enc)) + enc + payload)


async def _drive(url: str, sent: dict) -> None:
    import websockets

    async with websockets.connect(url, subprotocols=[SUBPROTOCOL], open_timeout=20) as ws:
        c = _Client(ws)
        info = await c.wait_for(lambda m: m.get("op") == "serverInfo")
        sent["capabilities"] = info["capabilities"]
        svc = await c.wait_for(lambda m: m.get("op") == "advertiseServices")
        ids = {s["name"]: s["id"] for s in svc["services"]}
        await c.advertise([(1, "/cmd_vel", "geometry_msgs/Twist"), (2, "/joy", "sensor_msgs/Joy")])
        await asyncio.sleep(0.5)  # the hand must stay still until the first Twist
        times = []
        for _k in range(41):  # 2 s at 20 Hz
            times.append(time.perf_counter())
            await c.publish(1, {"linear": {"x": V_X, "y": 0.0, "z": 0.0},
                                "angular": {"x": 0.0, "y": 0.0, "z": 0.0}})
            await asyncio.sleep(0.05 - (time.perf_counter() - times[-1]) % 0.05)
        sent["twist_times"] = times
        await asyncio.sleep(0.6)
        sent["params_at"] = time.perf_counter()
        await ws.send(json.dumps({"op": "setParameters", "id": "p1",
                                  "parameters": [{"name": "mode", "value": "va"}]}))
        await c.wait_for(lambda m: m.get("op") == "status" and "set mode" in m.get("message", ""))
        await ws.send(json.dumps({"op": "setParameters", "id": "p2", "parameters": [
            {"name": "sa_cbf.gamma", "value": -1.0, "type": "float64"}]}))
        refused = await c.wait_for(lambda m: m.get("op") == "status" and "refused" in m.get("message", ""))
        sent["refused"] = refused["message"]
        values = await c.wait_for(lambda m: m.get("op") == "parameterValues" and m.get("id") == "p2")
        sent["values"] = {p["name"]: p.get("value") for p in values["parameters"]}
        await c.call(ids["mark_success"], 7)
        deadline = time.monotonic() + 10
        while not c.responses and time.monotonic() < deadline:
            await asyncio.sleep(0.01)
        sent["response"] = c.responses[0] if c.responses else None
        sent["service_id"] = ids["mark_success"]
        sent["joy_at"] = time.perf_counter()
        await c.publish(2, {"header": {"frame_id": ""}, "axes": [0.0] * 6, "buttons": [1, 0, 0, 0, 0, 0, 0, 0]})
        await asyncio.sleep(0.05)
        await c.publish(2, {"header": {"frame_id": ""}, "axes": [0.0] * 6, "buttons": [0] * 8})
        await asyncio.sleep(0.5)
        c.task.cancel()


@pytest.mark.slow
def test_a_person_drives_the_sim_from_foxglove_and_the_session_replays(tmp_path):
    from assistdlo.io.trial import TrialLog
    from assistdlo.online.session import run_sim_session
    from assistdlo.replay.run import replay_trial
    from tests.test_online_record import _replayed_commands

    params = load_params(overrides={"online": {"sim_width_px": 160, "sim_height_px": 90}})
    server = TeleopServer.from_params(params, port=0)
    assert server.control and server.host == "127.0.0.1"
    teleop = Teleop.from_params(params, clock=lambda: 0.0)
    ticks: list[tuple[float, float, np.ndarray, bool, str]] = []
    started = threading.Event()
    sent: dict = {}
    errors: list[BaseException] = []

    def on_tick(runner, t, out):
        c = out["left"]
        ticks.append((time.perf_counter(), t, c.pose.position.copy(), c.gripper_closed, runner.mode))
        started.set()

    def client():
        try:
            started.wait(60)
            asyncio.run(_drive(server.url, sent))
        except BaseException as err:  # reported by the test
            errors.append(err)
        finally:
            runner_box["runner"].stop("client done")

    runner_box: dict = {}

    def on_start(runner):
        runner_box["runner"] = runner
        server.attach(runner, teleop)

    th = threading.Thread(target=client)
    th.start()
    path = tmp_path / "drive.mcap"
    try:
        res = run_sim_session(params, mode="pt", duration_s=30.0, record=path, realtime=True,
                              cameras=("left", "right"), live=server, teleop=teleop, on_tick=on_tick,
                              on_start=on_start, handle_signals=False)
    finally:
        th.join(60)
    assert not errors, errors
    assert {"clientPublish", "parameters", "services"} <= set(sent["capabilities"])

    wall = np.array([w for w, *_ in ticks])
    x = np.array([p for _, _, p, _, _ in ticks])  # (n, 3) commanded left position
    first, last = sent["twist_times"][0], sent["twist_times"][-1]
    before = x[wall < first]
    assert len(before) > 20 and np.max(np.abs(before - before[0])) == 0.0  # still before the input
    settled = x[(wall > last + 0.4) & (wall < sent["params_at"])]
    moved = settled[-1] - before[0]
    expected = V_X * (last - first + params.teleop.twist_timeout_s)
    print(f"\ncommanded +x {moved[0] * 1000:.2f} mm, expected {expected * 1000:.2f} mm "
          f"({100 * (moved[0] / expected - 1):+.1f} %)")
    assert moved[0] == pytest.approx(expected, rel=0.10) and moved[0] > 0
    assert np.max(np.abs(moved[1:])) < 1e-9
    latency = wall[np.argmax(np.abs(x[:, 0] - before[0][0]) > 1e-9)] - first
    print(f"latency from the first Twist sent to the first moved command: {latency * 1000:.1f} ms")

    # the mode switch was acknowledged and applied; the out-of-range gamma was refused and changed nothing
    modes = [m for *_, m in ticks]
    assert modes[0] == "pt" and modes[-1] == "va"
    assert "sa_cbf.gamma" in sent["refused"] and "> 0" in sent["refused"]
    assert sent["values"]["sa_cbf.gamma"] == 100.0 and sent["values"]["mode"] == "va"
    assert res.runner.params.sa_cbf.gamma == 100.0
    assert [n for _, n, _ in res.runner.param_changes] == ["mode"]
    sid, cid, payload = sent["response"]
    assert (sid, cid) == (sent["service_id"], 7) and json.loads(payload)["success"] is True
    # the gamepad's A button closed the gripper (and it stays closed once released)
    grip = np.array([g for *_, g, _ in ticks])
    assert not grip[wall < sent["joy_at"]].any() and grip[-1]

    # recorded like any human input: the trial events, the live change, and replay parity
    with TrialLog(path, params) as log:
        events = [ev.value for ev in log.events() if ev.kind == "trial"]
    assert "start" in events and "success" in events
    assert any(e.startswith("param ") and '"mode"' in e for e in events)
    summary = replay_trial(path, tmp_path / "replay", mode="recorded", params=params)
    assert [m["mode"] for m in summary["modes_recorded"]] == ["pt", "va"]
    replayed = _replayed_commands(tmp_path / "replay" / "drive.mcap")
    sent_cmds = {(c.arm, round(c.stamp * 1e9)): np.concatenate([c.pose.position, c.pose.quaternion])
                 for c in res.commands}
    assert set(replayed) == set(sent_cmds)
    err = max(float(np.max(np.abs(replayed[k] - sent_cmds[k]))) for k in sent_cmds)
    print(f"replay parity: max |replayed - sent| = {err:.2e} over {len(sent_cmds)} commands")
    assert err <= 1e-9


async def _capabilities(url: str, publish: bool) -> list[str]:
    import websockets

    async with websockets.connect(url, subprotocols=[SUBPROTOCOL], open_timeout=20) as ws:
        c = _Client(ws)
        info = await c.wait_for(lambda m: m.get("op") == "serverInfo")
        if publish:  # a client that publishes anyway
            await c.advertise([(1, "/cmd_vel", "geometry_msgs/Twist")])
            for _ in range(5):
                await c.publish(1, {"linear": {"x": 0.1}})
                await asyncio.sleep(0.02)
            await asyncio.sleep(0.2)
        c.task.cancel()
        return info["capabilities"]


def test_a_non_loopback_host_refuses_client_publishing_unless_allowed(capfd):
    from assistdlo.cli import main

    params = load_params()
    server = TeleopServer.from_params(params, host="0.0.0.0", port=0)
    try:
        teleop = Teleop.from_params(params, clock=lambda: 0.0)
        server.attach(None, teleop)
        caps = asyncio.run(_capabilities(f"ws://127.0.0.1:{server.port}", publish=True))
        assert not server.control
        assert "clientPublish" not in caps and "parameters" not in caps and "services" not in caps
        assert teleop.counts == {}
    finally:
        server.close()
    capfd.readouterr()
    allowed = TeleopServer.from_params(params, host="0.0.0.0", port=0, allow_remote_control=True)
    try:
        caps = asyncio.run(_capabilities(f"ws://127.0.0.1:{allowed.port}", publish=False))
        assert "clientPublish" in caps
    finally:
        allowed.close()
    assert "no authentication" in capfd.readouterr().err
    rc = main(["online", "--sim", "--input", "foxglove", "--host", "0.0.0.0", "--port", "0",
               "--duration", "1", "--no-record"])
    err = capfd.readouterr().err
    assert rc == 2 and "--allow-remote-control" in err and "no authentication" in err


_TLS_SCRIPT = """
import asyncio, json, ssl, sys
import websockets
from assistdlo.online.foxglove_input import TeleopServer
from assistdlo.params import load_params
cert, key = sys.argv[1], sys.argv[2]
server = TeleopServer.from_params(load_params(), port=0, tls_cert=open(cert, "rb").read(), tls_key=open(key, "rb").read())
ctx = ssl.create_default_context(cafile=cert)
ctx.check_hostname = False
async def info():
    async with websockets.connect(f"wss://127.0.0.1:{server.port}", subprotocols=["foxglove.sdk.v1"],
                                  ssl=ctx, open_timeout=20) as ws:
        return json.loads(await asyncio.wait_for(ws.recv(), 20))
print(server.url.split(":")[0], json.dumps(asyncio.run(info())["capabilities"]))
server.close()
"""


@pytest.mark.skipif(__import__("shutil").which("openssl") is None, reason="needs the openssl command")
def test_tls_serves_wss_with_the_given_certificate(tmp_path):
    import subprocess
    import sys

    cert, key = tmp_path / "c.pem", tmp_path / "k.pem"
    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-subj", "/CN=localhost",
                    "-days", "1", "-keyout", str(key), "-out", str(cert)], check=True, capture_output=True)
    # in a child interpreter: run in-process, pytest then failed at session end with a CPython
    # SystemError ("AST constructor recursion depth mismatch") after the TLS handshake
    out = subprocess.run([sys.executable, "-c", _TLS_SCRIPT, str(cert), str(key)], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    scheme, caps = out.stdout.split(" ", 1)
    assert scheme == "wss" and "clientPublish" in json.loads(caps)
