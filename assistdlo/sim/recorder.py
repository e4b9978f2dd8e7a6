"""Record a synthetic teleoperation trial as a real ROS log (``assistdlo sim record``).

A scripted operator moves both VR controllers from the arms' default viewing
poses down to a grasp point on each half of a static rope (minimum-jerk
profile), closes the grippers, lifts slightly and ends the trial. The robot
tracks the operator one VR sample late (pass-through mode), and each wrist
camera, rigidly mounted on its end effector, renders the scene with
:func:`assistdlo.sim.scene.render` at the perception rate.

Topics follow :mod:`assistdlo.io.topics` (realsense and tf conventions):

* ``/tf`` (``world -> <arm>_ee`` at the VR rate), ``/tf_static``
  (``<arm>_ee -> <camera>_color_optical_frame``, the hand-eye transform);
* ``/<camera>_camera/color/image_raw/compressed`` (JPEG) and
  ``/<camera>_camera/aligned_depth_to_color/image_raw/compressed`` (16-bit PNG,
  millimetres; ``compressed_image_transport``'s format), ``.../camera_info``;
* ``/vr/<arm>/pose``, ``/franka_<arm>/ee_pose``, ``/assistdlo/<arm>/command``
  (PoseStamped), ``/vr/<arm>/gripper``, ``/franka_<arm>/gripper_closed`` (Bool),
  ``/assistdlo/mode`` (``pt``: the robot follows the operator), ``/trial/events``
  (String: ``start`` at the first sample, ``success`` or ``failure`` at
  ``OperatorScript.outcome_frac`` of the trial), ``/trial/meta`` (String, a JSON
  object: ``rope`` and the metadata given, e.g. participant, expertise, the
  study condition as ``mode``, trial).

Image stamps coincide with TF samples, so the TF pose at an image stamp is
exactly the pose it was rendered from. The prompts file for the colour
segmenter lists, per camera, the ground-truth visible centreline pixels of
its first frame and that frame (as decoded from the log) as a PNG.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from assistdlo.errors import InputError
from assistdlo.files import atomic_write_files
from assistdlo.io.messages import MessageFactory, to_ns
from assistdlo.io.topics import TopicMap, default_topic_map
from assistdlo.io.trial import meta_topic
from assistdlo.io.writers import open_writer, ros_version_of
from assistdlo.params import Params, load_params
from assistdlo.sim.cameras import T_ee_camera, default_ee_poses, intrinsics
from assistdlo.sim.scene import make_scene, render
from assistdlo.types import Pose

__all__ = ["OperatorScript", "RecordedTrial", "record_trial"]

#: log time of the first message (s): well clear of ROS time zero
T0_S = 1000.0
#: cameras recorded and their phase offset in VR samples (right camera a little later)
CAMERA_PHASE = {"left": 0, "right": 4}


@dataclass(frozen=True)
class OperatorScript:
    """Timeline of the scripted operator as fractions of the trial duration."""

    hold_frac: float = 0.08  # still at the start pose
    reach_frac: float = 0.75  # reached the grasp pose (minimum-jerk from hold)
    close_frac: float = 0.8  # gripper command: close
    gripper_delay_s: float = 0.1  # gripper state follows the command
    lift_m: float = 0.03  # lift after closing
    success_frac: float = 0.97  # the outcome event ('success' unless outcome says otherwise)
    grasp_above_rope_m: float = 0.0  # EE (TCP) height above the rope centreline at grasp
    outcome: str = "success"  # the operator's judgement at success_frac: 'success' or 'failure'


@dataclass(frozen=True)
class RecordedTrial:
    """What :func:`record_trial` wrote."""

    path: Path
    prompts: Path
    n_messages: int
    n_frames: int
    duration_s: float
    grasp_points: dict[str, np.ndarray]  # arm -> (3,) rope point grasped


def _min_jerk(s: np.ndarray) -> np.ndarray:
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10 - 15 * s + 6 * s**2)


def _operator_path(start: Pose, grasp: np.ndarray, times: np.ndarray, duration: float,
                   script: OperatorScript) -> np.ndarray:
    """(T, 3) noiseless VR positions at ``times`` (s from trial start)."""
    s = (times / duration - script.hold_frac) / (script.reach_frac - script.hold_frac)
    a = _min_jerk(s)[:, None]
    x = (1 - a) * start.position + a * grasp
    t_close = script.close_frac * duration + script.gripper_delay_s
    lift = _min_jerk((times - t_close) / max(duration - t_close, 1e-9)) * script.lift_m
    x[:, 2] += np.where(times > t_close, lift, 0.0)
    return x


def record_trial(out: str | Path, fmt: str = "bag", *, seed: int = 0,
                 duration_s: float | None = None, params: Params | None = None,
                 rope: str = "Blue", shape: str = "s_curve", topic_map: TopicMap | None = None,
                 script: OperatorScript | None = None,
                 meta: dict[str, object] | None = None) -> RecordedTrial:
    """Render and write one scripted trial to ``out`` (+ ``<stem>.prompts.json`` beside it).

    Parameters
    ----------
    out : path
        Log path (``.bag``, ``.mcap`` or a ROS 2 bag folder).
    fmt : str
        A writer format of :data:`assistdlo.io.writers.WRITER_FORMATS`.
    seed : int
        Scene, sensor noise and hand tremor seed; same seed, same log.
    duration_s : float, optional
        Default ``params.replay.record_duration_s``.
    meta : dict, optional
        Trial metadata for ``/trial/meta`` (JSON-serialisable values); ``rope``
        is added when missing.
    """
    params = params or load_params()
    rp, sp = params.replay, params.sim
    duration = float(rp.record_duration_s if duration_s is None else duration_s)
    if not np.isfinite(duration) or duration <= 0.5:
        raise InputError(f"duration_s must be a number > 0.5 s, got {duration_s!r}")
    script = script or OperatorScript()
    if script.outcome not in ("success", "failure"):
        raise InputError(f"outcome must be 'success' or 'failure', got {script.outcome!r}")
    meta = {"rope": rope, **(meta or {})}
    tm = topic_map or default_topic_map()
    out = Path(out)
    rng = np.random.default_rng(seed)
    scene = make_scene(rope, shape, seed=seed, params=sp)
    ee0 = default_ee_poses(scene, sp)
    W, H = rp.record_width_px, rp.record_height_px
    K = intrinsics(W, H, sp.hfov_deg)
    T_ee_cam = T_ee_camera(sp)
    mf = MessageFactory(ros_version_of(fmt))

    vr_dt = 1.0 / params.control.vr_rate_hz
    n = int(np.floor(duration / vr_dt)) + 1
    times = np.arange(n) * vr_dt  # (n,) s from trial start
    frame_every = max(1, round(params.control.vr_rate_hz / params.perception.rate_hz))
    human: dict[str, np.ndarray] = {}
    grasp_points: dict[str, np.ndarray] = {}
    for arm, pose in ee0.items():
        i = int(np.argmin(np.linalg.norm(scene.centreline[:, :2] - pose.position[:2], axis=1)))
        grasp = scene.centreline[i] + np.array([0.0, 0.0, script.grasp_above_rope_m])
        grasp_points[arm] = scene.centreline[i].copy()
        x = _operator_path(pose, grasp, times, duration, script)
        human[arm] = x + rng.normal(0.0, rp.record_hand_noise_m, size=x.shape)

    rec: list[tuple[float, int, str, str, object]] = []

    def add(t: float, topic: str, msgtype: str, msg: object) -> None:
        rec.append((t, len(rec), topic, msgtype, msg))

    PS, B, S = "geometry_msgs/msg/PoseStamped", "std_msgs/msg/Bool", "std_msgs/msg/String"
    CI, TF = "sensor_msgs/msg/CompressedImage", "tf2_msgs/msg/TFMessage"
    ee_frame = {arm: f"{arm}_ee" for arm in ee0}
    add(T0_S, tm.tf_static, TF, mf.tf_message([
        mf.transform_stamped(T0_S, ee_frame[a], tm.cameras[a].frame, T_ee_cam) for a in sorted(ee0)]))
    add(T0_S, meta_topic(tm), S, mf.string(json.dumps(meta, sort_keys=True)))
    add(T0_S, tm.mode, S, mf.string("pt"))
    add(T0_S, tm.events, S, mf.string("start"))
    prompts: list[dict] = []
    prompt_images: dict[Path, bytes] = {}  # written only after the log is in place
    n_frames = 0
    out_dir = out.parent
    for k, t_rel in enumerate(times):
        t = T0_S + float(t_rel)
        for arm in sorted(ee0):
            q = ee0[arm].quaternion
            h_pose = Pose(human[arm][k], q)
            r_pose = Pose(human[arm][max(k - 1, 0)], q)  # robot: one sample behind (PT)
            at = tm.arms[arm]
            add(t, at.human_pose, PS, mf.pose_stamped(t, tm.world_frame, h_pose))
            add(t, at.robot_pose, PS, mf.pose_stamped(t, tm.world_frame, r_pose))
            add(t, at.command, PS, mf.pose_stamped(t, tm.world_frame, h_pose))
            add(t, tm.tf, TF, mf.tf_message(
                [mf.transform_stamped(t, tm.world_frame, ee_frame[arm], r_pose.as_matrix())]))
            if (k - CAMERA_PHASE[arm]) % frame_every != 0 or k < CAMERA_PHASE[arm]:
                continue
            ct = tm.cameras[arm]
            T_world_cam = r_pose.as_matrix() @ T_ee_cam
            view = render(scene, T_world_cam, K, width=W, height=H, stamp=t, camera=arm,
                          seed=seed * 100_003 + k, params=sp)
            cmsg = mf.compressed_image(t, ct.frame, view.frame.rgb, "jpeg", rp.record_jpeg_quality)
            add(t, f"{ct.color}/compressed", CI, cmsg)
            add(t, f"{ct.depth}/compressed", CI, mf.compressed_depth(t, ct.frame, view.depth_mm))
            add(t, ct.info, "sensor_msgs/msg/CameraInfo", mf.camera_info(t, ct.frame, K, W, H))
            n_frames += 1
            if not any(p["camera"] == arm for p in prompts):
                bgr = cv2.imdecode(np.asarray(cmsg.data, dtype=np.uint8), cv2.IMREAD_COLOR)
                _, png = cv2.imencode(".png", bgr)
                image = f"{out.stem}.prompt_{arm}.png"
                prompt_images[out_dir / image] = png.tobytes()
                px = np.nan_to_num(view.centreline_px, nan=-1.0)  # (N, 2)
                inside = (px[:, 0] >= 0) & (px[:, 0] <= W - 1) & (px[:, 1] >= 0) & (px[:, 1] <= H - 1)
                vis = view.centreline_visible & inside
                pts = view.centreline_px[vis][:: max(1, int(vis.sum()) // 40)]
                prompts.append({"camera": arm, "image": image,
                                "points": np.round(pts, 2).tolist()})
    t_close = T0_S + script.close_frac * duration
    for arm in sorted(ee0):
        at = tm.arms[arm]
        add(T0_S, at.gripper_cmd, B, mf.bool(False))
        add(T0_S, at.gripper_state, B, mf.bool(False))
        add(t_close, at.gripper_cmd, B, mf.bool(True))
        add(t_close + script.gripper_delay_s, at.gripper_state, B, mf.bool(True))
    add(T0_S + script.success_frac * duration, tm.events, S, mf.string(script.outcome))
    rec.sort(key=lambda r: (r[0], r[1]))
    with open_writer(out, fmt) as w:
        for t, _, topic, msgtype, msg in rec:
            w.write(topic, msgtype, to_ns(t), msg)
    prompts_path = out_dir / f"{out.stem if not out.is_dir() else out.name}.prompts.json"
    # no reference images without the file that lists them
    atomic_write_files([*prompt_images.items(), (prompts_path, (json.dumps(prompts, indent=1) + "\n").encode())])
    return RecordedTrial(out, prompts_path, len(rec), n_frames, float(times[-1]), grasp_points)
