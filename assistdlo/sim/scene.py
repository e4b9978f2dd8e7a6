"""Seeded synthetic RGB-D rope scenes with exact ground truth.

>>> from assistdlo.sim.scene import make_scene, default_ee_poses, wrist_camera_pose, intrinsics, render
>>> scene = make_scene("Blue", "knot", seed=3)
>>> K = intrinsics(640, 360)
>>> view = render(scene, wrist_camera_pose(default_ee_poses(scene)["left"]), K, camera="left")
>>> view.frame.rgb.shape, view.depth_mm.dtype
((360, 640, 3), dtype('uint16'))

A scene is a rope piece (``SimParams.visible_length_m`` of one of the ropes in
``data/ropes.toml``; the rest of the real 2-4 m rope is assumed out of view) resting on
a textured table, with a few distractor boxes/cylinders. :func:`render` ray-casts it
through a pinhole camera (see :mod:`assistdlo.sim.raster`), shades it (Lambertian on the
tube normal, so the rope looks round, plus a faint braid pattern), adds sensor noise
and returns the ground truth: which pixels show the rope and which centreline samples
are visible. Same arguments give byte-identical outputs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from assistdlo.errors import InputError, format_choices
from assistdlo.params import SimParams, Workspace
from assistdlo.ropes import Rope, get_rope
from assistdlo.sim import raster, sensor
from assistdlo.sim.cameras import (
    T_ee_camera,
    check_intrinsics,
    check_transform,
    default_ee_poses,
    ee_pose_above,
    intrinsics,
    look_at,
    main_camera_pose,
    wrist_camera_pose,
)
from assistdlo.sim.centreline import SHAPES, crossings_over_under, make_centreline
from assistdlo.sim.props import (
    Distractor,
    bake_contact_shadows,
    make_distractors,
    make_table_texture,
)
from assistdlo.types import CameraFrame

__all__ = [
    "SHAPES",
    "Distractor",
    "Scene",
    "T_ee_camera",
    "View",
    "crossings_over_under",
    "default_ee_poses",
    "ee_pose_above",
    "intrinsics",
    "look_at",
    "main_camera_pose",
    "make_centreline",
    "make_scene",
    "render",
    "tube_surface_depth",
    "wrist_camera_pose",
]


@dataclass(frozen=True, eq=False)
class Scene:
    """A rope resting on a table, with distractors; everything in the world frame (m).

    Attributes
    ----------
    rope : Rope
    shape : {'straight', 's_curve', 'knot'}
    centreline : ndarray, shape (N, 3)
        Centre of the rope tube, uniformly spaced (<= ``centreline_spacing_m``), read-only.
    radius_m : float
    table_height_m : float
    distractors : tuple[Distractor, ...]
    seed : int
    crossings : ndarray, shape (C, 2), int
        ``(over, under)`` centreline indices at self-crossings (knot only).
    table_texture : ndarray, shape (T, T, 3), uint8
        Texture of the table square, row = world y, column = world x.
    table_centre_xy : tuple[float, float]
    table_size_m : float
    floor_drop_m : float
    """

    rope: Rope
    shape: str
    centreline: np.ndarray
    radius_m: float
    table_height_m: float
    distractors: tuple[Distractor, ...]
    seed: int
    crossings: np.ndarray
    table_texture: np.ndarray
    table_centre_xy: tuple[float, float]
    table_size_m: float
    floor_drop_m: float

    @property
    def length_m(self) -> float:
        """3D arc length of the centreline (m)."""
        return float(np.linalg.norm(np.diff(self.centreline, axis=0), axis=1).sum())


@dataclass(frozen=True, eq=False)
class View:
    """One rendered camera view with its ground truth.

    Attributes
    ----------
    frame : CameraFrame
        ``rgb`` uint8 (H, W, 3); ``depth_m`` float32 (H, W), NaN where invalid.
    depth_mm : ndarray, shape (H, W), uint16
        Millimetres, 0 = invalid (a 16UC1 depth topic).
    mask : ndarray, shape (H, W), bool
        Pixels where the rope is the front-most surface (noise-free).
    centreline_px : ndarray, shape (N, 2), float
        Pixel coordinates ``(u, v)`` of the centreline samples; NaN behind the camera.
    centreline_visible : ndarray, shape (N,), bool
        In the image, in front of the camera and not occluded (z-buffer test).
    depth_true_m : ndarray, shape (H, W), float32
        Noise-free z-buffer depth, NaN where no surface was hit.
    """

    frame: CameraFrame
    depth_mm: np.ndarray
    mask: np.ndarray
    centreline_px: np.ndarray
    centreline_visible: np.ndarray
    depth_true_m: np.ndarray


def _int_arg(name: str, v: object, minimum: int) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < minimum:
        raise InputError(f"{name} must be an integer >= {minimum}, got {v!r}")
    return int(v)


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def make_scene(
    rope: str = "Blue",
    shape: str = "s_curve",
    seed: int = 0,
    params: SimParams | None = None,
    centre_xy: tuple[float, float] = (0.45, 0.0),
    n_distractors: int = 3,
    *,
    length_m: float | None = None,
    table_height_m: float | None = None,
) -> Scene:
    """Generate a seeded scene.

    Parameters
    ----------
    rope : str
        A rope of ``data/ropes.toml`` (colour, diameter).
    shape : {'straight', 's_curve', 'knot'}
    seed : int
        Same ``(rope, shape, seed, params, ...)`` give an identical scene.
    params : SimParams, optional
    centre_xy : (float, float)
        Centre of the rope's xy bounding box (m, world).
    n_distractors : int
    length_m : float, optional
        Length of the modelled rope piece (m); default ``params.visible_length_m``.
    table_height_m : float, optional
        Default ``Workspace().table_height_m``.
    """
    p = params or SimParams()
    if not isinstance(rope, str):
        raise InputError(f"rope must be a rope name (str), got {rope!r}")
    rope_obj = get_rope(rope)
    if shape not in SHAPES:
        raise InputError(f"unknown shape {shape!r}; valid shapes are {format_choices(SHAPES)}")
    seed = _int_arg("seed", seed, 0)
    n_distractors = _int_arg("n_distractors", n_distractors, 0)
    cxy = np.asarray(centre_xy, dtype=np.float64)
    if cxy.shape != (2,) or not np.all(np.isfinite(cxy)):
        raise InputError(f"centre_xy must be 2 finite numbers (m), got {centre_xy!r}")
    length = p.visible_length_m if length_m is None else length_m
    if not (isinstance(length, (int, float)) and np.isfinite(length) and length > 0):
        raise InputError(f"length_m must be a positive finite length (m), got {length_m!r}")
    if shape == "knot" and length < p.knot_min_length_diameters * rope_obj.diameter_m:
        raise InputError(
            f"length_m={length!r} is too short for a loose knot of rope {rope!r}: the knot needs "
            f">= {p.knot_min_length_diameters * rope_obj.diameter_m:.3f} m "
            f"({p.knot_min_length_diameters:g} diameters)"
        )
    h = Workspace().table_height_m if table_height_m is None else table_height_m
    if not np.isfinite(h):
        raise InputError(f"table_height_m must be finite, got {table_height_m!r}")
    rng = np.random.default_rng([seed, SHAPES.index(shape)])
    yaw = np.deg2rad(rng.uniform(-p.max_yaw_deg, p.max_yaw_deg))
    centreline = make_centreline(
        shape, float(length), rope_obj.radius_m, rng,
        spacing_m=p.centreline_spacing_m,
        lift_diameters=p.knot_lift_diameters,
        bump_sigma_diameters=p.knot_bump_sigma_diameters,
        table_height_m=float(h), centre_xy=(float(cxy[0]), float(cxy[1])), yaw_rad=float(yaw),
    )
    crossings = crossings_over_under(centreline, rope_obj.radius_m)
    distractors = make_distractors(rng, centreline, rope_obj.colour_rgb, n_distractors, p)
    texture = bake_contact_shadows(make_table_texture(rng, p), (float(cxy[0]), float(cxy[1])),
                                   p.table_size_m, centreline, rope_obj.radius_m, distractors, p)
    return Scene(
        rope=rope_obj, shape=shape, centreline=_readonly(centreline), radius_m=rope_obj.radius_m,
        table_height_m=float(h), distractors=distractors, seed=seed,
        crossings=_readonly(crossings), table_texture=_readonly(texture),
        table_centre_xy=(float(cxy[0]), float(cxy[1])), table_size_m=p.table_size_m,
        floor_drop_m=p.floor_drop_m,
    )


def render(
    scene: Scene,
    T_world_camera: np.ndarray,
    K: np.ndarray,
    *,
    width: int = 640,
    height: int = 360,
    stamp: float = 0.0,
    camera: str = "left",
    seed: int = 0,
    params: SimParams | None = None,
) -> View:
    """Render one RGB-D view of ``scene`` and its ground truth.

    Parameters
    ----------
    scene : Scene
    T_world_camera : ndarray, shape (4, 4)
        Optical-frame pose (x right, y down, z forward).
    K : ndarray, shape (3, 3)
        Intrinsics for a ``width x height`` image.
    stamp : float
        Copied into the frame (s).
    camera : str
        Copied into the frame.
    seed : int
        Seed of the sensor noise (colour noise, depth noise, edge dropouts).
    params : SimParams, optional

    Returns
    -------
    View

    Notes
    -----
    Shading and sensor noise: see :mod:`assistdlo.sim.sensor`. Depth noise is
    ``N(0, (depth_noise_m * z^2)^2)`` with z in metres (0.16 mm std at 0.4 m), then
    rounded to ``depth_scale_m``, with dropouts on depth edges.
    """
    p = params or SimParams()
    if not isinstance(scene, Scene):
        raise InputError(f"scene must be a Scene from make_scene, got {type(scene).__name__}")
    T = check_transform(T_world_camera, "T_world_camera")
    K = check_intrinsics(K, "K")
    width = _int_arg("width", width, 1)
    height = _int_arg("height", height, 1)
    seed = _int_arg("seed", seed, 0)
    if not np.isfinite(stamp):
        raise InputError(f"stamp must be finite, got {stamp!r}")
    buf = raster.cast(scene, T, K, width, height, p.rope_sphere_spacing_radii)
    rng = np.random.default_rng(seed)

    rgb_u8 = sensor.shade_rgb(scene, buf, p, T, K, height, width, rng)
    z = buf.depth.reshape(height, width)
    depth_mm = sensor.depth_sensor(z, p, rng)
    depth_m = np.where(depth_mm > 0, depth_mm * np.float32(p.depth_scale_m), np.float32(np.nan))
    finite = np.isfinite(z)

    # --- ground truth
    owner = buf.owner.reshape(height, width)
    mask = owner == raster.ROPE
    px, visible = _centreline_truth(scene, T, K, width, height, z, owner, p)
    frame = CameraFrame(stamp=float(stamp), camera=camera, rgb=rgb_u8, depth_m=depth_m, K=K,
                        T_world_camera=T)
    depth_true = np.where(finite, z, np.nan).astype(np.float32)
    return View(frame=frame, depth_mm=depth_mm, mask=mask, centreline_px=px,
                centreline_visible=visible, depth_true_m=depth_true)


def tube_surface_depth(scene: Scene, T_world_camera: np.ndarray) -> np.ndarray:
    """Depth (N,) of the rope tube's front surface on the ray through each centreline sample.

    A ray meeting the tube axis at angle alpha enters the tube ``r / sin(alpha)`` before the
    axis (sin clipped at 0.5, where the rope points nearly at the camera). Samples behind
    the camera get NaN.
    """
    T = check_transform(T_world_camera, "T_world_camera")
    R, C = T[:3, :3], T[:3, 3]
    cam = (scene.centreline - C) @ R  # (N, 3) camera frame
    tang = np.gradient(scene.centreline, axis=0) @ R  # (N, 3) camera frame
    tang /= np.linalg.norm(tang, axis=1, keepdims=True)
    dist = np.linalg.norm(cam, axis=1)
    ray = cam / dist[:, None]
    sin_a = np.linalg.norm(np.cross(ray, tang), axis=1)
    z = cam[:, 2] * (1.0 - scene.radius_m / (np.maximum(sin_a, 0.5) * dist))
    return np.where(cam[:, 2] > 0, z, np.nan)


def _centreline_truth(scene, T, K, width, height, z, owner, p):
    """Projected centreline ``(N, 2)`` and per-sample visibility ``(N,)``."""
    R, C = T[:3, :3], T[:3, 3]
    cam = (scene.centreline - C) @ R  # (N, 3) camera frame
    front = cam[:, 2] > 1e-6
    px = np.full((len(cam), 2), np.nan)
    uvw = cam[front] @ K.T
    px[front] = uvw[:, :2] / uvw[:, 2:3]
    iu = np.floor(np.nan_to_num(px[:, 0], nan=-1.0) + 0.5).astype(np.int64)
    iv = np.floor(np.nan_to_num(px[:, 1], nan=-1.0) + 0.5).astype(np.int64)
    inside = front & (iu >= 0) & (iu < width) & (iv >= 0) & (iv < height)
    visible = np.zeros(len(cam), dtype=bool)
    k = np.flatnonzero(inside)
    if len(k):
        z_surface = tube_surface_depth(scene, T)[k]
        zb = z[iv[k], iu[k]]
        ok = (owner[iv[k], iu[k]] == raster.ROPE) & \
             (zb >= z_surface - p.visibility_tol_radii * scene.radius_m)
        visible[k[ok]] = True
    return px, visible
