"""Parameters of the online layer, one section per component that reads it.

* ``[online]`` (:class:`OnlineParams`): the runner's real-time loop and perception workers
  (:mod:`assistdlo.online.runner`, :mod:`assistdlo.online.perception`), and the simulated robot
  backend with its scripted operator (:mod:`assistdlo.online.simrobot`, :mod:`assistdlo.online.sim`,
  :mod:`assistdlo.online.operator`);
* ``[live]`` (:class:`LiveParams`): the Foxglove live view (:mod:`assistdlo.online.live`);
* ``[recording]`` (:class:`RecordingParams`): session recording (:mod:`assistdlo.online.record`,
  ``assistdlo online``'s automatic recordings);
* ``[ros]`` (:class:`RosParams`): the ROS 1 backend (:mod:`assistdlo.online.ros1`);
* ``[teleop]`` (:class:`TeleopParams`): a person's Foxglove, gamepad or keyboard input
  (:mod:`assistdlo.online.teleop`, :mod:`assistdlo.online.foxglove_input`).

Fields that left ``[online]`` are listed in :data:`MOVED`: a parameter file that still sets
one there gets one :class:`~assistdlo.errors.ConfigError` naming the new place.

Section dataclasses of :mod:`assistdlo.params` (base layer: this module imports only
:mod:`assistdlo.paramspec`); :func:`assistdlo.params.load_params` builds and checks them.
"""

from __future__ import annotations

from dataclasses import dataclass

from assistdlo.paramspec import P

__all__ = ["MOVED", "LiveParams", "OnlineParams", "RecordingParams", "RosParams", "TeleopParams"]


@dataclass(frozen=True)
class OnlineParams:
    """The runner's real-time loop and perception workers; the simulated robot and its scripted operator."""

    # -- the runner: real-time loop and perception workers
    perception_workers: str = P(
        "process", "-", "ours",
        "real-time perception runs in one child process per camera ('process': no GIL shared with "
        "control, frames through shared memory; measured here: 962/1000 ticks and p99 period error "
        "17 ms) or worker thread ('thread': the control thread waits for the GIL, 266/400 ticks)",
        choices=("process", "thread"),
    )
    worker_nice: int = P(
        5, "-", "ours",
        "niceness added to the real-time camera drivers and perception workers so the control "
        "loop wins the CPU when both are runnable (starved, its physics catch-up ran 5x slower "
        "than its CPU time and it never caught up)",
        ge=0, le=19,
    )
    worker_policy: str = P(
        "idle", "-", "ours",
        "Linux scheduling policy of the camera drivers and perception workers: 'normal' "
        "(SCHED_OTHER plus worker_nice), 'batch' (SCHED_BATCH) or 'idle' (SCHED_IDLE: they run only "
        "on CPU time the control loop leaves, and a waking control thread preempts them at once; "
        "measured here: period error p99 0.7-1.4 ms over 30 s, against 7.5 ms over 20 s with 'normal'). On a "
        "machine loaded by other jobs, idle workers starve first: perception slows, the rope goes "
        "stale and the modes fall back to the human's command (flagged), never the control loop. "
        "Perception threads (perception_workers = 'thread') use 'batch' instead of 'idle': a "
        "starved idle thread holding the GIL would stall the loop",
        choices=("normal", "batch", "idle"),
    )
    control_rt_priority: int = P(
        0, "-", "ours",
        "SCHED_FIFO priority (1-99) of the real-time control thread, as robot controllers run; "
        "0 keeps normal scheduling. Needs CAP_SYS_NICE or `ulimit -r`; refused -> normal",
        ge=0, le=99,
    )
    gil_switch_interval_s: float = P(
        0.0001, "s", "ours",
        "Python thread switch interval while the real-time loop runs: each time the control thread "
        "gets the GIL back it waits up to this long for a perception thread (Python's default "
        "5 ms; 0.1 ms cut the tick-work p99 from 78 to 25 ms here against 0.5 ms)",
        gt=0,
    )
    spin_s: float = P(
        0.001, "s", "ours",
        "real-time loop: sleep until this long before each tick's deadline, then busy-wait on "
        "perf_counter (an OS sleep wakes up to ~1 ms late on a loaded machine)",
        ge=0,
    )
    sim_perception_latency_s: float = P(
        0.05, "s", "ours",
        "simulated-time mode: a frame's perception result is applied this long after its stamp "
        "(about half the measured CPU pipeline time)",
        ge=0,
    )
    # -- the simulated robot backend (MuJoCo workcell and cameras)
    camera_rate_hz: float = P(
        10.0, "Hz", "ours",
        "frame rate of each simulated camera: perception's rate (10 Hz), so no frame is rendered "
        "only to be dropped",
        gt=0,
    )
    sim_width_px: int = P(640, "px", "ours", "simulator render width (tests use 320)", ge=1)
    sim_height_px: int = P(360, "px", "ours", "simulator render height (tests use 180)", ge=1)
    main_camera_rate_hz: float = P(
        2.0, "Hz", "ours",
        "frame rate of the simulated main camera in real time: it only feeds the live view (not "
        "perceived), so its renders are kept off the wrist cameras' CPU budget",
        gt=0,
    )
    sim_render_samples: int = P(
        0, "-", "ours",
        "multisample anti-aliasing samples of the offscreen renderer: MuJoCo's default 4 cost "
        "52 ms of CPU per 640x360 RGB-D frame with osmesa here, 0 costs 20 ms",
        ge=0,
    )
    sim_fovy_deg: float = P(
        56.0, "deg", "ours", "vertical field of view of the simulated cameras: 87 deg horizontal at 16:9",
        gt=0, lt=180,
    )
    sim_timestep_s: float = P(
        0.005, "s", "ours",
        "MuJoCo physics step: 2 steps per 100 Hz control period; stable with the armature below "
        "and ~0.1 s of CPU per simulated second",
        gt=0,
    )
    sim_rope_length_m: float = P(
        0.9, "m", "ours",
        "simulated rope length: a manipulable piece of the 2.2-3.9 m study ropes that fits the "
        "wrist cameras' view",
        gt=0,
    )
    sim_rope_segments: int = P(
        24, "-", "ours", "capsules of the simulated rope (3.75 cm each: three rope diameters)",
        ge=1,
    )
    sim_rope_centre_x_m: float = P(0.45, "m", "ours", "rope centre on the table, x (the scene centre)")
    sim_rope_centre_y_m: float = P(0.0, "m", "ours", "rope centre on the table, y")
    sim_rope_damping: float = P(
        0.002, "N m s/rad", "ours", "ball-joint damping: settles bending oscillations in ~0.1 s",
        ge=0,
    )
    sim_rope_armature: float = P(
        1e-4, "kg m^2", "ours",
        "ball-joint armature: keeps k = EI/l stable at the 2 ms step (tiny capsule inertia otherwise)",
        ge=0,
    )
    sim_rope_friction: float = P(0.8, "-", "ours", "sliding friction of rope and table (cotton on wood)", ge=0)
    sim_gripper_start_height_m: float = P(
        0.35, "m", "ours", "initial TCP height above the table: both wrist cameras see the rope",
        gt=0,
    )
    sim_gripper_open_m: float = P(0.08, "m", "ours", "finger opening of the simulated gripper", gt=0)
    sim_finger_gap_m: float = P(
        0.004, "m", "ours", "gap left between the simulated fingers when closing on nothing",
        ge=0,
    )
    sim_curl_deg: float = P(
        15.0, "deg", "ours",
        "amplitude of the rope's set S-curl (turning per full curvature period): a rope "
        "that was coiled never lies straight",
    )
    sim_settle_s: float = P(
        0.5, "s", "ours", "physics run before the session starts so the rope rests on the table",
        ge=0,
    )
    sim_wrist_camera_height_m: float = P(
        0.16, "m", "ours", "wrist camera above the TCP along the approach axis (hand-eye offset)"
    )
    sim_wrist_camera_offset_m: float = P(
        0.08, "m", "ours",
        "wrist camera offset from the approach axis along the gripper's x axis (out of the "
        "fingers' plane); it is tilted to look at the TCP over the palm",
    )
    sim_grasp_radius_m: float = P(
        0.025, "m", "ours",
        "closing the gripper grasps the nearest rope segment when its centre is within this "
        "distance of the TCP (about half the finger opening)",
        gt=0,
    )
    # -- its scripted operator and the operator's judgement of success
    operator_speed_m_per_s: float = P(
        0.12, "m/s", "ours", "scripted operator's hand speed between waypoints (calm VR motion)",
        gt=0,
    )
    operator_hover_m: float = P(
        0.08, "m", "ours", "scripted operator: hover height above the rope before descending",
        ge=0,
    )
    operator_lift_m: float = P(0.15, "m", "ours", "scripted operator: lift after the grasp", ge=0)
    operator_reach_tol_m: float = P(
        0.012, "m", "ours", "scripted operator closes once the TCP is this close to the rope (1 diameter)",
        gt=0,
    )
    operator_settle_timeout_s: float = P(
        1.5, "s", "ours", "scripted operator closes anyway after waiting this long at the bottom",
        ge=0,
    )
    operator_expert_noise_m: float = P(
        0.001, "m", "ours", "expert hand tremor (std of a smoothed random walk)",
        ge=0,
    )
    operator_naive_noise_m: float = P(0.004, "m", "ours", "naive hand tremor (std)", ge=0)
    operator_naive_hesitation_s: float = P(
        0.6, "s", "ours", "naive operator pauses this long before descending and before closing",
        ge=0,
    )
    operator_naive_depth_error_m: float = P(
        -0.015, "m", "ours",
        "naive depth misestimate from the 2D feed: aims this far below the rope (into the table)",
    )
    judge_lift_m: float = P(
        0.03, "m", "ours",
        "scripted operator's judgement of success: every arm holds a rope segment at least this far "
        "above where it rested (the lift of the task, clear of the table)",
        gt=0,
    )
    judge_hold_s: float = P(
        1.0, "s", "ours",
        "... for this long; the success is stamped when the lift began (a judgement after the fact)",
        ge=0,
    )


@dataclass(frozen=True)
class LiveParams:
    """The Foxglove live view of a running session (``assistdlo online --live``)."""

    host: str = P("127.0.0.1", "-", "ours", "bind address of the live Foxglove server")
    port: int = P(8765, "-", "ours", "port of the live Foxglove server (Foxglove's default)", ge=0, le=65535)
    pose_rate_hz: float = P(
        30.0, "Hz", "ours", "live Foxglove view: commanded/human poses and status per second",
        gt=0,
    )


@dataclass(frozen=True)
class RecordingParams:
    """Session recording (bag or MCAP with the replay topic map)."""

    session_dir: str = P(
        "sessions", "-", "ours",
        "`assistdlo online` records every session here (relative to the working directory) "
        "unless --record names a file or --no-record is given, so no session is lost",
    )
    session_format: str = P(
        "mcap", "-", "ours", "log format of those automatic recordings (the replay topic map)",
        choices=("mcap", "bag"),
    )
    flush_s: float = P(
        0.5, "s", "ours",
        "an MCAP recording ends a chunk and hands it to the OS at least this often, so a killed "
        "session loses at most this much (plus the queue); 5 Hz of small chunks costs little",
        gt=0, le=60,
    )


@dataclass(frozen=True)
class RosParams:
    """The ROS 1 robot backend (``assistdlo online --ros``)."""

    frame_wait_s: float = P(
        0.5, "s", "ours",
        "ROS node: a colour image waits this long for its depth partner and camera transform",
        ge=0,
    )
    wait_for_input_s: float = P(
        10.0, "s", "ours", "ROS node: wait this long for the first human input before starting",
        ge=0,
    )
    master_timeout_s: float = P(
        3.0, "s", "ours",
        "ROS node: the master at ROS_MASTER_URI must answer within this long, or the node stops "
        "with an error instead of rospy waiting for it forever (a loopback master answers in ms)",
        gt=0,
    )


@dataclass(frozen=True)
class TeleopParams:
    """A person's input: Foxglove Teleop/Joystick/3D panels, gamepad, keyboard."""

    cmd_vel_topic: str = P(
        "/cmd_vel", "-", "ours", "Foxglove teleop: geometry_msgs/Twist topic (the Teleop panel's default)",
    )
    speed_scale: float = P(
        1.0, "-", "ours",
        "Foxglove teleop: hand velocity = scale x Twist linear (m/s); every axis is then clamped to "
        "sa_cbf.v_max_m_per_s",
        gt=0,
    )
    twist_timeout_s: float = P(
        0.25, "s", "ours",
        "Foxglove teleop: a Twist moves the hand until the next one or this long after it arrived "
        "(a silent input holds the hand; set the Teleop panel's publish rate above 1 / this)",
        gt=0,
    )
    joy_speed_m_per_s: float = P(
        0.1, "m/s", "ours", "Foxglove teleop: hand speed per axis at full gamepad stick deflection", gt=0,
    )
    yaw_rate_rad_s: float = P(
        0.5, "rad/s", "ours", "Foxglove teleop: hand yaw rate at full stick / Twist angular.z = 1", gt=0,
    )
    hover_m: float = P(
        0.05, "m", "ours",
        "Foxglove teleop: a PoseStamped/PointStamped from the 3D panel moves the hand this far above "
        "the point (at v_max)",
        ge=0,
    )
    joy_axis_x: int = P(1, "-", "ours", "sensor_msgs/Joy axis of hand +x (left stick up, ROS joy sign)", ge=0)
    joy_axis_y: int = P(0, "-", "ours", "Joy axis of hand +y (left stick left)", ge=0)
    joy_axis_z: int = P(3, "-", "ours", "Joy axis of hand +z (right stick up)", ge=0)
    joy_axis_yaw: int = P(2, "-", "ours", "Joy axis of hand yaw (right stick left = +yaw)", ge=0)
    joy_button_gripper: int = P(0, "-", "ours", "Joy button toggling the gripper (A)", ge=0)
    joy_button_arm: int = P(1, "-", "ours", "Joy button switching the driven arm (B)", ge=0)
    joy_button_mode: int = P(3, "-", "ours", "Joy button cycling the assistance mode (Y)", ge=0)
    joy_button_deadman: int = P(
        4, "-", "ours", "Joy button held as the dead-man switch with --ros (LB)", ge=0,
    )
    deadman_rate_hz: float = P(
        10.0, "Hz", "ours",
        "with --ros, Foxglove input counts only while a held dead-man button or a keep-alive "
        "(/teleop/keepalive) arrives at least this often; otherwise the arms hold",
        gt=0,
    )
    keyboard_speed_m_per_s: float = P(
        0.05, "m/s", "ours", "--input keyboard: hand speed while a movement key repeats", gt=0,
    )


#: fields that left ``[online]``: ``{("online", old name): (section, new name)}``
MOVED: dict[tuple[str, str], tuple[str, str]] = {
    ("online", "foxglove_host"): ("live", "host"),
    ("online", "foxglove_port"): ("live", "port"),
    ("online", "live_pose_rate_hz"): ("live", "pose_rate_hz"),
    ("online", "session_dir"): ("recording", "session_dir"),
    ("online", "session_format"): ("recording", "session_format"),
    ("online", "record_flush_s"): ("recording", "flush_s"),
    ("online", "ros_frame_wait_s"): ("ros", "frame_wait_s"),
    ("online", "ros_wait_for_input_s"): ("ros", "wait_for_input_s"),
    ("online", "ros_master_timeout_s"): ("ros", "master_timeout_s"),
    ("online", "teleop_cmd_vel_topic"): ("teleop", "cmd_vel_topic"),
    ("online", "teleop_speed_scale"): ("teleop", "speed_scale"),
    ("online", "teleop_twist_timeout_s"): ("teleop", "twist_timeout_s"),
    ("online", "teleop_joy_speed_m_per_s"): ("teleop", "joy_speed_m_per_s"),
    ("online", "teleop_yaw_rate_rad_s"): ("teleop", "yaw_rate_rad_s"),
    ("online", "teleop_hover_m"): ("teleop", "hover_m"),
    ("online", "teleop_joy_axis_x"): ("teleop", "joy_axis_x"),
    ("online", "teleop_joy_axis_y"): ("teleop", "joy_axis_y"),
    ("online", "teleop_joy_axis_z"): ("teleop", "joy_axis_z"),
    ("online", "teleop_joy_axis_yaw"): ("teleop", "joy_axis_yaw"),
    ("online", "teleop_joy_button_gripper"): ("teleop", "joy_button_gripper"),
    ("online", "teleop_joy_button_arm"): ("teleop", "joy_button_arm"),
    ("online", "teleop_joy_button_mode"): ("teleop", "joy_button_mode"),
    ("online", "teleop_joy_button_deadman"): ("teleop", "joy_button_deadman"),
    ("online", "teleop_deadman_rate_hz"): ("teleop", "deadman_rate_hz"),
    ("online", "teleop_keyboard_speed_m_per_s"): ("teleop", "keyboard_speed_m_per_s"),
}
