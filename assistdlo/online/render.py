"""Offscreen RGB-D rendering of the MuJoCo scene into :class:`CameraFrame`.

MuJoCo cameras look along their local -z with y up; our optical frames (REP 103
``_optical``) have x right, y down, z forward, so
``R_world_optical = R_world_mjcam @ diag(1, -1, -1)``. MuJoCo maps the vertical
field of view ``fovy`` onto the image height with square pixels, so
``fy = fx = (H / 2) / tan(fovy / 2)`` and the principal point is the image centre,
``cx = (W - 1) / 2``, ``cy = (H - 1) / 2`` in the convention where pixel ``u`` has
its centre at ``u`` (OpenCV's). The depth buffer is linearised to metres along
the optical axis (as ``mujoco.Renderer`` does) and quantised to
``params.sim.depth_scale_m`` (a 16UC1 depth camera); the background (no surface
nearer than the far plane) is NaN.

Rendering uses OpenGL; on a headless machine set ``MUJOCO_GL=osmesa``
(Debian ``libosmesa6``). One renderer is bound to the thread that created it.
Rendering holds the GIL for tens of milliseconds, so the real-time simulator
renders each camera in its own child process (:class:`RenderProcess`), like a
camera driver, which also quantises the frame as the sensor delivers it
(:func:`quantise_frame`), so the control thread only receives finished frames.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from typing import Any

import numpy as np

from assistdlo.errors import AssistDLOError, BackendUnavailable, SystemLibraryMissing
from assistdlo.online.priority import lower_priority
from assistdlo.sysdeps import require
from assistdlo.types import CameraFrame, Pose

__all__ = ["CameraRenderer", "RenderProcess", "camera_intrinsics", "optical_pose", "quantise_frame"]

_MJ_TO_OPTICAL = np.diag([1.0, -1.0, -1.0])


def _mujoco():
    """MuJoCo, set up for offscreen rendering (a missing package or library is one clear error)."""
    os.environ.setdefault("MUJOCO_GL", "osmesa")
    os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
    return require("mujoco")


def quantise_frame(frame: CameraFrame, depth_scale_m: float) -> CameraFrame:
    """The frame as a 16UC1 camera + ROS transport delivers it.

    Depth is rounded to whole ``depth_scale_m`` units and decoded like
    ``decode_depth`` (uint16 * float32 scale, 0 = NaN); the pose goes through a
    translation + quaternion as on ``/tf``.
    """
    d = frame.depth_m
    units = np.zeros(d.shape, dtype=np.uint16)
    ok = np.isfinite(d)
    units[ok] = np.clip(np.rint(d[ok] / depth_scale_m), 0, 65535).astype(np.uint16)
    depth = units.astype(np.float32) * np.float32(depth_scale_m)
    depth[units == 0] = np.nan
    T = Pose.from_matrix(frame.T_world_camera).as_matrix()
    return CameraFrame(frame.stamp, frame.camera, frame.rgb, depth, frame.K, T)


def camera_intrinsics(fovy_deg: float, width: int, height: int) -> np.ndarray:
    """Pinhole K (3, 3) of a MuJoCo camera with vertical field of view ``fovy_deg``."""
    f = 0.5 * height / np.tan(0.5 * np.deg2rad(fovy_deg))
    return np.array([[f, 0.0, 0.5 * (width - 1)], [0.0, f, 0.5 * (height - 1)], [0.0, 0.0, 1.0]])


def optical_pose(cam_xpos: np.ndarray, cam_xmat: np.ndarray) -> np.ndarray:
    """T_world_camera (4, 4) of the optical frame from MuJoCo's camera pose."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(cam_xmat, dtype=np.float64).reshape(3, 3) @ _MJ_TO_OPTICAL
    T[:3, 3] = cam_xpos
    return T


class CameraRenderer:
    """Render named cameras of a model into :class:`CameraFrame` objects.

    Parameters
    ----------
    model : mujoco.MjModel
    width, height : int
        Image size in pixels.
    depth_scale_m : float
        Depth quantisation step (metres); 0 disables it.
    camera_names : dict[str, str]
        Our camera name ('left', 'right', 'main') -> MuJoCo camera name.
    """

    def __init__(self, model: Any, width: int, height: int, depth_scale_m: float,
                 camera_names: dict[str, str]) -> None:
        mujoco = _mujoco()
        self._mj = mujoco
        self.model = model
        self.width, self.height = int(width), int(height)
        self.depth_scale_m = float(depth_scale_m)
        self.camera_names = dict(camera_names)
        self._cam_id = {
            ours: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, theirs)
            for ours, theirs in self.camera_names.items()
        }
        self._K = {
            ours: camera_intrinsics(float(model.cam_fovy[cid]), self.width, self.height)
            for ours, cid in self._cam_id.items()
        }
        try:
            self._renderer = mujoco.Renderer(model, self.height, self.width)
        except Exception as err:
            if os.environ.get("MUJOCO_GL") == "osmesa" and "OSMesa" in str(err):
                raise SystemLibraryMissing(
                    "MuJoCo's offscreen rendering (MUJOCO_GL=osmesa) cannot load the system library "
                    "libOSMesa.so: install the Debian/Ubuntu package libosmesa6 with 'sudo make "
                    "sysdeps' (or: sudo apt-get install -y libosmesa6)") from err
            raise BackendUnavailable(
                f"MuJoCo offscreen rendering failed with MUJOCO_GL={os.environ.get('MUJOCO_GL')!r}: "
                f"{err}. On a headless Debian machine: apt-get install libosmesa6 and set "
                "MUJOCO_GL=osmesa"
            ) from err
        extent = float(model.stat.extent)
        self._near = float(model.vis.map.znear) * extent
        self._far = float(model.vis.map.zfar) * extent
        self._rgb = np.empty((self.height, self.width, 3), dtype=np.uint8)
        self._depth = np.empty((self.height, self.width), dtype=np.float32)

    def K(self, camera: str) -> np.ndarray:
        """Intrinsics (3, 3) of ``camera``."""
        return self._K[camera].copy()

    def render(self, data: Any, camera: str, stamp: float) -> CameraFrame:
        """Render ``camera`` for the kinematic state in ``data`` (mj_kinematics/mj_forward done)."""
        mujoco = self._mj
        r = self._renderer
        cid = self._cam_id[camera]
        r.update_scene(data, camera=cid)
        mujoco.mjr_render(r._rect, r._scene, r._mjr_context)  # one pass for colour and depth
        mujoco.mjr_readPixels(self._rgb, self._depth, r._rect, r._mjr_context)
        rgb = np.flipud(self._rgb).copy()
        zbuf = np.flipud(self._depth).astype(np.float64)
        # MuJoCo renders with reversed Z: undo its projection as mujoco.Renderer does.
        zfar, znear = np.float32(self._far), np.float32(self._near)
        c_coef = np.float32(-0.5) * (-(zfar + znear) / (zfar - znear)) - np.float32(0.5)
        d_coef = np.float32(-0.5) * (-(np.float32(2) * zfar * znear) / (zfar - znear))
        with np.errstate(divide="ignore"):
            depth = d_coef / (zbuf + c_coef)
        depth[~(depth < 0.999 * self._far)] = np.nan  # background
        if self.depth_scale_m > 0:
            depth = np.round(depth / self.depth_scale_m) * self.depth_scale_m
        T = optical_pose(data.cam_xpos[cid], data.cam_xmat[cid])
        return CameraFrame(stamp, camera, rgb, depth.astype(np.float32), self._K[camera].copy(), T)

    def close(self) -> None:
        """Free the GL context (call it: MuJoCo's finaliser can fail at interpreter exit)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __enter__(self) -> CameraRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _frame_views(buf: Any, n_slots: int, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """The (n_slots, H, W, 3) uint8 colour and (n_slots, H, W) float32 depth slots in ``buf``."""
    n_rgb = n_slots * height * width * 3
    rgb = np.ndarray((n_slots, height, width, 3), dtype=np.uint8, buffer=buf)
    depth = np.ndarray((n_slots, height, width), dtype=np.float32, buffer=buf, offset=n_rgb)
    return rgb, depth


def _render_main(xml: str, width: int, height: int, depth_scale_m: float,
                 camera_names: dict[str, str], conn: Any, shm_name: str,
                 n_slots: int, nice: int, policy: str) -> None:  # pragma: no cover - child
    import signal
    from multiprocessing import shared_memory

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent shuts the driver down
    lower_priority(nice, policy)  # a camera driver yields the CPU to the control loop
    try:
        mujoco = _mujoco()
        model = mujoco.MjModel.from_xml_string(xml)
        data = mujoco.MjData(model)
        renderer = CameraRenderer(model, width, height, depth_scale_m, camera_names)
    except AssistDLOError as err:  # the parent raises it: one line, no child traceback
        conn.send(("error", type(err).__name__, str(err)))
        return
    shm = shared_memory.SharedMemory(name=shm_name)
    rgb_slots, depth_slots = _frame_views(shm.buf, n_slots, width, height)
    conn.send("ready")
    try:
        while True:
            msg = conn.recv()
            if msg is None:
                break
            slot, camera, stamp, qpos, mocap_pos, mocap_quat = msg
            data.qpos[:] = qpos
            data.mocap_pos[:] = mocap_pos
            data.mocap_quat[:] = mocap_quat
            mujoco.mj_kinematics(model, data)
            mujoco.mj_camlight(model, data)
            f = quantise_frame(renderer.render(data, camera, stamp), depth_scale_m)
            rgb_slots[slot] = f.rgb
            depth_slots[slot] = f.depth_m
            conn.send((slot, f.stamp, f.camera, f.K, f.T_world_camera))  # a few hundred bytes
    except (EOFError, KeyboardInterrupt, OSError):  # the parent went away: stop quietly
        pass
    finally:
        renderer.close()
        del rgb_slots, depth_slots
        shm.close()


class RenderProcess:
    """A child process that renders frames of the scene ``xml`` (a simulated camera driver).

    :meth:`request` sends a kinematic snapshot and returns at once; :meth:`poll`
    returns the frames finished so far, already quantised (:func:`quantise_frame`).
    The child renders one request at a time (a request while busy waits in the
    pipe) into a slot of a shared-memory ring and sends only the slot number and
    the frame's metadata: a 640x360 RGB-D frame (1.6 MB) through a pipe needs
    the child to be scheduled for every 64 kB the parent reads, which on a
    loaded machine stalled the control thread for ~100 ms per frame. The
    simulator runs one process per camera so the cameras render in parallel,
    each at its own rate.

    Parameters
    ----------
    xml : str
        The scene (MJCF).
    width, height : int
        Image size in pixels.
    depth_scale_m : float
        Depth unit of the simulated 16UC1 sensor.
    camera_names : dict[str, str]
        Our camera name -> MuJoCo camera name.
    max_pending : int
        Requests in flight at most (:attr:`pending` must stay below it before
        :meth:`request`); the ring has one slot more, so a slot is rewritten
        only after :meth:`poll` has copied its frame out.
    nice : int
        Niceness the child adds to itself, so the control loop wins the CPU.
    policy : {"normal", "batch", "idle"}
        The child's scheduling policy (see :func:`~assistdlo.online.priority.lower_priority`).
    """

    def __init__(self, xml: str, width: int, height: int, depth_scale_m: float,
                 camera_names: dict[str, str], max_pending: int = 2, nice: int = 0,
                 policy: str = "normal") -> None:
        from multiprocessing import shared_memory

        ctx = mp.get_context("spawn")
        self.width, self.height = int(width), int(height)
        self.max_pending = int(max_pending)
        self._n_slots = self.max_pending + 1
        self._shm = shared_memory.SharedMemory(
            create=True, size=self._n_slots * self.height * self.width * (3 + 4))
        self._rgb, self._depth = _frame_views(self._shm.buf, self._n_slots, self.width, self.height)
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(
            target=_render_main,
            args=(xml, self.width, self.height, depth_scale_m, camera_names, child, self._shm.name,
                  self._n_slots, int(nice), policy),
            daemon=True, name="assistdlo-render-" + "-".join(sorted(camera_names)),
        )
        self._proc.start()
        child.close()
        self.pending = 0
        self._seq = 0
        self._ready = False

    def wait_ready(self, timeout_s: float = 60.0) -> None:
        """Block until the child has built its renderer (call before the clock starts)."""
        if self._ready:
            return
        try:
            if not self._conn.poll(timeout_s):
                raise BackendUnavailable(f"the render process did not start within {timeout_s:.0f} s")
            msg = self._conn.recv()
        except (EOFError, OSError) as err:
            raise BackendUnavailable(
                "the render process exited while starting; a script that runs a real-time "
                "session must guard its entry point with `if __name__ == \"__main__\":` "
                "(multiprocessing 'spawn' re-imports the main module)") from err
        if isinstance(msg, tuple) and msg and msg[0] == "error":  # the child could not render
            _kind, name, text = msg
            raise (SystemLibraryMissing if name == "SystemLibraryMissing" else BackendUnavailable)(text)
        if msg != "ready":  # pragma: no cover - protocol error
            raise BackendUnavailable(f"render process sent {msg!r} instead of 'ready'")
        self._ready = True

    def request(self, camera: str, stamp: float, data: Any) -> None:
        """Ask for a frame of ``camera`` at ``stamp`` for the state in ``data`` (never blocks)."""
        if self.pending >= self.max_pending:
            raise BackendUnavailable(
                f"render process: {self.pending} requests in flight, at most {self.max_pending}")
        slot = self._seq % self._n_slots
        self._seq += 1
        self._conn.send((slot, camera, stamp, data.qpos.copy(), data.mocap_pos.copy(),
                         data.mocap_quat.copy()))
        self.pending += 1

    def poll(self) -> list[CameraFrame]:
        """The frames finished since the last call (copied out of the ring)."""
        out = []
        while self.pending and self._conn.poll():
            slot, stamp, camera, K, T = self._conn.recv()
            self.pending -= 1
            out.append(CameraFrame(stamp, camera, self._rgb[slot].copy(), self._depth[slot].copy(), K, T))
        return out

    def close(self) -> None:
        if self._proc.is_alive():
            try:
                self._conn.send(None)
            except (BrokenPipeError, OSError):
                pass
            self._proc.join(timeout=5.0)
            if self._proc.is_alive():
                self._proc.terminate()
                self._proc.join(timeout=2.0)
        self._conn.close()
        if self._shm is not None:
            del self._rgb, self._depth
            self._shm.close()
            self._shm.unlink()
            self._shm = None
