"""Funnel versus magnet: SA-LB and SA-CBF on the same scripted approach (paper Figs 4-5).

The scene: a U-shaped rope on the table whose near strand lies between the
gripper's start and the intended grasp point on the far strand. The human
moves along the straight line from the start into the target at constant
speed, then holds still. SA-LB, SA-CBF with funnels under every rope point
('all', the paper) and SA-CBF with funnels only at the target ('target') are
run on it; the robot is assumed to track each command exactly (its position is
the previous command). The target is held fixed during the approach, as in the
paper's figures (:class:`~assistdlo.assist.intent.FixedTarget`).

Measured along each commanded path: the minimum clearance (centre distance
minus rope radius; negative = the gripper point is inside the rope) to every
rope point outside the target's ``r_step`` neighbourhood and to the
intervening strand, the lowest height above z0 where no funnel is within
``FUNNEL_FREE_SIGMAS`` sigma, and the final distance to the target.

What it shows with the paper's parameters: both SA-CBF variants hold the
gripper eps above z0 away from the rope and end at the target, while SA-LB cuts
straight through the near strand. With funnels under every rope point
('all'), however, the near strand's own funnel lets SA-CBF slide down to the
table beside it (its bottom is z0 - zeta + eps), so here it crosses that strand
even lower than SA-LB; only 'target' funnels keep it clear
(tests/test_assist_funnel.py asserts both, and marks the paper's claim for
'all' as an expected failure). :func:`sweep_funnel` repeats the experiment
over start heights, start distances and human speeds: wherever SA-LB enters
the strand, the 'all' barrier crosses it lower still.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import product

import numpy as np
from scipy.spatial import cKDTree

from assistdlo.assist.barrier import HeightFieldBarrier
from assistdlo.assist.intent import FixedTarget
from assistdlo.assist.modes import make_mode
from assistdlo.assist.params import AssistConfig
from assistdlo.ropes import get_rope
from assistdlo.types import ArmInput, Pose, RopeState

__all__ = ["FunnelResult", "FunnelScene", "SweepRow", "make_funnel_scene", "run_funnel", "sweep_funnel",
           "sweep_summary"]

# Scene geometry (metres, task frame). A scripted illustration, not tunables.
_TARGET_XY = (0.55, 0.0)
_STRAND_GAP = 0.055  # > r_step = 0.05: the near strand is outside the target neighbourhood
_STRAND_HALF_LENGTH = 0.15
_START_XY = (0.25, 0.0)
_START_HEIGHT = 0.025  # above the table; h = 5 mm >= 0 at the start
_HUMAN_SPEED = 0.1  # m/s along the straight line
_HOLD_S = 1.0  # the human holds still at the target afterwards
_DENSE_STEP = 0.001  # centreline sampling for clearance
FUNNEL_FREE_SIGMAS = 4.0  # "outside all funnels": exp(-8) * zeta = 7 micrometres


@dataclass(frozen=True)
class FunnelScene:
    """The scripted scene.

    Attributes
    ----------
    centreline : ndarray, shape (M, 3)
        Dense rope centreline, metres.
    coarse : ndarray, shape (N, 3)
        The perceived coarse cloud (one point per ``voxel_coarse_m`` of rope).
    strand : ndarray, shape (M,), bool
        Centreline samples on the intervening (near) strand.
    radius_m : float
    target : ndarray, shape (3,)
    start : ndarray, shape (3,)
        Start of the human path (and of the robot).
    human_path : ndarray, shape (T, 3)
        Human positions, one per control step.
    dt : float
    """

    centreline: np.ndarray
    coarse: np.ndarray
    strand: np.ndarray
    radius_m: float
    target: np.ndarray
    start: np.ndarray
    human_path: np.ndarray
    dt: float


def _polyline(points: list[np.ndarray], step: float) -> np.ndarray:
    """Resample a polyline (K, 3) at arc-length spacing ``step``."""
    pts = np.vstack(points)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    si = np.arange(0.0, s[-1] + 1e-12, step)
    return np.stack([np.interp(si, s, pts[:, k]) for k in range(3)], axis=1)


def make_funnel_scene(params: AssistConfig, rope: str = "Blue", *, start_height_m: float = _START_HEIGHT,
                      start_distance_m: float | None = None, human_speed_m_per_s: float = _HUMAN_SPEED,
                      strand_gap_m: float = _STRAND_GAP) -> FunnelScene:
    """Build the U-shaped rope, its coarse cloud and the straight human path.

    The keywords vary the scripted geometry (for :func:`sweep_funnel`): the
    start's height above the table and horizontal distance to the target (default
    0.3 m), the human's speed along the line and the gap between the strands.
    """
    r = get_rope(rope).radius_m
    z = params.workspace.table_height_m + r
    xt, yt = _TARGET_XY
    xs = xt - strand_gap_m
    L = _STRAND_HALF_LENGTH
    bend_c = np.array([(xs + xt) / 2.0, yt + L])
    th = np.linspace(np.pi, 0.0, 40)
    bend = np.stack([bend_c[0] + strand_gap_m / 2 * np.cos(th), bend_c[1] + strand_gap_m / 2 * np.sin(th),
                     np.full_like(th, z)], 1)
    poly = [np.array([[xs, yt - L, z]]), np.array([[xs, yt + L, z]]), bend, np.array([[xt, yt + L, z]]), np.array([[xt, yt - L, z]])]
    centreline = _polyline(poly, _DENSE_STEP)
    coarse = _polyline(poly, params.perception.voxel_coarse_m)
    strand = np.abs(centreline[:, 0] - xs) < 1e-9
    strand &= centreline[:, 1] <= yt + L
    target = np.array([xt, yt, z])
    # snap the target onto the coarse cloud (the intent selects cloud points)
    target = coarse[int(np.argmin(np.linalg.norm(coarse - target, axis=1)))]
    x0 = _START_XY[0] if start_distance_m is None else target[0] - start_distance_m
    start = np.array([x0, _START_XY[1], params.workspace.table_height_m + start_height_m])
    dt = 1.0 / params.control.control_rate_hz
    length = float(np.linalg.norm(target - start))
    n_move = int(np.ceil(length / (human_speed_m_per_s * dt)))
    s = np.minimum(np.arange(n_move + int(_HOLD_S / dt) + 1) / n_move, 1.0)
    human = start + s[:, None] * (target - start)
    return FunnelScene(centreline, coarse, strand, r, target, start, human, dt)


@dataclass(frozen=True)
class FunnelResult:
    """One mode's commanded path and its measured clearances (metres)."""

    label: str
    path: np.ndarray  # (T, 3)
    min_clearance_other: float
    min_clearance_strand: float
    min_height_free: float
    final_distance: float
    h_min: float

    def line(self) -> str:
        return (
            f"{self.label:<16} clearance to intervening strand {self.min_clearance_strand * 1e3:+7.2f} mm, "
            f"to any rope outside the target neighbourhood {self.min_clearance_other * 1e3:+7.2f} mm, "
            f"lowest height above z0 outside all funnels {self.min_height_free * 1e3:6.2f} mm, "
            f"final distance to target {self.final_distance * 1e3:6.2f} mm"
        )


def _simulate(scene: FunnelScene, params: AssistConfig, mode: str, funnels: str | None) -> np.ndarray:
    kwargs = {"intent": FixedTarget(params.intent, scene.target)}
    if mode == "sa-cbf":
        kwargs["funnels"] = funnels
    m = make_mode(mode, "left", params, **kwargs)
    period = max(1, round(1.0 / (params.perception.rate_hz * scene.dt)))
    robot = scene.start
    path = []
    for k, x_h in enumerate(scene.human_path):
        t = k * scene.dt
        if k % period == 0:  # a fresh (identical) rope estimate at the perception rate
            rope = RopeState(t, scene.coarse, scene.coarse)
        cmd = m.step(rope, ArmInput(t, "left", Pose(x_h), Pose(robot)), t)
        robot = cmd.pose.position
        path.append(robot)
    return np.array(path)


def measure(scene: FunnelScene, params: AssistConfig, path: np.ndarray, label: str) -> FunnelResult:
    """Clearances of a commanded path (T, 3) in ``scene``."""
    far = np.linalg.norm(scene.centreline - scene.target, axis=1) > params.intent.r_step_m
    other = cKDTree(scene.centreline[far])
    strand = cKDTree(scene.centreline[scene.strand])
    r = scene.radius_m
    barrier = HeightFieldBarrier.from_params(scene.coarse, params, funnels="all")
    d_xy, _ = cKDTree(scene.coarse[:, :2]).query(path[:, :2])
    free = d_xy > FUNNEL_FREE_SIGMAS * params.sa_cbf.sigma_m
    z0 = barrier.z0
    h = np.array([barrier.compute_barrier(x) for x in path])
    return FunnelResult(
        label=label,
        path=path,
        min_clearance_other=float(other.query(path)[0].min() - r),
        min_clearance_strand=float(strand.query(path)[0].min() - r),
        min_height_free=float((path[free, 2] - z0).min()) if free.any() else float("nan"),
        final_distance=float(np.linalg.norm(path[-1] - scene.target)),
        h_min=float(h.min()),
    )


def run_funnel(params: AssistConfig, rope: str = "Blue") -> tuple[FunnelScene, dict[str, FunnelResult]]:
    """Run SA-LB, SA-CBF ('all') and SA-CBF ('target') on the scripted scene."""
    scene = make_funnel_scene(params, rope)
    runs = {
        "SA-LB": ("sa-lb", None),
        "SA-CBF (all)": ("sa-cbf", "all"),
        "SA-CBF (target)": ("sa-cbf", "target"),
    }
    results = {}
    for label, (mode, funnels) in runs.items():
        results[label] = measure(scene, params, _simulate(scene, params, mode, funnels), label)
    return scene, results


# The grid of :func:`sweep_funnel` (metres, m/s): low to steep approaches, near and far starts,
# slow to fast operators.
SWEEP_START_HEIGHTS_M = (0.02, 0.025, 0.04, 0.06, 0.10, 0.15)
SWEEP_START_DISTANCES_M = (0.10, 0.20, 0.30)
SWEEP_HUMAN_SPEEDS_M_PER_S = (0.05, 0.10, 0.30)


@dataclass(frozen=True)
class SweepRow:
    """One scene of the sweep: its geometry and each mode's clearance to the intervening strand (m)."""

    start_height_m: float
    start_distance_m: float
    human_speed_m_per_s: float
    sa_lb: float
    sa_cbf_all: float
    sa_cbf_target: float

    @property
    def sa_lb_crosses(self) -> bool:
        """SA-LB's path enters the intervening strand (negative surface clearance)."""
        return self.sa_lb < 0.0

    CSV_HEADER = ("start_height_m,start_distance_m,human_speed_m_per_s,"
                  "clearance_sa_lb_m,clearance_sa_cbf_all_m,clearance_sa_cbf_target_m")

    def csv(self) -> str:
        return ",".join(f"{v:.6f}" for v in (self.start_height_m, self.start_distance_m, self.human_speed_m_per_s,
                                             self.sa_lb, self.sa_cbf_all, self.sa_cbf_target))


def sweep_funnel(params: AssistConfig, rope: str = "Blue", *, start_heights_m=SWEEP_START_HEIGHTS_M,
                 start_distances_m=SWEEP_START_DISTANCES_M,
                 human_speeds_m_per_s=SWEEP_HUMAN_SPEEDS_M_PER_S) -> list[SweepRow]:
    """How the comparison depends on approach geometry and speed: every combination of the grid.

    Each scene is :func:`make_funnel_scene` with that start height above the
    table, horizontal start distance to the target and human speed; the three
    modes run on it as in :func:`run_funnel`. Deterministic (no randomness).
    """
    rows = []
    for height, dist, speed in product(start_heights_m, start_distances_m, human_speeds_m_per_s):
        scene = make_funnel_scene(params, rope, start_height_m=height, start_distance_m=dist,
                                  human_speed_m_per_s=speed)
        c = {f: measure(scene, params, _simulate(scene, params, m, f), f).min_clearance_strand
             for m, f in (("sa-lb", None), ("sa-cbf", "all"), ("sa-cbf", "target"))}
        rows.append(SweepRow(height, dist, speed, c[None], c["all"], c["target"]))
    return rows


def sweep_summary(rows: list[SweepRow]) -> list[str]:
    """Printable lines: the table and the counts that answer 'does SA-CBF clear the strand better?'."""
    lines = ["start height  distance  speed   clearance to the intervening strand (mm)",
             "    (m)         (m)     (m/s)   SA-LB   SA-CBF all   SA-CBF target"]
    for r in rows:
        lines.append(f"   {r.start_height_m:5.3f}      {r.start_distance_m:4.2f}    {r.human_speed_m_per_s:4.2f}  "
                     f"{r.sa_lb * 1e3:+7.2f}   {r.sa_cbf_all * 1e3:+7.2f}      {r.sa_cbf_target * 1e3:+7.2f}")
    crossing = [r for r in rows if r.sa_lb_crosses]
    better = [r for r in rows if r.sa_cbf_all > r.sa_lb]
    lines.append(f"SA-LB enters the strand in {len(crossing)} of {len(rows)} scenes; in those SA-CBF (all) clears it "
                 f"better in {sum(r.sa_cbf_all > r.sa_lb for r in crossing)}, SA-CBF (target) in "
                 f"{sum(r.sa_cbf_target > r.sa_lb for r in crossing)}")
    lines.append(f"SA-CBF (all) clears better than SA-LB in {len(better)} of {len(rows)} scenes "
                 f"(start height / distance: {', '.join(f'{r.start_height_m:g}/{r.start_distance_m:g}' for r in better) or '-'})")
    return lines
