"""Issue 16, logs: CRCs, summary-less MCAPs, FIFOs, permissions, full disks (real files only)."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import pytest

from assistdlo.cli import main
from assistdlo.errors import BagFormatError, InputError
from assistdlo.io.audit import DataWarning
from assistdlo.io.mcap_stream import recover, scan
from assistdlo.io.messages import MessageFactory
from assistdlo.io.readers import McapReader, detect_format, open_log
from assistdlo.io.synthetic import write_synthetic_log
from assistdlo.io.writers import McapRosWriter

SAMPLES = Path(__file__).resolve().parents[1] / "data" / "samples"


def _all(path: Path, verify: bool = True) -> list[tuple[str, int]]:
    with open_log(path, verify=verify) as r:
        return [(m.topic, m.log_time_ns) for m in r.messages()]


def _flip_inside_first_chunk(data: bytes) -> bytes:
    """One bit flipped in the payload of the sample's first chunk (zstd still decodes it)."""
    import io

    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    chunk = next(r for r in StreamReader(io.BytesIO(data), emit_chunks=True).records if isinstance(r, Chunk))
    start = data.index(chunk.data)
    b = bytearray(data)
    b[start + len(chunk.data) // 3] ^= 0x01
    return bytes(b)


def test_byte_flipped_mcap_is_rejected_unless_no_verify(tmp_path, capsys):
    # case 1: two byte-flipped MCAPs replayed silently; mcap rejects them with validate_crcs=True
    bad = tmp_path / "flipped.mcap"
    bad.write_bytes(_flip_inside_first_chunk((SAMPLES / "sample_trial.mcap").read_bytes()))
    with pytest.raises(BagFormatError, match=r"flipped\.mcap: checksum \(CRC\) mismatch.*--no-verify"):
        _all(bad)
    assert len(_all(bad, verify=False)) == len(_all(SAMPLES / "sample_trial.mcap"))
    # the CLI: the trial fails with that one line, and no replay output is written
    capsys.readouterr()
    assert main(["replay", str(bad), "--out", str(tmp_path / "out")]) != 0
    cap = capsys.readouterr()
    assert "checksum (CRC) mismatch" in cap.out + cap.err and "Traceback" not in cap.err
    assert not list(tmp_path.glob("out/*.mcap"))


def test_byte_flipped_ros2_mcap_storage_is_rejected(tmp_path):
    # rosbags writes chunks without CRCs (nothing to check); rosbag2's own mcap plugin writes
    # them: rewrite the storage file with mcap's writer (zstd chunks with CRCs), then flip a bit
    log = write_synthetic_log(tmp_path / "bag2", "ros2-mcap", seconds=0.4)
    (part,) = log.path.glob("*.mcap")
    recover(part, tmp_path / "crc.mcap")
    shutil.move(tmp_path / "crc.mcap", part)
    assert len(_all(log.path)) == log.n_messages
    part.write_bytes(_flip_inside_first_chunk(part.read_bytes()))
    for verify in (True, False):  # rosbags checks chunk CRCs itself: no escape hatch there
        with pytest.raises(BagFormatError, match=r"bag2: checksum \(CRC\) mismatch"):
            _all(log.path, verify=verify)


def _session_like(path: Path, n: int, flush_every: int) -> list[tuple[int, str]]:
    """An in-place MCAP written like the recorder does (out of order by 1-2 ns), never finished."""
    f = MessageFactory(1)
    w = McapRosWriter(path, "ros1", in_place=True).__enter__()
    written = []
    for k in range(n):
        t = 1_000_000_000 + k * 10_000_000
        for topic, dt in (("/b", 0), ("/a", -2), ("/c", -1)):  # log times t, t-2, t-1
            w.write(topic, "std_msgs/msg/Bool", t + dt, f.bool(k % 2 == 0))
            written.append((t + dt, topic))
        if (k + 1) % flush_every == 0:
            w.flush()
    w._fh.flush()  # what the OS has when the process is SIGKILLed (no finish(), no summary)
    return written


def test_summary_less_mcap_is_read_linearly_in_log_time_order(tmp_path):
    path = tmp_path / "killed.mcap.partial"
    written = _session_like(path, n=50, flush_every=10)
    with pytest.warns(DataWarning, match=r"killed\.mcap\.partial: MCAP has no summary.*150 complete"):
        reader = McapReader(path).__enter__()
    got = [(m.log_time_ns, m.topic) for m in reader.messages()]
    reader.close()
    assert got == sorted(written)  # log-time order across the out-of-order writes, all 5 chunks
    assert reader.message_count() == 150 and reader.truncated is not None
    with pytest.warns(DataWarning):
        with open_log(path) as r:  # topic filter on the linear path
            assert [m.topic for m in r.messages(["/a"])] == ["/a"] * 50


def test_cut_tail_keeps_every_complete_chunk_and_recover_writes_a_full_mcap(tmp_path):
    path = tmp_path / "s.mcap.partial"
    written = _session_like(path, n=45, flush_every=10)  # 4 chunks flushed, 5 rows unflushed
    data = path.read_bytes()
    path.write_bytes(data[: len(data) - 7])  # the kill cut the last record short
    found = scan(path)
    assert found.n_messages == 120 and "incomplete record" in found.end
    out = recover(path, tmp_path / "s.mcap")
    assert out.n_messages == 120
    from mcap.reader import make_reader

    with open(tmp_path / "s.mcap", "rb") as fh:
        r = make_reader(fh, validate_crcs=True)
        summary = r.get_summary()
        assert summary is not None and summary.statistics.message_count == 120
        got = [(m.log_time, ch.topic) for _, ch, m in r.iter_messages(log_time_order=True)]
    assert got == sorted(written)[:120]
    # the CLI: default --out drops .partial, refuses to overwrite without --force
    assert main(["recover", str(path)]) == 2
    assert main(["recover", str(path), "--force"]) == 0


def test_zero_byte_and_header_only_recordings(tmp_path):
    # case 3: a kill 0.6 s in left a 0-byte file; the in-place writer puts the header on disk at once
    path = tmp_path / "early.mcap.partial"
    w = McapRosWriter(path, "ros1", in_place=True).__enter__()
    assert path.stat().st_size > 0 and detect_format(path) == "mcap"
    found = scan(path)
    assert found.n_messages == 0 and found.end is not None
    w.__exit__(None, None, None)


def test_fifo_is_an_input_error_not_a_hang(tmp_path, capsys):
    # case 5: `mkfifo f.bag; assistdlo replay f.bag` blocked forever
    fifo = tmp_path / "f.bag"
    os.mkfifo(fifo)
    old = signal.signal(signal.SIGALRM, lambda *_: pytest.fail("detect_format blocked on a FIFO"))
    signal.alarm(20)
    try:
        with pytest.raises(BagFormatError, match=r"f\.bag: the log file is a FIFO \(named pipe\)"):
            detect_format(fifo)
        assert main(["replay", str(fifo), "--out", str(tmp_path / "o")]) != 0
        assert "f.bag: the log file is a FIFO" in capsys.readouterr().out
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    with pytest.raises(BagFormatError, match="a device"):
        detect_format("/dev/null")


_AS_NOBODY = textwrap.dedent("""
    import sys
    from assistdlo.errors import BagFormatError
    from assistdlo.io.readers import detect_format
    try:
        detect_format(sys.argv[1])
    except BagFormatError as err:
        print("ERR", err)
""")


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to drop to another user")
def test_unreadable_bag_is_an_input_error_naming_it():
    # case 5: replay of a chmod-000 bag -> raw PermissionError (readers.py:319)
    import tempfile

    def drop() -> None:
        os.setgid(65534)
        os.setuid(65534)

    def as_nobody(path: Path) -> str:
        r = subprocess.run([sys.executable, "-c", _AS_NOBODY, str(path)], capture_output=True,
                           text=True, preexec_fn=drop, cwd="/", timeout=120)
        assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
        return r.stdout

    root = Path(tempfile.mkdtemp(prefix="assistdlo-perm-"))
    try:
        root.chmod(0o755)
        bag = root / "locked.bag"
        shutil.copy(SAMPLES / "sample_trial.bag", bag)
        bag.chmod(0)
        assert as_nobody(bag).startswith(f"ERR {bag}: permission denied: the log file is not readable")
        hidden = root / "private"
        hidden.mkdir()
        shutil.copy(SAMPLES / "sample_trial.bag", hidden / "t.bag")
        hidden.chmod(0o700)
        assert as_nobody(hidden / "t.bag").startswith(f"ERR {hidden / 't.bag'}: permission denied")
    finally:
        shutil.rmtree(root)


_FULL_DISK = textwrap.dedent("""
    import sys
    import numpy as np
    from assistdlo.errors import InputError
    from assistdlo.io.messages import MessageFactory
    from assistdlo.io.writers import open_writer
    f = MessageFactory(1)
    img = f.image(0.0, "cam", np.random.default_rng(0).integers(0, 255, (360, 640, 3), np.uint8), "rgb8")
    try:
        with open_writer(sys.argv[1] + "/out." + sys.argv[2].split("-")[0].replace("ros2", ""), sys.argv[2]) as w:
            for k in range(40):
                w.write("/img", "sensor_msgs/msg/Image", 10**9 + k, img)
    except InputError as err:
        print("ERR", err)
""")


def _in_small_tmpfs(script: str, *args: str, size: str = "2m") -> subprocess.CompletedProcess:
    """Run ``script`` with a fresh ``size`` tmpfs mounted at its argv[1] (a private mount namespace)."""
    if shutil.which("unshare") is None:
        pytest.skip("unshare is not installed")
    probe = subprocess.run(["unshare", "-rm", "true"], capture_output=True)
    if probe.returncode != 0:
        pytest.skip("no user/mount namespaces here")
    mnt = "/mnt"
    cmd = f"mount -t tmpfs -o size={size} none {mnt} && {sys.executable} -c \"$0\" {mnt} \"$@\"; ls -a {mnt}"
    return subprocess.run(["unshare", "-rm", "sh", "-c", cmd, script, *args], capture_output=True,
                          text=True, timeout=300)


@pytest.mark.parametrize("fmt", ["bag", "mcap"])
def test_full_disk_is_one_clean_error_and_leaves_nothing(fmt):
    # case 5: a full disk -> FoxgloveError / OSError tracebacks
    r = _in_small_tmpfs(_FULL_DISK, fmt)
    assert "Traceback" not in r.stderr, r.stderr
    err, listing = r.stdout.split("\n", 1)
    assert err.startswith("ERR cannot write '/mnt/out.") and "no space left on device" in err, r.stdout
    assert "the partial output was removed" in err
    assert set(listing.split()) == {".", ".."}  # no temporary sibling left


def test_atomic_write_bytes_full_disk():
    script = textwrap.dedent("""
        import sys
        from assistdlo.errors import InputError
        from assistdlo.files import atomic_write_bytes
        try:
            atomic_write_bytes(sys.argv[1] + "/big.bin", b"x" * 3_000_000)
        except InputError as err:
            print("ERR", err)
    """)
    r = _in_small_tmpfs(script)
    assert r.stdout.startswith("ERR cannot write '/mnt/big.bin': no space left"), (r.stdout, r.stderr)
    assert set(r.stdout.split("\n", 1)[1].split()) == {".", ".."}


def test_recover_refuses_non_mcap_and_bad_out(tmp_path):
    with pytest.raises(InputError, match="recover reads MCAP"):
        import argparse

        from assistdlo.commands.recover import run

        run(argparse.Namespace(file=str(SAMPLES / "sample_trial.bag"), out=None, force=False,
                               no_verify=False, json=False))
    assert main(["recover", str(SAMPLES / "sample_trial.mcap")]) == 2  # no .partial, no --out
    assert main(["recover", str(SAMPLES / "sample_trial.mcap"), "--out", str(tmp_path / "x.bag")]) == 2
    assert main(["recover", str(SAMPLES / "sample_trial.mcap"), "--out", str(tmp_path / "x.mcap")]) == 0
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a complete file reads without any warning
        assert _all(tmp_path / "x.mcap") == _all(SAMPLES / "sample_trial.mcap")


def test_full_disk_in_the_foxglove_output_stops_at_once_and_removes_it():
    # case 5: a full disk -> FoxgloveError from replay (and a corrupt file renamed into place)
    script = textwrap.dedent("""
        import sys
        import numpy as np
        from assistdlo.errors import InputError
        from assistdlo.io.foxglove_out import ReplayMcapWriter
        from assistdlo.types import RopeState
        rng = np.random.default_rng(0)
        w = ReplayMcapWriter(sys.argv[1] + "/out.mcap")
        k = 0
        try:
            with w:
                for k in range(300):
                    pts = rng.normal(size=(2000, 3))
                    w.rope(10**9 + k * 10**7, RopeState(1.0 + 0.01 * k, pts, pts))
        except InputError as err:
            print("ERR", err)
            print("AT", k)
    """)
    r = _in_small_tmpfs(script)
    assert "Traceback (most recent call last)" not in r.stderr.replace('traceback: Some("Traceback', "")
    lines = r.stdout.splitlines()
    assert lines[0] == ("ERR cannot write '/mnt/out.mcap': no space left on device (the disk is full) "
                        "[errno 28]; the partial output was removed"), r.stdout
    assert int(lines[1].split()[1]) < 150  # stopped at the first failed write (~110 of 300), not at close
    assert set(lines[2:]) == {".", ".."}


_CLI_ON_FULL_DISK = textwrap.dedent("""
    import sys
    from assistdlo.cli import main
    print("RC", main(sys.argv[2:]), flush=True)
""")


@pytest.mark.slow
@pytest.mark.parametrize("cmd", [
    ["sim", "record", "--out", "/mnt/t.bag", "--duration", "2"],
    ["replay", str(SAMPLES / "sample_trial.bag"), "--out", "/mnt/out"],
])
def test_cli_on_a_full_disk_is_one_clean_error(cmd):
    # case 5: a full disk -> FoxgloveError / OSError tracebacks from replay and sim record
    env = dict(os.environ, MUJOCO_GL="osmesa", PYOPENGL_PLATFORM="osmesa")
    if shutil.which("unshare") is None or subprocess.run(["unshare", "-rm", "true"]).returncode:
        pytest.skip("no user/mount namespaces here")
    sh = f"mount -t tmpfs -o size=300k none /mnt && {sys.executable} -c \"$0\" \"$@\"; ls -aR /mnt"
    r = subprocess.run(["unshare", "-rm", "sh", "-c", sh, _CLI_ON_FULL_DISK, "/mnt", *cmd],
                       capture_output=True, text=True, timeout=600, env=env)
    out = r.stdout + r.stderr
    assert "Traceback (most recent call last)" not in out.replace('traceback: Some("Traceback', ""), out
    assert "no space left on device" in out, out
    if cmd[0] == "replay":  # the file asked for, not its hidden temporary
        assert "cannot write '/mnt/out/sample_trial.sa-cbf.mcap': no space left" in out, out
    rc = int(r.stdout.split("RC ", 1)[1].split()[0])
    assert rc != 0
    listing = r.stdout.split("RC ", 1)[1].split("\n", 1)[1]
    assert ".tmp" not in listing and ".mcap\n" not in listing and ".bag\n" not in listing, listing


def test_linear_read_tells_damage_from_a_cut_tail(tmp_path):
    # a damaged chunk in the middle is an error, never mistaken for where the writer died
    path = tmp_path / "s.mcap.partial"
    _session_like(path, n=30, flush_every=10)
    good = path.read_bytes()
    path.write_bytes(_flip_inside_first_chunk(good))  # zstd data: no longer decompresses
    for verify in (True, False):
        with pytest.raises(BagFormatError, match=r"s\.mcap\.partial: corrupt MCAP record \(ZstdError"):
            scan(path, verify=verify)
    # an uncompressed chunk decodes after a flip: only its CRC tells
    from mcap.writer import CompressionType, Writer

    raw = tmp_path / "raw.mcap.partial"
    with open(raw, "wb") as fh:
        w = Writer(fh, compression=CompressionType.NONE)
        w.start("ros1", "test")
        ch = w.register_channel("/a", "ros1", w.register_schema("std_msgs/Bool", "ros1msg", b"bool data"))
        for k in range(20):
            w.add_message(ch, log_time=k, data=b"\x01", publish_time=k)
        w.flush()
    data = bytearray(raw.read_bytes())
    data[data.index(b"\x01\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00", 40) + 5] ^= 0x40
    raw.write_bytes(bytes(data))
    with pytest.raises(BagFormatError, match=r"raw\.mcap\.partial: MCAP CRC check failed.*--no-verify"):
        scan(raw)
    assert scan(raw, verify=False).n_messages == 20
