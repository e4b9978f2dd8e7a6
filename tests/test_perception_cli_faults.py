"""``assistdlo perceive`` on bad inputs and failing outputs (issue 16): one clean error, no partial output."""

from __future__ import annotations

import errno
import json
import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from assistdlo.cli import main


def _image(tmp_path: Path) -> Path:
    img = np.zeros((120, 160, 3), np.uint8)
    cv2.line(img, (10, 60), (150, 60), (0, 120, 255), 9)
    path = tmp_path / "rope.png"
    cv2.imwrite(str(path), img)
    return path


def test_fifo_image_is_an_input_error_not_a_hang(tmp_path, capsys) -> None:
    fifo = tmp_path / "fifo.png"
    os.mkfifo(fifo)
    assert main(["perceive", str(fifo), "--json", str(tmp_path / "o.json")]) == 2
    err = capsys.readouterr().err
    assert "is a FIFO" in err and "fifo.png" in err and err.count("\n") == 1
    assert not (tmp_path / "o.json").exists()


def test_folder_as_image_is_an_input_error(tmp_path, capsys) -> None:
    assert main(["perceive", str(tmp_path), "--json", str(tmp_path / "o.json")]) == 2
    assert "is a folder" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("intrinsics", "match"),
    [
        ("1e300,1e300,80,60", r"fx must be in \[10, 100000\] px"),
        ("500,0.001,80,60", r"fy must be in"),
        ("500,500,1e9,60", r"principal point"),
        ("500,500,80,-5", r"principal point"),
    ],
)
def test_intrinsics_outside_physical_ranges(tmp_path, capsys, intrinsics, match) -> None:
    img = _image(tmp_path)
    cv2.imwrite(str(tmp_path / "d.png"), np.full((120, 160), 500, np.uint16))
    rc = main(["perceive", str(img), "--depth", str(tmp_path / "d.png"), "--intrinsics", intrinsics,
               "--json", str(tmp_path / "o.json")])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1
    import re

    assert re.search(match, err), err
    assert not (tmp_path / "o.json").exists()


def test_depth_scale_bound_is_a_parameter(tmp_path, capsys) -> None:
    img = _image(tmp_path)
    rc = main(["perceive", str(img), "--depth-scale", "1e300", "--json", str(tmp_path / "o.json")])
    assert rc == 2 and "perception.depth_scale_max_m" in capsys.readouterr().err
    (tmp_path / "p.toml").write_text("[perception]\nfocal_px_max = 400.0\n")
    cv2.imwrite(str(tmp_path / "d.png"), np.full((120, 160), 500, np.uint16))
    rc = main(["perceive", str(img), "--params", str(tmp_path / "p.toml"), "--depth", str(tmp_path / "d.png"),
               "--intrinsics", "500,500,80,60", "--json", str(tmp_path / "o.json")])
    assert rc == 2 and "[10, 400]" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["a.xyz", "overlay", "a.json"])
def test_non_image_overlay_name_is_an_input_error(tmp_path, capsys, name) -> None:
    img = _image(tmp_path)
    rc = main(["perceive", str(img), "--json", str(tmp_path / "o.json"), "--overlay", str(tmp_path / name)])
    assert rc == 2 and "--overlay" in capsys.readouterr().err
    assert not (tmp_path / "o.json").exists() and not (tmp_path / name).exists()


def test_jpeg_overlay_is_jpeg(tmp_path) -> None:
    img = _image(tmp_path)
    assert main(["perceive", str(img), "--json", str(tmp_path / "o.json"), "--overlay",
                 str(tmp_path / "o.jpg")]) == 0
    assert (tmp_path / "o.jpg").read_bytes()[:2] == b"\xff\xd8"


@pytest.mark.parametrize(("code", "text"), [(errno.ENOSPC, "No space left"), (errno.EACCES, "Permission denied")])
def test_full_disk_or_permission_error_leaves_no_partial_output(tmp_path, capsys, monkeypatch, code, text) -> None:
    img = _image(tmp_path)

    def fail(self, data):
        raise OSError(code, os.strerror(code))

    monkeypatch.setattr(Path, "write_bytes", fail)
    out, over = tmp_path / "o.json", tmp_path / "o.png"
    rc = main(["perceive", str(img), "--json", str(out), "--overlay", str(over)])
    err = capsys.readouterr().err
    assert rc == 2 and text in err and "o.png" in err and "no output was written" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rope.png"]


def test_json_carries_crossings_and_confidence(tmp_path) -> None:
    # two strokes crossing at right angles: one strand each, one crossing between them
    img = np.zeros((200, 200, 3), np.uint8)
    cv2.line(img, (20, 100), (180, 100), (0, 140, 255), 9)
    cv2.line(img, (100, 20), (100, 180), (255, 120, 0), 9)
    path = tmp_path / "x.png"
    cv2.imwrite(str(path), img)
    assert main(["perceive", str(path), "--json", str(tmp_path / "o.json")]) == 0
    doc = json.loads((tmp_path / "o.json").read_text())
    assert doc["n_crossings"] == 1 and len(doc["paths"]) == 2
    c = doc["crossings"][0]
    assert abs(c["pixel_uv"][0] - 100) < 3 and abs(c["pixel_uv"][1] - 100) < 3 and sorted(c["paths"]) == [0, 1]
    assert doc["confidence"]["implausible"] is False and doc["implausible"] is False


def test_an_empty_prompt_file_is_an_error_not_an_unprompted_run(tmp_path):
    # issue 16: `--prompts` holding [] used to run unprompted, silently
    import json as _json

    from assistdlo.errors import InputError as _InputError
    from assistdlo.perception.segment import read_prompt_file

    empty = tmp_path / "p.prompts.json"
    empty.write_text("[]")
    with pytest.raises(_InputError, match=r"holds no prompts"):
        read_prompt_file(empty)
    cv2.imwrite(str(tmp_path / "ref.png"), np.zeros((8, 8, 3), np.uint8))
    empty.write_text(_json.dumps([{"image": "ref.png", "points": []}]))
    with pytest.raises(_InputError, match=r"entry 0 has no points"):
        read_prompt_file(empty)
