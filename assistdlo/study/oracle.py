"""``oracle`` perception of the in-silico study: ground truth + noise + field-of-view cropping, as frames.

The oracle does not bypass the perception pipeline: it *replaces the renderer*.
Each wrist frame is drawn from the simulator's true rope (its joint polyline,
densely resampled, each point jittered by ``insilico.oracle_noise_m`` per frame,
seeded) as seen by the real wrist camera (MuJoCo's camera pose and intrinsics):
the table plane as a flat colour at its true depth, the rope as discs of its
projected radius in its colour at its surface depth, nearest last. What leaves
the camera's view is cropped by the image bounds; nothing else occludes. The
frames then go through the same recorder, segmenter, pipeline and replay as
rendered ones, so ``assistdlo replay --mode recorded`` reproduces an oracle
trial exactly, and the log says which perception made it (``/trial/meta``
``perception``). Cost: about a millisecond per 320x180 frame, against the
OpenGL (osmesa) render's tens.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

from assistdlo.online.render import camera_intrinsics, optical_pose
from assistdlo.online.sim import CAMERA_NAMES, MujocoSim
from assistdlo.params import Params
from assistdlo.sim.centreline import resample_polyline
from assistdlo.types import CameraFrame

__all__ = ["OracleCamera"]

_TABLE_RGB = (135, 110, 80)  # the MJCF table's mean wood colour
_SHIFT = 4                    # cv2 sub-pixel bits for disc centres and radii
_NOT_DRAWN = -np.inf          # the depth canvas where no disc landed (a disc's depth is finite)


@lru_cache(maxsize=4)
def _rays(K_bytes: bytes, width: int, height: int) -> np.ndarray:
    """Camera-frame ray directions with z = 1, (H, W, 3)."""
    K = np.frombuffer(K_bytes, dtype=np.float64).reshape(3, 3)
    uu, vv = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    d = np.stack([(uu - K[0, 2]) / K[0, 0], (vv - K[1, 2]) / K[1, 1], np.ones_like(uu)], axis=-1)
    d.setflags(write=False)
    return d


class OracleCamera:
    """``frame_source(camera, t)`` for :class:`~assistdlo.online.simrobot.SimRobot`.

    Parameters
    ----------
    sim : MujocoSim
    width_px, height_px : int
        Frame size (``online.sim_width_px/height_px``).
    noise_m : float
        Per-point Gaussian noise (``insilico.oracle_noise_m``).
    seed : int
    """

    def __init__(self, sim: MujocoSim, width_px: int, height_px: int, noise_m: float, seed: int = 0) -> None:
        import mujoco

        self._mj = mujoco
        self.sim = sim
        self.width, self.height = int(width_px), int(height_px)
        self.noise_m = float(noise_m)
        self._rng = np.random.default_rng(seed)
        m = sim.model
        self._cid = {ours: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, theirs)
                     for ours, theirs in CAMERA_NAMES.items()}
        self._K = {c: camera_intrinsics(float(m.cam_fovy[i]), self.width, self.height)
                   for c, i in self._cid.items()}
        self.radius_m = sim.rope_radius_m()
        self.rope_rgb = tuple(int(v) for v in sim.spec.rope.colour_rgb)
        self.table_z = float(sim.spec.table_height_m)
        self._table_rgb = np.empty((self.height, self.width, 3), dtype=np.uint8)
        self._table_rgb[...] = _TABLE_RGB
        self._black_rgb = np.zeros_like(self._table_rgb)
        self._rope_rgb_image = np.empty_like(self._table_rgb)
        self._rope_rgb_image[...] = self.rope_rgb
        self._canvas = np.empty((self.height, self.width), dtype=np.float32)  # the discs' depths, per frame

    @classmethod
    def from_params(cls, sim: MujocoSim, params: Params, seed: int = 0) -> OracleCamera:
        """The oracle of a study trial's parameters."""
        return cls(sim, params.online.sim_width_px, params.online.sim_height_px, params.insilico.oracle_noise_m,
                   seed)

    def __call__(self, camera: str, stamp: float) -> CameraFrame:
        mj, sim = self._mj, self.sim
        mj.mj_kinematics(sim.model, sim.data)
        cid = self._cid[camera]
        K = self._K[camera]
        T = optical_pose(sim.data.cam_xpos[cid].copy(), sim.data.cam_xmat[cid].copy())
        R, C = T[:3, :3], T[:3, 3]
        rays = _rays(K.tobytes(), self.width, self.height)  # (H, W, 3), camera frame
        dz = rays @ R[2]  # world z component of each ray per unit camera depth
        with np.errstate(divide="ignore", invalid="ignore"):
            depth = ((self.table_z - C[2]) / dz).astype(np.float32)
        depth[~(depth > 0)] = np.nan
        rgb = self._table_rgb.copy()
        rgb = cv2.copyTo(self._black_rgb, np.isnan(depth).view(np.uint8), rgb)  # no table there: black
        pts = resample_polyline(sim.rope_polyline(), 0.5 * self.radius_m)
        pts = pts + self._rng.normal(0.0, self.noise_m, pts.shape)
        pc = (pts - C) @ R  # (N, 3) camera frame
        z = pc[:, 2]
        ok = z > 0.02
        pc, z = pc[ok], z[ok]
        uv = pc[:, :2] / z[:, None] * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
        rad = K[0, 0] * self.radius_m / z
        inside = ((uv[:, 0] > -rad) & (uv[:, 0] < self.width + rad) & (uv[:, 1] > -rad)
                  & (uv[:, 1] < self.height + rad))
        scale = 1 << _SHIFT
        idx = np.flatnonzero(inside)
        idx = idx[np.argsort(-z[idx], kind="stable")]  # far first: the nearest disc is drawn last
        cu, cv_ = (np.rint(uv[idx] * scale).astype(np.int64)).T.tolist()
        rr = np.maximum(np.rint(rad[idx] * scale), scale).astype(np.int64).tolist()
        surface = (z[idx] - self.radius_m).tolist()
        # Each disc is drawn once, into a depth canvas: OpenCV's filled-disc rasteriser picks the
        # same pixels for an image of any type, so the pixels a disc lands on in the canvas are
        # those it would paint in the rgb frame (the rope's colour) and in the depth image (its
        # surface depth, the nearest disc's last). _NOT_DRAWN is no depth a disc can have.
        canvas = self._canvas
        canvas.fill(_NOT_DRAWN)
        for u, v, r, zs in zip(cu, cv_, rr, surface, strict=True):
            cv2.circle(canvas, (u, v), r, zs, -1, cv2.LINE_8, _SHIFT)
        rope = canvas != _NOT_DRAWN
        np.copyto(depth, canvas, where=rope)
        # OpenCV's masked copy: the same bytes as numpy's rgb[rope] = colour, in a fiftieth of the time
        rgb = cv2.copyTo(self._rope_rgb_image, rope.view(np.uint8), rgb)
        return CameraFrame(float(stamp), camera, rgb, depth, K, T)
