"""Perceive once, assist many: the cache, the mode sweep and perception workers give the same bytes."""

from __future__ import annotations

import csv
import hashlib
import json
from pathlib import Path

import pytest

from assistdlo.cli import main
from assistdlo.errors import InputError
from assistdlo.io import trial as trial_module
from assistdlo.io.synthetic import write_synthetic_log
from assistdlo.io.topics import default_topic_map
from assistdlo.params import load_params
from assistdlo.replay.batch import replay_batch, replay_key
from assistdlo.replay.perception_cache import cache_key, content_sha256, load_record
from assistdlo.replay.run import SWEEP_ALL, parse_modes, replay_sweep, replay_trial

ROOT = Path(__file__).resolve().parents[1]
BAG = ROOT / "data" / "samples" / "sample_trial.bag"
PROMPTS = ROOT / "data" / "samples" / "sample_trial.prompts.json"


def sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def outputs(out: Path, name: str) -> tuple[str, str]:
    """Hashes of a replay's MCAP and summary (the timing file differs run to run)."""
    return sha(out / f"{name}.mcap"), sha(out / f"{name}.summary.json")


def summary(out: Path, name: str, drop: tuple[str, ...] = ()) -> dict:
    s = json.loads((out / f"{name}.summary.json").read_text())
    return {k: v for k, v in s.items() if k not in drop}


def timing(out: Path, name: str) -> dict:
    return json.loads((out / f"{name}.timing.json").read_text())


@pytest.fixture(scope="module")
def plain(tmp_path_factory):
    """The sample under SA-CBF: no cache, one process (the reference bytes)."""
    out = tmp_path_factory.mktemp("plain")
    replay_trial(BAG, out, mode="sa-cbf")
    assert timing(out, "sample_trial")["perception_cache"]["used"] is False
    return (*outputs(out, "sample_trial"), out)


def test_cached_replay_is_byte_identical_and_skips_images(plain, tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    replay_trial(BAG, tmp_path / "miss", mode="sa-cbf", cache="use", cache_folder=cache)
    t = timing(tmp_path / "miss", "sample_trial")["perception_cache"]
    assert (t["used"], t["state"], t["written"]) == (False, "miss", True)
    assert outputs(tmp_path / "miss", "sample_trial") == plain[:2]
    key = cache_key([content_sha256(BAG)], load_params(), default_topic_map().to_dict(), PROMPTS)
    rec = load_record(key, cache)
    assert rec is not None and len(rec.frames) == 81 and rec.states

    # a hit decodes no image, runs no perception and reads no image topic
    read: list[set[str]] = []
    real_merge = trial_module.merge_messages

    def spy(readers, topics=None):
        read.append(set(topics or ()))
        return real_merge(readers, topics)

    def refuse(*a, **k):
        raise AssertionError("a cached replay must not decode or perceive")

    monkeypatch.setattr(trial_module, "merge_messages", spy)
    monkeypatch.setattr(trial_module.D, "decode_color", refuse)
    monkeypatch.setattr(trial_module.D, "decode_depth", refuse)
    monkeypatch.setattr("assistdlo.perception.pipeline.CameraPipeline.process", refuse)
    replay_trial(BAG, tmp_path / "hit", mode="sa-cbf", cache="use", cache_folder=cache)
    t = timing(tmp_path / "hit", "sample_trial")
    assert (t["perception_cache"]["used"], t["perception_cache"]["fusion_misses"]) == (True, 0)
    assert "perception.total" not in t["stages"] and t["perception_workers"] == 0
    assert outputs(tmp_path / "hit", "sample_trial") == plain[:2]
    assert read and not any("image" in topic for topics in read for topic in topics)
    # ... and no first pass: the entry holds its findings, the frames their poses and intrinsics
    assert not any(t in ("/tf", "/tf_static") or t.endswith("camera_info") for ts in read for t in ts)
    monkeypatch.undo()

    # refresh perceives again and rewrites; a damaged file is a miss, rewritten
    path = Path(t["perception_cache"]["file"])
    path.write_bytes(b"not parquet")
    replay_trial(BAG, tmp_path / "again", mode="sa-cbf", cache="use", cache_folder=cache)
    assert timing(tmp_path / "again", "sample_trial")["perception_cache"]["state"] == "miss"
    assert load_record(key, cache) is not None
    replay_trial(BAG, tmp_path / "refresh", mode="sa-cbf", cache="refresh", cache_folder=cache)
    assert timing(tmp_path / "refresh", "sample_trial")["perception_cache"]["state"] == "refresh"
    assert outputs(tmp_path / "refresh", "sample_trial") == plain[:2]


def test_a_hit_reads_tf_on_first_use_for_poses_in_another_frame(tmp_path):
    """Human poses in ``base`` (TF world -> base): a hit reads TF when the first such pose comes."""
    log = write_synthetic_log(tmp_path / "b.bag", "bag", seconds=0.5, seed=2, human_frame="base").path
    replay_trial(log, tmp_path / "ref", mode="sa-cbf")
    cache = tmp_path / "cache"
    for tag in ("miss", "hit"):
        replay_trial(log, tmp_path / tag, mode="sa-cbf", cache="use", cache_folder=cache)
        assert timing(tmp_path / tag, "b")["perception_cache"]["state"] == tag
        assert outputs(tmp_path / tag, "b") == outputs(tmp_path / "ref", "b"), tag


def test_a_sweep_equals_one_replay_per_mode(plain, tmp_path):
    summaries = replay_sweep(BAG, tmp_path / "sweep", modes="pt,sa-cbf")
    assert [s["mode"] for s in summaries] == ["pt", "sa-cbf"]
    # the same MCAP; the same summary but for the output names (<trial>.<mode> in a sweep)
    assert outputs(tmp_path / "sweep", "sample_trial.sa-cbf")[0] == plain[0]
    names = ("name", "outputs")
    assert summary(tmp_path / "sweep", "sample_trial.sa-cbf", names) == summary(plain[2], "sample_trial", names)
    replay_trial(BAG, tmp_path / "pt", mode="pt", name="sample_trial.pt")
    assert outputs(tmp_path / "sweep", "sample_trial.pt") == outputs(tmp_path / "pt", "sample_trial.pt")
    assert timing(tmp_path / "sweep", "sample_trial.pt")["sweep_modes"] == ["pt", "sa-cbf"]


def test_two_perception_workers_give_the_same_bytes(plain, tmp_path):
    replay_trial(BAG, tmp_path, mode="sa-cbf", perception_workers=2)
    assert timing(tmp_path, "sample_trial")["perception_workers"] == 2
    assert outputs(tmp_path, "sample_trial") == plain[:2]


def test_deferred_results_with_workers_cache_and_sweep(tmp_path):
    """A log with /assistdlo/perception_done: every path applies results at the same log times."""
    log = write_synthetic_log(tmp_path / "t.bag", "bag", seconds=0.5, seed=2).path
    replay_sweep(log, tmp_path / "ref", modes=SWEEP_ALL)
    ref = {m: outputs(tmp_path / "ref", f"t.{m}") for m in SWEEP_ALL}
    cache = tmp_path / "cache"
    for tag, kw in (("w2", {"perception_workers": 2}), ("miss", {"cache": "use"}), ("hit", {"cache": "use"})):
        replay_sweep(log, tmp_path / tag, modes="all", cache_folder=cache, **kw)
        assert {m: outputs(tmp_path / tag, f"t.{m}") for m in SWEEP_ALL} == ref, tag
    assert timing(tmp_path / "hit", "t.va")["perception_cache"]["used"] is True


def test_mode_lists():
    assert parse_modes("all") == ["pt", "va", "sa-lb", "sa-cbf"]
    assert parse_modes("sa-cbf, PT") == ["sa-cbf", "pt"]
    assert parse_modes(["recorded", "va"]) == ["recorded", "va"]
    with pytest.raises(InputError, match="got 'autopilot'"):
        parse_modes("pt,autopilot")
    with pytest.raises(InputError, match="given twice"):
        parse_modes("all,pt")
    with pytest.raises(InputError, match="perception workers"):
        replay_sweep(BAG, "unused", modes="pt", perception_workers=0)
    with pytest.raises(InputError, match="cache must be"):
        replay_sweep(BAG, "unused", modes="pt", cache="sometimes")


def test_cli_sweep_uses_the_cache_folder_and_no_cache(tmp_path, monkeypatch, capsys):
    log = write_synthetic_log(tmp_path / "a.bag", "bag", seconds=0.4, seed=1).path
    monkeypatch.setenv("ASSISTDLO_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "out"
    assert main(["replay", str(log), "--mode", "pt,va", "--out", str(out)]) == 0
    assert timing(out, "a.va")["perception_cache"]["state"] == "miss"
    first = outputs(out, "a.va")
    assert main(["replay", str(log), "--mode", "va", "--out", str(out)]) == 0
    assert timing(out, "a.va")["perception_cache"]["state"] == "hit" and outputs(out, "a.va") == first
    assert main(["replay", str(log), "--mode", "va", "--no-cache", "--out", str(out)]) == 0
    assert timing(out, "a.va")["perception_cache"]["state"] == "off" and outputs(out, "a.va") == first
    assert len(list((tmp_path / "cache").glob("perception-*.parquet"))) == 1
    assert main(["replay", str(log), "--mode", "pt,bogus", "--out", str(out)]) == 2
    assert "got 'bogus'" in capsys.readouterr().err


def test_batch_sweeps_each_trial_once_and_keeps_per_mode_keys(tmp_path):
    logs = [write_synthetic_log(tmp_path / f"{n}.bag", "bag", seconds=0.4, seed=i).path
            for i, n in enumerate("ab")]
    params = load_params()
    out = tmp_path / "out"
    res = replay_batch(logs, out, mode="pt,va", params=params, cache="use", cache_folder=tmp_path / "c")
    assert sorted(res.replayed) == ["a.pt", "a.va", "b.pt", "b.va"] and res.ok
    rows = {r["output"]: r for r in csv.DictReader((out / "index.csv").open())}
    for log in logs:
        for m in ("pt", "va"):
            assert rows[f"{log.stem}.{m}"]["key_sha256"] == replay_key(log, m, params)["key_sha256"]
    again = replay_batch(logs, out, mode="pt,va,sa-cbf", params=params, cache="use",
                         cache_folder=tmp_path / "c")
    assert sorted(again.skipped) == ["a.pt", "a.va", "b.pt", "b.va"]
    assert sorted(again.replayed) == ["a.sa-cbf", "b.sa-cbf"]
    assert timing(out, "a.sa-cbf")["perception_cache"]["used"] is True


def test_a_worker_error_is_raised_here_and_the_pool_stays_usable(tmp_path):
    bad = write_synthetic_log(tmp_path / "bad.bag", "bag", seconds=0.3, color_encoding="mono8").path
    errors = []
    for workers in (1, 2):
        with pytest.raises(Exception) as info:
            replay_trial(bad, tmp_path / f"out{workers}", mode="pt", perception_workers=workers)
        errors.append((type(info.value), str(info.value)))
    assert errors[0] == errors[1] and "mono8" in errors[0][1]
    assert not list((tmp_path / "out2").glob("*"))  # no partial outputs
    good = write_synthetic_log(tmp_path / "good.bag", "bag", seconds=0.3, seed=4).path
    replay_trial(good, tmp_path / "ref", mode="pt")
    replay_trial(good, tmp_path / "again", mode="pt", perception_workers=2)  # results of 'bad' dropped
    assert outputs(tmp_path / "again", "good") == outputs(tmp_path / "ref", "good")
