"""Shared pytest configuration."""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile

import pytest

os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")

# The perception and elastica caches of this test session (and of the CLIs it starts) live in a
# folder of its own: tests never read a user's cache nor leave anything in it.
_CACHE = tempfile.mkdtemp(prefix="assistdlo-test-cache-")
os.environ["ASSISTDLO_CACHE"] = _CACHE
atexit.register(shutil.rmtree, _CACHE, ignore_errors=True)


def require_or_skip(module: str, env_var: str, why: str):
    """Import ``module``; skip when absent, unless ``env_var`` is set (CI), then fail."""
    try:
        return __import__(module)
    except ImportError as err:
        if os.environ.get(env_var):
            pytest.fail(f"{module} is required here ({env_var} is set): {err}")
        pytest.skip(f"{module} not installed: {why}")


def free_port() -> int:
    """A TCP port on loopback that nothing listens on now."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def stop_process(proc, timeout: float = 15.0) -> None:
    """SIGINT, then wait (kill after ``timeout``): how ROS nodes and roscore shut down cleanly."""
    import signal
    import subprocess

    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


class RosMaster:
    """A real roscore on a free loopback port, and the processes a test starts beside it."""

    def __init__(self, folder, root) -> None:
        self.folder = folder
        self.port = free_port()
        self.env = dict(os.environ, ROS_MASTER_URI=f"http://127.0.0.1:{self.port}", ROS_IP="127.0.0.1",
                        ROS_HOME=str(folder / ".ros"), ROS_LOG_DIR=str(folder / ".ros" / "log"),
                        PYTHONPATH=str(root))
        self.procs: list = []

    def start(self, args, **kw):
        """Start ``args`` in the test's folder with the master's environment (output on stdout)."""
        import subprocess

        p = subprocess.Popen(args, env=self.env, cwd=str(self.folder), stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True, **kw)
        self.procs.append(p)
        return p

    def wait_until_up(self, timeout_s: float = 30.0) -> None:
        import subprocess
        import time

        deadline = time.monotonic() + timeout_s
        while subprocess.run(["rostopic", "list"], env=self.env, capture_output=True,
                             timeout=10).returncode:
            if time.monotonic() > deadline:
                pytest.fail("roscore did not come up")
            time.sleep(0.3)

    def stop_all(self) -> None:
        for p in reversed(self.procs):
            stop_process(p)


@pytest.fixture
def ros_master(tmp_path):
    """A running roscore (skips without rospy/roscore, fails when ASSISTDLO_REQUIRE_ROS is set)."""
    from pathlib import Path

    require_or_skip("rospy", "ASSISTDLO_REQUIRE_ROS", "the ROS 1 backend needs Debian's python3-rospy")
    if shutil.which("roscore") is None:
        if os.environ.get("ASSISTDLO_REQUIRE_ROS"):
            pytest.fail("roscore is required here (ASSISTDLO_REQUIRE_ROS is set)")
        pytest.skip("roscore not installed (Debian ros-core)")
    master = RosMaster(tmp_path, Path(__file__).resolve().parents[1])
    master.start(["roscore", "-p", str(master.port)])
    try:
        master.wait_until_up()
        yield master
    finally:
        master.stop_all()
