"""Issue 16, batch hygiene: workers die with a SIGKILLed parent; temporaries are swept, never trials."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from assistdlo.errors import InputError
from assistdlo.files import atomic_path, target_of
from assistdlo.io.procs import folder_lock, is_temporary, remove_stale_temporaries

# a batch-like parent: a forkserver pool (as assistdlo.replay.batch makes it) running long trials
_PARENT = textwrap.dedent("""
    import multiprocessing as mp, os, sys, time
    from concurrent.futures import ProcessPoolExecutor
    from assistdlo.io.procs import worker_init

    def trial(k):
        time.sleep(600)

    def own_init():  # the pool's own initializer, as io.batch has one
        import signal
        signal.signal(signal.SIGINT, signal.SIG_IGN)

    if __name__ == "__main__":
        ctx = mp.get_context("forkserver")
        use = sys.argv[1] == "hygiene"
        ex = ProcessPoolExecutor(max_workers=2, mp_context=ctx,
                                 initializer=worker_init if use else own_init,
                                 initargs=(os.getpid(), own_init) if use else ())
        futs = [ex.submit(trial, k) for k in range(4)]
        time.sleep(3)  # both workers run a trial
        from multiprocessing import forkserver, resource_tracker
        pids = [*ex._processes, forkserver._forkserver._forkserver_pid,
                resource_tracker._resource_tracker._pid]
        print(" ".join(str(p) for p in pids if p), flush=True)
        time.sleep(600)
""")


def _running(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state not in ("Z", "X")  # a zombie has exited (its reaper may be slow in a container)


def _kill_parent(mode: str, tmp_path: Path) -> list[int]:
    script = tmp_path / "parent.py"
    script.write_text(_PARENT)
    proc = subprocess.Popen([sys.executable, str(script), mode], stdout=subprocess.PIPE, text=True,
                            cwd=tmp_path)
    try:
        pids = [int(p) for p in proc.stdout.readline().split()]
        assert len(pids) >= 3, pids  # two workers and the fork server at least
        assert all(_running(p) for p in pids)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    time.sleep(10)  # the bar: nothing of the batch alive 10 s after the kill
    alive = [p for p in pids if _running(p)]
    for p in alive:  # clean up what the test found (the baseline run leaves them)
        os.kill(p, signal.SIGKILL)
    return alive


@pytest.mark.slow
def test_sigkilled_batch_parent_leaves_no_worker_alive(tmp_path):
    # case 4: SIGKILL of the batch parent orphaned the fork server, both workers, the tracker
    assert _kill_parent("hygiene", tmp_path) == []


@pytest.mark.slow
def test_without_the_initializer_the_workers_are_orphaned(tmp_path):
    # the baseline (shared/NOTES.md): the test above can fail
    assert len(_kill_parent("plain", tmp_path)) >= 2


def test_temporary_names_are_never_trials(tmp_path):
    with atomic_path(tmp_path / "trial_01.mcap") as tmp:
        tmp.write_bytes(b"x")
        assert is_temporary(tmp)  # the very name atomic_path makes
        assert target_of(tmp) == tmp_path / "trial_01.mcap"  # what error messages name
    with atomic_path(tmp_path / "bag2", is_dir=True) as tmp:
        tmp.mkdir()
        assert is_temporary(tmp)
    assert is_temporary("S.mcap.partial")
    for name in ("trial_01.mcap", "trial.bag", ".hidden.mcap", "a.tmp.mcap", "bag2"):
        assert not is_temporary(name), name


def test_stale_temporaries_are_removed_by_age_and_partials_kept(tmp_path):
    old = tmp_path / ".trial_01.mcap.ab12cd_3.tmp.mcap"
    new = tmp_path / ".trial_02.mcap.zz99yy_1.tmp.mcap"
    folder = tmp_path / ".t3.k3j_x9ab.tmp"
    for p in (old, new):
        p.write_bytes(b"x")
    folder.mkdir()
    (folder / "x.db3").write_bytes(b"x")
    keep = [tmp_path / "trial_01.mcap", tmp_path / "S.mcap.partial", tmp_path / "notes.txt"]
    for p in keep:
        p.write_bytes(b"x")
    now = time.time()
    os.utime(old, (now - 7200, now - 7200))
    os.utime(folder, (now - 7200, now - 7200))
    assert remove_stale_temporaries(tmp_path, 3600, now=now) == sorted([old, folder])
    assert new.exists() and all(p.exists() for p in keep)
    assert remove_stale_temporaries(tmp_path, 0) == [new]
    with pytest.raises(InputError, match="min_age_s"):
        remove_stale_temporaries(tmp_path, -1)


def test_folder_lock_is_exclusive_across_processes(tmp_path):
    with folder_lock(tmp_path):
        r = subprocess.run([sys.executable, "-c", "import sys\nfrom assistdlo.io.procs import folder_lock\n"
                            "try:\n    folder_lock(sys.argv[1]).__enter__()\nexcept ValueError as e:\n"
                            "    print(e)", str(tmp_path)], capture_output=True, text=True, timeout=60)
        assert "another batch is writing to this folder" in r.stdout, r.stderr
    with folder_lock(tmp_path):  # released
        pass
