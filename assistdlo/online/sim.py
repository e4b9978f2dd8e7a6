"""MuJoCo simulation of the bimanual rope scene: physics, grippers, grasps and cameras.

The robot is modelled at the level the assistance sees it: each end effector is
a mocap body that follows the commanded pose (an ideal IK tracker at the control
rate), so the measured EE pose is the last commanded pose. The rope is a capsule
chain (:mod:`assistdlo.online.mjcf`).

Grasps: when a gripper's command switches from open to closed and the centre of
a rope segment lies within ``online.sim_grasp_radius_m`` of its TCP, the weld
equality ``<arm>_grasp_<i>`` between the gripper and that segment is activated
with the current relative pose (the rope is held where it was touched, as
friction between closed fingers does). Opening the gripper deactivates it. The
fingers close on the rope's radius (or fully when nothing was caught).

For the in-silico study (:mod:`assistdlo.study`): ``finger_contact`` lets the
open fingers push the rope (a holding gripper's fingers stop colliding, the
weld holds the rope) and stops the TCP a rope diameter above the table (a real
gripper stops on what it touches; a mocap gripper driven into the table would
squash the rope through it); ``grasp_on_axis`` grasps a capsule anywhere along
its axis; :meth:`MujocoSim.set_layout` lays the rope along any
polyline, and ``memory_tau_s`` gives it plastic memory: the rest angles of its
joints creep towards the current ones with that time constant, so a rope laid
in a loop, or carried somewhere and released, stays where it was put instead
of springing back straight (a rope that was coiled keeps its set).
"""

from __future__ import annotations

import os
from typing import Protocol

os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

import numpy as np
from scipy.spatial.transform import Rotation

from assistdlo.assist.params import Workspace
from assistdlo.errors import BackendUnavailable, InputError, format_choices
from assistdlo.online.mjcf import SceneSpec, build_mjcf
from assistdlo.online.params import OnlineParams
from assistdlo.online.render import CameraRenderer
from assistdlo.sim.params import SimParams
from assistdlo.types import ARMS, CameraFrame, Pose

try:
    import mujoco
except ImportError as _err:  # pragma: no cover - mujoco is a dependency
    mujoco = None
    _IMPORT_ERROR = _err

__all__ = ["CAMERA_NAMES", "SHAPES", "MujocoSim"]

#: our camera name -> MuJoCo camera name
CAMERA_NAMES = {"left": "left_wrist", "right": "right_wrist", "main": "main"}
#: initial rope shapes on the table
SHAPES = ("straight", "s_curve")


class SimConfig(Protocol):
    """The sections the simulator reads (:class:`~assistdlo.params.Params` is one)."""

    @property
    def online(self) -> OnlineParams: ...  # the rope, grippers, cameras (``sim_*``)

    @property
    def workspace(self) -> Workspace: ...  # the table

    @property
    def sim(self) -> SimParams: ...  # the depth quantisation of rendered frames


class MujocoSim:
    """The simulated workcell.

    Parameters
    ----------
    params : SimConfig
        The ``[online]``, ``[workspace]`` and ``[sim]`` sections.
    rope : str
        Rope name in ``data/ropes.toml``.
    shape : {'straight', 's_curve'}
        Rest shape of the rope on the table (an S-curve is a rope with a set curl).
    render : bool
        Create an in-process renderer (simulated-time mode). The real-time
        backend renders in a child process instead.
    finger_contact : bool
        Open fingers collide with the rope (see the module notes).
    memory_tau_s : float, optional
        Plastic memory time constant (s); None: elastic rope (fixed rest shape).
    grasp_on_axis : bool
        Closing grasps the rope when the TCP is within ``online.sim_grasp_radius_m`` of a
        capsule's *axis* (anywhere along it, as fingers close on a rope), not only of its
        centre (the default, which misses between centres on long capsules).
    """

    def __init__(self, params: SimConfig, rope: str = "Blue", shape: str = "s_curve",
                 render: bool = True, *, finger_contact: bool = False,
                 memory_tau_s: float | None = None, grasp_on_axis: bool = False) -> None:
        if mujoco is None:  # pragma: no cover
            raise BackendUnavailable("the simulator needs MuJoCo: pip install mujoco") from _IMPORT_ERROR
        if shape not in SHAPES:
            raise InputError(f"shape must be {format_choices(SHAPES)}, got {shape!r}")
        self.params = params
        self.xml, self.spec = build_mjcf(params.online, params.workspace, rope, finger_contact=finger_contact)
        self.memory_tau_s = memory_tau_s
        self._grasp_on_axis = bool(grasp_on_axis)
        spec: SceneSpec = self.spec
        # fingers that push the rope cannot press it through the table: the TCP stops a rope
        # diameter above it (a real gripper stops on what it touches, it does not squash it)
        self._tcp_floor_m = spec.table_height_m + 2.0 * spec.rope.radius_m if finger_contact else None
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._body = {i: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"rope_{i}")
                      for i in range(spec.n_segments)}
        self._site = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"rope_s{i}")
                               for i in range(spec.n_segments)])
        self._mocap = {arm: int(m.body_mocapid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY,
                                                                   f"{arm}_gripper")])
                       for arm in ARMS}
        self._gripper_body = {arm: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{arm}_gripper")
                              for arm in ARMS}
        self._weld = {(arm, i): mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, f"{arm}_grasp_{i}")
                      for arm in ARMS for i in range(spec.n_segments)}
        self._act = {(arm, s): mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, f"{arm}_{s}")
                     for arm in ARMS for s in ("a", "b")}
        self._fingers = {arm: [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{arm}_finger_{s}")
                               for s in ("a", "b")] for arm in ARMS}
        self._finger_contype = {arm: int(m.geom_contype[self._fingers[arm][0]]) for arm in ARMS}
        self._ball_adr = np.array([m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"rope_j{i}")]
                                   for i in range(1, spec.n_segments)], dtype=int)
        self._ball_qidx = self._ball_adr[:, None] + np.arange(4)  # (n-1, 4) qpos indices of the quaternions
        self._body_ids = np.array([self._body[i] for i in range(spec.n_segments)])  # (n,)
        self._tip_local = np.array([0.0, spec.segment_m, 0.0])  # far tip in the last segment's frame
        self._restore_fingers: set[str] = set()
        self._closed = dict.fromkeys(ARMS, False)
        self._grasped: dict[str, int | None] = dict.fromkeys(ARMS, None)
        if shape == "s_curve":
            self._curl()
        mujoco.mj_forward(m, self.data)
        self._n_steps = 0
        self.renderer: CameraRenderer | None = None
        if render:
            self.renderer = CameraRenderer(
                m, params.online.sim_width_px, params.online.sim_height_px,
                params.sim.depth_scale_m, CAMERA_NAMES,
            )
        self.settle(params.online.sim_settle_s)

    # ------------------------------------------------------------------ setup
    def _curl(self) -> None:
        """Give the rope a set S-shaped curl: rest and initial joint angles about z."""
        spec = self.spec
        n = spec.n_segments
        # turning angle per joint: one full sine period of curvature along the rope
        total = np.deg2rad(self.params.online.sim_curl_deg)
        for i in range(1, n):
            jid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, f"rope_j{i}")
            adr = self.model.jnt_qposadr[jid]
            angle = total * np.sin(2.0 * np.pi * i / n) * (2.0 * np.pi / n)
            q = Rotation.from_rotvec([0.0, 0.0, angle]).as_quat()  # x y z w
            wxyz = np.array([q[3], q[0], q[1], q[2]])
            self.data.qpos[adr:adr + 4] = wxyz
            self.model.qpos_spring[adr:adr + 4] = wxyz
        # re-centre: shift the free root so the chain's mean lies at the scene centre
        mujoco.mj_kinematics(self.model, self.data)
        centre = self.data.site_xpos[self._site].mean(axis=0)
        want = spec.rope_start + 0.5 * spec.length_m * spec.rope_dir
        self.data.qpos[0:2] += want[:2] - centre[:2]

    def settle(self, seconds: float) -> None:
        """Step physics with the grippers idle so the rope comes to rest on the table."""
        dt = float(self.model.opt.timestep)
        for k in range(round(seconds / dt)):
            mujoco.mj_step(self.model, self.data)
            if self.memory_tau_s is not None and k % 2 == 1:
                self._creep(1.0 - np.exp(-2.0 * dt / self.memory_tau_s))
        self.data.time = 0.0
        self.data.qvel[:] = 0.0

    # ------------------------------------------------------------------ time
    @property
    def time(self) -> float:
        """Simulated time, seconds since the start of the session."""
        return self._n_steps * float(self.model.opt.timestep)

    def step_to(self, t: float) -> None:
        """Integrate physics up to simulated time ``t`` (seconds)."""
        dt = float(self.model.opt.timestep)
        target = int(np.floor(t / dt + 1e-9))
        n = target - self._n_steps
        while self._n_steps < target:
            mujoco.mj_step(self.model, self.data)
            self._n_steps += 1
        if self.memory_tau_s is not None and n > 0:
            self._creep(1.0 - np.exp(-n * dt / self.memory_tau_s))
        for arm in sorted(self._restore_fingers):
            tcp = self.data.mocap_pos[self._mocap[arm]]
            clear = 0.5 * self.params.online.sim_gripper_open_m + 2.0 * self.spec.rope.radius_m
            if np.min(np.linalg.norm(self.data.site_xpos[self._site] - tcp, axis=1)) > clear:
                for g in self._fingers[arm]:
                    self.model.geom_contype[g] = self._finger_contype[arm]
                self._restore_fingers.discard(arm)

    def _creep(self, a: float) -> None:
        """Move the ball joints' rest quaternions a fraction ``a`` towards the current ones."""
        idx = self._ball_qidx  # (n-1, 4)
        rest = self.model.qpos_spring[idx]
        cur = self.data.qpos[idx]
        cur = np.where((np.sum(rest * cur, axis=1) < 0)[:, None], -cur, cur)  # same hemisphere
        q = (1.0 - a) * rest + a * cur
        self.model.qpos_spring[idx] = q / np.linalg.norm(q, axis=1, keepdims=True)

    # ------------------------------------------------------------------ layouts
    def set_layout(self, points: np.ndarray) -> None:
        """Lay the rope along a polyline of its joints and make that its rest shape.

        Parameters
        ----------
        points : ndarray, shape (n_segments + 1, 3)
            World positions (m) of the joints and the far tip; each segment takes the
            direction of its chord (its length stays ``spec.segment_m``).
        """
        pts = np.asarray(points, dtype=float)
        n = self.spec.n_segments
        if pts.shape != (n + 1, 3) or not np.all(np.isfinite(pts)):
            raise InputError(f"set_layout needs finite points of shape ({n + 1}, 3), got {pts.shape}")
        d = np.diff(pts, axis=0)
        d = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)  # (n, 3)
        y = np.array([0.0, 1.0, 0.0])
        R = [Rotation.align_vectors([d[0]], [y])[0]]
        for i in range(1, n):  # parallel transport: the smallest turn from one chord to the next
            turn = Rotation.align_vectors([d[i]], [d[i - 1]])[0]
            R.append(turn * R[-1])
        self.data.qpos[0:3] = pts[0]
        q = R[0].as_quat()
        self.data.qpos[3:7] = (q[3], q[0], q[1], q[2])
        for i in range(1, n):
            q = (R[i - 1].inv() * R[i]).as_quat()
            adr = self._ball_adr[i - 1]
            self.data.qpos[adr:adr + 4] = (q[3], q[0], q[1], q[2])
            self.model.qpos_spring[adr:adr + 4] = (q[3], q[0], q[1], q[2])
        self.data.qvel[:] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def rope_polyline(self) -> np.ndarray:
        """Ground-truth joint positions and the far tip (n_segments + 1, 3), world metres."""
        ids = self._body_ids
        out = np.empty((len(ids) + 1, 3))
        out[:-1] = self.data.xpos[ids]
        out[-1] = out[-2] + self.data.xmat[ids[-1]].reshape(3, 3) @ self._tip_local
        return out

    # ------------------------------------------------------------------ robot
    def set_command(self, arm: str, pose: Pose, gripper_closed: bool) -> None:
        """Move ``arm``'s gripper to ``pose`` and open/close it (grasping on closing)."""
        k = self._mocap[arm]
        self.data.mocap_pos[k] = pose.position
        if self._tcp_floor_m is not None and pose.position[2] < self._tcp_floor_m:
            self.data.mocap_pos[k, 2] = self._tcp_floor_m  # the fingertips stop on the rope
        q = pose.quaternion
        self.data.mocap_quat[k] = (q[3], q[0], q[1], q[2])
        if gripper_closed and not self._closed[arm]:
            self._close(arm)
        elif not gripper_closed and self._closed[arm]:
            self._open(arm)

    def _close(self, arm: str) -> None:
        mujoco.mj_kinematics(self.model, self.data)
        tcp = self.data.mocap_pos[self._mocap[arm]]
        if self._grasp_on_axis:
            dist = self._axis_distance(tcp)
        else:
            dist = np.linalg.norm(self.data.site_xpos[self._site] - tcp, axis=1)  # to the centres (n,)
        i = int(np.argmin(dist))
        half = 0.5 * self.params.online.sim_gripper_open_m
        travel = half - 0.5 * self.params.online.sim_finger_gap_m
        if dist[i] <= self.params.online.sim_grasp_radius_m:
            eq = self._weld[(arm, i)]
            gb, rb = self._gripper_body[arm], self._body[i]
            R_g = self.data.xmat[gb].reshape(3, 3)
            rel_pos = R_g.T @ (self.data.xpos[rb] - self.data.xpos[gb])
            q_g = Rotation.from_matrix(R_g)
            q_r = Rotation.from_matrix(self.data.xmat[rb].reshape(3, 3))
            q_rel = (q_g.inv() * q_r).as_quat()
            self.model.eq_data[eq, 0:3] = 0.0
            self.model.eq_data[eq, 3:6] = rel_pos
            self.model.eq_data[eq, 6:10] = (q_rel[3], q_rel[0], q_rel[1], q_rel[2])
            self.model.eq_data[eq, 10] = 1.0
            self.data.eq_active[eq] = 1
            self._grasped[arm] = i
            travel = half - self.spec.rope.radius_m
            for g in self._fingers[arm]:  # the weld holds the rope; the fingers stop pushing it
                self.model.geom_contype[g] = 0
        for s in ("a", "b"):
            self.data.ctrl[self._act[(arm, s)]] = max(travel, 0.0)
        self._closed[arm] = True

    def _axis_distance(self, point: np.ndarray) -> np.ndarray:
        """Distance (m) from ``point`` (3,) to each capsule's axis segment (n,)."""
        pts = self.rope_polyline()  # (n + 1, 3)
        a, d = pts[:-1], np.diff(pts, axis=0)
        u = np.clip(np.einsum("ij,ij->i", point - a, d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-18), 0, 1)
        return np.linalg.norm(a + u[:, None] * d - point, axis=1)

    def _open(self, arm: str) -> None:
        i = self._grasped[arm]
        if i is not None:
            self.data.eq_active[self._weld[(arm, i)]] = 0
        self._grasped[arm] = None
        if self._finger_contype[arm]:
            self._restore_fingers.add(arm)  # once the open fingers are clear of the rope
        for s in ("a", "b"):
            self.data.ctrl[self._act[(arm, s)]] = 0.0
        self._closed[arm] = False

    def ee_pose(self, arm: str) -> Pose:
        """Measured end-effector (TCP) pose of ``arm``."""
        k = self._mocap[arm]
        w, x, y, z = self.data.mocap_quat[k]
        return Pose(self.data.mocap_pos[k].copy(), np.array([x, y, z, w]))

    def gripper_closed(self, arm: str) -> bool:
        return self._closed[arm]

    def grasped_segment(self, arm: str) -> int | None:
        """Index of the rope segment welded to ``arm``'s gripper, or None."""
        return self._grasped[arm]

    def rope_centres(self) -> np.ndarray:
        """Ground-truth rope segment centres (n_segments, 3), world metres."""
        return self.data.site_xpos[self._site].copy()

    def rope_radius_m(self) -> float:
        return self.spec.rope.radius_m

    # ------------------------------------------------------------------ cameras
    def render(self, camera: str, stamp: float) -> CameraFrame:
        """Render ``camera`` ('left', 'right', 'main') now, stamped ``stamp``."""
        if self.renderer is None:
            raise InputError("this MujocoSim was created with render=False")
        if camera not in CAMERA_NAMES:
            raise InputError(f"camera must be {format_choices(CAMERA_NAMES)}, got {camera!r}")
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)
        return self.renderer.render(self.data, camera, stamp)

    def close(self) -> None:
        """Release the renderer's GL context."""
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None
