"""Funnel versus magnet (paper Figs 4-5), measured on the scripted scene."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from assistdlo import cli
from assistdlo.assist.funnel import FUNNEL_FREE_SIGMAS, run_funnel, sweep_funnel, sweep_summary
from assistdlo.commands.assist import demo
from assistdlo.params import load_params

PARAMS = load_params()
C = PARAMS.sa_cbf
DT = 1.0 / PARAMS.control.control_rate_hz
# the discrete-time invariance tolerance derived in tests/test_assist_properties.py
TOL = C.zeta_m / (2 * C.sigma_m**2) * 2 * (C.v_max_m_per_s * DT) ** 2 + 1e-7


@pytest.fixture(scope="module")
def funnel():
    return run_funnel(PARAMS)


def test_scene_is_what_it_claims(funnel):
    scene, _ = funnel
    # start and target on either side of the intervening strand, start inside the safe set
    strand_x = scene.centreline[scene.strand, 0]
    assert scene.start[0] < strand_x.min() and strand_x.max() < scene.target[0]
    assert np.linalg.norm(scene.centreline[scene.strand] - scene.target, axis=1).min() > PARAMS.intent.r_step_m
    np.testing.assert_allclose(scene.human_path[0], scene.start)
    np.testing.assert_allclose(scene.human_path[-1], scene.target)


def test_outside_all_funnels_sa_cbf_stays_eps_above_z0(funnel):
    _, res = funnel
    tail = C.zeta_m * math.exp(-(FUNNEL_FREE_SIGMAS**2) / 2.0)  # funnel depth left at 4 sigma
    for label in ("SA-CBF (all)", "SA-CBF (target)"):
        assert res[label].min_height_free >= C.epsilon_m - tail - TOL
        assert res[label].h_min >= -TOL
    # the magnet ignores the barrier: SA-LB cuts below z0 + eps on its way down
    assert res["SA-LB"].min_height_free < C.epsilon_m - 0.005


def test_every_mode_ends_at_the_target(funnel):
    _, res = funnel
    for label in ("SA-CBF (all)", "SA-CBF (target)"):
        assert res[label].final_distance < 0.005
    assert res["SA-LB"].final_distance < 0.005


def test_sa_lb_passes_through_the_intervening_strand(funnel):
    scene, res = funnel
    # within the rope radius of the strand's centreline = negative surface clearance
    assert res["SA-LB"].min_clearance_strand < 0.0
    d = cKDTree(scene.centreline[scene.strand]).query(res["SA-LB"].path)[0].min()
    assert d < scene.radius_m


def test_target_funnels_clear_the_intervening_strand_and_beat_sa_lb(funnel):
    scene, res = funnel
    tgt = res["SA-CBF (target)"]
    assert tgt.min_clearance_strand > res["SA-LB"].min_clearance_strand
    assert tgt.min_clearance_strand > 0.0
    # over every other strand (horizontally within a rope radius of a rope point outside the
    # target's r_step neighbourhood) the height above z0 is at least eps minus the tail of
    # the target's own funnel there: eps - zeta exp(-D^2 / (2 sigma^2)), D = distance to the
    # nearest funnel point; here that is >= 95 % of eps
    far = np.linalg.norm(scene.centreline - scene.target, axis=1) > PARAMS.intent.r_step_m
    near_coarse = np.linalg.norm(scene.coarse - scene.target, axis=1) <= PARAMS.intent.r_step_m
    d_other = cKDTree(scene.centreline[far][:, :2]).query(tgt.path[:, :2])[0]
    over = d_other < scene.radius_m
    over &= cKDTree(scene.centreline[~far][:, :2]).query(tgt.path[:, :2])[0] > 2 * C.sigma_m
    assert over.sum() > 3
    D = cKDTree(scene.coarse[near_coarse][:, :2]).query(tgt.path[over, :2])[0]
    height = tgt.path[over, 2] - (PARAMS.workspace.table_height_m + C.z0_above_table_m)
    bound = C.epsilon_m - C.zeta_m * np.exp(-(D**2) / (2 * C.sigma_m**2))
    assert np.all(height >= bound - TOL)
    assert height.min() >= 0.95 * C.epsilon_m


def test_all_funnels_let_sa_cbf_dip_into_the_intervening_strand(funnel):
    """Measured: with a funnel under every point (the paper's barrier) the path slides down
    the intervening strand's funnel (bottom at z0 - zeta + eps, the table here) and crosses
    it lower than SA-LB does in this scene."""
    scene, res = funnel
    cbf = res["SA-CBF (all)"]
    assert cbf.min_clearance_strand < 0.0
    over = cKDTree(scene.centreline[scene.strand][:, :2]).query(cbf.path[:, :2])[0] < scene.radius_m
    assert cbf.path[over, 2].min() < C.epsilon_m / 2


@pytest.mark.xfail(strict=True, reason="measured: the 'all' barrier lets SA-CBF cross the strand lower than SA-LB here")
def test_paper_claim_all_funnels_clear_the_strand_better_than_sa_lb(funnel):
    _, res = funnel
    assert res["SA-CBF (all)"].min_clearance_strand > res["SA-LB"].min_clearance_strand


def test_sweep_all_funnels_never_beat_sa_lb_where_sa_lb_enters_the_strand():
    """The comparison over approach geometry and speed (a corner of the CLI's 54-scene grid).

    Why the 'all' barrier cannot win where SA-LB enters the strand: SA-LB's path is the
    straight human line (both blend terms lie on it), so it enters the strand only for a
    shallow approach (start height H well below the start distance D). v_target =
    (x_a - x_r)/dt saturates the box, so SA-CBF moves at v_max on every axis: a 45 degree
    descent, below that line whenever H < D, until it meets the barrier; and at the strand
    the barrier's own funnel (slope at most zeta/(sigma sqrt(e)) = 0.61 < 1, followable at
    v_max) takes it down to z0 - zeta + eps, the grasp height. Only a steep start (H > D)
    keeps it above, and there SA-LB is far above the strand too.
    """
    rows = sweep_funnel(PARAMS, start_heights_m=(0.025, 0.04, 0.15), start_distances_m=(0.1, 0.3),
                        human_speeds_m_per_s=(0.1,))
    crossing = [r for r in rows if r.sa_lb_crosses]
    assert {(r.start_height_m, r.start_distance_m) for r in crossing} == {(0.025, 0.3), (0.04, 0.3)}
    for r in crossing:
        assert r.sa_cbf_all < r.sa_lb  # measured: -5.3 / -6.0 mm against -2.9 / -0.2 mm
        assert r.sa_cbf_target > 0.0  # 'target' funnels pass over it (+6.8 mm: eps above z0 less the diameter)
    steep = next(r for r in rows if (r.start_height_m, r.start_distance_m) == (0.15, 0.1))
    assert steep.sa_cbf_all > steep.sa_lb > 0.0  # the steep start: SA-CBF goes over, SA-LB never near
    text = "\n".join(sweep_summary(rows))
    assert f"SA-LB enters the strand in 2 of {len(rows)} scenes; in those SA-CBF (all) clears it better in 0" in text


def test_demo_writes_figures_atomically_and_reports(tmp_path):
    lines = demo(tmp_path, PARAMS)
    figs = sorted((tmp_path / "figures").iterdir())
    assert [f.name for f in figs] == ["funnel_magnet_front.png", "funnel_magnet_top.png"]
    for f in figs:
        assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f.stat().st_size > 10_000
    text = "\n".join(lines)
    for label in ("SA-LB", "SA-CBF (all)", "SA-CBF (target)"):
        assert label in text
    assert "clearance to intervening strand" in text


def test_cli_assist_funnel(tmp_path, capsys):
    assert cli.main(["assist", "funnel", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "SA-CBF (target)" in out and "mm" in out
    assert (tmp_path / "figures" / "funnel_magnet_top.png").exists()


def test_cli_assist_funnel_sweep_writes_the_table(tmp_path, capsys):
    assert cli.main(["assist", "funnel", "--out", str(tmp_path), "--sweep"]) == 0
    out = capsys.readouterr().out
    assert "SA-LB enters the strand in 15 of 54 scenes; in those SA-CBF (all) clears it better in 0" in out
    lines = (tmp_path / "funnel_sweep.csv").read_text().splitlines()
    assert lines[0].startswith("start_height_m,") and len(lines) == 1 + 54
