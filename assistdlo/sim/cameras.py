"""Pinhole cameras of the synthetic scenes: intrinsics, poses and the wrist-camera rig.

Frames
------
* Camera poses are ``T_world_camera`` (4, 4) of the optical frame: x right, y down,
  z forward (REP 103 ``_optical``).
* The end effector (EE) frame follows the Franka convention: z is the gripper's approach
  axis (pointing down at the table when grasping from above). A wrist camera is rigidly
  mounted on the hand with a fixed hand-eye transform ``T_ee_camera``: its optical axis is
  parallel to the approach axis and its centre is offset by ``SimParams.hand_eye_*_m``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial.transform import Rotation

from assistdlo.errors import InputError
from assistdlo.params import SimParams
from assistdlo.types import Pose

if TYPE_CHECKING:  # pragma: no cover
    from assistdlo.sim.scene import Scene

__all__ = [
    "T_ee_camera",
    "check_intrinsics",
    "check_transform",
    "default_ee_poses",
    "ee_pose_above",
    "intrinsics",
    "look_at",
    "main_camera_pose",
    "wrist_camera_pose",
]


def intrinsics(width: int = 640, height: int = 360, hfov_deg: float = 87.0) -> np.ndarray:
    """Pinhole intrinsics ``K`` (3, 3) in pixels, square pixels, principal point at the centre.

    Pixel ``(u, v)`` = (column, row); pixel centres are at integer coordinates (OpenCV).
    """
    for name, v in (("width", width), ("height", height)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v <= 0:
            raise InputError(f"{name} must be a positive integer (pixels), got {v!r}")
    if not (np.isfinite(hfov_deg) and 0.0 < hfov_deg < 180.0):
        raise InputError(f"hfov_deg must be in (0, 180) degrees, got {hfov_deg!r}")
    f = 0.5 * width / np.tan(0.5 * np.deg2rad(hfov_deg))
    return np.array([[f, 0.0, 0.5 * (width - 1)], [0.0, f, 0.5 * (height - 1)], [0.0, 0.0, 1.0]])


def check_intrinsics(K: object, name: str = "K") -> np.ndarray:
    """Validate pinhole intrinsics: finite ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``, fx, fy > 0."""
    arr = np.asarray(K, dtype=np.float64)
    if arr.shape != (3, 3):
        raise InputError(f"{name} must have shape (3, 3), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must be finite, got {arr.tolist()}")
    if (not (arr[0, 0] > 0 and arr[1, 1] > 0) or arr[0, 1] != 0 or arr[1, 0] != 0
            or not np.allclose(arr[2], [0.0, 0.0, 1.0])):
        raise InputError(
            f"{name} must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0, got {arr.tolist()}"
        )
    return arr


def check_transform(T: object, name: str = "T_world_camera") -> np.ndarray:
    """Validate a rigid transform: finite (4, 4), orthonormal rotation, last row (0, 0, 0, 1)."""
    arr = np.asarray(T, dtype=np.float64)
    if arr.shape != (4, 4):
        raise InputError(f"{name} must have shape (4, 4), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must be finite, got {arr.tolist()}")
    R = arr[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise InputError(f"{name} must have a rotation block (orthonormal, det +1), got {R.tolist()}")
    if not np.allclose(arr[3], [0.0, 0.0, 0.0, 1.0]):
        raise InputError(f"{name} last row must be [0, 0, 0, 1], got {arr[3].tolist()}")
    return arr


def _vec3(name: str, v: object) -> np.ndarray:
    arr = np.asarray(v, dtype=np.float64)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must be a finite 3-vector, got {np.asarray(v).tolist()}")
    return arr


def look_at(eye: object, target: object, up: object = (0.0, 0.0, 1.0)) -> np.ndarray:
    """``T_world_camera`` (4, 4) of an optical frame at ``eye`` looking at ``target``.

    Image x points right and y down with respect to ``up``; when the view direction is
    parallel to ``up`` the world y axis serves as "up" instead (image x = world x for a
    straight-down view).
    """
    e, t, u = _vec3("eye", eye), _vec3("target", target), _vec3("up", up)
    z = t - e
    if np.linalg.norm(z) < 1e-9:
        raise InputError(f"eye and target must differ, both are {e.tolist()}")
    z = z / np.linalg.norm(z)
    x = np.cross(z, u)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, np.array([0.0, 1.0, 0.0]))
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, z])
    T[:3, 3] = e
    return T


def T_ee_camera(params: SimParams | None = None) -> np.ndarray:
    """The fixed hand-eye transform (4, 4): wrist-camera optical frame in the EE frame."""
    p = params or SimParams()
    T = np.eye(4)
    T[:3, 3] = (p.hand_eye_x_m, p.hand_eye_y_m, p.hand_eye_z_m)
    return T


def wrist_camera_pose(ee: Pose, params: SimParams | None = None) -> np.ndarray:
    """``T_world_camera`` (4, 4) of the wrist camera on an end effector at pose ``ee``."""
    if not isinstance(ee, Pose):
        raise InputError(f"ee must be an assistdlo.types.Pose, got {type(ee).__name__}")
    return ee.as_matrix() @ T_ee_camera(params)


def _down_rotation(yaw_rad: float) -> Rotation:
    """EE orientation with z (approach) straight down and x at ``yaw_rad`` in the table plane."""
    return Rotation.from_euler("z", yaw_rad) * Rotation.from_euler("x", np.pi)


def ee_pose_above(
    point_xy: object,
    axis_yaw_rad: float,
    table_height_m: float,
    params: SimParams | None = None,
    camera_height_m: float | None = None,
) -> Pose:
    """EE pose whose wrist camera looks straight down at ``point_xy``.

    Parameters
    ----------
    point_xy : (2,)
        Table point on the optical axis (m).
    axis_yaw_rad : float
        Direction in the table plane (rad) that the image's vertical (v, short) axis follows,
        e.g. the rope's main direction, so a camera sees a short stretch of rope.
    table_height_m : float
    camera_height_m : float, optional
        Optical centre above the table (m); default ``SimParams.wrist_camera_height_m``.
    """
    p = params or SimParams()
    xy = np.asarray(point_xy, dtype=np.float64)
    if xy.shape != (2,) or not np.all(np.isfinite(xy)):
        raise InputError(f"point_xy must be a finite 2-vector, got {np.asarray(point_xy).tolist()}")
    if not np.isfinite(axis_yaw_rad):
        raise InputError(f"axis_yaw_rad must be finite, got {axis_yaw_rad!r}")
    h = p.wrist_camera_height_m if camera_height_m is None else float(camera_height_m)
    if not (np.isfinite(h) and h > 0):
        raise InputError(f"camera_height_m must be positive, got {camera_height_m!r}")
    # with T_ee_camera's identity rotation, image y = EE y = (sin yaw, -cos yaw, 0) for
    # _down_rotation(yaw); it points along the axis for yaw = axis + 90 deg
    rot = _down_rotation(axis_yaw_rad + np.pi / 2)
    R = rot.as_matrix()
    cam_pos = np.array([xy[0], xy[1], table_height_m + h])
    ee_pos = cam_pos - R @ T_ee_camera(p)[:3, 3]
    return Pose(ee_pos, rot.as_quat())


def _principal_axis(points_xy: np.ndarray) -> np.ndarray:
    """Unit main direction (2,) of points, oriented towards +y (the left arm's side)."""
    c = points_xy - points_xy.mean(axis=0)
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    a = vt[0]
    return a if a[1] >= 0 else -a


def default_ee_poses(scene: Scene, params: SimParams | None = None) -> dict[str, Pose]:
    """Left and right EE poses whose wrist cameras each see one half of the rope.

    The rope's xy samples are projected on their principal axis (oriented to +y, the
    left arm's side). Each camera looks straight down from ``wrist_camera_height_m`` above
    the table with the image's short side along the axis; it is centred on the axis so that
    its far image edge reaches ``ee_view_overlap_m`` past the middle of the rope's extent:
    the left camera sees the +y half, the right camera the -y half (plus the overlap),
    together all of a rope shorter than about twice the short image side.
    """
    p = params or SimParams()
    xy = scene.centreline[:, :2]  # (N, 2)
    mean = xy.mean(axis=0)
    a = _principal_axis(xy)
    proj = (xy - mean) @ a  # (N,)
    mid = 0.5 * (float(proj.min()) + float(proj.max()))
    K = intrinsics(p.width_px, p.height_px, p.hfov_deg)
    half_view = p.wrist_camera_height_m * (0.5 * p.height_px) / K[1, 1]  # m on the table
    offset = half_view - p.ee_view_overlap_m
    yaw = float(np.arctan2(a[1], a[0]))
    out: dict[str, Pose] = {}
    for arm, sign in (("left", 1.0), ("right", -1.0)):
        centre = mean + a * (mid + sign * offset)
        out[arm] = ee_pose_above(centre, yaw, scene.table_height_m, p)
    return out


def main_camera_pose(scene: Scene, params: SimParams | None = None) -> np.ndarray:
    """``T_world_camera`` (4, 4) of the fixed main camera: across the table, looking at the rope.

    It stands ``main_camera_back_m`` beyond the rope's centre along +x (facing the robots)
    and ``main_camera_height_m`` above the table, and sees the whole modelled rope.
    """
    p = params or SimParams()
    lo, hi = scene.centreline.min(axis=0), scene.centreline.max(axis=0)
    centre = 0.5 * (lo + hi)
    centre[2] = scene.table_height_m
    eye = centre + np.array([p.main_camera_back_m, 0.0, p.main_camera_height_m])
    return look_at(eye, centre)
