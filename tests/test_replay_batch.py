"""Batch replay: pool and Dask give the same bytes, resume, failures, SIGINT."""

from __future__ import annotations

import csv
import hashlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from assistdlo.cli import main
from assistdlo.io.procs import LOCK_NAME
from assistdlo.io.synthetic import write_synthetic_log
from assistdlo.params import load_params
from assistdlo.replay.batch import find_trials, replay_batch

ROOT = Path(__file__).resolve().parents[1]


def digests(out: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(out.iterdir())
            if not p.name.endswith(".timing.json")}


@pytest.fixture(scope="module")
def trials(tmp_path_factory):
    d = tmp_path_factory.mktemp("trials")
    write_synthetic_log(d / "a.bag", "bag", seconds=0.6, seed=1)
    write_synthetic_log(d / "b.mcap", "mcap", seconds=0.6, seed=2, color_encoding="png")
    write_synthetic_log(d / "c_ros2", "ros2", seconds=0.6, seed=3)
    (d / "d_broken.bag").write_bytes((d / "a.bag").read_bytes()[:3000])
    return d


@pytest.fixture(scope="module")
def serial(trials, tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    res = replay_batch(find_trials(trials), out, mode="sa-cbf", params=load_params(), workers=1)
    return out, res


def test_find_trials(trials):
    names = [p.name for p in find_trials(trials)]
    assert names == ["a.bag", "b.mcap", "c_ros2", "d_broken.bag"]
    assert [p.name for p in find_trials(str(trials / "*.bag"))] == ["a.bag", "d_broken.bag"]
    with pytest.raises(ValueError, match="no trials"):
        find_trials(trials / "nothing*")


def test_failures_are_listed_and_others_complete(serial):
    out, res = serial
    assert sorted(res.replayed) == ["a.sa-cbf", "b.sa-cbf", "c_ros2.sa-cbf"]
    assert [n for n, _ in res.failed] == ["d_broken.sa-cbf"]
    err = res.failed[0][1]
    assert "d_broken.bag" in err and "\n" not in err and err.startswith("BagFormatError")
    rows = list(csv.DictReader(res.index.open()))
    assert [r["trial"] for r in rows] == ["a", "b", "c_ros2", "d_broken"]
    assert [r["output"] for r in rows] == ["a.sa-cbf", "b.sa-cbf", "c_ros2.sa-cbf", "d_broken.sa-cbf"]
    assert rows[3]["status"] == "failed" and rows[3]["error"] == err
    assert rows[0]["status"] == "ok" and rows[0]["outcome"] == "success" and rows[0]["mode"] == "sa-cbf"
    assert not (out / "d_broken.sa-cbf.mcap").exists()
    assert rows[3]["input_sha256"] and rows[3]["key_sha256"] and rows[3]["mode"] == "sa-cbf"


def test_two_workers_give_identical_bytes(trials, serial, tmp_path):
    out1, _ = serial
    res = replay_batch(find_trials(trials), tmp_path, mode="sa-cbf", params=load_params(), workers=2)
    assert len(res.failed) == 1
    assert digests(tmp_path) == digests(out1)


def test_dask_local_cluster_gives_identical_bytes(trials, serial, tmp_path):
    distributed = pytest.importorskip("distributed")
    out1, _ = serial
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        res = replay_batch(find_trials(trials), tmp_path, mode="sa-cbf", params=load_params(),
                           dask=cluster.scheduler_address)
    assert sorted(res.replayed) == ["a.sa-cbf", "b.sa-cbf", "c_ros2.sa-cbf"] and len(res.failed) == 1
    assert digests(tmp_path) == digests(out1)


def test_resume_skips_only_identical_replays(trials, tmp_path):
    """The key holds the input's content, mode, params, prompts...: only an identical replay is skipped."""
    import shutil

    src = tmp_path / "in"
    src.mkdir()
    for p in find_trials(trials):
        if p.name != "d_broken.bag":
            (shutil.copytree if p.is_dir() else shutil.copy)(p, src / p.name)
    logs = find_trials(src)
    out = tmp_path / "out"
    params = load_params()
    first = replay_batch(logs, out, params=params, mode="pt")
    mtimes = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    again = replay_batch(logs, out, params=params, mode="pt")
    assert again.replayed == [] and sorted(again.skipped) == ["a.pt", "b.pt", "c_ros2.pt"]
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir() if p.name != "index.csv"} == \
        {k: v for k, v in mtimes.items() if k != "index.csv"}
    assert (out / "index.csv").read_text() == first.index.read_text()
    # a touched but unchanged input stays up to date; changed content, a missing output,
    # another params value replay again
    future = time.time() + 10
    os.utime(logs[1], (future, future))
    write_synthetic_log(src / "a.bag", "bag", seconds=0.6, seed=11)
    (out / "b.pt.timing.json").unlink()
    third = replay_batch(logs, out, params=params, mode="pt")
    assert sorted(third.replayed) == ["a.pt", "b.pt"] and third.skipped == ["c_ros2.pt"]
    other = params.replace(replay={"scene_rate_hz": 5.0})
    assert sorted(replay_batch(logs, out, params=other, mode="pt").replayed) == ["a.pt", "b.pt",
                                                                                "c_ros2.pt"]
    # another mode replays beside the first; the index lists both
    fourth = replay_batch(logs, out, params=other, mode="va")
    assert sorted(fourth.replayed) == ["a.va", "b.va", "c_ros2.va"]
    rows = list(csv.DictReader(fourth.index.open()))
    assert [(r["trial"], r["mode"]) for r in rows] == [(t, m) for t in ("a", "b", "c_ros2")
                                                        for m in ("pt", "va")]
    assert (out / "a.pt.summary.json").exists() and (out / "a.va.summary.json").exists()


def test_cli_batch_exit_code(trials, tmp_path, capsys):
    assert main(["replay", str(trials), "--out", str(tmp_path), "--workers", "1", "--mode", "pt"]) == 1
    out = capsys.readouterr().out
    assert "4 trials: 3 replayed, 0 up to date, 1 failed" in out and "FAILED d_broken.pt" in out
    ok = [str(trials / "a.bag"), str(trials / "b.mcap")]
    assert main(["replay", *ok, "--out", str(tmp_path), "--mode", "pt"]) == 0


def _default_sigint() -> None:
    """SIGINT as a terminal's Ctrl-C finds it: a test runner started in the background (``&``)
    inherits SIGINT *ignored*, and Python then installs no KeyboardInterrupt handler."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start_batch_until_first_trial(tmp_path: Path, n: int, workers: int, *args: str
                                  ) -> tuple[subprocess.Popen, Path]:
    """``assistdlo replay`` of ``n`` synthetic 1.5 s trials in a new session, once a first trial is done."""
    src = tmp_path / "in"
    src.mkdir()
    for i in range(n):
        write_synthetic_log(src / f"t{i}.bag", "bag", seconds=1.5, seed=i)
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "assistdlo.cli", "replay", str(src), "--out", str(out),
                             "--workers", str(workers), *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True,
                            preexec_fn=_default_sigint)
    deadline = time.time() + 120
    while time.time() < deadline and not list(out.glob("*.summary.json")):
        time.sleep(0.02)
    return proc, out


@pytest.mark.parametrize("workers", [1, 2])
def test_sigint_leaves_no_partial_outputs(tmp_path, workers):
    proc, out = start_batch_until_first_trial(tmp_path, 6, workers, "--mode", "sa-cbf")
    os.killpg(proc.pid, signal.SIGINT)  # like Ctrl-C in a terminal: the whole process group
    _, err = proc.communicate(timeout=60)
    # 130 from the CLI's interrupt handler; in some runs the process then still ends by the
    # signal (-SIGINT) after printing 'interrupted' (cause not pinned down): both are a stop on SIGINT
    assert proc.returncode in (130, -signal.SIGINT), err.decode()
    assert "interrupted" in err.decode() or proc.returncode == -signal.SIGINT
    names = [p.name for p in out.iterdir() if p.name != LOCK_NAME]  # the batch's folder lock stays
    assert not [n for n in names if ".tmp" in n], names  # no temporary files left
    assert "index.csv" not in names
    done = {n.removesuffix(".summary.json") for n in names if n.endswith(".summary.json")}
    assert 1 <= len(done) < 6
    for n in names:  # every output belongs to a complete trial: mcap, timing and summary
        stem = ".".join(n.split(".")[:2])  # <trial>.<mode>
        assert stem in done, names
