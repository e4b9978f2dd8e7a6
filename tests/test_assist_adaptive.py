"""The adaptive mode: its ends (VA, SA-CBF), the estimates, hysteresis, rate limit and diagnostics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from assistdlo.assist.adaptive import AdaptiveAssist
from assistdlo.assist.arbitration import (
    PHASES,
    REASONS,
    Arbitrator,
    ScheduledAuthority,
    perceptual_confidence,
    reason_name,
)
from assistdlo.assist.bimanual import BimanualAssist
from assistdlo.assist.intent import FixedTarget
from assistdlo.assist.modes import ALL_MODES, MODES, make_mode
from assistdlo.assist.proficiency import ProficiencyEstimator
from assistdlo.errors import ConfigError, InputError
from assistdlo.params import load_params
from assistdlo.types import ArmInput, Pose, RopeState

PARAMS = load_params()
CONF = {"voxel_coarse_m": PARAMS.perception.voxel_coarse_m, "rope_timeout_s": PARAMS.control.rope_timeout_s}
A = PARAMS.adaptive
DT = 1.0 / PARAMS.control.control_rate_hz
Y = np.arange(-0.15, 0.151, 0.01)
PTS = np.column_stack([np.full_like(Y, 0.5), Y, np.full_like(Y, 0.006)])  # 31 points: 0.31 m seen
TARGET = PTS[20]
START = np.array([0.5, -0.2, 0.25])


def _rope(t: float, pts=PTS, **kw) -> RopeState:
    return RopeState(t - t % 0.1, pts, pts, **kw)


def _straight(t: float) -> np.ndarray:
    """A proficient approach: straight at 0.1 m/s into the target, then still."""
    s = min(1.0, 0.1 * t / float(np.linalg.norm(TARGET - START)))
    return START + s * (TARGET - START)


def _run(mode, path, seconds: float, closed=lambda t: False, rope=_rope):
    """Drive one arm; the robot tracks the command exactly. Returns the commands."""
    x_r, out = None, []
    for k in range(round(seconds / DT)):
        t = k * DT
        x_h = path(t)
        x_r = x_h if x_r is None else x_r
        cmd = mode.step(rope(t), ArmInput(t, "left", Pose(x_h), Pose(x_r), closed(t)), t)
        x_r = cmd.pose.position
        out.append(cmd)
    return out


def _grasping(t: float) -> bool:
    return 3.8 <= t < 4.6  # the straight approach arrives at 3.5 s


def _same(a, b) -> bool:
    """Two commands' poses are bit-identical."""
    return (np.array_equal(a.pose.position, b.pose.position)
            and np.array_equal(a.pose.quaternion, b.pose.quaternion))


def _fixed_alpha(value: float):
    return PARAMS.replace(adaptive={"alpha_min": value, "alpha_max": value})


def test_the_fifth_mode_is_registered():
    assert ALL_MODES == (*MODES, "adaptive")
    m = make_mode("adaptive", "left", PARAMS)
    assert isinstance(m, AdaptiveAssist) and m.name == "adaptive" and m.displays_fine_cloud
    with pytest.raises(InputError, match=r"got 'magic' \(or 'adaptive'"):
        make_mode("magic", "left", PARAMS)
    with pytest.raises(InputError, match=r"got 'authorty' \(or, for the adaptive mode, 'authority'\)"):
        BimanualAssist("va", PARAMS, authorty=None)


def test_alpha_one_is_sa_cbf_and_alpha_zero_is_va():
    """The range's ends reproduce the fixed modes exactly: approach, grasp with handover, release."""
    cbf = _run(make_mode("sa-cbf", "left", PARAMS, intent=FixedTarget(PARAMS.intent, TARGET)), _straight, 5.0, _grasping)
    one = _run(make_mode("adaptive", "left", _fixed_alpha(1.0), intent=FixedTarget(PARAMS.intent, TARGET)),
               _straight, 5.0, _grasping)
    assert sum(c.engaged for c in cbf) > 100
    for a, b in zip(cbf, one, strict=True):
        assert _same(a, b) and a.flags == b.flags and a.engaged == b.engaged
        d = dict(b.diagnostics)
        assert d.pop("alpha") == 1.0
        if "alpha_orientation" in d:
            d["alpha"] = d.pop("alpha_orientation")
        assert {k: d[k] for k in a.diagnostics} == a.diagnostics
    va = _run(make_mode("va", "left", PARAMS), _straight, 5.0, _grasping)
    zero = _run(make_mode("adaptive", "left", _fixed_alpha(0.0), intent=FixedTarget(PARAMS.intent, TARGET)),
                _straight, 5.0, _grasping)
    for a, b in zip(va, zero, strict=True):
        assert _same(a, b) and not b.engaged and b.flags == a.flags == {"display_fine_cloud"}
        assert b.diagnostics["alpha"] == 0.0


def test_every_command_carries_alpha_and_its_reason():
    mode = make_mode("adaptive", "left", PARAMS, intent=FixedTarget(PARAMS.intent, TARGET))
    cmds = _run(mode, _straight, 4.5, _grasping)
    # stale human input: the held command repeats the last alpha
    held = mode.step(_rope(5.0), ArmInput(4.49, "left", Pose(TARGET), Pose(TARGET)), 5.0)
    assert "input_stale" in held.flags
    for c in [*cmds, held]:
        assert 0.0 <= c.diagnostics["alpha"] <= 1.0
        assert reason_name(c.diagnostics["alpha_reason"]) in REASONS
    assert held.diagnostics == cmds[-1].diagnostics
    phases = [PHASES[int(c.diagnostics["phase"])] for c in cmds]
    assert phases[0] == "approach" and phases[-1] == "transport" and "grasp" in phases
    assert reason_name(cmds[-1].diagnostics["alpha_reason"]) == "transport_hold"
    with pytest.raises(InputError, match=r"alpha_reason must be an index 0-6 into REASONS, got 7.5"):
        reason_name(7.5)


def test_perceptual_confidence_by_hand():
    t = 0.05
    assert perceptual_confidence(None, t, PARAMS.adaptive, **CONF) == 0.0
    assert perceptual_confidence(RopeState.empty(0.0), t, PARAMS.adaptive, **CONF) == 0.0
    assert perceptual_confidence(RopeState(0.0, PTS, PTS), 2.0, PARAMS.adaptive, **CONF) == 0.0  # older than rope_timeout_s
    assert perceptual_confidence(RopeState(0.0, PTS, PTS), t, PARAMS.adaptive, **CONF) == 1.0  # 0.31 m seen >= 0.3 m
    # 15 points seen (0.15 m of 0.3 m), 5 remembered (seen share 15/20): 0.5 * 0.75
    half = RopeState(0.0, PTS[:15], PTS[:15], remembered=PTS[20:25], remembered_age_s=np.ones(5))
    assert perceptual_confidence(half, t, PARAMS.adaptive, **CONF) == pytest.approx(0.5 * 0.75, abs=1e-12)
    # 0.65 s old: fresh until 0.3 s, then linear to 0 at 1 s -> 0.5; an implausible mask halves it
    old = RopeState(0.0, PTS, PTS, implausible_cameras=("left",))
    assert perceptual_confidence(old, 0.65, PARAMS.adaptive, **CONF) == pytest.approx(0.5 * 0.5, abs=1e-12)


def _feed(est: ProficiencyEstimator, path, seconds, target=TARGET, closed=lambda t: False, near=lambda t: False):
    for k in range(round(seconds / DT)):
        t = k * DT
        est.update(t, path(t).tolist(), closed(t), None if target is None else target.tolist(), near(t))


def test_proficiency_components_by_hand():
    est = ProficiencyEstimator.from_params(PARAMS)
    assert est.struggle() == A.prior_struggle  # nothing seen yet
    _feed(est, lambda t: START + (TARGET - START) * 0.1 * t, 2.0)  # straight, constant speed
    c = est.components()
    assert c["efficiency"] == pytest.approx(0.0, abs=1e-9)  # every metre travelled was gained
    assert c["hesitation"] == 0.0 and c["overshoot"] == 0.0 and c["failed_grasp"] == 0.0
    assert c["tremor"] == pytest.approx(0.0, abs=1e-9)  # constant velocity: no residual
    # filled 1.99 s of 5 s: struggle = fill * 0 + (1 - fill) * prior
    assert est.struggle() == pytest.approx((1 - 1.99 / 5.0) * A.prior_struggle, abs=1e-9)

    # moving sideways (perpendicular to the target direction from afar) gains nothing;
    # at 5 mm/s it is also hesitation, all of it
    est = ProficiencyEstimator.from_params(PARAMS)
    far = TARGET + np.array([0.0, 0.0, 1.0])
    _feed(est, lambda t: far + np.array([0.005 * t, 0.0, 0.0]), 9.5)
    c = est.components()
    # the approach is under way after the first 2 cm (4 s at 5 mm/s): the window (4.5, 9.5] s
    # holds 2.5 cm of path, none of it gained, all of it slower than 1 cm/s
    assert c["efficiency"] == pytest.approx(1.0, abs=1e-3) and c["hesitation"] == pytest.approx(1.0)
    # a resting (idle) hand never starts an approach, however long it trembles (1 mm at 8 Hz
    # for 20 s: 8 cm of path, never 2 cm from where it rests): no efficiency or hesitation evidence
    idle = ProficiencyEstimator.from_params(PARAMS)
    _feed(idle, lambda t: far + 0.001 * math.sin(2 * math.pi * 8.0 * t), 20.0)
    assert idle.components()["hesitation"] is None and idle.components()["efficiency"] is None


def _ema_gain(z_inv: complex, tau: float) -> complex:
    """Frequency response of y += k (v - y), k = 1 - exp(-dt / tau): k / (1 - (1 - k) z^-1)."""
    k = 1.0 - math.exp(-DT / tau)
    return k / (1 - (1 - k) * z_inv)


def test_tremor_of_an_8_hz_oscillation():
    """RMS band of x = A sin(w t) sampled at dt, by hand.

    The backward difference has gain |1 - e^{-j th}| / dt = 2 sin(th / 2) / dt at th = w dt; the
    band is the difference of the two EMAs (:func:`_ema_gain`); the RMS of a sinusoid is its
    amplitude / sqrt 2.
    """
    est = ProficiencyEstimator.from_params(PARAMS)
    amp, w = 0.0005, 2 * math.pi * 8.0
    _feed(est, lambda t: START + np.array([amp * math.sin(w * t), 0.0, 0.0]), 5.0, target=None)
    th = w * DT
    z_inv = complex(math.cos(th), -math.sin(th))
    diff = 2 * math.sin(th / 2) / DT
    band = abs(_ema_gain(z_inv, A.tremor_jitter_s) - _ema_gain(z_inv, A.tremor_lowpass_s))
    expected = amp * diff * band / math.sqrt(2)
    # the window's start transient and its sampling of the period: within 2 %
    assert est.components()["tremor"] * A.tremor_ref_m_per_s == pytest.approx(expected, rel=0.02)


def test_overshoot_and_failed_grasp_events_and_their_expiry():
    params = PARAMS.replace(adaptive={"window_s": 10.0})  # every event below within one window
    est = ProficiencyEstimator.from_params(params)
    deep = TARGET - np.array([0.0, 0.0, 2 * A.overshoot_depth_m])

    def dips(t):  # two entries below the overshoot depth (0.5-1 s and 1.5-2 s), else 1 cm above
        return deep if (0.5 <= t < 1.0 or 1.5 <= t < 2.0) else TARGET + np.array([0.0, 0.0, 0.01])

    # a grasp closed on the target at 2.5 s and released at 3.0 s (under failed_grasp_s): failed;
    # one closed at 3.5 s and held for 2 s: fine
    _feed(est, dips, 6.0, closed=lambda t: 2.5 <= t < 3.0 or 3.5 <= t < 5.5)
    c = est.components()
    assert c["overshoot"] == pytest.approx(2 / A.events_ref) and c["failed_grasp"] == pytest.approx(1 / A.events_ref)
    est2 = ProficiencyEstimator.from_params(params)
    # closing 5 cm from the target (> grasp_miss_m) is a failed grasp at once
    _feed(est2, lambda t: TARGET + np.array([0.05, 0.0, 0.0]), 0.5, closed=lambda t: t >= 0.2)
    assert est2.components()["failed_grasp"] == pytest.approx(1 / A.events_ref)
    # ... unless assistance brought the gripper onto the target: the grasp is judged where it closed
    est3 = ProficiencyEstimator.from_params(params)
    for k in range(50):
        t = k * DT
        est3.update(t, (TARGET + np.array([0.05, 0.0, 0.0])).tolist(), t >= 0.2, None if t >= 0.2 else
                    TARGET.tolist(), False, x_robot=(TARGET + np.array([0.005, 0.0, 0.0])).tolist())
    assert est3.components()["failed_grasp"] == 0.0
    # a window later the events have expired
    _feed(est, lambda t: TARGET + np.array([0.0, 0.0, 0.05]), 0.0)
    for k in range(int(10.0 / DT) + 2):
        t = 6.0 + k * DT
        est.update(t, (TARGET + np.array([0.0, 0.0, 0.05])).tolist(), False, TARGET.tolist(), False)
    assert est.components()["overshoot"] == 0.0 and est.components()["failed_grasp"] == 0.0


def _struggling(t: float) -> np.ndarray:
    """A hesitant operator: creeping at 5 mm/s far above the rope, with an 8 Hz tremor of 1 mm."""
    return START + np.array([0.0, 0.005 * t, 0.0]) + 0.001 * math.sin(2 * math.pi * 8.0 * t)


def test_struggling_operator_gets_authority_and_the_rate_limit_holds():
    cmds = _run(make_mode("adaptive", "left", PARAMS, intent=FixedTarget(PARAMS.intent, TARGET)), _struggling, 8.0)
    alpha = np.array([c.diagnostics["alpha"] for c in cmds])
    assert alpha[0] == A.alpha_initial
    assert np.max(np.abs(np.diff(alpha))) <= A.rate_per_s * DT + 1e-12
    assert alpha[-1] == 1.0 and reason_name(cmds[-1].diagnostics["alpha_reason"]) == "struggling"
    # ... but not with the rope mostly out of view (memory share 27/31) and no authority while stale
    sparse = PTS[::8]

    def remembered(t):
        return RopeState(t - t % 0.1, sparse, sparse, remembered=PTS[1:28], remembered_age_s=np.ones(27))

    low = _run(make_mode("adaptive", "left", PARAMS, intent=FixedTarget(PARAMS.intent, TARGET)), _struggling, 8.0,
               rope=remembered)
    assert max(c.diagnostics["alpha"] for c in low) == 0.0
    assert reason_name(low[-1].diagnostics["alpha_reason"]) == "low_confidence"


def test_proficient_operator_stays_visual():
    cmds = _run(make_mode("adaptive", "left", PARAMS, intent=FixedTarget(PARAMS.intent, TARGET)), _straight, 8.0)
    alpha = [c.diagnostics["alpha"] for c in cmds]
    assert alpha[-1] == 0.0 and reason_name(cmds[-1].diagnostics["alpha_reason"]) == "proficient"
    # the prior (struggle 0.3) allows at most a third of the authority, only in the first seconds
    assert max(alpha) <= 1.0 / 3.0 + 1e-12 and max(alpha[300:]) == 0.0


def test_hysteresis_stops_chattering():
    """Coverage toggling 0.6 <-> 0.7 each perception frame moves the target by 0.125 x ... < the band."""
    few, more = PTS[:18], PTS[:21]  # 0.18 / 0.21 m seen: confidence 0.6 / 0.7, target 0.75 / 1.0 x operator

    def toggling(t):
        pts = few if int(t / 0.1) % 2 else more
        return RopeState(t - t % 0.1, pts, pts)

    def alphas(params):
        m = make_mode("adaptive", "left", params, intent=FixedTarget(params.intent, TARGET))
        return np.array([c.diagnostics["alpha"] for c in _run(m, _struggling, 10.0, rope=toggling)])

    wide = alphas(PARAMS.replace(adaptive={"hysteresis": 0.3}))
    none = alphas(PARAMS.replace(adaptive={"hysteresis": 0.0}))
    # the last 3 s: the banded goal holds still, the unbanded one follows every frame
    assert np.ptp(wide[-300:]) == 0.0
    assert np.count_nonzero(np.diff(none[-300:])) > 100


def test_deterministic_reset_and_live_switch():
    def run():
        m = make_mode("adaptive", "left", PARAMS, intent=FixedTarget(PARAMS.intent, TARGET))
        return m, _run(m, _struggling, 4.0)

    m, a = run()
    _, b = run()
    assert all(_same(x, y) and x.diagnostics == y.diagnostics and x.flags == y.flags for x, y in zip(a, b, strict=True))
    m.reset()
    c = _run(m, _struggling, 4.0)
    assert all(_same(x, y) and x.diagnostics == y.diagnostics for x, y in zip(a, c, strict=True))
    # live: sa-cbf -> adaptive -> va never jumps by more than v_max dt per axis
    bi = BimanualAssist("sa-cbf", PARAMS)
    x_r, step = TARGET + np.array([0.0, 0.1, 0.1]), PARAMS.sa_cbf.v_max_m_per_s * DT
    prev = None
    for k in range(300):
        t = k * DT
        if k in (100, 200):
            bi.set_mode("adaptive" if k == 100 else "va")
        x_h = TARGET + np.array([0.0, 0.1 - 0.0003 * k, 0.1])
        cmd = bi.step(_rope(t), {"left": ArmInput(t, "left", Pose(x_h), Pose(x_r))}, t)["left"]
        if prev is not None:
            assert np.max(np.abs(cmd.pose.position - prev)) <= step + 1e-12
        prev = x_r = cmd.pose.position
        assert ("alpha_reason" in cmd.diagnostics) == (100 <= k < 200)


def test_bad_authority_settings():
    with pytest.raises(ConfigError, match=r"alpha_min = 0.8 must be at most alpha_max = 0.5"):
        Arbitrator.from_params(PARAMS.replace(adaptive={"alpha_min": 0.8, "alpha_max": 0.5}))
    with pytest.raises(ConfigError, match=r"struggle_low = 0.6 must be less than struggle_high = 0.5"):
        load_params(overrides={"adaptive": {"struggle_low": 0.6}})
    with pytest.raises(InputError, match=r"times must be finite and increasing, got \[1.0, 0.5\]"):
        ScheduledAuthority([1.0, 0.5], [0.0, 1.0])
    with pytest.raises(InputError, match=r"alphas must be in \[0, 1\], got \[1.5\]"):
        ScheduledAuthority([0.0], [1.5])
    with pytest.raises(InputError, match=r"times and alphas must be non-empty and of one length, got 2 and 1"):
        ScheduledAuthority([0.0, 1.0], [0.5])
