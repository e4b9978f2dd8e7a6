"""Drive a session from Foxglove: client publishing, live parameters and trial services.

:class:`TeleopServer` is the live view (:class:`~assistdlo.online.live.LiveServer`,
same topics) plus the Foxglove WebSocket capabilities a person needs to take
the controls (foxglove-sdk's public server API: ``Capability.ClientPublish``,
``Parameters``, ``Services`` and a ``ServerListener``):

* **client publishing** (JSON encoding): ``geometry_msgs/Twist`` on
  ``teleop.cmd_vel_topic`` (``/cmd_vel``, the Teleop panel's default),
  ``sensor_msgs/Joy`` (Joystick panel, any topic), ``geometry_msgs/PoseStamped``
  / ``PointStamped`` (the 3D panel's publish tool, frame ``world``) and any
  message on ``/teleop/keepalive`` (the ``--ros`` dead-man);
  each goes to the session's :class:`~assistdlo.online.teleop.Teleop`;
* **parameters**: the live names of :mod:`assistdlo.assist.live_params`, each
  set validated by its declared range and acknowledged (status ``Info``) or
  refused (status ``Warning`` with the valid range; nothing changes);
* **services** (``std_srvs/Trigger``-like, JSON ``{}`` in,
  ``{"success": bool, "message": str}`` out): ``start_trial``,
  ``mark_success``, ``mark_failure``, ``reset_rope``, ``emergency_stop``,
  ``release_emergency_stop``;
* ``/teleop/status`` (JSON): the driven arm, grippers, emergency stop, dead-man.

Exposure: control is enabled on a loopback address only, unless
``allow_remote_control`` is given; then the server prints that the Foxglove
protocol has no authentication. TLS (``wss://``) takes the SDK's
``tls_cert``/``tls_key`` (PEM bytes). A server on another address without
``allow_remote_control`` is a view only: it advertises none of the control
capabilities and ignores any client message.
"""

from __future__ import annotations

import json
import math
import sys
import threading
from typing import TYPE_CHECKING, Any

from assistdlo.assist.live_params import current_values
from assistdlo.errors import ConfigError, InputError
from assistdlo.online.live import LiveServer, is_loopback
from assistdlo.online.params import LiveParams
from assistdlo.online.teleop_actions import ACTIONS, session_action
from assistdlo.params import Params
from assistdlo.replay.params import ReplayParams
from assistdlo.types import ArmCommand, Pose, RopeState

if TYPE_CHECKING:
    from assistdlo.assist.barrier import HeightFieldBarrier
    from assistdlo.online.runner import Runner
    from assistdlo.online.teleop import Teleop

__all__ = ["KEEPALIVE_TOPIC", "SERVICES", "TeleopServer"]

#: any message on this topic is a dead-man keep-alive
KEEPALIVE_TOPIC = "/teleop/keepalive"
#: the services (the session actions)
SERVICES = ACTIONS


def _base(schema_name: str) -> str:
    """``geometry_msgs/msg/Twist`` and ``geometry_msgs/Twist`` -> ``geometry_msgs/Twist``."""
    return schema_name.replace("/msg/", "/")


def _xyz(obj: Any, where: str) -> list[float]:
    if not isinstance(obj, dict):
        raise InputError(f"{where} must be an object with x, y, z, got {obj!r:.60}")
    out = []
    for k in "xyz":
        v = obj.get(k, 0.0)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise InputError(f"{where}.{k} must be a finite number, got {v!r:.40}")
        out.append(float(v))
    return out


class TeleopServer(LiveServer):
    """The live view plus teleop input, live parameters and trial services.

    Parameters
    ----------
    live, replay, host, port
        As :class:`~assistdlo.online.live.LiveServer`.
    cmd_vel_topic : str
        Twist topic (``teleop.cmd_vel_topic``).
    allow_remote_control : bool
        Enable control on a non-loopback ``host`` (the protocol has no authentication).
    tls_cert, tls_key : bytes, optional
        PEM certificate and key: serve ``wss://``.
    """

    def __init__(self, live: LiveParams, replay: ReplayParams, cmd_vel_topic: str,
                 host: str | None = None, port: int | None = None, *,
                 allow_remote_control: bool = False, tls_cert: bytes | None = None,
                 tls_key: bytes | None = None) -> None:
        if (tls_cert is None) != (tls_key is None):
            raise InputError("TLS needs both a certificate and a key (--tls-cert and --tls-key)")
        import foxglove
        from foxglove.websocket import Capability

        exposed = not is_loopback(live.host if host is None else host)
        self.control = not exposed or bool(allow_remote_control)
        self.cmd_vel_topic = cmd_vel_topic
        self.tls = tls_cert is not None
        self.runner: Runner | None = None
        self.teleop: Teleop | None = None
        self._channels_in: dict[tuple[int, int], tuple[str, str, str]] = {}
        self._lock = threading.Lock()
        #: messages handled per kind and refused (bad or unsupported), for reports and tests
        self.received: dict[str, int] = {}
        #: status messages sent to clients: (level, text)
        self.statuses: list[tuple[str, str]] = []
        caps = [Capability.ClientPublish, Capability.Parameters, Capability.Services] if self.control else []
        options = {"capabilities": caps, "server_listener": _Listener(self), "supported_encodings": ["json"],
                   "services": self._services() if self.control else None,
                   "tls_cert": tls_cert, "tls_key": tls_key}
        super().__init__(live, replay, host=host, port=port, server_options=options)
        self._teleop_status = foxglove.Channel("/teleop/status", message_encoding="json", context=self._ctx)
        self._last_teleop_status = -math.inf
        if self.exposed and self.control:
            print(f"warning: Foxglove control is enabled on {self.host}:{self.port}: the Foxglove "
                  "WebSocket protocol has no authentication, so anyone who can reach this address "
                  "can drive the robot" + ("" if self.tls else " (and traffic is unencrypted: "
                                           "--tls-cert/--tls-key serve wss://)"),
                  file=sys.stderr, flush=True)

    @classmethod
    def from_params(cls, params: Params, host: str | None = None, port: int | None = None, *,
                    cmd_vel_topic: str | None = None, **kwargs: Any) -> TeleopServer:
        """The server configured by ``[live]``, ``[replay]`` and ``[teleop]`` (``cmd_vel_topic`` overrides it)."""
        topic = params.teleop.cmd_vel_topic if cmd_vel_topic is None else cmd_vel_topic
        return cls(params.live, params.replay, topic, host, port, **kwargs)

    @property
    def url(self) -> str:
        return f"{'wss' if self.tls else 'ws'}://{self.host}:{self.port}"

    # ------------------------------------------------------------------ binding
    def attach(self, runner: Runner, teleop: Teleop | None) -> None:
        """Bind to the session (its :class:`~assistdlo.online.runner.Runner` and Teleop)."""
        self.runner, self.teleop = runner, teleop
        if teleop is not None and teleop.on_mode is None:
            teleop.on_mode = self.next_mode

    def next_mode(self) -> None:
        """Cycle the assistance mode (the gamepad's mode button)."""
        self.call("mode")

    def status(self, level: str, text: str) -> None:
        """Send a status message to every client (``info``, ``warning`` or ``error``)."""
        from foxglove.websocket import StatusLevel

        self.statuses.append((level, text))
        server = self._server
        if server is not None:
            server.publish_status(text, {"info": StatusLevel.Info, "warning": StatusLevel.Warning,
                                         "error": StatusLevel.Error}[level])

    def _count(self, key: str) -> None:
        with self._lock:
            self.received[key] = self.received.get(key, 0) + 1

    # ------------------------------------------------------------------ parameters
    def values(self) -> dict[str, Any]:
        """The live parameters' values (pending accepted changes included)."""
        r = self.runner
        if r is None:
            return {}
        params, mode, pending = r.upcoming()
        scripted = pending.get("online.scripted_operator", r.robot.scripted)
        return current_values(params, mode, scripted)

    def set_parameter(self, name: str, value: Any) -> bool:
        """Validate and request one change; acknowledged or refused with a status message."""
        if self.runner is None:
            self.status("warning", f"refused {name} = {value!r}: the session has not started")
            return False
        try:
            stored = self.runner.set_param(name, value)
        except (ConfigError, InputError) as err:
            self.status("warning", f"refused {name} = {value!r}: {err}")
            self._count("params_refused")
            return False
        self.status("info", f"set {name} = {stored!r} (from the next control tick; logged on /trial/events)")
        self._count("params_set")
        self.publish_parameters()  # every subscribed client sees it (a gamepad's mode press too)
        return True

    def parameters(self, names: list[str] | None = None) -> list[Any]:
        from foxglove.websocket import Parameter, ParameterType

        out = []
        for name, value in self.values().items():
            if names and name not in names:
                continue
            if isinstance(value, float):
                out.append(Parameter(name, value=value, type=ParameterType.Float64))
            else:
                out.append(Parameter(name, value=value))
        return out

    def publish_parameters(self) -> None:
        server = self._server
        if server is not None:
            server.publish_parameter_values(self.parameters())

    # ------------------------------------------------------------------ services
    def _services(self) -> list[Any]:
        from foxglove.websocket import Service, ServiceSchema

        return [Service(name, schema=ServiceSchema("std_srvs/srv/Trigger"), handler=self._service_handler(name))
                for name in SERVICES]

    def _service_handler(self, name: str):
        def handler(request: Any) -> bytes:
            ok, message = self.call(name)
            return json.dumps({"success": ok, "message": message}).encode()

        return handler

    def call(self, name: str) -> tuple[bool, str]:
        """Run action ``name`` (a service, also a key): ``(success, message)``, sent as a status too."""
        self._count(f"service:{name}")
        ok, message = session_action(self.runner, self.teleop, name)
        self.status("info" if ok else "warning", message if ok else f"{name}: {message}")
        return ok, message

    # ------------------------------------------------------------------ client messages
    def advertised(self, client_id: int, channel_id: int, topic: str, schema_name: str, encoding: str) -> None:
        if not self.control:
            return
        with self._lock:
            self._channels_in[(client_id, channel_id)] = (topic, _base(schema_name), encoding)
        known = ("geometry_msgs/Twist", "sensor_msgs/Joy", "geometry_msgs/PoseStamped", "geometry_msgs/PointStamped")
        if topic != KEEPALIVE_TOPIC and _base(schema_name) not in known:
            self.status("warning", f"ignoring client topic {topic!r}: schema {schema_name!r} is not one of "
                                   f"{', '.join(known)} (or {KEEPALIVE_TOPIC})")
        elif _base(schema_name) == "geometry_msgs/Twist" and topic != self.cmd_vel_topic:
            self.status("warning", f"ignoring Twist on {topic!r}: the hand follows {self.cmd_vel_topic!r}")

    def unadvertised(self, client_id: int, channel_id: int) -> None:
        with self._lock:
            self._channels_in.pop((client_id, channel_id), None)

    def message(self, client_id: int, channel_id: int, data: bytes) -> None:
        """One client message: decode (JSON) and feed the teleop."""
        if not self.control or self.teleop is None:
            self._count("ignored")
            return
        with self._lock:
            ch = self._channels_in.get((client_id, channel_id))
        if ch is None:
            self._count("ignored")
            return
        topic, schema, encoding = ch
        try:
            if encoding != "json":
                raise InputError(f"encoding {encoding!r} is not supported (use json)")
            msg = json.loads(bytes(data))
            if not isinstance(msg, dict):
                raise InputError("a message must be a JSON object")
            self._dispatch(topic, schema, msg)
        except (InputError, ValueError, TypeError) as err:
            self._count("refused")
            self.status("warning", f"refused a message on {topic!r} ({schema}): {err}")

    def _dispatch(self, topic: str, schema: str, msg: dict) -> None:
        tp = self.teleop
        if topic == KEEPALIVE_TOPIC:
            tp.keep_alive()
            self._count("keepalive")
        elif schema == "geometry_msgs/Twist":
            if topic != self.cmd_vel_topic:
                self._count("ignored")
                return
            lin = _xyz(msg.get("linear", {}), "linear")
            ang = _xyz(msg.get("angular", {}), "angular")
            tp.twist(lin, ang[2])
            self._count("twist")
        elif schema == "sensor_msgs/Joy":
            axes, buttons = msg.get("axes", []), msg.get("buttons", [])
            if not isinstance(axes, list) or not isinstance(buttons, list):
                raise InputError("Joy axes and buttons must be lists")
            tp.joy([float(a) for a in axes], [int(b) for b in buttons])
            self._count("joy")
        elif schema in ("geometry_msgs/PoseStamped", "geometry_msgs/PointStamped"):
            frame = str(msg.get("header", {}).get("frame_id", "")).lstrip("/")
            if frame not in ("", self.world_frame):
                raise InputError(f"a goal must be in frame {self.world_frame!r} (set the 3D panel's "
                                 f"display frame), got {frame!r}")
            point = (_xyz(msg.get("pose", {}).get("position", {}), "pose.position")
                     if schema.endswith("PoseStamped") else _xyz(msg.get("point", {}), "point"))
            if tp.goal(point):
                self.status("warning", f"goal {point} is outside the workspace: clamped into it")
            self._count("goal")
        else:
            self._count("ignored")

    # ------------------------------------------------------------------ publishing
    def update(self, t: float, rope: RopeState | None, commands: dict[str, ArmCommand],
               humans: dict[str, Pose], mode: str, rope_stale: bool,
               barrier: HeightFieldBarrier | None = None) -> None:
        super().update(t, rope, commands, humans, mode, rope_stale, barrier=barrier)
        tp = self.teleop
        if tp is None or t - self._last_teleop_status < 1.0 / self.live.pose_rate_hz:
            return
        self._last_teleop_status = t
        grippers = {a: c.gripper_closed for a, c in sorted(commands.items())}
        self._teleop_status.log(json.dumps({
            "t": t, "arm": tp.arm, "grippers": grippers, "emergency_stop": tp.stopped,
            "input_live": tp.live(t), "deadman": tp.deadman, "last_input": tp.last_input,
        }).encode(), log_time=round(t * 1e9))


class _Listener:
    """foxglove-sdk ServerListener callbacks -> :class:`TeleopServer` (called on the SDK's threads)."""

    def __init__(self, server: TeleopServer) -> None:
        self.s = server

    def on_subscribe(self, client: Any, channel: Any) -> None:
        return None

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        return None

    def on_client_advertise(self, client: Any, channel: Any) -> None:
        self.s.advertised(client.id, channel.id, channel.topic, channel.schema_name or "", channel.encoding)

    def on_client_unadvertise(self, client: Any, client_channel_id: int) -> None:
        self.s.unadvertised(client.id, client_channel_id)

    def on_message_data(self, client: Any, client_channel_id: int, data: bytes) -> None:
        self.s.message(client.id, client_channel_id, data)

    def on_get_parameters(self, client: Any, param_names: list[str], request_id: str | None = None) -> list:
        return self.s.parameters(param_names)

    def on_set_parameters(self, client: Any, parameters: list, request_id: str | None = None) -> list:
        for p in parameters:
            self.s.set_parameter(p.name, p.get_value())
        return self.s.parameters()

    def on_parameters_subscribe(self, param_names: list[str]) -> None:
        return None

    def on_parameters_unsubscribe(self, param_names: list[str]) -> None:
        return None

    def on_connection_graph_subscribe(self) -> None:
        return None

    def on_connection_graph_unsubscribe(self) -> None:
        return None

    def on_playback_control_request(self, playback_control_request: Any) -> None:
        return None
