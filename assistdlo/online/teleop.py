"""Teleoperation input: a person's velocity, gamepad and goal commands as the VR operator's 90 Hz stream.

:class:`Teleop` holds, per arm, a hand target (position and yaw in the world
frame) and a gripper state. Any thread feeds it:

* :meth:`Teleop.twist` (``geometry_msgs/Twist`` from Foxglove's Teleop panel,
  the keyboard): linear velocity in m/s times ``teleop.speed_scale``,
  each axis clamped to ``sa_cbf.v_max_m_per_s``, angular.z as yaw rate
  (clamped to ``control.max_angular_speed_rad_s``); it moves the hand until
  the next command or ``teleop.twist_timeout_s`` after it arrived;
* :meth:`Teleop.joy` (``sensor_msgs/Joy`` from a gamepad): sticks as
  velocities (``teleop.joy_speed_m_per_s`` at full deflection), button
  edges toggle the gripper, switch the driven arm and cycle the mode;
* :meth:`Teleop.goal` (``PoseStamped``/``PointStamped`` from the 3D panel):
  the hand moves at ``v_max`` to ``teleop.hover_m`` above the point;
  a point outside the workspace is clamped into it and flagged.

:meth:`Teleop.samples` turns that state into :class:`~assistdlo.online.interface.HumanInput`
samples stamped exactly ``k / control.vr_rate_hz`` (the VR operator's clock),
integrating the velocity over each sample period. A silent input holds the
hand (samples keep coming at the same pose). Samples stop, so the runner's
100 ms watchdog holds the arms (``input_stale``, a ``safety_stop``), while

* the emergency stop is latched (:meth:`Teleop.emergency_stop`, released only
  by :meth:`Teleop.release`), or
* ``deadman=True`` (a real robot, ``--ros``) and neither a held dead-man
  button nor a keep-alive arrived within ``1 / teleop.deadman_rate_hz``.

:class:`TeleopRobot` wraps any :class:`~assistdlo.online.interface.RobotInterface`
(the simulator, the ROS node): its human input becomes the teleop stream, the
scripted operator's samples are dropped while it is switched off, and a rope
reset requested from any thread happens in the control thread.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from assistdlo.assist.safety import WorkspaceBox
from assistdlo.errors import InputError, format_choices
from assistdlo.online.interface import HumanInput, RobotInterface
from assistdlo.online.params import TeleopParams
from assistdlo.params import Params
from assistdlo.types import ARMS, Pose

__all__ = ["Teleop", "TeleopRobot", "reset_sim_rope"]


class _Hand:
    """One arm's teleop target."""

    __slots__ = ("gripper", "position", "yaw")

    def __init__(self, position: np.ndarray, yaw: float, gripper: bool) -> None:
        self.position = np.asarray(position, dtype=float).copy()  # (3,) world m
        self.yaw = float(yaw)
        self.gripper = bool(gripper)


class Teleop:
    """Thread-safe teleop state and its 90 Hz :class:`HumanInput` stream.

    Parameters
    ----------
    config : TeleopParams
        Speeds, timeouts and the gamepad mapping (``[teleop]``).
    box : WorkspaceBox
        Goals are clamped into it.
    v_max_m_per_s : float
        Every axis of the hand velocity is clamped to this (``sa_cbf.v_max_m_per_s``).
    yaw_max_rad_s : float
        The hand yaw rate is clamped to this (``control.max_angular_speed_rad_s``).
    vr_rate_hz : float
        Rate of the sample stream (``control.vr_rate_hz``, the VR controllers' rate).
    clock : callable
        ``clock()`` -> the session time (s) stamped on every command received
        (the robot's :meth:`~assistdlo.online.interface.RobotInterface.now`).
    deadman : bool
        Input counts only while a dead-man button or keep-alive is fresh (``--ros``).
    on_mode : callable, optional
        ``on_mode()`` when the gamepad's mode button is pressed (the runner cycles the mode).
    arm : str
        The arm driven first (``left``).
    """

    def __init__(self, config: TeleopParams, box: WorkspaceBox, v_max_m_per_s: float, yaw_max_rad_s: float,
                 vr_rate_hz: float, clock: Callable[[], float], *, deadman: bool = False,
                 on_mode: Callable[[], None] | None = None, arm: str = "left") -> None:
        if arm not in ARMS:
            raise InputError(f"arm must be {format_choices(ARMS)}, got {arm!r}")
        self.config = config
        self.clock = clock
        self.deadman = bool(deadman)
        self.on_mode = on_mode
        self.arm = arm
        self.v_max = float(v_max_m_per_s)
        self.yaw_max = float(yaw_max_rad_s)
        self.vr_rate_hz = float(vr_rate_hz)
        self.box = box
        self._lock = threading.Lock()
        self._hands: dict[str, _Hand] = {}
        self._vel = np.zeros(3)      # m/s, world, of the driven arm
        self._yaw_rate = 0.0         # rad/s
        self._vel_until = -math.inf  # session time the velocity holds until
        self._vel_source = ""        # what set the velocity last: twist, joy
        self._goal: np.ndarray | None = None
        self._buttons: tuple[int, ...] = ()
        self._alive_at = -math.inf   # last dead-man button held / keep-alive, session time
        self._alive_gap = math.inf   # ... and the gap before it, s
        self._estop = False
        self._pending_gripper: bool | None = None  # a gripper press before the hands were seeded
        self._k = 0
        self._timeout = config.twist_timeout_s
        self._deadman_s = 1.0 / config.deadman_rate_hz
        #: counters: twists, joys, goals, goals_clamped, refused (bad messages), estops
        self.counts: dict[str, int] = {}
        #: the last command received: (session time, kind)
        self.last_input: tuple[float, str] | None = None

    @classmethod
    def from_params(cls, params: Params, clock: Callable[[], float], **kwargs: Any) -> Teleop:
        """A teleop configured by ``[teleop]``, ``sa_cbf.v_max_m_per_s``, ``control`` and ``[workspace]``."""
        return cls(params.teleop, WorkspaceBox(params.workspace), params.sa_cbf.v_max_m_per_s,
                   params.control.max_angular_speed_rad_s, params.control.vr_rate_hz, clock, **kwargs)

    # ------------------------------------------------------------------ feeding (any thread)
    def _count(self, key: str) -> None:
        self.counts[key] = self.counts.get(key, 0) + 1

    def _set_velocity(self, now: float, v: np.ndarray, yaw_rate: float, kind: str) -> None:
        v = np.clip(np.nan_to_num(np.asarray(v, dtype=float), nan=0.0), -self.v_max, self.v_max)
        yaw_rate = float(np.clip(0.0 if not math.isfinite(yaw_rate) else yaw_rate,
                                 -self.yaw_max, self.yaw_max))
        self._vel, self._yaw_rate = v, yaw_rate
        self._vel_until = now + self._timeout
        self._vel_source = kind
        if np.any(v != 0.0) or yaw_rate != 0.0:
            self._goal = None  # a velocity command overrides a goal
        self.last_input = (now, kind)

    def twist(self, linear: Sequence[float], angular_z: float = 0.0) -> None:
        """A velocity command: ``linear`` (3,) m/s in the world frame, yaw rate in rad/s (before scaling)."""
        now = self.clock()
        scale = self.config.speed_scale
        with self._lock:
            self._count("twists")
            self._set_velocity(now, scale * np.asarray(linear, dtype=float)[:3],
                               self.config.yaw_rate_rad_s * float(angular_z), "twist")

    def joy(self, axes: Sequence[float], buttons: Sequence[int]) -> None:
        """A gamepad sample (``sensor_msgs/Joy``): sticks -> velocity, button presses -> actions."""
        on = self.config
        now = self.clock()

        def axis(i: int) -> float:
            return float(np.clip(axes[i], -1.0, 1.0)) if 0 <= i < len(axes) and math.isfinite(axes[i]) else 0.0

        buttons = tuple(int(b) for b in buttons)
        pressed = {i for i, b in enumerate(buttons) if b and not (i < len(self._buttons) and self._buttons[i])}
        v = on.joy_speed_m_per_s * np.array([axis(on.joy_axis_x), axis(on.joy_axis_y),
                                                    axis(on.joy_axis_z)])
        mode = False
        with self._lock:
            self._count("joys")
            self._buttons = buttons
            held = on.joy_button_deadman < len(buttons) and buttons[on.joy_button_deadman]
            if held:
                self._alive(now)
            else:
                self._alive_gap = math.inf
            yaw = on.yaw_rate_rad_s * axis(on.joy_axis_yaw)
            # sticks at rest do not cancel another source's motion (a Teleop panel next to a gamepad)
            if np.any(v != 0.0) or yaw != 0.0 or self._vel_source == "joy":
                self._set_velocity(now, v, yaw, "joy")
            if on.joy_button_gripper in pressed:
                hand = self._hands.get(self.arm)
                if hand is not None:
                    hand.gripper = not hand.gripper
                else:
                    self._pending_gripper = not self._pending_gripper
            if on.joy_button_arm in pressed:
                self._switch_arm_locked()
            mode = on.joy_button_mode in pressed
        if mode and self.on_mode is not None:
            self.on_mode()

    def goal(self, point: Sequence[float]) -> bool:
        """Move the driven hand to ``teleop.hover_m`` above ``point`` (world m); True when clamped."""
        p = np.asarray(point, dtype=float)[:3]
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise InputError(f"a goal point must be 3 finite coordinates (m), got {point!r}")
        target = p + np.array([0.0, 0.0, self.config.hover_m])
        clamped, changed = self.box.clamp(target)
        now = self.clock()
        with self._lock:
            self._count("goals")
            if changed:
                self._count("goals_clamped")
            self._goal = np.asarray(clamped, dtype=float)
            self._vel[:] = 0.0
            self._yaw_rate = 0.0
            self.last_input = (now, "goal")
        return bool(changed)

    def gripper(self, closed: bool | None = None) -> bool:
        """Set (or with None toggle) the driven arm's gripper; returns the new state."""
        with self._lock:
            hand = self._hands.get(self.arm)
            if hand is None:
                self._pending_gripper = (not self._pending_gripper) if closed is None else bool(closed)
                return bool(self._pending_gripper)
            hand.gripper = (not hand.gripper) if closed is None else bool(closed)
            return hand.gripper

    def open_grippers(self) -> None:
        with self._lock:
            for hand in self._hands.values():
                hand.gripper = False

    def _switch_arm_locked(self) -> None:
        self.arm = ARMS[(ARMS.index(self.arm) + 1) % len(ARMS)]
        self._vel[:] = 0.0
        self._yaw_rate = 0.0
        self._goal = None

    def switch_arm(self, arm: str | None = None) -> str:
        """Drive ``arm`` (default: the other one); returns it."""
        with self._lock:
            if arm is None:
                self._switch_arm_locked()
            elif arm in ARMS:
                self.arm = arm
                self._vel[:] = 0.0
                self._goal = None
            else:
                raise InputError(f"arm must be {format_choices(ARMS)}, got {arm!r}")
            return self.arm

    def keep_alive(self) -> None:
        """A dead-man keep-alive (``--ros``: must arrive at ``teleop.deadman_rate_hz`` or faster)."""
        now = self.clock()
        with self._lock:
            self._alive(now)

    def _alive(self, now: float) -> None:
        self._alive_gap = now - self._alive_at
        self._alive_at = now

    def emergency_stop(self) -> None:
        """Latch a hold: no samples (the runner's watchdog holds the arms) until :meth:`release`."""
        with self._lock:
            self._estop = True
            self._vel[:] = 0.0
            self._goal = None
            self._count("estops")

    def release(self) -> None:
        """Release the emergency stop (on purpose: the hands restart from where the arms are)."""
        with self._lock:
            self._estop = False
            self._hands.clear()  # re-seeded from the measured poses at the next sample
            self._vel_until = -math.inf

    @property
    def stopped(self) -> bool:
        """The emergency stop is latched."""
        return self._estop

    # ------------------------------------------------------------------ the stream (control thread)
    def _seed(self, robot_state: Callable[[str], Any]) -> None:
        for arm in ARMS:
            if arm not in self._hands:
                state = robot_state(arm)
                if state is None:
                    continue
                yaw = float(Rotation.from_quat(state.pose.quaternion).as_euler("zyx")[0])
                grip = bool(state.gripper_closed)
                if arm == self.arm and self._pending_gripper is not None:
                    grip = self._pending_gripper
                self._hands[arm] = _Hand(state.pose.position, yaw, grip)
        if self._hands:
            self._pending_gripper = None

    def reseed(self) -> None:
        """Forget the hand targets: the next sample starts again from the measured poses."""
        with self._lock:
            self._hands.clear()
            self._vel_until = -math.inf
            self._goal = None

    def live(self, t: float) -> bool:
        """Input counts at session time ``t`` (no emergency stop; the dead-man is fresh where needed)."""
        if self._estop:
            return False
        if not self.deadman:
            return True
        # fresh, and the one before came in time too: a keep-alive slower than the rate never enables
        return t - self._alive_at <= self._deadman_s and self._alive_gap <= self._deadman_s

    def samples(self, t: float, robot_state: Callable[[str], Any]) -> list[HumanInput]:
        """Every sample due up to session time ``t`` (both arms, oldest first).

        ``robot_state(arm)`` gives the measured :class:`~assistdlo.online.interface.RobotState`
        that seeds a hand the first time (and after :meth:`reseed` / :meth:`release`).
        """
        rate = self.vr_rate_hz
        out: list[HumanInput] = []
        t_ns = round(t * 1e9)
        with self._lock:
            self._seed(robot_state)
            while round(self._k * 1e9 / rate) <= t_ns:
                stamp = round(self._k * 1e9 / rate) / 1e9
                self._k += 1
                if not self.live(stamp) or not self._hands:
                    continue
                self._integrate(stamp, 1.0 / rate)
                for arm in ARMS:
                    hand = self._hands.get(arm)
                    if hand is not None:
                        q = Rotation.from_euler("z", hand.yaw).as_quat()
                        out.append(HumanInput(stamp, arm, Pose(hand.position.copy(), q), hand.gripper))
        return out

    def _integrate(self, stamp: float, dt: float) -> None:
        hand = self._hands.get(self.arm)
        if hand is None:
            return
        if self._goal is not None:
            step = np.clip(self._goal - hand.position, -self.v_max * dt, self.v_max * dt)
            hand.position = hand.position + step
            if np.allclose(hand.position, self._goal, atol=1e-12, rtol=0):
                self._goal = None
        elif stamp < self._vel_until:
            hand.position = hand.position + self._vel * dt
            hand.yaw = float(hand.yaw + self._yaw_rate * dt)
        x, _ = self.box.clamp(hand.position)  # the hand never leaves the workspace
        hand.position = np.asarray(x, dtype=float)

    def hand(self, arm: str) -> Pose | None:
        """The current target of ``arm`` (None before the first sample)."""
        with self._lock:
            h = self._hands.get(arm)
            return None if h is None else Pose(h.position.copy(), Rotation.from_euler("z", h.yaw).as_quat())


def reset_sim_rope(sim: Any, snapshot: dict[str, np.ndarray]) -> None:
    """Put the simulator's rope back where ``snapshot`` (:func:`rope_snapshot`) saw it, at rest.

    Grippers are opened first (a weld would drag the rope back), then the
    rope's joint positions are restored and its velocities zeroed.
    """
    import mujoco

    for arm in ARMS:
        if sim.gripper_closed(arm):
            sim.set_command(arm, sim.ee_pose(arm), False)
    sim.data.qpos[snapshot["qpos_index"]] = snapshot["qpos"]
    sim.data.qvel[snapshot["dof_index"]] = 0.0
    mujoco.mj_forward(sim.model, sim.data)


def rope_snapshot(sim: Any) -> dict[str, np.ndarray]:
    """The rope's joint positions now (joints of bodies named ``rope_*``), for :func:`reset_sim_rope`."""
    import mujoco

    m = sim.model
    widths = {int(mujoco.mjtJoint.mjJNT_FREE): (7, 6), int(mujoco.mjtJoint.mjJNT_BALL): (4, 3),
              int(mujoco.mjtJoint.mjJNT_SLIDE): (1, 1), int(mujoco.mjtJoint.mjJNT_HINGE): (1, 1)}
    q_idx, d_idx = [], []
    for j in range(m.njnt):
        body = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, int(m.jnt_bodyid[j])) or ""
        if not body.startswith("rope"):
            continue
        nq, nv = widths[int(m.jnt_type[j])]
        q_idx.extend(range(int(m.jnt_qposadr[j]), int(m.jnt_qposadr[j]) + nq))
        d_idx.extend(range(int(m.jnt_dofadr[j]), int(m.jnt_dofadr[j]) + nv))
    qi = np.array(q_idx, dtype=int)
    return {"qpos_index": qi, "qpos": sim.data.qpos[qi].copy(), "dof_index": np.array(d_idx, dtype=int)}


class TeleopRobot(RobotInterface):
    """Any robot backend driven by a :class:`Teleop` (and optionally still its scripted operator).

    Parameters
    ----------
    robot : RobotInterface
        The backend (:class:`~assistdlo.online.simrobot.SimRobot`, the ROS node's robot).
    teleop : Teleop
    scripted : bool
        Keep the backend's own human input (the scripted VR operator) on; switched
        live by the ``online.scripted_operator`` parameter (:attr:`scripted`).
    """

    def __init__(self, robot: RobotInterface, teleop: Teleop, scripted: bool = False) -> None:
        self.inner = robot
        self.teleop = teleop
        self.scripted = bool(scripted)
        self.name = robot.name
        self.realtime = robot.realtime
        self.perception_cameras = robot.perception_cameras
        self._reset = threading.Event()
        from assistdlo.online.simrobot import SimRobot

        # only the simulator has a rope to put back (a snapshot of its start)
        self._sim = robot.sim if isinstance(robot, SimRobot) else None
        self._rope0 = rope_snapshot(self._sim) if self._sim is not None else None
        #: session times of the rope resets done
        self.resets: list[float] = []
        self._t: float | None = None  # the last tick's time (None before the first)

    @property
    def can_reset_rope(self) -> bool:
        return self._rope0 is not None

    def request_reset_rope(self) -> None:
        """Reset the rope to its start at the next control tick (thread-safe)."""
        if self._rope0 is None:
            raise InputError(f"reset_rope needs the simulator; the {self.inner.name!r} backend has no rope "
                             "to reset (put the rope back by hand)")
        self._reset.set()

    def now(self) -> float:
        return self.inner.now()

    def start(self) -> None:
        self.inner.start()

    def advance(self, t: float) -> None:
        if self._reset.is_set():
            self._reset.clear()
            self.teleop.open_grippers()
            reset_sim_rope(self._sim, self._rope0)
            self.resets.append(t)
        self.inner.advance(t)
        self._t = t

    def set_scripted(self, on: bool) -> None:
        """Switch the scripted operator on (its samples drive) or off (the teleop drives, from where the arms are)."""
        if bool(on) != self.scripted and not on:
            self.teleop.reseed()
        self.scripted = bool(on)

    def poll_inputs(self) -> list[HumanInput]:
        own = self.inner.poll_inputs()
        t = self.inner.now() if self._t is None else self._t
        teleop = self.teleop.samples(t, self.inner.robot_state)
        return list(own) if self.scripted else teleop

    def poll_trial(self) -> list[str]:
        return self.inner.poll_trial()

    def poll_frames(self):
        return self.inner.poll_frames()

    def robot_state(self, arm: str):
        return self.inner.robot_state(arm)

    def send(self, commands) -> None:
        self.inner.send(commands)

    def close(self) -> None:
        self.inner.close()
