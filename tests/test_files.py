"""Atomic outputs: nothing half-written, nothing of the user's destroyed."""

from __future__ import annotations

import pytest

from assistdlo.errors import ConfigError, InputError
from assistdlo.files import atomic_path, atomic_write_text
from assistdlo.params import load_params


def test_write_replaces_atomically_and_failure_keeps_the_old_file(tmp_path):
    target = tmp_path / "out.txt"
    atomic_write_text(target, "old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("writer failed")
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]


def test_existing_folder_is_not_a_file_target(tmp_path):
    with pytest.raises(InputError, match=r"cannot write file .*: it is an existing folder"):
        atomic_write_text(tmp_path, "x")


def test_parent_that_is_a_file(tmp_path):
    (tmp_path / "afile").write_text("keep")
    with pytest.raises(InputError, match=r"a part of its folder .*afile.* is a file"):
        atomic_write_text(tmp_path / "afile" / "x.txt", "x")
    assert (tmp_path / "afile").read_text() == "keep"


def test_a_users_folder_is_never_replaced_by_a_bag_folder(tmp_path):
    precious = tmp_path / "precious"
    precious.mkdir()
    (precious / "notes.txt").write_text("keep")
    with pytest.raises(InputError, match=r"non-empty folder that is not a ROS 2 bag"):
        with atomic_path(precious, is_dir=True) as tmp:
            tmp.mkdir()
    assert (precious / "notes.txt").read_text() == "keep"
    # a previous ROS 2 bag (metadata.yaml) is replaced
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("old")
    with atomic_path(bag, is_dir=True) as tmp:
        tmp.mkdir()
        (tmp / "metadata.yaml").write_text("new")
    assert (bag / "metadata.yaml").read_text() == "new"


def test_params_file_that_is_a_folder(tmp_path):
    with pytest.raises(ConfigError, match=r"parameter file .* cannot be read"):
        load_params(tmp_path)


def test_a_folder_that_cannot_be_created_is_an_input_error():
    # /proc accepts no new folders (even for root): the OS error becomes a one-line InputError
    with pytest.raises(InputError, match=r"cannot write '/proc/nope/x.mcap': cannot create its folder '/proc/nope'"):
        atomic_write_text("/proc/nope/x.mcap", "x")


def test_a_group_of_files_is_written_whole_or_not_at_all(tmp_path):
    from assistdlo.files import atomic_write_files

    atomic_write_files([(tmp_path / "a.png", b"a"), (tmp_path / "index.json", b"[]")])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.png", "index.json"]
    (tmp_path / "blocked").mkdir()  # the index cannot replace a folder: the image goes too
    with pytest.raises(InputError, match="it is an existing folder"):
        atomic_write_files([(tmp_path / "b.png", b"b"), (tmp_path / "blocked", b"[]")])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.png", "blocked", "index.json"]
