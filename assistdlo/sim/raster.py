"""Vectorised ray casting of a scene into a z-buffer: table, floor, distractors and the rope.

Every pixel's ray is ``d = K^-1 (u, v, 1)`` in the camera frame, so its ray parameter
``t`` at a hit *is* the depth along the optical axis. The table top and the floor are
planes; distractors are boxes (slab test) and upright cylinders (side + top cap), cast
only inside their projected bounding boxes; the rope tube is the union of spheres of
radius r swept densely along the centreline (spacing <= r/3, so the ripple of the
union is below 0.1 mm), cast per sphere inside its projected bounding box and merged
per pixel with ``np.minimum.at``. Owners and normals of the nearest hit are kept for
shading.

Per-pixel arrays are planar (one 1D array per component, ``(3, P)``): numpy is an order
of magnitude faster on those than on interleaved ``(P, 3)`` arrays.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

__all__ = ["BACKGROUND", "DISTRACTOR0", "FLOOR", "ROPE", "TABLE", "Buffers", "cast", "edge_map"]

BACKGROUND, TABLE, FLOOR, ROPE, DISTRACTOR0 = 0, 1, 2, 3, 4  # owner ids; distractor k: 4 + k


@dataclass
class Buffers:
    """Noise-free per-pixel results of one cast, ``P = H * W`` row-major pixels.

    Attributes
    ----------
    depth : (P,) float32
        Depth along the optical axis (m), inf where nothing was hit.
    owner : (P,) int16
        BACKGROUND, TABLE, FLOOR, ROPE or DISTRACTOR0 + k.
    normal_world : (3, P) float32
        Unit surface normals (world frame).
    rope_sample : (P,) int64
        Centreline sample whose sphere is the nearest rope hit, -1 elsewhere.
    """

    depth: np.ndarray
    owner: np.ndarray
    normal_world: np.ndarray
    rope_sample: np.ndarray


@lru_cache(maxsize=8)
def _ray_grid(K_bytes: bytes, width: int, height: int) -> np.ndarray:
    """Camera-frame ray directions (3, H * W) with z = 1, row-major pixels; read-only."""
    K = np.frombuffer(K_bytes, dtype=np.float64).reshape(3, 3)
    uu, vv = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    pix = np.stack([uu.ravel(), vv.ravel(), np.ones(uu.size)], axis=0)  # (3, P)
    d = np.linalg.inv(K) @ pix
    d = np.ascontiguousarray(d / d[2:3])
    d.setflags(write=False)
    return d


@lru_cache(maxsize=8)
def _ray_grid32(K_bytes: bytes, width: int, height: int) -> np.ndarray:
    """:func:`_ray_grid` as float32 (for the full-frame plane pass); read-only."""
    d = _ray_grid(K_bytes, width, height).astype(np.float32)
    d.setflags(write=False)
    return d


def _bbox_pixels(corners_cam: np.ndarray, K: np.ndarray, width: int, height: int) -> np.ndarray:
    """Flat pixel indices inside the projected bounding box of 3D points (M, 3), camera frame.

    All pixels when a point is not in front of the camera; none when the box is off-image.
    """
    z = corners_cam[:, 2]
    if np.any(z <= 1e-6):
        return np.arange(width * height)
    uvw = corners_cam @ K.T
    u, v = uvw[:, 0] / z, uvw[:, 1] / z
    u0, u1 = max(int(np.floor(u.min())), 0), min(int(np.ceil(u.max())), width - 1)
    v0, v1 = max(int(np.floor(v.min())), 0), min(int(np.ceil(v.max())), height - 1)
    if u0 > u1 or v0 > v1:
        return np.zeros(0, dtype=np.int64)
    cols = np.arange(u0, u1 + 1)
    rows = np.arange(v0, v1 + 1)
    return (rows[:, None] * width + cols[None, :]).ravel()


def _cast_planes(buf: Buffers, C: np.ndarray, D: np.ndarray, scene) -> None:
    """Table square and the floor below it (world z = const planes)."""
    f32 = np.float32
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_dz = f32(1.0) / D[2]
    h = scene.table_height_m
    t_tab = f32(h - C[2]) * inv_dz
    half = 0.5 * scene.table_size_m
    tx, ty = scene.table_centre_xy
    x = f32(C[0]) + t_tab * D[0]
    y = f32(C[1]) + t_tab * D[1]
    on_table = (t_tab > 0) & (np.abs(x - f32(tx)) <= f32(half)) & (np.abs(y - f32(ty)) <= f32(half))
    t_floor = f32(h - scene.floor_drop_m - C[2]) * inv_dz
    on_floor = ~on_table & (t_floor > 0)
    np.copyto(buf.depth, np.where(on_table, t_tab, np.where(on_floor, t_floor, f32(np.inf))))
    np.copyto(buf.owner, np.where(on_table, TABLE, np.where(on_floor, FLOOR, BACKGROUND)),
              casting="unsafe")
    buf.normal_world[2] = on_table | on_floor


def _cast_distractor(buf, k, obj, C, D, T_cam_world, K, width, height, table_h) -> None:
    """One box or cylinder, inside its projected bounding box."""
    cx, cy = obj.centre_xy
    sx, sy, sz = obj.size_m
    r_xy = 0.5 * float(np.hypot(sx, sy))
    corners = np.array([[cx + a * r_xy, cy + b * r_xy, table_h + c * sz]
                        for a in (-1, 1) for b in (-1, 1) for c in (0, 1)])
    cam = corners @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
    idx = _bbox_pixels(cam, K, width, height)
    if len(idx) == 0:
        return
    c, s = np.cos(obj.yaw_rad), np.sin(obj.yaw_rad)
    Rz_inv = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # world -> local
    o = Rz_inv @ (C - np.array([cx, cy, table_h]))  # (3,)
    d = Rz_inv @ D[:, idx]  # (3, M)
    m = d.shape[1]
    with np.errstate(divide="ignore", invalid="ignore"):
        if obj.kind == "box":
            lo = np.array([-0.5 * sx, -0.5 * sy, 0.0])[:, None]
            hi = np.array([0.5 * sx, 0.5 * sy, sz])[:, None]
            t1, t2 = (lo - o[:, None]) / d, (hi - o[:, None]) / d
            tmin, tmax = np.minimum(t1, t2), np.maximum(t1, t2)
            tmin = np.where(np.isnan(tmin), -np.inf, tmin)
            tmax = np.where(np.isnan(tmax), np.inf, tmax)
            t_near, t_far = tmin.max(axis=0), tmax.min(axis=0)
            hit = (t_near <= t_far) & (t_near > 0)
            axis = np.argmax(tmin, axis=0)
            n_loc = np.zeros((3, m))
            cols = np.arange(m)
            n_loc[axis, cols] = -np.sign(d[axis, cols])
            t = t_near
        else:
            rad = 0.5 * sx
            a = d[0] ** 2 + d[1] ** 2
            b = 2.0 * (o[0] * d[0] + o[1] * d[1])
            cc = o[0] ** 2 + o[1] ** 2 - rad**2
            disc = b * b - 4 * a * cc
            t_side = (-b - np.sqrt(np.maximum(disc, 0.0))) / (2 * a)
            z_side = o[2] + t_side * d[2]
            ok_side = (disc >= 0) & (a > 0) & (t_side > 0) & (z_side >= 0) & (z_side <= sz)
            t_cap = (sz - o[2]) / d[2]
            px, py = o[0] + t_cap * d[0], o[1] + t_cap * d[1]
            ok_cap = (t_cap > 0) & (px * px + py * py <= rad**2) & (o[2] > sz)
            t = np.where(ok_side, t_side, np.inf)
            use_cap = ok_cap & (t_cap < t)
            t = np.where(use_cap, t_cap, t)
            hit = ok_side | ok_cap
            n_loc = np.stack([(o[0] + t * d[0]) / rad, (o[1] + t * d[1]) / rad, np.zeros(m)])
            n_loc = np.where(use_cap, np.array([[0.0], [0.0], [1.0]]), n_loc)
    closer = hit & (t < buf.depth[idx])
    sel = idx[closer]
    buf.depth[sel] = t[closer]
    buf.owner[sel] = DISTRACTOR0 + k
    buf.normal_world[:, sel] = Rz_inv.T @ n_loc[:, closer]  # local -> world


def _sphere_indices(n: int, spacing_m: float, radius_m: float, spacing_radii: float) -> np.ndarray:
    """Centreline samples that carry a sphere: every k-th, k * spacing <= spacing_radii * r,
    and always the last one (the end cap)."""
    k = max(1, int(spacing_radii * radius_m / max(spacing_m, 1e-12)))
    idx = np.arange(0, n, k)
    return idx if idx[-1] == n - 1 else np.append(idx, n - 1)


def _cast_rope(buf, scene, T_cam_world, K, width, height, spacing_radii) -> None:
    """Union of spheres along the centreline; tube normals (tangent part removed).

    Rays are separable for a zero-skew K: ``dx`` depends on the column only and ``dy`` on
    the row only, so each sphere's bounding box is cast as an outer product. Spheres are
    grouped by bounding-box size (powers of two) to keep the boxes tight.
    """
    r = scene.radius_m
    R_cw, t_cw = T_cam_world[:3, :3], T_cam_world[:3, 3]
    cl = scene.centreline
    spacing = float(np.linalg.norm(cl[1] - cl[0])) if len(cl) > 1 else r
    sph = _sphere_indices(len(cl), spacing, r, spacing_radii)
    centres = cl[sph] @ R_cw.T + t_cw  # (n, 3) camera frame
    front = centres[:, 2] > r + 1e-4
    sph, c = sph[front], centres[front]
    if len(sph) == 0:
        return
    fx, fy, cx0, cy0 = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    # projected bbox of each sphere's axis-aligned cube (conservative)
    offs = np.array([[a, b, e] for a in (-r, r) for b in (-r, r) for e in (-r, r)])  # (8, 3)
    q = c[:, None, :] + offs[None]  # (n, 8, 3)
    u = fx * q[..., 0] / q[..., 2] + cx0
    v = fy * q[..., 1] / q[..., 2] + cy0
    u_lo, u_hi, v_lo, v_hi = u.min(axis=1), u.max(axis=1), v.min(axis=1), v.max(axis=1)
    onimg = (u_hi >= 0) & (u_lo <= width - 1) & (v_hi >= 0) & (v_lo <= height - 1)
    u0 = np.clip(np.floor(u_lo), 0, width - 1).astype(np.int64)
    u1 = np.clip(np.ceil(u_hi), 0, width - 1).astype(np.int64)
    v0 = np.clip(np.floor(v_lo), 0, height - 1).astype(np.int64)
    v1 = np.clip(np.ceil(v_hi), 0, height - 1).astype(np.int64)
    bw, bh = u1 - u0 + 1, v1 - v0 + 1
    bucket = np.ceil(np.log2(np.maximum(np.maximum(bw, bh), 1))).astype(int)
    pix_all, sid_all, t_all = [], [], []
    for b in np.unique(bucket[onimg]):
        g = np.flatnonzero(onimg & (bucket == b))
        gw, gh = int(bw[g].max()), int(bh[g].max())
        cols = u0[g, None] + np.arange(gw)  # (m, gw)
        rows = v0[g, None] + np.arange(gh)  # (m, gh)
        dx = ((cols - cx0) / fx)[:, None, :]  # (m, 1, gw)
        dy = ((rows - cy0) / fy)[:, :, None]  # (m, gh, 1)
        gx, gy, gz = (c[g, k][:, None, None] for k in range(3))
        dc = dx * gx + dy * gy + gz  # (m, gh, gw)
        dd = dx * dx + dy * dy + 1.0
        cc = (gx * gx + gy * gy + gz * gz) - r * r
        disc = dc * dc - dd * cc
        ok = (disc >= 0) & (cols <= u1[g, None])[:, None, :] & (rows <= v1[g, None])[:, :, None]
        hit = np.flatnonzero(ok)
        dcf, ddf, discf = dc.ravel()[hit], dd.ravel()[hit], disc.ravel()[hit]
        t_all.append((dcf - np.sqrt(discf)) / ddf)
        m_i, rem = np.divmod(hit, gh * gw)
        r_i, c_i = np.divmod(rem, gw)
        pix_all.append(rows[m_i, r_i] * width + cols[m_i, c_i])
        sid_all.append(g[m_i])
    if not t_all:
        return
    t, pix, sid = np.concatenate(t_all), np.concatenate(pix_all), np.concatenate(sid_all)
    zr = np.full(width * height, np.inf)
    np.minimum.at(zr, pix, t)
    win = np.flatnonzero((t == zr[pix]) & (t < buf.depth[pix]))
    wpix, wsid, wt = pix[win], sid[win], t[win]
    buf.depth[wpix] = wt
    buf.owner[wpix] = ROPE
    buf.rope_sample[wpix] = sph[wsid]
    # tube normal: hit point minus sphere centre, without its tangent component
    tang = np.gradient(cl, axis=0)[sph[wsid]] @ R_cw.T  # (W, 3) camera
    tang /= np.linalg.norm(tang, axis=1, keepdims=True)
    ray = np.stack([(wpix % width - cx0) / fx, (wpix // width - cy0) / fy, np.ones(len(wpix))], axis=1)
    n = wt[:, None] * ray - c[wsid]
    n -= np.einsum("ij,ij->i", n, tang)[:, None] * tang
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    buf.normal_world[:, wpix] = R_cw.T @ n.T  # camera -> world


def cast(scene, T_world_camera: np.ndarray, K: np.ndarray, width: int, height: int,
         sphere_spacing_radii: float = 0.5) -> Buffers:
    """Cast every pixel's ray into ``scene``; nearest hit per pixel (see :class:`Buffers`)."""
    key = np.ascontiguousarray(K, dtype=np.float64).tobytes()
    R_wc, C = T_world_camera[:3, :3], T_world_camera[:3, 3]
    T_cam_world = np.eye(4)
    T_cam_world[:3, :3] = R_wc.T
    T_cam_world[:3, 3] = -R_wc.T @ C
    D = R_wc.astype(np.float32) @ _ray_grid32(key, width, height)  # (3, P) world, cam-z = 1
    n_pix = width * height
    buf = Buffers(
        depth=np.empty(n_pix, dtype=np.float32),
        owner=np.empty(n_pix, dtype=np.int16),
        normal_world=np.zeros((3, n_pix), dtype=np.float32),
        rope_sample=np.full(n_pix, -1, dtype=np.int64),
    )
    _cast_planes(buf, C, D, scene)
    for k, obj in enumerate(scene.distractors):
        _cast_distractor(buf, k, obj, C, D, T_cam_world, K, width, height, scene.table_height_m)
    _cast_rope(buf, scene, T_cam_world, K, width, height, sphere_spacing_radii)
    return buf


def edge_map(depth: np.ndarray, jump_m: float) -> np.ndarray:
    """Pixels (H, W) whose 3x3 neighbourhood spans more than ``jump_m`` of depth."""
    z = np.where(np.isfinite(depth), depth, 1e3).astype(np.float32)
    kernel = np.ones((3, 3), np.uint8)
    return (cv2.dilate(z, kernel) - cv2.erode(z, kernel)) > jump_m
