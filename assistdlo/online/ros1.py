"""The ROS 1 backend: a rospy node with the replay topic map.

Subscribes (topic map :class:`~assistdlo.io.topics.TopicMap`, ``data/topics.toml``):

* per wrist camera ``<color>`` and ``<depth>`` as ``sensor_msgs/Image`` (rgb8/bgr8;
  16UC1 mm or 32FC1 m) or, on ``<topic>/compressed``, ``sensor_msgs/CompressedImage``;
  ``<info>`` (``sensor_msgs/CameraInfo``); the main camera the same way (live view only);
* ``/tf`` and ``/tf_static`` (``tf2_msgs/TFMessage``): the optical frames' poses in
  ``world`` at each image stamp (interpolated like replay does);
* per arm the VR pose ``/vr/<arm>/pose`` and button ``/vr/<arm>/gripper``, the
  robot's ``/franka_<arm>/ee_pose`` and ``/franka_<arm>/gripper_closed``;
* ``/trial/outcome`` (``std_msgs/String``: ``start``, ``success`` or ``failure``):
  the operator's (or experimenter's) trial events, recorded on ``/trial/events``.

Publishes ``/assistdlo/<arm>/command`` (``geometry_msgs/PoseStamped`` in ``world``,
stamped with the control time), ``/assistdlo/<arm>/gripper_command``
(``std_msgs/Bool``), ``/assistdlo/mode`` (``std_msgs/String``, latched) and
``/assistdlo/perception_done`` (``std_msgs/Header``).

Running it inside a ROS 1 environment (Noetic, or Debian's ``ros-core`` +
``python3-rospy`` for ``/usr/bin/python3``): make a virtual environment with
``/usr/bin/python3 -m venv --system-site-packages .venv``, ``pip install -e .``
into it, start (or point ``ROS_MASTER_URI`` at) a master, then
``assistdlo online --ros --mode sa-cbf --record trial.bag``. The node's time is
ROS time (``rospy.get_time``; simulated time with ``/use_sim_time``) minus a
whole-second epoch (:attr:`Ros1Robot.epoch_s`, printed at start): the
recording is in session time, the published stamps are absolute ROS time.
"""

from __future__ import annotations

import threading
import xmlrpc.client
from typing import Any

from assistdlo.errors import BackendUnavailable, MissingTransformError
from assistdlo.io import decode as D
from assistdlo.io.tf import TFBuffer
from assistdlo.io.topics import TopicMap, load_topic_map
from assistdlo.online.interface import HumanInput, Recorder, RobotInterface, RobotState
from assistdlo.online.params import RosParams
from assistdlo.params import Params
from assistdlo.types import ARMS, ArmCommand, CameraFrame

__all__ = ["OUTCOME_TOPIC", "Ros1Robot", "RosAnnouncer", "check_master"]

#: the operator's trial events (the topic map has no entry for them)
OUTCOME_TOPIC = "/trial/outcome"


def _rospy():
    try:
        import rospy
    except ImportError as err:
        raise BackendUnavailable(
            "the ROS 1 backend needs rospy: on Debian apt-get install ros-core python3-rospy "
            "python3-sensor-msgs python3-geometry-msgs python3-tf2-msgs, and use a venv made with "
            "'/usr/bin/python3 -m venv --system-site-packages'") from err
    return rospy


class _TimeoutTransport(xmlrpc.client.Transport):
    """XML-RPC over HTTP with a socket timeout (the standard transport has none)."""

    def __init__(self, timeout_s: float) -> None:
        super().__init__()
        self.timeout_s = timeout_s

    def make_connection(self, host):
        conn = super().make_connection(host)
        conn.timeout = self.timeout_s
        return conn


def check_master(timeout_s: float, uri: str | None = None) -> str:
    """Ask the ROS master for its PID within ``timeout_s``; return its URI.

    ``rospy.init_node`` waits for a missing master forever; this fails fast.

    Parameters
    ----------
    timeout_s : float
        Seconds (``ros.master_timeout_s``).
    uri : str, optional
        Default: ``ROS_MASTER_URI`` as rospy reads it (``__master:=`` argument,
        environment, then ``http://localhost:11311/``).

    Raises
    ------
    BackendUnavailable
        No master answers at the URI: names it and says to start ``roscore``.
    """
    if uri is None:
        import rosgraph

        uri = rosgraph.get_master_uri()
    try:
        code, _, _ = xmlrpc.client.ServerProxy(uri, transport=_TimeoutTransport(timeout_s)).getPid(
            "/assistdlo_master_check")
    except (OSError, xmlrpc.client.Error, ValueError) as err:
        raise BackendUnavailable(
            f"no ROS master answers at ROS_MASTER_URI={uri} within {timeout_s:g} s ({err}): start "
            "one with `roscore` (or point ROS_MASTER_URI at a running master)") from err
    if code != 1:
        raise BackendUnavailable(f"the ROS master at ROS_MASTER_URI={uri} refused getPid (code {code})")
    return uri


class Ros1Robot(RobotInterface):
    """A robot behind ROS 1 topics.

    Parameters
    ----------
    ros : RosParams
        Master timeout and how long a colour image waits for its depth partner (``[ros]``).
    tf_max_gap_s : float
        Camera poses interpolate between TF samples at most this far apart (``replay.tf_max_gap_s``).
    depth_scale_m : float
        Metres per count of a ``16UC1`` depth image (``sim.depth_scale_m``).
    topic_map : TopicMap, optional
    node_name : str
    cameras : tuple[str, ...]
        Cameras to subscribe (wrist cameras are perceived; ``main`` feeds the live view).
    """

    name = "ros1"
    realtime = True

    def __init__(self, ros: RosParams, tf_max_gap_s: float, depth_scale_m: float,
                 topic_map: TopicMap | None = None, node_name: str = "assistdlo_online",
                 cameras: tuple[str, ...] = ("left", "right", "main")) -> None:
        rospy = _rospy()
        from geometry_msgs.msg import PoseStamped
        from sensor_msgs.msg import CameraInfo, CompressedImage, Image
        from std_msgs.msg import Bool, Header, String
        from tf2_msgs.msg import TFMessage

        self.rospy = rospy
        self.ros = ros
        self.depth_scale_m = float(depth_scale_m)
        self.tm = topic_map or load_topic_map()
        check_master(ros.master_timeout_s)
        rospy.init_node(node_name, anonymous=False, disable_signals=True)
        # session clock: ROS time minus a whole-second epoch, so stamps stay exact
        # to the nanosecond in float seconds (epoch-scale floats resolve only ~0.2 us)
        self.epoch_s = int(rospy.get_time())
        self._lock = threading.Lock()
        self._tf = TFBuffer(tf_max_gap_s)
        self._K: dict[str, Any] = {}
        self._parts: dict[tuple[str, int], dict[str, Any]] = {}
        self._frames: list[CameraFrame] = []
        self._inputs: list[HumanInput] = []
        self._button = dict.fromkeys(ARMS, False)
        self._robot: dict[str, RobotState] = {}
        self._gripper = dict.fromkeys(ARMS, False)
        self._trial: list[str] = []
        self.cameras = tuple(cameras)
        self._subs = []
        sub = rospy.Subscriber
        self._subs.append(sub(self.tm.tf, TFMessage, self._on_tf, queue_size=100))
        self._subs.append(sub(self.tm.tf_static, TFMessage, self._on_tf_static, queue_size=10))
        for cam in self.cameras:
            ct = self.tm.cameras[cam]
            for role, topic in (("rgb", ct.color), ("depth", ct.depth)):
                self._subs.append(sub(topic, Image, self._on_image, (cam, role, "sensor_msgs/msg/Image"),
                                      queue_size=2, buff_size=2**24))
                self._subs.append(sub(topic + "/compressed", CompressedImage, self._on_image,
                                      (cam, role, "sensor_msgs/msg/CompressedImage"),
                                      queue_size=2, buff_size=2**24))
            self._subs.append(sub(ct.info, CameraInfo, self._on_info, cam, queue_size=2))
        for arm in ARMS:
            at = self.tm.arms[arm]
            self._subs.append(sub(at.human_pose, PoseStamped, self._on_human, arm, queue_size=10))
            self._subs.append(sub(at.gripper_cmd, Bool, self._on_button, arm, queue_size=10))
            self._subs.append(sub(at.robot_pose, PoseStamped, self._on_robot, arm, queue_size=10))
            self._subs.append(sub(at.gripper_state, Bool, self._on_gripper, arm, queue_size=10))
        self._subs.append(sub(OUTCOME_TOPIC, String, self._on_outcome, queue_size=10))
        pub = rospy.Publisher
        self._pub_cmd = {a: pub(self.tm.arms[a].command, PoseStamped, queue_size=100) for a in ARMS}
        self._pub_grip = {a: pub(f"/assistdlo/{a}/gripper_command", Bool, queue_size=100) for a in ARMS}
        self._pub_mode = pub(self.tm.mode, String, queue_size=1, latch=True)
        self._pub_done = pub(self.tm.perception_done, Header, queue_size=10)
        self._msgs = {"PoseStamped": PoseStamped, "Bool": Bool, "String": String, "Header": Header}
        self.perception_cameras = tuple(c for c in ("left", "right") if c in self.cameras)

    @classmethod
    def from_params(cls, params: Params, topic_map: TopicMap | None = None, **kwargs: Any) -> Ros1Robot:
        """The robot configured by ``[ros]``, ``replay.tf_max_gap_s`` and ``sim.depth_scale_m``."""
        return cls(params.ros, params.replay.tf_max_gap_s, params.sim.depth_scale_m, topic_map, **kwargs)

    # ------------------------------------------------------------------ callbacks (rospy threads)
    def _rel(self, stamp: Any) -> float:
        """Session time (s) of a ROS time: (secs - epoch) + nsecs * 1e-9, as replay decodes it."""
        return (int(stamp.secs) - self.epoch_s) + int(stamp.nsecs) * 1e-9

    def to_ros_time(self, t: float) -> Any:
        """The ROS time of session time ``t`` (exact to the nanosecond)."""
        ns = round(t * 1e9)
        return self.rospy.Time(self.epoch_s + ns // 10**9, ns % 10**9)

    def _on_tf(self, msg: Any, static: bool = False) -> None:
        samples = [D.TransformSample(self._rel(tr.header.stamp), s.parent, s.child, s.translation,
                                     s.quaternion)
                   for tr, s in zip(msg.transforms, D.decode_tf(msg, "tf2_msgs/msg/TFMessage"),
                                    strict=True)]
        with self._lock:
            for s in samples:
                self._tf.add(s, static=static)

    def _on_tf_static(self, msg: Any) -> None:
        self._on_tf(msg, static=True)

    def _on_info(self, msg: Any, cam: str) -> None:
        K, _, _, _ = D.decode_camera_info(msg, "sensor_msgs/msg/CameraInfo")
        with self._lock:
            self._K[cam] = K

    def _on_image(self, msg: Any, key: tuple[str, str, str]) -> None:
        cam, role, msgtype = key
        _, frame_id = D.decode_header(msg)
        stamp = self._rel(msg.header.stamp)
        where = f"ROS topic of camera {cam!r} ({role})"
        if role == "rgb":
            value = D.decode_color(msg, msgtype, where)
        else:
            value = D.decode_depth(msg, msgtype, where, self.depth_scale_m)
        ns = msg.header.stamp.to_nsec()
        with self._lock:
            slot = self._parts.setdefault((cam, ns), {"stamp": stamp, "frame_id": frame_id})
            slot[role] = value

    def _on_human(self, msg: Any, arm: str) -> None:
        _, _, pose = D.decode_pose_stamped(msg, "geometry_msgs/msg/PoseStamped")
        stamp = self._rel(msg.header.stamp)
        with self._lock:
            self._inputs.append(HumanInput(stamp, arm, pose, self._button[arm]))

    def _on_button(self, msg: Any, arm: str) -> None:
        with self._lock:
            self._button[arm] = bool(msg.data)

    def _on_robot(self, msg: Any, arm: str) -> None:
        _, _, pose = D.decode_pose_stamped(msg, "geometry_msgs/msg/PoseStamped")
        stamp = self._rel(msg.header.stamp)
        with self._lock:
            self._robot[arm] = RobotState(stamp, arm, pose, self._gripper[arm])

    def _on_gripper(self, msg: Any, arm: str) -> None:
        with self._lock:
            self._gripper[arm] = bool(msg.data)
            s = self._robot.get(arm)
            if s is not None:
                self._robot[arm] = RobotState(s.stamp, arm, s.pose, self._gripper[arm])

    def _on_outcome(self, msg: Any) -> None:
        name = str(msg.data).strip().lower()
        if name in ("start", "success", "failure"):
            with self._lock:
                self._trial.append(name)
        else:
            self.rospy.logwarn(f"/trial/outcome: ignored {msg.data!r} (valid: start, success, failure)")

    # ------------------------------------------------------------------ interface
    def poll_trial(self) -> list[str]:
        """Trial events the operator published on ``/trial/outcome`` since the last call."""
        with self._lock:
            out, self._trial = self._trial, []
        return out

    def now(self) -> float:
        """Session time: ROS time minus :attr:`epoch_s`, seconds."""
        t = self.rospy.Time.now()
        return (int(t.secs) - self.epoch_s) + int(t.nsecs) * 1e-9

    def has_input(self) -> bool:
        """Whether a human input sample arrived that :meth:`poll_inputs` has not taken yet."""
        with self._lock:
            return bool(self._inputs)

    def poll_inputs(self) -> list[HumanInput]:
        with self._lock:
            out, self._inputs = self._inputs, []
        return out

    def poll_frames(self) -> list[CameraFrame]:
        """Colour + depth pairs whose camera info and optical-frame transform are known."""
        out = []
        now = self.now()
        with self._lock:
            for key in sorted(self._parts, key=lambda k: k[1]):
                cam, _ = key
                slot = self._parts[key]
                if "rgb" not in slot or "depth" not in slot or cam not in self._K:
                    if now - slot["stamp"] > self.ros.frame_wait_s:
                        del self._parts[key]  # its partner never came
                    continue
                frame_id = slot["frame_id"] or self.tm.cameras[cam].frame
                try:
                    T = self._tf.lookup(self.tm.world_frame, frame_id, slot["stamp"])
                except MissingTransformError:
                    if now - slot["stamp"] > self.ros.frame_wait_s:
                        del self._parts[key]
                    continue
                del self._parts[key]
                out.append(CameraFrame(slot["stamp"], cam, slot["rgb"], slot["depth"], self._K[cam], T))
        return out

    def robot_state(self, arm: str) -> RobotState | None:
        with self._lock:
            return self._robot.get(arm)

    def send(self, commands: dict[str, ArmCommand]) -> None:
        PoseStamped, Bool = self._msgs["PoseStamped"], self._msgs["Bool"]
        for arm, cmd in commands.items():
            msg = PoseStamped()
            msg.header.stamp = self.to_ros_time(cmd.stamp)
            msg.header.frame_id = self.tm.world_frame
            p, q = cmd.pose.position, cmd.pose.quaternion
            msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in p)
            (msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z,
             msg.pose.orientation.w) = (float(v) for v in q)
            self._pub_cmd[arm].publish(msg)
            self._pub_grip[arm].publish(Bool(data=bool(cmd.gripper_closed)))

    def publish_mode(self, mode: str) -> None:
        self._pub_mode.publish(self._msgs["String"](data=mode))

    def publish_perception_done(self, camera: str, stamp: float) -> None:
        h = self._msgs["Header"]()
        h.stamp = self.to_ros_time(stamp)
        h.frame_id = camera
        self._pub_done.publish(h)

    def close(self) -> None:
        for s in self._subs:
            s.unregister()
        self._subs = []


class RosAnnouncer:
    """A :class:`~assistdlo.online.interface.Recorder` that also publishes mode and perception_done on ROS.

    Every record goes on to ``recorder`` (none: the node only announces).
    """

    def __init__(self, ros: Ros1Robot, recorder: Recorder | None) -> None:
        self._ros, self.recorder = ros, recorder

    def frame(self, frame: CameraFrame, t_received: float | None = None) -> None:
        if self.recorder is not None:
            self.recorder.frame(frame, t_received)

    def robot(self, t: float, state: RobotState) -> None:
        if self.recorder is not None:
            self.recorder.robot(t, state)

    def human(self, t: float, inp: HumanInput) -> None:
        if self.recorder is not None:
            self.recorder.human(t, inp)

    def command(self, t: float, cmd: ArmCommand) -> None:
        if self.recorder is not None:
            self.recorder.command(t, cmd)

    def event(self, t: float, name: str) -> None:
        if self.recorder is not None:
            self.recorder.event(t, name)

    def meta(self, t: float, meta: dict[str, Any]) -> None:
        if self.recorder is not None:
            self.recorder.meta(t, meta)

    def mode(self, t: float, mode: str) -> None:
        self._ros.publish_mode(mode)
        if self.recorder is not None:
            self.recorder.mode(t, mode)

    def perception_done(self, t: float, camera: str, frame_stamp: float) -> None:
        self._ros.publish_perception_done(camera, frame_stamp)
        if self.recorder is not None:
            self.recorder.perception_done(t, camera, frame_stamp)

    def close(self) -> None:
        if self.recorder is not None:
            self.recorder.close()
