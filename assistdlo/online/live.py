"""Live visual assistance: a Foxglove WebSocket server streaming the running session.

It publishes with the very schemas and topics of replay's MCAP
(:class:`assistdlo.io.foxglove_out.ReplayMcapWriter`, whose methods it reuses):
``/rope/fine``, ``/rope/coarse`` and ``/rope/remembered`` (``foxglove.PointCloud``), ``/assist/scene``
(ghost targets and the SA-CBF barrier surface, ``foxglove.SceneUpdate``),
``/assist/<arm>/command`` and ``/assist/<arm>/human`` (``foxglove.PoseInFrame``),
``/tf`` (``foxglove.FrameTransforms``), plus the main camera on
``/main_camera/image`` (``foxglove.RawImage``, rgb8) and ``/assist/status``
(JSON: mode, flags, rope age, ``rope_stale``).

Watch it: open Foxglove (app or https://app.foxglove.dev), "Open connection",
``ws://127.0.0.1:8765``; add a 3D panel (frame ``world``) and an Image panel.
The server binds to ``127.0.0.1`` unless told otherwise (``--host``); any
other address prints a one-line warning on stderr: the WebSocket stream has
no authentication or encryption, so anyone who can reach the address can watch
(use an SSH tunnel to a loopback server instead).

To take the controls from the same window (client publishing, live
parameters, trial services) see :class:`~assistdlo.online.foxglove_input.TeleopServer`
and ``docs/drive-it-yourself.md``.

Publishing is rate-limited so the 100 Hz control thread only pays for it a
few times per second: rope clouds when a new perception result arrived, poses
at ``live.pose_rate_hz``, the scene at ``replay.scene_rate_hz`` and the
barrier mesh at ``replay.barrier_mesh_rate_hz``.
"""

from __future__ import annotations

import ipaddress
import json
import sys
from typing import TYPE_CHECKING, Any

import numpy as np

from assistdlo.assist.arbitration import REASONS
from assistdlo.errors import BackendUnavailable, InputError
from assistdlo.io.foxglove_out import ReplayMcapWriter, _ts
from assistdlo.online.params import LiveParams
from assistdlo.params import Params
from assistdlo.replay.params import ReplayParams
from assistdlo.types import ArmCommand, CameraFrame, Pose, RopeState

if TYPE_CHECKING:
    from assistdlo.assist.barrier import HeightFieldBarrier

__all__ = ["LiveServer", "is_loopback"]


def is_loopback(host: str) -> bool:
    """True for a loopback bind address (``127.0.0.0/8``, ``::1``, ``localhost``)."""
    name = host.strip().strip("[]")
    if name.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(name).is_loopback
    except ValueError:
        return False  # a host name or an interface address: reachable from elsewhere


def _ns(t: float) -> int:
    return round(t * 1e9)


class LiveServer(ReplayMcapWriter):
    """Foxglove WebSocket server for one live session.

    Parameters
    ----------
    live : LiveParams
        Bind address, port and pose rate (``[live]``).
    replay : ReplayParams
        Scene and barrier-mesh rates and the mesh grid (``[replay]``, as replay's MCAP).
    host : str, optional
        Bind address (default ``live.host``, loopback).
    port : int, optional
        TCP port (default ``live.port``; 0 picks a free one).
    world_frame : str
    server_options : dict, optional
        Further ``foxglove.start_server`` keywords (capabilities, a server
        listener, services, TLS): :class:`~assistdlo.online.foxglove_input.TeleopServer`.
    """

    def __init__(self, live: LiveParams, replay: ReplayParams, host: str | None = None,
                 port: int | None = None, world_frame: str = "world",
                 server_options: dict[str, Any] | None = None) -> None:
        super().__init__("/dev/null", world_frame, reason_names=REASONS)
        try:
            import foxglove
        except ImportError as err:  # pragma: no cover - a dependency
            raise BackendUnavailable("the live view needs foxglove-sdk: pip install foxglove-sdk") from err
        self.live, self.replay = live, replay
        host = live.host if host is None else host
        port = live.port if port is None else int(port)
        if not 0 <= port <= 65535:
            raise InputError(f"port must be in 0..65535, got {port}")
        self._ctx = foxglove.Context()
        try:
            self._server = foxglove.start_server(name="assistdlo", host=host, port=port,
                                                 context=self._ctx, **(server_options or {}))
        except Exception as err:
            raise InputError(f"cannot start the Foxglove server on {host}:{port}: {err}") from err
        self.host = host
        self.port = int(self._server.port)
        #: the server is reachable from other machines (warned about on stderr)
        self.exposed = not is_loopback(host)
        if self.exposed:
            print(f"warning: the Foxglove live view on {host}:{self.port} is unauthenticated and "
                  "unencrypted: anyone who can reach it can watch the session (bind 127.0.0.1 and "
                  "use an SSH tunnel)", file=sys.stderr, flush=True)
        self._status = foxglove.Channel("/assist/status", message_encoding="json", context=self._ctx)
        self._last_rope_stamp: float | None = None
        self._last_remembered = -np.inf
        self._last_pose = self._last_scene = self._last_mesh = -np.inf
        self._mesh_version: Any = None

    @classmethod
    def from_params(cls, params: Params, host: str | None = None, port: int | None = None,
                    **kwargs: Any) -> LiveServer:
        """The live view configured by ``[live]`` and ``[replay]``."""
        return cls(params.live, params.replay, host, port, **kwargs)

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    # ReplayMcapWriter's file handling is not used: the context goes to the server
    def __enter__(self) -> LiveServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ content
    def image(self, frame: CameraFrame) -> None:
        """The main camera image (``foxglove.RawImage``, rgb8) and its pose on /tf."""
        from foxglove.messages import RawImage

        t_ns = _ns(frame.stamp)
        frame_id = f"{frame.camera}_camera_color_optical_frame"
        h, w = frame.rgb.shape[:2]
        msg = RawImage(timestamp=_ts(t_ns), frame_id=frame_id, width=w, height=h, encoding="rgb8",
                       step=3 * w, data=np.ascontiguousarray(frame.rgb).tobytes())
        self._log(f"/{frame.camera}_camera/image", "RawImage", msg, t_ns)
        self.transforms(t_ns, [(self.world_frame, frame_id, frame.T_world_camera)])

    def update(self, t: float, rope: RopeState | None, commands: dict[str, ArmCommand],
               humans: dict[str, Pose], mode: str, rope_stale: bool,
               barrier: HeightFieldBarrier | None = None) -> None:
        """Publish what changed at control time ``t`` (called every tick)."""
        t_ns = _ns(t)
        fresh = rope is not None and not rope.is_empty and rope.stamp != self._last_rope_stamp
        # a rope wholly out of view still shows what memory keeps of it (/rope/remembered)
        held = (rope is not None and rope.is_empty and len(rope.remembered) > 0
                and t - self._last_remembered >= 1.0 / self.live.pose_rate_hz)
        if fresh or held:
            self._last_rope_stamp, self._last_remembered = rope.stamp, t
            self.rope(t_ns, rope)
        if t - self._last_pose >= 1.0 / self.live.pose_rate_hz:
            self._last_pose = t
            for arm in sorted(commands):
                cmd = commands[arm]
                self.command(t_ns, cmd, humans.get(arm, cmd.pose))
            flags = sorted({f for c in commands.values() for f in c.flags})
            age = None if rope is None or rope.is_empty else round(float(rope.age(t)), 3)
            self._status.log(json.dumps({"t": t, "mode": mode, "rope_stale": bool(rope_stale),
                                         "rope_age_s": age, "flags": flags}).encode(), log_time=t_ns)
        if t - self._last_scene >= 1.0 / self.replay.scene_rate_hz:
            self._last_scene = t
            mesh = None
            if (barrier is not None and rope is not None and len(rope.coarse)
                    and t - self._last_mesh >= 1.0 / self.replay.barrier_mesh_rate_hz
                    and rope.stamp != self._mesh_version):
                from assistdlo.replay.session import barrier_mesh

                mesh = barrier_mesh(barrier, rope.coarse, self.replay)
                self._last_mesh, self._mesh_version = t, rope.stamp
            if mesh is not None or barrier is None:
                self.scene(t_ns, {a: c.target for a, c in commands.items()}, mesh)
            else:
                self._scene_targets_only(t_ns, commands)

    def _scene_targets_only(self, t_ns: int, commands: dict[str, ArmCommand]) -> None:
        """Ghost targets without touching the barrier entity (kept from its last update)."""
        from foxglove.messages import (
            Color,
            CubePrimitive,
            SceneEntity,
            SceneEntityDeletion,
            SceneEntityDeletionType,
            SceneUpdate,
            Vector3,
        )

        from assistdlo.io.foxglove_out import _GHOST_RGBA, _GHOST_SIZE_M, _pose

        entities, deletions = [], []
        for arm in sorted(commands):
            target = commands[arm].target
            if target is None:
                deletions.append(SceneEntityDeletion(timestamp=_ts(t_ns), id=f"ghost_{arm}",
                                                     type=SceneEntityDeletionType.MatchingId))
                continue
            r, g, b, a = _GHOST_RGBA.get(arm, (0.5, 0.5, 0.5, 0.5))
            sx, sy, sz = _GHOST_SIZE_M
            cube = CubePrimitive(pose=_pose(target), size=Vector3(x=sx, y=sy, z=sz),
                                 color=Color(r=r, g=g, b=b, a=a))
            entities.append(SceneEntity(timestamp=_ts(t_ns), frame_id=self.world_frame,
                                        id=f"ghost_{arm}", cubes=[cube]))
        self._log("/assist/scene", "SceneUpdate", SceneUpdate(deletions=deletions, entities=entities),
                  t_ns)

    def close(self) -> None:
        """Stop the server (idempotent)."""
        server, self._server = getattr(self, "_server", None), None
        if server is not None:
            server.stop()
