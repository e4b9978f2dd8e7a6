"""Assistance parameters: intent, SA-LB, SA-CBF, adaptive, control, workspace
(sections ``[intent]``, ``[sa_lb]``, ``[sa_cbf]``, ``[adaptive]``, ``[control]``, ``[workspace]``).

Section dataclasses of :mod:`assistdlo.params` (base layer: this module imports only
:mod:`assistdlo.paramspec`); :func:`assistdlo.params.load_params` builds and checks them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from assistdlo.paramspec import P

__all__ = [
    "AdaptiveParams", "AssistConfig", "ControlParams", "IntentParams", "SACBFParams", "SALBParams", "Workspace",
]


@dataclass(frozen=True)
class IntentParams:
    """Intent estimation, Algorithm 1 of the paper."""

    r_step_m: float = P(
        0.05, "m", "ours",
        "hysteresis neighbourhood radius: a few centimetres keeps the target on "
        "one strand while allowing it to slide along it between frames",
        gt=0,
    )
    eps_robot_m: float = P(
        0.03, "m", "ours",
        "robot within this L2 distance of the previous target locks the selection",
        ge=0,
    )
    eps_human_m: float = P(
        0.05, "m", "ours",
        "human input within this L2 distance of the previous target also locks it: a "
        "global reselection needs both human and robot to have left (paper text); "
        "r_step-sized so the lock holds while the operator hovers over the strand",
        ge=0,
    )
    pca_k: int = P(
        8, "-", "ours",
        "neighbours for the tangent PCA: 8 coarse points span ~8 cm of rope",
        ge=2,
    )


# --------------------------------------------------------------------------- SA-LB
@dataclass(frozen=True)
class SALBParams:
    """Shared autonomy by linear blending, alpha(d) = 1 / (1 + exp(-c (d/h - r)))."""

    h: float = P(0.6, "m", "paper", "distance scale of the sigmoid", gt=0)
    c: float = P(10.0, "-", "paper", "steepness of the sigmoid", gt=0)
    r: float = P(0.4, "-", "paper", "sigmoid centre as a fraction of h", ge=0)


# --------------------------------------------------------------------------- SA-CBF
@dataclass(frozen=True)
class SACBFParams:
    """Control-barrier-function shared autonomy."""

    zeta_m: float = P(0.02, "m", "paper", "maximum funnel depth below z0", ge=0)
    sigma_m: float = P(0.02, "m", "paper", "radial width of the funnels", gt=0)
    epsilon_m: float = P(0.02, "m", "paper", "safety margin in h = z - z_b - eps", ge=0)
    z0_above_table_m: float = P(
        0.0, "m", "ours",
        "nominal clearance height z0 above the table plane. With zeta = eps the "
        "funnel bottom lets the gripper reach z0 exactly at a rope point",
        ge=0,
    )
    engagement_radius_m: float = P(0.3, "m", "paper", "assistance engages for d < eps_e", gt=0)
    breakaway_speed_m_per_s: float = P(
        0.005, "m/s", "paper", "human speed above which pulling away counts as breakaway",
        ge=0,
    )
    breakaway_gain: float = P(2.0, "-", "paper", "v_des = gain * v_h + v_target on breakaway", ge=0)
    gamma: float = P(100.0, "1/s", "paper", "linear gain of kappa(h) = gamma h + beta h^3", gt=0)
    beta: float = P(20.0, "1/(s m^2)", "paper", "cubic gain of kappa(h)", ge=0)
    v_max_m_per_s: float = P(0.2, "m/s", "paper", "per-axis speed cap |v|_inf <= v_max", gt=0)
    orientation_weight: float = P(0.1, "-", "paper", "scales alpha(d) in the orientation SLERP", ge=0, le=1)
    attraction_dt_s: float = P(
        0.0, "s", "ours",
        "dt in v_target = (x_a - x_r) / dt; 0 means one control period (the paper's "
        "Delta t), which closes the whole gap in one step and dominates 2 v_h on breakaway",
        ge=0,
    )
    handover_s: float = P(
        0.5, "s", "ours",
        "post-grasp ramp of eta from 0 to 1: half a second removes the snap-back "
        "without making the operator wait",
        ge=0,
    )
    x_r_source: str = P(
        "command", "-", "ours",
        "x_r in x_cbf = x_r + v* dt: 'command' integrates from the previous command "
        "(rate limited by the QP box, invariance holds on the commands, no jumps on "
        "re-engagement); 'robot' uses the measured end effector as in the paper's text",
        choices=("command", "robot"),
    )
    funnels: str = P(
        "all", "-", "ours",
        "'all' puts a funnel under every rope point (the paper); 'target' keeps "
        "funnels only within r_step of the selected target",
        choices=("all", "target"),
    )
    solver: str = P(
        "exact", "-", "ours", "QP backend from the solver registry", choices=("exact", "osqp")
    )
    osqp_eps: float = P(
        1e-8, "-", "ours",
        "OSQP eps_abs = eps_rel; its 1e-3 default violates the CBF constraint",
        gt=0,
    )
    infeasible_rel_tol: float = P(
        1e-6, "-", "ours",
        "infeasible QP (h < 0, the needed correction exceeds v_max): the fallback is the command "
        "closest to v_des among those reaching (1 - tol) of the largest correction v_max ||grad h||_1, "
        "so axes with a negligible gradient follow v_des instead of chattering at +-v_max; 1e-6 "
        "gives up at most tol v_max ||grad h||_1 dt of h per step (4e-9 m at v_max = 0.2 m/s, "
        "dt = 10 ms, ||grad h||_1 <= 2.2 for the paper's funnels)",
        gt=0, lt=1,
    )


# --------------------------------------------------------------------------- adaptive arbitration
@dataclass(frozen=True)
class AdaptiveParams:
    """The ``adaptive`` mode: authority alpha from VA (0) to SA-CBF (1), estimated online."""

    window_s: float = P(
        5.0, "s", "ours",
        "sliding window of the proficiency estimates: one approach across the 0.3 m engagement "
        "radius at 0.1 m/s takes 3 s, so the window holds a whole approach and forgets the last but one",
        gt=0,
    )
    prior_struggle: float = P(
        0.3, "-", "ours",
        "struggle score assumed before the window has filled, blended out as it fills: a third of "
        "the way up the struggle ramp, so an unknown operator starts with a little authority and "
        "evidence, not a presumed expertise group, decides the rest",
        ge=0, le=1,
    )
    grasp_radius_m: float = P(
        0.05, "m", "ours",
        "phase 'grasp' (open gripper) within this distance of the target, else 'approach': the "
        "intent's r_step, the neighbourhood the grasp point is chosen in",
        gt=0,
    )
    hesitation_speed_m_per_s: float = P(
        0.01, "m/s", "ours",
        "an approach sample slower than this outside the grasp radius is hesitation: a resting VR "
        "hand drifts 1-3 mm/s, deliberate reaches run at 5-30 cm/s",
        gt=0,
    )
    hesitation_lowpass_s: float = P(
        0.5, "s", "ours",
        "time constant of the low-passed hand velocity that hesitation is judged on: a 0.3 Hz "
        "cut-off averages out tremor (4-12 Hz) and corrective sub-movements (2-5 Hz)",
        gt=0,
    )
    min_path_m: float = P(
        0.02, "m", "ours",
        "approach-path efficiency (distance gained towards the target / path length) is scored only "
        "over at least this much approach path; a shorter window is neutral for it",
        gt=0,
    )
    overshoot_depth_m: float = P(
        0.01, "m", "ours",
        "a depth-overshoot event: the human's hand enters deeper than this below the target point "
        "(about a rope diameter: the gripper would press the rope into the table)",
        gt=0,
    )
    failed_grasp_s: float = P(
        1.5, "s", "ours",
        "a grasp released within this time is a failed grasp (a miss or a slip); lifting and "
        "transporting a rope takes longer",
        ge=0,
    )
    grasp_miss_m: float = P(
        0.03, "m", "ours",
        "closing the gripper farther than this from the target (a seen rope point) is a failed grasp: "
        "half a finger opening plus a rope radius",
        gt=0,
    )
    tremor_lowpass_s: float = P(
        0.05, "s", "ours",
        "time constant of the low-pass whose residual velocity is tremor: a 3 Hz cut-off, above "
        "deliberate reaching (< 2 Hz), below physiological tremor (4-12 Hz)",
        gt=0,
    )
    tremor_jitter_s: float = P(
        0.013, "s", "ours",
        "time constant of the low-pass applied first, 1 / (2 pi 12 Hz): tremor is the 3-12 Hz band of "
        "the hand velocity; above it lie tracker jitter and the finite difference's noise, which grow "
        "with the input rate (the path length of the efficiency uses this velocity too)",
        gt=0,
    )
    tremor_ref_m_per_s: float = P(
        0.03, "m/s", "ours",
        "band-passed tremor RMS scored as full struggle: about 0.6 mm at 8 Hz, a visibly shaking hand",
        gt=0,
    )
    events_ref: int = P(
        3, "-", "ours",
        "depth-overshoot or failed-grasp events in one window scored as full struggle (three safety "
        "stops fail a trial in the paper's protocol)",
        ge=1,
    )
    weight_efficiency: float = P(1.0, "-", "ours", "weight of (1 - approach-path efficiency) in the struggle score; "
                                 "equal weights: no study data to fit them", ge=0)
    weight_hesitation: float = P(1.0, "-", "ours", "weight of the hesitation share in the struggle score", ge=0)
    weight_overshoot: float = P(1.0, "-", "ours", "weight of depth-overshoot events in the struggle score", ge=0)
    weight_failed_grasp: float = P(1.0, "-", "ours", "weight of failed grasps in the struggle score", ge=0)
    weight_tremor: float = P(1.0, "-", "ours", "weight of tremor in the struggle score", ge=0)
    struggle_low: float = P(
        0.2, "-", "ours",
        "struggle score at and below which the operator counts as proficient (alpha target 0); "
        "alpha rises linearly to 1 at struggle_high",
        ge=0, lt=1,
    )
    struggle_high: float = P(0.5, "-", "ours", "struggle score at and above which the operator needs full "
                             "action assistance", gt=0, le=1)
    coverage_ref_m: float = P(
        0.3, "m", "ours",
        "seen rope length (coarse points x voxel) of full coverage: the engagement radius, the "
        "local context SA-CBF acts in",
        gt=0,
    )
    fresh_s: float = P(
        0.3, "s", "ours",
        "rope state this old is fully trusted (three perception periods); trust then falls "
        "linearly to 0 at control.rope_timeout_s",
        ge=0,
    )
    implausible_confidence: float = P(
        0.5, "-", "ours",
        "confidence factor while a camera's mask is flagged implausible (its cloud was not fused; "
        "the other view still stands)",
        ge=0, le=1,
    )
    confidence_low: float = P(
        0.3, "-", "ours",
        "perceptual confidence at and below which action assistance is withheld (visual only); "
        "full authority is allowed from confidence_high",
        ge=0, lt=1,
    )
    confidence_high: float = P(0.7, "-", "ours", "perceptual confidence from which full authority is "
                               "allowed", gt=0, le=1)
    hysteresis: float = P(
        0.1, "-", "ours",
        "alpha's goal moves only when the target leaves a band of this half-width around it (or "
        "reaches alpha_min or alpha_max): estimate noise under a tenth of full authority never "
        "moves the command",
        ge=0, lt=1,
    )
    rate_per_s: float = P(
        0.5, "1/s", "ours",
        "largest |d alpha / dt|: a full swing takes 2 s, slower than a human reaction (0.2-0.5 s), "
        "so a change of authority never feels like a push, yet within one approach (3 s)",
        gt=0,
    )
    alpha_initial: float = P(0.0, "-", "ours", "authority at a session's first step (VA): action assistance "
                             "is earned by the estimates", ge=0, le=1)
    alpha_min: float = P(0.0, "-", "ours", "lowest authority (0 = VA)", ge=0, le=1)
    alpha_max: float = P(1.0, "-", "ours", "highest authority (1 = SA-CBF); alpha_min = alpha_max = 1 "
                         "reproduces SA-CBF", ge=0, le=1)


# --------------------------------------------------------------------------- control
@dataclass(frozen=True)
class ControlParams:
    """Rates and watchdogs of the control loop."""

    control_rate_hz: float = P(100.0, "Hz", "paper", "assistance step rate per arm", gt=0)
    vr_rate_hz: float = P(90.0, "Hz", "paper", "VR controller input rate", gt=0)
    human_input_timeout_s: float = P(
        0.1, "s", "ours", "human input older than this: hold the last safe pose",
        gt=0,
    )
    rope_timeout_s: float = P(
        1.0, "s", "paper", "rope state older than this: assistance off (PT) with a flag",
        gt=0,
    )
    max_angular_speed_rad_s: float = P(
        1.0, "rad/s", "ours",
        "orientation rate limit while a command catches up after a mode or assistance switch, "
        "and on SA-CBF's own orientation SLERP (flag turn_limited; like v_max for the position; "
        "the paper's 10 % per step of a 90 deg gap would be 16 rad/s): a 90 deg gap closes in 1.6 s, about the time the "
        "position needs across the 0.3 m engagement radius at 0.2 m/s, and well under a Franka "
        "Panda's 2.5 rad/s Cartesian rotation limit",
        gt=0,
    )


# --------------------------------------------------------------------------- workspace
@dataclass(frozen=True)
class Workspace:
    """The box every command is clamped into (task frame ``world``, z up)."""

    table_height_m: float = P(0.0, "m", "ours", "height of the table plane z = table_height")
    x_min_m: float = P(-0.2, "m", "ours", "workspace box, a 1.2 x 1.2 m table reach")
    x_max_m: float = P(1.0, "m", "ours", "workspace box")
    y_min_m: float = P(-0.6, "m", "ours", "workspace box")
    y_max_m: float = P(0.6, "m", "ours", "workspace box")
    z_max_m: float = P(0.8, "m", "ours", "workspace box top above the table plane", gt=0)
    min_height_above_table_m: float = P(
        0.0, "m", "ours", "commands never go below table_height + this",
        ge=0,
    )


class PerceptionView(Protocol):
    """What the assist layer reads of the ``[perception]`` section (the assist layer does not import perception)."""

    @property
    def voxel_coarse_m(self) -> float: ...  # the coarse cloud's voxel, m (the adaptive mode's coverage)

    @property
    def rate_hz(self) -> float: ...  # the rope state's rate (the funnel experiment's perception period)


class AssistConfig(Protocol):
    """The sections the assist layer reads, and nothing else.

    What :class:`~assistdlo.assist.bimanual.BimanualAssist` and the modes take
    (they build their components from these sections; each component takes only
    its own section or scalars). The aggregate :class:`assistdlo.params.Params`
    is one, structurally; so is any object with these read-only attributes.
    """

    @property
    def intent(self) -> IntentParams: ...

    @property
    def sa_lb(self) -> SALBParams: ...

    @property
    def sa_cbf(self) -> SACBFParams: ...

    @property
    def adaptive(self) -> AdaptiveParams: ...

    @property
    def control(self) -> ControlParams: ...

    @property
    def workspace(self) -> Workspace: ...

    @property
    def perception(self) -> PerceptionView: ...
