"""``assistdlo perceive`` on image files (PNG, JPEG, any size) and the perception demo step."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from assistdlo.cli import main
from assistdlo.params import load_params


def photo(path: Path, size=(1280, 960), quality: int = 85) -> np.ndarray:
    """A photo-like image: an orange cable (14 px) on a textured grey desk, blurred, JPEG'd.

    Returns the true centreline (N, 2) in pixels.
    """
    w, h = size
    rng = np.random.default_rng(11)
    base = cv2.resize(rng.normal(150, 12, (h // 16, w // 16)).astype(np.float32), (w, h))
    img = np.repeat(base[:, :, None], 3, axis=2) * np.array([1.0, 0.98, 0.93]) + rng.normal(0, 4, (h, w, 3))
    t = np.linspace(0, 1, 1500)
    cl = np.column_stack([0.1 * w + 0.8 * w * t, 0.5 * h + 0.25 * h * np.sin(2.5 * np.pi * t)])
    m = np.zeros((h, w), np.uint8)
    cv2.polylines(m, [np.rint(cl * 16).astype(np.int32)], False, 1, thickness=14, shift=4)
    shade = 0.55 + 0.45 * np.clip(cv2.distanceTransform(m, cv2.DIST_L2, 3) / 7, 0, 1)
    img[m > 0] = np.array([240.0, 120.0, 25.0]) * shade[m > 0, None]
    img = cv2.GaussianBlur(np.clip(img, 0, 255).astype(np.uint8), (0, 0), 1.0)
    bgr = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    if path.suffix == ".jpg":
        cv2.imwrite(str(path), bgr, [cv2.IMWRITE_JPEG_QUALITY, quality])
    else:
        cv2.imwrite(str(path), bgr)
    return cl


def near(nodes: np.ndarray, cl: np.ndarray, tol: float) -> float:
    from scipy.spatial import cKDTree

    return float(np.mean(cKDTree(cl).query(nodes)[0] <= tol))


@pytest.mark.parametrize(("suffix", "size"), [(".jpg", (1280, 960)), (".png", (500, 333))])
def test_perceive_photo_without_prompts_uses_the_foreground(tmp_path, capsys, suffix, size) -> None:
    img = tmp_path / f"rope{suffix}"
    cl = photo(img, size)
    out, over = tmp_path / "out.json", tmp_path / "over.png"
    assert main(["perceive", str(img), "--json", str(out), "--overlay", str(over)]) == 0
    doc = json.loads(out.read_text())
    assert doc["image_size"] == list(size) and doc["mask_source"] == "foreground"
    assert any("no prompts" in n for n in doc["notes"])
    nodes = np.array(doc["nodes_px"])
    assert len(nodes) > 100 and len(doc["path"]) > 100
    assert near(nodes, cl, 3.0) >= 0.95
    assert cv2.imread(str(over)).shape[:2] == (size[1], size[0])
    assert "foreground" in capsys.readouterr().out


def test_perceive_with_prompts_mask_and_depth(tmp_path) -> None:
    img = tmp_path / "rope.png"
    cl = photo(img, (640, 480))
    prompts = [f"{u:.1f},{v:.1f}" for u, v in cl[::300]]
    out = tmp_path / "p.json"
    args = ["perceive", str(img), "--json", str(out)]
    for p in prompts:
        args += ["--prompt", p]
    assert main(args) == 0
    doc = json.loads(out.read_text())
    assert doc["mask_source"] == "instance" and not doc["notes"] and not doc["implausible"]
    assert near(np.array(doc["nodes_px"]), cl, 3.0) >= 0.95
    # depth: 0.5 m everywhere except a hole; intrinsics fx=fy=500, c=(320, 240)
    depth = np.full((480, 640), 500, np.uint16)
    depth[:, :100] = 0
    cv2.imwrite(str(tmp_path / "d.png"), depth)
    mask = np.zeros((480, 640), np.uint8)
    cv2.polylines(mask, [np.rint(cl).astype(np.int32)], False, 255, thickness=14)
    cv2.imwrite(str(tmp_path / "m.png"), mask)
    out2 = tmp_path / "d.json"
    assert main(["perceive", str(img), "--mask", str(tmp_path / "m.png"), "--depth", str(tmp_path / "d.png"),
                 "--intrinsics", "500,500,320,240", "--json", str(out2)]) == 0
    doc2 = json.loads(out2.read_text())
    assert doc2["mask_source"] == "given"
    nodes = np.array(doc2["nodes_px"])
    pts = doc2["points_cam"]
    offset = load_params().perception.surface_offset_m
    for (u, v), p in zip(nodes, pts, strict=True):
        if u < 97:  # the window reaches valid depth only from u = 98 on
            assert p is None
        elif u > 103:
            ray = np.array([(u - 320) / 500, (v - 240) / 500, 1.0])
            np.testing.assert_allclose(p, 0.5 * ray + offset * ray / np.linalg.norm(ray), atol=2e-6)
    assert 0 < doc2["n_valid_points"] < len(nodes)


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--depth", "D", "--intrinsics", "1,2"], "--intrinsics must be 4"),
        (["--depth", "D"], "--depth needs --intrinsics"),
        (["--prompt", "5"], "--prompt must be 2"),
        (["--prompt", "9999,5"], "inside the"),
    ],
)
def test_perceive_bad_arguments_exit_2(tmp_path, capsys, extra, match) -> None:
    img = tmp_path / "rope.png"
    photo(img, (320, 240))
    depth = tmp_path / "d.png"
    cv2.imwrite(str(depth), np.full((240, 320), 400, np.uint16))
    extra = [str(depth) if a == "D" else a for a in extra]
    rc = main(["perceive", str(img), "--json", str(tmp_path / "o.json"), *extra])
    err = capsys.readouterr().err
    assert rc == 2 and match in err and err.count("\n") == 1
    assert not (tmp_path / "o.json").exists()


def test_perceive_unreadable_image_and_blank_image(tmp_path, capsys) -> None:
    assert main(["perceive", str(tmp_path / "none.png"), "--json", str(tmp_path / "o.json")]) == 2
    assert "does not exist" in capsys.readouterr().err
    (tmp_path / "text.png").write_text("not an image")
    assert main(["perceive", str(tmp_path / "text.png"), "--json", str(tmp_path / "o.json")]) == 2
    assert "cannot be read as an image" in capsys.readouterr().err
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((100, 150, 3), 128, np.uint8))
    assert main(["perceive", str(blank), "--json", str(tmp_path / "o.json")]) == 0
    doc = json.loads((tmp_path / "o.json").read_text())
    assert doc["n_nodes"] == 0 and any("no rope trace" in n for n in doc["notes"])


@pytest.mark.slow
def test_perception_demo_writes_figures(tmp_path) -> None:
    pytest.importorskip("assistdlo.sim.scene")
    from assistdlo.commands.perceive import demo

    lines = demo(tmp_path, load_params())
    for name in ("overlay_s_curve", "overlay_knot", "top_view_s_curve", "top_view_knot", "trace_stages"):
        assert (tmp_path / "figures" / f"perception_{name}.png").stat().st_size > 10_000
    assert any("fused" in line and "mm" in line for line in lines)
