"""Core data types shared by perception, assistance, replay and the online runner.

Conventions
-----------
* SI units everywhere: metres, seconds, radians.
* Quaternions are ``(x, y, z, w)``, as in :class:`scipy.spatial.transform.Rotation`.
* Frames follow REP 103: the task frame ``world`` has z up; the table is the
  plane ``z = table_height`` (see :class:`assistdlo.params.Workspace`).
* Timestamps (``stamp``) are seconds as float, in the clock of the event source
  (simulated time, ROS time or bag time). Nothing here reads a wall clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from assistdlo.errors import InputError

__all__ = [
    "ARMS",
    "CAMERAS",
    "Arm",
    "ArmCommand",
    "ArmInput",
    "CameraFrame",
    "CameraName",
    "Pose",
    "RopeState",
    "as_points",
]

Arm = Literal["left", "right"]
CameraName = Literal["left", "right", "main"]
ARMS: tuple[Arm, Arm] = ("left", "right")
CAMERAS: tuple[CameraName, CameraName, CameraName] = ("left", "right", "main")


def _finite_vector(name: str, value: object, size: int) -> tuple[np.ndarray, list[float]]:
    """A fresh float64 copy of ``value`` with shape ``(size,)`` and its values as floats.

    Pose construction is on the control hot path (several per arm and step):
    checks run on a Python list, which is several times faster than numpy
    reductions on 3-4 elements.
    """
    arr = np.array(value, dtype=np.float64)
    if arr.shape != (size,):
        raise InputError(f"{name} must have shape ({size},), got shape {arr.shape}")
    vals = arr.tolist()
    if not all(map(math.isfinite, vals)):
        raise InputError(f"{name} must be finite, got {vals}")
    return arr, vals


def as_points(name: str, value: object) -> np.ndarray:
    """Validate and return an ``(N, 3)`` float64 array of finite points.

    Parameters
    ----------
    name : str
        Argument name used in error messages.
    value : array_like, shape (N, 3)
        Points in metres. ``N`` may be zero.
    """
    arr = np.asarray(value, dtype=np.float64)
    if arr.size == 0:
        return np.zeros((0, 3))
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(f"{name} must have shape (N, 3), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.count_nonzero(~np.isfinite(arr).all(axis=1)))
        raise InputError(f"{name} must be finite, got {bad} row(s) with NaN or inf")
    return arr


@dataclass(frozen=True)
class Pose:
    """A rigid pose in the task frame.

    Attributes
    ----------
    position : ndarray, shape (3,)
        Metres.
    quaternion : ndarray, shape (4,)
        Unit quaternion ``(x, y, z, w)``; normalised on construction.
    """

    position: np.ndarray
    quaternion: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 1.0]))

    def __post_init__(self) -> None:
        p, _ = _finite_vector("Pose.position", self.position, 3)
        q, qv = _finite_vector("Pose.quaternion", self.quaternion, 4)
        n = math.sqrt(qv[0] * qv[0] + qv[1] * qv[1] + qv[2] * qv[2] + qv[3] * qv[3])
        if n < 1e-9:
            raise InputError(f"Pose.quaternion must be non-zero, got {qv}")
        if n != 1.0:
            q /= n
        p.setflags(write=False)
        q.setflags(write=False)
        object.__setattr__(self, "position", p)
        object.__setattr__(self, "quaternion", q)

    @classmethod
    def identity(cls) -> Pose:
        """The pose at the origin with no rotation."""
        return cls(np.zeros(3))

    def as_matrix(self) -> np.ndarray:
        """Homogeneous transform, shape (4, 4)."""
        from scipy.spatial.transform import Rotation

        T = np.eye(4)
        T[:3, :3] = Rotation.from_quat(self.quaternion).as_matrix()
        T[:3, 3] = self.position
        return T

    @classmethod
    def from_matrix(cls, T: np.ndarray) -> Pose:
        """Build from a homogeneous transform of shape (4, 4)."""
        from scipy.spatial.transform import Rotation

        T = np.asarray(T, dtype=np.float64)
        if T.shape != (4, 4):
            raise InputError(f"T must have shape (4, 4), got shape {T.shape}")
        return cls(T[:3, 3], Rotation.from_matrix(T[:3, :3]).as_quat())


@dataclass(frozen=True)
class CameraFrame:
    """One RGB-D frame of one camera, with its calibration and pose at ``stamp``.

    Attributes
    ----------
    stamp : float
        Capture time, seconds.
    camera : {'left', 'right', 'main'}
        Which camera took it.
    rgb : ndarray, shape (H, W, 3), uint8
        Colour image, RGB channel order.
    depth_m : ndarray, shape (H, W), float32
        Depth aligned to ``rgb`` in metres along the optical axis; NaN where invalid.
    K : ndarray, shape (3, 3)
        Pinhole intrinsics ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` in pixels.
    T_world_camera : ndarray, shape (4, 4)
        Pose of the optical frame (x right, y down, z forward; REP 103 ``_optical``)
        in the task frame at ``stamp``.
    """

    stamp: float
    camera: str
    rgb: np.ndarray
    depth_m: np.ndarray | None
    K: np.ndarray
    T_world_camera: np.ndarray

    def __post_init__(self) -> None:
        if self.rgb.ndim != 3 or self.rgb.shape[2] != 3 or self.rgb.dtype != np.uint8:
            raise InputError(
                f"CameraFrame.rgb must be (H, W, 3) uint8, got shape {self.rgb.shape} "
                f"dtype {self.rgb.dtype}"
            )
        if self.depth_m is not None and self.depth_m.shape != self.rgb.shape[:2]:
            raise InputError(
                f"CameraFrame.depth_m must have shape {self.rgb.shape[:2]}, got {self.depth_m.shape}"
            )
        K = np.asarray(self.K, dtype=np.float64)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)):
            raise InputError(f"CameraFrame.K must be a finite (3, 3) matrix, got {K.tolist()}")
        T = np.asarray(self.T_world_camera, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise InputError("CameraFrame.T_world_camera must be a finite (4, 4) matrix")
        if not np.isfinite(self.stamp):
            raise InputError(f"CameraFrame.stamp must be finite, got {self.stamp}")
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "T_world_camera", T)


@dataclass(frozen=True)
class RopeState:
    """The fused, non-parametric rope estimate at one instant.

    Attributes
    ----------
    stamp : float
        Time of the newest camera observation that contributed, seconds.
    coarse : ndarray, shape (N, 3)
        Voxel-downsampled rope points *seen* within the timeout, for control
        (task frame, metres). Intent targets come from these only.
    fine : ndarray, shape (M, 3)
        Finer seen rope points for visual assistance (task frame, metres).
    sources : dict[str, float]
        Camera name -> stamp of the observation that was fused.
    flags : frozenset[str]
        Subset of ``{'empty', 'stale', 'implausible', 'remembered'}``: ``empty``
        without seen points; ``implausible`` when a camera's mask was implausible
        (its cloud was not fused, see ``implausible_cameras``); ``remembered``
        when out-of-view points are held in ``remembered``.
    remembered : ndarray, shape (R, 3)
        Rope points seen earlier and now out of both cameras' views (rope
        memory), task frame, metres; coarse resolution. Used by the barrier only.
    remembered_age_s : ndarray, shape (R,)
        Seconds since each remembered point was last seen.
    crossings : dict[str, tuple]
        Camera -> its :class:`~assistdlo.perception.traverse.Crossing` list (pixels of that camera).
    implausible_cameras : tuple of str
        Cameras whose latest mask was implausible (too large, not one tube).
    """

    stamp: float
    coarse: np.ndarray
    fine: np.ndarray
    sources: dict[str, float] = field(default_factory=dict)
    flags: frozenset[str] = frozenset()
    remembered: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    remembered_age_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    crossings: dict[str, tuple] = field(default_factory=dict)
    implausible_cameras: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        coarse = as_points("RopeState.coarse", self.coarse)
        fine = as_points("RopeState.fine", self.fine)
        coarse.setflags(write=False)
        fine.setflags(write=False)
        object.__setattr__(self, "coarse", coarse)
        object.__setattr__(self, "fine", fine)
        flags = frozenset(self.flags)
        if len(coarse) == 0:
            flags = flags | {"empty"}
        remembered = self.remembered
        if len(remembered):  # the common case (no memory) skips the checks
            remembered = as_points("RopeState.remembered", remembered)
            age = np.asarray(self.remembered_age_s, dtype=np.float64).reshape(-1)
            if age.shape != (len(remembered),) or not np.all(np.isfinite(age)):
                raise InputError(f"RopeState.remembered_age_s must be {len(remembered)} finite ages, "
                                 f"got shape {age.shape}")
            remembered.setflags(write=False)
            age.setflags(write=False)
            object.__setattr__(self, "remembered", remembered)
            object.__setattr__(self, "remembered_age_s", age)
            flags = flags | {"remembered"}
        if self.implausible_cameras:
            flags = flags | {"implausible"}
        object.__setattr__(self, "flags", flags)

    @classmethod
    def empty(cls, stamp: float) -> RopeState:
        """A state with no points (flag ``empty``)."""
        return cls(stamp, np.zeros((0, 3)), np.zeros((0, 3)))

    @property
    def is_empty(self) -> bool:
        return "empty" in self.flags

    @property
    def n_crossings(self) -> int | None:
        """The most crossings any camera sees (None when no camera reported any list)."""
        return max((len(c) for c in self.crossings.values()), default=None)

    def age(self, now: float) -> float:
        """Seconds since ``stamp`` at time ``now``."""
        return float(now - self.stamp)

    def is_stale(self, now: float, timeout_s: float) -> bool:
        """True when flagged stale or older than ``timeout_s`` at ``now`` (seen points only)."""
        return "stale" in self.flags or self.age(now) > timeout_s


@dataclass(frozen=True)
class ArmInput:
    """What one arm's controller sees at one control step."""

    stamp: float
    arm: str
    human: Pose
    robot: Pose
    gripper_closed: bool = False


@dataclass(frozen=True)
class ArmCommand:
    """What one arm's controller commands at one control step.

    Attributes
    ----------
    stamp : float
        Seconds.
    arm : {'left', 'right'}
    pose : Pose
        Final commanded end-effector pose (to the IK).
    gripper_closed : bool
    target : Pose or None
        The autonomous target (ghost) when one is selected.
    engaged : bool
        True when assistance modified the human command.
    flags : frozenset[str]
        Subset of ``{'assist_unavailable', 'qp_clamped', 'handover', 'turn_limited', 'clamped',
        'display_fine_cloud', 'input_stale'}``.
    diagnostics : dict[str, float]
        E.g. barrier value ``h``, ``alpha``, ``qp_active``, ``solve_us``.
    """

    stamp: float
    arm: str
    pose: Pose
    gripper_closed: bool = False
    target: Pose | None = None
    engaged: bool = False
    flags: frozenset[str] = frozenset()
    diagnostics: dict[str, float] = field(default_factory=dict)
