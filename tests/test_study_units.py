"""In-silico study parts: crossings, layouts, designs, skills, judges, disturbance, oracle frames."""

from __future__ import annotations

import numpy as np
import pytest

from assistdlo.errors import ConfigError, InputError
from assistdlo.params import load_params
from assistdlo.study.design import _williams, load_design, trial_specs
from assistdlo.study.layout import count_crossings, crossings, layout_points
from assistdlo.study.skill import draw_skill, mode_family, skill_in_mode
from assistdlo.study.trial import CrossingJudge, Disturbance

R = 0.006


def _line(a, b, n=10, z=R):
    t = np.linspace(0, 1, n)[:, None]
    p = np.asarray(a, float) + t * (np.asarray(b, float) - np.asarray(a, float))
    return np.column_stack([p, np.full(n, z)])


def test_a_hand_made_curl_has_one_crossing_with_the_raised_strand_over():
    # up the y axis, round a loop to the right, back across the first strand (raised) and on
    first = _line([0, 0], [0, 0.3], 12)
    loop = np.column_stack([0.1 * np.cos(np.linspace(np.pi, -0.5 * np.pi, 20)) + 0.1,
                            0.1 * np.sin(np.linspace(np.pi, -0.5 * np.pi, 20)) + 0.3, np.full(20, R)])
    back = _line([0.1, 0.2], [-0.2, 0.2], 12, z=3 * R)
    pts = np.vstack([first, loop[1:], back[1:]])
    cr = crossings(pts, R)
    assert count_crossings(pts, R) == 1
    over, under = cr[0]
    assert pts[over, 2] > pts[under, 2] and over > under  # the later, raised strand is over
    assert count_crossings(_line([0, 0], [0.5, 0.1], 30), R) == 0


@pytest.mark.parametrize("k", [1, 2, 3])
def test_layouts_have_the_crossings_asked_for_and_are_seeded(k):
    for seed in range(4):
        a = layout_points(24, 0.9, R, np.array([0.45, 0.0]), seed, k)
        b = layout_points(24, 0.9, R, np.array([0.45, 0.0]), seed, k)
        assert a.shape == (25, 3) and np.array_equal(a, b)
        assert count_crossings(a, R) == k
        chord = np.linalg.norm(np.diff(a[:, :2], axis=0), axis=1)
        assert np.all(chord <= 0.9 / 24 + 1e-12) and np.all(chord > 0.5 * 0.9 / 24)  # arc >= chord (tight turns: shorter)
        assert np.max(np.abs(a[:, :2] - [0.45, 0.0])) < 0.34


def test_williams_rows_balance_first_order_carryover():
    # 4 conditions: each ordered pair (a, b) follows once over the 4 rows (Williams 1949)
    rows = [_williams(4, r) for r in range(4)]
    assert all(sorted(r) == [0, 1, 2, 3] for r in rows)
    pairs = [(r[i], r[i + 1]) for r in rows for i in range(3)]
    assert len(set(pairs)) == 12
    assert all(sorted(r[c] for r in rows) == [0, 1, 2, 3] for c in range(4))  # a Latin square


def test_design_trials_pair_layouts_across_modes(tmp_path):
    d = load_design(data={"participants": {"naive": 2, "expert": 1}, "modes": ["pt", "va", "sa-cbf"],
                          "ropes": ["Blue", "Green"], "seed": 3, "time_limit_s": 30.0})
    specs = trial_specs(d)
    assert len(specs) == d.n_trials == 3 * 3 * 2
    by = {(s["participant"], s["rope"], s["mode"]): s for s in specs}
    for pid in ("N01", "N02", "E01"):
        for rope in ("Blue", "Green"):
            seeds = {by[(pid, rope, m)]["layout_seed"] for m in ("pt", "va", "sa-cbf")}
            assert len(seeds) == 1  # the same tangle under every mode
        mine = [s for s in specs if s["participant"] == pid]
        assert [s["order"] for s in mine] == list(range(1, 7))
        assert len({s["skill"]["tremor_m"] for s in mine}) == 1  # one skill draw per participant
    assert trial_specs(d) == specs


@pytest.mark.parametrize(("data", "match"), [
    ({"participants": {"novice": 2}}, "participants.novice"),
    ({"participants": {"naive": 1}, "modes": ["pt", "telepathy"]}, "modes"),
    ({"participants": {"naive": 1}, "ropes": ["Purple"]}, "ropes"),
    ({"participants": {"naive": 1}, "perception": "psychic"}, "perception"),
    ({"participants": {"naive": 1}, "time_limit_s": -1}, "time_limit_s"),
    ({"participants": {"naive": 1}, "colour": "red"}, "colour"),
    ({"participants": {"naive": 1}, "params": {"insilico": {"nope": 1}}}, "nope"),
])
def test_bad_designs_are_one_clear_error(data, match):
    with pytest.raises((ConfigError, InputError), match=match):
        load_design(data=data)


def test_a_missing_design_file_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        load_design(tmp_path / "none.toml")


def test_skills_are_seeded_and_groups_differ():
    p = load_params()
    a = draw_skill("naive", p.insilico, np.random.default_rng(1))
    assert a == draw_skill("naive", p.insilico, np.random.default_rng(1))
    naive = [draw_skill("naive", p.insilico, np.random.default_rng(s)) for s in range(200)]
    expert = [draw_skill("expert", p.insilico, np.random.default_rng(s)) for s in range(200)]
    for k in ("tremor_m", "hesitation_s", "grasp_error_m", "p_under"):
        assert np.median([getattr(s, k) for s in naive]) > np.median([getattr(s, k) for s in expert])
    assert np.median([s.speed_m_per_s for s in expert]) > np.median([s.speed_m_per_s for s in naive])
    with pytest.raises(InputError, match="expertise"):
        draw_skill("novice", p.insilico, np.random.default_rng(0))


def test_mode_families_come_from_the_modes_and_apply_the_frozen_factors():
    p = load_params(overrides={"insilico": {"visual_depth_factor": 0.5, "visual_grasp_error_factor": 0.25}})
    from assistdlo.assist.modes import make_mode

    assert mode_family(make_mode("pt", "left", p)) == "own"
    assert {mode_family(make_mode(m, "left", p)) for m in ("va", "sa-lb", "sa-cbf", "adaptive")} == {"visual"}
    s = draw_skill("naive", p.insilico, np.random.default_rng(0))
    v = skill_in_mode(s, "visual", p.insilico)
    assert v.depth_error_m == pytest.approx(0.5 * s.depth_error_m)
    assert v.grasp_error_m == pytest.approx(0.25 * s.grasp_error_m)
    assert v.tremor_m == s.tremor_m and skill_in_mode(s, "own", p.insilico) == s


def test_crossing_judge_stamps_the_start_of_a_held_state():
    j = CrossingJudge(1.0)
    ts = np.arange(0, 5, 0.01)
    free = (ts >= 1.0) & (ts < 1.5) | (ts >= 2.0)
    out = [j.update(float(t), bool(f)) for t, f in zip(ts, free, strict=True)]
    got = [o for o in out if o is not None]
    assert got == [pytest.approx(2.0)]
    assert out.index(got[0]) == 300  # confirmed 1 s later


def test_disturbance_counts_only_points_outside_the_neighbourhood():
    rope = np.column_stack([np.linspace(0, 1, 21), np.zeros(21), np.zeros(21)])
    d = Disturbance(0.1)
    aim = np.array([0.5, 0.0, 0.0])
    d.update(1, aim, rope)
    moved = rope.copy()
    moved[10, 1] += 0.05   # inside the neighbourhood: ignored
    moved[0, 1] += 0.02    # outside: counted
    d.update(1, aim, moved)
    d.update(1, None, moved)
    d.update(1, None, None)  # between approaches the rope is not read
    assert d.per_grasp == [pytest.approx(0.02)]
    with pytest.raises(ValueError, match="rope is needed"):
        d.update(2, aim, None)


def test_opencv_fills_the_same_disc_pixels_in_a_colour_and_a_depth_image():
    # the oracle draws each disc once, into a float32 depth canvas, and colours the rgb frame where
    # the canvas was drawn: that holds because the filled-disc rasteriser picks pixels by geometry
    # alone (sub-pixel centres and radii, discs cut by the image border, tiny and huge radii)
    import cv2

    rng = np.random.default_rng(7)
    h, w, shift = 45, 80, 4
    for _ in range(300):
        rgb = np.zeros((h, w, 3), np.uint8)
        depth = np.full((h, w), -np.inf, np.float32)
        centre = tuple(int(c) for c in rng.integers(-40 << shift, 120 << shift, 2))
        radius = int(rng.integers(1 << shift, 60 << shift)) if rng.random() < 0.5 else int(rng.integers(0, 4 << shift))
        cv2.circle(rgb, centre, radius, (10, 20, 30), -1, cv2.LINE_8, shift)
        cv2.circle(depth, centre, radius, 0.5, -1, cv2.LINE_8, shift)
        np.testing.assert_array_equal(rgb.any(axis=2), depth != -np.inf)


def test_oracle_frame_sees_the_table_at_its_depth_and_the_rope_in_its_colour():
    from assistdlo.online.sim import MujocoSim
    from assistdlo.study.oracle import OracleCamera

    p = load_params(overrides={"online": {"sim_width_px": 160, "sim_height_px": 90},
                               "insilico": {"oracle_noise_m": 0.0}})
    sim = MujocoSim(p, "Green", "straight", render=False)
    f = OracleCamera.from_params(sim, p)("left", 0.25)
    assert f.rgb.shape == (90, 160, 3) and f.depth_m.shape == (90, 160) and f.stamp == 0.25
    rope = np.all(f.rgb == np.array(sim.spec.rope.colour_rgb, dtype=np.uint8), axis=-1)
    assert 20 < rope.sum() < 0.5 * rope.size
    # back-project the table pixels: they lie on the table plane (z = table height)
    vv, uu = np.nonzero(~rope & np.isfinite(f.depth_m))
    z = f.depth_m[vv, uu].astype(float)
    K, T = f.K, f.T_world_camera
    pc = np.stack([(uu - K[0, 2]) / K[0, 0] * z, (vv - K[1, 2]) / K[1, 1] * z, z], axis=1)
    pw = pc @ T[:3, :3].T + T[:3, 3]
    assert np.max(np.abs(pw[:, 2] - sim.spec.table_height_m)) < 1e-4
    # rope pixels back-project onto the rope's top surface (within noise-free quantisation)
    vv, uu = np.nonzero(rope)
    z = f.depth_m[vv, uu].astype(float)
    pc = np.stack([(uu - K[0, 2]) / K[0, 0] * z, (vv - K[1, 2]) / K[1, 1] * z, z], axis=1)
    pw = pc @ T[:3, :3].T + T[:3, 3]
    assert np.all(pw[:, 2] > sim.spec.table_height_m) and np.all(pw[:, 2] < sim.spec.table_height_m + 4 * R)
    sim.close()


def test_set_layout_puts_the_joints_on_the_polyline():
    from assistdlo.online.sim import MujocoSim

    p = load_params(overrides={"online": {"sim_rope_segments": 36, "sim_rope_length_m": 1.2}})
    sim = MujocoSim(p, "Blue", "straight", render=False, memory_tau_s=0.3)
    n, seg = sim.spec.n_segments, sim.spec.segment_m
    pts = layout_points(n, sim.spec.length_m, sim.rope_radius_m(), np.array([0.45, 0.0]), 2, 1)
    sim.set_layout(pts)
    got = sim.rope_polyline()
    assert got.shape == (n + 1, 3)
    assert np.allclose(np.linalg.norm(np.diff(got, axis=0), axis=1), seg, atol=1e-9)
    assert np.max(np.linalg.norm(got - pts, axis=1)) < 0.5 * seg  # chord directions, exact lengths
    sim.settle(1.0)  # plastic memory: the laid loops stay
    assert count_crossings(sim.rope_polyline(), sim.rope_radius_m()) == 1
    with pytest.raises(InputError, match="shape"):
        sim.set_layout(pts[:-1])
    sim.close()


def test_cli_refuses_a_bad_design_in_one_line(tmp_path, capsys):
    from assistdlo.cli import main

    bad = tmp_path / "bad.toml"
    bad.write_text('participants = { naive = 1 }\nmodes = ["pt", "warp"]\n')
    assert main(["study", "simulate", "--design", str(bad), "--out", str(tmp_path / "runs")]) == 2
    err = capsys.readouterr().err
    assert "modes = 'warp'" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "runs").exists()
    assert main(["study", "report", str(tmp_path / "none"), "--out", str(tmp_path / "rep")]) == 2
    assert "no design file" in capsys.readouterr().err
