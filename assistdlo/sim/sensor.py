"""Shading and sensor models of the synthetic RGB-D camera.

Colour: albedo (table texture, flat distractor colours, the rope's colour with a faint
helical braid) times Lambertian shading ``ambient + (1 - ambient) max(n . l, 0)`` on the
surface normal (the tube normal for the rope, so it looks round), a small Gaussian optics
blur, then per-pixel per-channel Gaussian noise.

Depth (a D405/D435-class active stereo sensor): ``z + N(0, (depth_noise_m z^2)^2)``,
rounded to ``depth_scale_m`` (uint16 millimetres); on depth edges (3x3 depth range above
``depth_edge_jump_m``) pixels drop out (0) with probability ``depth_dropout_edge``; depths
outside ``[depth_min_m, depth_max_m]`` are invalid (0).

All noise comes from the numpy Generator passed in, drawn in a fixed order (colour noise,
depth noise, dropouts) over whole frames, so the output is a pure function of the seed.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np
from scipy.special import ndtri

from assistdlo.params import SimParams
from assistdlo.sim import raster

__all__ = ["depth_sensor", "shade_rgb"]

FLOOR_RGB = (72.0, 72.0, 76.0)
BACKGROUND_RGB = (96.0, 98.0, 104.0)


@lru_cache(maxsize=4)
def _gauss_lut(std: float) -> np.ndarray:
    """256 equal-probability quantiles of N(0, std^2) (float32), indexed by a random byte."""
    return (ndtri((np.arange(256) + 0.5) / 256.0) * std).astype(np.float32)


def _light_dir(p: SimParams) -> np.ndarray:
    az, el = np.deg2rad(p.light_azimuth_deg), np.deg2rad(p.light_elevation_deg)
    return np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])


def _braid(scene, buf: raster.Buffers, rope: np.ndarray, p: SimParams) -> np.ndarray:
    """Brightness factor (R,) of rope pixels: phase from arc length and angle around the tube."""
    cl = scene.centreline
    i = buf.rope_sample[rope]
    tang = np.gradient(cl, axis=0)[i]
    tang /= np.linalg.norm(tang, axis=1, keepdims=True)
    side = np.cross(tang, [0.0, 0.0, 1.0])
    side /= np.maximum(np.linalg.norm(side, axis=1, keepdims=True), 1e-12)
    up = np.cross(side, tang)
    n = buf.normal_world[:, rope].T
    phi = np.arctan2(np.einsum("ij,ij->i", n, up), np.einsum("ij,ij->i", n, side))
    s_m = i * (scene.length_m / max(len(cl) - 1, 1))
    pitch = p.braid_pitch_diameters * 2.0 * scene.radius_m
    return 1.0 + p.braid_amplitude * np.cos(2 * np.pi * s_m / pitch + 3.0 * phi)


def _table_homography(scene, T_world_camera: np.ndarray, K: np.ndarray) -> np.ndarray:
    """3x3 map from image pixels (u, v, 1) to table-texture texels (column, row, 1).

    A ray ``D = R K^-1 p`` meets the plane z = h at ``xy = C_xy + (h - C_z) D_xy / D_z``,
    which is projective in ``p``; texels are an affine function of xy.
    """
    R, C = T_world_camera[:3, :3], T_world_camera[:3, 3]
    M = R @ np.linalg.inv(K)
    h = scene.table_height_m
    H_xy = np.vstack([C[0] * M[2] + (h - C[2]) * M[0], C[1] * M[2] + (h - C[2]) * M[1], M[2]])
    inv_texel = scene.table_texture.shape[0] / scene.table_size_m
    x0 = scene.table_centre_xy[0] - 0.5 * scene.table_size_m
    y0 = scene.table_centre_xy[1] - 0.5 * scene.table_size_m
    A = np.array([[inv_texel, 0.0, -x0 * inv_texel - 0.5],
                  [0.0, inv_texel, -y0 * inv_texel - 0.5],
                  [0.0, 0.0, 1.0]])
    return A @ H_xy


def shade_rgb(scene, buf: raster.Buffers, p: SimParams, T_world_camera: np.ndarray,
              K: np.ndarray, height: int, width: int, rng: np.random.Generator) -> np.ndarray:
    """The colour image (H, W, 3) uint8 of a cast (see the module docstring)."""
    owner = buf.owner
    # the table is a plane seen by a pinhole: its texture maps by a homography
    Hm = _table_homography(scene, T_world_camera, K)
    img = cv2.warpPerspective(scene.table_texture, Hm, (width, height),
                              flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                              borderMode=cv2.BORDER_REFLECT).astype(np.float32)
    flat = img.reshape(-1, 3)  # view
    palette = np.zeros((raster.DISTRACTOR0 + len(scene.distractors), 3), dtype=np.float32)
    palette[raster.BACKGROUND] = BACKGROUND_RGB
    palette[raster.FLOOR] = FLOOR_RGB
    palette[raster.ROPE] = scene.rope.colour_rgb
    for k, obj in enumerate(scene.distractors):
        palette[raster.DISTRACTOR0 + k] = obj.colour_rgb
    other = np.flatnonzero(owner != raster.TABLE)
    flat[other] = palette[owner[other]]
    rope = np.flatnonzero(owner == raster.ROPE)
    if len(rope):
        flat[rope] *= _braid(scene, buf, rope, p).astype(np.float32)[:, None]
    light = _light_dir(p).astype(np.float32)
    shade = np.maximum(light @ buf.normal_world, np.float32(0.0))  # (P,) Lambert
    amb = np.float32(p.ambient)
    shade *= np.float32(1.0) - amb
    shade += amb
    shade[owner == raster.BACKGROUND] = 1.0
    img *= shade.reshape(height, width, 1)
    if p.rgb_blur_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), p.rgb_blur_sigma_px)
    noise_bytes = rng.integers(0, 256, img.shape, dtype=np.uint8)
    img += cv2.LUT(noise_bytes, _gauss_lut(float(p.colour_noise_std)))
    np.maximum(img, np.float32(0.0), out=img)
    return cv2.convertScaleAbs(img)  # rounds and saturates at 255


def depth_sensor(z: np.ndarray, p: SimParams, rng: np.random.Generator) -> np.ndarray:
    """Noisy, quantised depth (H, W) uint16 in ``depth_scale_m`` units from true depth ``z``.

    ``z`` (H, W) is the noise-free depth in metres, inf where nothing was hit.
    """
    noise = rng.standard_normal(z.shape, dtype=np.float32)
    dropout = rng.random(z.shape, dtype=np.float32) < np.float32(p.depth_dropout_edge)
    finite = np.isfinite(z)
    zf = np.where(finite, z, 0.0).astype(np.float32)
    sigma = np.float32(p.depth_noise_m) * zf * zf
    units = (zf + noise * sigma) * np.float32(1.0 / p.depth_scale_m)
    valid = finite & (zf >= np.float32(p.depth_min_m)) & (zf <= np.float32(p.depth_max_m))
    valid &= ~(dropout & raster.edge_map(z, p.depth_edge_jump_m))
    out = np.clip(np.rint(units), 1, 65535).astype(np.uint16)
    out[~valid] = 0
    return out
