"""Every tunable of AssistDLO, with its default, unit and source.

Parameters live in frozen dataclasses, one per subsystem, gathered in
:class:`Params`. Defaults are the paper's published values
(``shared/published/assistdlo_published.json``, key ``parameters``) where the
paper gives one (``source="paper"``); everything else is our reasoned choice
(``source="ours"``), explained in the field's ``doc``.

Override any subset from TOML::

    [sa_cbf]
    gamma = 50.0
    funnels = "target"

    [perception]
    voxel_coarse_m = 0.008

>>> from assistdlo.params import load_params
>>> p = load_params(overrides={"sa_cbf": {"gamma": 50.0}})
>>> p.sa_cbf.gamma, p.sa_cbf.beta
(50.0, 20.0)

Unknown sections or fields and values of the wrong type raise
:class:`~assistdlo.errors.ConfigError`, naming the file, the field, the value
and what is valid.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, get_origin, get_type_hints

from assistdlo.errors import ConfigError, format_choices

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = [
    "AnalysisParams",
    "ControlParams",
    "ElasticaParams",
    "IntentParams",
    "OnlineParams",
    "Params",
    "PerceptionParams",
    "ReplayParams",
    "SACBFParams",
    "SALBParams",
    "SimParams",
    "StudyParams",
    "Workspace",
    "describe",
    "load_params",
]


def P(default: Any, unit: str, source: str, doc: str, choices: tuple | None = None) -> Any:
    """Declare a parameter field with its unit, source and a one-line rationale."""
    meta = {"unit": unit, "source": source, "doc": doc}
    if choices is not None:
        meta["choices"] = choices
    if isinstance(default, (list, dict)):
        raise TypeError("parameters must be immutable: use a tuple")
    return field(default=default, metadata=meta)


# --------------------------------------------------------------------------- perception
@dataclass(frozen=True)
class PerceptionParams:
    """DLO state estimation (paper: 'DLO State Estimation')."""

    rate_hz: float = P(10.0, "Hz", "paper", "perception rate per wrist camera")
    point_cloud_timeout_s: float = P(
        1.0, "s", "paper", "a camera's cloud older than this is dropped before fusion"
    )
    voxel_coarse_m: float = P(
        0.01, "m", "ours",
        "coarse voxel for control: about one rope diameter (11-13 mm), so the "
        "barrier and intent see one point per centimetre of rope",
    )
    voxel_fine_m: float = P(
        0.004, "m", "ours",
        "fine voxel for display: a third of a rope diameter keeps the strand "
        "visually continuous in VR at a few hundred points",
    )
    segmenter: str = P(
        "colour", "-", "ours",
        "S(I): the registered Segmenter used with the HSV+Otsu mask B(I)",
    )
    hsv_blur_px: int = P(5, "px", "ours", "median blur applied to the HSV channels before Otsu (odd)")
    contour_step_px: int = P(
        3, "px", "ours", "spacing of the sparse contour samples C_t fed to Voronoi"
    )
    edge_samples: int = P(
        4, "-", "ours", "interior samples per Voronoi edge that must all lie inside M"
    )
    mask_erode_px: int = P(
        0, "px", "ours", "erosion of M before tracing (0 = the mask as segmented)"
    )
    min_component_px: int = P(
        40, "px", "ours", "connected mask components smaller than this are noise"
    )
    min_branch_px: float = P(
        0.0, "px", "ours",
        "terminal branches shorter than this are pruned even when they are not "
        "on the longest geodesic path (0 = keep only the main path and loops)",
    )
    depth_window_px: int = P(
        5, "px", "ours", "odd window whose valid-depth median gives a node's depth"
    )
    depth_min_m: float = P(0.07, "m", "ours", "nearest valid depth (RealSense D405-class minimum)")
    depth_max_m: float = P(2.0, "m", "ours", "farthest depth trusted on a thin rope")
    tracking_dilate_px: int = P(
        25, "px", "ours",
        "temporal tracking ROI: the previous mask dilated by this many pixels",
    )
    prompt_radius_px: int = P(
        4, "px", "ours", "radius around each positive point prompt sampled for the colour model"
    )


# --------------------------------------------------------------------------- intent
@dataclass(frozen=True)
class IntentParams:
    """Intent estimation, Algorithm 1 of the paper."""

    r_step_m: float = P(
        0.05, "m", "ours",
        "hysteresis neighbourhood radius: a few centimetres keeps the target on "
        "one strand while allowing it to slide along it between frames",
    )
    eps_robot_m: float = P(
        0.03, "m", "ours",
        "robot within this L2 distance of the previous target locks the selection",
    )
    pca_k: int = P(
        8, "-", "ours",
        "neighbours for the tangent PCA: 8 coarse points span ~8 cm of rope",
    )


# --------------------------------------------------------------------------- SA-LB
@dataclass(frozen=True)
class SALBParams:
    """Shared autonomy by linear blending, alpha(d) = 1 / (1 + exp(-c (d/h - r)))."""

    h: float = P(0.6, "m", "paper", "distance scale of the sigmoid")
    c: float = P(10.0, "-", "paper", "steepness of the sigmoid")
    r: float = P(0.4, "-", "paper", "sigmoid centre as a fraction of h")


# --------------------------------------------------------------------------- SA-CBF
@dataclass(frozen=True)
class SACBFParams:
    """Control-barrier-function shared autonomy."""

    zeta_m: float = P(0.02, "m", "paper", "maximum funnel depth below z0")
    sigma_m: float = P(0.02, "m", "paper", "radial width of the funnels")
    epsilon_m: float = P(0.02, "m", "paper", "safety margin in h = z - z_b - eps")
    z0_above_table_m: float = P(
        0.0, "m", "ours",
        "nominal clearance height z0 above the table plane. With zeta = eps the "
        "funnel bottom lets the gripper reach z0 exactly at a rope point",
    )
    engagement_radius_m: float = P(0.3, "m", "paper", "assistance engages for d < eps_e")
    breakaway_speed_m_per_s: float = P(
        0.005, "m/s", "paper", "human speed above which pulling away counts as breakaway"
    )
    breakaway_gain: float = P(2.0, "-", "paper", "v_des = gain * v_h + v_target on breakaway")
    gamma: float = P(100.0, "1/s", "paper", "linear gain of kappa(h) = gamma h + beta h^3")
    beta: float = P(20.0, "1/(s m^2)", "paper", "cubic gain of kappa(h)")
    v_max_m_per_s: float = P(0.2, "m/s", "paper", "per-axis speed cap |v|_inf <= v_max")
    orientation_weight: float = P(0.1, "-", "paper", "scales alpha(d) in the orientation SLERP")
    handover_s: float = P(
        0.5, "s", "ours",
        "post-grasp ramp of eta from 0 to 1: half a second removes the snap-back "
        "without making the operator wait",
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
    )


# --------------------------------------------------------------------------- control
@dataclass(frozen=True)
class ControlParams:
    """Rates and watchdogs of the control loop."""

    control_rate_hz: float = P(100.0, "Hz", "paper", "assistance step rate per arm")
    vr_rate_hz: float = P(90.0, "Hz", "paper", "VR controller input rate")
    human_input_timeout_s: float = P(
        0.1, "s", "ours", "human input older than this: hold the last safe pose"
    )
    rope_timeout_s: float = P(
        1.0, "s", "paper", "rope state older than this: assistance off (PT) with a flag"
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
    z_max_m: float = P(0.8, "m", "ours", "workspace box top above the table plane")
    min_height_above_table_m: float = P(
        0.0, "m", "ours", "commands never go below table_height + this"
    )


# --------------------------------------------------------------------------- study
@dataclass(frozen=True)
class StudyParams:
    """The user-study protocol (paper: 'Task and Procedure')."""

    time_limit_s: float = P(180.0, "s", "paper", "a trial fails past this time")
    safety_stops_for_failure: int = P(3, "-", "paper", "this many safety stops fail a trial")
    modes: tuple[str, ...] = P(
        ("PT", "VA", "SA-LB", "SA-CBF"), "-", "paper", "the four control conditions, PT the reference"
    )
    ropes: tuple[str, ...] = P(
        ("Green", "Blue", "Red", "Orange"), "-", "paper", "the ropes of the study, in the paper's order"
    )
    alpha: float = P(0.05, "-", "paper", "family-wise significance level (Holm)")


# --------------------------------------------------------------------------- synthetic scenes
@dataclass(frozen=True)
class SimParams:
    """Synthetic RGB-D scenes and simulated sensors."""

    width_px: int = P(640, "px", "ours", "rendered image width")
    height_px: int = P(360, "px", "ours", "rendered image height")
    hfov_deg: float = P(87.0, "deg", "ours", "horizontal field of view (RealSense D435-class)")
    depth_noise_m: float = P(
        0.001, "m", "ours",
        "depth noise std at 1 m, growing with z^2 as for active stereo",
    )
    depth_dropout_edge: float = P(
        0.3, "-", "ours", "probability a depth pixel on an object edge is invalid (0)"
    )
    depth_scale_m: float = P(0.001, "m", "ours", "uint16 depth unit (16UC1 millimetres)")
    seed: int = P(0, "-", "ours", "default seed of scene generators")


# --------------------------------------------------------------------------- elastica
@dataclass(frozen=True)
class ElasticaParams:
    """Heavy-elastica cantilever calibration (paper: 'DLO Specifications')."""

    g_m_per_s2: float = P(9.80665, "m/s^2", "ours", "standard gravity")
    k_min: float = P(1e-3, "-", "ours", "smallest K of the lookup table (nearly straight)")
    k_max: float = P(1e4, "-", "ours", "largest K of the lookup table (nearly vertical)")
    k_count: int = P(200, "-", "ours", "log-spaced K samples in the table")


# --------------------------------------------------------------------------- replay (logged trials)
@dataclass(frozen=True)
class ReplayParams:
    """Replay of logged trials (ROS 1 / ROS 2 bags, MCAP)."""

    tf_max_gap_s: float = P(
        0.5, "s", "ours", "TF samples further apart than this are not interpolated across"
    )
    workers: int = P(1, "-", "ours", "default number of worker processes for batch replay")


# --------------------------------------------------------------------------- online runner
@dataclass(frozen=True)
class OnlineParams:
    """The live runner and its Foxglove server."""

    foxglove_host: str = P("127.0.0.1", "-", "ours", "bind address of the live Foxglove server")
    foxglove_port: int = P(8765, "-", "ours", "port of the live Foxglove server (Foxglove's default)")


# --------------------------------------------------------------------------- study analysis
@dataclass(frozen=True)
class AnalysisParams:
    """Statistical models of the study analysis."""

    ci_level: float = P(0.95, "-", "ours", "confidence level of plotted intervals")
    separation_abs_coef: float = P(
        10.0, "-", "ours", "a GEE logit coefficient beyond this flags (quasi-)separation"
    )


# --------------------------------------------------------------------------- all of it
@dataclass(frozen=True)
class Params:
    """All parameters. Build with :func:`load_params`; every field has a default."""

    perception: PerceptionParams = field(default_factory=PerceptionParams)
    intent: IntentParams = field(default_factory=IntentParams)
    sa_lb: SALBParams = field(default_factory=SALBParams)
    sa_cbf: SACBFParams = field(default_factory=SACBFParams)
    control: ControlParams = field(default_factory=ControlParams)
    workspace: Workspace = field(default_factory=Workspace)
    study: StudyParams = field(default_factory=StudyParams)
    sim: SimParams = field(default_factory=SimParams)
    elastica: ElasticaParams = field(default_factory=ElasticaParams)
    replay: ReplayParams = field(default_factory=ReplayParams)
    online: OnlineParams = field(default_factory=OnlineParams)
    analysis: AnalysisParams = field(default_factory=AnalysisParams)

    def replace(self, **sections: Any) -> Params:
        """Return a copy with whole sections or ``{"section": {"field": value}}`` replaced."""
        return _apply(self, sections, origin="replace()")

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """Nested plain dict (tuples as lists), e.g. for TOML or JSON output."""
        out: dict[str, dict[str, Any]] = {}
        for sec in fields(self):
            obj = getattr(self, sec.name)
            out[sec.name] = {
                f.name: list(v) if isinstance(v := getattr(obj, f.name), tuple) else v
                for f in fields(obj)
            }
        return out


_SECTIONS = {f.name: f for f in fields(Params)}


def _coerce(section: str, obj_type: type, fld: dataclasses.Field, value: Any, origin: str) -> Any:
    where = f"{origin}: [{section}] {fld.name}"
    hint = get_type_hints(obj_type)[fld.name]
    if get_origin(hint) is tuple:
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
            raise ConfigError(f"{where} must be a list of strings, got {value!r}")
        return tuple(value)
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where} must be true or false, got {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where} must be an integer, got {value!r}")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where} must be a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{where} must be finite, got {value!r}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where} must be a string, got {value!r}")
        choices = fld.metadata.get("choices")
        if choices and value not in choices:
            raise ConfigError(f"{where} must be {format_choices(choices)}, got {value!r}")
        return value
    raise ConfigError(f"{where}: unsupported parameter type {hint!r}")  # pragma: no cover


def _apply(base: Params, overrides: dict[str, Any], origin: str) -> Params:
    new_sections: dict[str, Any] = {}
    for sec_name, sec_value in overrides.items():
        if sec_name not in _SECTIONS:
            raise ConfigError(
                f"{origin}: unknown section [{sec_name}]; valid sections are "
                f"{format_choices(_SECTIONS)}"
            )
        current = getattr(base, sec_name)
        sec_type = type(current)
        if isinstance(sec_value, sec_type):
            new_sections[sec_name] = sec_value
            continue
        if not isinstance(sec_value, dict):
            raise ConfigError(
                f"{origin}: section [{sec_name}] must be a table of fields, got {sec_value!r}"
            )
        valid = {f.name: f for f in fields(sec_type)}
        changes = {}
        for key, value in sec_value.items():
            if key not in valid:
                raise ConfigError(
                    f"{origin}: unknown field {key!r} in [{sec_name}]; valid fields are "
                    f"{format_choices(valid)}"
                )
            changes[key] = _coerce(sec_name, sec_type, valid[key], value, origin)
        new_sections[sec_name] = dataclasses.replace(current, **changes)
    return dataclasses.replace(base, **new_sections)


def load_params(
    path: str | Path | None = None, overrides: dict[str, Any] | None = None
) -> Params:
    """Load parameters: defaults, then a TOML file, then ``overrides``.

    Parameters
    ----------
    path : str or Path, optional
        TOML file with ``[section]`` tables of fields to override.
    overrides : dict, optional
        ``{"section": {"field": value}}`` applied after the file.

    Raises
    ------
    ConfigError
        The file is missing or not valid TOML, or names an unknown section or
        field, or gives a value of the wrong type or outside its choices.
    """
    params = Params()
    if path is not None:
        p = Path(path)
        try:
            data = tomllib.loads(p.read_text(encoding="utf-8"))
        except FileNotFoundError as err:
            raise ConfigError(f"parameter file {str(p)!r} does not exist") from err
        except tomllib.TOMLDecodeError as err:
            raise ConfigError(f"parameter file {str(p)!r} is not valid TOML: {err}") from err
        params = _apply(params, data, origin=str(p))
    if overrides:
        params = _apply(params, overrides, origin="overrides")
    return params


def describe(params: Params | None = None) -> list[dict[str, Any]]:
    """One row per parameter: section, name, value, unit, source, doc."""
    params = params or Params()
    rows = []
    for sec in fields(params):
        obj = getattr(params, sec.name)
        for f in fields(obj):
            rows.append(
                {
                    "section": sec.name,
                    "name": f.name,
                    "value": getattr(obj, f.name),
                    "unit": f.metadata.get("unit", ""),
                    "source": f.metadata.get("source", ""),
                    "doc": f.metadata.get("doc", ""),
                }
            )
    return rows

