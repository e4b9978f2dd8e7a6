"""Safety of the adaptive mode whatever alpha does: random alpha traces on random ropes.

Whenever the command engages, it is SA-CBF's QP step: the speed cap holds and
the barrier is forward invariant to the same tolerance as SA-CBF's own
(tests/test_assist_properties.py derives it: 2.0e-4 m with the paper's values),
and on every engaged step the QP's constraint grad h . v* >= -kappa(h) holds at
x_r (v* = (x - x_r) / dt). alpha scales the attraction and the engagement
radius only.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from assistdlo.assist.arbitration import ScheduledAuthority
from assistdlo.assist.barrier import HeightFieldBarrier
from assistdlo.assist.intent import FixedTarget
from assistdlo.assist.modes import make_mode
from assistdlo.types import ArmInput, Pose, RopeState
from tests.test_assist_properties import PARAMS, STEP, TOL, _random_rope

C = PARAMS.sa_cbf
DT = 1.0 / PARAMS.control.control_rate_hz


# switch times (s) and authorities after the first segment, which starts at 0 with alpha >= 0.7
alpha_traces = st.lists(st.tuples(st.floats(0.05, 1.2), st.floats(0.0, 1.0)), min_size=0, max_size=12)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), funnels=st.sampled_from(["all", "target"]),
       alpha0=st.floats(0.7, 1.0), trace=alpha_traces, speed=st.floats(0.01, 0.6))
def test_barrier_stays_hard_under_random_alpha(seed, funnels, alpha0, trace, speed):
    rng = np.random.default_rng(seed)
    pts = _random_rope(rng)
    target = pts[int(rng.integers(len(pts)))]
    switches = dict(sorted((round(t, 3), a) for t, a in trace))
    times = [0.0, *switches]
    alphas = [alpha0, *switches.values()]
    authority = ScheduledAuthority(times, alphas)
    intent = FixedTarget(PARAMS.intent, target) if funnels == "target" else None
    mode = make_mode("adaptive", "left", PARAMS, funnels=funnels, intent=intent, authority=authority)
    barrier = HeightFieldBarrier.from_params(pts, PARAMS, funnels=funnels, target=target)
    x = np.append(target[:2] + rng.uniform(-0.12, 0.12, 2), 0.0)
    x[2] = barrier.surface(x[None, :2])[0] + barrier.eps + rng.uniform(0.0, 0.06)
    x_h, x_r = x.copy(), x.copy()
    h_prev = barrier.compute_barrier(x_r)
    engaged = 0
    for k in range(120):
        t = k * DT
        x_h = x_h + speed * DT * rng.normal(size=3) / math.sqrt(3.0)
        x_h[2] = max(x_h[2], PARAMS.workspace.table_height_m)
        cmd = mode.step(RopeState(t - t % 0.1, pts, pts), ArmInput(t, "left", Pose(x_h), Pose(x_r)), t)
        x_new = cmd.pose.position
        alpha = cmd.diagnostics["alpha"]
        assert alpha == authority.alphas[max(0, int(np.searchsorted(times, t, side="right")) - 1)]
        assert not (cmd.engaged and alpha == 0.0)  # alpha = 0 is VA: never engaged
        if cmd.engaged and k > 0:
            assert float(np.max(np.abs(x_new - x_r))) <= STEP + 1e-15
            h_new = barrier.compute_barrier(x_new)
            assert h_new >= min(h_prev, 0.0) - TOL, (k, alpha, h_prev, h_new)
            if "handover" not in cmd.flags and "clamped" not in cmd.flags and "qp_clamped" not in cmd.flags:
                h, (gx, gy, _) = barrier.evaluate(x_r.tolist())
                v = (x_new - x_r) / DT
                kappa = C.gamma * h + C.beta * h**3
                assert gx * v[0] + gy * v[1] + v[2] >= -kappa - 1e-9, (k, alpha)
            engaged += 1
        x_r = x_new
        h_prev = barrier.compute_barrier(x_r)
    # the start is within 0.19 m of the target, inside the first segment's alpha eps_e >= 0.21 m
    assert engaged > 0 or (len(times) > 1 and times[1] < 0.1)  # the property was exercised
