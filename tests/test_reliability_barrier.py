"""Issue 16, barrier accounting: every command against the step's and the last valid barrier."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from assistdlo.assist.barrier import HeightFieldBarrier
from assistdlo.assist.modes import make_mode
from assistdlo.params import load_params
from assistdlo.replay.barrier_audit import (
    CAUSES,
    BarrierAudit,
    CommandCheck,
    cause_of,
    invariance_tolerance,
    summarise,
)
from assistdlo.types import ArmInput, Pose, RopeState

PARAMS = load_params()
DT = 1.0 / PARAMS.control.control_rate_hz
TABLE = PARAMS.workspace.table_height_m


def test_tolerance_is_the_stated_invariance_bound():
    # tests/test_assist_properties.py: 2.0e-4 m with the paper's values (and gamma dt <= 1)
    assert PARAMS.sa_cbf.gamma * DT <= 1.0
    assert 1.9e-4 < invariance_tolerance(PARAMS.sa_cbf, PARAMS.control.control_rate_hz) < 2.1e-4


def test_causes():
    assert cause_of({"qp_clamped", "handover"}, True, True) == "qp_clamped"
    assert cause_of({"assist_unavailable", "handover"}, False, True) == "rope_lost"
    assert cause_of(set(), False, False) == "rope_lost"  # no usable rope at this step
    assert cause_of({"handover", "display_fine_cloud"}, True, True) == "handover"
    assert cause_of({"input_stale"}, False, True) == "input_stale"
    assert cause_of({"clamped"}, True, True) == "workspace_clamped"
    assert cause_of({"turn_limited"}, True, True) == "engaged"
    assert cause_of(set(), False, True) == "not_engaged"


def test_summarise_by_hand():
    tol = 1e-4
    c = [CommandCheck(0.00, "left", "sa-cbf", "engaged", 0.002, 0.002),
         CommandCheck(0.01, "left", "sa-cbf", "qp_clamped", -0.003, -0.003),
         CommandCheck(0.02, "left", "sa-cbf", "rope_lost", None, -0.014),
         CommandCheck(0.04, "left", "sa-cbf", "rope_lost", None, -0.00005),  # within tolerance
         CommandCheck(0.50, "left", "sa-cbf", "engaged", 0.0, 0.0),  # after a 0.46 s gap
         CommandCheck(0.00, "right", "sa-cbf", "handover", -0.001, -0.001)]
    s = summarise(c, tol, max_gap_s=0.1)
    assert s["commands"] == 6 and s["tolerance_m"] == tol
    # step barrier: 4 defined; below: the clamped one (0.01 s to the next) and right's only one (0 s)
    assert s["step"]["commands"] == 4 and s["step"]["n_below"] == 2
    assert s["step"]["min_h_m"] == -0.003
    assert s["step"]["time_below_s"] == pytest.approx(0.01)
    # last valid barrier: the fallback's -14 mm counts, for 0.02 s (until the next command)
    assert s["last_valid"]["n_below"] == 3 and s["last_valid"]["min_h_m"] == -0.014
    lost = s["last_valid"]["by_cause"]["rope_lost"]
    assert lost == {"commands": 2, "min_h_m": -0.014, "n_below": 1, "time_below_s": pytest.approx(0.02)}
    assert s["step"]["by_cause"]["rope_lost"]["commands"] == 0
    assert set(s["step"]["by_cause"]) == set(CAUSES)


def _rope(rng: np.random.Generator, n: int) -> np.ndarray:
    """A smooth random rope on the table, one point per centimetre."""
    heading = rng.uniform(0, 2 * np.pi) + np.cumsum(rng.normal(0.0, 0.25, n))
    xy = np.cumsum(0.01 * np.column_stack([np.cos(heading), np.sin(heading)]), axis=0)
    xy -= xy.mean(axis=0) - [0.45, 0.0]
    return np.column_stack([xy, np.full(n, TABLE + 0.006)])


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), keep=st.integers(0, 3), lost=st.booleans(),
       solver=st.sampled_from(["exact", "exact", "osqp"]))
def test_qp_commands_never_below_tolerance_unless_flagged_through_rope_collapses(seed, keep, lost, solver):
    """Random rope collapses (22 -> `keep` points, or gone): only qp_clamped goes below -tol."""
    rng = np.random.default_rng(seed)
    pts = _rope(rng, 22)
    mode = make_mode("sa-cbf", "left", PARAMS, solver=solver)
    audit = BarrierAudit.from_params(PARAMS)
    target = pts[int(rng.integers(len(pts)))]
    x_h = np.append(target[:2] + rng.uniform(-0.05, 0.05, 2), TABLE + rng.uniform(0.03, 0.08))
    x_r = x_h.copy()
    t_collapse = rng.uniform(0.3, 0.9)
    stamp, seen = 0.0, pts
    engaged = 0
    for k in range(150):
        t = k * DT
        if t >= t_collapse and seen is pts:
            stamp = t  # a new estimate: 22 points collapse to `keep` of them (0: empty)
            seen = pts[np.sort(rng.choice(len(pts), keep, replace=False))] if keep else pts[:0]
        if lost and t >= t_collapse + 0.2:
            rope = None  # perception lost entirely
        else:
            rope = RopeState(stamp if seen is not pts else t - t % 0.1, seen, seen)
        # the operator reaches down to the target and sweeps along the table
        x_h = x_h + DT * (0.3 * (target - x_h) + 0.05 * rng.normal(size=3))
        cmd = mode.step(rope, ArmInput(t, "left", Pose(x_h), Pose(x_r)), t)
        check = audit.add(cmd, rope, mode)
        if check.cause == "engaged":
            engaged += 1
            # the invariance: the QP's own unflagged command is never below its own barrier
            assert check.h_step_m >= -invariance_tolerance(PARAMS.sa_cbf, PARAMS.control.control_rate_hz), (k, check)
            own = mode.last_barrier.compute_barrier(cmd.pose.position)
            assert check.h_step_m == own  # measured against the QP's very barrier
        x_r = cmd.pose.position
    assert engaged > 10  # the property was exercised
    report = audit.report()
    assert report["step"]["by_cause"]["engaged"]["n_below"] == 0
    assert report["last_valid"]["commands"] == 150  # every command measured (the first had a rope)


def test_collapse_below_the_old_funnel_is_booked_as_qp_clamped_or_rope_lost():
    """A command deep in a funnel whose rope points vanish: counted, never hidden."""
    rng = np.random.default_rng(7)
    pts = _rope(rng, 22)
    mode = make_mode("sa-cbf", "left", PARAMS)
    audit = BarrierAudit.from_params(PARAMS)
    target = pts[11]
    barrier = HeightFieldBarrier.from_params(pts, PARAMS)
    x = target.copy()
    x[2] = barrier.surface(x[None, :2])[0] + barrier.eps + 1e-4  # at the bottom of the funnel
    x_h = x.copy()
    for k in range(60):
        t = k * DT
        rope = RopeState(0.0, pts, pts) if t < 0.2 else RopeState(0.2, pts[[0, 21]], pts[[0, 21]])
        cmd = mode.step(rope, ArmInput(t, "left", Pose(x_h), Pose(x)), t)
        audit.add(cmd, rope, mode)
        x = cmd.pose.position
    rep = audit.report()
    assert rep["step"]["by_cause"]["qp_clamped"]["n_below"] > 0
    assert rep["step"]["by_cause"]["qp_clamped"]["min_h_m"] < -0.005  # the raised surface
    assert rep["step"]["by_cause"]["engaged"]["n_below"] == 0
    assert math.isclose(rep["step"]["by_cause"]["qp_clamped"]["time_below_s"],
                        DT * rep["step"]["by_cause"]["qp_clamped"]["n_below"], rel_tol=1e-9)


@pytest.mark.slow
def test_barrier_accounting_on_the_sample_trial_reports_the_fallback_violations(monkeypatch, tmp_path):
    # case 2: after the rope estimate collapsed and control fell back to the operator, commands
    # went up to 14 mm below the last barrier uncounted; two QP commands were 3.3 and 1.3 mm below
    from pathlib import Path

    from assistdlo.loop import AssistLoop
    from assistdlo.replay.run import replay_trial

    audit = BarrierAudit.from_params(PARAMS)
    step = AssistLoop.on_arm_input

    def audited(self, inp):  # the real replay, every command also goes through the audit
        cmd = step(self, inp)
        audit.add(cmd, self.rope_state(inp.stamp), self.assist.arms[inp.arm])
        return cmd

    monkeypatch.setattr(AssistLoop, "on_arm_input", audited)
    sample = Path(__file__).resolve().parents[1] / "data" / "samples" / "sample_trial.bag"
    summary = replay_trial(sample, tmp_path, mode="sa-cbf", params=PARAMS)
    rep = audit.report()
    assert rep["commands"] == len(audit.checks) > 500
    lost = rep["last_valid"]["by_cause"]["rope_lost"]
    assert lost["n_below"] > 100 and lost["min_h_m"] < -0.010  # the fallback steps, 14 mm
    assert lost["time_below_s"] > 1.0
    clamped = rep["step"]["by_cause"]["qp_clamped"]
    assert clamped["n_below"] == 2 and -0.004 < clamped["min_h_m"] < -0.003
    assert rep["step"]["by_cause"]["engaged"]["n_below"] == 0
    # the old metric saw none of the fallback violations
    assert summary["min_barrier_h_m"] > lost["min_h_m"]
