"""The MuJoCo scene of the simulator backend, built as an MJCF string.

Contents
--------
* a table (a box whose top is the plane ``z = workspace.table_height_m``);
* a rope of ``params.online.sim_rope_length_m`` metres (a manipulable piece of
  the study rope: the study ropes are 2.2-3.9 m long, which does not fit two
  wrist cameras' view; mass per length, diameter, bending stiffness and colour
  come from ``data/ropes.toml``) as a chain of capsules joined by ball joints.
  A ball joint between segments of length ``l`` gets the stiffness of a
  discretised Euler-Bernoulli beam, ``k = EI / l`` (N m / rad);
* two mocap-driven grippers ``left_gripper`` and ``right_gripper``. Their body
  frame is the tool centre point (TCP, between the fingertips); the identity
  orientation is the paper's top-down grasp (approach axis along world -z,
  body x along the strand and the fingers opening along body y, as on a Franka
  hand, so that intent's yaw from the rope tangent closes them across the rope).
  Each carries two visual fingers on slide joints and a wrist camera
  ``<arm>_wrist`` beside the approach axis (offset along body x, out of the
  fingers' plane), tilted to look down at the TCP;
* a fixed main camera ``main`` looking at the workspace from the operator's side.

Gripper geoms do not collide by default: a grasp is a weld equality ``<arm>_grasp_<i>`` that
:class:`assistdlo.online.sim.MujocoSim` activates when the gripper closes with a
rope segment ``rope_<i>`` between its fingers (see there). With
``finger_contact=True`` (the in-silico study) the fingers push the rope (not the
table: contact bit 2, which only the rope's geoms accept), so a gripper that
lands beside or on the rope disturbs it as a real one does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from assistdlo.assist.params import Workspace
from assistdlo.online.params import OnlineParams
from assistdlo.ropes import Rope, get_rope
from assistdlo.types import ARMS

__all__ = ["SceneSpec", "build_mjcf", "scene_spec"]


@dataclass(frozen=True)
class SceneSpec:
    """Geometry of the generated scene (everything a test or the operator needs).

    Attributes
    ----------
    rope : Rope
    length_m : float
        Simulated rope length.
    n_segments : int
    segment_m : float
        Capsule length (joint spacing).
    rope_start : ndarray, shape (3,)
        World position of the first joint; the rope is laid along ``rope_dir``.
    rope_dir : ndarray, shape (3,)
    stiffness_Nm_per_rad : float
        ``EI / segment_m``.
    gripper_start : dict[str, ndarray (3,)]
        Initial TCP position of each gripper.
    main_camera_pos : ndarray, shape (3,)
    main_camera_target : ndarray, shape (3,)
    """

    rope: Rope
    length_m: float
    n_segments: int
    segment_m: float
    rope_start: np.ndarray
    rope_dir: np.ndarray
    stiffness_Nm_per_rad: float
    gripper_start: dict
    main_camera_pos: np.ndarray
    main_camera_target: np.ndarray
    table_height_m: float


def scene_spec(on: OnlineParams, workspace: Workspace, rope: str | Rope = "Blue") -> SceneSpec:
    """Lay out the scene: rope straight along world y, centred at ``sim_rope_centre_xy``."""
    r = get_rope(rope) if isinstance(rope, str) else rope
    length = float(on.sim_rope_length_m)
    n = int(on.sim_rope_segments)
    seg = length / n
    table = workspace.table_height_m
    cx, cy = on.sim_rope_centre_x_m, on.sim_rope_centre_y_m
    direction = np.array([0.0, 1.0, 0.0])
    start = np.array([cx, cy, table + r.radius_m]) - 0.5 * length * direction
    h = on.sim_gripper_start_height_m
    gripper_start = {
        "left": np.array([cx, cy + 0.25 * length, table + h]),
        "right": np.array([cx, cy - 0.25 * length, table + h]),
    }
    return SceneSpec(
        rope=r,
        length_m=length,
        n_segments=n,
        segment_m=seg,
        rope_start=start,
        rope_dir=direction,
        stiffness_Nm_per_rad=r.EI_Nm2 / seg,
        gripper_start=gripper_start,
        main_camera_pos=np.array([cx - 0.55, cy, table + 0.55]),
        main_camera_target=np.array([cx, cy, table]),
        table_height_m=table,
    )


def _f(v) -> str:
    return " ".join(f"{float(x):.9g}" for x in np.atleast_1d(v))


def _xyaxes_looking(pos: np.ndarray, target: np.ndarray) -> str:
    """MJCF ``xyaxes`` of a camera at ``pos`` looking at ``target`` with world z up."""
    fwd = target - pos
    fwd = fwd / np.linalg.norm(fwd)
    x = np.cross(fwd, [0.0, 0.0, 1.0])
    x = x / np.linalg.norm(x)
    y = np.cross(x, fwd)  # camera y is up in MuJoCo; it looks along -z
    return _f(np.concatenate([x, y]))


def _rope_xml(spec: SceneSpec, on: OnlineParams, finger_contact: bool = False) -> str:
    r = spec.rope
    rgba = _f(np.append(np.asarray(r.colour_rgb, dtype=float) / 255.0, 1.0))
    seg = spec.segment_m
    seg_mass = r.lambda_kg_per_m * seg
    affinity = ' conaffinity="3"' if finger_contact else ""  # bit 2: the fingers (see build_mjcf)
    # Capsules along the body's local y axis: fromto from (0,0,0) to (0,seg,0).
    lines = []
    indent = "      "
    pos = spec.rope_start
    lines.append(f'{indent}<body name="rope_0" pos="{_f(pos)}">')
    lines.append(f'{indent}  <freejoint name="rope_root"/>')
    for i in range(spec.n_segments):
        pad = indent + "  " * (i + 1)
        if i > 0:
            lines.append(f'{pad[:-2]}<body name="rope_{i}" pos="0 {seg:.9g} 0">')
            lines.append(
                f'{pad}<joint name="rope_j{i}" type="ball" stiffness="{spec.stiffness_Nm_per_rad:.9g}" '
                f'damping="{on.sim_rope_damping:.9g}" armature="{on.sim_rope_armature:.9g}"/>'
            )
        lines.append(
            f'{pad}<geom name="rope_g{i}" type="capsule" fromto="0 0 0 0 {seg:.9g} 0" '
            f'size="{r.radius_m:.9g}" mass="{seg_mass:.9g}" rgba="{rgba}" '
            f'friction="{on.sim_rope_friction:.9g} 0.005 0.0001" condim="3"{affinity}/>'
        )
        lines.append(f'{pad}<site name="rope_s{i}" pos="0 {0.5 * seg:.9g} 0" size="0.001" group="4"/>')
    for i in reversed(range(spec.n_segments)):
        lines.append(f'{indent}{"  " * i}</body>')
    return "\n".join(lines)


def _gripper_xml(arm: str, spec: SceneSpec, on: OnlineParams, finger_contact: bool = False) -> str:
    pos = spec.gripper_start[arm]
    half_open = 0.5 * on.sim_gripper_open_m
    cam_z = on.sim_wrist_camera_height_m
    cam_y = on.sim_wrist_camera_offset_m
    # offset along body x, tilted to look at the TCP between the fingertips
    # (MuJoCo cameras look along -z_cam; xyaxes gives x_cam, y_cam and z_cam = x_cam x y_cam)
    fwd = np.array([-cam_y, 0.0, -cam_z]) / np.hypot(cam_y, cam_z)
    cam_axes = _f(np.concatenate([[0.0, 1.0, 0.0], np.cross(-fwd, [0.0, 1.0, 0.0])]))
    contact = 'contype="2" conaffinity="0"' if finger_contact else 'contype="0" conaffinity="0"'
    finger = f'type="box" size="0.01 0.006 0.03" pos="0 0 0.03" rgba="0.35 0.35 0.38 1" {contact}'
    return f"""
    <body name="{arm}_gripper" mocap="true" pos="{_f(pos)}">
      <geom name="{arm}_palm" type="box" size="0.015 0.045 0.012" pos="0 0 0.072"
            rgba="0.2 0.2 0.22 1" contype="0" conaffinity="0"/>
      <site name="{arm}_tcp" pos="0 0 0" size="0.003" group="4"/>
      <camera name="{arm}_wrist" pos="{cam_y:.9g} 0 {cam_z:.9g}" xyaxes="{cam_axes}" fovy="{on.sim_fovy_deg:.9g}"/>
      <body name="{arm}_finger_a" pos="0 {-half_open:.9g} 0">
        <joint name="{arm}_slide_a" type="slide" axis="0 1 0" range="0 {half_open:.9g}"/>
        <geom name="{arm}_finger_a" {finger} mass="0.02"/>
      </body>
      <body name="{arm}_finger_b" pos="0 {half_open:.9g} 0">
        <joint name="{arm}_slide_b" type="slide" axis="0 -1 0" range="0 {half_open:.9g}"/>
        <geom name="{arm}_finger_b" {finger} mass="0.02"/>
      </body>
    </body>"""


def build_mjcf(on: OnlineParams, ws: Workspace, rope: str | Rope = "Blue",
               finger_contact: bool = False) -> tuple[str, SceneSpec]:
    """The scene as an MJCF string, and its :class:`SceneSpec`.

    Parameters
    ----------
    on : OnlineParams
        Its ``sim_*`` fields shape the rope, grippers and cameras.
    ws : Workspace
        The table height and the table's extent.
    rope : str or Rope
        A rope of ``data/ropes.toml`` (name) or a :class:`Rope`.
    finger_contact : bool
        The fingers collide with the rope (never with the table).
    """
    spec = scene_spec(on, ws, rope)
    table = spec.table_height_m
    tx = 0.5 * (ws.x_min_m + ws.x_max_m)
    ty = 0.5 * (ws.y_min_m + ws.y_max_m)
    sx = 0.5 * (ws.x_max_m - ws.x_min_m)
    sy = 0.5 * (ws.y_max_m - ws.y_min_m)
    grippers = "\n".join(_gripper_xml(arm, spec, on, finger_contact) for arm in ARMS)
    actuators = "\n".join(
        f'    <position name="{arm}_{s}" joint="{arm}_slide_{s}" kp="50" ctrlrange="0 {0.5 * on.sim_gripper_open_m:.9g}"/>'
        for arm in ARMS
        for s in ("a", "b")
    )
    welds = "\n".join(
        f'    <weld name="{arm}_grasp_{i}" body1="{arm}_gripper" body2="rope_{i}" active="false" '
        f'solref="0.02 1"/>'
        for arm in ARMS
        for i in range(spec.n_segments)
    )
    xml = f"""<mujoco model="assistdlo_online">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{on.sim_timestep_s:.9g}" integrator="implicitfast" gravity="0 0 -9.80665"/>
  <visual>
    <global offwidth="{on.sim_width_px:d}" offheight="{on.sim_height_px:d}"/>
    <map znear="0.01" zfar="5"/>
    <quality shadowsize="0" offsamples="{on.sim_render_samples:d}"/>
  </visual>
  <asset>
    <texture name="wood" type="2d" builtin="checker" rgb1="0.55 0.45 0.33" rgb2="0.5 0.41 0.3"
             width="256" height="256"/>
    <material name="table" texture="wood" texrepeat="8 8"/>
  </asset>
  <worldbody>
    <light name="sun" pos="{tx:.9g} {ty:.9g} {table + 2.0:.9g}" dir="0 0 -1" diffuse="0.8 0.8 0.8"
           castshadow="false"/>
    <light name="fill" pos="{tx - 1.0:.9g} {ty:.9g} {table + 1.5:.9g}" dir="1 0 -1" diffuse="0.3 0.3 0.3"
           castshadow="false"/>
    <geom name="table" type="box" pos="{tx:.9g} {ty:.9g} {table - 0.02:.9g}" size="{sx:.9g} {sy:.9g} 0.02"
          material="table" friction="{on.sim_rope_friction:.9g} 0.005 0.0001"/>
    <camera name="main" pos="{_f(spec.main_camera_pos)}"
            xyaxes="{_xyaxes_looking(spec.main_camera_pos, spec.main_camera_target)}"
            fovy="{on.sim_fovy_deg:.9g}"/>
{_rope_xml(spec, on, finger_contact)}
{grippers}
  </worldbody>
  <actuator>
{actuators}
  </actuator>
  <equality>
{welds}
  </equality>
</mujoco>
"""
    return xml, spec
