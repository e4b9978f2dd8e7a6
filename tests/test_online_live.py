"""The live Foxglove server: a WebSocket client subscribes and receives the rope cloud."""

from __future__ import annotations

import asyncio
import base64
import json
import struct
import threading

import numpy as np
import pytest

from assistdlo.errors import InputError
from assistdlo.online.live import LiveServer
from assistdlo.online.session import run_sim_session
from assistdlo.params import load_params


def _message_class(schema_name: str, schema_b64: str):
    """Protobuf class of an advertised channel from its FileDescriptorSet."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64))
    pool = descriptor_pool.DescriptorPool()
    for fd in fds.file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


async def _receive_one(url: str, topic: str, timeout_s: float) -> tuple[dict, bytes]:
    import websockets

    async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"],
                                  open_timeout=timeout_s) as ws:
        channel = None
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while True:
            try:
                raw = await asyncio.wait_for(ws.recv(), 1.0)
            except asyncio.TimeoutError:
                if loop.time() > deadline:
                    raise
                if channel is not None:  # the server may not have registered it yet: retry
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                        {"id": channel["id"], "channelId": channel["id"]}]}))
                continue
            if isinstance(raw, bytes):
                if channel is not None and raw[0] == 0x01:  # MessageData
                    sub_id, _log_time = struct.unpack_from("<IQ", raw, 1)
                    assert sub_id == channel["id"]
                    return channel, raw[13:]
                continue
            msg = json.loads(raw)
            if msg.get("op") == "advertise" and channel is None:
                for ch in msg["channels"]:
                    if ch["topic"] == topic:
                        channel = ch
                        # subscription id = channel id (foxglove.sdk.v1 keys subscriptions
                        # by channel; foxglove.websocket.v1 accepts any id)
                        sub = {"id": ch["id"], "channelId": ch["id"]}
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [sub]}))


@pytest.mark.slow
def test_client_receives_the_fine_rope_cloud_of_a_sim_session():
    params = load_params(overrides={"online": {"sim_width_px": 320, "sim_height_px": 180}})
    server = LiveServer.from_params(params, port=0)
    assert server.host == "127.0.0.1" and server.port > 0
    got: dict = {}

    def client():
        try:
            got["result"] = asyncio.run(_receive_one(server.url, "/rope/fine", 60.0))
        except Exception as err:
            got["error"] = err

    th = threading.Thread(target=client)
    th.start()
    try:
        # simulated time runs at a fraction of real time here; the client subscribes
        # while the session publishes a new cloud after every perception result
        res = run_sim_session(params, mode="va", duration_s=3.0, live=server, handle_signals=False,
                              cameras=("left", "right", "main"))
    finally:
        th.join(timeout=90)
        server.close()
    assert "error" not in got, got.get("error")
    channel, payload = got["result"]
    assert channel["schemaName"] == "foxglove.PointCloud" and channel["encoding"] == "protobuf"
    cloud = _message_class(channel["schemaName"], channel["schema"]).FromString(payload)
    assert cloud.frame_id == "world" and cloud.point_stride == 12
    pts = np.frombuffer(cloud.data, dtype="<f4").reshape(-1, 3)  # (N, 3)
    assert len(pts) > 10
    # rope points lie on the table (radius 6.35 mm), within the scene's 0.9 m rope extent
    assert np.all(np.abs(pts[:, 2] - 0.0064) < 0.02)
    assert np.ptp(pts[:, :2], axis=0).max() < 0.95
    assert res.stats.perceived["left"] > 0


def test_server_binds_loopback_by_default_and_rejects_bad_ports():
    params = load_params()
    with pytest.raises(InputError, match=r"port must be in 0\.\.65535"):
        LiveServer.from_params(params, port=70000)
    server = LiveServer.from_params(params, port=0)
    try:
        assert server.url.startswith("ws://127.0.0.1:")
    finally:
        server.close()
        server.close()  # idempotent


def test_non_loopback_host_prints_one_warning_line(capfd):
    # issue 16 case 5: `--host 0.0.0.0` for the live server gave no warning
    from assistdlo.online.live import is_loopback

    params = load_params()
    server = LiveServer.from_params(params, port=0)
    try:
        assert not server.exposed
    finally:
        server.close()
    assert capfd.readouterr().err == ""
    server = LiveServer.from_params(params, host="0.0.0.0", port=0)
    try:
        assert server.exposed
    finally:
        server.close()
    err = capfd.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"warning: the Foxglove live view on 0.0.0.0:{server.port} "
                                                   "is unauthenticated")
    assert [is_loopback(h) for h in ("127.0.0.1", "127.5.0.1", "::1", "[::1]", "localhost", "0.0.0.0",
                                     "192.168.1.4", "example.org")] == [True] * 5 + [False] * 3


def test_a_rope_wholly_out_of_view_still_shows_its_remembered_points():
    # no seen point (empty), three remembered ones: the live view keeps publishing them
    from assistdlo.types import RopeState

    params = load_params()
    server = LiveServer.from_params(params, port=0)
    remembered = np.array([[0.4, 0.0, 0.01], [0.41, 0.0, 0.01], [0.42, 0.0, 0.01]])
    rope = RopeState(stamp=1.0, coarse=np.zeros((0, 3)), fine=np.zeros((0, 3)),
                     remembered=remembered, remembered_age_s=np.array([0.5, 1.0, 2.0]))
    stop = threading.Event()

    def feed():
        t = 2.0
        while not stop.is_set():
            server.update(t, rope, {}, {}, "sa-cbf", rope_stale=True)
            t += 0.05
            stop.wait(0.05)

    feeder = threading.Thread(target=feed, daemon=True)
    feeder.start()
    try:
        channel, payload = asyncio.run(_receive_one(server.url, "/rope/remembered", 20.0))
    finally:
        stop.set()
        feeder.join(5)
        server.close()
    cloud = _message_class(channel["schemaName"], channel["schema"]).FromString(payload)
    assert len(cloud.data) == 3 * cloud.point_stride


def test_the_live_view_meshes_the_barrier_of_each_new_rope_state():
    # the SA-CBF barrier surface goes out at replay.barrier_mesh_rate_hz, once per rope state
    from assistdlo.assist.barrier import HeightFieldBarrier
    from assistdlo.types import RopeState

    params = load_params()
    server = LiveServer.from_params(params, port=0)
    pts = np.column_stack([np.linspace(0.3, 0.6, 20), np.zeros(20), np.full(20, 0.0064)])  # (20, 3) m
    barrier = HeightFieldBarrier.from_params(pts, params)
    try:
        for t, stamp in ((1.0, 0.95), (1.5, 0.95), (2.0, 1.9)):
            server.update(t, RopeState(stamp=stamp, coarse=pts, fine=pts), {}, {}, "sa-cbf",
                          rope_stale=False, barrier=barrier)
            if t == 1.0:
                assert (server._last_mesh, server._mesh_version) == (1.0, 0.95)
        assert (server._last_mesh, server._mesh_version) == (2.0, 1.9)  # 1.5 s: same rope, no new mesh
    finally:
        server.close()
